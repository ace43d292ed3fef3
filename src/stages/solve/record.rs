//! What the solve stage records: `record.json` of each item ([`SolveRecord`]),
//! the stage's `solves` and `timings` tables, and the items' multipliers tables.

use crate::contact::Eq1Params;
use crate::ingest::recording::Material;
use crate::ocp::continuation::{ItemOutcome, ItemProfile};
use crate::ocp::solver::Multipliers;
use crate::pipeline::Table;
use crate::stages::cohort::RunnerRow;
use anyhow::Result;
use serde::{Deserialize, Serialize};

/// Everything recorded about one solve (also one row of the solves table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveRecord {
    pub runner: String,
    pub subject: i64,
    pub model_index: i64,
    pub material: Material,
    pub w: f64,
    pub n_intervals: usize,
    /// IPOPT status, e.g. "Solve_Succeeded".
    pub status: String,
    /// IPOPT success and all disqualifying checks of MODEL.md 8.9 passed.
    pub success: bool,
    pub iterations: usize,
    /// Wall and CPU time of the whole item: every attempt and the polish.
    pub wall_s: f64,
    pub cpu_s: f64,
    pub objective: f64,
    /// W · E_eff.
    pub effort_term: f64,
    /// E_eff (mean cubed excitation).
    pub effort: f64,
    pub tracking_term: f64,
    /// w_reg · E_reg.
    pub reg_term: f64,
    pub constraint_violation: f64,
    pub periodicity_residual: f64,
    /// Half-cycle duration T [s].
    pub duration: f64,
    pub speed: f64,
    pub duty_factor: f64,
    pub flight_nodes: usize,
    pub peak_grf_y_bw: f64,
    /// Failed checks of the accepted solution, then notes on the other attempt
    /// ("first attempt: …", "retry (cold) not better: …", "polish rejected: …");
    /// `success` alone says whether the solution is used.
    pub check_issues: Vec<String>,
    /// Plausibility flags that do not disqualify the solution (peak GRF band; see
    /// `ocp::check_solution`). Flagged solutions are kept and counted in the report.
    #[serde(default)]
    pub check_flags: Vec<String>,
    /// Number of attempts (1, or 2 after a retry from the alternative guess).
    pub attempts: usize,
    /// Iterations and status of the exact-Hessian polish (0 and "" when not polished).
    #[serde(default)]
    pub polish_iterations: usize,
    #[serde(default)]
    pub polish_status: String,
    /// What the accepted attempt started from (item key or guess description).
    pub started_from: String,
    pub height: f64,
    pub body_mass: f64,
    /// Eq. 1 parameters used at the heel (RF) and ball (FF) points.
    pub contact_rf: Eq1Params,
    pub contact_ff: Eq1Params,
    /// Where the solver time went, by phase (absent in records made before it was kept).
    #[serde(default)]
    pub profile: ItemProfile,
}

/// Who was solved, with what (the part of a record that is not the outcome).
pub struct RecordContext<'a> {
    pub runner: &'a RunnerRow,
    pub material: &'a Material,
    pub w: f64,
    pub contact: (Eq1Params, Eq1Params),
}

impl SolveRecord {
    /// The record of an accepted item outcome.
    pub fn new(o: &ItemOutcome, c: &RecordContext<'_>) -> Self {
        let sol = &o.solution;
        let t = &sol.terms;
        SolveRecord {
            runner: c.runner.runner.clone(),
            subject: c.runner.subject,
            model_index: c.runner.model_index,
            material: c.material.clone(),
            w: c.w,
            n_intervals: sol.spec.n_intervals,
            status: o.status.clone(),
            success: o.valid,
            iterations: o.iterations,
            wall_s: o.wall_s,
            cpu_s: o.cpu_s,
            objective: t.total(),
            effort_term: t.weighted_effort(),
            effort: t.effort,
            tracking_term: t.tracking,
            reg_term: t.weighted_reg(),
            constraint_violation: sol.report.constraint_violation,
            periodicity_residual: sol.periodicity_residual,
            duration: sol.trajectory.duration,
            speed: sol.spec.speed,
            duty_factor: o.check.duty_factor,
            flight_nodes: o.check.flight_nodes,
            peak_grf_y_bw: o.check.peak_grf_y,
            check_issues: o.issues.clone(),
            check_flags: o.check.flags.clone(),
            attempts: o.attempts,
            polish_iterations: o.polish.as_ref().map_or(0, |p| p.iterations),
            polish_status: o.polish.as_ref().map(|p| p.status.clone()).unwrap_or_default(),
            started_from: o.started_from.clone(),
            height: c.runner.height_m,
            body_mass: c.runner.mass_kg,
            contact_rf: c.contact.0,
            contact_ff: c.contact.1,
            profile: o.profile,
        }
    }
}

/// One row of `starts.parquet` (studies with `[solve] starts` > 1): an item of any
/// start, with what the multi-start statistics need of its record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartRow {
    pub runner: String,
    pub material: Material,
    pub w: f64,
    /// 1 = from the generic solution, s ≥ 2 from its perturbation s.
    pub start: i64,
    pub success: bool,
    /// J at the solution.
    pub objective: f64,
    pub item: String,
    pub item_key: String,
}

