//! Tracked signals and tracking data of the objective (MODEL.md 8.3, 8.4).

use std::path::Path;

use anyhow::{Context, bail};

use crate::model::params::COORD_NAMES;

/// Names of the gait model's auxiliary outputs (`ImplicitDynamics::outputs_at`), GRF in BW.
pub const GAIT_OUTPUT_NAMES: [&str; 4] = ["GRF_x_r", "GRF_y_r", "GRF_x_l", "GRF_y_l"];

/// What a tracked signal s_j(x) is (MODEL.md 8.4 step 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SignalKind {
    /// The state component x[k] (e.g. a joint angle, k = 3…8).
    State(usize),
    /// The dynamics output y[k] of `outputs_at` (e.g. GRF in BW).
    Output(usize),
}

/// One tracked signal: measured mean m_{j,i} and variance σ²_{j,i} at nodes i = 0…N−1.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedSignal {
    pub name: String,
    pub kind: SignalKind,
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
}

/// The tracking data of one problem: n_s signals, each given at the N nodes 0…N−1
/// (already resampled and variance-floored, MODEL.md 8.4 steps 1–2).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrackingData {
    pub signals: Vec<TrackedSignal>,
}

/// Map a gait signal name to its kind: coordinates (MODEL.md 3.2) are states
/// 0…8, `GRF_*` are the outputs 0…3.
pub fn gait_signal_kind(name: &str) -> Option<SignalKind> {
    if let Some(k) = COORD_NAMES.iter().position(|c| *c == name) {
        return Some(SignalKind::State(k));
    }
    GAIT_OUTPUT_NAMES.iter().position(|c| *c == name).map(SignalKind::Output)
}

impl TrackingData {
    /// n_s.
    pub fn n_signals(&self) -> usize {
        self.signals.len()
    }

    /// Number of nodes N the data are given at (0 if empty).
    pub fn n_nodes(&self) -> usize {
        self.signals.first().map_or(0, |s| s.mean.len())
    }

    /// Check that every signal has `n` nodes and positive finite variances.
    pub fn validate(&self, n: usize) -> anyhow::Result<()> {
        for s in &self.signals {
            if s.mean.len() != n || s.var.len() != n {
                bail!("tracked signal {} has {} nodes, the problem has N = {n}", s.name, s.mean.len());
            }
            if let Some(i) = s.var.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
                bail!("tracked signal {} has variance {} at node {i}", s.name, s.var[i]);
            }
            if let Some(i) = s.mean.iter().position(|v| !v.is_finite()) {
                bail!("tracked signal {} has mean {} at node {i}", s.name, s.mean[i]);
            }
        }
        Ok(())
    }

    /// The signal called `name`.
    pub fn signal(&self, name: &str) -> Option<&TrackedSignal> {
        self.signals.iter().find(|s| s.name == name)
    }

    /// Read a node-resampled tracking table (CSV, header `node,phase,variable,mean,<var>`
    /// where the variance column is `var_floored` or `var`); names are resolved with
    /// `kind_of` (e.g. [`gait_signal_kind`]). Signals keep their first-appearance order.
    pub fn from_csv(path: &Path, kind_of: impl Fn(&str) -> Option<SignalKind>) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse_csv(&text, &path.display().to_string(), kind_of)
    }

    /// [`TrackingData::from_csv`] on text; `origin` names the source in errors.
    pub fn parse_csv(text: &str, origin: &str, kind_of: impl Fn(&str) -> Option<SignalKind>) -> anyhow::Result<Self> {
        let mut lines = text.lines().enumerate();
        let Some((_, header)) = lines.next() else { bail!("{origin}: empty file") };
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        let col = |name: &str| cols.iter().position(|c| *c == name);
        let (Some(c_node), Some(c_var_name), Some(c_mean)) = (col("node"), col("variable"), col("mean")) else {
            bail!("{origin}:1: header needs columns node, variable, mean; found {header:?}");
        };
        let Some(c_var) = col("var_floored").or_else(|| col("var")) else {
            bail!("{origin}:1: header needs a variance column var_floored or var");
        };
        let mut data = TrackingData::default();
        for (ln, line) in lines {
            let ln = ln + 1;
            if line.trim().is_empty() {
                continue;
            }
            let f: Vec<&str> = line.split(',').map(str::trim).collect();
            let get =
                |c: usize| f.get(c).copied().with_context(|| format!("{origin}:{ln}: missing column {}", cols[c]));
            let num = |c: usize| -> anyhow::Result<f64> {
                let s = get(c)?;
                s.parse::<f64>().with_context(|| format!("{origin}:{ln}: column {}: not a number: {s:?}", cols[c]))
            };
            let node: usize = get(c_node)?.parse().with_context(|| format!("{origin}:{ln}: column node"))?;
            let name = get(c_var_name)?;
            let (mean, var) = (num(c_mean)?, num(c_var)?);
            let idx = match data.signals.iter().position(|s| s.name == name) {
                Some(k) => k,
                None => {
                    let kind =
                        kind_of(name).with_context(|| format!("{origin}:{ln}: unknown tracked signal {name:?}"))?;
                    data.signals.push(TrackedSignal { name: name.into(), kind, mean: vec![], var: vec![] });
                    data.signals.len() - 1
                }
            };
            let s = &mut data.signals[idx];
            if node != s.mean.len() {
                bail!("{origin}:{ln}: signal {name}: expected node {}, found {node}", s.mean.len());
            }
            s.mean.push(mean);
            s.var.push(var);
        }
        let n = data.n_nodes();
        data.validate(n).with_context(|| origin.to_string())?;
        Ok(data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_reports_errors_with_line() {
        let ok = "node,phase,variable,mean,var_floored\n0,0,knee_angle_r,-0.1,0.01\n1,0.5,knee_angle_r,-0.2,0.02\n\
                  0,0,GRF_y_l,0.0,0.0004\n1,0.5,GRF_y_l,0.1,0.0004\n";
        let d = TrackingData::parse_csv(ok, "t.csv", gait_signal_kind).unwrap();
        assert_eq!(d.n_signals(), 2);
        assert_eq!(d.signals[0].kind, SignalKind::State(4));
        assert_eq!(d.signals[1].kind, SignalKind::Output(3));
        assert_eq!(d.signals[1].mean, vec![0.0, 0.1]);
        let bad = "node,phase,variable,mean,var_floored\n0,0,knee_angle_r,x,0.01\n";
        let e = TrackingData::parse_csv(bad, "t.csv", gait_signal_kind).unwrap_err();
        assert!(format!("{e:#}").contains("t.csv:2"), "{e:#}");
        let unknown = "node,phase,variable,mean,var\n0,0,elbow,1,1\n";
        assert!(TrackingData::parse_csv(unknown, "u.csv", gait_signal_kind).is_err());
    }
}
