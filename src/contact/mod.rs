//! Midsole characterization: the contact law (P Eqs. 1, 4, 5), its least-squares
//! fit to Instron measurements, hysteresis energy and the measurement generator.
//! Builds on `ingest` (recording types, Instron writers); Fig. 5 is drawn by
//! `report::fit_plot`, so this module depends on nothing above it.

pub mod energy;
pub mod fit;
pub mod generator;
pub mod law;
pub mod protocol;

pub use law::Eq1Params;
pub use protocol::LoadSetup;
