//! Hill-type muscle with implicit contraction dynamics (van den Bogert et al. 2011;
//! MODEL.md 5.1-5.5), activation dynamics (MODEL.md 5.4) and passive joint
//! moments (MODEL.md 4.5). Scalar `f64` code with hand-written partial
//! derivatives: each muscle depends on only five quantities, so analytic partials
//! are cheaper than dual numbers here.

use super::params::{JointParams, MuscleParams};

/// Coefficient of the CE damping term, F_max per L_opt/s (MODEL.md 5.2).
pub const CE_DAMPING: f64 = 0.001;
/// Linear stiffness of the SEE, F_max per m of elongation (MODEL.md 5.2).
pub const SEE_LINEAR: f64 = 0.01;
/// Linear stiffness of the PEE, F_max per m of elongation (MODEL.md 5.2).
pub const PEE_LINEAR: f64 = 0.01;

/// Muscle-element state and forces of one muscle (forces in F_max, MODEL.md 5.2),
/// plus the partials of the contraction residual g = F̃_SEE − F̃_CE − F̃_PEE (MODEL.md 5.3).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MuscleEval {
    /// Muscle-tendon length L_m [m] (MODEL.md 5.1).
    pub l_mt: f64,
    /// Normalised SEE force F̃_SEE.
    pub f_see: f64,
    /// Normalised CE force F̃_CE (including the damping term).
    pub f_ce: f64,
    /// Normalised PEE force F̃_PEE.
    pub f_pee: f64,
    /// Contraction residual g.
    pub g: f64,
    /// ∂F̃_SEE/∂L_m [F_max/m]; ∂F̃_SEE/∂θ_j = −d_j · this, ∂F̃_SEE/∂L̃ = −L_opt · this.
    pub dfsee_dlm: f64,
    /// ∂g/∂L̃.
    pub dg_dl: f64,
    /// ∂g/∂L̃̇.
    pub dg_dv: f64,
    /// ∂g/∂a.
    pub dg_da: f64,
}

/// Second partials of one muscle's contraction residual g = F̃_SEE − F̃_CE − F̃_PEE.
/// The SEE part depends on (θ, L̃) only through L_m − L̃ L_opt, so it is given as
/// ∂²F̃_SEE/∂L_m²; the other entries are the second partials of −F̃_CE − F̃_PEE.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MuscleCurvature {
    /// ∂²F̃_SEE/∂L_m² [F_max/m²] (∂L_m/∂θ_j = −d_j, ∂/∂L̃ through e_S = −L_opt).
    pub d2fsee_dlm2: f64,
    /// ∂²/∂L̃² of −F̃_CE − F̃_PEE.
    pub g_ll: f64,
    /// ∂²g/∂L̃∂L̃̇.
    pub g_lv: f64,
    /// ∂²g/∂L̃∂a.
    pub g_la: f64,
    /// ∂²g/∂L̃̇².
    pub g_vv: f64,
    /// ∂²g/∂L̃̇∂a.
    pub g_va: f64,
}

impl MuscleParams {
    /// Muscle-tendon length L_m = L_0 − Σ d_j θ_j for the three joint angles of the
    /// muscle's own leg (hip, knee, ankle) (MODEL.md 5.1).
    #[inline]
    pub fn mt_length(&self, theta: &[f64; 3]) -> f64 {
        self.l0 - self.arms[0] * theta[0] - self.arms[1] * theta[1] - self.arms[2] * theta[2]
    }

    /// CE force-velocity factor f_V(v) and its slope, v in L_opt/s (MODEL.md 5.2).
    #[inline]
    pub fn force_velocity(&self, v: f64) -> (f64, f64) {
        if v < 0.0 {
            let num = self.v_max + v;
            let den = self.v_max - v / self.a_rel;
            (num / den, (den + num / self.a_rel) / (den * den))
        } else {
            let c3 = self.c3();
            let den = v + c3;
            ((self.g_max * v + c3) / den, c3 * (self.g_max - 1.0) / (den * den))
        }
    }

