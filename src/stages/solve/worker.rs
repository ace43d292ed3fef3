//! `midsole worker solve`: one subject's generic guess, one chain, or one item of
//! a chain, in its own process (MUMPS is not thread-safe, coin-or/Ipopt#733).
//! [`WorkerArgs`] is both the parsed command line and the one place that
//! spells it for the processes the solve stage starts.

use super::chain::{ChainMode, ensure_guess, solve_chain};
use super::inputs::{ChainId, SolveInputs};
use crate::ingest::recording::Material;
use crate::pipeline::{Artifact, Store};
use anyhow::{Result, anyhow, bail};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// What every worker command takes: the study, the store and the input artifacts.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct WorkerBase {
    #[arg(long)]
    pub study: PathBuf,
    #[arg(long)]
    pub store: PathBuf,
    /// Input artifact keys, `stage=key,…`.
    #[arg(long)]
    pub inputs: String,
}

impl WorkerBase {
    /// The base of a run's workers: its study file, store and input artifact keys.
    pub fn new(study: &std::path::Path, store: &Store, input_keys: &BTreeMap<String, String>) -> Self {
        WorkerBase { study: study.to_path_buf(), store: store.root().to_path_buf(), inputs: inputs_arg(input_keys) }
    }

    /// `worker KIND --study … --store … --inputs …`, the start of a worker's command line.
    pub fn to_args(&self, kind: &str) -> Vec<String> {
        vec![
            "worker".into(),
            kind.into(),
            "--study".into(),
            self.study.display().to_string(),
            "--store".into(),
            self.store.display().to_string(),
            "--inputs".into(),
            self.inputs.clone(),
        ]
    }
}

/// Arguments of `midsole worker solve`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct WorkerArgs {
    #[command(flatten)]
    pub base: WorkerBase,
    /// Solve this subject's generic guess.
    #[arg(long)]
    pub subject: Option<i64>,
    /// Solve this chain, `RUNNER/MATERIAL`.
    #[arg(long)]
    pub chain: Option<String>,
    /// With --chain: solve only this item (index into the W list) in this process.
    #[arg(long)]
    pub item: Option<usize>,
}

/// The `--inputs` value for the given input artifact keys.
pub fn inputs_arg(keys: &BTreeMap<String, String>) -> String {
    keys.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(",")
}

/// The `--chain` value of a chain: `RUNNER/MATERIAL` for start 1, `RUNNER/MATERIAL/sK`
/// for start K ≥ 2.
pub fn chain_arg(c: &ChainId) -> String {
    let base = format!("{}/{}", c.runner, c.material.as_str());
    if c.start == 1 { base } else { format!("{base}/s{}", c.start) }
}

/// The chain named by a `--chain` value ([`chain_arg`]).
pub fn parse_chain_arg(arg: &str) -> Result<ChainId> {
    let bad = || anyhow!("--chain {arg}: must be RUNNER/MATERIAL or RUNNER/MATERIAL/sK");
    let mut parts = arg.split('/');
    let (Some(runner), Some(material)) = (parts.next(), parts.next()) else { return Err(bad()) };
    let start = match parts.next() {
        None => 1,
        Some(s) => s.strip_prefix('s').and_then(|k| k.parse::<u32>().ok()).filter(|k| *k >= 2).ok_or_else(bad)?,
    };
    if parts.next().is_some() {
        return Err(bad());
    }
    let material: Material = material.parse().map_err(|e| anyhow!("--chain {arg}: {e}"))?;
    Ok(ChainId { runner: runner.to_string(), material, start })
}

impl WorkerArgs {
    /// The command line (after the executable) that runs this worker.
    pub fn to_args(&self) -> Vec<String> {
        let mut v = self.base.to_args("solve");
        if let Some(s) = self.subject {
            v.extend(["--subject".into(), s.to_string()]);
        }
        if let Some(c) = &self.chain {
            v.extend(["--chain".into(), c.clone()]);
        }
        if let Some(k) = self.item {
            v.extend(["--item".into(), k.to_string()]);
        }
        v
    }
}

/// What every worker process loads: the study, the store and the solve inputs
/// from the input artifact keys of `--inputs` ([`inputs_arg`]).
pub fn load_worker_inputs(base: &WorkerBase) -> Result<(crate::stages::StudyConfig, Store, SolveInputs)> {
    let (_, config) = crate::stages::load_study(&base.study)?;
    let store = Store::open(&base.store)?;
    // MUMPS's orderings, computed once per graph for the whole store.
    crate::ocp::ordering::keep_in(store.root());
    let mut keys = BTreeMap::new();
    for kv in base.inputs.split(',').filter(|s| !s.is_empty()) {
        let (k, v) = kv.split_once('=').ok_or_else(|| anyhow!("bad --inputs entry `{kv}`"))?;
        keys.insert(k.to_string(), v.to_string());
    }
    let get = |stage: &str| -> Result<Option<Artifact>> {
        match keys.get(stage) {
            Some(k) => {
                Ok(Some(store.lookup(stage, false, k)?.ok_or_else(|| anyhow!("input {stage}/{k} not in the store"))?))
            }
            None => Ok(None),
        }
    };
    let inp = SolveInputs::load(
        &config,
        &get("cohort")?.ok_or_else(|| anyhow!("--inputs lacks cohort"))?,
        &get("tracking")?.ok_or_else(|| anyhow!("--inputs lacks tracking"))?,
        get("fit_contact")?.as_ref(),
    )?;
    Ok((config, store, inp))
}

