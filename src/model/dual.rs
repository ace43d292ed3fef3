//! A small forward-mode dual-number type for the exact Jacobian of the multibody
//! part of the model (MODEL.md 4.3-4.4, 6.2).
//!
//! The multibody equations are written once, generic over [`Real`], and evaluated
//! either with `f64` (residuals, outputs) or with [`Dual`] (residuals plus their
//! exact first derivatives with respect to N seeded inputs). This keeps residual,
//! outputs and Jacobian on one code path. Everything lives on the stack.

// Index loops over the fixed-size gradient arrays are the clearest form here and
// vectorise well.
#![allow(clippy::needless_range_loop)]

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
    /// Whether the type carries second derivatives. Call sites of scalar functions
    /// evaluated elsewhere must then supply their curvature through
    /// [`Real::lift2_c2`]; types without second derivatives skip computing it.
    const SECOND_ORDER: bool = false;
    /// g(x, y) given its value, gradient `g = [g_x, g_y]` and Hessian
    /// `h = [g_xx, g_xy, g_yy]` at (x, y). First-order types ignore `h`.
    #[inline]
    fn lift2_c2(self, other: Self, f: f64, g: [f64; 2], _h: [f64; 3]) -> Self {
        self.lift2(other, f, g[0], g[1])
    }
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

// First-order rules over gradient arrays, shared by `Dual` and `HDual` so that the
// first derivatives are written once and both types compute them with the same
// floating-point operations in the same order (their gradients stay bit-identical
// to each other). The element-wise ones also serve the packed Hessian. This is the
// model's hot path: `inline(always)` keeps them as the plain loops they replace.

/// a += b element-wise.
#[inline(always)]
fn add_assign_arr<const M: usize>(a: &mut [f64; M], b: &[f64; M]) {
    for k in 0..M {
        a[k] += b[k];
    }
}

/// a −= b element-wise.
#[inline(always)]
fn sub_assign_arr<const M: usize>(a: &mut [f64; M], b: &[f64; M]) {
    for k in 0..M {
        a[k] -= b[k];
    }
}

/// a *= s element-wise.
#[inline(always)]
fn scale_arr<const M: usize>(a: &mut [f64; M], s: f64) {
    for k in 0..M {
        a[k] *= s;
    }
}

/// Product rule: ∇(x y) = y∇x + x∇y, for x = `x`, ∇x = `dx` and y = `y`, ∇y = `dy`.
#[inline(always)]
fn grad_mul<const N: usize>(x: f64, dx: &[f64; N], y: f64, dy: &[f64; N]) -> [f64; N] {
    let mut d = [0.0; N];
    for k in 0..N {
        d[k] = dx[k] * y + x * dy[k];
    }
    d
}

/// Chain rule for g(x): ∇g = g′∇x.
#[inline(always)]
fn grad_lift<const N: usize>(df: f64, dx: &[f64; N]) -> [f64; N] {
    let mut d = [0.0; N];
    for k in 0..N {
        d[k] = df * dx[k];
    }
    d
}

/// Chain rule for g(x, y): ∇g = g_x∇x + g_y∇y.
#[inline(always)]
fn grad_lift2<const N: usize>(dfx: f64, dx: &[f64; N], dfy: f64, dy: &[f64; N]) -> [f64; N] {
    let mut d = [0.0; N];
    for k in 0..N {
        d[k] = dfx * dx[k] + dfy * dy[k];
    }
    d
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
        add_assign_arr(&mut self.d, &o.d);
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
        sub_assign_arr(&mut self.d, &o.d);
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline]
    fn mul(self, o: Self) -> Self {
        Dual { v: self.v * o.v, d: grad_mul(self.v, &self.d, o.v, &o.d) }
    }
}

impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline]
    fn mul(mut self, s: f64) -> Self {
        self.v *= s;
        scale_arr(&mut self.d, s);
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
        Dual { v: f, d: grad_lift(df, &self.d) }
    }
    #[inline]
    fn lift2(self, o: Self, f: f64, dfx: f64, dfy: f64) -> Self {
        Dual { v: f, d: grad_lift2(dfx, &self.d, dfy, &o.d) }
    }
}