    /// Element forces and residual partials at joint angles `theta`, normalised CE
    /// length `l`, its rate `ldot` and activation `a` (MODEL.md 5.2, 5.3).
    pub fn evaluate(&self, theta: &[f64; 3], l: f64, ldot: f64, a: f64) -> MuscleEval {
        let l_mt = self.mt_length(theta);
        // SEE: elongation in m (MODEL.md 5.2)
        let e_s = l_mt - l * self.l_opt - self.l_see_slack;
        let k_see = self.k_see();
        let (f_see, dfsee_dlm) = if e_s > 0.0 {
            (SEE_LINEAR * e_s + k_see * e_s * e_s, SEE_LINEAR + 2.0 * k_see * e_s)
        } else {
            (SEE_LINEAR * e_s, SEE_LINEAR)
        };
        // PEE: elongation in L_opt; linear term per metre, hence the factor L_opt
        let e_p = l - self.l_pee_slack;
        let (f_pee, dfpee_dl) = if e_p > 0.0 {
            (PEE_LINEAR * self.l_opt * e_p + self.k_pee * e_p * e_p, PEE_LINEAR * self.l_opt + 2.0 * self.k_pee * e_p)
        } else {
            (PEE_LINEAR * self.l_opt * e_p, PEE_LINEAR * self.l_opt)
        };
        // CE: Gaussian force-length times force-velocity plus damping
        let x = (l - 1.0) / self.width;
        let f_l = (-x * x).exp();
        let df_l = -2.0 * x / self.width * f_l;
        let (f_v, df_v) = self.force_velocity(ldot);
        let f_ce = a * f_l * f_v + CE_DAMPING * ldot;
        MuscleEval {
            l_mt,
            f_see,
            f_ce,
            f_pee,
            g: f_see - f_ce - f_pee,
            dfsee_dlm,
            dg_dl: -self.l_opt * dfsee_dlm - a * df_l * f_v - dfpee_dl,
            dg_dv: -(a * f_l * df_v + CE_DAMPING),
            dg_da: -f_l * f_v,
        }
    }

    /// Second partials of the contraction residual g (MODEL.md 5.3) at the same
    /// arguments as [`MuscleParams::evaluate`]. The kinks of the model (SEE and PEE
    /// at zero elongation, force–velocity at L̃̇ = 0) are C¹ only; the second
    /// derivative is the one of the branch [`MuscleParams::evaluate`] takes there
    /// (one-sided, consistent with the first derivatives).
    pub fn curvature(&self, theta: &[f64; 3], l: f64, ldot: f64, a: f64) -> MuscleCurvature {
        let e_s = self.mt_length(theta) - l * self.l_opt - self.l_see_slack;
        let d2fsee_dlm2 = if e_s > 0.0 { 2.0 * self.k_see() } else { 0.0 };
        let e_p = l - self.l_pee_slack;
        let d2fpee = if e_p > 0.0 { 2.0 * self.k_pee } else { 0.0 };
        let x = (l - 1.0) / self.width;
        let f_l = (-x * x).exp();
        let df_l = -2.0 * x / self.width * f_l;
        let d2f_l = (4.0 * x * x - 2.0) / (self.width * self.width) * f_l;
        let (f_v, df_v) = self.force_velocity(ldot);
        let d2f_v = self.force_velocity_curvature(ldot);
        MuscleCurvature {
            d2fsee_dlm2,
            g_ll: -(a * d2f_l * f_v + d2fpee),
            g_lv: -a * df_l * df_v,
            g_la: -df_l * f_v,
            g_vv: -a * f_l * d2f_v,
            g_va: -f_l * df_v,
        }
    }

    /// Second derivative of the force–velocity factor f_V (same branches as
    /// [`MuscleParams::force_velocity`]).
    #[inline]
    pub fn force_velocity_curvature(&self, v: f64) -> f64 {
        if v < 0.0 {
            // f_V′ = V_max (1 + 1/A_rel) / den², den = V_max − v/A_rel
            let den = self.v_max - v / self.a_rel;
            2.0 * self.v_max * (1.0 + 1.0 / self.a_rel) / (self.a_rel * den * den * den)
        } else {
            let c3 = self.c3();
            let den = v + c3;
            -2.0 * c3 * (self.g_max - 1.0) / (den * den * den)
        }
    }

