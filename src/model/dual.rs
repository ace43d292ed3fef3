//! A small forward-mode dual-number type for the exact Jacobian of the multibody
//! part of the model (MODEL.md 4.3-4.4, 6.2).
//!
//! The multibody equations are written once, generic over [`Real`], and evaluated
//! either with `f64` (residuals, outputs) or with [`Dual`] (residuals plus their
//! exact first derivatives with respect to N seeded inputs). This keeps residual,
//! outputs and Jacobian on one code path. Everything lives on the stack.

use std::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

/// Scalar type the multibody code is generic over.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + Mul<f64, Output = Self>
{
    /// A constant (zero derivative).
    fn cst(v: f64) -> Self;
    /// The value part.
    fn val(&self) -> f64;
    /// (sin x, cos x).
    fn sin_cos(self) -> (Self, Self);
    /// g(x) given g's value `f` and slope `df` at x (chain rule for a scalar
    /// function evaluated elsewhere, e.g. the shared contact law).
    fn lift(self, f: f64, df: f64) -> Self;
    /// g(x, y) given its value and partials at (x, y).
    fn lift2(self, other: Self, f: f64, dfx: f64, dfy: f64) -> Self;
}

impl Real for f64 {
    #[inline]
    fn cst(v: f64) -> Self {
        v
    }
    #[inline]
    fn val(&self) -> f64 {
        *self
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
    #[inline]
    fn lift(self, f: f64, _df: f64) -> Self {
        f
    }
    #[inline]
    fn lift2(self, _other: Self, f: f64, _dfx: f64, _dfy: f64) -> Self {
        f
    }
}

/// Value plus the gradient with respect to N seeded inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dual<const N: usize> {
    pub v: f64,
    pub d: [f64; N],
}

impl<const N: usize> Dual<N> {
    /// The `i`-th seeded input with value `v` (unit derivative in direction `i`).
    #[inline]
    pub fn var(v: f64, i: usize) -> Self {
        let mut d = [0.0; N];
        d[i] = 1.0;
        Dual { v, d }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: Self) -> Self {
        self += o;
        self
    }
}

impl<const N: usize> AddAssign for Dual<N> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        self.v += o.v;
        for k in 0..N {
            self.d[k] += o.d[k];
        }
    }
}

impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: Self) -> Self {
        self -= o;
        self
    }
}

impl<const N: usize> SubAssign for Dual<N> {
    #[inline]
    fn sub_assign(&mut self, o: Self) {
        self.v -= o.v;
        for k in 0..N {
            self.d[k] -= o.d[k];
        }
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        let mut d = [0.0; N];
        for k in 0..N {
            d[k] = self.d[k] * o.v + self.v * o.d[k];
        }
        Dual { v: self.v * o.v, d }
    }
}

impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline]
    fn mul(mut self, s: f64) -> Self {
        self.v *= s;
        for k in 0..N {
            self.d[k] *= s;
        }
        self
    }
}

impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        self * -1.0
    }
}

impl<const N: usize> Real for Dual<N> {
    #[inline]
    fn cst(v: f64) -> Self {
        Dual { v, d: [0.0; N] }
    }
    #[inline]
    fn val(&self) -> f64 {
        self.v
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        (self.lift(s, c), self.lift(c, -s))
    }
    #[inline]
    fn lift(self, f: f64, df: f64) -> Self {
        let mut d = [0.0; N];
        for k in 0..N {
            d[k] = df * self.d[k];
        }
        Dual { v: f, d }
    }
    #[inline]
    fn lift2(self, o: Self, f: f64, dfx: f64, dfy: f64) -> Self {
        let mut d = [0.0; N];
        for k in 0..N {
            d[k] = dfx * self.d[k] + dfy * o.d[k];
        }
        Dual { v: f, d }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn product_and_trig_rules() {
        let x = Dual::<2>::var(0.7, 0);
        let y = Dual::<2>::var(-1.3, 1);
        let (s, c) = x.sin_cos();
        let f = s * y + c * 2.0 - x * x;
        let fv = 0.7f64.sin() * -1.3 + 2.0 * 0.7f64.cos() - 0.49;
        assert!((f.v - fv).abs() < 1e-15);
        assert!((f.d[0] - (0.7f64.cos() * -1.3 - 2.0 * 0.7f64.sin() - 1.4)).abs() < 1e-15);
        assert!((f.d[1] - 0.7f64.sin()).abs() < 1e-15);
        let g = x.lift2(y, 3.0, 2.0, 5.0);
        assert_eq!(g.d, [2.0, 5.0]);
    }
}
