//! Derivatives of the model with respect to the midsole parameters p of P Eq. 1
//! (α1, α2, α3, β of the rearfoot, then of the forefoot; MODEL.md 6.4), for the
//! parametric sensitivities of an optimal solution (`ocp::sensitivity`).
//!
//! The vertical contact force of P Eq. 1, F_y = α1 δ + α2 δ² + α3 δ³ + β δ δ̇, is
//! linear in p, and so is the friction force of P Eq. 5 (F_x = −ζ F_y g(ẋ_c)). The
//! residual enters them only through −J_cᵀF_c in the equations of motion
//! (MODEL.md 4.4), so ∂f/∂p_k is exactly the contact part of the residual with the
//! law e_k (parameter k equal to one, all others zero). It is evaluated by the
//! multibody code itself on a massless, gravity- and drag-free copy of the body with
//! that law (no separate implementation of the contact moments), in dual numbers
//! seeded in (q, q̇), which gives ∂²f/∂p_k∂x exactly. The GRF outputs (in BW) are
//! linear in p for the same reason. p does not enter the muscles, nor ẋ or u terms.

use super::dual::{Dual, Real};
use super::dynamics::Model;
use super::layout::{EOM_SCALE, N_OUTPUTS};
use super::multibody::{Effects, Multibody};
use super::params::{NQ, NX, SegmentParams};
use super::{ParameterPartials, ParametricDynamics};
use crate::contact::Eq1Params;

type D18 = Dual<18>;

/// Number of midsole parameters.
pub const N_CONTACT_PARAMS: usize = 8;

/// Names of the midsole parameters in vector order (rearfoot, then forefoot).
pub const CONTACT_PARAM_NAMES: [&str; N_CONTACT_PARAMS] =
    ["rf_alpha1", "rf_alpha2", "rf_alpha3", "rf_beta", "ff_alpha1", "ff_alpha2", "ff_alpha3", "ff_beta"];

/// The parameters of [`CONTACT_PARAM_NAMES`] as P Eq. 1 writes them, for reports.
pub const CONTACT_PARAM_LABELS: [&str; N_CONTACT_PARAMS] = [
    "rearfoot α1",
    "rearfoot α2",
    "rearfoot α3",
    "rearfoot β",
    "forefoot α1",
    "forefoot α2",
    "forefoot α3",
    "forefoot β",
];

/// The (RF, FF) parameters as one vector in [`CONTACT_PARAM_NAMES`] order.
pub fn contact_vector(rf: &Eq1Params, ff: &Eq1Params) -> [f64; N_CONTACT_PARAMS] {
    let (a, b) = (rf.as_array(), ff.as_array());
    std::array::from_fn(|k| if k < 4 { a[k] } else { b[k - 4] })
}

/// The (RF, FF) parameters of a vector in [`CONTACT_PARAM_NAMES`] order.
pub fn contact_pair(p: &[f64]) -> (Eq1Params, Eq1Params) {
    assert_eq!(p.len(), N_CONTACT_PARAMS, "midsole parameter vector");
    (Eq1Params::from_array([p[0], p[1], p[2], p[3]]), Eq1Params::from_array([p[4], p[5], p[6], p[7]]))
}

impl Model {
    /// The same runner with the midsole parameters `p` ([`CONTACT_PARAM_NAMES`] order).
    pub fn with_contact_vector(&self, p: &[f64]) -> Model {
        let mut params = self.params.clone();
        (params.contact.rf, params.contact.ff) = contact_pair(p);
        Model::new(params)
    }

    /// The body whose multibody residual is ∂r/∂p_k (module documentation): no
    /// mass, inertia, gravity or drag, and the contact law e_k.
    fn unit_law_body(&self, k: usize) -> Multibody {
        let massless = |s: SegmentParams| SegmentParams { mass: 0.0, inertia: 0.0, ..s };
        let mut mb = self.mb;
        for s in [&mut mb.hat, &mut mb.thigh, &mut mb.shank, &mut mb.foot] {
            *s = massless(*s);
        }
        mb.gravity = 0.0;
        mb.air_drag = 0.0;
        let mut unit = [0.0; N_CONTACT_PARAMS];
        unit[k] = 1.0;
        (mb.contact.rf, mb.contact.ff) = contact_pair(&unit);
        mb
    }
}

impl ParametricDynamics for Model {
    fn n_params(&self) -> usize {
        N_CONTACT_PARAMS
    }

    fn param_values(&self) -> Vec<f64> {
        contact_vector(&self.params.contact.rf, &self.params.contact.ff).to_vec()
    }