    /// Second partials of the activation residual: (∂²/∂u², ∂²/∂u∂a); ∂²/∂a² = 0.
    #[inline]
    pub fn activation_curvature(&self) -> (f64, f64) {
        let c1 = self.c1();
        (-2.0 * c1, c1)
    }

    /// Activation dynamics residual ȧ − (u − a)(c1 u + c2) and its partials
    /// (∂/∂ȧ = 1, ∂/∂a, ∂/∂u) (MODEL.md 5.4).
    #[inline]
    pub fn activation_residual(&self, a: f64, adot: f64, u: f64) -> (f64, f64, f64) {
        let (c1, c2) = (self.c1(), self.c2());
        let rate = c1 * u + c2;
        (adot - (u - a) * rate, rate, -(rate + (u - a) * c1))
    }

    /// Static equilibrium of one muscle: the normalised CE length L̃ solving g = 0
    /// (MODEL.md 5.3) at the given joint angles, activation and L̃̇. Safeguarded Newton
    /// iteration on the bracket [−1, 3] (MODEL.md 5.7 states the root there is unique).
    /// Returns `None` if g does not change sign on the bracket.
    pub fn static_equilibrium(&self, theta: &[f64; 3], a: f64, ldot: f64) -> Option<f64> {
        let g = |l: f64| self.evaluate(theta, l, ldot, a);
        let (mut lo, mut hi) = (-1.0, 3.0);
        let (glo, ghi) = (g(lo).g, g(hi).g);
        if glo == 0.0 {
            return Some(lo);
        }
        if ghi == 0.0 {
            return Some(hi);
        }
        if glo.signum() == ghi.signum() {
            return None;
        }
        let lo_positive = glo > 0.0;
        let mut l = 0.5 * (lo + hi);
        for _ in 0..200 {
            let e = g(l);
            if e.g == 0.0 {
                return Some(l);
            }
            // keep the bracket: g(lo) has the sign of g(-1)
            if (e.g > 0.0) == lo_positive {
                lo = l;
            } else {
                hi = l;
            }
            let newton = l - e.g / e.dg_dl;
            let next = if e.dg_dl != 0.0 && newton > lo && newton < hi { newton } else { 0.5 * (lo + hi) };
            if (next - l).abs() <= 1e-15 * (1.0 + l.abs()) || hi - lo < 1e-15 {
                return Some(next);
            }
            l = next;
        }
        Some(l)
    }
}

/// Smooth positive part sp(x; x0) = ½(x + √(x² + x0²)) and its slope (MODEL.md 4.5).
#[inline]
fn soft_plus(x: f64, x0: f64) -> (f64, f64) {
    let s = (x * x + x0 * x0).sqrt();
    (0.5 * (x + s), 0.5 * (1.0 + x / s))
}

impl JointParams {
    /// Passive joint moment τ_pas(θ, θ̇) [N m] of MODEL.md 4.5 and its partials
    /// (∂/∂θ, ∂/∂θ̇).
    #[inline]
    pub fn passive_moment(&self, theta: f64, theta_dot: f64) -> (f64, f64, f64) {
        let (up, dup) = soft_plus(theta - self.max, self.d);
        let (lo, dlo) = soft_plus(self.min - theta, self.d);
        let tau = -self.k1 * (theta - self.phi0) - self.k2 * (up - lo) - self.b * theta_dot;
        (tau, -self.k1 - self.k2 * (dup + dlo), -self.b)
    }

    /// ∂²τ_pas/∂θ² (τ_pas is linear in θ̇): −k2 (sp″(θ − max) − sp″(min − θ)).
    #[inline]
    pub fn passive_moment_curvature(&self, theta: f64) -> f64 {
        let sp2 = |x: f64| {
            let s = (x * x + self.d * self.d).sqrt();
            0.5 * self.d * self.d / (s * s * s)
        };
        -self.k2 * (sp2(theta - self.max) - sp2(self.min - theta))
    }
}

#[cfg(test)]
mod tests {
    use crate::model::ModelDefaults;

