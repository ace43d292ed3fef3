//! Midsole characterization: the contact law (P Eqs. 1, 4, 5), its least-squares
//! fit to Instron measurements, hysteresis energy and the measurement generator.

pub mod law;

pub use law::Eq1Params;
