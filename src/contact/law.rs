//! The paper's ground-contact law, implemented once and shared by the fit, the
//! measurement generator and the musculoskeletal model (Dorschky et al. 2019,
//! Eqs. 1, 4 and 5; MODEL.md 6.3-6.5).

use serde::{Deserialize, Serialize};

/// Parameters of P Eq. 1 for one material and region, in the paper's units:
/// `alpha1` N/mm, `alpha2` N/mm², `alpha3` N/mm³, `beta` N·s/mm².
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Eq1Params {
    pub alpha1: f64,
    pub alpha2: f64,
    pub alpha3: f64,
    pub beta: f64,
}

impl Eq1Params {
    /// P Tab. 2, SOFT (BOOST) rearfoot.
    pub const PAPER_SOFT_RF: Eq1Params = Eq1Params { alpha1: 27.48, alpha2: 2.80, alpha3: 0.14, beta: 0.03 };
    /// P Tab. 2, SOFT (BOOST) forefoot.
    pub const PAPER_SOFT_FF: Eq1Params = Eq1Params { alpha1: 111.50, alpha2: -6.63, alpha3: 1.67, beta: 0.15 };
    /// P Tab. 2, CONTROL (EVA) rearfoot.
    pub const PAPER_CONTROL_RF: Eq1Params = Eq1Params { alpha1: 42.28, alpha2: 4.01, alpha3: 0.24, beta: 0.07 };
    /// P Tab. 2, CONTROL (EVA) forefoot.
    pub const PAPER_CONTROL_FF: Eq1Params = Eq1Params { alpha1: 111.30, alpha2: -3.24, alpha3: 2.02, beta: 0.29 };

    /// Vertical force of P Eq. 1 [N] at deformation `delta` [mm] and rate `delta_dot` [mm/s].
    #[inline]
    pub fn force(&self, delta: f64, delta_dot: f64) -> f64 {
        delta * (self.alpha1 + delta * (self.alpha2 + delta * self.alpha3)) + self.beta * delta * delta_dot
    }

    /// Elastic part of Eq. 1 (β = 0) [N].
    #[inline]
    pub fn elastic_force(&self, delta: f64) -> f64 {
        delta * (self.alpha1 + delta * (self.alpha2 + delta * self.alpha3))
    }

    /// Force and its partial derivatives (∂F/∂δ, ∂F/∂δ̇) per mm and per mm/s.
    #[inline]
    pub fn force_partials(&self, delta: f64, delta_dot: f64) -> (f64, f64, f64) {
        let f = self.force(delta, delta_dot);
        let df_dd = self.alpha1 + delta * (2.0 * self.alpha2 + 3.0 * self.alpha3 * delta) + self.beta * delta_dot;
        let df_ddot = self.beta * delta;
        (f, df_dd, df_ddot)
    }

    /// The four parameters as an array in regressor order [δ, δ², δ³, δ·δ̇].
    pub fn as_array(&self) -> [f64; 4] {
        [self.alpha1, self.alpha2, self.alpha3, self.beta]
    }

    pub fn from_array(a: [f64; 4]) -> Self {
        Eq1Params { alpha1: a[0], alpha2: a[1], alpha3: a[2], beta: a[3] }
    }

    /// Stiffness of the elastic part, dF/dδ = α1 + 2α2 δ + 3α3 δ² [N/mm], at its
    /// smallest over 0 ≤ δ ≤ `range_mm`: (stiffness, δ where it is smallest).
    pub fn min_stiffness(&self, range_mm: f64) -> (f64, f64) {
        let k = |d: f64| self.alpha1 + d * (2.0 * self.alpha2 + 3.0 * self.alpha3 * d);
        // A parabola in δ: its minimum over the interval is at an end, or at the
        // vertex δ* = −α2 / (3α3) when that lies inside and α3 > 0.
        let mut best = (k(0.0), 0.0);
        if k(range_mm) < best.0 {
            best = (k(range_mm), range_mm);
        }
        if self.alpha3 > 0.0 {
            let v = -self.alpha2 / (3.0 * self.alpha3);
            if v > 0.0 && v < range_mm && k(v) < best.0 {
                best = (k(v), v);
            }
        }
        best
    }

    /// Why the law is not physical over 0 ≤ δ ≤ `range_mm`, if it is not
    /// (MODEL.md 6.4: a midsole pushes back harder the more it is compressed,
    /// and its damping dissipates energy, β ≥ 0).
    pub fn check_physical(&self, range_mm: f64) -> Result<(), String> {
        let values = self.as_array();
        if values.iter().any(|v| !v.is_finite()) {
            return Err(format!("parameters are not finite: {values:?}"));
        }
        if self.beta < 0.0 {
            return Err(format!("β = {} N·s/mm² < 0 (the damping would add energy)", self.beta));
        }
        let (k, at) = self.min_stiffness(range_mm);
        if k <= 0.0 {
            return Err(format!(
                "dF/dδ = {k:.4} N/mm ≤ 0 at δ = {at:.3} mm (checked range 0–{range_mm} mm): the force would not \
                 increase with deformation"
            ));
        }
        Ok(())
    }
}

