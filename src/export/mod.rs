//! Exports of solved problems to other software. Pure functions from the model
//! parameters and a solution to file contents; the command glue is in `app`.

pub mod opensim;
