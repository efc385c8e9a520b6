//! `dmvslam launch`: the supervisor in this process and one `dmvslam agent` process per vehicle
//! (the same executable), plus, for a centralised algorithm (C-EKF-SLAM(-KA)), one fusion centre
//! process `dmvslam agent --centre` ([`crate::centre`]). Cleans stale runs first, checks /dev/shm, shows progress, writes the
//! report, and leaves no process and no shared memory behind.

use crate::algorithms::{check_runnable, map_capacity, Algorithm};
use crate::estimator::{load_scenario_with, EstimatorError};
use crate::launch_report::Report;
use crate::plan::{Deadlines, EstimatorSpec, Limits, Plan, PlanError};
use crate::preflight::{clean_stale_runs, preflight, run_dir, run_files, try_lock_run, PreflightError, RUN_LOCK};
use crate::recorder::{RecordTarget, Recorder, RecorderError};
use crate::supervisor::{Progress, Supervisor, SupervisorError};
use crate::topology::TopologySpec;
use dmv_replay::LogSummary;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// Options of `dmvslam launch`.
#[derive(Clone, Debug)]
pub struct LaunchOptions {
    /// `standin` (the stand-in estimator), or a scenario (embedded name or TOML path) whose
    /// vehicles run `dmv_agent::slam::Vehicle` on its simulated trial 0.
    pub scenario: String,
    /// The folder of a dataset scenario, replacing the scenario's own (`--dataset DIR`).
    pub dataset: Option<PathBuf>,
    /// Team size of the stand-in (a scenario brings its own).
    pub vehicles: usize,
    /// Time steps: the stand-in's (default 10), or at most the scenario's (default all).
    pub steps: Option<usize>,
    pub consensus_steps: usize,
    /// The stand-in's seed (default 1), or a replacement for the scenario's.
    pub seed: Option<u64>,
    /// Components per stand-in map.
    pub components: usize,
    /// The stand-in's adjacency; a scenario's comes from its simulation (distance rule).
    pub topology: TopologySpec,
    /// A scenario's topology script (`dmv_scenarios::Topology`, TOML) applied on top of the
    /// distance rule.
    pub topology_script: Option<PathBuf>,
    pub report: Option<PathBuf>,
    /// Run id; derived from the process id and the clock when absent.
    pub run_id: Option<u64>,
    pub limits: Limits,
    pub deadlines: Deadlines,
    /// The executable that runs `agent`; the current one when absent.
    pub exe: Option<PathBuf>,
    /// Print progress lines (`step t/T`) on stdout, also when not on a terminal.
    pub quiet: bool,
    /// Record the run to an MCAP run log ([`crate::recorder`]; scenarios, DMV-PHD-SLAM only).
    pub record: Option<RecordTarget>,
    /// The estimator of every agent (a scenario's); a centralised one runs in a fusion centre.
    pub algorithm: Algorithm,
}

impl Default for LaunchOptions {
    fn default() -> Self {
        Self {
            scenario: "standin".into(),
            dataset: None,
            vehicles: 4,
            steps: None,
            consensus_steps: 3,
            seed: None,
            components: 16,
            topology: TopologySpec::Ring,
            topology_script: None,
            report: None,
            run_id: None,
            limits: Limits::default(),
            deadlines: Deadlines::default(),
            exe: None,
            quiet: false,
            record: None,
            algorithm: Algorithm::DmvPhdSlam,
        }
    }
}

/// The result of a launch.
#[derive(Debug)]
pub struct LaunchOutcome {
    pub report: Report,
    pub report_path: Option<PathBuf>,
    /// The run log of `--record`.
    pub recorded: Option<LogSummary>,
}

