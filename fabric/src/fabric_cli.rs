//! The `launch`, `agent` and `bench` subcommands of `dmvslam` (argument types and handlers),
//! kept out of `main.rs` so the command enum there stays a thin list.

use anyhow::Result;
use clap::{Args, Subcommand};
use dmv_fabric::algorithms::Algorithm;
use dmv_fabric::launch::{launch, LaunchOptions};
use dmv_fabric::plan::{Deadlines, Limits};
use dmv_fabric::recorder::RecordTarget;
use dmv_fabric::topology::TopologySpec;
use dmv_replay::{LogCompression, RecordOptions};
use std::path::PathBuf;

#[derive(Subcommand, Debug)]
pub enum BenchCmd {
    /// Time of one consensus round without fusion math: iceoryx2 against sockets + bincode.
    Rounds(BenchRoundsArgs),
}

#[derive(Args, Debug)]
pub struct BenchRoundsArgs {
    #[arg(long, default_value_t = 4)]
    vehicles: usize,
    /// Map sizes in components, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [10usize, 1_000, 100_000])]
    sizes: Vec<usize>,
    /// Rounds per size are about this many components divided by the size.
    #[arg(long, default_value_t = 2_000_000)]
    budget: usize,
}

#[derive(Args, Debug)]
pub struct LaunchArgs {
    /// `standin` (a deterministic stand-in estimator), or an embedded scenario name (see
    /// `dmvslam scenarios`) or TOML file: its vehicles run the PHD-SLAM filter.
    #[arg(long, default_value = "paper-sim")]
    scenario: String,
    /// Team size (2..=32): of the stand-in (default 4), or with the default scenario a generated
    /// team of N vehicles in the world of paper-sim (the scenario `team-N`).
    #[arg(long)]
    vehicles: Option<usize>,
    /// Number of time steps (stand-in: default 10; scenario: at most its own, default all).
    #[arg(long)]
    steps: Option<usize>,
    /// Consensus iterations L per time step.
    #[arg(long, short = 'L', default_value_t = 1)]
    consensus_steps: usize,
    /// Seed of the stand-in (default 1), or a replacement for the scenario's.
    #[arg(long)]
    seed: Option<u64>,
    /// Components per stand-in map.
    #[arg(long, default_value_t = 16)]
    components: usize,
    /// Adjacency. Stand-in: `complete`, `ring` (default), `switching`, or a JSON script of edge
    /// segments. Scenario: a topology script (TOML, `dmv_scenarios::Topology`) applied on top of
    /// the distance rule; without it the distance rule alone.
    #[arg(long)]
    topology: Option<String>,
    /// The folder of a dataset scenario (`mrclam`, `victoria-park`), replacing the scenario's.
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Write the JSON report here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Run id (hex); fresh when absent.
    #[arg(long, value_parser = parse_hex)]
    run_id: Option<u64>,
    /// Largest map a vehicle may send.
    #[arg(long, default_value_t = Limits::default().max_components)]
    max_components: usize,
    /// Room for this many components per map publisher at start (grows by powers of two).
    #[arg(long, default_value_t = Limits::default().initial_slice_len)]
    initial_slice_len: usize,
    /// Deadline of each phase, in ms (default 10 000; with `--algorithm dmv-phd-slam-v1`
    /// 300 000: fusing two of its grid maps takes seconds per round).
    #[arg(long)]
    phase_deadline_ms: Option<u64>,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
    /// Records the run (scenarios only) to this MCAP run log, every step flushed as it ends:
    /// the same format as `run --record`, for `replay` and `report`.
    #[arg(long)]
    record: Option<PathBuf>,
    /// zstd-compresses the chunks of the `--record` log (uncompressed by default).
    #[arg(long, requires = "record")]
    compress: bool,
    /// The estimator: a distributed algorithm of the registry in every agent process, or the
    /// centralised C-EKF-SLAM(-KA) in one fusion centre process fed by the vehicles' scans;
    /// scenarios only.
    #[arg(long, value_enum, default_value_t = Algorithm::DmvPhdSlam)]
    algorithm: Algorithm,
}

#[derive(Args, Debug)]
pub struct AgentArgs {
    #[arg(long)]
    plan: PathBuf,
    /// The vehicle this process is.
    #[arg(long, required_unless_present = "centre")]
    id: Option<usize>,
    /// Be the fusion centre of a centralised algorithm (C-EKF-SLAM(-KA)) instead of a vehicle.
    #[arg(long, conflicts_with = "id")]
    centre: bool,
}

