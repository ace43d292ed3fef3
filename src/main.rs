//! The `midsole` command line: parses arguments and calls `midsole::app`.

use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "midsole",
    version,
    about = "Virtual running-shoe studies: predictive simulation of midsole effects on the energy cost of running"
)]
struct Cli {
    /// No progress output (the solve stage's bar or progress lines on stderr).
    #[arg(long, global = true)]
    quiet: bool,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a stage and whatever it needs (all stages by default).
    Run {
        #[arg(long, default_value = "pipeline/study.toml")]
        study: PathBuf,
        #[arg(long)]
        stage: Option<String>,
        /// Rebuild the named stage (all stages without --stage) even if cached.
        #[arg(long)]
        force: bool,
        /// With --stage solve: solve only shard I of N (chains assigned by key); no stage artifact.
        #[arg(long)]
        shard: Option<String>,
    },
    /// Where the solver time of the study's stored problems went (callbacks, MUMPS,
    /// IPOPT, polish; chain starts vs warm steps) and how busy the workers were.
    Profile {
        #[arg(long, default_value = "pipeline/study.toml")]
        study: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// The solve chains (runner × material) with their content keys and pending problems.
    Plan {
        #[arg(long, default_value = "pipeline/study.toml")]
        study: PathBuf,
        #[arg(long)]
        json: bool,
        /// Also show each chain's shard for N shards.
        #[arg(long)]
        shards: Option<usize>,
    },
    /// Run the solve stage on a SLURM cluster.
    Slurm {
        #[command(subcommand)]
        cmd: SlurmCmd,
    },
    /// Show each stage's key and whether its artifact is fresh, stale or missing.
    Status {
        #[arg(long, default_value = "pipeline/study.toml")]
        study: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Lineage of an artifact back to raw files, with hashes and configs.
    Audit {
        /// A content key (or unique prefix) or a path inside an artifact.
        key_or_path: String,
        /// Artifact store to search.
        #[arg(long, default_value = "artifacts")]
        store: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Write synthetic Instron exports (both formats) and their manifest: the
    /// stand-ins for the paper's SOFT and CONTROL, or (`--virtual FILE`) the test of
    /// a virtual material described in FILE.
    GenInstron {
        #[arg(long, default_value = "data/instron")]
        out: PathBuf,
        #[arg(long, default_value_t = 20190)]
        seed: u64,
        /// Virtual-material description (TOML: name, description, repetitions, [rf], [ff]).
        #[arg(long = "virtual")]
        virtual_file: Option<PathBuf>,
    },
    /// Print a Parquet table of an artifact as CSV.
    Show {
        file: PathBuf,
        /// Print at most this many rows.
        #[arg(long)]
        rows: Option<usize>,
        /// Comma-separated column names (default: all).
        #[arg(long)]
        columns: Option<String>,
    },
    /// How several runs of the same problems agree: per W the ΔE_met of each run and
    /// of every problem's best-known minimum, and the runner × W pairs that moved
    /// (README "Comparing runs").
    Compare {
        /// Each run: a metabolics `measures.parquet`, its artifact folder, or a store
        /// holding one metabolics artifact.
        #[arg(required = true, num_args = 2..)]
        runs: Vec<PathBuf>,
        /// The compared material.
        #[arg(long, default_value = "soft")]
        material: midsole::ingest::recording::Material,
        /// The reference material.
        #[arg(long, default_value = "control")]
        reference: midsole::ingest::recording::Material,
        /// Objectives J within this relative distance are the same minimum.
        #[arg(long, default_value_t = 1e-6)]
        rel_tol: f64,
        /// List the runner × W pairs whose ΔE_met differs from run 1's by more than this [pp].
        #[arg(long, default_value_t = 0.005)]
        moved_pp: f64,
        #[arg(long)]
        json: bool,
    },
    /// Export a solved problem to other software: `midsole export opensim …`.
    Export {
        #[command(subcommand)]
        cmd: ExportCmd,
    },
    /// Evaluate the model: `midsole model eval --state STATE.json`.
    Model {
        #[command(subcommand)]
        cmd: ModelCmd,
    },
    /// The design stage's optimum (issue 14).
    Design {
        #[command(subcommand)]
        cmd: DesignCmd,
    },
    /// Internal: one unit of work in a worker process (used by the solve stage).
    #[command(hide = true)]
    Worker {
        #[command(subcommand)]
        cmd: WorkerCmd,
    },
    /// Remove artifacts that no study in pipeline/ refers to.
    Clean {
        #[arg(long, required = true)]
        unreferenced: bool,
        #[arg(long, default_value = "pipeline")]
        studies: PathBuf,
        #[arg(long)]
        store: Option<PathBuf>,
        #[arg(long)]
        dry_run: bool,
    },
}

#[derive(Subcommand)]
enum ModelCmd {
    /// Residuals and outputs at one state, as JSON (MODEL.md state order, SI units).
    Eval {
        /// Runner JSON: {"height_m", "mass_kg", optional "muscles": [8 MuscleParams]}; default 1.80 m / 75 kg.
        #[arg(long)]
        runner: Option<PathBuf>,
        /// A material of the catalogue (its explicit Eq. 1 parameters are used).
        #[arg(long, default_value = "soft")]
        material: midsole::ingest::recording::Material,
        /// Material catalogue folder.
        #[arg(long, default_value = "data/materials")]
        catalogue: PathBuf,
        /// {"x": [50], "xdot": [50], "u": [16]}
        #[arg(long)]
        state: PathBuf,
    },
}

#[derive(Subcommand)]
enum ExportCmd {
    /// OpenSim model (.osim), full-stride motion (.mot), external loads (.mot + .xml),
    /// excitations and activations (.sto) of one solve item.
    Opensim {
        #[arg(long, default_value = "pipeline/study.toml")]
        study: PathBuf,
        /// Runner id, e.g. S001-M00 (with --material and --w).
        #[arg(long, required_unless_present = "item", requires_all = ["material", "w"], conflicts_with = "item")]
        runner: Option<String>,
        /// Material name, e.g. soft.
        #[arg(long)]
        material: Option<String>,
        /// Effort weight W.
        #[arg(long)]
        w: Option<f64>,
        /// A solve item's content key instead of runner, material and W.
        #[arg(long)]
        item: Option<String>,
        /// Output folder (created).
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(Subcommand)]
enum SlurmCmd {
    /// Submit an sbatch array (one task per shard) and a dependent job for the downstream stages.
    Submit {
        #[arg(long, default_value = "pipeline/study.toml")]
        study: PathBuf,
        #[arg(long, default_value_t = 4)]
        tasks: usize,
        #[arg(long)]
        partition: Option<String>,
        #[arg(long)]
        time: Option<String>,
        #[arg(long, default_value_t = 1)]
        cpus_per_task: usize,
        /// Write the sbatch scripts without submitting them.
        #[arg(long)]
        dry_run: bool,
    },
}

#[derive(Subcommand)]
enum WorkerCmd {
    /// Solve one subject's generic guess (--subject) or one chain (--chain RUNNER/MATERIAL).
    Solve(midsole::stages::solve::WorkerArgs),
    /// Solve one runner at one design (iterate or verification chain).
    Design(midsole::stages::design::DesignWorkerArgs),
    /// Build the sensitivity items of the given solve items.
    Sensitivity(midsole::stages::sensitivity::SensitivityWorkerArgs),
}

#[derive(Subcommand)]
enum DesignCmd {
    /// Write the optimum of the study's design stage as a material of the catalogue.
    Export {
        #[arg(long, default_value = "pipeline/design.toml")]
        study: PathBuf,
        /// Name of the new material (its file NAME.toml).
        #[arg(long)]
        name: midsole::ingest::recording::Material,
        /// Catalogue folder (default: the study's `[study] catalogue`).
        #[arg(long)]
        catalogue: Option<PathBuf>,
    },
}

fn main() {
    // First, before any thread exists; worker processes inherit it (may re-execute
    // this binary).
    midsole::ocp::numenv::pin_solver_process();
    let cli = Cli::parse();
    midsole::pipeline::progress::set_quiet(cli.quiet);
    let out = match cli.cmd {
        Cmd::Run { study, stage, force, shard } => {
            midsole::app::run_command(&study, stage.as_deref(), force, shard.as_deref())
        }
        Cmd::Plan { study, json, shards } => midsole::app::plan(&study, json, shards),
        Cmd::Profile { study, json } => midsole::app::profile(&study, json),
        Cmd::Slurm { cmd: SlurmCmd::Submit { study, tasks, partition, time, cpus_per_task, dry_run } } => {
            let o = midsole::app::SlurmOptions { tasks, partition, time, cpus_per_task, dry_run };
            midsole::app::slurm_submit(&study, &o)
        }
        Cmd::Status { study, json } => midsole::app::status(&study, json),
        Cmd::Audit { key_or_path, store, json } => midsole::app::audit(&store, &key_or_path, json),
        Cmd::GenInstron { out, seed, virtual_file } => midsole::app::gen_instron(&out, seed, virtual_file.as_deref()),
        Cmd::Compare { runs, material, reference, rel_tol, moved_pp, json } => {
            let o = midsole::app::CompareOptions { material, reference, rel_tol, moved_pp, json };
            midsole::app::compare(&runs, &o)
        }
        Cmd::Show { file, rows, columns } => midsole::app::show(&file, rows, columns.as_deref()),
        Cmd::Model { cmd: ModelCmd::Eval { runner, material, catalogue, state } } => {
            midsole::app::model_eval(runner.as_deref(), &material, &catalogue, &state)
        }
        Cmd::Export { cmd: ExportCmd::Opensim { study, runner, material, w, item, out } } => {
            let sel = match (item, runner, material, w) {
                (Some(k), ..) => midsole::app::ItemSelector::Key(k),
                (None, Some(runner), Some(material), Some(w)) => {
                    midsole::app::ItemSelector::Problem { runner, material, w }
                }
                _ => unreachable!("clap requires --item or --runner, --material and --w"),
            };
            midsole::app::export_opensim(&study, &sel, &out)
        }
        Cmd::Worker { cmd: WorkerCmd::Solve(args) } => midsole::app::worker_solve(&args),
        Cmd::Worker { cmd: WorkerCmd::Design(args) } => midsole::app::worker_design(&args),
        Cmd::Worker { cmd: WorkerCmd::Sensitivity(args) } => midsole::app::worker_sensitivity(&args),
        Cmd::Design { cmd: DesignCmd::Export { study, name, catalogue } } => {
            midsole::app::design_export(&study, &name, catalogue.as_deref())
        }
        Cmd::Clean { unreferenced: _, studies, store, dry_run } => {
            midsole::app::clean_unreferenced(&studies, store.as_deref(), dry_run)
        }
    };
    match out {
        Ok(s) => {
            if !s.is_empty() {
                use std::io::Write;
                // `midsole show big.parquet | head -1`: a reader that stops early is not an
                // error of ours (println! would panic on the broken pipe).
                if let Err(e) = writeln!(std::io::stdout().lock(), "{s}")
                    && e.kind() != std::io::ErrorKind::BrokenPipe
                {
                    eprintln!("error: cannot write the output: {e}");
                    std::process::exit(1);
                }
            }
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    }
}
