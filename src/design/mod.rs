//! Design optimisation of the midsole (issue 14, step 3): the bounded outer loop
//! that looks for the P Eq. 1 parameters minimising a cohort's mean metabolic
//! cost. Nothing here solves an optimal control problem: the objective and its
//! gradient come from a [`DesignProblem`] (the `design` stage re-solves the
//! runners and differentiates them by `ocp::sensitivity`).
//!
//! Variables are scaled, x_k = p_k / p_ref,k, so that every parameter moves on the
//! same scale whatever its unit; the box is lower ≤ x ≤ upper (e.g. 0.5 … 2, the
//! study's factors) and a design must also pass a manufacturability limit, the
//! static deformation of [`static_deformation`].

pub mod bfgs;
pub mod results;

use bfgs::Bfgs;

use crate::contact::Eq1Params;
use crate::model::parametric::{CONTACT_PARAM_NAMES, N_CONTACT_PARAMS, contact_pair};
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

/// One of the eight midsole parameters of P Eq. 1 (MODEL.md 6.4), rearfoot (heel
/// point) then forefoot (ball point), in the order of the model's parameter vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DesignParameter {
    RfAlpha1,
    RfAlpha2,
    RfAlpha3,
    RfBeta,
    FfAlpha1,
    FfAlpha2,
    FfAlpha3,
    FfBeta,
}

impl DesignParameter {
    /// All eight, in vector order.
    pub const ALL: [DesignParameter; N_CONTACT_PARAMS] = [
        DesignParameter::RfAlpha1,
        DesignParameter::RfAlpha2,
        DesignParameter::RfAlpha3,
        DesignParameter::RfBeta,
        DesignParameter::FfAlpha1,
        DesignParameter::FfAlpha2,
        DesignParameter::FfAlpha3,
        DesignParameter::FfBeta,
    ];

    /// Position in the model's parameter vector (`model::parametric`).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The name used in tables ([`CONTACT_PARAM_NAMES`], the serde name too).
    pub fn name(self) -> &'static str {
        CONTACT_PARAM_NAMES[self.index()]
    }
}

/// Static load of the manufacturability limit: 2.5 body weights on one contact
/// point, about the impact peak of heel-toe running (MODEL.md 11: peak vertical
/// GRF 2.5–3 BW) carried by the heel alone, or the push-off by the ball alone.
pub const STATIC_LOAD_BW: f64 = 2.5;

/// Deformation δ [mm] at which the elastic part of P Eq. 1 (δ̇ = 0, MODEL.md 6.4)
/// carries `force_n`: the root of α1 δ + α2 δ² + α3 δ³ = F. The force must rise
/// with δ (a physical law, `Eq1Params::check_physical`), so the root is unique;
/// it is bracketed by doubling and found by bisection to 1e-9 mm. `None` when the
/// force does not reach F below 1 m (no physical midsole).
pub fn static_deformation(law: &Eq1Params, force_n: f64) -> Option<f64> {
    let f = |d: f64| law.elastic_force(d) - force_n;
    if force_n <= 0.0 {
        return Some(0.0);
    }
    let mut hi = 1.0;
    while f(hi) < 0.0 {
        hi *= 2.0;
        if hi > 1000.0 {
            return None;
        }
    }
    let mut lo = 0.0;
    while hi - lo > 1e-9 {
        let mid = 0.5 * (lo + hi);
        if f(mid) < 0.0 { lo = mid } else { hi = mid }
    }
    Some(0.5 * (lo + hi))
}

/// The design space: which parameters move, their reference values, bounds on the
/// scaled variables and the static-deformation limit.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignSpace {
    pub parameters: Vec<DesignParameter>,
    /// All eight reference values (the fixed ones keep theirs).
    pub reference: [f64; N_CONTACT_PARAMS],
    /// Bounds of x = p / p_ref per design parameter.
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// Largest static deformation [mm] of either region under [`STATIC_LOAD_BW`]
    /// of the heaviest runner.
    pub max_static_deformation_mm: f64,
    /// That load [N].
    pub static_load_n: f64,
}

