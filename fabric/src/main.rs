//! The `dmvslam` command line.

mod fabric_cli;
mod recording_cli;
mod tables_cli;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use dmv_fabric::algorithms::Algorithm;
use dmv_fabric::inprocess::{run_with_topology, summarise, RunOptions};
use dmv_fabric::recording::record_trial_scripted;
use dmv_replay::{LogCompression, RecordOptions};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::sync::OnceLock;

/// mimalloc: the filter allocates and frees thousands of small component lists per step, and
/// glibc's malloc (with its trimming and page faults) was a quarter of the fusion's time.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser, Debug)]
#[command(name = "dmvslam", version, about = "Distributed multi-vehicle PHD-SLAM")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run a team in one process (the reference execution) and print a Table I-shaped summary.
    Run(RunArgs),
    /// Re-run a run log (`run --record`) from its recorded inputs and adjacency and check that
    /// it is reproduced bit for bit (or, under overrides, compare the metrics).
    Replay(recording_cli::ReplayArgs),
    /// The summary table and the plots of a run log.
    Report(recording_cli::ReportArgs),
    /// List the embedded scenarios.
    Scenarios,
    /// The paper's Table I on paper-sim: every algorithm at L = 0, 1, 2 (C-EKF-SLAM once), ours
    /// beside the paper's; `--known-association --no-clutter` gives the setting of Fig. 5(b).
    Table1(tables_cli::Table1Args),
    /// The paper's Table II on MRCLAM: DMV-PHD-SLAM and D-FastSLAM-KA at L = 0, 1.
    Table2(tables_cli::Table2Args),
    /// Run a team of processes: the supervisor here and one `dmvslam agent` per vehicle (and a
    /// fusion centre process for the centralised C-EKF-SLAM).
    Launch(fabric_cli::LaunchArgs),
    /// One vehicle's process, or with `--centre` the fusion centre of a centralised algorithm
    /// (started by `launch`).
    #[command(hide = true)]
    Agent(fabric_cli::AgentArgs),
    /// Benchmarks of the multi-process runtime.
    #[command(subcommand)]
    Bench(fabric_cli::BenchCmd),
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    /// An embedded scenario name (see `dmvslam scenarios`) or a TOML file.
    #[arg(long, default_value = "paper-sim")]
    scenario: String,
    /// The estimator (the KA variants need landmark labels: simulated ids, MRCLAM barcodes).
    #[arg(long, value_enum, default_value_t = Algorithm::DmvPhdSlam)]
    algorithm: Algorithm,
    /// Consensus iterations L per time step.
    #[arg(long, short = 'L', default_value_t = 1)]
    consensus_steps: usize,
    /// A generated team of N vehicles in the world of paper-sim (the scenario `team-N`).
    #[arg(long)]
    vehicles: Option<usize>,
    /// A topology script (TOML, `dmv_scenarios::Topology`) applied on top of the distance rule,
    /// as `launch --topology` applies it.
    #[arg(long)]
    topology: Option<PathBuf>,
    /// Overrides the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Monte Carlo trials (trial k uses seed streams (seed, k)).
    #[arg(long, default_value_t = 1)]
    trials: usize,
    /// The first trial: the run is trials k, k + 1, ..., each exactly as in a run from 0 (so one
    /// trial of a long Monte Carlo run can be rerun alone, with its series in the report).
    #[arg(long, default_value_t = 0)]
    first_trial: u64,
    /// Overrides the scenario's number of steps (at most the scenario's own).
    #[arg(long)]
    steps: Option<usize>,
    /// The folder of a dataset scenario (`mrclam`, `victoria-park`), replacing the scenario's.
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Writes the JSON report here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Records trial 0 to this MCAP run log (every step flushed as it ends); needs `--trials 1`.
    #[arg(long)]
    record: Option<PathBuf>,
    /// zstd-compresses the chunks of the `--record` log (uncompressed by default).
    #[arg(long, requires = "record")]
    compress: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

static PROGRESS: OnceLock<ProgressBar> = OnceLock::new();

fn tick() {
    if let Some(p) = PROGRESS.get() {
        p.inc(1);
    }
}

