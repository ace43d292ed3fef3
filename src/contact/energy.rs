//! Midsole hysteresis energy over sampled series (MODEL.md 6.8 and 12.5), shared by
//! the Instron fit and the simulation post-processing.
//!
//! Units: force in N and deformation in mm give N·mm = mJ; the functions named
//! `*_j` return joules.

/// Closed-loop area ∮F dδ [N·mm] of the sampled path (δ_i, F_i) by the trapezoid
/// rule, the path closed by the segment from the last sample back to the first:
///
/// ½ Σ_i (F_i + F_{i+1}) (δ_{i+1} − δ_i), indices taken cyclically.
///
/// This is exactly the (signed) shoelace area of the polygon through the samples,
/// positive for a loop whose loading branch (δ increasing) lies above its
/// unloading branch, i.e. energy absorbed by the specimen. For the open stance
/// loops of MODEL.md 6.8 and 12.5 the force is ≈ 0 at both ends, so the closing
/// segment adds ≈ 0. Unlike a right-endpoint sum, it integrates every elastic
/// (path-independent) force law to zero up to O(Δδ³) per segment.
/// Fewer than two samples enclose nothing and give 0.
pub fn loop_area_trapezoid(delta_mm: &[f64], force_n: &[f64]) -> f64 {
    let n = delta_mm.len().min(force_n.len());
    if n < 2 {
        return 0.0;
    }
    let mut acc = 0.0;
    for i in 0..n {
        let j = if i + 1 == n { 0 } else { i + 1 };
        acc += 0.5 * (force_n[i] + force_n[j]) * (delta_mm[j] - delta_mm[i]);
    }
    acc
}

/// [`loop_area_trapezoid`] in joules (N·mm × 10⁻³).
pub fn loop_area_trapezoid_j(delta_mm: &[f64], force_n: &[f64]) -> f64 {
    1e-3 * loop_area_trapezoid(delta_mm, force_n)
}

/// Open-path work ∫F dδ [N·mm] by the trapezoid rule without the closing segment.
pub fn path_work_trapezoid(delta_mm: &[f64], force_n: &[f64]) -> f64 {
    delta_mm.windows(2).zip(force_n.windows(2)).map(|(d, f)| 0.5 * (f[0] + f[1]) * (d[1] - d[0])).sum()
}

/// Dissipation form of the Eq. 1 energy loss (MODEL.md 6.8, primary): only the
/// damping term βδδ̇ dissipates over a closed loop, so
///
/// E = 10⁻³ Σ_i β δ_{i+1} δ̇²_{i+1} h  [J]
///
/// with δ in mm, δ̇ in mm/s, β in N·s/mm² and the step `h` in s. The sum runs over
/// the nodes 1..n (the right end of each of the n−1 intervals), as in MODEL.md 6.8.
pub fn dissipation_j(beta: f64, delta_mm: &[f64], delta_dot_mm_s: &[f64], h_s: f64) -> f64 {
    let s: f64 = delta_mm.iter().zip(delta_dot_mm_s).skip(1).map(|(d, v)| d * v * v).sum();
    1e-3 * beta * s * h_s
}

/// Dissipation form for non-uniform sampling: 10⁻³ Σ_i β δ_{i+1} δ̇²_{i+1} (t_{i+1} − t_i) [J].
pub fn dissipation_nonuniform_j(beta: f64, t_s: &[f64], delta_mm: &[f64], delta_dot_mm_s: &[f64]) -> f64 {
    let n = t_s.len().min(delta_mm.len()).min(delta_dot_mm_s.len());
    let s: f64 = (1..n).map(|i| delta_mm[i] * delta_dot_mm_s[i] * delta_dot_mm_s[i] * (t_s[i] - t_s[i - 1])).sum();
    1e-3 * beta * s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// A polygon inscribed in an ellipse at equal parameter steps 2π/n has the
    /// shoelace area (n/2)·a·b·sin(2π/n), which the trapezoid loop must hit exactly.
    #[test]
    fn ellipse_polygon_area_exact() {
        let (a, b, c0, f0) = (4.0, 350.0, 7.0, 900.0);
        for &n in &[7usize, 100, 10_000, 200_001] {
            // clockwise in (δ, F): loading branch on top, so the area is positive
            let d: Vec<f64> = (0..n).map(|k| c0 - a * (2.0 * PI * k as f64 / n as f64).cos()).collect();
            let f: Vec<f64> = (0..n).map(|k| f0 + b * (2.0 * PI * k as f64 / n as f64).sin()).collect();
            let exact = 0.5 * n as f64 * a * b * (2.0 * PI / n as f64).sin();
            let got = loop_area_trapezoid(&d, &f);
            assert!(((got - exact) / exact).abs() < 1e-9, "n={n}: {got} vs {exact}");
            // and it converges to πab
            if n > 100_000 {
                assert!(((got - PI * a * b) / (PI * a * b)).abs() < 1e-9);
            }
            // reversed orientation flips the sign
            let dr: Vec<f64> = d.iter().rev().copied().collect();
            let fr: Vec<f64> = f.iter().rev().copied().collect();
            assert!((loop_area_trapezoid(&dr, &fr) + got).abs() < 1e-9 * exact);
        }
    }

    /// An elastic law traversed out and back on the same samples encloses nothing.
    #[test]
    fn elastic_out_and_back_is_zero() {
        let mut d: Vec<f64> = (0..=200).map(|i| i as f64 * 0.08).collect();
        d.extend((0..200).rev().map(|i| i as f64 * 0.08));
        let f: Vec<f64> = d.iter().map(|x| 27.48 * x + 2.8 * x * x + 0.14 * x * x * x).collect();
        assert!(loop_area_trapezoid(&d, &f).abs() < 1e-9);
        assert!(path_work_trapezoid(&d, &f).abs() < 1e-9);
    }

    /// For a damping-only force βδδ̇ on δ = A sin²(πt/T) the loss is
    /// β∫δδ̇²dt = β A³ π² / (4T)·... evaluated numerically against both forms.
    #[test]
    fn dissipation_matches_loop_area_for_damping() {
        let (beta, amp, period) = (0.07, 12.0, 0.1);
        let n = 20_000;
        let h = period / n as f64;
        let t: Vec<f64> = (0..=n).map(|i| i as f64 * h).collect();
        let d: Vec<f64> = t.iter().map(|&t| amp * (PI * t / period).sin().powi(2)).collect();
        let v: Vec<f64> = t.iter().map(|&t| amp * PI / period * (2.0 * PI * t / period).sin()).collect();
        let f: Vec<f64> = d.iter().zip(&v).map(|(d, v)| 27.0 * d + beta * d * v).collect();
        // closed form: β A³ (π/T)² ∫₀ᵀ sin²(πt/T) sin²(2πt/T) dt = β A³ (π/T)² · T/4
        let exact_j = 1e-3 * beta * amp.powi(3) * (PI / period).powi(2) * period / 4.0;
        let e1 = dissipation_j(beta, &d, &v, h);
        let e2 = loop_area_trapezoid_j(&d, &f);
        let e3 = dissipation_nonuniform_j(beta, &t, &d, &v);
        assert!(((e1 - exact_j) / exact_j).abs() < 1e-6, "{e1} {exact_j}");
        assert!(((e3 - e1) / e1).abs() < 1e-12);
        assert!(((e2 - exact_j) / exact_j).abs() < 1e-6, "{e2} {exact_j}");
    }
}
