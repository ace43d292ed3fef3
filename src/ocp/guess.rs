//! Initial guesses without an external solution (MODEL.md 8.9): the standing
//! problem, a running guess built from the standing solution and the tracking
//! data; the W continuation that starts from them is [`super::continuation`].
//!
//! The standing problem is specific to the gait model's state layout
//! (MODEL.md 3.4, 7): q = x[0..9], q̇ = x[9..18], L̃ = x[18..34], a = x[34..50];
//! residual rows 0–8 kinematic, 9–17 equations of motion, 18–33 contraction,
//! 34–49 activation dynamics.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::collocation::{ProblemSpec, Symmetry};
use super::layout::Trajectory;
use super::solver::{Nlp, SolveReport, SolverError, SolverOptions, solve};
use super::tracking::{SignalKind, TrackingData};
use crate::model::{ImplicitDynamics, NQ, NU, NX};

/// First residual row imposed by the standing problem. Row 9 (horizontal force
/// balance of `pelvis_tx`) reads 0 = 0 at q̇ = 0 with the paper's friction law
/// (P Eq. 5), which makes the Jacobian rank deficient (MODEL.md 8.9, finding 1);
/// rows 0–8 are q̇ − q̇_dot = 0 and hold by the q̇ = 0 bounds.
pub const STANDING_FIRST_ROW: usize = 10;
/// Index of `pelvis_ty`.
const PELVIS_TY: usize = 1;
/// Indices of the vertical GRF outputs (GRF_y_r, GRF_y_l) of the gait model.
pub const GRF_Y_OUTPUTS: [usize; 2] = [1, 3];
const CE0: usize = 2 * NQ;
const ACT0: usize = 2 * NQ + NU;

/// Narrowed standing bounds of MODEL.md 8.9 [TOOLBOX `standing2D`]: trunk tilt
/// ±30°, `pelvis_tx` = 0, `pelvis_ty` 0.5–1.5 m, hips ±30°, knees −30°…10°,
/// ankles ±30°, q̇ = 0 (finding 1), L̃ in −1…3, a and u in 0…5.
pub fn standing_bounds() -> (Vec<f64>, Vec<f64>) {
    let d = std::f64::consts::PI / 180.0;
    let mut lo = vec![0.0; NX + NU];
    let mut hi = vec![0.0; NX + NU];
    let q = [(0.0, 0.0), (0.5, 1.5), (-30.0 * d, 30.0 * d)];
    for (k, &(l, u)) in q.iter().enumerate() {
        (lo[k], hi[k]) = (l, u);
    }
    for side in 0..2 {
        let o = 3 + 3 * side;
        (lo[o], hi[o]) = (-30.0 * d, 30.0 * d);
        (lo[o + 1], hi[o + 1]) = (-30.0 * d, 10.0 * d);
        (lo[o + 2], hi[o + 2]) = (-30.0 * d, 30.0 * d);
    }
    for m in 0..NU {
        (lo[CE0 + m], hi[CE0 + m]) = (-1.0, 3.0);
        (lo[ACT0 + m], hi[ACT0 + m]) = (0.0, 5.0);
        (lo[NX + m], hi[NX + m]) = (0.0, 5.0);
    }
    (lo, hi)
}

/// The one-node standing problem: min 1/16 Σ u² s.t. rows 10–49 of f(x, 0, u) = 0.
pub struct StandingProblem<'a, D: ImplicitDynamics> {
    dynamics: &'a D,
    lo: Vec<f64>,
    hi: Vec<f64>,
    structure: Vec<(usize, usize)>,
    /// For each structure entry: (is_control, index into the pattern's value array).
    source: Vec<(bool, usize)>,
    f: Vec<f64>,
    zero: Vec<f64>,
    jx: Vec<f64>,
    jxd: Vec<f64>,
    ju: Vec<f64>,
}