    fn close(a: f64, b: f64, tol: f64, what: &str) {
        assert!((a - b).abs() <= tol, "{what}: {a} vs {b}");
    }

    /// MODEL.md 4.5 check values.
    #[test]
    fn passive_moment_check_values() {
        let j = ModelDefaults::builtin().joints();
        let deg = f64::to_radians;
        let cases = [
            (0, 0.0, 0.0, 0.4241),
            (0, -90.0, 0.0, 86.917),
            (0, 165.0, 0.0, -452.796),
            (1, 0.0, 0.0, -86.721),
            (1, -30.0, 0.0, -2.2344),
            (1, 5.0, 0.0, -452.609),
            (1, 5.0, 1.0, -452.619),
            (2, 0.0, 0.0, 0.0),
            (2, -30.0, 0.0, 1.9361),
            (2, 60.0, 0.0, -86.539),
            (2, 65.0, 0.0, -452.440),
        ];
        for (k, th, thd, want) in cases {
            let (tau, _, _) = j[k].passive_moment(deg(th), thd);
            close(tau, want, 6e-4, &format!("joint {k} at {th} deg"));
        }
    }

    /// MODEL.md 5.4 check values.
    #[test]
    fn activation_check_values() {
        let m = &ModelDefaults::builtin().muscles()[0];
        for (u, a, adot) in [(0.5, 0.2, 20.0), (0.0, 0.5, -16.667), (1.0, 0.0, 100.0)] {
            // the residual vanishes at the check rate
            let (r, _, _) = m.activation_residual(a, adot, u);
            close(r, 0.0, 1e-3, "activation");
        }
    }

    #[test]
    fn isometric_optimal_length_gives_fmax() {
        for m in ModelDefaults::builtin().muscles() {
            let e = m.evaluate(&[0.0; 3], 1.0, 0.0, 1.0);
            close(m.f_max * e.f_ce, m.f_max, 1e-12, &m.name);
        }
    }

    /// MODEL.md 5.7, neutral pose.
    #[test]
    fn static_equilibrium_neutral_pose() {
        let lt = [0.96964, 0.54009, 0.33372, 0.69801, 0.43619, 0.84241, 0.50988, 0.64146];
        let fsee = [1498.83, 1741.71, 2198.01, 1147.89, 3112.15, 2906.40, 3200.46, 1293.57];
        let lt0 = [1.11961, 0.88500, 0.83558, 1.16914, 0.95806, 1.21311, 0.95455, 0.99024];
        let fsee0 = [-0.12, -1.89, -1.14, -0.22, -2.88, 0.54, -0.54, -0.43];
        let moments = [
            [74.941, 0.0, 0.0],
            [-107.986, 0.0, 0.0],
            [-158.257, -74.732, 0.0],
            [39.028, 57.395, 0.0],
            [0.0, 130.710, 0.0],
            [0.0, -58.128, -154.039],
            [0.0, 0.0, -169.624],
            [0.0, 0.0, 47.862],
        ];
        for (i, m) in ModelDefaults::builtin().muscles().iter().enumerate() {
            let l = m.static_equilibrium(&[0.0; 3], 1.0, 0.0).unwrap();
            let e = m.evaluate(&[0.0; 3], l, 0.0, 1.0);
            close(e.g, 0.0, 1e-12, "residual");
            close(l, lt[i], 6e-6, &m.name);
            close(m.f_max * e.f_see, fsee[i], 6e-3, &m.name);
            for (arm, want) in m.arms.iter().zip(moments[i]) {
                close(arm * m.f_max * e.f_see, want, 6e-4, &m.name);
            }
            let l0 = m.static_equilibrium(&[0.0; 3], 0.0, 0.0).unwrap();
            close(l0, lt0[i], 6e-6, &m.name);
            close(m.f_max * m.evaluate(&[0.0; 3], l0, 0.0, 0.0).f_see, fsee0[i], 6e-3, &m.name);
        }
    }