impl StartRow {
    pub fn new(rec: &SolveRecord, start: u32, id: &str, key: &str) -> Self {
        StartRow {
            runner: rec.runner.clone(),
            material: rec.material.clone(),
            w: rec.w,
            start: i64::from(start),
            success: rec.success,
            objective: rec.objective,
            item: id.to_string(),
            item_key: key.to_string(),
        }
    }
}

/// One row of `solves.parquet`: a chain item's record, id and key.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveRow {
    pub runner: String,
    pub subject: i64,
    pub model_index: i64,
    pub material: Material,
    pub w: f64,
    pub status: String,
    pub success: bool,
    pub iterations: i64,
    pub objective: f64,
    pub effort_term: f64,
    pub tracking_term: f64,
    pub reg_term: f64,
    pub constraint_violation: f64,
    pub periodicity_residual: f64,
    pub duration_s: f64,
    pub duty_factor: f64,
    pub peak_grf_y_bw: f64,
    pub attempts: i64,
    pub polish_iterations: i64,
    /// `check_issues`, joined by "; ".
    pub issues: String,
    /// `check_flags`, joined by "; ".
    pub flags: String,
    pub item: String,
    pub item_key: String,
}

impl SolveRow {
    pub fn new(r: &SolveRecord, item: &str, item_key: &str) -> Self {
        SolveRow {
            runner: r.runner.clone(),
            subject: r.subject,
            model_index: r.model_index,
            material: r.material.clone(),
            w: r.w,
            status: r.status.clone(),
            success: r.success,
            iterations: r.iterations as i64,
            objective: r.objective,
            effort_term: r.effort_term,
            tracking_term: r.tracking_term,
            reg_term: r.reg_term,
            constraint_violation: r.constraint_violation,
            periodicity_residual: r.periodicity_residual,
            duration_s: r.duration,
            duty_factor: r.duty_factor,
            peak_grf_y_bw: r.peak_grf_y_bw,
            attempts: r.attempts as i64,
            polish_iterations: r.polish_iterations as i64,
            issues: r.check_issues.join("; "),
            flags: r.check_flags.join("; "),
            item: item.to_string(),
            item_key: item_key.to_string(),
        }
    }
}

/// One row of `timings.parquet`. Timings vary from run to run; keeping them
/// apart keeps `solves.parquet` reproducible.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingRow {
    pub item_key: String,
    pub wall_s: f64,
    pub cpu_s: f64,
    /// The profile's split (issue 15): the solves and the polish, wall seconds.
    #[serde(default)]
    pub solve_s: f64,
    #[serde(default)]
    pub solve_iterations: i64,
    #[serde(default)]
    pub polish_s: f64,
    #[serde(default)]
    pub polish_iterations: i64,
    /// In our callbacks, of which the Hessian.
    #[serde(default)]
    pub callbacks_s: f64,
    #[serde(default)]
    pub hessian_s: f64,
    /// In IPOPT's primal-dual system solves, of which MUMPS's analysis and back-solves.
    #[serde(default)]
    pub linear_system_s: f64,
    #[serde(default)]
    pub symbolic_s: f64,
    #[serde(default)]
    pub back_solve_s: f64,
}

impl TimingRow {
    pub fn new(item_key: &str, r: &SolveRecord) -> Self {
        let p = &r.profile;
        let both = |f: fn(&crate::ocp::continuation::PhaseTime) -> f64| f(&p.solve) + f(&p.polish);
        TimingRow {
            item_key: item_key.to_string(),
            wall_s: r.wall_s,
            cpu_s: r.cpu_s,
            solve_s: p.solve.wall_s,
            solve_iterations: p.solve.iterations as i64,
            polish_s: p.polish.wall_s,
            polish_iterations: p.polish.iterations as i64,
            callbacks_s: both(|t| t.callbacks_s),
            hessian_s: both(|t| t.hessian_s),
            linear_system_s: both(|t| t.linear_system_s),
            symbolic_s: both(|t| t.symbolic_s),
            back_solve_s: both(|t| t.back_solve_s),
        }
    }
}

/// `timings.parquet`.
pub fn timings_table(rows: &[TimingRow]) -> Result<Table> {
    Ok(Table::from_rows(rows)?
        .with_meta("note", "wall and CPU seconds of the accepted attempt, as measured when the item was solved"))
}

/// One row of `multipliers_g.parquet`: the multiplier of one constraint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConstraintMultiplier {
    pub lambda: f64,
}

/// One row of `multipliers_x.parquet`: the bound multipliers of one variable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoundMultipliers {
    pub z_l: f64,
    pub z_u: f64,
}

/// The `multipliers_g` and `multipliers_x` tables of an item.
pub fn multiplier_tables(m: &Multipliers) -> Result<(Table, Table)> {
    let g: Vec<_> = m.lambda.iter().map(|&lambda| ConstraintMultiplier { lambda }).collect();
    let x: Vec<_> = m.z_l.iter().zip(&m.z_u).map(|(&z_l, &z_u)| BoundMultipliers { z_l, z_u }).collect();
    anyhow::ensure!(m.z_l.len() == m.z_u.len(), "z_l and z_u differ in length");
    Ok((Table::from_rows(&g)?, Table::from_rows(&x)?))
}