/// Value, gradient and Hessian with respect to N seeded inputs (second-order
/// forward mode). The Hessian is symmetric and stored as its packed lower
/// triangle: entry (i, j), j ≤ i, at `i (i + 1) / 2 + j`; `NH` must be
/// N (N + 1) / 2 (checked in [`HDual::var`] and [`HDual::cst`]).
///
/// Every operation propagates the exact second derivative, so a computation
/// written once over [`Real`] gives its Hessian. Scalar functions evaluated
/// outside (the contact law) must enter through [`Real::lift2_c2`]; `lift` and
/// `lift2` without curvature panic for this type.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HDual<const N: usize, const NH: usize> {
    pub v: f64,
    pub d: [f64; N],
    pub h: [f64; NH],
}

/// Position of the lower-triangle entry (i, j) in the packed Hessian (any order of i, j).
#[inline]
pub const fn packed(i: usize, j: usize) -> usize {
    if i >= j { i * (i + 1) / 2 + j } else { j * (j + 1) / 2 + i }
}

impl<const N: usize, const NH: usize> HDual<N, NH> {
    const SIZE_OK: () = assert!(NH == N * (N + 1) / 2, "HDual: NH must be N (N + 1) / 2");

    /// The `i`-th seeded input with value `v`.
    #[inline]
    pub fn var(v: f64, i: usize) -> Self {
        let mut x = Self::cst(v);
        x.d[i] = 1.0;
        x
    }

    /// Hessian entry (i, j) (either order).
    #[inline]
    pub fn hess(&self, i: usize, j: usize) -> f64 {
        self.h[packed(i, j)]
    }

    /// g(self) with value `f`, slope `df` and curvature `d2f`:
    /// ∇g = g′∇x, ∇²g = g′∇²x + g″∇x∇xᵀ.
    #[inline]
    pub fn lift_c2(self, f: f64, df: f64, d2f: f64) -> Self {
        let d = grad_lift(df, &self.d);
        let mut h = [0.0; NH];
        let mut p = 0;
        for i in 0..N {
            let a = d2f * self.d[i];
            for j in 0..=i {
                h[p] = df * self.h[p] + a * self.d[j];
                p += 1;
            }
        }
        HDual { v: f, d, h }
    }
}

impl<const N: usize, const NH: usize> Add for HDual<N, NH> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: Self) -> Self {
        self += o;
        self
    }
}

impl<const N: usize, const NH: usize> AddAssign for HDual<N, NH> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        self.v += o.v;
        add_assign_arr(&mut self.d, &o.d);
        add_assign_arr(&mut self.h, &o.h);
    }
}

impl<const N: usize, const NH: usize> Sub for HDual<N, NH> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: Self) -> Self {
        self -= o;
        self
    }
}

impl<const N: usize, const NH: usize> SubAssign for HDual<N, NH> {
    #[inline]
    fn sub_assign(&mut self, o: Self) {
        self.v -= o.v;
        sub_assign_arr(&mut self.d, &o.d);
        sub_assign_arr(&mut self.h, &o.h);
    }
}

impl<const N: usize, const NH: usize> Mul for HDual<N, NH> {
    type Output = Self;
    /// (ab)″ = a b″ + b a″ + a′b′ᵀ + b′a′ᵀ.
    #[inline]
    fn mul(self, o: Self) -> Self {
        let d = grad_mul(self.v, &self.d, o.v, &o.d);
        let mut h = [0.0; NH];
        let mut p = 0;
        for i in 0..N {
            let (ai, bi) = (self.d[i], o.d[i]);
            for j in 0..=i {
                h[p] = self.v * o.h[p] + o.v * self.h[p] + ai * o.d[j] + bi * self.d[j];
                p += 1;
            }
        }
        HDual { v: self.v * o.v, d, h }
    }
}

impl<const N: usize, const NH: usize> Mul<f64> for HDual<N, NH> {
    type Output = Self;
    #[inline]
    fn mul(mut self, s: f64) -> Self {
        self.v *= s;
        scale_arr(&mut self.d, s);
        scale_arr(&mut self.h, s);
        self
    }
}

