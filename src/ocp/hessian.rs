//! Exact Hessian of the Lagrangian of the collocation NLP (MODEL.md 8.2–8.5, 8.8),
//! L = σ J(z) + Σ λ_r g_r(z), for dynamics that provide second derivatives
//! ([`ImplicitDynamics::hessian_pattern`]).
//!
//! Terms (lower triangle, one fixed structure built in [`CollocationHessian::new`]):
//!
//! * effort W E_eff: diagonal 6 W u_{m,i} / (nu N) on u_i, i = 0…N−1;
//! * tracking: per state signal 2/(n_s N σ²) on its diagonal; per output signal the
//!   Gauss–Newton part 2/(n_s N σ²) ∇y_k ∇y_kᵀ plus the output curvature
//!   ∇²(νᵀy) with ν_k = 2 e_k/(n_s N σ²);
//! * regularisation w_reg E_reg = w_reg N/(66 T²) Σ ‖z_{i+1} − z_i‖²: the difference
//!   Laplacian, and through 1/T² the cross terms ∂²/∂T∂z = −(2/T) ∂/∂z and
//!   ∂²/∂T² = 6 w_reg E_reg/T²;
//! * dynamics of interval i, φ = μᵀ f(x_{i+1}, ẋ, u_{i+1}) with ẋ = N (x_{i+1} − x_i)/T:
//!   the model Hessian H (in x, ẋ, u) through the chain rule, ∂ẋ/∂x_{i+1} = I/h,
//!   ∂ẋ/∂x_i = −I/h, ∂ẋ/∂T = t := −ẋ/T, plus the curvature of ẋ(T):
//!   ∂²ẋ/∂T² = 2ẋ/T², ∂²ẋ/∂T∂x_{i+1} = −I/(hT) = −∂²ẋ/∂T∂x_i, weighted by
//!   g = μᵀ ∂f/∂ẋ;
//! * periodicity rows: linear in z (v is a constant), no contribution.
//!
//! The row of T is stored dense (every node variable; E_reg alone couples T with
//! all of them). Value fills only add into preallocated slots.

use std::collections::HashMap;

use super::layout::Layout;
use super::tracking::{SignalKind, TrackingData};
use crate::model::{DynJacobian, ImplicitDynamics, OutputHessian};

/// Role of a model variable in interval i: x_{i+1}, x_i (through ẋ) or u_{i+1}.
#[derive(Clone, Copy)]
enum Role {
    Next(usize),
    Prev(usize),
    NextU(usize),
}

/// One contribution of a model Hessian entry to the NLP Hessian of an interval:
/// `mult · h^(−pow) · H_e`.
#[derive(Clone, Copy)]
struct DynTerm {
    e: usize,
    mult: f64,
    pow: usize,
}

/// Structure, slot tables and scratch buffers of the exact NLP Hessian.
pub struct CollocationHessian {
    structure: Vec<(usize, usize)>,
    /// Template of one interval's dynamics contributions and their slots per interval.
    terms: Vec<DynTerm>,
    dyn_slots: Vec<usize>,
    /// Slot of (T, j) for every variable j (j = T included).
    t_slot: Vec<usize>,
    /// Per node i < N: slots of (u_i m, u_i m).
    effort_slots: Vec<usize>,
    /// Per node i < N and per state signal: slot of its diagonal (same order as the signals).
    state_slots: Vec<usize>,
    /// Per node i < N: slots of the output pattern entries (x_i block).
    out_slots: Vec<usize>,
    /// Per interval i and node variable k: slots of (z_i k, z_i k), (z_{i+1} k, z_{i+1} k),
    /// (z_{i+1} k, z_i k).
    reg_slots: Vec<[usize; 3]>,
    // scratch
    hz: Vec<f64>,
    /// Per node i < N: ∇²_x (νᵀy) in `hessian_pattern().y` order.
    hy: Vec<f64>,
    f: Vec<f64>,
    xdot: Vec<f64>,
    jx: Vec<f64>,
    jxd: Vec<f64>,
    ju: Vec<f64>,
    s: Vec<f64>,
    gxd: Vec<f64>,
    y: Vec<f64>,
    /// Per node i < N: ∂y/∂x (n_outputs × nx), the output weights ν and the
    /// Gauss–Newton weights per output.
    dydx: Vec<f64>,
    nu: Vec<f64>,
    gn: Vec<f64>,
}

