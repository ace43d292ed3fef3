//! The paired design of the virtual study (P Sec. 2.2.4, MODEL.md 10.4–10.5),
//! a material against the study's reference (the paper: SOFT against CONTROL):
//! pairing of the two materials per (runner, W) with the count of excluded pairs, the paired comparison of one measure (relative
//! changes, summaries of both groups, one-tailed paired t-test, responders), the
//! comparison of a per-muscle quantity (P Tab. 3) and group summaries.

use super::{PairedTTest, Summary, paired_t_test, relative_change_percent, summary};
use std::collections::BTreeMap;

/// Which arm of the paired design an observation belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arm {
    /// The compared material (the paper's SOFT).
    Material,
    /// The reference (the paper's CONTROL).
    Reference,
}

impl Arm {
    /// The arm of a solution of material `m` when `material` is compared with
    /// `reference`; `None` for a material in neither arm.
    pub fn of<M: PartialEq>(m: &M, material: &M, reference: &M) -> Option<Arm> {
        if m == material {
            Some(Arm::Material)
        } else if m == reference {
            Some(Arm::Reference)
        } else {
            None
        }
    }
}

/// One observation (one solve): its runner, W, arm (`None` for a material that is
/// in neither arm) and whether it is valid (the solve passed its checks).
#[derive(Debug, Clone)]
pub struct Observation<'a> {
    pub runner: &'a str,
    pub w: f64,
    pub arm: Option<Arm>,
    pub valid: bool,
}

/// A valid pair: indices of the material's and the reference's observations of one runner.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pair {
    pub runner: String,
    pub material: usize,
    pub reference: usize,
}

/// The pairs at one W (by runner name) and how many (runner, W) combinations
/// were excluded because an arm is missing or invalid.
#[derive(Debug, Clone, PartialEq)]
pub struct PairsAtW {
    pub w: f64,
    pub pairs: Vec<Pair>,
    pub excluded: usize,
}

/// The observations of one (runner, W): at most one per arm.
#[derive(Debug, Clone, Copy, Default)]
struct Cell {
    material: Option<usize>,
    reference: Option<usize>,
}

/// Pair the observations per (runner, W); one entry per distinct W in ascending
/// order, pairs ordered by runner. A pair is used only when both arms exist and
/// are valid (P Sec. 2.2.4 compares the same runner in both shoes); a later
/// observation of the same arm replaces an earlier one.
pub fn pair_by_runner(obs: &[Observation<'_>]) -> Vec<PairsAtW> {
    let mut cells: BTreeMap<(u64, &str), Cell> = BTreeMap::new();
    for (i, o) in obs.iter().enumerate() {
        let e = cells.entry((o.w.to_bits(), o.runner)).or_default();
        match o.arm {
            Some(Arm::Material) => e.material = Some(i),
            Some(Arm::Reference) => e.reference = Some(i),
            None => {}
        }
    }
    let mut ws: Vec<f64> = obs.iter().map(|o| o.w).collect();
    ws.sort_by(|a, b| a.total_cmp(b));
    ws.dedup();
    ws.into_iter()
        .map(|w| {
            let mut at = PairsAtW { w, pairs: Vec::new(), excluded: 0 };
            for ((wb, runner), cell) in &cells {
                if f64::from_bits(*wb) != w {
                    continue;
                }
                match (cell.material, cell.reference) {
                    (Some(s), Some(c)) if obs[s].valid && obs[c].valid => {
                        at.pairs.push(Pair { runner: runner.to_string(), material: s, reference: c })
                    }
                    _ => at.excluded += 1,
                }
            }
            at
        })
        .collect()
}

/// Paired comparison of one measure over the pairs of one W.
#[derive(Debug, Clone, PartialEq)]
pub struct PairedComparison {
    /// ΔE_k = (material_k / reference_k − 1)·100 % per pair (P Eqs. 7–9, there
    /// SOFT_k / CONTROL_k).
    pub delta_pct: Vec<f64>,
    pub delta: Summary,
    pub material: Summary,
    pub reference: Summary,
    /// One-tailed paired t-test on material − reference (MODEL.md 10.5); `None`
    /// for fewer than two pairs or no spread.
    pub test: Option<PairedTTest>,
    /// Responders: pairs with the material lower than the reference (ΔE < 0).
    pub n_lower: usize,
}

/// Compare paired values `material[k]`, `reference[k]` (P Eqs. 7–9, MODEL.md 10.4–10.5).
pub fn compare_paired(material: &[f64], reference: &[f64]) -> PairedComparison {
    let delta_pct: Vec<f64> = material.iter().zip(reference).map(|(a, b)| relative_change_percent(*a, *b)).collect();
    let n_lower = delta_pct.iter().filter(|d| **d < 0.0).count();
    PairedComparison {
        delta: summary(&delta_pct),
        material: summary(material),
        reference: summary(reference),
        test: paired_t_test(material, reference),
        n_lower,
        delta_pct,
    }
}

/// Both materials' summaries of a quantity and the two one-tailed paired tests
/// (P Tab. 3: "significantly lower for either material", MODEL.md 10.5 proposal).
#[derive(Debug, Clone, PartialEq)]
pub struct MaterialComparison {
    pub material: Summary,
    pub reference: Summary,
    /// `p_less` tests material < reference, `p_greater` reference < material;
    /// `None` when the groups differ in size (then they are not paired) or the
    /// test is undefined.
    pub test: Option<PairedTTest>,
}

/// Compare the per-runner values of a material and the reference, paired by
/// runner name (both lists are sorted by runner first).
pub fn compare_materials(mut material: Vec<(String, f64)>, mut reference: Vec<(String, f64)>) -> MaterialComparison {
    material.sort_by(|a, b| a.0.cmp(&b.0));
    reference.sort_by(|a, b| a.0.cmp(&b.0));
    let sv: Vec<f64> = material.iter().map(|x| x.1).collect();
    let cv: Vec<f64> = reference.iter().map(|x| x.1).collect();
    let test = if sv.len() == cv.len() { paired_t_test(&sv, &cv) } else { None };
    MaterialComparison { material: summary(&sv), reference: summary(&cv), test }
}

/// Summary of relative changes in a group, with its responder count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroupSummary {
    pub summary: Summary,
    /// Members with a negative change (the material lower than the reference).
    pub n_negative: usize,
}