impl<'a, D: ImplicitDynamics> StandingProblem<'a, D> {
    pub fn new(dynamics: &'a D) -> Self {
        assert_eq!((dynamics.nx(), dynamics.nu()), (NX, NU), "standing problem needs the gait model layout");
        let pat = dynamics.pattern();
        let mut structure = Vec::new();
        let mut source = Vec::new();
        for (k, &(r, c)) in pat.x.iter().enumerate() {
            if r >= STANDING_FIRST_ROW {
                structure.push((r - STANDING_FIRST_ROW, c));
                source.push((false, k));
            }
        }
        for (k, &(r, c)) in pat.u.iter().enumerate() {
            if r >= STANDING_FIRST_ROW {
                structure.push((r - STANDING_FIRST_ROW, NX + c));
                source.push((true, k));
            }
        }
        let (lo, hi) = standing_bounds();
        Self {
            dynamics,
            lo,
            hi,
            structure,
            source,
            f: vec![0.0; NX],
            zero: vec![0.0; NX],
            jx: vec![0.0; pat.x.len()],
            jxd: vec![0.0; pat.xdot.len()],
            ju: vec![0.0; pat.u.len()],
        }
    }
}

impl<D: ImplicitDynamics> Nlp for StandingProblem<'_, D> {
    fn num_variables(&self) -> usize {
        NX + NU
    }
    fn num_constraints(&self) -> usize {
        NX - STANDING_FIRST_ROW
    }
    fn bounds(&self, xl: &mut [f64], xu: &mut [f64]) {
        xl.copy_from_slice(&self.lo);
        xu.copy_from_slice(&self.hi);
    }
    fn constraint_bounds(&self, gl: &mut [f64], gu: &mut [f64]) {
        gl.fill(0.0);
        gu.fill(0.0);
    }
    fn initial_point(&self, x: &mut [f64]) {
        x.fill(0.0);
    }
    fn objective(&mut self, z: &[f64]) -> f64 {
        z[NX..].iter().map(|u| u * u).sum::<f64>() / NU as f64
    }
    fn gradient(&mut self, z: &[f64], g: &mut [f64]) {
        g.fill(0.0);
        for m in 0..NU {
            g[NX + m] = 2.0 * z[NX + m] / NU as f64;
        }
    }
    fn constraints(&mut self, z: &[f64], g: &mut [f64]) {
        self.dynamics.eval(&z[..NX], &self.zero, &z[NX..], &mut self.f, None);
        g.copy_from_slice(&self.f[STANDING_FIRST_ROW..]);
    }
    fn jacobian_structure(&self) -> &[(usize, usize)] {
        &self.structure
    }
    fn jacobian_values(&mut self, z: &[f64], vals: &mut [f64]) {
        let jac = crate::model::DynJacobian { x: &mut self.jx[..], xdot: &mut self.jxd[..], u: &mut self.ju[..] };
        self.dynamics.eval(&z[..NX], &self.zero, &z[NX..], &mut self.f, Some(jac));
        for (v, &(is_u, k)) in vals.iter_mut().zip(&self.source) {
            *v = if is_u { self.ju[k] } else { self.jx[k] };
        }
    }
}

/// Total vertical GRF [BW] at x (sum of the GRF_y outputs).
pub fn vertical_grf<D: ImplicitDynamics>(dynamics: &D, x: &[f64]) -> f64 {
    let mut y = vec![0.0; dynamics.n_outputs()];
    dynamics.outputs_at(x, &mut y, None);
    GRF_Y_OUTPUTS.iter().map(|&k| y[k]).sum()
}

/// Set `pelvis_ty` so that the total vertical GRF equals `target` BW (bisection;
/// the contact force decreases monotonically with height). MODEL.md 8.9, finding 2
/// asks for the lowest contact point ~5 mm below ground; matching the body weight
/// is the same idea expressed through the trait's outputs (no kinematics needed).
pub fn set_height_for_grf<D: ImplicitDynamics>(dynamics: &D, x: &mut [f64], target: f64) {
    let (mut lo, mut hi) = (0.5, 1.5);
    for _ in 0..60 {
        x[PELVIS_TY] = 0.5 * (lo + hi);
        if vertical_grf(dynamics, x) > target {
            lo = x[PELVIS_TY];
        } else {
            hi = x[PELVIS_TY];
        }
    }
    x[PELVIS_TY] = 0.5 * (lo + hi);
}