impl DesignSpace {
    /// The full parameter vector of scaled design variables `x`.
    pub fn parameters_of(&self, x: &[f64]) -> [f64; N_CONTACT_PARAMS] {
        let mut p = self.reference;
        for (d, xi) in self.parameters.iter().zip(x) {
            p[d.index()] = xi * self.reference[d.index()];
        }
        p
    }

    /// The largest static deformation of the two regions of design `x` [mm]
    /// (infinite when a region cannot carry the load).
    pub fn static_deformation_mm(&self, x: &[f64]) -> f64 {
        let (rf, ff) = contact_pair(&self.parameters_of(x));
        [rf, ff]
            .iter()
            .map(|law| static_deformation(law, self.static_load_n).unwrap_or(f64::INFINITY))
            .fold(0.0, f64::max)
    }

    /// Whether design `x` is allowed: inside the box, a physical law over the
    /// deformation limit (`Eq1Params::check_physical`) and within the limit.
    pub fn admissible(&self, x: &[f64]) -> bool {
        let in_box = x.iter().zip(self.lower.iter().zip(&self.upper)).all(|(v, (l, u))| *v >= *l && *v <= *u);
        let (rf, ff) = contact_pair(&self.parameters_of(x));
        let physical = [rf, ff].iter().all(|law| law.check_physical(self.max_static_deformation_mm).is_ok());
        in_box && physical && self.static_deformation_mm(x) <= self.max_static_deformation_mm
    }

    /// Projection onto the box (the deformation limit is handled by backtracking,
    /// [`minimize`]).
    pub fn project(&self, x: &[f64]) -> Vec<f64> {
        x.iter().zip(self.lower.iter().zip(&self.upper)).map(|(v, (l, u))| v.clamp(*l, *u)).collect()
    }
}

/// What the outer loop optimises: the objective at a design and its gradient in
/// the scaled variables. `gradient` is asked only at a design whose `value` was
/// asked last and accepted; `value` may return +∞ for a design that cannot be
/// evaluated (a failed solve), which the line search rejects.
pub trait DesignProblem {
    fn value(&mut self, x: &[f64]) -> Result<f64>;
    fn gradient(&mut self, x: &[f64]) -> Result<Vec<f64>>;
    /// The loop accepted `x` (the start point included): later evaluations start
    /// from its solutions.
    fn accept(&mut self, _x: &[f64]) -> Result<()> {
        Ok(())
    }
}

/// How the outer loop chooses its steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OuterMethod {
    /// Projected gradient with Armijo backtracking (Bertsekas 1976): robust, but on
    /// the default cohort it needed 24 designs after the start (README, *Design
    /// optimisation*), as the eight parameters' curvatures differ by orders of
    /// magnitude.
    ProjectedGradient,
    /// Two-metric projected quasi-Newton (Bertsekas 1982) with the damped BFGS
    /// model of [`bfgs`]: Newton steps of the model on the free variables, scaled
    /// gradient steps on those held at a bound, the same Armijo backtracking.
    #[default]
    ProjectedBfgs,
}

/// Options of [`minimize`].
#[derive(Debug, Clone, PartialEq)]
pub struct OptimizerOptions {
    pub method: OuterMethod,
    pub max_iterations: usize,
    /// Stop when the relative projected-gradient norm is at most this.
    pub gradient_tolerance: f64,
    /// Stop when no iteration improved the objective by more than this (relative)
    /// for [`OptimizerOptions::stall_iterations`] iterations in a row.
    pub improvement_tolerance: f64,
    pub stall_iterations: usize,
    /// Largest change of a scaled variable in the first trial step (and the scale
    /// of the quasi-Newton model until its first update).
    pub initial_step: f64,
    /// Largest change of a scaled variable in any quasi-Newton trial step: a
    /// model step far beyond the warm starts' basin costs long re-solves for
    /// little information.
    pub max_step: f64,
    /// Armijo constant c1 (sufficient decrease).
    pub armijo: f64,
    /// Halvings of the step before the line search gives up.
    pub max_backtracks: usize,
}

