//! Statistics of the virtual study: relative changes (P Eqs. 7–9), summaries and
//! the one-tailed paired-sample t-test of P Sec. 2.2.4 (MODEL.md 10.4–10.5).
//!
//! statrs provides the Student t distribution but no test, so t is computed
//! here and p from the CDF.

pub mod compare;
pub mod multistart;
pub mod paired;
pub mod results;

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

/// Mean and sample standard deviation (n − 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub n: usize,
    pub mean: f64,
    pub sd: f64,
}

/// Mean and sample SD of `x` (SD is NaN for fewer than 2 values).
pub fn summary(x: &[f64]) -> Summary {
    let n = x.len();
    let mean = x.iter().sum::<f64>() / n as f64;
    let sd = if n > 1 { (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt() } else { f64::NAN };
    Summary { n, mean, sd }
}

/// ΔE = (E_SOFT / E_CONTROL − 1) · 100 % (P Eqs. 7–9).
pub fn relative_change_percent(soft: f64, control: f64) -> f64 {
    (soft / control - 1.0) * 100.0
}

/// Result of a paired t-test with H1: mean(a − b) < 0.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairedTTest {
    pub n: usize,
    pub mean_diff: f64,
    pub sd_diff: f64,
    pub t: f64,
    pub df: f64,
    /// One-tailed p = F_t,df(t) for H1: a < b.
    pub p_less: f64,
    /// One-tailed p for the opposite H1: a > b.
    pub p_greater: f64,
}

/// Paired one-tailed t-test of MODEL.md 10.5: D_k = a_k − b_k, t = D̄ / (s_D/√n),
/// df = n − 1, p = F_t,df(t). Returns `None` for fewer than 2 pairs or zero spread.
pub fn paired_t_test(a: &[f64], b: &[f64]) -> Option<PairedTTest> {
    assert_eq!(a.len(), b.len(), "paired samples must have equal length");
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    let s = summary(&d);
    if s.n < 2 || !(s.sd > 0.0) {
        return None;
    }
    let t = s.mean / (s.sd / (s.n as f64).sqrt());
    let df = (s.n - 1) as f64;
    let dist = StudentsT::new(0.0, 1.0, df).ok()?;
    let p_less = dist.cdf(t);
    Some(PairedTTest { n: s.n, mean_diff: s.mean, sd_diff: s.sd, t, df, p_less, p_greater: dist.sf(t) })
}

/// Elasticity of f with respect to p at (p, f) with derivative df/dp: the relative
/// change of f per relative change of p, (p / f)·df/dp (issue 14: "% change of E_met
/// per % change of the parameter").
pub fn elasticity(p: f64, f: f64, df_dp: f64) -> f64 {
    p / f * df_dp
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elasticity_is_the_relative_change_per_relative_change() {
        // f = c p^a has elasticity a everywhere.
        let (c, a, p): (f64, f64, f64) = (3.0, -1.7, 2.5);
        let f = c * p.powf(a);
        let df = c * a * p.powf(a - 1.0);
        assert!((elasticity(p, f, df) - a).abs() < 1e-12);
    }

    /// Cushny & Peebles' sleep data as used by Student (1908): paired extra hours of
    /// sleep for two drugs in 10 patients. The textbook result (e.g. R's
    /// `t.test(extra ~ group, data = sleep, paired = TRUE)`) is t = −4.0621,
    /// df = 9, two-sided p = 0.002833.
    #[test]
    fn student_sleep_data() {
        let drug1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0];
        let drug2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4];
        let r = paired_t_test(&drug1, &drug2).unwrap();
        assert!((r.t + 4.0621).abs() < 1e-4, "t = {}", r.t);
        assert_eq!(r.df, 9.0);
        assert!((2.0 * r.p_less - 0.002833).abs() < 1e-6, "p = {}", r.p_less);
        assert!((r.p_less + r.p_greater - 1.0).abs() < 1e-12);
        assert!((r.mean_diff + 1.58).abs() < 1e-12);
    }

    #[test]
    fn summary_and_relative_change() {
        let s = summary(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.mean, 2.5);
        assert!((s.sd - 1.2909944487358056).abs() < 1e-15);
        assert!((relative_change_percent(0.99, 1.0) + 1.0).abs() < 1e-12);
        assert!(paired_t_test(&[1.0, 2.0], &[1.0, 2.0]).is_none());
    }
}
