//! Stages `metabolics` and `statistics`: from solved problems to the paper's
//! findings (P Sec. 2.2.4 and 3; MODEL.md 10).

use super::MetabolicsSection;
use super::solution::{Solution, SolveRecord, read_solution};
use crate::contact::energy::{dissipation_j, loop_area_trapezoid_j};
use crate::metabolics::{NodeMuscles, cycle_measures};
use crate::model::MuscleParams;
use crate::model::params::{MUSCLE_NAMES, NU};
use crate::pipeline::{Artifact, RunCtx, Stage, Table};
use crate::stats::{paired_t_test, relative_change_percent, summary};
use anyhow::{Context, Result, ensure};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Cycle measures of one solve (one row of `measures.parquet`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveMeasures {
    pub e_mus: f64,
    /// W (all 16 muscles).
    pub e_mech: f64,
    pub e_mech_per_kg: f64,
    /// J/(kg m), with the basal rate.
    pub e_met: f64,
    pub e_met_no_basal: f64,
    /// Midsole energy loss of the right foot, dissipation form [J] (MODEL.md 6.8).
    pub energy_loss_j: f64,
    /// Cross-check: trapezoid loop area of F_y over δ [J].
    pub energy_loss_trapezoid_j: f64,
    pub duty_factor: f64,
    /// 2 v T [m].
    pub stride_length: f64,
    pub peak_grf_y_bw: f64,
    /// Peak right knee extension moment [N m].
    pub peak_knee_extension_moment: f64,
    /// Minimum vertical force of any contact point [N] (adhesive damping, MODEL.md 6.4).
    pub min_fy: f64,
}

fn col<'a>(t: &'a Table, name: &str) -> Result<&'a [f64]> {
    t.f64(name).with_context(|| format!("outputs table lacks `{name}`"))
}

/// Measures of one solved half cycle. `outputs` is the item's `outputs.parquet`
/// (nodes 0…N, evaluated with the collocation's backward differences), so the
/// pairing is x_{i+1} with (x_{i+1} − x_i)/h (MODEL.md 10.2, proposal).
pub fn measure_solution(
    sol: &Solution,
    outputs: &Table,
    muscles: &[MuscleParams],
    rec: &SolveRecord,
    cfg: &MetabolicsSection,
) -> Result<(SolveMeasures, Vec<crate::metabolics::MuscleMeasures>)> {
    let n = sol.n_intervals();
    ensure!(outputs.n_rows() == n + 1, "outputs have {} rows for {} nodes", outputs.n_rows(), n + 1);
    let h = sol.h();
    let f_ce: Vec<&[f64]> = MUSCLE_NAMES.iter().map(|m| col(outputs, &format!("f_ce_{m}"))).collect::<Result<_>>()?;
    let nodes: Vec<NodeMuscles> = (1..=n)
        .map(|i| NodeMuscles {
            u: sol.u[i],
            a: std::array::from_fn(|m| sol.x[i][34 + m]),
            lce: std::array::from_fn(|m| sol.x[i][18 + m]),
            lce_dot: std::array::from_fn(|m| (sol.x[i][18 + m] - sol.x[i - 1][18 + m]) / h),
            f_ce: std::array::from_fn(|m| f_ce[m][i]),
        })
        .collect();
    let effort_u: Vec<[f64; NU]> = sol.u[..n].to_vec();
    let c = cycle_measures(muscles, rec.body_mass, rec.speed, &nodes, &effort_u, cfg.basal_w_per_kg);
    // Energy loss of the right foot's two contact points (MODEL.md 6.8).
    let mut loss = 0.0;
    let mut loss_trap = 0.0;
    for (point, beta) in [("heel_r", rec.contact_rf.beta), ("ball_r", rec.contact_ff.beta)] {
        let delta: Vec<f64> = col(outputs, &format!("d_{point}"))?[..=n].iter().map(|d| 1000.0 * d).collect();
        let rate: Vec<f64> = col(outputs, &format!("d_dot_{point}"))?[..=n].iter().map(|d| 1000.0 * d).collect();
        let fy = col(outputs, &format!("fy_{point}"))?;
        loss += dissipation_j(beta, &delta, &rate, h);
        loss_trap += loop_area_trapezoid_j(&delta, &fy[..=n]);
    }
    let min_fy = ["heel_r", "ball_r", "heel_l", "ball_l"]
        .iter()
        .map(|p| col(outputs, &format!("fy_{p}")).map(|v| v.iter().copied().fold(f64::INFINITY, f64::min)))
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .fold(f64::INFINITY, f64::min);
    let knee = col(outputs, "moment_knee_r")?;
    let bw = rec.body_mass * 9.81;
    let (gr, gl) = (col(outputs, "grf_y_r")?, col(outputs, "grf_y_l")?);
    let thr = cfg.stance_threshold_bw * bw;
    let stance = (0..n).map(|i| usize::from(gr[i] > thr) + usize::from(gl[i] > thr)).sum::<usize>();
    let m = SolveMeasures {
        e_mus: c.e_mus,
        e_mech: c.e_mech,
        e_mech_per_kg: c.e_mech_per_kg,
        e_met: c.e_met,
        e_met_no_basal: c.e_met_no_basal,
        energy_loss_j: loss,
        energy_loss_trapezoid_j: loss_trap,
        duty_factor: stance as f64 / (2 * n) as f64,
        stride_length: 2.0 * rec.speed * sol.duration,
        peak_grf_y_bw: gr[..n].iter().chain(&gl[..n]).copied().fold(f64::NEG_INFINITY, f64::max) / bw,
        peak_knee_extension_moment: knee[..n].iter().copied().fold(f64::NEG_INFINITY, f64::max),
        min_fy,
    };
    Ok((m, c.muscles))
}

