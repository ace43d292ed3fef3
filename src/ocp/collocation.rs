//! The discretised running problem (MODEL.md 8.2–8.7) as an [`Nlp`] for any
//! [`ImplicitDynamics`].
//!
//! * Backward Euler dynamics (MODEL.md 8.2): for i = 0…N−1,
//!   f(x_{i+1}, (x_{i+1}−x_i)/h, u_{i+1}) = 0 with h = T/N.
//! * Periodicity with mirror symmetry (MODEL.md 8.5, P Eq. 6):
//!   x_N − Π_x x_0 − vT e_x = 0 and u_N − Π_u u_0 = 0.
//! * Objective (MODEL.md 8.3): J = W E_eff + E_trk + w_reg E_reg.
//! * Bounds (MODEL.md 8.6): per-state and per-control boxes, T box, selected
//!   states fixed at node 0 (`pelvis_tx` = 0).
//!
//! The Jacobian structure is computed once in [`Collocation::new`] from the
//! dynamics pattern; value fills only add into preallocated slots.

use std::collections::HashMap;

use anyhow::{bail, ensure};

use super::hessian::{CollocationHessian, LagrangianPoint, ObjectiveWeights};
use super::layout::{Layout, Trajectory};
use super::solver::Nlp;
use super::tracking::{SignalKind, TrackingData};
use crate::model::params::{X_ACT, X_LCE, X_QDOT};
use crate::model::symmetry::{CONTROL_MIRROR, STATE_MIRROR, TRANSLATED_STATE};
use crate::model::{DynJacobian, ImplicitDynamics, NU, NX};

/// Left/right symmetry of the periodicity condition (MODEL.md 3.7, 8.5).
#[derive(Debug, Clone, PartialEq)]
pub struct Symmetry {
    /// (Π_x x)_k = x[state_perm[k]].
    pub state_perm: Vec<usize>,
    /// (Π_u u)_k = u[control_perm[k]].
    pub control_perm: Vec<usize>,
    /// The state translated by v·T over the half cycle (e_x), if any.
    pub translated: Option<usize>,
}

impl Symmetry {
    /// The gait model's mirror operators and `pelvis_tx` translation.
    pub fn gait() -> Self {
        Self {
            state_perm: STATE_MIRROR.to_vec(),
            control_perm: CONTROL_MIRROR.to_vec(),
            translated: Some(TRANSLATED_STATE),
        }
    }
    /// Plain periodicity x_N = x_0, u_N = u_0 (identity permutations).
    pub fn periodic(nx: usize, nu: usize) -> Self {
        Self { state_perm: (0..nx).collect(), control_perm: (0..nu).collect(), translated: None }
    }
}

/// Variable bounds (MODEL.md 8.6).
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    pub x_lower: Vec<f64>,
    pub x_upper: Vec<f64>,
    pub u_lower: Vec<f64>,
    pub u_upper: Vec<f64>,
    pub t_lower: f64,
    pub t_upper: f64,
    /// States fixed at node 0: (index, value).
    pub node0_fixed: Vec<(usize, f64)>,
}

/// The toolbox default bounds of MODEL.md 8.6 for the gait model (angles in rad).
pub fn gait_bounds() -> Bounds {
    let d = std::f64::consts::PI / 180.0;
    let mut xl = vec![0.0; NX];
    let mut xu = vec![0.0; NX];
    let q: [(f64, f64); 9] = [
        (-5.0, 7.0),
        (0.5, 2.0),
        (-std::f64::consts::PI, std::f64::consts::PI),
        (-90.0 * d, 160.0 * d),
        (-160.0 * d, 0.0),
        (-60.0 * d, 60.0 * d),
        (-90.0 * d, 160.0 * d),
        (-160.0 * d, 0.0),
        (-60.0 * d, 60.0 * d),
    ];
    for (k, &(l, u)) in q.iter().enumerate() {
        xl[k] = l;
        xu[k] = u;
        xl[X_QDOT + k] = -30.0;
        xu[X_QDOT + k] = 30.0;
    }
    for m in 0..16 {
        (xl[X_LCE + m], xu[X_LCE + m]) = (-1.0, 3.0);
        (xl[X_ACT + m], xu[X_ACT + m]) = (0.0, 5.0);
    }
    Bounds {
        x_lower: xl,
        x_upper: xu,
        u_lower: vec![0.0; NU],
        u_upper: vec![5.0; NU],
        t_lower: 0.2,
        t_upper: 2.0,
        node0_fixed: vec![(TRANSLATED_STATE, 0.0)],
    }
}

