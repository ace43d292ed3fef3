//! Musculoskeletal model: planar 7-segment, 9-DoF body with 16 Hill-type muscles
//! and the paper's midsole contact, in implicit form f(x, ẋ, u) = 0
//! (Dorschky et al. 2019, Eq. 3; van den Bogert et al. 2011; MODEL.md 3-7).

pub mod dual;
pub mod dynamics;
pub mod hessian;
pub mod layout;
pub mod multibody;
pub mod muscle;
pub mod parametric;
pub mod params;
pub mod symmetry;

pub use dynamics::{Model, Outputs};
pub use hessian::NZ;
pub use multibody::Effects;
pub use params::{ModelDefaults, ModelParams, MuscleParams, NCONTACT, NJOINT, NQ, NU, NX};

/// Sparsity of the Jacobian of an implicit dynamics f(x, ẋ, u): (row, column)
/// pairs of the structurally non-zero entries of ∂f/∂x, ∂f/∂ẋ and ∂f/∂u.
/// The order of each list is the order of the value arrays filled by
/// [`ImplicitDynamics::eval`]. Computed once per model shape.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DynPattern {
    pub x: Vec<(usize, usize)>,
    pub xdot: Vec<(usize, usize)>,
    pub u: Vec<(usize, usize)>,
}

/// Jacobian values of f in [`DynPattern`] order.
pub struct DynJacobian<'a> {
    pub x: &'a mut [f64],
    pub xdot: &'a mut [f64],
    pub u: &'a mut [f64],
}

/// Structure of the second derivatives of an implicit dynamics: lower triangles,
/// (row, column) pairs with row ≥ column, sorted, in the order of the value arrays
/// filled by [`ImplicitDynamics::residual_hessian`] and
/// [`ImplicitDynamics::output_hessian`]. Computed once per model shape.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DynHessianPattern {
    /// ∇²_z (μᵀf) with z = (x, ẋ, u): indices 0..nx are x, nx..2nx are ẋ,
    /// 2nx..2nx+nu are u.
    pub z: Vec<(usize, usize)>,
    /// ∇²_x (νᵀy) of the auxiliary outputs (indices into x).
    pub y: Vec<(usize, usize)>,
}

/// An implicit dynamical system f(x, ẋ, u) = 0 with a known sparse Jacobian.
/// The optimal control layer (`ocp`) is written against this trait only.
/// Implementations must not allocate on the heap in `eval`.
pub trait ImplicitDynamics: Send + Sync {
    /// Number of states (= number of residuals).
    fn nx(&self) -> usize;
    /// Number of controls.
    fn nu(&self) -> usize;
    /// Structural sparsity of the Jacobian blocks.
    fn pattern(&self) -> &DynPattern;
    /// Evaluate the residuals into `f` (length nx) and, when given, the Jacobian values.
    fn eval(&self, x: &[f64], xdot: &[f64], u: &[f64], f: &mut [f64], jac: Option<DynJacobian<'_>>);
    /// Number of auxiliary outputs that objectives track. For the gait model these are
    /// the ground reaction forces in body weights: [GRF_x_r, GRF_y_r, GRF_x_l, GRF_y_l].
    fn n_outputs(&self) -> usize {
        0
    }
    /// The auxiliary outputs y(x) and, when given, ∂y/∂x dense row-major (n_outputs × nx).
    /// They depend on the state only (not on ẋ or u).
    fn outputs_at(&self, _x: &[f64], _y: &mut [f64], _dydx: Option<&mut [f64]>) {}
    /// Structure of the exact second derivatives, if the system provides them.
    fn hessian_pattern(&self) -> Option<&DynHessianPattern> {
        None
    }
    /// Values of ∇²_z (μᵀf(x, ẋ, u)) (multipliers `mu`, length nx) in
    /// `hessian_pattern().z` order, overwriting `vals`. No heap allocation.
    ///
    /// # Panics
    /// If the system has no Hessian (`hessian_pattern()` is `None`).
    fn residual_hessian(&self, _x: &[f64], _xdot: &[f64], _u: &[f64], _mu: &[f64], _vals: &mut [f64]) {
        panic!("this dynamics has no exact Hessian")
    }
    /// Values of ∇²_x (νᵀy(x)) (weights `nu`, length n_outputs) in
    /// `hessian_pattern().y` order, overwriting `vals`.
    ///
    /// # Panics
    /// If the system has no Hessian.
    fn output_hessian(&self, _x: &[f64], _nu: &[f64], _vals: &mut [f64]) {
        panic!("this dynamics has no exact Hessian")
    }
    /// [`Self::residual_hessian`] at (x, ẋ, u) and [`Self::output_hessian`] at the same
    /// x in one call, so that a system can share their work (the gait model: one
    /// multibody pass for both). The values are those of the two calls.
    ///
    /// # Panics
    /// If the system has no Hessian.
    fn residual_and_output_hessian(
        &self,
        x: &[f64],
        xdot: &[f64],
        u: &[f64],
        mu: &[f64],
        vals: &mut [f64],
        outputs: OutputHessian<'_>,
    ) {
        self.residual_hessian(x, xdot, u, mu, vals);
        self.output_hessian(x, outputs.nu, outputs.vals);
    }
}

/// Weights ν of the auxiliary outputs and the values ∇²_x (νᵀy) go to
/// (`hessian_pattern().y` order), for [`ImplicitDynamics::residual_and_output_hessian`].
pub struct OutputHessian<'a> {
    pub nu: &'a [f64],
    pub vals: &'a mut [f64],
}

/// Partial derivatives with respect to one parameter p_k at a state x, dense:
/// ∂f/∂p_k (nx), ∂²f/∂p_k∂x (nx × nx, row-major), ∂y/∂p_k (n_outputs) and
/// ∂²y/∂p_k∂x (n_outputs × nx, row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct ParameterPartials {
    pub f: Vec<f64>,
    pub f_x: Vec<f64>,
    pub y: Vec<f64>,
    pub y_x: Vec<f64>,
}

impl ParameterPartials {
    pub fn new(nx: usize, n_outputs: usize) -> Self {
        Self { f: vec![0.0; nx], f_x: vec![0.0; nx * nx], y: vec![0.0; n_outputs], y_x: vec![0.0; n_outputs * nx] }
    }
    /// Set every entry to zero.
    pub fn clear(&mut self) {
        for v in [&mut self.f, &mut self.f_x, &mut self.y, &mut self.y_x] {
            v.fill(0.0);
        }
    }
}

/// An implicit dynamics whose residual and outputs depend on parameters p that
/// enter through state terms only: f(x, ẋ, u; p) and y(x; p) with ∂²f/∂p∂ẋ =
/// ∂²f/∂p∂u = 0 (for the gait model: the midsole parameters of P Eq. 1, which enter
/// the contact forces, a function of q and q̇). Used by the parametric
/// sensitivities of `ocp::sensitivity`.
pub trait ParametricDynamics: ImplicitDynamics {
    /// Number of parameters.
    fn n_params(&self) -> usize;
    /// Their values.
    fn param_values(&self) -> Vec<f64>;
    /// The partials with respect to p_k at x into `out` (overwritten).
    fn parameter_partials(&self, x: &[f64], k: usize, out: &mut ParameterPartials);
}