/// W and w_reg of the objective (MODEL.md 8.3).
#[derive(Debug, Clone, Copy)]
pub struct ObjectiveWeights {
    pub effort_weight: f64,
    pub w_reg: f64,
}

/// Where the Lagrangian's Hessian is evaluated: the variables z, the objective
/// factor σ and the constraint multipliers λ (IPOPT's arguments).
#[derive(Debug, Clone, Copy)]
pub struct LagrangianPoint<'a> {
    pub z: &'a [f64],
    pub sigma: f64,
    pub lambda: &'a [f64],
}

impl CollocationHessian {
    /// The structure for `dynamics` on `layout`, or `None` if the dynamics has no Hessian.
    pub fn new<D: ImplicitDynamics>(dynamics: &D, layout: Layout, tracking: &TrackingData) -> Option<Self> {
        let hp = dynamics.hessian_pattern()?;
        let (nx, nu, n) = (layout.nx, layout.nu, layout.n_intervals);
        let nl = layout.node_len();
        let nvar = layout.num_variables();
        let mut structure: Vec<(usize, usize)> = Vec::new();
        let mut index: HashMap<(usize, usize), usize> = HashMap::new();
        let mut slot = |a: usize, b: usize| -> usize {
            let key = if a >= b { (a, b) } else { (b, a) };
            *index.entry(key).or_insert_with(|| {
                structure.push(key);
                structure.len() - 1
            })
        };
        // T row, dense
        let t = layout.t();
        let t_slot: Vec<usize> = (0..nvar).map(|j| slot(t, j)).collect();
        // dynamics template
        let roles = |r: usize| -> Vec<(Role, f64, usize)> {
            if r < nx {
                vec![(Role::Next(r), 1.0, 0)]
            } else if r < 2 * nx {
                vec![(Role::Next(r - nx), 1.0, 1), (Role::Prev(r - nx), -1.0, 1)]
            } else {
                vec![(Role::NextU(r - 2 * nx), 1.0, 0)]
            }
        };
        let abs = |i: usize, ro: Role| match ro {
            Role::Next(k) => layout.x(i + 1) + k,
            Role::Prev(k) => layout.x(i) + k,
            Role::NextU(k) => layout.u(i + 1) + k,
        };
        let mut terms = Vec::new();
        let mut term_roles: Vec<(Role, Role)> = Vec::new();
        for (e, &(r, c)) in hp.z.iter().enumerate() {
            let (mr, mc) = (roles(r), roles(c));
            if r == c {
                for (i1, &(p, a, pa)) in mr.iter().enumerate() {
                    for &(q, b, pb) in &mr[..=i1] {
                        terms.push(DynTerm { e, mult: a * b, pow: pa + pb });
                        term_roles.push((p, q));
                    }
                }
            } else {
                for &(p, a, pa) in &mr {
                    for &(q, b, pb) in &mc {
                        // both orders of the symmetric pair land on a diagonal entry
                        let same = abs(0, p) == abs(0, q);
                        terms.push(DynTerm { e, mult: a * b * if same { 2.0 } else { 1.0 }, pow: pa + pb });
                        term_roles.push((p, q));
                    }
                }
            }
        }
        let mut dyn_slots = Vec::with_capacity(n * terms.len());
        for i in 0..n {
            for &(p, q) in &term_roles {
                dyn_slots.push(slot(abs(i, p), abs(i, q)));
            }
        }
        // objective
        let effort_slots: Vec<usize> = (0..n)
            .flat_map(|i| (0..nu).map(move |m| (i, m)))
            .map(|(i, m)| {
                let v = layout.u(i) + m;
                slot(v, v)
            })
            .collect();
        let mut state_slots = Vec::new();
        let mut out_slots = Vec::new();
        let uses_outputs = tracking.signals.iter().any(|s| matches!(s.kind, SignalKind::Output(_)));
        for i in 0..n {
            for s in &tracking.signals {
                if let SignalKind::State(k) = s.kind {
                    let v = layout.x(i) + k;
                    state_slots.push(slot(v, v));
                }
            }
            if uses_outputs {
                for &(r, c) in &hp.y {
                    out_slots.push(slot(layout.x(i) + r, layout.x(i) + c));
                }
            }
        }
        let mut reg_slots = Vec::with_capacity(n * nl);
        for i in 0..n {
            for k in 0..nl {
                let (a, b) = (layout.x(i) + k, layout.x(i + 1) + k);
                reg_slots.push([slot(a, a), slot(b, b), slot(b, a)]);
            }
        }
        let n_out = dynamics.n_outputs();
        let pat = dynamics.pattern();
        Some(Self {
            structure,
            terms,
            dyn_slots,
            t_slot,
            effort_slots,
            state_slots,
            out_slots,
            reg_slots,
            hz: vec![0.0; hp.z.len()],
            hy: vec![0.0; n * hp.y.len()],
            f: vec![0.0; nx],
            xdot: vec![0.0; nx],
            jx: vec![0.0; pat.x.len()],
            jxd: vec![0.0; pat.xdot.len()],
            ju: vec![0.0; pat.u.len()],
            s: vec![0.0; 2 * nx + nu],
            gxd: vec![0.0; nx],
            y: vec![0.0; n_out],
            dydx: vec![0.0; n * n_out * nx],
            nu: vec![0.0; n * n_out],
            gn: vec![0.0; n * n_out],
        })
    }

