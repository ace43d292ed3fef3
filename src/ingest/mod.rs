//! Readers of the study's input data: Instron force–deformation exports, the
//! Fukuchi et al. (2017) participant table and tracking files.

pub mod fukuchi;
pub mod instron;
pub mod recording;
pub mod tracking;
