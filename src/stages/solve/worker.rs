//! `midsole worker solve`: one subject's generic guess, one chain, or one item of
//! a chain, in its own process (MUMPS is not thread-safe, coin-or/Ipopt#733).
//! [`WorkerArgs`] is both the parsed command line and the one place that
//! spells it for the processes the solve stage starts.

use super::chain::{ChainMode, ensure_guess, solve_chain};
use super::inputs::SolveInputs;
use crate::ingest::recording::Material;
use crate::pipeline::{Artifact, Store};
use anyhow::{Result, anyhow, bail};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Arguments of `midsole worker solve`.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct WorkerArgs {
    #[arg(long)]
    pub study: PathBuf,
    #[arg(long)]
    pub store: PathBuf,
    /// Input artifact keys, `stage=key,…`.
    #[arg(long)]
    pub inputs: String,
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

/// The `--chain` value of a chain.
pub fn chain_arg(runner: &str, material: &Material) -> String {
    format!("{runner}/{}", material.as_str())
}

impl WorkerArgs {
    /// The command line (after the executable) that runs this worker.
    pub fn to_args(&self) -> Vec<String> {
        let mut v: Vec<String> = vec![
            "worker".into(),
            "solve".into(),
            "--study".into(),
            self.study.display().to_string(),
            "--store".into(),
            self.store.display().to_string(),
            "--inputs".into(),
            self.inputs.clone(),
        ];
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

/// Entry point of `midsole worker solve`.
pub fn worker(args: &WorkerArgs) -> Result<()> {
    let (_, config) = crate::stages::load_study(&args.study)?;
    let store = Store::open(&args.store)?;
    let mut keys = BTreeMap::new();
    for kv in args.inputs.split(',').filter(|s| !s.is_empty()) {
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
    match (args.subject, &args.chain) {
        (Some(s), None) => ensure_guess(&store, &inp, s).map(|_| ()),
        (None, Some(c)) => {
            let (r, m) = c.split_once('/').ok_or_else(|| anyhow!("--chain must be RUNNER/MATERIAL"))?;
            let material: Material = m.parse().map_err(|e| anyhow!("--chain {c}: {e}"))?;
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
            let reference_chain = chain_arg(r, &inp.cfg.reference);
            let solve_reference = |k: usize| spawn_item(&reference_chain, k);
            if let Some(k) = args.item {
                return solve_chain(&store, &inp, r, &material, &ChainMode::Only(k), &solve_reference).map(|_| ());
            }
            let spawn = |k: usize| spawn_item(c, k);
            solve_chain(&store, &inp, r, &material, &ChainMode::Spawn(&spawn), &solve_reference).map(|_| ())
        }
        _ => bail!("worker solve needs exactly one of --subject or --chain"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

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
            study: "pipeline/quick.toml".into(),
            store: "/tmp/a store".into(),
            inputs: inputs_arg(&BTreeMap::from([("cohort".into(), "c1".into()), ("tracking".into(), "t1".into())])),
            subject: None,
            chain: None,
            item: None,
        };
        assert_eq!(base.inputs, "cohort=c1,tracking=t1");
        for a in [
            WorkerArgs { subject: Some(3), ..base.clone() },
            WorkerArgs { chain: Some(chain_arg("S001-M00", &Material::control())), ..base.clone() },
            WorkerArgs { chain: Some("S001-M00/soft".into()), item: Some(2), ..base.clone() },
        ] {
            let argv = std::iter::once("midsole".to_string()).chain(a.to_args());
            let Top::Worker { cmd: Sub::Solve(back) } = Cli::try_parse_from(argv).unwrap().cmd;
            assert_eq!(back, a);
        }
    }
}