fn cmd_run(a: RunArgs) -> Result<()> {
    let name = fabric_cli::team_scenario(&a.scenario, a.vehicles)?;
    let mut scenario =
        dmv_scenarios::load_with(&name, a.dataset.as_deref()).with_context(|| format!("loading scenario `{name}`"))?;
    anyhow::ensure!(
        a.dataset.is_none() || scenario.dataset.is_some(),
        "--dataset applies to dataset scenarios (mrclam, victoria-park); `{}` is simulated",
        a.scenario
    );
    if let Some(seed) = a.seed {
        scenario.seed = seed;
    }
    if let Some(steps) = a.steps {
        anyhow::ensure!(steps >= 1 && steps <= scenario.steps, "--steps must be in 1..={}", scenario.steps);
        scenario.steps = steps;
    }
    anyhow::ensure!(a.trials >= 1, "--trials must be at least 1");
    let topology = match &a.topology {
        Some(p) => {
            let t = dmv_scenarios::Topology::load(&p.display().to_string())?;
            t.check_vehicles(scenario.vehicles.len())?;
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            Some((t, text))
        }
        None => None,
    };
    let total = (scenario.steps * a.trials) as u64;
    if !a.quiet {
        let bar = ProgressBar::new(total);
        bar.set_style(ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} steps ({per_sec}, eta {eta})",
        )?);
        let _ = PROGRESS.set(bar);
    }
    anyhow::ensure!(
        a.record.is_none() || a.trials == 1,
        "--record records one trial: use it with --trials 1 (got --trials {})",
        a.trials
    );
    anyhow::ensure!(
        a.record.is_none() || a.first_trial == 0,
        "--record records trial 0 (the run log's inputs are those of trial 0): drop --first-trial {}",
        a.first_trial
    );
    anyhow::ensure!(
        a.record.is_none() || a.algorithm == Algorithm::DmvPhdSlam,
        "--record records DMV-PHD-SLAM runs (the run log holds GM maps); {} cannot be recorded: drop --record",
        a.algorithm
    );
    let trials = a.first_trial..a.first_trial + a.trials as u64;
    let (report, recorded) = if a.algorithm != Algorithm::DmvPhdSlam {
        let report = tables_cli::run_algorithm(
            a.algorithm,
            &scenario,
            a.consensus_steps,
            trials,
            topology.as_ref().map(|(t, _)| t),
            &tick,
        )?;
        (report, None)
    } else if let Some(path) = &a.record {
        let options = RecordOptions {
            compression: if a.compress { LogCompression::Zstd } else { LogCompression::None },
            fsync: false,
        };
        let script = topology.as_ref().map(|(t, text)| (t, text.as_str()));
        let (trial, summary) = record_trial_scripted(&scenario, a.consensus_steps, script, path, options, Some(tick))
            .with_context(|| format!("recording {}", path.display()))?;
        (summarise(&scenario, a.consensus_steps, "in-process", &[trial]), Some(summary))
    } else {
        let opts = RunOptions { scenario, consensus_steps: a.consensus_steps, trials, progress: Some(tick) };
        (run_with_topology(&opts, topology.as_ref().map(|(t, _)| t)).0, None)
    };
    if let Some(p) = PROGRESS.get() {
        p.finish_and_clear();
    }
    print!("{}", report.table());
    if let Some(s) = recorded {
        // The size on disk: `LogSummary::bytes` (the writer's stream position) can exceed it.
        let bytes = std::fs::metadata(&s.path).map_or(s.bytes, |m| m.len());
        println!("recorded {} steps to {} ({bytes} bytes, {} messages)", s.steps, s.path.display(), s.messages);
    }
    if let Some(path) = &a.report {
        let json = serde_json::to_string_pretty(&report)?;
        std::fs::write(path, json).with_context(|| format!("writing report {}", path.display()))?;
    }
    Ok(())
}

fn main() -> Result<()> {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let cli = Cli::parse();
    match cli.command {
        Command::Run(a) => cmd_run(a),
        Command::Replay(a) => recording_cli::cmd_replay(a),
        Command::Report(a) => recording_cli::cmd_report(a),
        Command::Scenarios => {
            for n in dmv_scenarios::embedded_names() {
                println!("{n}");
            }
            println!(
                "team-<N>    generated: N = 1..={} vehicles in the world of paper-sim (also `--vehicles N`)",
                dmv_scenarios::generator::MAX_TEAM
            );
            Ok(())
        }
        Command::Table1(a) => tables_cli::cmd_table1(a),
        Command::Table2(a) => tables_cli::cmd_table2(a),
        Command::Launch(a) => fabric_cli::cmd_launch(a),
        Command::Agent(a) => fabric_cli::cmd_agent(a),
        Command::Bench(b) => fabric_cli::cmd_bench(b),
    }
}
