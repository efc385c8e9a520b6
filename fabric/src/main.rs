//! The `dmvslam` command line.

mod fabric_cli;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use dmv_fabric::inprocess::{run, RunOptions};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::sync::OnceLock;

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
    /// List the embedded scenarios.
    Scenarios,
    /// Run a team of processes: the supervisor here and one `dmvslam agent` per vehicle.
    Launch(fabric_cli::LaunchArgs),
    /// One vehicle's process (started by `launch`).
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
    /// Consensus iterations L per time step.
    #[arg(long, short = 'L', default_value_t = 1)]
    consensus_steps: usize,
    /// Overrides the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Monte Carlo trials (trial k uses seed streams (seed, k)).
    #[arg(long, default_value_t = 1)]
    trials: usize,
    /// Overrides the scenario's number of steps (at most the scenario's own).
    #[arg(long)]
    steps: Option<usize>,
    /// Writes the JSON report here.
    #[arg(long)]
    report: Option<PathBuf>,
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
    let mut scenario =
        dmv_scenarios::load(&a.scenario).with_context(|| format!("loading scenario `{}`", a.scenario))?;
    if let Some(seed) = a.seed {
        scenario.seed = seed;
    }
    if let Some(steps) = a.steps {
        anyhow::ensure!(steps >= 1 && steps <= scenario.steps, "--steps must be in 1..={}", scenario.steps);
        scenario.steps = steps;
    }
    anyhow::ensure!(a.trials >= 1, "--trials must be at least 1");
    let total = (scenario.steps * a.trials) as u64;
    if !a.quiet {
        let bar = ProgressBar::new(total);
        bar.set_style(ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} steps ({per_sec}, eta {eta})",
        )?);
        let _ = PROGRESS.set(bar);
    }
    let opts = RunOptions { scenario, consensus_steps: a.consensus_steps, trials: a.trials, progress: Some(tick) };
    let (report, _) = run(&opts);
    if let Some(p) = PROGRESS.get() {
        p.finish_and_clear();
    }
    print!("{}", report.table());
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
        Command::Scenarios => {
            for n in dmv_scenarios::embedded_names() {
                println!("{n}");
            }
            Ok(())
        }
        Command::Launch(a) => fabric_cli::cmd_launch(a),
        Command::Agent(a) => fabric_cli::cmd_agent(a),
        Command::Bench(b) => fabric_cli::cmd_bench(b),
    }
}
