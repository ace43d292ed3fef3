//! Midsole characterization: the contact law (P Eqs. 1, 4, 5), its least-squares
//! fit to Instron measurements, hysteresis energy and the measurement generator.

pub mod energy;
pub mod fit;
pub mod generator;
pub mod law;
pub mod plot;
pub mod protocol;

pub use law::Eq1Params;
pub use protocol::{LoadSetup, Material, Region};