/// Problem constants of one solve.
#[derive(Debug, Clone, PartialEq)]
pub struct ProblemSpec {
    /// Number of collocation intervals N.
    pub n_intervals: usize,
    /// Prescribed average forward speed v [m/s] (a constant, see `layout`).
    pub speed: f64,
    /// Effort weight W (MODEL.md 8.1).
    pub effort_weight: f64,
    /// Regularisation weight w_reg (MODEL.md 8.3, [PROPOSAL] 1e-4).
    pub w_reg: f64,
}

impl Default for ProblemSpec {
    fn default() -> Self {
        Self { n_intervals: 100, speed: 3.5, effort_weight: 1.0, w_reg: 1e-4 }
    }
}

/// The terms of J (MODEL.md 8.3) at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectiveTerms {
    /// E_eff, mean cubed excitation over nodes 0…N−1.
    pub effort: f64,
    /// E_trk.
    pub tracking: f64,
    /// E_reg (unweighted).
    pub reg: f64,
    /// W.
    pub effort_weight: f64,
    /// w_reg.
    pub w_reg: f64,
}

impl ObjectiveTerms {
    pub fn weighted_effort(&self) -> f64 {
        self.effort_weight * self.effort
    }
    pub fn weighted_reg(&self) -> f64 {
        self.w_reg * self.reg
    }
    /// J = W E_eff + E_trk + w_reg E_reg.
    pub fn total(&self) -> f64 {
        self.weighted_effort() + self.tracking + self.weighted_reg()
    }
}

/// Where a Jacobian entry of one interval's block lives (relative to node i).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
enum Col {
    Prev(usize),
    Next(usize),
    NextU(usize),
    T,
}

/// The collocation NLP of MODEL.md 8.2–8.7.
pub struct Collocation<'a, D: ImplicitDynamics> {
    dynamics: &'a D,
    tracking: &'a TrackingData,
    spec: ProblemSpec,
    bounds: Bounds,
    sym: Symmetry,
    layout: Layout,
    initial: Vec<f64>,
    /// Nominal magnitudes per node variable (x then u) and of T for user scaling.
    nominal: Option<(Vec<f64>, f64)>,
    structure: Vec<(usize, usize)>,
    /// Slots (relative to the interval's first slot) of the dynamics pattern entries.
    slot_x: Vec<usize>,
    slot_xdot_next: Vec<usize>,
    slot_xdot_prev: Vec<usize>,
    slot_u: Vec<usize>,
    slot_t: Vec<Option<usize>>,
    per_interval: usize,
    /// Whether any tracked signal needs the dynamics outputs.
    uses_outputs: bool,
    /// Exact Hessian of the Lagrangian (`hessian.rs`), if the dynamics has second derivatives.
    hessian: Option<CollocationHessian>,
    // Scratch buffers (allocated once).
    f: Vec<f64>,
    xdot: Vec<f64>,
    jx: Vec<f64>,
    jxd: Vec<f64>,
    ju: Vec<f64>,
    y: Vec<f64>,
    dydx: Vec<f64>,
}

