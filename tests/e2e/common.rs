use dmv_fabric::estimator::run_reference;
use dmv_fabric::launch::{plan_of, LaunchOptions};
use dmv_fabric::launch_report::Report;
use dmv_fabric::plan::Plan;
use dmv_fabric::topology::TopologySpec;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

pub fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_dmvslam")
}

/// A unique run id per test (pid in the high bits, a tag in the low ones).
pub fn run_id(tag: u64) -> u64 {
    (u64::from(std::process::id()) << 24) | (0xe2e << 8) | tag
}

pub fn report_path(run_id: u64) -> PathBuf {
    std::env::temp_dir().join(format!("dmvslam-e2e-{run_id:x}.json"))
}

/// Arguments of `dmvslam launch` for a stand-in team.
pub fn launch_args(run_id: u64, vehicles: usize, steps: usize, l: usize, topology: &str) -> Vec<String> {
    [
        "launch",
        "--scenario",
        "standin",
        "--run-id",
        &format!("{run_id:x}"),
        "--vehicles",
        &vehicles.to_string(),
        "--steps",
        &steps.to_string(),
        "--consensus-steps",
        &l.to_string(),
        "--topology",
        topology,
        "--report",
        &report_path(run_id).display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// The plan the launcher builds from the same arguments (for the reference run).
pub fn plan(run_id: u64, vehicles: usize, steps: usize, l: usize, topology: TopologySpec) -> Plan {
    plan_of(&LaunchOptions {
        run_id: Some(run_id),
        vehicles,
        steps: Some(steps),
        consensus_steps: l,
        topology,
        ..Default::default()
    })
    .unwrap()
}

pub fn run(args: &[String]) -> Output {
    Command::new(exe()).args(args).stdin(Stdio::null()).output().unwrap()
}

pub fn spawn(args: &[String]) -> Child {
    Command::new(exe()).args(args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::inherit()).spawn().unwrap()
}

/// [`spawn`] with stderr piped too, for tests that read the launcher's error after it exits.
pub fn spawn_piped(args: &[String]) -> Child {
    Command::new(exe()).args(args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

pub fn read_report(run_id: u64) -> Report {
    read_report_json(run_id).0
}

/// The report of a launch, parsed and as text (the file is removed).
pub fn read_report_json(run_id: u64) -> (Report, String) {
    let p = report_path(run_id);
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let _ = std::fs::remove_file(&p);
    (serde_json::from_str(&text).unwrap(), text)
}

/// Asserts that the report's final maps and poses equal the in-process reference bit for bit.
pub fn assert_matches_reference(report: &Report, plan: &Plan) {
    let reference = run_reference(plan).unwrap();
    for (a, r) in report.agents.iter().zip(&reference) {
        let m = a.final_map.as_ref().unwrap_or_else(|| panic!("vehicle {} has no final map", a.id));
        assert_eq!(m, &r.map, "vehicle {} map", a.id);
        assert_eq!(a.map_digest, Some(dmv_fabric::wire::map_digest(&r.map)));
        let pose = a.pose.unwrap();
        for (p, q) in pose.iter().zip(&r.pose) {
            assert_eq!(p.to_bits(), q.to_bits(), "vehicle {} pose", a.id);
        }
    }
}

/// No iceoryx2 file of the run is left.
pub fn assert_clean(run_id: u64) {
    let left = dmv_fabric::preflight::run_files(run_id);
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// Reads lines of a child's stdout until `pred` holds; returns the lines read.
pub fn read_until(r: &mut impl BufRead, pred: impl Fn(&str) -> bool) -> Vec<String> {
    let mut lines = Vec::new();
    loop {
        let mut l = String::new();
        if r.read_line(&mut l).unwrap() == 0 {
            return lines;
        }
        let done = pred(l.trim_end());
        lines.push(l.trim_end().to_string());
        if done {
            return lines;
        }
    }
}

/// `agent <i> pid <p>` lines.
pub fn agent_pids(lines: &[String]) -> Vec<i32> {
    lines
        .iter()
        .filter_map(|l| l.strip_prefix("agent ").and_then(|r| r.split(" pid ").nth(1)).and_then(|p| p.parse().ok()))
        .collect()
}

pub fn reader(child: &mut Child) -> BufReader<std::process::ChildStdout> {
    BufReader::new(child.stdout.take().unwrap())
}

/// Blocks (pidfd + poll, no polling loop) until process `pid` exits or `limit` passes; true
/// when it exited. Works for processes that are not our children.
pub fn wait_foreign_exit(pid: i32, limit: Duration) -> bool {
    // SAFETY: plain syscalls on an fd we own.
    unsafe {
        let fd = libc::syscall(libc::SYS_pidfd_open, pid, 0) as i32;
        if fd < 0 {
            return true; // already gone
        }
        let mut p = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
        let r = libc::poll(&mut p, 1, limit.as_millis() as i32);
        libc::close(fd);
        r == 1
    }
}

pub fn kill9(pid: i32) {
    // SAFETY: signalling a process this test started.
    unsafe {
        libc::kill(pid, libc::SIGKILL);
    }
}

/// `&str`s as the owned arguments of [`run`] / [`spawn`].
pub fn strings(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

/// A process's output as text.
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A temporary path for test module `module`, unique per test process.
pub fn temp_path(module: &str, name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("dmvslam-e2e-{module}-{}-{name}", std::process::id()))
}

/// The folder `sub` of `../shared/data`, or `None` after saying plainly that it is absent.
pub fn data(sub: &str) -> Option<PathBuf> {
    let dir = dmv_scenarios::data_root().join(sub);
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipped: ../shared/data not found ({} is absent)", dir.display());
        None
    }
}

/// Reads a JSON file and removes it.
pub fn take_json(path: &std::path::Path) -> serde_json::Value {
    let v = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let _ = std::fs::remove_file(path);
    v
}
