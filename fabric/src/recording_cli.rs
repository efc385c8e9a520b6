//! The `replay` and `report` subcommands of `dmvslam` (argument types and handlers), kept out
//! of `main.rs` like `fabric_cli.rs`.

use anyhow::{Context, Result};
use clap::Args;
use dmv_fabric::recording::{metric_means, replay_with, run_end_text, summary_table, ReplaySettings};
use dmv_fabric::replay_diff::{compare, Setting};
use dmv_fabric::replay_settings::FilterOverride;
use dmv_replay::{read_log, read_log_lenient, render_all, write_pose_table};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The run log (`dmvslam run --record FILE` or `launch --record FILE`).
    file: PathBuf,
    /// Replays under another L and compares the metrics instead of checking identity.
    #[arg(long, short = 'L')]
    consensus_steps: Option<usize>,
    /// A topology script (TOML, `dmv_scenarios::Topology`, as for `run --topology`) applied on
    /// top of the recorded adjacency; compares the metrics.
    #[arg(long)]
    topology: Option<PathBuf>,
    /// Overrides a `[filter]` key of the recorded scenario (`KEY=VALUE`, e.g. `particles=20`,
    /// `proposal.kind=motion-prior`); repeatable, applied after `--filter`; compares the metrics.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Replays under another consensus weight rule (`metropolis`, `laplacian=EPS` or
    /// `laplacian_per_step=EPS`, as a scenario's `consensus_weights`) and compares the metrics.
    #[arg(long, value_name = "RULE", value_parser = parse_weight_rule)]
    weights: Option<dmv_agent::WeightRule>,
    /// A TOML file of `[filter]` keys merged over the recorded scenario's `[filter]` table.
    #[arg(long, value_name = "FILE.toml")]
    filter: Option<PathBuf>,
    /// Writes what the replay found as JSON (`dmvslam.replay.v1`): bit identity, or the metric
    /// differences for the team and per vehicle.
    #[arg(long)]
    report: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// The run log (`dmvslam run --record FILE` or `launch --record FILE`).
    file: PathBuf,
    /// Directory for the plots (PNG and SVG) and the pose table `poses.csv`, created if missing.
    #[arg(long)]
    out: PathBuf,
}

/// `--weights metropolis`, `--weights laplacian=EPS` or `--weights laplacian_per_step=EPS`:
/// the syntax only; the value of ε is checked against the log's team size by
/// `WeightRule::validate` when the replay starts.
fn parse_weight_rule(arg: &str) -> Result<dmv_agent::WeightRule, String> {
    use dmv_agent::WeightRule;
    let arg = arg.trim();
    if arg == "metropolis" {
        return Ok(WeightRule::Metropolis);
    }
    let expected = || format!("{arg}: expected `metropolis`, `laplacian=EPS` or `laplacian_per_step=EPS`");
    let (name, eps) = arg.split_once('=').ok_or_else(expected)?;
    let make: fn(f64) -> WeightRule = match name.trim() {
        "laplacian" => WeightRule::Laplacian,
        "laplacian_per_step" => WeightRule::LaplacianPerStep,
        _ => return Err(expected()),
    };
    eps.trim().parse::<f64>().map(make).map_err(|_| format!("{}={eps}: ε must be a number", name.trim()))
}

/// `dmvslam replay`.
pub fn cmd_replay(a: ReplayArgs) -> Result<()> {
    let file = a.file.display().to_string();
    let log = read_log(&a.file).map_err(|e| anyhow::anyhow!("replay: {e}"))?;
    let mut filter = Vec::new();
    if let Some(p) = &a.filter {
        filter.push(FilterOverride::read_file(p)?);
    }
    for s in &a.set {
        filter.push(FilterOverride::parse_set(s)?);
    }
    let topology = match &a.topology {
        Some(p) => Some(dmv_scenarios::Topology::load(&p.display().to_string())?),
        None => None,
    };
    let header = log.header.as_ref().context("replay: the log has no header")?;
    let recorded_weights = dmv_fabric::recording::recorded_weight_rule(&log).unwrap_or_default();
    let settings =
        ReplaySettings { consensus_steps: a.consensus_steps, topology, filter, consensus_weights: a.weights };
    let identity = settings.is_recorded_setting(&log);
    let replayed = replay_with(&log, &file, &settings).with_context(|| format!("replay: {file}"))?;
    let recorded = Setting {
        consensus_steps: header.consensus_steps,
        topology: header.topology_text.clone(),
        filter_overrides: vec![],
        // the rules as each iteration applied them (a per-step ε split over L), as `run`'s
        // report names them
        consensus_weights: recorded_weights.per_iteration(header.consensus_steps),
    };
    let replay_l = a.consensus_steps.unwrap_or(header.consensus_steps);
    let replay = Setting {
        consensus_steps: replay_l,
        topology: a.topology.as_ref().map(|p| p.display().to_string()),
        filter_overrides: settings.filter.iter().map(|o| o.origin.clone()).collect(),
        consensus_weights: a.weights.unwrap_or(recorded_weights).per_iteration(replay_l),
    };
    let report = compare(&log, &file, &replayed, identity, recorded, replay);
    if let Some(p) = &a.report {
        let json = serde_json::to_string_pretty(&report)?;
        std::fs::write(p, json).with_context(|| format!("writing report {}", p.display()))?;
    }
    if identity {
        if let Some(m) = &report.first_mismatch {
            anyhow::bail!("replay: {file}: not bit-identical: first mismatch at {m}");
        }
        println!("replay: {} steps bit-identical ({file}, L = {})", replayed.len(), header.consensus_steps);
    } else {
        print!("{}", report.table());
    }
    Ok(())
}

/// `dmvslam report`.
pub fn cmd_report(a: ReportArgs) -> Result<()> {
    let (log, err) = read_log_lenient(&a.file);
    if let Some(e) = &err {
        eprintln!("warning: {e}");
    }
    anyhow::ensure!(
        log.header.is_some() && !log.steps.is_empty(),
        "report: {}: no complete step to report{}",
        a.file.display(),
        err.map(|e| format!(" ({e})")).unwrap_or_default()
    );
    print!("{}", summary_table(log.header.as_ref(), &metric_means(&log.steps)));
    print!("{}", run_end_text(&log));
    let plots = render_all(&log, &a.out).map_err(|e| anyhow::anyhow!("report: {e}"))?;
    for p in &plots {
        println!("wrote {} and {}", p.png.display(), p.svg.display());
    }
    let table = a.out.join("poses.csv");
    let rows = write_pose_table(&log, &table).map_err(|e| anyhow::anyhow!("report: {e}"))?;
    println!("wrote {} ({rows} rows: estimated and true pose per vehicle and step)", table.display());
    Ok(())
}