impl<'a, D: ImplicitDynamics> Collocation<'a, D> {
    /// Build the NLP. `tracking` must be given at the N nodes 0…N−1.
    pub fn new(
        dynamics: &'a D,
        tracking: &'a TrackingData,
        spec: ProblemSpec,
        bounds: Bounds,
        sym: Symmetry,
    ) -> anyhow::Result<Self> {
        let (nx, nu, n) = (dynamics.nx(), dynamics.nu(), spec.n_intervals);
        ensure!(n >= 2, "need at least 2 collocation intervals, got {n}");
        ensure!(bounds.x_lower.len() == nx && bounds.x_upper.len() == nx, "state bounds must have length {nx}");
        ensure!(bounds.u_lower.len() == nu && bounds.u_upper.len() == nu, "control bounds must have length {nu}");
        ensure!(sym.state_perm.len() == nx && sym.control_perm.len() == nu, "symmetry permutations have wrong length");
        ensure!(sym.state_perm.iter().all(|&k| k < nx) && sym.control_perm.iter().all(|&k| k < nu), "bad permutation");
        tracking.validate(n)?;
        let n_out = dynamics.n_outputs();
        for s in &tracking.signals {
            match s.kind {
                SignalKind::State(k) if k >= nx => bail!("signal {}: state index {k} ≥ nx = {nx}", s.name),
                SignalKind::Output(k) if k >= n_out => bail!("signal {}: output {k} ≥ n_outputs = {n_out}", s.name),
                _ => {}
            }
        }
        let layout = Layout::new(nx, nu, n);
        let pat = dynamics.pattern();

        // One interval's block: union of the pattern entries mapped to columns of
        // x_i (from ẋ), x_{i+1} (from x and ẋ), u_{i+1}, and T (rows with any ẋ entry).
        let mut tmpl: Vec<(usize, Col)> = Vec::new();
        let mut index: HashMap<(usize, Col), usize> = HashMap::new();
        let mut slot = |r: usize, c: Col, tmpl: &mut Vec<(usize, Col)>| -> usize {
            *index.entry((r, c)).or_insert_with(|| {
                tmpl.push((r, c));
                tmpl.len() - 1
            })
        };
        let slot_x: Vec<usize> = pat.x.iter().map(|&(r, c)| slot(r, Col::Next(c), &mut tmpl)).collect();
        let slot_xdot_next: Vec<usize> = pat.xdot.iter().map(|&(r, c)| slot(r, Col::Next(c), &mut tmpl)).collect();
        let slot_xdot_prev: Vec<usize> = pat.xdot.iter().map(|&(r, c)| slot(r, Col::Prev(c), &mut tmpl)).collect();
        let slot_u: Vec<usize> = pat.u.iter().map(|&(r, c)| slot(r, Col::NextU(c), &mut tmpl)).collect();
        let mut slot_t = vec![None; nx];
        for &(r, _) in &pat.xdot {
            if slot_t[r].is_none() {
                slot_t[r] = Some(slot(r, Col::T, &mut tmpl));
            }
        }
        let per_interval = tmpl.len();
        let mut structure = Vec::with_capacity(per_interval * n + 2 * (nx + nu) + 1);
        for i in 0..n {
            let row0 = layout.dyn_row(i);
            for &(r, c) in &tmpl {
                let col = match c {
                    Col::Prev(k) => layout.x(i) + k,
                    Col::Next(k) => layout.x(i + 1) + k,
                    Col::NextU(k) => layout.u(i + 1) + k,
                    Col::T => layout.t(),
                };
                structure.push((row0 + r, col));
            }
        }
        // Periodicity: +1 at x_N[k], −1 at x_0[π(k)], −v at T for the translated state.
        for k in 0..nx {
            let r = layout.per_x_row() + k;
            structure.push((r, layout.x(n) + k));
            structure.push((r, layout.x(0) + sym.state_perm[k]));
            if sym.translated == Some(k) {
                structure.push((r, layout.t()));
            }
        }
        for k in 0..nu {
            let r = layout.per_u_row() + k;
            structure.push((r, layout.u(n) + k));
            structure.push((r, layout.u(0) + sym.control_perm[k]));
        }
        let uses_outputs = tracking.signals.iter().any(|s| matches!(s.kind, SignalKind::Output(_)));
        Ok(Self {
            dynamics,
            tracking,
            spec,
            bounds,
            sym,
            layout,
            initial: vec![0.0; layout.num_variables()],
            nominal: None,
            structure,
            slot_x,
            slot_xdot_next,
            slot_xdot_prev,
            slot_u,
            slot_t,
            per_interval,
            uses_outputs,
            hessian: CollocationHessian::new(dynamics, layout, tracking),
            f: vec![0.0; nx],
            xdot: vec![0.0; nx],
            jx: vec![0.0; pat.x.len()],
            jxd: vec![0.0; pat.xdot.len()],
            ju: vec![0.0; pat.u.len()],
            y: vec![0.0; n_out],
            dydx: vec![0.0; n_out * nx],
        })
    }