/// Multipliers from an item's `multipliers_g` and `multipliers_x` tables.
pub fn read_multipliers(g: &Table, x: &Table) -> Result<Multipliers> {
    let g: Vec<ConstraintMultiplier> = g.rows()?;
    let x: Vec<BoundMultipliers> = x.rows()?;
    Ok(Multipliers {
        lambda: g.iter().map(|r| r.lambda).collect(),
        z_l: x.iter().map(|r| r.z_l).collect(),
        z_u: x.iter().map(|r| r.z_u).collect(),
    })
}

/// Whether the finished item in `dir` failed its checks (progress display only:
/// reads `record.json` without hash verification; an unreadable record counts as failed).
pub fn item_failed(dir: &std::path::Path) -> bool {
    let rec = std::fs::read(dir.join("record.json")).ok().and_then(|b| serde_json::from_slice::<SolveRecord>(&b).ok());
    !rec.is_some_and(|r| r.success)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::pipeline::table::assert_round_trip;

    pub fn record() -> SolveRecord {
        let p = Eq1Params { alpha1: 1.0, alpha2: 0.5, alpha3: 0.25, beta: 0.1 };
        SolveRecord {
            runner: "S001-M00".into(),
            subject: 1,
            model_index: 0,
            material: Material::soft(),
            w: 1000.0,
            n_intervals: 100,
            status: "Solve_Succeeded".into(),
            success: true,
            iterations: 10,
            wall_s: 1.5,
            cpu_s: 1.25,
            objective: 3.0,
            effort_term: 0.5,
            effort: 5e-4,
            tracking_term: 2.0,
            reg_term: 0.5,
            constraint_violation: 1e-9,
            periodicity_residual: 1e-12,
            duration: 0.33,
            speed: 3.5,
            duty_factor: 0.3,
            flight_nodes: 40,
            peak_grf_y_bw: 2.5,
            check_issues: vec!["first attempt: x".into(), "b".into()],
            check_flags: vec!["peak vertical GRF 3.6 BW outside 2–3.5".into()],
            attempts: 2,
            polish_iterations: 7,
            polish_status: "Solve_Succeeded".into(),
            started_from: "generic guess k".into(),
            height: 1.8,
            body_mass: 60.0,
            contact_rf: p,
            contact_ff: Eq1Params { beta: 0.2, ..p },
            profile: ItemProfile::default(),
        }
    }

    #[test]
    fn record_json_round_trip() {
        let r = record();
        let back: SolveRecord = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn solves_table_round_trip_with_todays_columns() {
        let rows = vec![SolveRow::new(&record(), "S001-M00/soft/W1000", "k1"), SolveRow::new(&record(), "i2", "k2")];
        assert_round_trip(&rows);
        let t = Table::from_rows(&rows).unwrap();
        let names = "runner subject model_index material w status success iterations objective effort_term \
                     tracking_term reg_term constraint_violation periodicity_residual duration_s duty_factor \
                     peak_grf_y_bw attempts polish_iterations issues flags item item_key";
        assert_eq!(t.names().join(" "), names);
        assert_eq!(t.str("issues").unwrap()[0], "first attempt: x; b");
    }

    #[test]
    fn starts_table_round_trip() {
        let rows =
            vec![StartRow::new(&record(), 1, "S001-M00/soft/W1000", "k1"), StartRow::new(&record(), 3, "i/s3", "k3")];
        assert_round_trip(&rows);
        assert_eq!(rows[1].start, 3);
    }

    #[test]
    fn timings_table_round_trip() {
        let rows = vec![TimingRow {
            item_key: "k".into(),
            wall_s: 1.5,
            cpu_s: 2.5,
            solve_s: 1.0,
            solve_iterations: 40,
            polish_s: 0.5,
            polish_iterations: 8,
            callbacks_s: 0.3,
            hessian_s: 0.25,
            linear_system_s: 0.9,
            symbolic_s: 0.05,
            back_solve_s: 0.2,
        }];
        assert_round_trip(&rows);
        let t = timings_table(&rows).unwrap();
        assert!(t.names().join(" ").starts_with("item_key wall_s cpu_s solve_s"), "{:?}", t.names());
        assert!(t.meta.contains_key("note"));
    }

    #[test]
    fn multipliers_round_trip() {
        let m = Multipliers { lambda: vec![1.0, -2.5, 3.0], z_l: vec![0.0, 1e-9], z_u: vec![2.0, 0.5] };
        let (g, x) = multiplier_tables(&m).unwrap();
        assert_eq!(g.names().join(" "), "lambda");
        assert_eq!(x.names().join(" "), "z_l z_u");
        assert_eq!(read_multipliers(&g, &x).unwrap(), m);
        assert_round_trip(&[BoundMultipliers { z_l: 1.0, z_u: 2.0 }]);
        assert_round_trip(&[ConstraintMultiplier { lambda: 1.0 }]);
    }
}