impl Default for OptimizerOptions {
    fn default() -> Self {
        OptimizerOptions {
            method: OuterMethod::default(),
            max_iterations: 20,
            gradient_tolerance: 1e-3,
            improvement_tolerance: 1e-4,
            stall_iterations: 3,
            initial_step: 0.1,
            max_step: 0.5,
            armijo: 1e-4,
            max_backtracks: 6,
        }
    }
}

/// Largest width of the ε-active set of the two-metric projection (scaled
/// variables): a variable this close to a bound that its gradient pushes against is
/// moved by a scaled gradient step, not by the model (Bertsekas 1982, which needs
/// ε > 0 for the projected model step to be a descent direction).
const ACTIVE_WIDTH: f64 = 0.02;

/// One evaluated design (a row of the history): the start point, each trial of
/// the line searches, accepted or not.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    /// Outer iteration (0 = start point).
    pub iteration: usize,
    pub x: Vec<f64>,
    /// Objective (+∞ when it could not be evaluated, NaN when not evaluated
    /// because the design is not admissible).
    pub value: f64,
    /// Relative projected-gradient norm at an accepted design (NaN otherwise).
    pub projected_gradient: f64,
    /// ∇f in the scaled variables at an accepted design (empty otherwise).
    pub gradient: Vec<f64>,
    pub accepted: bool,
    pub seconds: f64,
}

/// Why the loop stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// Relative projected-gradient norm ≤ tolerance.
    Gradient,
    /// No relative improvement above the tolerance for the given iterations.
    Stalled,
    MaxIterations,
    /// No admissible step with sufficient decrease within the backtracks.
    LineSearch,
}

impl Stop {
    /// The criterion in words, for the report.
    pub fn describe(self) -> &'static str {
        match self {
            Stop::Gradient => "the projected-gradient criterion",
            Stop::Stalled => "stalling (no relative improvement above the tolerance)",
            Stop::MaxIterations => "the iteration limit",
            Stop::LineSearch => "a failed line search (no admissible decrease)",
        }
    }
}

/// Result of [`minimize`].
#[derive(Debug, Clone, PartialEq)]
pub struct Optimum {
    pub x: Vec<f64>,
    pub value: f64,
    pub gradient: Vec<f64>,
    pub projected_gradient: f64,
    pub iterations: usize,
    pub stop: Stop,
    pub history: Vec<Trial>,
}

/// The relative projected-gradient norm ‖P(x − ∇f / |f|) − x‖∞: the largest move
/// of a scaled variable that a unit step along the gradient of the relative
/// objective f / |f(x)| makes inside the box. It is zero exactly at a KKT point of
/// the box problem and, as x is relative to the reference, compares with a
/// relative tolerance.
pub fn relative_projected_gradient(space: &DesignSpace, x: &[f64], f: f64, g: &[f64]) -> f64 {
    let scale = if f != 0.0 { f.abs() } else { 1.0 };
    let trial: Vec<f64> = x.iter().zip(g).map(|(xi, gi)| xi - gi / scale).collect();
    space.project(&trial).iter().zip(x).map(|(p, xi)| (p - xi).abs()).fold(0.0, f64::max)
}

/// A gradient with a NaN or infinite entry would make every trial inadmissible and
/// end the loop at its start as if the line search had failed: an error instead.
fn finite_gradient(g: Vec<f64>) -> Result<Vec<f64>> {
    if g.iter().any(|v| !v.is_finite()) {
        bail!("the design gradient is not finite: {g:?}");
    }
    Ok(g)
}