impl<const N: usize, const NH: usize> Neg for HDual<N, NH> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        self * -1.0
    }
}

impl<const N: usize, const NH: usize> Real for HDual<N, NH> {
    const SECOND_ORDER: bool = true;
    #[inline]
    fn cst(v: f64) -> Self {
        #[allow(clippy::let_unit_value)]
        let () = Self::SIZE_OK;
        HDual { v, d: [0.0; N], h: [0.0; NH] }
    }
    #[inline]
    fn val(&self) -> f64 {
        self.v
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        (self.lift_c2(s, c, -s), self.lift_c2(c, -s, -c))
    }
    fn lift(self, _f: f64, _df: f64) -> Self {
        panic!("HDual::lift has no curvature: use lift_c2")
    }
    fn lift2(self, _o: Self, _f: f64, _dfx: f64, _dfy: f64) -> Self {
        panic!("HDual::lift2 has no curvature: use lift2_c2")
    }
    /// ∇g = g_x∇x + g_y∇y,
    /// ∇²g = g_x∇²x + g_y∇²y + g_xx∇x∇xᵀ + g_xy(∇x∇yᵀ + ∇y∇xᵀ) + g_yy∇y∇yᵀ.
    #[inline]
    fn lift2_c2(self, o: Self, f: f64, g: [f64; 2], hh: [f64; 3]) -> Self {
        let d = grad_lift2(g[0], &self.d, g[1], &o.d);
        let mut h = [0.0; NH];
        let mut p = 0;
        for i in 0..N {
            // row i of the curvature part: (g_xx x_i + g_xy y_i) x_j + (g_xy x_i + g_yy y_i) y_j
            let a = hh[0] * self.d[i] + hh[1] * o.d[i];
            let b = hh[1] * self.d[i] + hh[2] * o.d[i];
            for j in 0..=i {
                h[p] = g[0] * self.h[p] + g[1] * o.h[p] + a * self.d[j] + b * o.d[j];
                p += 1;
            }
        }
        HDual { v: f, d, h }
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

    #[test]
    fn second_order_rules() {
        type H = HDual<2, 3>;
        let (x0, y0) = (0.7, -1.3);
        let x = H::var(x0, 0);
        let y = H::var(y0, 1);
        let (s, c) = x.sin_cos();
        // f = sin(x) y + 2 cos(x) − x² + g(x, y) with g = exp(x y) through lift2_c2
        let e = (x0 * y0).exp();
        let g = x.lift2_c2(y, e, [y0 * e, x0 * e], [y0 * y0 * e, (1.0 + x0 * y0) * e, x0 * x0 * e]);
        let f = s * y + c * 2.0 - x * x + g;
        let (sx, cx) = x0.sin_cos();
        let fxx = -sx * y0 - 2.0 * cx - 2.0 + y0 * y0 * e;
        let fxy = cx + (1.0 + x0 * y0) * e;
        let fyy = x0 * x0 * e;
        assert!((f.d[0] - (cx * y0 - 2.0 * sx - 2.0 * x0 + y0 * e)).abs() < 1e-14);
        assert!((f.d[1] - (sx + x0 * e)).abs() < 1e-14);
        assert!((f.hess(0, 0) - fxx).abs() < 1e-14);
        assert!((f.hess(0, 1) - fxy).abs() < 1e-14);
        assert!((f.hess(1, 0) - fxy).abs() < 1e-14);
        assert!((f.hess(1, 1) - fyy).abs() < 1e-14);
        let z = (x * y).lift_c2(0.0, 2.0, 3.0);
        // ∇z = 2 (y, x), ∇²z = 2 [[0, 1], [1, 0]] + 3 (y, x)(y, x)ᵀ
        assert!((z.hess(0, 1) - (2.0 + 3.0 * x0 * y0)).abs() < 1e-14);
        assert!((z.hess(0, 0) - 3.0 * y0 * y0).abs() < 1e-14);
    }
}