/// CE lengths in static equilibrium (contraction residual rows 18–33 = 0 with
/// L̃̇ = 0), by Newton per muscle on its own L̃ (MODEL.md 8.9, finding 2).
pub fn equilibrate_ce_lengths<D: ImplicitDynamics>(dynamics: &D, x: &mut [f64], u: &[f64]) {
    let pat = dynamics.pattern();
    let diag: Vec<Option<usize>> =
        (0..NU).map(|m| pat.x.iter().position(|&(r, c)| r == CE0 + m && c == CE0 + m)).collect();
    let zero = vec![0.0; NX];
    let mut f = vec![0.0; NX];
    let (mut jx, mut jxd, mut ju) = (vec![0.0; pat.x.len()], vec![0.0; pat.xdot.len()], vec![0.0; pat.u.len()]);
    for _ in 0..50 {
        let jac = crate::model::DynJacobian { x: &mut jx[..], xdot: &mut jxd[..], u: &mut ju[..] };
        dynamics.eval(x, &zero, u, &mut f, Some(jac));
        let mut worst: f64 = 0.0;
        for m in 0..NU {
            let r = f[CE0 + m];
            worst = worst.max(r.abs());
            if let Some(d) = diag[m].map(|k| jx[k]).filter(|d| d.abs() > 1e-12) {
                // Damped step: the force-length curves are steep far from L_opt.
                x[CE0 + m] = (x[CE0 + m] - (r / d).clamp(-0.2, 0.2)).clamp(-0.9, 2.9);
            }
        }
        if worst < 1e-10 {
            break;
        }
    }
}

/// Options of the standing solve.
#[derive(Debug, Clone)]
pub struct StandingOptions {
    /// Seeds of the restarts; the first solve (seed index 0) starts from the exact
    /// neutral pose, the others perturb the joint angles by up to `perturbation` rad.
    pub seeds: Vec<u64>,
    pub perturbation: f64,
    /// Initial excitation and activation (MODEL.md 8.9: 0.05).
    pub activation: f64,
    /// IPOPT options (MODEL.md 8.9: tol 1e-7, constr_viol_tol 1e-6).
    pub solver: SolverOptions,
}

impl Default for StandingOptions {
    fn default() -> Self {
        Self {
            seeds: (0..6).collect(),
            perturbation: 0.1,
            activation: 0.05,
            solver: SolverOptions { tol: 1e-7, constr_viol_tol: 1e-6, max_iter: 3000, ..SolverOptions::default() },
        }
    }
}

/// A standing solution: state, controls, solver record and whether it passed the
/// caller's posture criterion (e.g. "not on its toes").
#[derive(Debug, Clone)]
pub struct StandingSolution {
    pub x: Vec<f64>,
    pub u: Vec<f64>,
    pub report: SolveReport,
    pub accepted: bool,
    /// Seed of the restart that produced it.
    pub seed: u64,
    /// Number of solves run.
    pub attempts: usize,
}

/// Height of the lowest contact point at a state [m].
pub type ContactHeightFn<'h> = &'h dyn Fn(&[f64]) -> f64;
/// Acceptance test of a standing posture (x, u).
pub type PostureFn<'h> = &'h dyn Fn(&[f64], &[f64]) -> bool;

/// Model-specific callbacks of the standing solve (the trait [`ImplicitDynamics`]
/// knows no contact geometry).
#[derive(Default, Clone, Copy)]
pub struct StandingHooks<'h> {
    /// Height y_c of the lowest contact point at state x [m]. When given, the start
    /// puts it 5 mm below ground (MODEL.md 8.9, finding 2); otherwise `pelvis_ty` is
    /// chosen so that the vertical GRF equals body weight.
    pub lowest_contact: Option<ContactHeightFn<'h>>,
    /// Posture criterion on a converged (x, u), e.g. "not on its toes" (every contact
    /// point carries ≥ 5 % of the largest point force). `None` accepts everything.
    pub accept: Option<PostureFn<'h>>,
}

/// Depth of the lowest contact point below ground in the standing start [m].
pub const STANDING_START_DEPTH: f64 = 0.005;

