//! Optimal control layer (MODEL.md 8): direct collocation of the running problem,
//! initial guesses and the W continuation, and the IPOPT adapter.

pub mod collocation;
pub mod layout;
pub mod solver;
pub mod tracking;