    pub fn layout(&self) -> Layout {
        self.layout
    }
    pub fn spec(&self) -> &ProblemSpec {
        &self.spec
    }
    /// Change W (continuation) without rebuilding the structure.
    pub fn set_effort_weight(&mut self, w: f64) {
        self.spec.effort_weight = w;
    }
    /// The dynamics the problem was built with.
    pub fn dynamics(&self) -> &'a D {
        self.dynamics
    }

    /// ∂E_trk/∂y_k and ∂²E_trk/∂y_k² (overwritten, length n_outputs) at node i < N
    /// for the outputs y = y(x_i): E_trk = 1/(n_s N) Σ (y_k − m_{k,i})²/σ²_{k,i} over
    /// the output signals (MODEL.md 8.3); zero for outputs that are not tracked.
    pub fn tracking_output_weights(&self, i: usize, y: &[f64], first: &mut [f64], second: &mut [f64]) {
        first.fill(0.0);
        second.fill(0.0);
        let ns = self.tracking.n_signals();
        if ns == 0 {
            return;
        }
        let ct = 1.0 / (ns as f64 * self.layout.n_intervals as f64);
        for s in &self.tracking.signals {
            if let SignalKind::Output(k) = s.kind {
                first[k] += ct * 2.0 * (y[k] - s.mean[i]) / s.var[i];
                second[k] += ct * 2.0 / s.var[i];
            }
        }
    }

    /// Set the initial point reported by [`Nlp::initial_point`].
    pub fn set_initial(&mut self, z: &[f64]) {
        self.initial.copy_from_slice(z);
    }
    /// Nominal-range variable scaling (used with `SolverOptions::user_scaling`):
    /// IPOPT then works with z_k / nominal_k. `node` has nx + nu entries (x then u).
    /// Without it, [`Nlp::variable_scaling`] declines and IPOPT uses its default
    /// gradient-based scaling.
    pub fn set_nominal_scaling(&mut self, node: Vec<f64>, t_nominal: f64) {
        assert_eq!(node.len(), self.layout.node_len());
        self.nominal = Some((node, t_nominal));
    }
    /// Set the initial point from a trajectory.
    pub fn set_initial_trajectory(&mut self, tr: &Trajectory) {
        self.initial = tr.pack(&self.layout);
    }

    /// Evaluate the terms of J at z.
    pub fn objective_terms(&mut self, z: &[f64]) -> ObjectiveTerms {
        self.objective_impl(z, None)
    }

    /// The objective and, when `grad` is given, its gradient (overwritten).
    fn objective_impl(&mut self, z: &[f64], mut grad: Option<&mut [f64]>) -> ObjectiveTerms {
        let l = self.layout;
        let (nx, nu, n) = (l.nx, l.nu, l.n_intervals);
        let nf = n as f64;
        let t = z[l.t()];
        let h = t / nf;
        if let Some(g) = grad.as_deref_mut() {
            g.fill(0.0);
        }
        // E_eff = 1/N Σ_{i<N} 1/nu Σ_m u_{m,i}^3 (MODEL.md 8.3).
        let ce = 1.0 / (nf * nu as f64);
        let mut effort = 0.0;
        for i in 0..n {
            let u = &z[l.u(i)..l.u(i) + nu];
            effort += ce * u.iter().map(|v| v * v * v).sum::<f64>();
            if let Some(g) = grad.as_deref_mut() {
                let w = self.spec.effort_weight;
                for (m, v) in u.iter().enumerate() {
                    g[l.u(i) + m] += w * ce * 3.0 * v * v;
                }
            }
        }
        // E_trk = 1/n_s Σ_j 1/N Σ_{i<N} (s_j(x_i) − m_{j,i})² / σ²_{j,i}.
        let ns = self.tracking.n_signals();
        let mut tracking = 0.0;
        if ns > 0 {
            let ct = 1.0 / (ns as f64 * nf);
            let n_out = self.y.len();
            for i in 0..n {
                let x = &z[l.x(i)..l.x(i) + nx];
                if self.uses_outputs {
                    let d = grad.is_some().then_some(&mut self.dydx[..]);
                    self.dynamics.outputs_at(x, &mut self.y, d);
                }
                for s in &self.tracking.signals {
                    let val = match s.kind {
                        SignalKind::State(k) => x[k],
                        SignalKind::Output(k) => self.y[k],
                    };
                    let e = val - s.mean[i];
                    tracking += ct * e * e / s.var[i];
                    if let Some(g) = grad.as_deref_mut() {
                        let de = ct * 2.0 * e / s.var[i];
                        match s.kind {
                            SignalKind::State(k) => g[l.x(i) + k] += de,
                            SignalKind::Output(k) => {
                                let row = &self.dydx[k * nx..(k + 1) * nx];
                                for (c, d) in row.iter().enumerate() {
                                    g[l.x(i) + c] += de * d;
                                }
                            }
                        }
                    }
                }
                debug_assert!(n_out == self.y.len());
            }
        }
        // E_reg = 1/(66N) Σ_{i<N} ‖(z_{i+1} − z_i)/h‖² over the node blocks (x_i, u_i).
        let nl = l.node_len();
        let cr = 1.0 / (nl as f64 * nf * h * h);
        let mut reg = 0.0;
        for i in 0..n {
            let (a, b) = (l.x(i), l.x(i + 1));
            for k in 0..nl {
                let d = z[b + k] - z[a + k];
                reg += cr * d * d;
                if let Some(g) = grad.as_deref_mut() {
                    let gd = self.spec.w_reg * cr * 2.0 * d;
                    g[b + k] += gd;
                    g[a + k] -= gd;
                }
            }
        }
        if let Some(g) = grad {
            // E_reg ∝ 1/h² = N²/T²  ⇒  ∂E_reg/∂T = −2 E_reg / T.
            g[l.t()] += self.spec.w_reg * (-2.0 * reg / t);
        }
        ObjectiveTerms { effort, tracking, reg, effort_weight: self.spec.effort_weight, w_reg: self.spec.w_reg }
    }

    /// Evaluate the dynamics residual of interval i into self.f, with Jacobian blocks if asked.
    fn eval_interval(&mut self, z: &[f64], i: usize, with_jac: bool) {
        let l = self.layout;
        let nx = l.nx;
        let h = z[l.t()] / l.n_intervals as f64;
        let (xp, xn) = (&z[l.x(i)..l.x(i) + nx], &z[l.x(i + 1)..l.x(i + 1) + nx]);
        for k in 0..nx {
            self.xdot[k] = (xn[k] - xp[k]) / h;
        }
        let un = &z[l.u(i + 1)..l.u(i + 1) + l.nu];
        let jac = with_jac.then(|| DynJacobian { x: &mut self.jx[..], xdot: &mut self.jxd[..], u: &mut self.ju[..] });
        self.dynamics.eval(xn, &self.xdot, un, &mut self.f, jac);
    }

    /// Max |residual| of the periodicity rows at z (diagnostic).
    pub fn periodicity_residual(&mut self, z: &[f64]) -> f64 {
        let l = self.layout;
        let mut g = vec![0.0; l.num_constraints()];
        self.constraints(z, &mut g);
        g[l.per_x_row()..].iter().fold(0.0, |a, v| a.max(v.abs()))
    }
}