/// The standing start point of one restart (MODEL.md 8.9, finding 2): near-neutral
/// pose (exactly neutral for the first seed, joint angles perturbed by up to
/// `opts.perturbation` for the others), lowest contact point 5 mm below ground,
/// a = u = 0.05, CE lengths in static equilibrium.
pub fn standing_start<D: ImplicitDynamics>(
    dynamics: &D,
    seed: u64,
    opts: &StandingOptions,
    hooks: &StandingHooks<'_>,
) -> Vec<f64> {
    let mut z = vec![0.0; NX + NU];
    if seed != opts.seeds.first().copied().unwrap_or(0) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for v in &mut z[2..NQ] {
            *v = opts.perturbation * rng.random_range(-1.0..1.0);
        }
        // Knees extend at most to 0 in the running bounds; keep the start flexed.
        z[4] = -z[4].abs();
        z[7] = -z[7].abs();
    }
    for m in 0..NU {
        z[ACT0 + m] = opts.activation;
        z[NX + m] = opts.activation;
        z[CE0 + m] = 1.0;
    }
    let (x, u) = z.split_at_mut(NX);
    match hooks.lowest_contact {
        Some(lowest) => {
            x[PELVIS_TY] = 1.0;
            // y_c moves one-to-one with pelvis_ty.
            x[PELVIS_TY] -= lowest(x) + STANDING_START_DEPTH;
        }
        None => set_height_for_grf(dynamics, x, 1.0),
    }
    equilibrate_ce_lengths(dynamics, x, u);
    z
}

/// Solve the standing problem with seeded restarts: stop at the first converged
/// solution that `accept` approves; otherwise return the best converged one
/// (lowest objective) with `accepted = false`.
pub fn solve_standing<D: ImplicitDynamics>(
    dynamics: &D,
    opts: &StandingOptions,
    hooks: &StandingHooks<'_>,
) -> Result<StandingSolution, SolverError> {
    let mut best: Option<StandingSolution> = None;
    let mut attempts = 0;
    for &seed in &opts.seeds {
        let z0 = standing_start(dynamics, seed, opts, hooks);
        let mut p = StandingProblem::new(dynamics);
        let r = solve(&mut p, &z0, None, &opts.solver)?;
        attempts += 1;
        if !r.status.is_success() {
            continue;
        }
        let (x, u) = (r.x[..NX].to_vec(), r.x[NX..].to_vec());
        let accepted = hooks.accept.is_none_or(|f| f(&x, &u));
        let better = best.as_ref().is_none_or(|b| r.objective < b.report.objective);
        if accepted || better {
            best = Some(StandingSolution { x, u, report: r, accepted, seed, attempts });
        }
        if accepted {
            break;
        }
    }
    match best {
        Some(mut b) => {
            b.attempts = attempts;
            Ok(b)
        }
        None => {
            // No restart converged: return the last attempt so the caller can inspect it.
            let z0 = standing_start(dynamics, opts.seeds.first().copied().unwrap_or(0), opts, hooks);
            let mut p = StandingProblem::new(dynamics);
            let r = solve(&mut p, &z0, None, &opts.solver)?;
            Ok(StandingSolution {
                x: r.x[..NX].to_vec(),
                u: r.x[NX..].to_vec(),
                report: r,
                accepted: false,
                seed: 0,
                attempts: attempts + 1,
            })
        }
    }
}

/// How the running guess is built from the standing solution (MODEL.md 8.9 (b)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunningGuessOptions {
    /// Half-cycle duration T of the guess [s]. The tracking files carry no time
    /// base; ~0.33 s is a typical half stride at 3.5 m/s.
    pub duration: f64,
    /// Take the tracked joint angles (State signals) instead of the standing pose.
    pub angles_from_tracking: bool,
}

impl Default for RunningGuessOptions {
    fn default() -> Self {
        Self { duration: 0.33, angles_from_tracking: true }
    }
}

/// Vertical GRF [BW] at which a flight node of the running guess is placed at the latest.
const FLIGHT_GRF_BW: f64 = 0.02;