/// Variables of the Fig. 7 curves: (column in `outputs`/`solution`, label, scale).
const CURVES: [(&str, &str); 16] = [
    ("grf_x", "GRF x [BW]"),
    ("grf_y", "GRF y [BW]"),
    ("hip_flexion", "hip angle [deg]"),
    ("knee_angle", "knee angle [deg]"),
    ("ankle_angle", "ankle angle [deg]"),
    ("moment_hip", "hip moment [N m]"),
    ("moment_knee", "knee moment [N m]"),
    ("moment_ankle", "ankle moment [N m]"),
    ("u_Iliopsoas", "iliopsoas excitation"),
    ("u_Glutei", "glutei excitation"),
    ("u_Hamstrings", "hamstrings excitation"),
    ("u_Rectus", "rectus femoris excitation"),
    ("u_Vasti", "vasti excitation"),
    ("u_Gastroc", "gastrocnemius excitation"),
    ("u_Soleus", "soleus excitation"),
    ("u_TibialisAnt", "tibialis anterior excitation"),
];

/// Labels of the Fig. 7 curve variables.
pub fn curve_labels() -> BTreeMap<&'static str, &'static str> {
    CURVES.iter().copied().collect()
}

/// Right-leg curves over a full gait cycle (2N points): the right side over the
/// simulated half cycle followed by the left side (its mirror image).
fn gait_cycle_curves(
    sol: &Solution,
    solution: &Table,
    outputs: &Table,
    body_weight: f64,
) -> Result<Vec<(String, Vec<f64>)>> {
    let n = sol.n_intervals();
    let mut out = Vec::new();
    for (var, _) in CURVES {
        let (src, scale) = match var {
            "grf_x" | "grf_y" => (outputs, 1.0 / body_weight),
            "hip_flexion" | "knee_angle" | "ankle_angle" => (solution, 180.0 / std::f64::consts::PI),
            v if v.starts_with("moment_") => (outputs, 1.0),
            _ => (solution, 1.0),
        };
        let r = src.f64(&format!("{var}_r"))?;
        let l = src.f64(&format!("{var}_l"))?;
        let v: Vec<f64> = r[..n].iter().chain(&l[..n]).map(|x| x * scale).collect();
        out.push((var.to_string(), v));
    }
    Ok(out)
}

/// Identity of a solve item in the solve stage's `solves.parquet`.
struct ItemRef {
    record: SolveRecord,
    key: String,
}

fn solves_of(solve: &Artifact) -> Result<Vec<ItemRef>> {
    let t = solve.table("solves")?;
    let keys = t.str("item_key")?;
    let mut v = Vec::with_capacity(keys.len());
    for (i, key) in keys.iter().enumerate() {
        let dir = solve.dir.parent().context("solve artifact has no parent")?.join("items").join(key);
        let text = std::fs::read_to_string(dir.join("record.json")).with_context(|| format!("solve item {key}"))?;
        let record: SolveRecord = serde_json::from_str(&text)?;
        ensure!(record.runner == t.str("runner")?[i], "solves table and item {key} disagree");
        v.push(ItemRef { record, key: key.clone() });
    }
    Ok(v)
}

