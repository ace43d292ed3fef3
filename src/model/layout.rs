//! Layout of the model's residual and outputs shared by the dynamics
//! (`dynamics.rs`) and its second derivatives (`hessian.rs`), so that neither
//! of the two imports the other's internals (MODEL.md 3.4, 7).

/// Row scaling of the equations of motion (MODEL.md 4.4, 7).
pub const EOM_SCALE: f64 = 0.01;
/// Number of auxiliary outputs: [GRF_x_r, GRF_y_r, GRF_x_l, GRF_y_l] in BW.
pub const N_OUTPUTS: usize = 4;

/// Leg of a coordinate: 0 trunk (q0–q2), 1 right (q3–q5), 2 left (q6–q8).
pub fn coord_leg(k: usize) -> usize {
    match k {
        0..=2 => 0,
        3..=5 => 1,
        _ => 2,
    }
}