/// Summaries of the values per group key, in key order.
pub fn group_summaries<K: Ord>(values: impl IntoIterator<Item = (K, f64)>) -> Vec<(K, GroupSummary)> {
    let mut groups: BTreeMap<K, Vec<f64>> = BTreeMap::new();
    for (k, v) in values {
        groups.entry(k).or_default().push(v);
    }
    groups
        .into_iter()
        .map(|(k, v)| {
            let g = GroupSummary { summary: summary(&v), n_negative: v.iter().filter(|x| **x < 0.0).count() };
            (k, g)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(runner: &str, w: f64, arm: Option<Arm>, valid: bool) -> Observation<'_> {
        Observation { runner, w, arm, valid }
    }

    #[test]
    fn pairing_counts_exclusions_per_w() {
        let o = [
            obs("b", 10.0, Some(Arm::Material), true),
            obs("b", 10.0, Some(Arm::Reference), true),
            obs("a", 10.0, Some(Arm::Material), true),
            obs("a", 10.0, Some(Arm::Reference), false),
            obs("a", 1.0, Some(Arm::Material), true),
            obs("a", 1.0, Some(Arm::Reference), true),
            obs("c", 1.0, Some(Arm::Material), true),
            obs("c", 1.0, None, true),
        ];
        let p = pair_by_runner(&o);
        assert_eq!(p.len(), 2);
        assert_eq!((p[0].w, p[0].excluded), (1.0, 1));
        assert_eq!(p[0].pairs, vec![Pair { runner: "a".into(), material: 4, reference: 5 }]);
        assert_eq!((p[1].w, p[1].excluded), (10.0, 1));
        assert_eq!(p[1].pairs, vec![Pair { runner: "b".into(), material: 0, reference: 1 }]);
    }

    #[test]
    fn paired_comparison_matches_its_parts() {
        let soft = [0.99, 1.02, 0.97, 0.95];
        let ctrl = [1.0, 1.0, 1.0, 1.0];
        let c = compare_paired(&soft, &ctrl);
        assert_eq!(c.n_lower, 3);
        assert_eq!(c.delta, summary(&c.delta_pct));
        assert_eq!(c.test, paired_t_test(&soft, &ctrl));
        assert_eq!(c.material.mean, summary(&soft).mean);
    }

    #[test]
    fn material_comparison_pairs_by_runner() {
        let s = vec![("b".to_string(), 2.0), ("a".to_string(), 1.0), ("c".to_string(), 2.5)];
        let c = vec![("a".to_string(), 1.5), ("c".to_string(), 2.0), ("b".to_string(), 3.0)];
        let m = compare_materials(s, c);
        assert_eq!(m.test, paired_t_test(&[1.0, 2.0, 2.5], &[1.5, 3.0, 2.0]));
        let m = compare_materials(vec![("a".into(), 1.0)], vec![]);
        assert!(m.test.is_none());
    }

    #[test]
    fn groups_in_key_order() {
        let g = group_summaries([("y", -1.0), ("x", 2.0), ("y", 3.0)]);
        assert_eq!(g.len(), 2);
        assert_eq!(g[0].0, "x");
        assert_eq!((g[1].1.summary.n, g[1].1.n_negative), (2, 1));
    }
}
