//! The `table1` and `table2` subcommands of `dmvslam` and `run --algorithm` for the estimators
//! other than DMV-PHD-SLAM (argument types and handlers; the work is in
//! `dmv_fabric::{tables, algorithms}`).

use anyhow::{Context, Result};
use clap::Args;
use dmv_fabric::algorithms::{run_algorithm_trial, Algorithm};
use dmv_fabric::inprocess::{scripted_inputs, summarise_scores};
use dmv_fabric::report::Report;
use dmv_fabric::tables::{run_table, TableKind, TableOptions};
use dmv_scenarios::{Scenario, Topology};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct Table1Args {
    /// Monte Carlo trials (trial k uses seed streams (seed, k)).
    #[arg(long, default_value_t = 1)]
    trials: usize,
    /// Overrides the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Overrides the number of steps (at most the scenario's own).
    #[arg(long)]
    steps: Option<usize>,
    /// The setting of Fig. 5(b): the known-association baselines (with `--no-clutter`).
    #[arg(long, requires = "no_clutter")]
    known_association: bool,
    /// Clutter off in the simulated world (with `--known-association`).
    #[arg(long, requires = "known_association")]
    no_clutter: bool,
    /// Also DMV-PHD-SLAM-V1 at L = 0, 1, 2 (minutes per trial: a flat grid of 32 400 components
    /// per particle on paper-sim).
    #[arg(long)]
    with_v1: bool,
    /// An embedded scenario name or TOML file in place of paper-sim (the paper's figures are
    /// only put beside paper-sim's rows).
    #[arg(long, default_value = "paper-sim")]
    scenario: String,
    /// Writes the table as JSON (`dmvslam.table1.v1`) here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args, Debug)]
pub struct Table2Args {
    /// The MRCLAM folder (e.g. `.../MRCLAM_Dataset1`), replacing the `mrclam` scenario's.
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Overrides the number of steps (at most the scenario's own).
    #[arg(long)]
    steps: Option<usize>,
    /// Trials (the dataset is the same in each; the filters' RNG streams differ).
    #[arg(long, default_value_t = 1)]
    trials: usize,
    /// Overrides the scenario's seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Writes the table as JSON (`dmvslam.table2.v1`) here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// Loads a scenario with the seed and step overrides of the command line.
fn scenario(
    name: &str,
    dataset: Option<&std::path::Path>,
    seed: Option<u64>,
    steps: Option<usize>,
) -> Result<Scenario> {
    let mut s = dmv_scenarios::load_with(name, dataset).with_context(|| format!("loading scenario `{name}`"))?;
    if let Some(seed) = seed {
        s.seed = seed;
    }
    if let Some(steps) = steps {
        anyhow::ensure!(steps >= 1 && steps <= s.steps, "--steps must be in 1..={}", s.steps);
        s.steps = steps;
    }
    Ok(s)
}

fn table(
    kind: TableKind,
    s: Scenario,
    trials: usize,
    with_v1: bool,
    quiet: bool,
    json: Option<&PathBuf>,
) -> Result<()> {
    anyhow::ensure!(trials >= 1, "--trials must be at least 1");
    let multi =
        if quiet { MultiProgress::with_draw_target(ProgressDrawTarget::hidden()) } else { MultiProgress::new() };
    let style = ProgressStyle::with_template("{prefix:<20} [{bar:30}] {pos}/{len} steps ({eta})")?;
    let bars: Vec<ProgressBar> = kind
        .rows_with(with_v1)
        .iter()
        .map(|(a, l)| {
            let bar = multi.add(ProgressBar::new((s.steps * trials) as u64));
            bar.set_style(style.clone());
            bar.set_prefix(if a.is_centralised() { a.name().to_string() } else { format!("{} L={l}", a.name()) });
            bar
        })
        .collect();
    let tick = |row: usize| bars[row].inc(1);
    let t = run_table(&TableOptions { kind, scenario: s, trials, with_v1 }, Some(&tick))?;
    for b in &bars {
        b.finish_and_clear();
    }
    print!("{}", t.text());
    if let Some(path) = json {
        let text = serde_json::to_string_pretty(&t)?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// `dmvslam table1`.
pub fn cmd_table1(a: Table1Args) -> Result<()> {
    let s = scenario(&a.scenario, None, a.seed, a.steps)?;
    anyhow::ensure!(s.dataset.is_none(), "table1 runs on a simulated scenario; `{}` is a dataset", a.scenario);
    let kind = if a.known_association { TableKind::Table1KnownAssociation } else { TableKind::Table1 };
    anyhow::ensure!(
        !(a.with_v1 && a.known_association),
        "--with-v1 applies to Table I, not the --known-association setting"
    );
    table(kind, s, a.trials, a.with_v1, a.quiet, a.json.as_ref())
}

/// `dmvslam table2`.
pub fn cmd_table2(a: Table2Args) -> Result<()> {
    let s = scenario("mrclam", a.dataset.as_deref(), a.seed, a.steps)?;
    table(TableKind::Table2, s, a.trials, false, a.quiet, a.json.as_ref())
}

/// `dmvslam run --algorithm A` for an estimator other than DMV-PHD-SLAM: the trials in parallel
/// through the registry's scoring loop, summarised as `run` summarises (`dmvslam.report.v1`,
/// with `"algorithm"`). `tick` is called once per completed step.
pub fn run_algorithm(
    algorithm: Algorithm,
    s: &Scenario,
    consensus_steps: usize,
    trials: std::ops::Range<u64>,
    topology: Option<&Topology>,
    tick: &(dyn Fn() + Sync),
) -> Result<Report> {
    let scored = trials
        .into_par_iter()
        .map(|t| {
            let sim = scripted_inputs(s, t, topology);
            run_algorithm_trial(algorithm, s, &sim, t, consensus_steps, Some(tick))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let scores: Vec<_> = scored.iter().map(|t| t.scores()).collect();
    let mut report = summarise_scores(s, consensus_steps, "in-process", &scores);
    report.algorithm = Some(algorithm.name().to_string());
    if algorithm.is_centralised() {
        report.notes.push(format!("{algorithm} is centralised: one estimator for the team, L does not apply"));
    }
    Ok(report)
}