/// The variables the quasi-Newton model moves: all but those within ε of a bound
/// that the gradient pushes against, with ε = min([`ACTIVE_WIDTH`], ‖x − P(x − g / σ)‖∞)
/// and σ the model's mean curvature (so ε shrinks to 0 at a KKT point).
fn free_variables(space: &DesignSpace, x: &[f64], g: &[f64], sigma: f64) -> Vec<bool> {
    let step: Vec<f64> = x.iter().zip(g).map(|(xi, gi)| xi - gi / sigma).collect();
    let w = space.project(&step).iter().zip(x).map(|(p, xi)| (p - xi).abs()).fold(0.0, f64::max);
    let eps = ACTIVE_WIDTH.min(w);
    (0..x.len())
        .map(|i| {
            let at_lower = x[i] - space.lower[i] <= eps && g[i] > 0.0;
            let at_upper = space.upper[i] - x[i] <= eps && g[i] < 0.0;
            !(at_lower || at_upper)
        })
        .collect()
}

/// The bounded outer loop. From x, a direction d (−∇f for
/// [`OuterMethod::ProjectedGradient`], the two-metric quasi-Newton step for
/// [`OuterMethod::ProjectedBfgs`]) gives trials x(t) = P(x + t d), accepted when
/// admissible ([`DesignSpace::admissible`]) with the Armijo decrease
/// f(x(t)) ≤ f(x) + c1 ∇f·(x(t) − x); otherwise t is halved. A trial beyond the
/// static-deformation limit is rejected without evaluating it, so the loop never
/// leaves the admissible set (the start must be admissible).
///
/// Step lengths: the projected gradient's first t moves the largest variable by
/// `initial_step`, and after an accepted step the next starts at twice the accepted
/// t. The quasi-Newton trial starts at t = 1 (capped by `max_step`); when its line
/// search fails, the model is reset to a scaled identity and the iteration tried
/// once more before the loop stops.
pub fn minimize(
    problem: &mut dyn DesignProblem,
    space: &DesignSpace,
    x0: &[f64],
    options: &OptimizerOptions,
) -> Result<Optimum> {
    if !space.admissible(x0) {
        bail!("the start design {x0:?} is not admissible (box or static-deformation limit)");
    }
    let t0 = std::time::Instant::now();
    let n = x0.len();
    let mut x = x0.to_vec();
    let mut f = problem.value(&x)?;
    if !f.is_finite() {
        bail!("the objective cannot be evaluated at the start design");
    }
    problem.accept(&x)?;
    let mut g = finite_gradient(problem.gradient(&x)?)?;
    let mut pg = relative_projected_gradient(space, &x, f, &g);
    let mut history = vec![Trial {
        iteration: 0,
        x: x.clone(),
        value: f,
        projected_gradient: pg,
        gradient: g.clone(),
        accepted: true,
        seconds: t0.elapsed().as_secs_f64(),
    }];
    let gmax = g.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    // The model's initial curvature makes its first step the projected gradient's.
    let sigma0 = if gmax > 0.0 { gmax / options.initial_step } else { 1.0 };
    let mut model = Bfgs::scaled_identity(n, sigma0);
    let mut t_gradient = if gmax > 0.0 { options.initial_step / gmax } else { 0.0 };
    let (mut stalled, mut iteration) = (0, 0);
    let stop = loop {
        if pg <= options.gradient_tolerance {
            break Stop::Gradient;
        }
        if stalled >= options.stall_iterations {
            break Stop::Stalled;
        }
        if iteration >= options.max_iterations {
            break Stop::MaxIterations;
        }
        iteration += 1;
        let mut accepted = None;
        let attempts = match options.method {
            OuterMethod::ProjectedGradient => 1,
            OuterMethod::ProjectedBfgs => 2,
        };
        for attempt in 0..attempts {
            let (d, mut t) = match options.method {
                OuterMethod::ProjectedGradient => (g.iter().map(|v| -v).collect::<Vec<_>>(), t_gradient),
                OuterMethod::ProjectedBfgs => {
                    if attempt > 0 {
                        if model.updates() == 0 {
                            break; // the model was the scaled identity already
                        }
                        model = Bfgs::scaled_identity(n, sigma0);
                    }
                    let free = free_variables(space, &x, &g, model.mean_diagonal());
                    let d = match model.direction(&g, &free) {
                        Some(d) => d,
                        None => {
                            model = Bfgs::scaled_identity(n, sigma0);
                            model.direction(&g, &free).expect("a positive scaled identity")
                        }
                    };
                    let dmax = d.iter().fold(0.0f64, |a, b| a.max(b.abs()));
                    (d, if dmax > 0.0 { (options.max_step / dmax).min(1.0) } else { 0.0 })
                }
            };
            for _ in 0..=options.max_backtracks {
                let started = std::time::Instant::now();
                let trial = space.project(&x.iter().zip(&d).map(|(xi, di)| xi + t * di).collect::<Vec<_>>());
                let decrease: f64 = g.iter().zip(trial.iter().zip(&x)).map(|(gi, (a, b))| gi * (a - b)).sum();
                let value = if space.admissible(&trial) { problem.value(&trial)? } else { f64::NAN };
                let ok = value.is_finite() && value <= f + options.armijo * decrease && decrease < 0.0;
                history.push(Trial {
                    iteration,
                    x: trial.clone(),
                    value,
                    projected_gradient: f64::NAN,
                    gradient: Vec::new(),
                    accepted: ok,
                    seconds: started.elapsed().as_secs_f64(),
                });
                if ok {
                    accepted = Some((trial, value));
                    break;
                }
                t /= 2.0;
            }
            if options.method == OuterMethod::ProjectedGradient {
                t_gradient = t;
            }
            if accepted.is_some() {
                break;
            }
        }
        let Some((xn, fnew)) = accepted else { break Stop::LineSearch };
        let started = std::time::Instant::now();
        problem.accept(&xn)?;
        let gn = finite_gradient(problem.gradient(&xn)?)?;
        if options.method == OuterMethod::ProjectedBfgs {
            let s: Vec<f64> = xn.iter().zip(&x).map(|(a, b)| a - b).collect();
            let y: Vec<f64> = gn.iter().zip(&g).map(|(a, b)| a - b).collect();
            model.update(&s, &y);
        }
        let improvement = (f - fnew) / f.abs().max(f64::MIN_POSITIVE);
        stalled = if improvement <= options.improvement_tolerance { stalled + 1 } else { 0 };
        (x, f, g) = (xn, fnew, gn);
        pg = relative_projected_gradient(space, &x, f, &g);
        let last = history.last_mut().expect("the accepted trial");
        last.projected_gradient = pg;
        last.gradient = g.clone();
        last.seconds += started.elapsed().as_secs_f64();
        t_gradient *= 2.0;
    };
    Ok(Optimum { x, value: f, gradient: g, projected_gradient: pg, iterations: iteration, stop, history })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::law::paper_tab2;
    use crate::model::parametric::contact_vector;

    fn space(parameters: Vec<DesignParameter>, limit: f64) -> DesignSpace {
        let (rf, ff) = paper_tab2("soft").unwrap();
        let n = parameters.len();
        DesignSpace {
            parameters,
            reference: contact_vector(&rf, &ff),
            lower: vec![0.5; n],
            upper: vec![2.0; n],
            max_static_deformation_mm: limit,
            static_load_n: STATIC_LOAD_BW * 70.0 * 9.81,
        }
    }

    /// f = 3 + Σ w_k (x_k − c_k)² with c outside the box in the first variable: the
    /// optimum is c projected onto the box, with that bound active.
    struct Quadratic {
        c: Vec<f64>,
        w: Vec<f64>,
        values: usize,
    }

    impl DesignProblem for Quadratic {
        fn value(&mut self, x: &[f64]) -> Result<f64> {
            self.values += 1;
            Ok(3.0 + x.iter().zip(&self.c).zip(&self.w).map(|((x, c), w)| w * (x - c).powi(2)).sum::<f64>())
        }
        fn gradient(&mut self, x: &[f64]) -> Result<Vec<f64>> {
            Ok(x.iter().zip(&self.c).zip(&self.w).map(|((x, c), w)| 2.0 * w * (x - c)).collect())
        }
    }

    const METHODS: [OuterMethod; 2] = [OuterMethod::ProjectedGradient, OuterMethod::ProjectedBfgs];

    #[test]
    fn a_quadratic_with_an_active_bound_converges_to_the_projection() {
        for method in METHODS {
            let s = space(vec![DesignParameter::RfAlpha1, DesignParameter::RfBeta], 1000.0);
            let mut q = Quadratic { c: vec![0.2, 1.4], w: vec![1.0, 4.0], values: 0 };
            let o = OptimizerOptions { method, max_iterations: 100, ..OptimizerOptions::default() };
            let opt = minimize(&mut q, &s, &[1.0, 1.0], &o).unwrap();
            assert_eq!(opt.stop, Stop::Gradient, "{method:?}: {opt:?}");
            assert_eq!(opt.x[0], 0.5, "{method:?}: the lower bound is active");
            assert!((opt.x[1] - 1.4).abs() < 1e-3, "{method:?}: {:?}", opt.x);
            // accepted values decrease monotonically
            let accepted: Vec<f64> = opt.history.iter().filter(|t| t.accepted).map(|t| t.value).collect();
            assert!(accepted.windows(2).all(|w| w[1] < w[0]), "{method:?}: {accepted:?}");
            assert_eq!(q.values, opt.history.iter().filter(|t| !t.value.is_nan()).count());
        }
    }

    /// A coupled, badly scaled quadratic (curvatures 1 … 400 along rotated axes,
    /// as the midsole's eight parameters are): the quasi-Newton loop reaches the
    /// tolerance in far fewer evaluations than the projected gradient, which is
    /// why it is the default.
    #[test]
    fn quasi_newton_needs_fewer_designs_on_an_ill_conditioned_quadratic() {
        // f = 3 + ½ (x − c)ᵀ H (x − c), H = Rᵀ diag(1, 20, 400) R.
        struct Coupled {
            h: nalgebra::Matrix3<f64>,
            c: nalgebra::Vector3<f64>,
            values: usize,
        }
        impl DesignProblem for Coupled {
            fn value(&mut self, x: &[f64]) -> Result<f64> {
                self.values += 1;
                let e = nalgebra::Vector3::from_column_slice(x) - self.c;
                Ok(3.0 + 0.5 * e.dot(&(self.h * e)))
            }
            fn gradient(&mut self, x: &[f64]) -> Result<Vec<f64>> {
                let e = nalgebra::Vector3::from_column_slice(x) - self.c;
                Ok((self.h * e).as_slice().to_vec())
            }
        }
        let r = nalgebra::Rotation3::from_euler_angles(0.4, -0.3, 0.7).into_inner();
        let h = r.transpose() * nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 20.0, 400.0)) * r;
        let c = nalgebra::Vector3::new(0.7, 1.3, 1.1);
        let s = space(vec![DesignParameter::FfAlpha1, DesignParameter::FfAlpha3, DesignParameter::FfBeta], 1000.0);
        let mut runs = Vec::new();
        for method in METHODS {
            let mut p = Coupled { h, c, values: 0 };
            let o = OptimizerOptions { method, max_iterations: 200, ..OptimizerOptions::default() };
            let opt = minimize(&mut p, &s, &[1.0; 3], &o).unwrap();
            let accepted: Vec<f64> = opt.history.iter().filter(|t| t.accepted).map(|t| t.value).collect();
            assert!(accepted.windows(2).all(|w| w[1] < w[0]), "{method:?}: monotone");
            runs.push((opt, p.values));
        }
        let ((gradient, gradient_values), (bfgs, bfgs_values)) = (&runs[0], &runs[1]);
        // The quasi-Newton loop meets the gradient tolerance near the minimiser; the
        // projected gradient, zig-zagging along the stiff axis, stops earlier by the
        // stall test, higher up and after more evaluations.
        assert_eq!(bfgs.stop, Stop::Gradient, "{bfgs:?}");
        let err = (nalgebra::Vector3::from_column_slice(&bfgs.x) - c).abs().max();
        assert!(err < 0.02, "{:?}", bfgs.x);
        assert!(bfgs.value <= gradient.value, "BFGS {} vs gradient {}", bfgs.value, gradient.value);
        assert!(bfgs_values < gradient_values, "BFGS {bfgs_values} vs gradient {gradient_values} evaluations");
    }

    struct NanGradient;

    impl DesignProblem for NanGradient {
        fn value(&mut self, _x: &[f64]) -> Result<f64> {
            Ok(3.7)
        }
        fn gradient(&mut self, x: &[f64]) -> Result<Vec<f64>> {
            Ok(x.iter().map(|_| f64::NAN).collect())
        }
    }

    #[test]
    fn a_non_finite_gradient_is_an_error_not_a_stop() {
        let s = space(vec![DesignParameter::RfAlpha1, DesignParameter::RfBeta], 1000.0);
        for method in METHODS {
            let o = OptimizerOptions { method, ..OptimizerOptions::default() };
            let err = minimize(&mut NanGradient, &s, &[1.0, 1.0], &o).unwrap_err();
            assert!(err.to_string().contains("not finite"), "{err:#}");
        }
    }

    #[test]
    fn the_deformation_limit_is_never_crossed() {
        // Softening the rearfoot lowers f, but the limit stops it before the box.
        let (rf, _) = paper_tab2("soft").unwrap();
        let load = STATIC_LOAD_BW * 70.0 * 9.81;
        let at_ref = static_deformation(&rf, load).unwrap();
        let mut s = space(vec![DesignParameter::RfAlpha1, DesignParameter::RfAlpha2, DesignParameter::RfAlpha3], 0.0);
        s.max_static_deformation_mm = at_ref * 1.05;
        for method in METHODS {
            let mut q = Quadratic { c: vec![0.0; 3], w: vec![1.0; 3], values: 0 };
            let o = OptimizerOptions { method, ..OptimizerOptions::default() };
            let opt = minimize(&mut q, &s, &[1.0; 3], &o).unwrap();
            assert!(opt.value < 6.0, "{method:?}: some progress: {opt:?}");
            for t in opt.history.iter().filter(|t| t.accepted) {
                assert!(s.static_deformation_mm(&t.x) <= s.max_static_deformation_mm);
            }
            assert!(opt.history.iter().any(|t| t.value.is_nan()), "{method:?}: some trial went beyond the limit");
        }
    }

    #[test]
    fn static_deformation_solves_eq1() {
        let (rf, ff) = paper_tab2("soft").unwrap();
        for law in [rf, ff] {
            let d = static_deformation(&law, 1500.0).unwrap();
            assert!((law.elastic_force(d) - 1500.0).abs() < 1e-5, "{d}");
        }
        // a stiffer law deforms less
        let stiff = Eq1Params { alpha1: 2.0 * rf.alpha1, ..rf };
        assert!(static_deformation(&stiff, 1500.0).unwrap() < static_deformation(&rf, 1500.0).unwrap());
    }

    #[test]
    fn parameter_names_and_indices_follow_the_model_vector() {
        for (k, p) in DesignParameter::ALL.iter().enumerate() {
            assert_eq!(p.index(), k);
            let json = serde_json::to_string(p).unwrap();
            assert_eq!(json, format!("\"{}\"", p.name()));
        }
    }
}