/// P Tab. 2 as published: (RF, FF) of the paper's SOFT and CONTROL, by name.
/// Studies take their parameters from the material catalogue (whose `soft` and
/// `control` entries carry these values, checked by a test); this is for tests
/// and benchmarks that need the paper's materials without a catalogue.
pub fn paper_tab2(name: &str) -> Option<(Eq1Params, Eq1Params)> {
    match name {
        "soft" => Some((Eq1Params::PAPER_SOFT_RF, Eq1Params::PAPER_SOFT_FF)),
        "control" => Some((Eq1Params::PAPER_CONTROL_RF, Eq1Params::PAPER_CONTROL_FF)),
        _ => None,
    }
}

/// Smoothed deformation of P Eq. 4 [m] and its derivative with respect to the
/// contact-point height: returns (d, ∂d/∂y_c, ∂²d/∂y_c²).
///
/// d = ½(√(y_c² + y0²) − y_c); the rate ḋ = (∂d/∂y_c)·ẏ_c is the exact time
/// derivative (MODEL.md 6.3, proposal adopted).
#[inline]
pub fn deformation(yc: f64, y0: f64) -> (f64, f64, f64) {
    let s = (yc * yc + y0 * y0).sqrt();
    let d = 0.5 * (s - yc);
    let dd = 0.5 * (yc / s - 1.0);
    let d2 = 0.5 * y0 * y0 / (s * s * s);
    (d, dd, d2)
}

/// Smoothed Coulomb friction of P Eq. 5: F_x = −ζ F_y ẋ_c / √(ẋ_c² + v0²).
/// Returns (F_x, ∂F_x/∂F_y, ∂F_x/∂ẋ_c).
#[inline]
pub fn friction(fy: f64, xdot: f64, zeta: f64, v0: f64) -> (f64, f64, f64) {
    let s = (xdot * xdot + v0 * v0).sqrt();
    let g = xdot / s;
    let dg = v0 * v0 / (s * s * s);
    (-zeta * fy * g, -zeta * g, -zeta * fy * dg)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MODEL.md 6.9 check values (SOFT-RF column).
    #[test]
    fn paper_check_values() {
        let p = Eq1Params::PAPER_SOFT_RF;
        let y0 = 0.002;
        let (d, dd, _) = deformation(-0.010, y0);
        let delta = 1000.0 * d;
        assert!((delta - 10.0990).abs() < 1e-4);
        let ddot = 1000.0 * dd * -0.3;
        assert!((ddot - 297.09).abs() < 1e-2);
        let fy = p.force(delta, ddot);
        assert!((fy - 797.302).abs() < 1e-3, "{fy}");
        let (fx, _, _) = friction(fy, 0.05, 1.0, 0.1);
        assert!((fx + 356.564).abs() < 1e-3, "{fx}");
        let (d0, _, _) = deformation(0.0, y0);
        assert!((p.force(1000.0 * d0, 0.0) - 30.420).abs() < 1e-3);
    }

    #[test]
    fn min_stiffness_finds_the_vertex() {
        let p = Eq1Params { alpha1: 10.0, alpha2: -3.0, alpha3: 0.5, beta: 0.0 };
        let (k, at) = p.min_stiffness(20.0);
        assert!((at - 2.0).abs() < 1e-12 && (k - 4.0).abs() < 1e-12, "{k} at {at}");
        let brute = (0..=20000).map(|i| i as f64 * 1e-3).map(|d| 10.0 - 6.0 * d + 1.5 * d * d).fold(f64::MAX, f64::min);
        assert!((brute - k).abs() < 1e-9);
        for (rf, ff) in [paper_tab2("soft").unwrap(), paper_tab2("control").unwrap()] {
            assert!(rf.check_physical(25.0).is_ok() && ff.check_physical(25.0).is_ok());
        }
        assert!(Eq1Params { alpha1: -1.0, ..p }.check_physical(25.0).unwrap_err().contains("dF/dδ"));
    }

    #[test]
    fn partials_match_finite_differences() {
        let p = Eq1Params::PAPER_CONTROL_FF;
        let (delta, rate) = (7.3, -120.0);
        let (_, a, b) = p.force_partials(delta, rate);
        let h = 1e-6;
        let fa = (p.force(delta + h, rate) - p.force(delta - h, rate)) / (2.0 * h);
        let fb = (p.force(delta, rate + h) - p.force(delta, rate - h)) / (2.0 * h);
        assert!((a - fa).abs() < 1e-6 * a.abs().max(1.0));
        assert!((b - fb).abs() < 1e-6 * b.abs().max(1.0));
        let y = -0.004;
        let (_, dd, d2) = deformation(y, 0.002);
        let fd = (deformation(y + h, 0.002).0 - deformation(y - h, 0.002).0) / (2.0 * h);
        let fd2 = (deformation(y + h, 0.002).1 - deformation(y - h, 0.002).1) / (2.0 * h);
        assert!((dd - fd).abs() < 1e-8);
        assert!((d2 - fd2).abs() < 1e-4 * d2.abs());
        let (_, gfy, gx) = friction(500.0, 0.03, 1.0, 0.1);
        let fx1 = (friction(500.0 + h, 0.03, 1.0, 0.1).0 - friction(500.0 - h, 0.03, 1.0, 0.1).0) / (2.0 * h);
        let fx2 = (friction(500.0, 0.03 + h, 1.0, 0.1).0 - friction(500.0, 0.03 - h, 1.0, 0.1).0) / (2.0 * h);
        assert!((gfy - fx1).abs() < 1e-6);
        assert!((gx - fx2).abs() < 1e-3 * gx.abs());
    }
}
