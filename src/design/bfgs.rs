//! The curvature model of the projected quasi-Newton outer loop
//! ([`super::OuterMethod::ProjectedBfgs`]): a dense BFGS approximation B of the
//! Hessian of the design objective in the scaled variables x = p / p_ref. There are
//! at most eight design variables, so B is a small dense matrix and every
//! direction a Cholesky solve.
//!
//! The update is Powell's damped BFGS (Nocedal & Wright 2006, Procedure 18.2): the
//! objective is a cohort mean of warm re-solves, whose curvature along a step can
//! be small or negative where a runner moves to a neighbouring minimum, and the
//! damping keeps B positive definite without skipping such steps.

use nalgebra::{DMatrix, DVector};

/// Powell's damping threshold: y is blended with Bs until sᵀr ≥ 0.2 sᵀBs.
const DAMPING: f64 = 0.2;

/// Dense BFGS Hessian approximation.
#[derive(Debug, Clone, PartialEq)]
pub struct Bfgs {
    b: DMatrix<f64>,
    updates: usize,
}

impl Bfgs {
    /// B₀ = σ I: a first step −g / σ (a scaled gradient step).
    pub fn scaled_identity(n: usize, sigma: f64) -> Bfgs {
        Bfgs { b: DMatrix::identity(n, n) * sigma, updates: 0 }
    }

    /// Updates accepted since the last reset.
    pub fn updates(&self) -> usize {
        self.updates
    }

    /// B_ii, the curvature along variable i.
    pub fn diagonal(&self, i: usize) -> f64 {
        self.b[(i, i)]
    }

    /// The mean of B's diagonal (a scalar curvature for the active-set test).
    pub fn mean_diagonal(&self) -> f64 {
        self.b.diagonal().mean()
    }

    /// The two-metric projection direction (Bertsekas 1982): on the `free`
    /// variables the Newton step of the model, B_FF d_F = −g_F; on the others (at a
    /// bound the gradient pushes against) a diagonally scaled gradient step,
    /// d_i = −g_i / B_ii, which the projection keeps on the bound. `None` when
    /// B_FF is not positive definite (the caller resets B).
    pub fn direction(&self, g: &[f64], free: &[bool]) -> Option<Vec<f64>> {
        let idx: Vec<usize> = (0..g.len()).filter(|&i| free[i]).collect();
        let mut d: Vec<f64> = (0..g.len()).map(|i| -g[i] / self.b[(i, i)]).collect();
        if !idx.is_empty() {
            let bff = DMatrix::from_fn(idx.len(), idx.len(), |r, c| self.b[(idx[r], idx[c])]);
            let gf = DVector::from_iterator(idx.len(), idx.iter().map(|&i| -g[i]));
            let step = bff.cholesky()?.solve(&gf);
            for (k, &i) in idx.iter().enumerate() {
                d[i] = step[k];
            }
        }
        d.iter().all(|v| v.is_finite()).then_some(d)
    }

    /// The damped update with step s = x₊ − x and gradient change y = g₊ − g.
    /// Before the first update B₀ is rescaled to (yᵀy / sᵀy) I when sᵀy > 0
    /// (Nocedal & Wright 6.20), so the initial scale does not linger. Returns
    /// false (B unchanged) for a zero step.
    pub fn update(&mut self, s: &[f64], y: &[f64]) -> bool {
        let n = s.len();
        let s = DVector::from_column_slice(s);
        let y = DVector::from_column_slice(y);
        if s.norm() == 0.0 || !y.iter().all(|v| v.is_finite()) {
            return false;
        }
        let sy = s.dot(&y);
        if self.updates == 0 && sy > 0.0 {
            self.b = DMatrix::identity(n, n) * (y.dot(&y) / sy);
        }
        let bs = &self.b * &s;
        let sbs = s.dot(&bs);
        if sbs <= 0.0 || !sbs.is_finite() {
            return false;
        }
        let theta = if sy >= DAMPING * sbs { 1.0 } else { (1.0 - DAMPING) * sbs / (sbs - sy) };
        let r = &y * theta + &bs * (1.0 - theta);
        let sr = s.dot(&r);
        self.b = &self.b - &bs * bs.transpose() / sbs + &r * r.transpose() / sr;
        self.updates += 1;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_update_satisfies_its_secant_equation_and_stays_positive_definite() {
        let mut b = Bfgs::scaled_identity(3, 1.0);
        // A convex quadratic with Hessian H: y = H s exactly, no damping needed.
        let h = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.0, 1.0, 3.0, 0.5, 0.0, 0.5, 2.0]);
        for s in [[1.0, 0.0, 0.2], [0.1, -0.7, 0.3], [0.0, 0.4, -1.0]] {
            let y = &h * DVector::from_column_slice(&s);
            assert!(b.update(&s, y.as_slice()));
            let bs = &b.b * DVector::from_column_slice(&s);
            assert!((bs - &y).norm() < 1e-10 * y.norm(), "secant equation B s = y of the last step");
        }
        assert!(b.b.clone().cholesky().is_some());
        assert_eq!(b.updates(), 3);
    }

    #[test]
    fn negative_curvature_is_damped_not_taken() {
        let mut b = Bfgs::scaled_identity(2, 1.0);
        assert!(b.update(&[1.0, 0.0], &[2.0, 0.0]));
        assert!(b.update(&[0.0, 1.0], &[0.0, -3.0]), "a step with sᵀy < 0 still updates");
        assert!(b.b.clone().cholesky().is_some(), "B stays positive definite: {}", b.b);
        assert!(!b.update(&[0.0, 0.0], &[1.0, 1.0]), "a zero step is no update");
    }

    #[test]
    fn the_direction_is_newton_on_free_variables_and_scaled_on_bound_ones() {
        let mut b = Bfgs::scaled_identity(2, 1.0);
        b.b = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 4.0]);
        let g = [1.0, -2.0];
        let d = b.direction(&g, &[true, true]).unwrap();
        // B d = −g
        assert!((2.0 * d[0] + d[1] + 1.0).abs() < 1e-12 && (d[0] + 4.0 * d[1] - 2.0).abs() < 1e-12);
        let d = b.direction(&g, &[false, true]).unwrap();
        assert_eq!(d[0], -0.5, "−g_0 / B_00");
        assert!((d[1] - 0.5).abs() < 1e-12, "B_11 d_1 = −g_1 alone");
        b.b[(0, 0)] = -1.0;
        assert!(b.direction(&g, &[true, true]).is_none(), "B_FF not positive definite");
    }
}