/// Stage `metabolics`: per solve E_mus, E_mech, E_met, per-muscle values, midsole
/// energy loss and gait descriptors; plus the curves behind Fig. 7.
pub struct Metabolics;

impl Stage<super::StudyConfig> for Metabolics {
    fn name(&self) -> &'static str {
        "metabolics"
    }
    fn version(&self) -> &'static str {
        "1"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["cohort", "solve"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let cfg = &config.metabolics;
        let cohort = ctx.input("cohort")?.clone();
        let solve = ctx.input("solve")?.clone();
        let muscles_by_runner = super::cohort::muscles_by_runner(&cohort)?;
        let items = solves_of(&solve)?;
        let store_items = solve.dir.parent().context("no parent")?.join("items");
        let rows: Vec<Result<_>> = {
            use rayon::prelude::*;
            items
                .par_iter()
                .map(|it| {
                    let dir = store_items.join(&it.key);
                    let solution = Table::read_parquet(&dir.join("solution.parquet"))?;
                    let outputs = Table::read_parquet(&dir.join("outputs.parquet"))?;
                    let sol = read_solution(&solution)?;
                    let muscles = muscles_by_runner
                        .get(&it.record.runner)
                        .with_context(|| format!("runner {} not in cohort", it.record.runner))?;
                    let (m, per) = measure_solution(&sol, &outputs, muscles, &it.record, &cfg)?;
                    let curves = gait_cycle_curves(&sol, &solution, &outputs, it.record.body_mass * 9.81)?;
                    Ok((m, per, curves))
                })
                .collect()
        };
        let mut m_rows = Vec::new();
        for (it, r) in items.iter().zip(rows) {
            m_rows.push((it, r.with_context(|| format!("solve item {}", it.key))?));
        }
        // measures.parquet
        let rec = |f: &dyn Fn(&SolveRecord) -> f64| m_rows.iter().map(|(it, _)| f(&it.record)).collect::<Vec<f64>>();
        let mea = |f: &dyn Fn(&SolveMeasures) -> f64| m_rows.iter().map(|(_, r)| f(&r.0)).collect::<Vec<f64>>();
        let t = Table::new()
            .with("runner", m_rows.iter().map(|(it, _)| it.record.runner.clone()).collect::<Vec<_>>())
            .with("subject", m_rows.iter().map(|(it, _)| it.record.subject).collect::<Vec<_>>())
            .with("model_index", m_rows.iter().map(|(it, _)| it.record.model_index).collect::<Vec<_>>())
            .with("material", m_rows.iter().map(|(it, _)| it.record.material.clone()).collect::<Vec<_>>())
            .with("w", rec(&|r| r.w))
            .with("success", m_rows.iter().map(|(it, _)| it.record.success).collect::<Vec<_>>())
            .with("status", m_rows.iter().map(|(it, _)| it.record.status.clone()).collect::<Vec<_>>())
            .with("objective", rec(&|r| r.objective))
            .with("duration_s", rec(&|r| r.duration))
            .with("e_mus", mea(&|m| m.e_mus))
            .with("e_mech_w", mea(&|m| m.e_mech))
            .with("e_mech_w_per_kg", mea(&|m| m.e_mech_per_kg))
            .with("e_met_j_per_kg_m", mea(&|m| m.e_met))
            .with("e_met_no_basal_j_per_kg_m", mea(&|m| m.e_met_no_basal))
            .with("energy_loss_j", mea(&|m| m.energy_loss_j))
            .with("energy_loss_trapezoid_j", mea(&|m| m.energy_loss_trapezoid_j))
            .with("duty_factor", mea(&|m| m.duty_factor))
            .with("stride_length_m", mea(&|m| m.stride_length))
            .with("peak_grf_y_bw", mea(&|m| m.peak_grf_y_bw))
            .with("peak_knee_extension_moment_nm", mea(&|m| m.peak_knee_extension_moment))
            .with("min_fy_n", mea(&|m| m.min_fy))
            .with("item_key", m_rows.iter().map(|(it, _)| it.key.clone()).collect::<Vec<_>>())
            .with_meta("basal_w_per_kg", format!("{:?}", cfg.basal_w_per_kg))
            .with_meta("pairing", "x_{i+1} with (x_{i+1}-x_i)/h")
            .with_meta("stance_threshold_bw", format!("{:?}", cfg.stance_threshold_bw));
        ctx.out.write_table("measures", &t)?;
        // muscles.parquet (per single muscle, left/right averaged)
        let mut mt: (Vec<String>, Vec<String>, Vec<f64>, Vec<String>, Vec<f64>, Vec<f64>, Vec<f64>) =
            Default::default();
        for (it, (_, per, _)) in &m_rows {
            for p in per {
                mt.0.push(it.record.runner.clone());
                mt.1.push(it.record.material.clone());
                mt.2.push(it.record.w);
                mt.3.push(p.muscle.clone());
                mt.4.push(p.mean_activation);
                mt.5.push(p.e_mech);
                mt.6.push(p.e_met);
            }
        }
        let t = Table::new()
            .with("runner", mt.0)
            .with("material", mt.1)
            .with("w", mt.2)
            .with("muscle", mt.3)
            .with("mean_activation", mt.4)
            .with("e_mech_w", mt.5)
            .with("e_met_j_per_kg_m", mt.6);
        ctx.out.write_table("muscles", &t)?;
        // curves.parquet (long format, Fig. 7)
        let mut ct: (Vec<String>, Vec<String>, Vec<f64>, Vec<String>, Vec<i64>, Vec<f64>) = Default::default();
        for (it, (_, _, curves)) in &m_rows {
            if !it.record.success {
                continue;
            }
            for (var, v) in curves {
                for (i, y) in v.iter().enumerate() {
                    ct.0.push(it.record.runner.clone());
                    ct.1.push(it.record.material.clone());
                    ct.2.push(it.record.w);
                    ct.3.push(var.clone());
                    ct.4.push(i as i64);
                    ct.5.push(*y);
                }
            }
        }
        let t = Table::new()
            .with("runner", ct.0)
            .with("material", ct.1)
            .with("w", ct.2)
            .with("variable", ct.3)
            .with("sample", ct.4)
            .with("value", ct.5)
            .with_meta("sample", "0..2N-1 over the right leg's gait cycle (right half, then mirrored left half)");
        ctx.out.write_table("curves", &t)?;
        ctx.note("solves", m_rows.len());
        ctx.note("failed_solves", m_rows.iter().filter(|(it, _)| !it.record.success).count());
        Ok(())
    }
}