/// Why a launch failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The options do not make a valid plan.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The scenario does not load or does not fit the options.
    #[error(transparent)]
    Scenario(#[from] crate::estimator::EstimatorError),
    /// The preflight check failed.
    #[error(transparent)]
    Preflight(#[from] PreflightError),
    /// The supervisor failed.
    #[error(transparent)]
    Supervisor(#[from] SupervisorError),
    /// An agent process could not be started.
    #[error("cannot start agent {id} ({exe}): {source}")]
    Spawn { id: usize, exe: String, source: std::io::Error },
    /// The fusion centre process could not be started.
    #[error("cannot start the fusion centre ({exe}): {source}")]
    SpawnCentre { exe: String, source: std::io::Error },
    /// The topology script does not load or does not fit the team (the message names the file).
    #[error("{0}")]
    Topology(String),
    /// Another launch with the same run id is running.
    #[error("run id {0:016x} is in use by a running launch")]
    RunIdInUse(u64),
    /// The recorder could not start, or did not record the whole run (the log holds every
    /// step before; the report is written).
    #[error(transparent)]
    Record(#[from] RecorderError),
    /// A file (plan, report) could not be written.
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
}

/// A run id from the process id and the clock (unique enough per host).
#[must_use]
pub fn fresh_run_id() -> u64 {
    let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
    (t ^ (u64::from(std::process::id()) << 40)).wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1
}

/// The plan of a launch.
pub fn plan_of(opts: &LaunchOptions) -> Result<Plan, LaunchError> {
    let run_id = opts.run_id.unwrap_or_else(fresh_run_id);
    let plan = if opts.scenario == "standin" {
        if opts.algorithm != Algorithm::DmvPhdSlam {
            return Err(LaunchError::Scenario(EstimatorError::Scenario {
                name: opts.scenario.clone(),
                message: format!(
                    "--algorithm {} needs a scenario; the stand-in is an estimator of its own",
                    opts.algorithm.cli_name()
                ),
            }));
        }
        if let Some(p) = &opts.topology_script {
            return Err(LaunchError::Topology(format!("{}: topology scripts apply to scenarios", p.display())));
        }
        Plan {
            run_id,
            vehicles: opts.vehicles,
            steps: opts.steps.unwrap_or(10),
            consensus_steps: opts.consensus_steps,
            seed: opts.seed.unwrap_or(1),
            estimator: EstimatorSpec::StandIn { components: opts.components },
            topology: opts.topology.clone(),
            weights: dmv_agent::WeightRule::Metropolis,
            limits: opts.limits.clone(),
            deadlines: opts.deadlines.clone(),
            record: opts.record.is_some(),
        }
    } else {
        let trial = 0;
        let dataset = opts.dataset.as_ref().map(|d| d.display().to_string());
        let (s, sim) = load_scenario_with(&opts.scenario, dataset.as_deref(), opts.seed, opts.steps, trial)?;
        if dataset.is_some() && s.dataset.is_none() {
            return Err(LaunchError::Scenario(crate::estimator::EstimatorError::Scenario {
                name: opts.scenario.clone(),
                message: "--dataset applies to dataset scenarios (mrclam, victoria-park); this one is simulated".into(),
            }));
        }
        check_runnable(opts.algorithm, &s, &sim).map_err(EstimatorError::from)?;
        let n = s.vehicles.len();
        let script = match &opts.topology_script {
            Some(p) => {
                let t = dmv_scenarios::Topology::load(&p.display().to_string())
                    .map_err(|e| LaunchError::Topology(e.to_string()))?;
                t.check_vehicles(n).map_err(|e| LaunchError::Topology(e.to_string()))?;
                Some(t)
            }
            None => None,
        };
        let edges = sim
            .steps
            .iter()
            .map(|st| {
                let e = match &script {
                    Some(t) => t.edges(st.t, &st.edges, n),
                    None => st.edges.clone(),
                };
                e.iter().map(|&(a, b)| [a, b]).collect()
            })
            .collect();
        let mut limits = opts.limits.clone();
        // the reducer's J_max bounds every map a vehicle publishes (V1: and its grid)
        let capacity = map_capacity(opts.algorithm, &s).map_err(EstimatorError::from)?;
        limits.max_components = limits.max_components.max(capacity);
        Plan {
            run_id,
            vehicles: s.vehicles.len(),
            steps: s.steps,
            consensus_steps: opts.consensus_steps,
            seed: s.seed,
            estimator: EstimatorSpec::Scenario {
                scenario: opts.scenario.clone(),
                trial,
                seed: s.seed,
                steps: s.steps,
                dataset,
                algorithm: opts.algorithm,
            },
            topology: TopologySpec::PerStep(edges),
            weights: s.consensus_weights.per_iteration(opts.consensus_steps),
            limits,
            deadlines: opts.deadlines.clone(),
            record: opts.record.is_some(),
        }
    };
    plan.validate()?;
    Ok(plan)
}

/// Agent processes of a run; killed (by pid) if still running when dropped.
struct Children(Vec<(usize, Child)>);

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            if let Ok(None) = c.try_wait() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

/// Blocks until `child` exits or `until` passes (pidfd + poll: no polling loop).
fn wait_child_until(child: &mut Child, until: std::time::Instant) {
    if let Ok(Some(_)) = child.try_wait() {
        return;
    }
    let ms = until.saturating_duration_since(std::time::Instant::now()).as_millis().min(i32::MAX as u128) as i32;
    // SAFETY: pidfd_open and poll on a descriptor we own and close.
    unsafe {
        let fd = libc::syscall(libc::SYS_pidfd_open, child.id() as libc::pid_t, 0) as i32;
        if fd >= 0 {
            let mut p = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
            libc::poll(&mut p, 1, ms);
            libc::close(fd);
        }
    }
    let _ = child.try_wait();
}

/// Runs a team: see the module doc.
pub fn launch(opts: &LaunchOptions) -> Result<LaunchOutcome, LaunchError> {
    let plan = plan_of(opts)?;
    let stale = clean_stale_runs();
    if !stale.runs.is_empty() && !opts.quiet {
        eprintln!(
            "cleaned {} crashed run(s): {} dead node(s), {} file(s)",
            stale.runs.len(),
            stale.removed,
            stale.purged
        );
    }
    preflight(&plan)?;
    let dir = run_dir(plan.run_id);
    let io = |p: &Path| {
        let path = p.display().to_string();
        move |source| LaunchError::Io { path, source }
    };
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    // held for the whole run: a later launch that can take it knows this run crashed
    let lock_path = dir.join(RUN_LOCK);
    let lock = try_lock_run(&lock_path).map_err(io(&lock_path))?.ok_or(LaunchError::RunIdInUse(plan.run_id))?;
    let plan_path = dir.join("plan.json");
    plan.write(&plan_path)?;
    let result = run_team(opts, &plan, &plan_path);
    let _ = std::fs::remove_dir_all(&dir);
    drop(lock);
    crate::preflight::remove_run_leftovers(plan.run_id);
    let (mut report, recorded) = result?;
    report.leftover_files = run_files(plan.run_id);
    let report_path = opts.report.clone();
    if let Some(p) = &report_path {
        let text = serde_json::to_string_pretty(&report).expect("report serialises");
        std::fs::write(p, text).map_err(io(p))?;
    }
    Ok(LaunchOutcome { report, report_path, recorded: recorded.transpose()? })
}

type TeamResult = (Report, Option<Result<LogSummary, RecorderError>>);

fn run_team(opts: &LaunchOptions, plan: &Plan, plan_path: &Path) -> Result<TeamResult, LaunchError> {
    let mut sup = Supervisor::open(plan)?;
    // the recorder subscribes before any agent exists, so it sees every sample
    let recorder = match &opts.record {
        Some(target) => {
            let mut target = target.clone();
            if let Some(p) = &opts.topology_script {
                target.topology_text = Some(
                    std::fs::read_to_string(p)
                        .map_err(|source| LaunchError::Io { path: p.display().to_string(), source })?,
                );
            }
            Some(Recorder::start(plan, target)?)
        }
        None => None,
    };
    let exe = match &opts.exe {
        Some(e) => e.clone(),
        None => std::env::current_exe().map_err(|source| LaunchError::Io { path: "current_exe".into(), source })?,
    };
    let mut children = Children(Vec::new());
    for id in 0..plan.vehicles {
        let child = agent_command(&exe)
            .arg("agent")
            .arg("--plan")
            .arg(plan_path)
            .arg("--id")
            .arg(id.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|source| LaunchError::Spawn { id, exe: exe.display().to_string(), source })?;
        if !opts.quiet {
            println!("agent {id} pid {}", child.id());
        }
        sup.set_child_pid(id, child.id());
        children.0.push((id, child));
    }
    if plan.is_centralised() {
        let child = agent_command(&exe)
            .arg("agent")
            .arg("--plan")
            .arg(plan_path)
            .arg("--centre")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|source| LaunchError::SpawnCentre { exe: exe.display().to_string(), source })?;
        if !opts.quiet {
            println!("centre pid {}", child.id());
        }
        sup.set_centre_pid(child.id());
        children.0.push((plan.vehicles, child));
    }
    let bar = (!opts.quiet && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(plan.steps as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} steps {msg} [{elapsed}]")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    });
    let lines = !opts.quiet && bar.is_none();
    let mut progress = |p: Progress| {
        let errors: Vec<String> =
            p.errors.iter().map(|e| e.map_or_else(|| "-".to_string(), |e| format!("{e:.1}"))).collect();
        let errors = if p.errors.iter().any(Option::is_some) {
            format!(" error [m] {}", errors.join(" "))
        } else {
            String::new()
        };
        if let Some(b) = &bar {
            b.set_position(p.step as u64);
            b.set_message(format!("{} alive, {} links{errors}", p.alive, p.links));
        } else if lines {
            println!("step {}/{} alive {} links {}{errors}", p.step, p.steps, p.alive, p.links);
        }
    };
    let result = sup.run(&mut progress);
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    if result.is_err() {
        sup.abort();
    }
    // agents exit after the Exit command (or on their own once the supervisor is gone); any
    // still running after the grace period are killed by `Children::drop`
    let grace = std::time::Instant::now() + std::time::Duration::from_millis(plan.deadlines.phase_ms);
    for (_, c) in &mut children.0 {
        wait_child_until(c, grace);
    }
    drop(children);
    sup.cleanup_dead();
    if let (Some(why), false) = (sup.recorder_detached(), opts.quiet) {
        eprintln!("recorder detached: {why}");
    }
    drop(sup);
    // after the supervisor is gone: a recorder still waiting for a step sees that and stops
    let recorded = recorder.map(Recorder::finish);
    Ok((result?, recorded))
}

/// The command of an agent (or centre) process. The binary allocates through mimalloc, whose
/// default keeps freed pages for a second before returning them; in `run` that buys speed, but
/// an agent process with its threads then peaked at 60-65 MiB against 26 MiB with glibc
/// (paper-sim, 400 steps). A 10 ms purge delay brings it to 29 MiB; an environment that sets
/// `MIMALLOC_PURGE_DELAY` itself is left alone.
fn agent_command(exe: &std::path::Path) -> Command {
    let mut c = Command::new(exe);
    if std::env::var_os(PURGE_DELAY).is_none() {
        c.env(PURGE_DELAY, AGENT_PURGE_DELAY_MS);
    }
    c
}

/// mimalloc's option (milliseconds) read from the environment at start-up.
const PURGE_DELAY: &str = "MIMALLOC_PURGE_DELAY";
const AGENT_PURGE_DELAY_MS: &str = "10";

#[cfg(test)]
mod tests {
    use super::*;

    /// Agents get the 10 ms purge delay unless the launcher's environment names one, which
    /// they then inherit unchanged.
    #[test]
    fn agents_get_the_short_purge_delay_unless_the_environment_sets_one() {
        let c = agent_command(std::path::Path::new("dmvslam"));
        let set: Vec<_> = c.get_envs().filter(|(k, _)| *k == PURGE_DELAY).collect();
        match std::env::var_os(PURGE_DELAY) {
            None => assert_eq!(set, [(std::ffi::OsStr::new(PURGE_DELAY), Some(std::ffi::OsStr::new("10")))]),
            Some(_) => assert!(set.is_empty(), "{set:?}"),
        }
    }
}