    fn parameter_partials(&self, x: &[f64], k: usize, out: &mut ParameterPartials) {
        assert!(x.len() == NX && k < N_CONTACT_PARAMS, "parameter_partials: wrong lengths");
        let mb = self.unit_law_body(k);
        let q: [D18; NQ] = std::array::from_fn(|j| D18::var(x[j], j));
        let qd: [D18; NQ] = std::array::from_fn(|j| D18::var(x[NQ + j], NQ + j));
        let qdd = [D18::cst(0.0); NQ];
        let only_contact = Effects { gravity: false, contact: true, drag: false };
        let (r, c) = mb.residual(&q, &qd, &qdd, only_contact);
        out.clear();
        for j in 0..NQ {
            let row = NQ + j;
            out.f[row] = r[j].v * EOM_SCALE;
            for (d, v) in out.f_x[row * NX..row * NX + 2 * NQ].iter_mut().zip(&r[j].d) {
                *d = v * EOM_SCALE;
            }
        }
        // GRF per foot in BW, as `ImplicitDynamics::outputs_at`.
        let inv = 1.0 / self.body_weight();
        for s in 0..2 {
            for a in 0..2 {
                let row = 2 * s + a;
                let g = (c[2 * s].f[a] + c[2 * s + 1].f[a]) * inv;
                out.y[row] = g.v;
                out.y_x[row * NX..row * NX + 2 * NQ].copy_from_slice(&g.d);
            }
        }
        debug_assert_eq!(out.y.len(), N_OUTPUTS);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::law::paper_tab2;
    use crate::model::{ImplicitDynamics, ModelDefaults, NU};

    /// A running-like state with both feet near the ground and moving.
    fn state() -> ([f64; NX], [f64; NX], [f64; NU]) {
        let mut x = [0.0; NX];
        x[1] = 0.93;
        x[3] = 0.3;
        x[4] = -0.4;
        x[5] = 0.1;
        x[6] = -0.3;
        x[7] = -0.2;
        x[8] = 0.2;
        x[9] = 3.4;
        x[10] = -0.5;
        x[12] = 2.0;
        x[14] = -3.0;
        for m in 0..NU {
            x[18 + m] = 1.0;
            x[34 + m] = 0.1;
        }
        let mut xdot = [0.0; NX];
        xdot[10] = 4.0;
        (x, xdot, [0.2; NU])
    }

    /// ∂f/∂p_k and ∂y/∂p_k against central differences in p_k (exact for a function
    /// linear in p), and ∂²f/∂p_k∂x against differences of ∂f/∂p_k in x.
    #[test]
    fn partials_match_differences_of_the_model() {
        let model = Model::new(ModelDefaults::builtin().default_model(1.8, 70.0, paper_tab2("soft").unwrap()));
        let (mut x, xdot, u) = state();
        // Lower the body until some contact point is compressed.
        while model.lowest_contact_height(&x) > -0.004 {
            x[1] -= 0.001;
        }
        let p = model.param_values();
        let mut part = ParameterPartials::new(NX, N_OUTPUTS);
        let mut any_force = false;
        for k in 0..N_CONTACT_PARAMS {
            model.parameter_partials(&x, k, &mut part);
            let h = 0.5 * p[k].abs().max(1.0);
            let mut lo = p.clone();
            let mut hi = p.clone();
            lo[k] -= h;
            hi[k] += h;
            let (mlo, mhi) = (model.with_contact_vector(&lo), model.with_contact_vector(&hi));
            let (mut flo, mut fhi) = ([0.0; NX], [0.0; NX]);
            mlo.eval(&x, &xdot, &u, &mut flo, None);
            mhi.eval(&x, &xdot, &u, &mut fhi, None);
            for r in 0..NX {
                let fd = (fhi[r] - flo[r]) / (2.0 * h);
                assert!((fd - part.f[r]).abs() < 1e-9 * (1.0 + fd.abs()), "k {k} row {r}: {fd} vs {}", part.f[r]);
                any_force |= part.f[r].abs() > 1e-6;
            }
            let (mut ylo, mut yhi) = ([0.0; N_OUTPUTS], [0.0; N_OUTPUTS]);
            mlo.outputs_at(&x, &mut ylo, None);
            mhi.outputs_at(&x, &mut yhi, None);
            for o in 0..N_OUTPUTS {
                let fd = (yhi[o] - ylo[o]) / (2.0 * h);
                assert!((fd - part.y[o]).abs() < 1e-9 * (1.0 + fd.abs()), "k {k} output {o}");
            }
            // x-derivatives of ∂f/∂p_k by central differences in q, q̇
            let mut other = ParameterPartials::new(NX, N_OUTPUTS);
            for c in 0..2 * NQ {
                let e = 1e-6;
                let mut xp = x;
                let mut xm = x;
                xp[c] += e;
                xm[c] -= e;
                model.parameter_partials(&xp, k, &mut other);
                let fp = other.f.clone();
                let yp = other.y.clone();
                model.parameter_partials(&xm, k, &mut other);
                for r in 0..NX {
                    let fd = (fp[r] - other.f[r]) / (2.0 * e);
                    let an = part.f_x[r * NX + c];
                    assert!((fd - an).abs() < 1e-5 * (1.0 + an.abs()), "k {k} row {r} col {c}: {fd} vs {an}");
                }
                for o in 0..N_OUTPUTS {
                    let fd = (yp[o] - other.y[o]) / (2.0 * e);
                    let an = part.y_x[o * NX + c];
                    assert!((fd - an).abs() < 1e-5 * (1.0 + an.abs()), "k {k} output {o} col {c}");
                }
            }
        }
        assert!(any_force, "the test state has no contact force");
    }

    #[test]
    fn vector_and_pair_round_trip() {
        let (rf, ff) = paper_tab2("control").unwrap();
        let v = contact_vector(&rf, &ff);
        assert_eq!(contact_pair(&v), (rf, ff));
        assert_eq!(v[3], rf.beta);
        assert_eq!(v[4], ff.alpha1);
    }
}