/// Stage `statistics`: paired comparisons SOFT vs CONTROL per W (P Eqs. 7–9,
/// one-tailed paired t-tests), per-muscle table (P Tab. 3), groups by tracked
/// subject and foot-strike pattern, energy loss.
pub struct Statistics;

/// Measures compared (column in measures.parquet, short name).
const MEASURES: [(&str, &str); 5] = [
    ("e_mus", "E_mus"),
    ("e_mech_w", "E_mech"),
    ("e_met_j_per_kg_m", "E_met"),
    ("energy_loss_j", "energy_loss"),
    ("peak_knee_extension_moment_nm", "peak_knee_moment"),
];

impl Stage<super::StudyConfig> for Statistics {
    fn name(&self) -> &'static str {
        "statistics"
    }
    fn version(&self) -> &'static str {
        "1"
    }
    fn inputs(&self) -> &'static [&'static str] {
        &["cohort", "metabolics"]
    }
    fn run(&self, ctx: &mut RunCtx<'_>, config: &super::StudyConfig) -> Result<()> {
        let cfg = &config.statistics;
        let runners = ctx.input("cohort")?.table("runners")?;
        let strike: BTreeMap<String, String> =
            runners.str("runner")?.iter().cloned().zip(runners.str("foot_strike_right")?.iter().cloned()).collect();
        let m = ctx.input("metabolics")?.table("measures")?;
        let (runner, material, w, ok, subject) =
            (m.str("runner")?, m.str("material")?, m.f64("w")?, m.bool("success")?, m.i64("subject")?);
        // pair rows: (w bits, runner) -> (soft row, control row)
        let mut pairs: BTreeMap<(u64, String), (Option<usize>, Option<usize>)> = BTreeMap::new();
        for i in 0..m.n_rows() {
            let e = pairs.entry((w[i].to_bits(), runner[i].clone())).or_default();
            match material[i].as_str() {
                "soft" => e.0 = Some(i),
                "control" => e.1 = Some(i),
                _ => {}
            }
        }
        let mut ws: Vec<f64> = w.to_vec();
        ws.sort_by(|a, b| a.total_cmp(b));
        ws.dedup();
        // deltas.parquet and tests.parquet
        let mut d_cols: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
        let (mut d_runner, mut d_subject, mut d_strike, mut d_w) = (vec![], vec![], vec![], vec![]);
        let mut tests: Vec<(f64, String, usize, usize, f64, f64, f64, f64, f64, f64, usize, f64, f64)> = vec![];
        for &wv in &ws {
            let mut good = vec![];
            let mut excluded = 0usize;
            for ((wb, r), (s, c)) in &pairs {
                if f64::from_bits(*wb) != wv {
                    continue;
                }
                match (s, c) {
                    (Some(s), Some(c)) if ok[*s] && ok[*c] => good.push((r.clone(), *s, *c)),
                    _ => excluded += 1,
                }
            }
            for (r, s, _) in &good {
                d_runner.push(r.clone());
                d_subject.push(subject[*s]);
                d_strike.push(strike.get(r).cloned().unwrap_or_default());
                d_w.push(wv);
            }
            for (col, name) in MEASURES {
                let v = m.f64(col)?;
                let soft: Vec<f64> = good.iter().map(|(_, s, _)| v[*s]).collect();
                let ctrl: Vec<f64> = good.iter().map(|(_, _, c)| v[*c]).collect();
                let delta: Vec<f64> = soft.iter().zip(&ctrl).map(|(a, b)| relative_change_percent(*a, *b)).collect();
                d_cols.entry(name).or_default().extend(delta.iter().copied());
                let sd = summary(&delta);
                let (ss, sc) = (summary(&soft), summary(&ctrl));
                let t = paired_t_test(&soft, &ctrl);
                tests.push((
                    wv,
                    name.to_string(),
                    good.len(),
                    excluded,
                    sd.mean,
                    sd.sd,
                    t.map_or(f64::NAN, |t| t.t),
                    t.map_or(f64::NAN, |t| t.df),
                    t.map_or(f64::NAN, |t| t.p_less),
                    t.map_or(f64::NAN, |t| t.p_greater),
                    delta.iter().filter(|d| **d < 0.0).count(),
                    ss.mean,
                    sc.mean,
                ));
            }
        }
        let mut dt = Table::new()
            .with("runner", d_runner)
            .with("subject", d_subject)
            .with("foot_strike_right", d_strike.clone())
            .with("w", d_w.clone());
        for (_, name) in MEASURES {
            dt.push(&format!("delta_{name}_pct"), d_cols.remove(name).unwrap_or_default());
        }
        ctx.out.write_table("deltas", &dt)?;
        let tt = Table::new()
            .with("w", tests.iter().map(|t| t.0).collect::<Vec<_>>())
            .with("measure", tests.iter().map(|t| t.1.clone()).collect::<Vec<_>>())
            .with("n_pairs", tests.iter().map(|t| t.2 as i64).collect::<Vec<_>>())
            .with("n_excluded", tests.iter().map(|t| t.3 as i64).collect::<Vec<_>>())
            .with("mean_delta_pct", tests.iter().map(|t| t.4).collect::<Vec<_>>())
            .with("sd_delta_pct", tests.iter().map(|t| t.5).collect::<Vec<_>>())
            .with("t", tests.iter().map(|t| t.6).collect::<Vec<_>>())
            .with("df", tests.iter().map(|t| t.7).collect::<Vec<_>>())
            .with("p_soft_lower", tests.iter().map(|t| t.8).collect::<Vec<_>>())
            .with("p_soft_higher", tests.iter().map(|t| t.9).collect::<Vec<_>>())
            .with("n_soft_lower", tests.iter().map(|t| t.10 as i64).collect::<Vec<_>>())
            .with("mean_soft", tests.iter().map(|t| t.11).collect::<Vec<_>>())
            .with("mean_control", tests.iter().map(|t| t.12).collect::<Vec<_>>())
            .with("significant", tests.iter().map(|t| t.8 < cfg.alpha).collect::<Vec<_>>())
            .with_meta("test", "one-tailed paired t-test, D = SOFT - CONTROL, p = F_t(df)(t) (MODEL.md 10.5)")
            .with_meta("alpha", format!("{:?}", cfg.alpha));
        ctx.out.write_table("tests", &tt)?;
        // Table 3: per muscle and W, mean ± SD per material and both one-tailed tests.
        let mt = ctx.input("metabolics")?.table("muscles")?;
        let (mr, mm, mw, mu) = (mt.str("runner")?, mt.str("material")?, mt.f64("w")?, mt.str("muscle")?);
        let ok_pair: std::collections::BTreeSet<(u64, String)> =
            dt.str("runner")?.iter().zip(&d_w).map(|(r, w)| (w.to_bits(), r.clone())).collect();
        let mut rows: BTreeMap<(u64, usize, &str), (Vec<(String, f64)>, Vec<(String, f64)>)> = BTreeMap::new();
        let order: BTreeMap<&str, usize> =
            MUSCLE_NAMES[..8].iter().enumerate().map(|(i, n)| (n.trim_end_matches("_r"), i)).collect();
        for (qi, q) in ["mean_activation", "e_mech_w", "e_met_j_per_kg_m"].iter().enumerate() {
            let v = mt.f64(q)?;
            for i in 0..mt.n_rows() {
                if !ok_pair.contains(&(mw[i].to_bits(), mr[i].clone())) {
                    continue;
                }
                let k = *order.get(mu[i].as_str()).unwrap_or(&99) * 3 + qi;
                let e = rows.entry((mw[i].to_bits(), k, q)).or_default();
                if mm[i] == "soft" { e.0.push((mr[i].clone(), v[i])) } else { e.1.push((mr[i].clone(), v[i])) }
            }
        }
        let mut t3: (Vec<f64>, Vec<String>, Vec<String>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) =
            Default::default();
        for ((wb, k, q), (mut s, mut c)) in rows {
            s.sort_by(|a, b| a.0.cmp(&b.0));
            c.sort_by(|a, b| a.0.cmp(&b.0));
            let sv: Vec<f64> = s.iter().map(|x| x.1).collect();
            let cv: Vec<f64> = c.iter().map(|x| x.1).collect();
            let (ss, sc) = (summary(&sv), summary(&cv));
            let t = if sv.len() == cv.len() { paired_t_test(&sv, &cv) } else { None };
            t3.0.push(f64::from_bits(wb));
            t3.1.push(MUSCLE_NAMES[(k / 3).min(7)].trim_end_matches("_r").to_string());
            t3.2.push(q.to_string());
            t3.3.push(ss.mean);
            t3.4.push(ss.sd);
            t3.5.push(sc.mean);
            t3.6.push(sc.sd);
            t3.7.push(t.map_or(f64::NAN, |t| t.p_less));
            t3.8.push(t.map_or(f64::NAN, |t| t.p_greater));
        }
        let t = Table::new()
            .with("w", t3.0)
            .with("muscle", t3.1)
            .with("quantity", t3.2)
            .with("soft_mean", t3.3)
            .with("soft_sd", t3.4)
            .with("control_mean", t3.5)
            .with("control_sd", t3.6)
            .with("p_soft_lower", t3.7)
            .with("p_control_lower", t3.8)
            .with_meta("test", "two one-tailed paired t-tests (MODEL.md 10.5 proposal)");
        ctx.out.write_table("muscle_table", &t)?;
        // ΔE_met by tracked subject and by foot strike.
        let de = dt.f64("delta_E_met_pct")?;
        let subj = dt.i64("subject")?;
        let mut groups: BTreeMap<(u64, String, String), Vec<f64>> = BTreeMap::new();
        for i in 0..dt.n_rows() {
            groups.entry((d_w[i].to_bits(), "subject".into(), format!("S{:03}", subj[i]))).or_default().push(de[i]);
            groups.entry((d_w[i].to_bits(), "foot_strike".into(), d_strike[i].clone())).or_default().push(de[i]);
        }
        let mut g: (Vec<f64>, Vec<String>, Vec<String>, Vec<i64>, Vec<f64>, Vec<f64>, Vec<i64>) = Default::default();
        for ((wb, by, name), v) in groups {
            let s = summary(&v);
            g.0.push(f64::from_bits(wb));
            g.1.push(by);
            g.2.push(name);
            g.3.push(s.n as i64);
            g.4.push(s.mean);
            g.5.push(s.sd);
            g.6.push(v.iter().filter(|x| **x < 0.0).count() as i64);
        }
        let t = Table::new()
            .with("w", g.0)
            .with("group_by", g.1)
            .with("group", g.2)
            .with("n", g.3)
            .with("mean_delta_E_met_pct", g.4)
            .with("sd_delta_E_met_pct", g.5)
            .with("n_soft_lower", g.6);
        ctx.out.write_table("groups", &t)?;
        Ok(())
    }
}