    /// MODEL.md 5.7, second table (hip 0.5, knee −0.8, ankle 0.2 rad, a = 0.5).
    #[test]
    fn static_equilibrium_moving() {
        let lm = [0.2230, 0.3020, 0.3918, 0.4970, 0.3046, 0.4816, 0.2946, 0.3736];
        let slow = [
            (0.75412, 495.27, 50.587),
            (0.70450, 818.70, 164.334),
            (0.47067, 842.80, 87.888),
            (1.07868, 409.76, 33.216),
            (0.81044, 2185.22, 203.583),
            (0.89803, 1014.24, 55.811),
            (0.77453, 1306.81, 71.926),
            (0.61332, 396.06, 32.576),
        ];
        let fast = [
            (0.74243, 827.13, -42.219),
            (0.69856, 1361.97, -136.498),
            (0.44654, 1388.55, -72.327),
            (1.03621, 688.05, -27.880),
            (0.79152, 3594.03, -167.307),
            (0.83571, 1663.59, -45.765),
            (0.73838, 2154.17, -59.267),
            (0.59421, 617.24, -25.358),
        ];
        let th = [0.5, -0.8, 0.2];
        for (i, m) in ModelDefaults::builtin().muscles().iter().enumerate() {
            close(m.mt_length(&th), lm[i], 6e-5, &m.name);
            for (v, want) in [(-1.0, slow[i]), (0.5, fast[i])] {
                let l = m.static_equilibrium(&th, 0.5, v).unwrap();
                let e = m.evaluate(&th, l, v, 0.5);
                let p_ce = -m.f_max * e.f_ce * v * m.l_opt;
                close(l, want.0, 6e-6, &m.name);
                close(m.f_max * e.f_see, want.1, 6e-3, &m.name);
                close(p_ce, want.2, 6e-4, &m.name);
            }
        }
    }

    #[test]
    fn partials_match_finite_differences() {
        let ms = ModelDefaults::builtin().muscles();
        let h = 1e-6;
        for m in &ms {
            for &(l, v, a) in &[(0.8, -0.7, 0.3), (1.3, 0.4, 0.9), (0.6, 0.0, 0.5)] {
                let th = [0.3, -0.5, 0.1];
                let e = m.evaluate(&th, l, v, a);
                let fd_l = (m.evaluate(&th, l + h, v, a).g - m.evaluate(&th, l - h, v, a).g) / (2.0 * h);
                let fd_a = (m.evaluate(&th, l, v, a + h).g - m.evaluate(&th, l, v, a - h).g) / (2.0 * h);
                close(e.dg_dl, fd_l, 1e-6 * (1.0 + fd_l.abs()), "dg/dl");
                close(e.dg_da, fd_a, 1e-6 * (1.0 + fd_a.abs()), "dg/da");
                if v != 0.0 {
                    let fd_v = (m.evaluate(&th, l, v + h, a).g - m.evaluate(&th, l, v - h, a).g) / (2.0 * h);
                    close(e.dg_dv, fd_v, 1e-6 * (1.0 + fd_v.abs()), "dg/dv");
                }
            }
        }
        let j = ModelDefaults::builtin().joints();
        for (th, thd) in [(0.1, 0.3), (-1.5, -1.0), (2.8, 0.0)] {
            let (_, dt, dtd) = j[0].passive_moment(th, thd);
            let fd = (j[0].passive_moment(th + h, thd).0 - j[0].passive_moment(th - h, thd).0) / (2.0 * h);
            close(dt, fd, 1e-5 * (1.0 + fd.abs()), "dtau/dtheta");
            close(dtd, -0.01, 1e-15, "dtau/dthetadot");
        }
        let (_, da, du) = ms[0].activation_residual(0.3, 0.0, 0.7);
        let fd_a = (ms[0].activation_residual(0.3 + h, 0.0, 0.7).0 - ms[0].activation_residual(0.3 - h, 0.0, 0.7).0)
            / (2.0 * h);
        let fd_u = (ms[0].activation_residual(0.3, 0.0, 0.7 + h).0 - ms[0].activation_residual(0.3, 0.0, 0.7 - h).0)
            / (2.0 * h);
        close(da, fd_a, 1e-6, "dact/da");
        close(du, fd_u, 1e-6, "dact/du");
    }
}