/// Running guess for the gait model (MODEL.md 8.9 (b)): standing state and
/// controls at every node, `pelvis_tx` = v·t_i, optionally the tracked joint
/// angles; `pelvis_ty` per node such that the vertical GRF equals the tracked
/// one at nodes where the data show stance (> 0.05 BW), linearly interpolated
/// (periodically) across the flight nodes, so the feet neither float nor sink
/// deep into the ground (the cubic law gives ~1e8 N at 0.45 m, MODEL.md 8.9);
/// velocities by backward differences (consistent with the backward Euler rows
/// 0–8); and x_N = Π_x x_0 + vT e_x, u_N = Π_u u_0, so that the guess satisfies
/// the periodicity rows exactly. Uses the default bounds and mirror symmetry.
pub fn running_guess<D: ImplicitDynamics>(
    dynamics: &D,
    standing_x: &[f64],
    standing_u: &[f64],
    tracking: &TrackingData,
    spec: &ProblemSpec,
    opts: &RunningGuessOptions,
) -> Trajectory {
    let sym = Symmetry::gait();
    let bounds = super::collocation::gait_bounds();
    let (n, speed) = (spec.n_intervals, spec.speed);
    let t = opts.duration.clamp(bounds.t_lower, bounds.t_upper);
    let h = t / n as f64;
    let mut x: Vec<Vec<f64>> = (0..=n).map(|_| standing_x.to_vec()).collect();
    let u: Vec<Vec<f64>> = (0..=n)
        .map(|i| if i == n { sym.control_perm.iter().map(|&k| standing_u[k]).collect() } else { standing_u.to_vec() })
        .collect();
    if opts.angles_from_tracking {
        for s in &tracking.signals {
            if let SignalKind::State(k) = s.kind {
                for (i, xi) in x.iter_mut().enumerate().take(n) {
                    xi[k] = s.mean[i];
                }
            }
        }
    }
    // Pelvis height from the tracked vertical GRF.
    let grf_target: Vec<f64> = (0..n)
        .map(|i| {
            tracking
                .signals
                .iter()
                .filter(|s| matches!(s.kind, SignalKind::Output(k) if GRF_Y_OUTPUTS.contains(&k)))
                .map(|s| s.mean[i])
                .sum()
        })
        .collect();
    let stance: Vec<usize> = (0..n).filter(|&i| grf_target[i] > 0.05).collect();
    if !stance.is_empty() {
        let mut probe = vec![0.0; NX];
        for &i in &stance {
            probe.copy_from_slice(&x[i]);
            probe[NQ..2 * NQ].fill(0.0);
            set_height_for_grf(dynamics, &mut probe, grf_target[i]);
            x[i][PELVIS_TY] = probe[PELVIS_TY];
        }
        // Periodic linear interpolation between consecutive stance nodes
        // (pelvis_ty is unchanged by the mirror, so node i + n continues node i),
        // but never so low that a foot presses into the ground at a flight node:
        // there the height at which the feet carry 0.02 BW is a lower limit.
        for (k, &a) in stance.iter().enumerate() {
            let b = stance[(k + 1) % stance.len()];
            let gap = if b > a { b - a } else { b + n - a };
            let (ya, yb) = (x[a][PELVIS_TY], x[b][PELVIS_TY]);
            for j in 1..gap {
                let i = (a + j) % n;
                let w = j as f64 / gap as f64;
                probe.copy_from_slice(&x[i]);
                probe[NQ..2 * NQ].fill(0.0);
                set_height_for_grf(dynamics, &mut probe, FLIGHT_GRF_BW);
                x[i][PELVIS_TY] = (ya + w * (yb - ya)).max(probe[PELVIS_TY]);
            }
        }
    }
    for (i, xi) in x.iter_mut().enumerate().take(n) {
        if let Some(tr) = sym.translated {
            xi[tr] = speed * h * i as f64;
        }
    }
    // Node N: mirror of node 0, translated.
    let xn: Vec<f64> = sym.state_perm.iter().map(|&k| x[0][k]).collect();
    x[n] = xn;
    if let Some(tr) = sym.translated {
        x[n][tr] = x[0][tr] + speed * t;
    }
    // q̇_i = (q_i − q_{i−1})/h for i ≥ 1.
    for i in (1..=n).rev() {
        for k in 0..NQ {
            x[i][NQ + k] = (x[i][k] - x[i - 1][k]) / h;
        }
    }
    // x_0 = Π_x x_N on the velocity block (Π_x is an involution, MODEL.md 3.7).
    for k in NQ..2 * NQ {
        x[0][k] = x[n][sym.state_perm[k]];
    }
    // Keep the guess inside the bounds (IPOPT would push it anyway).
    for xi in &mut x {
        for (k, v) in xi.iter_mut().enumerate() {
            *v = v.clamp(bounds.x_lower[k], bounds.x_upper[k]);
        }
    }
    Trajectory { x, u, duration: t }
}