/// Entry point of `midsole worker solve`.
pub fn worker(args: &WorkerArgs) -> Result<()> {
    let (_, store, inp) = load_worker_inputs(&args.base)?;
    match (args.subject, &args.chain) {
        (Some(s), None) => ensure_guess(&store, &inp, s).map(|_| ()),
        (None, Some(c)) => {
            let chain = parse_chain_arg(c)?;
            let exe = crate::pipeline::workers::worker_exe()?;
            // SAFETY: getppid has no preconditions.
            let parent = unsafe { libc::getppid() };
            // Item k of `chain` in a fresh worker process (one solve per process).
            let spawn_item = |chain: &str, k: usize| -> Result<()> {
                // The parent-death signal stops a running item; this stops the next one
                // from starting if the run that wanted it is gone.
                if crate::pipeline::workers::parent_gone(parent) {
                    bail!("{chain}: the run that started this worker is gone; item {k} not started");
                }
                let item = WorkerArgs { chain: Some(chain.to_string()), item: Some(k), ..args.clone() };
                let out = crate::pipeline::workers::worker_command(&exe).args(item.to_args()).output()?;
                if !out.status.success() {
                    bail!(
                        "item worker {chain} #{k}: {}",
                        String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or_default()
                    );
                }
                Ok(())
            };
            let solve_sibling = |m: &Material, k: usize| spawn_item(&chain_arg(&chain.with_material(m)), k);
            if let Some(k) = args.item {
                return solve_chain(&store, &inp, &chain, &ChainMode::Only(k), &solve_sibling).map(|_| ());
            }
            let spawn = |k: usize| spawn_item(c, k);
            solve_chain(&store, &inp, &chain, &ChainMode::Spawn(&spawn), &solve_sibling).map(|_| ())
        }
        _ => bail!("worker solve needs exactly one of --subject or --chain"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn chain_arguments_name_the_start_and_parse_back() {
        for start in [1, 2, 17] {
            let c = ChainId { start, ..ChainId::first("S002-M09", &Material::soft()) };
            let arg = chain_arg(&c);
            assert_eq!(arg.ends_with("/soft"), start == 1, "{arg}");
            assert_eq!(parse_chain_arg(&arg).unwrap(), c);
        }
        for bad in ["S001", "S001-M00/soft/3", "S001-M00/soft/s1", "S001-M00/soft/s2/x", "S001-M00/Soft!"] {
            assert!(parse_chain_arg(bad).is_err(), "{bad}");
        }
    }

    #[derive(Parser)]
    struct Cli {
        #[command(subcommand)]
        cmd: Top,
    }
    #[derive(clap::Subcommand)]
    enum Top {
        Worker {
            #[command(subcommand)]
            cmd: Sub,
        },
    }
    #[derive(clap::Subcommand)]
    enum Sub {
        Solve(WorkerArgs),
    }

    #[test]
    fn the_built_command_line_parses_back_to_the_same_arguments() {
        let base = WorkerArgs {
            base: WorkerBase {
                study: "pipeline/quick.toml".into(),
                store: "/tmp/a store".into(),
                inputs: inputs_arg(&BTreeMap::from([("cohort".into(), "c1".into()), ("tracking".into(), "t1".into())])),
            },
            subject: None,
            chain: None,
            item: None,
        };
        assert_eq!(base.base.inputs, "cohort=c1,tracking=t1");
        for a in [
            WorkerArgs { subject: Some(3), ..base.clone() },
            WorkerArgs { chain: Some(chain_arg(&ChainId::first("S001-M00", &Material::control()))), ..base.clone() },
            WorkerArgs { chain: Some("S001-M00/soft".into()), item: Some(2), ..base.clone() },
            WorkerArgs { chain: Some("S001-M00/soft/s3".into()), item: Some(1), ..base.clone() },
        ] {
            let argv = std::iter::once("midsole".to_string()).chain(a.to_args());
            let Top::Worker { cmd: Sub::Solve(back) } = Cli::try_parse_from(argv).unwrap().cmd;
            assert_eq!(back, a);
        }
    }
}