impl<D: ImplicitDynamics> Nlp for Collocation<'_, D> {
    fn num_variables(&self) -> usize {
        self.layout.num_variables()
    }
    fn num_constraints(&self) -> usize {
        self.layout.num_constraints()
    }
    fn bounds(&self, xl: &mut [f64], xu: &mut [f64]) {
        let l = self.layout;
        let b = &self.bounds;
        for i in 0..l.n_nodes() {
            xl[l.x(i)..l.x(i) + l.nx].copy_from_slice(&b.x_lower);
            xu[l.x(i)..l.x(i) + l.nx].copy_from_slice(&b.x_upper);
            xl[l.u(i)..l.u(i) + l.nu].copy_from_slice(&b.u_lower);
            xu[l.u(i)..l.u(i) + l.nu].copy_from_slice(&b.u_upper);
        }
        for &(k, v) in &b.node0_fixed {
            xl[l.x(0) + k] = v;
            xu[l.x(0) + k] = v;
        }
        xl[l.t()] = b.t_lower;
        xu[l.t()] = b.t_upper;
    }
    fn constraint_bounds(&self, gl: &mut [f64], gu: &mut [f64]) {
        gl.fill(0.0);
        gu.fill(0.0);
    }
    fn initial_point(&self, x: &mut [f64]) {
        x.copy_from_slice(&self.initial);
    }
    fn objective(&mut self, z: &[f64]) -> f64 {
        self.objective_impl(z, None).total()
    }
    fn gradient(&mut self, z: &[f64], grad: &mut [f64]) {
        self.objective_impl(z, Some(grad));
    }
    fn constraints(&mut self, z: &[f64], g: &mut [f64]) {
        let l = self.layout;
        let nx = l.nx;
        for i in 0..l.n_intervals {
            self.eval_interval(z, i, false);
            g[l.dyn_row(i)..l.dyn_row(i) + nx].copy_from_slice(&self.f);
        }
        let (x0, xn) = (l.x(0), l.x(l.n_intervals));
        let t = z[l.t()];
        for k in 0..nx {
            let mut r = z[xn + k] - z[x0 + self.sym.state_perm[k]];
            if self.sym.translated == Some(k) {
                r -= self.spec.speed * t;
            }
            g[l.per_x_row() + k] = r;
        }
        let (u0, un) = (l.u(0), l.u(l.n_intervals));
        for k in 0..l.nu {
            g[l.per_u_row() + k] = z[un + k] - z[u0 + self.sym.control_perm[k]];
        }
    }
    fn jacobian_structure(&self) -> &[(usize, usize)] {
        &self.structure
    }
    fn hessian_structure(&self) -> Option<&[(usize, usize)]> {
        self.hessian.as_ref().map(|h| h.structure())
    }
    fn hessian_values(&mut self, z: &[f64], obj_factor: f64, lambda: &[f64], vals: &mut [f64]) -> bool {
        let Some(h) = self.hessian.as_mut() else { return false };
        let weights = ObjectiveWeights { effort_weight: self.spec.effort_weight, w_reg: self.spec.w_reg };
        let at = LagrangianPoint { z, sigma: obj_factor, lambda };
        h.fill(self.dynamics, self.layout, self.tracking, weights, at, vals);
        true
    }
    fn variable_scaling(&self, s: &mut [f64]) -> bool {
        let Some((node, t)) = &self.nominal else { return false };
        let l = self.layout;
        for i in 0..l.n_nodes() {
            for (k, v) in node.iter().enumerate() {
                s[l.x(i) + k] = 1.0 / v;
            }
        }
        s[l.t()] = 1.0 / t;
        true
    }
    fn jacobian_values(&mut self, z: &[f64], vals: &mut [f64]) {
        let l = self.layout;
        let n = l.n_intervals;
        let t = z[l.t()];
        let h = t / n as f64;
        let pat = self.dynamics.pattern();
        for i in 0..n {
            self.eval_interval(z, i, true);
            let base = i * self.per_interval;
            let v = &mut vals[base..base + self.per_interval];
            v.fill(0.0);
            // ∂/∂x_{i+1} = f_x + f_ẋ/h, ∂/∂x_i = −f_ẋ/h, ∂/∂u_{i+1} = f_u,
            // ∂/∂T = −f_ẋ (x_{i+1} − x_i)/(hT)   (MODEL.md 8.2).
            for (k, &s) in self.slot_x.iter().enumerate() {
                v[s] += self.jx[k];
            }
            let (xp, xn) = (l.x(i), l.x(i + 1));
            for (k, &(r, c)) in pat.xdot.iter().enumerate() {
                let d = self.jxd[k];
                v[self.slot_xdot_next[k]] += d / h;
                v[self.slot_xdot_prev[k]] -= d / h;
                if let Some(st) = self.slot_t[r] {
                    v[st] -= d * (z[xn + c] - z[xp + c]) / (h * t);
                }
            }
            for (k, &s) in self.slot_u.iter().enumerate() {
                v[s] += self.ju[k];
            }
        }
        let mut p = n * self.per_interval;
        for k in 0..l.nx {
            vals[p] = 1.0;
            vals[p + 1] = -1.0;
            p += 2;
            if self.sym.translated == Some(k) {
                vals[p] = -self.spec.speed;
                p += 1;
            }
        }
        for _ in 0..l.nu {
            vals[p] = 1.0;
            vals[p + 1] = -1.0;
            p += 2;
        }
    }
}