    /// Lower-triangle structure (row ≥ column), each pair once.
    pub fn structure(&self) -> &[(usize, usize)] {
        &self.structure
    }

    /// σ ∇²J + Σ λ ∇²g at `at` into `vals` (overwritten), in [`Self::structure`] order.
    pub fn fill<D: ImplicitDynamics>(
        &mut self,
        dynamics: &D,
        layout: Layout,
        tracking: &TrackingData,
        weights: ObjectiveWeights,
        at: LagrangianPoint<'_>,
        vals: &mut [f64],
    ) {
        let ObjectiveWeights { effort_weight, w_reg } = weights;
        let LagrangianPoint { z, sigma, lambda } = at;
        let hp = dynamics.hessian_pattern().expect("dynamics Hessian");
        let (nx, nu, n) = (layout.nx, layout.nu, layout.n_intervals);
        let nf = n as f64;
        let nl = layout.node_len();
        let t = z[layout.t()];
        let h = t / nf;
        let tt = self.t_slot[layout.t()];
        vals.fill(0.0);

        // The tracking term's output weights ν and Gauss–Newton weights per node i < N
        // come first: the dynamics row of interval i, evaluated at node i + 1, gives
        // that node's output Hessian from its own multibody pass (node 0 is in no
        // dynamics row and gets its own below). The values are added to `vals` in the
        // tracking loop, in the order they always were.
        let ns = tracking.n_signals();
        let tracks_outputs = ns > 0 && !self.out_slots.is_empty();
        let ct = if ns > 0 { sigma * 2.0 / (ns as f64 * nf) } else { 0.0 };
        let n_out = dynamics.n_outputs();
        let nyp = hp.y.len();
        if tracks_outputs {
            for i in 0..n {
                let x = &z[layout.x(i)..layout.x(i) + nx];
                let dydx = &mut self.dydx[i * n_out * nx..(i + 1) * n_out * nx];
                dynamics.outputs_at(x, &mut self.y, Some(dydx));
                let (nu_i, gn_i) = (&mut self.nu[i * n_out..(i + 1) * n_out], &mut self.gn[i * n_out..(i + 1) * n_out]);
                nu_i.fill(0.0);
                gn_i.fill(0.0);
                for s in &tracking.signals {
                    if let SignalKind::Output(k) = s.kind {
                        let c = ct / s.var[i];
                        gn_i[k] += c;
                        nu_i[k] += c * (self.y[k] - s.mean[i]);
                    }
                }
            }
        }

        // dynamics rows
        let hpow = [1.0, 1.0 / h, 1.0 / (h * h)];
        let nt = self.terms.len();
        for i in 0..n {
            let mu = &lambda[layout.dyn_row(i)..layout.dyn_row(i) + nx];
            let (xp, xn) = (&z[layout.x(i)..layout.x(i) + nx], &z[layout.x(i + 1)..layout.x(i + 1) + nx]);
            for k in 0..nx {
                self.xdot[k] = (xn[k] - xp[k]) / h;
            }
            let un = &z[layout.u(i + 1)..layout.u(i + 1) + nu];
            let jac = DynJacobian { x: &mut self.jx[..], xdot: &mut self.jxd[..], u: &mut self.ju[..] };
            dynamics.eval(xn, &self.xdot, un, &mut self.f, Some(jac));
            let node = i + 1;
            if tracks_outputs && node < n {
                let outputs = OutputHessian {
                    nu: &self.nu[node * n_out..(node + 1) * n_out],
                    vals: &mut self.hy[node * nyp..(node + 1) * nyp],
                };
                dynamics.residual_and_output_hessian(xn, &self.xdot, un, mu, &mut self.hz, outputs);
            } else {
                dynamics.residual_hessian(xn, &self.xdot, un, mu, &mut self.hz);
            }
            let slots = &self.dyn_slots[i * nt..(i + 1) * nt];
            for (term, &sl) in self.terms.iter().zip(slots) {
                vals[sl] += term.mult * hpow[term.pow] * self.hz[term.e];
            }
            // T row: g = μᵀ f_ẋ, s = H[:, ẋ] t with t = −ẋ/T
            self.gxd.fill(0.0);
            for (&(r, c), &d) in dynamics.pattern().xdot.iter().zip(&self.jxd) {
                self.gxd[c] += mu[r] * d;
            }
            self.s.fill(0.0);
            for (&(r, c), &v) in hp.z.iter().zip(&self.hz) {
                if (nx..2 * nx).contains(&c) {
                    self.s[r] += v * (-self.xdot[c - nx] / t);
                }
                if r != c && (nx..2 * nx).contains(&r) {
                    self.s[c] += v * (-self.xdot[r - nx] / t);
                }
            }
            let (a0, b0, w0) = (layout.x(i), layout.x(i + 1), layout.u(i + 1));
            let mut htt = 0.0;
            for k in 0..nx {
                let g = self.gxd[k] / (h * t);
                vals[self.t_slot[b0 + k]] += self.s[k] + self.s[nx + k] / h - g;
                vals[self.t_slot[a0 + k]] += -self.s[nx + k] / h + g;
                htt += -self.xdot[k] / t * self.s[nx + k] + self.gxd[k] * 2.0 * self.xdot[k] / (t * t);
            }
            for k in 0..nu {
                vals[self.t_slot[w0 + k]] += self.s[2 * nx + k];
            }
            vals[tt] += htt;
        }

        // effort
        let ce = sigma * effort_weight * 6.0 / (nf * nu as f64);
        for i in 0..n {
            for m in 0..nu {
                vals[self.effort_slots[i * nu + m]] += ce * z[layout.u(i) + m];
            }
        }

        // tracking
        if ns > 0 {
            let n_state = tracking.signals.iter().filter(|s| matches!(s.kind, SignalKind::State(_))).count();
            for i in 0..n {
                let mut js = 0;
                for s in &tracking.signals {
                    if let SignalKind::State(_) = s.kind {
                        vals[self.state_slots[i * n_state + js]] += ct / s.var[i];
                        js += 1;
                    }
                }
                if tracks_outputs {
                    let (hy, nu_i) = (&mut self.hy[i * nyp..(i + 1) * nyp], &self.nu[i * n_out..(i + 1) * n_out]);
                    if i == 0 {
                        dynamics.output_hessian(&z[layout.x(0)..layout.x(0) + nx], nu_i, hy);
                    }
                    let gn_i = &self.gn[i * n_out..(i + 1) * n_out];
                    let dydx = &self.dydx[i * n_out * nx..(i + 1) * n_out * nx];
                    let slots = &self.out_slots[i * nyp..(i + 1) * nyp];
                    for (e, (&(r, c), &sl)) in hp.y.iter().zip(slots).enumerate() {
                        let mut v = hy[e];
                        for (k, &w) in gn_i.iter().enumerate() {
                            if w != 0.0 {
                                v += w * dydx[k * nx + r] * dydx[k * nx + c];
                            }
                        }
                        vals[sl] += v;
                    }
                }
            }
        }

        // regularisation: c0 Σ d², c0 = w_reg N/(nl T²)
        let c0 = sigma * w_reg * nf / (nl as f64 * t * t);
        let mut sum_d2 = 0.0;
        for i in 0..n {
            let (a, b) = (layout.x(i), layout.x(i + 1));
            for k in 0..nl {
                let d = z[b + k] - z[a + k];
                sum_d2 += d * d;
                let [sa, sb, sba] = self.reg_slots[i * nl + k];
                vals[sa] += 2.0 * c0;
                vals[sb] += 2.0 * c0;
                vals[sba] -= 2.0 * c0;
                let g = -4.0 * c0 * d / t;
                vals[self.t_slot[b + k]] += g;
                vals[self.t_slot[a + k]] -= g;
            }
        }
        vals[tt] += 6.0 * c0 * sum_d2 / (t * t);
    }
}