fn parse_hex(s: &str) -> Result<u64, String> {
    u64::from_str_radix(s.trim_start_matches("0x"), 16).map_err(|e| format!("run id {s:?}: {e}"))
}

fn topology(s: &str) -> Result<TopologySpec> {
    Ok(match s {
        "complete" => TopologySpec::Complete,
        "ring" => TopologySpec::Ring,
        "switching" => TopologySpec::Switching,
        path => TopologySpec::read_script(std::path::Path::new(path)).map_err(anyhow::Error::msg)?,
    })
}

/// The default phase deadline of a V1 team \[ms\]: one fusion of two grid maps (~30 000
/// components each) took 9 s on paper-sim, and the agents share the cores.
const V1_PHASE_MS: u64 = 300_000;

/// `dmvslam launch`.
pub fn cmd_launch(a: LaunchArgs) -> Result<()> {
    let standin = a.scenario == "standin";
    let phase_ms = a.phase_deadline_ms.unwrap_or(if a.algorithm == Algorithm::DmvPhdSlamV1 {
        V1_PHASE_MS
    } else {
        Deadlines::default().phase_ms
    });
    let opts = LaunchOptions {
        scenario: if standin { a.scenario } else { team_scenario(&a.scenario, a.vehicles)? },
        dataset: a.dataset,
        vehicles: a.vehicles.unwrap_or(4),
        steps: a.steps,
        consensus_steps: a.consensus_steps,
        seed: a.seed,
        components: a.components,
        topology: if standin { topology(a.topology.as_deref().unwrap_or("ring"))? } else { TopologySpec::Ring },
        topology_script: if standin { None } else { a.topology.map(PathBuf::from) },
        report: a.report,
        run_id: a.run_id,
        limits: Limits {
            max_components: a.max_components,
            initial_slice_len: a.initial_slice_len,
            ..Limits::default()
        },
        // an agent waits for its next command while the slowest vehicle finishes a phase
        deadlines: Deadlines {
            phase_ms,
            command_ms: Deadlines::default().command_ms.max(3 * phase_ms),
            ..Deadlines::default()
        },
        exe: None,
        quiet: a.quiet,
        record: a.record.map(|path| RecordTarget {
            path,
            options: RecordOptions {
                compression: if a.compress { LogCompression::Zstd } else { LogCompression::None },
                fsync: false,
            },
            topology_text: None,
        }),
        algorithm: a.algorithm,
    };
    let out = launch(&opts)?;
    print!("{}", out.report.summary());
    if let Some(p) = out.report_path {
        println!("report: {}", p.display());
    }
    if let Some(s) = out.recorded {
        // the size on disk: `LogSummary::bytes` (the writer's stream position) can exceed it
        let bytes = std::fs::metadata(&s.path).map_or(s.bytes, |m| m.len());
        println!("recorded {} steps to {} ({bytes} bytes, {} messages)", s.steps, s.path.display(), s.messages);
        if !s.end.rejected.is_empty() {
            let list: Vec<String> = s.end.rejected.iter().map(|(k, n)| format!("{k} {n}")).collect();
            println!("the recorder rejected {}", list.join(", "));
        }
    }
    Ok(())
}

/// The scenario of `--scenario NAME --vehicles N`: `team-N` for the default scenario.
pub fn team_scenario(scenario: &str, vehicles: Option<usize>) -> Result<String> {
    match vehicles {
        None => Ok(scenario.to_string()),
        Some(n) if scenario == "paper-sim" => Ok(format!("{}{n}", dmv_scenarios::generator::TEAM_PREFIX)),
        Some(_) => anyhow::bail!(
            "--vehicles N generates a team in the world of paper-sim (`team-N`); scenario `{scenario}` brings its own vehicles"
        ),
    }
}

/// `dmvslam agent` (started by `launch`): a vehicle, or with `--centre` the fusion centre.
pub fn cmd_agent(a: AgentArgs) -> Result<()> {
    match a.id {
        Some(id) if !a.centre => Ok(dmv_fabric::agent::run_agent(&a.plan, id)?),
        _ => Ok(dmv_fabric::centre::run_centre(&a.plan)?),
    }
}

/// `dmvslam bench …`.
pub fn cmd_bench(b: BenchCmd) -> Result<()> {
    match b {
        BenchCmd::Rounds(a) => {
            let opts =
                dmv_fabric::bench::BenchOptions { vehicles: a.vehicles, sizes: a.sizes, component_budget: a.budget };
            let rows = dmv_fabric::bench::bench_rounds(&opts)?;
            print!("{}", dmv_fabric::bench::table(&rows, opts.vehicles));
            Ok(())
        }
    }
}
