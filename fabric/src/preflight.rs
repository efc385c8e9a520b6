//! Before a launch: clean what crashed runs left behind, and check that /dev/shm can hold the
//! worst case of every publisher (iceoryx2 creates sparse segments that succeed even when
//! /dev/shm is too small, and the process dies later with SIGBUS). After a run: list the files
//! of the run that are still there.

use crate::plan::{iceoryx_config, prefix_for, run_id_of_prefix, Plan, MAX_VEHICLES};
use crate::record_wire::{StepRecordHeader, RECORD_BUFFER};
use crate::services::{status_buffer, Command, Status, Svc, CMD_SUBSCRIBERS, MAP_BORROWED, MAP_LOANED};
use crate::wire::{MapHeader, COMPONENT_BYTES};
use iceoryx2::prelude::*;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// A launch that must not start.
#[derive(Debug, thiserror::Error)]
pub enum PreflightError {
    /// The worst-case shared memory of all publishers exceeds the free space of /dev/shm.
    #[error(
        "the run needs up to {needed} bytes ({:.1} MiB) of shared memory but {path} has only {available} bytes ({:.1} MiB) free; lower --max-components or the team size, or enlarge {path}",
        *needed as f64 / 1048576.0, *available as f64 / 1048576.0
    )]
    ShmTooSmall { needed: u64, available: u64, path: String },
    /// statvfs on the shared-memory directory failed.
    #[error("cannot query free space of {path}: {source}")]
    Statvfs { path: String, source: std::io::Error },
}

/// Worst-case bytes of one pub/sub publisher:
/// `(max_subscribers × (buffer + borrowed) + history + max_loaned) × sample bytes`,
/// doubled because a growing publisher holds the old segment while samples in it are in use.
#[must_use]
pub fn publisher_bytes(subscribers: usize, buffer: usize, borrowed: usize, loaned: usize, sample: u64) -> u64 {
    let samples = (subscribers * (buffer + borrowed) + loaned) as u64;
    samples.saturating_mul(sample).saturating_mul(2)
}

/// Worst-case shared memory of a whole run: every map publisher at full capacity (rounded up to
/// the power of two the growth strategy reaches), the command and status publishers.
#[must_use]
pub fn worst_case_shm_bytes(plan: &Plan) -> u64 {
    let n = plan.vehicles;
    let cap = (plan.limits.max_components as u64).checked_next_power_of_two().unwrap_or(u64::MAX);
    let map_sample =
        cap.saturating_mul(COMPONENT_BYTES as u64).saturating_add(std::mem::size_of::<MapHeader>() as u64 + 64);
    let map = publisher_bytes(n + 2, plan.limits.subscriber_buffer, MAP_BORROWED, MAP_LOANED, map_sample);
    let cmd = publisher_bytes(CMD_SUBSCRIBERS, 4, 1, 2, std::mem::size_of::<Command>() as u64 + 64);
    // a recorded run: each vehicle's step-record publisher, its map estimate at full capacity
    let record = if plan.record {
        let sample = cap
            .saturating_mul(COMPONENT_BYTES as u64)
            .saturating_add(std::mem::size_of::<StepRecordHeader>() as u64 + 64);
        publisher_bytes(1, RECORD_BUFFER, 1, 1, sample)
    } else {
        0
    };
    let status = publisher_bytes(1, status_buffer(plan), 1, 2, std::mem::size_of::<Status>() as u64 + 64);
    // two map publishers per service are allowed; the spare one is not ours to size, the owner is
    (map.saturating_add(cmd).saturating_add(status).saturating_add(record)).saturating_mul(n as u64)
}

/// Free bytes for an unprivileged user in the file system of `path`.
pub fn free_bytes(path: &Path) -> Result<u64, PreflightError> {
    let err = |source| PreflightError::Statvfs { path: path.display().to_string(), source };
    let c = std::ffi::CString::new(path.as_os_str().as_encoded_bytes())
        .map_err(|_| err(std::io::Error::from(std::io::ErrorKind::InvalidInput)))?;
    let mut s: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid C string and `s` a valid out-parameter.
    if unsafe { libc::statvfs(c.as_ptr(), &mut s) } != 0 {
        return Err(err(std::io::Error::last_os_error()));
    }
    Ok((s.f_bavail as u64).saturating_mul(s.f_frsize as u64))
}

/// Fails when `needed` exceeds the free space of `dir`.
pub fn check_shm(needed: u64, dir: &Path) -> Result<u64, PreflightError> {
    let available = free_bytes(dir)?;
    if needed > available {
        return Err(PreflightError::ShmTooSmall { needed, available, path: dir.display().to_string() });
    }
    Ok(available)
}

/// The shared-memory check of a plan against /dev/shm.
pub fn preflight(plan: &Plan) -> Result<u64, PreflightError> {
    check_shm(worst_case_shm_bytes(plan), Path::new(SHM_DIR))
}

fn iceoryx_root() -> PathBuf {
    let cfg = iceoryx2::config::Config::default();
    PathBuf::from(String::from_utf8_lossy(cfg.global.root_path().as_bytes()).into_owned())
}

fn walk(dir: &Path, depth: usize, f: &mut dyn FnMut(&Path)) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        f(&p);
        if depth > 0 && p.is_dir() {
            walk(&p, depth - 1, f);
        }
    }
}

/// Files and directories of the run `run_id` in /dev/shm and the iceoryx2 root.
#[must_use]
pub fn run_files(run_id: u64) -> Vec<String> {
    let prefix = prefix_for(run_id);
    let mut out = Vec::new();
    for root in [PathBuf::from(SHM_DIR), iceoryx_root()] {
        walk(&root, 3, &mut |p| {
            if p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with(&prefix)) {
                out.push(p.display().to_string());
            }
        });
    }
    out.sort();
    out
}

/// What [`clean_stale_runs`] did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct StaleCleanup {
    /// Runs found crashed (their launcher is gone) or abandoned (old files, no live node).
    pub runs: Vec<u64>,
    /// Dead nodes whose resources iceoryx2 removed.
    pub removed: usize,
    /// Dead nodes iceoryx2 could not remove (e.g. their details were already gone).
    pub failed: usize,
    /// Files and directories removed directly afterwards.
    pub purged: usize,
}

/// The directory of a launch's plan file and run lock.
#[must_use]
pub fn run_dir(run_id: u64) -> PathBuf {
    std::env::temp_dir().join(format!("dmvslam-{}", prefix_for(run_id)))
}

/// Name of the lock file the launcher holds (flock) for the whole run.
pub const RUN_LOCK: &str = "run.lock";

/// An exclusive flock on a run's lock file; released when dropped.
pub struct RunLock {
    _file: std::fs::File,
}

/// Takes the run lock if nobody holds it; `Ok(None)` when held by a live process.
pub fn try_lock_run(path: &Path) -> std::io::Result<Option<RunLock>> {
    use std::os::fd::AsRawFd;
    let file = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(path)?;
    // SAFETY: flock on a descriptor we own.
    let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if r == 0 {
        return Ok(Some(RunLock { _file: file }));
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(None)
    } else {
        Err(e)
    }
}

fn is_abandoned(files: &[String]) -> bool {
    files.iter().all(|f| {
        std::fs::symlink_metadata(f)
            .and_then(|m| m.modified())
            .is_ok_and(|t| t.elapsed().is_ok_and(|a| a > ABANDONED_AFTER))
    })
}

/// Removes what a crashed run left: dead nodes through iceoryx2 first, then any file of the
/// run's prefix and the node directories those files name.
fn purge_run(id: u64, out: &mut StaleCleanup) {
    let cfg = iceoryx_config(id, MAX_VEHICLES);
    let mut dead = Vec::new();
    let _ = Node::<Svc>::list(&cfg, |s| {
        if let NodeState::Dead(v) = s {
            dead.push(v);
        }
        CallbackProgression::Continue
    });
    for v in dead {
        match v.try_remove_stale_resources() {
            Ok(()) => out.removed += 1,
            Err(_) => out.failed += 1,
        }
    }
    let prefix = prefix_for(id);
    let nodes = iceoryx_root().join("nodes");
    for f in run_files(id) {
        let p = PathBuf::from(&f);
        // `<prefix><node id>.node_monitor` names the node's directory `nodes/<node id>`
        if let Some(node_id) = p
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix(&prefix))
            .and_then(|n| n.strip_suffix(".node_monitor"))
        {
            if !node_id.is_empty()
                && node_id.bytes().all(|b| b.is_ascii_digit())
                && std::fs::remove_dir_all(nodes.join(node_id)).is_ok()
            {
                out.purged += 1;
            }
        }
        let r = if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
        if r.is_ok() {
            out.purged += 1;
        }
    }
}

/// Finds every dmvslam run on this host and cleans those that crashed: a run whose launcher
/// no longer holds its run lock, or, without a lock file, whose files are all older than
/// [`ABANDONED_AFTER`]. Runs with a live node are left alone (their own processes clean up).
#[must_use]
pub fn clean_stale_runs() -> StaleCleanup {
    let mut ids = BTreeSet::new();
    for root in [PathBuf::from(SHM_DIR), iceoryx_root()] {
        walk(&root, 3, &mut |p| {
            if let Some(id) = p.file_name().and_then(|n| n.to_str()).and_then(run_id_of_prefix) {
                ids.insert(id);
            }
        });
    }
    // run directories of launches that were killed after their iceoryx2 files were cleaned
    if let Ok(rd) = std::fs::read_dir(std::env::temp_dir()) {
        for e in rd.flatten() {
            let name = e.file_name();
            if let Some(id) = name.to_str().and_then(|n| n.strip_prefix("dmvslam-")).and_then(run_id_of_prefix) {
                ids.insert(id);
            }
        }
    }
    let mut out = StaleCleanup::default();
    for id in ids {
        let lock_path = run_dir(id).join(RUN_LOCK);
        let lock = if lock_path.exists() {
            match try_lock_run(&lock_path) {
                Ok(Some(l)) => Some(l),
                _ => continue, // the launcher is alive
            }
        } else {
            let files = run_files(id);
            if files.is_empty() || !is_abandoned(&files) {
                continue;
            }
            None
        };
        let mut alive = false;
        let _ = Node::<Svc>::list(&iceoryx_config(id, MAX_VEHICLES), |s| {
            alive |= matches!(s, NodeState::Alive(_));
            CallbackProgression::Continue
        });
        if alive {
            continue;
        }
        out.runs.push(id);
        purge_run(id, &mut out);
        drop(lock);
        let _ = std::fs::remove_dir_all(run_dir(id));
    }
    out
}

/// Removes the run's global management segment (a node counter iceoryx2 keeps per prefix and
/// never removes) once no node of the run is left. Each process calls it after dropping its
/// node, so the last one out removes it.
pub fn remove_run_leftovers(run_id: u64) -> bool {
    let cfg = iceoryx_config(run_id, MAX_VEHICLES);
    let mut nodes = 0usize;
    if Node::<Svc>::list(&cfg, |_| {
        nodes += 1;
        CallbackProgression::Continue
    })
    .is_err()
        || nodes > 0
    {
        return false;
    }
    // SAFETY: no node of this run (prefix) exists, so no process of the run uses the segment.
    unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Svc>(&cfg) }.unwrap_or(false)
}

/// Age after which the management segment of a run without nodes counts as abandoned (a run
/// that is just starting has the segment before its first node is listed).
pub const ABANDONED_AFTER: std::time::Duration = std::time::Duration::from_secs(60);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn publisher_bytes_hand_value() {
        // 6 subscribers × (4 + 1) + 1 loaned = 31 samples of 1000 B, doubled
        assert_eq!(publisher_bytes(6, 4, 1, 1, 1000), 62_000);
        assert_eq!(publisher_bytes(usize::MAX / 8, 4, 1, 1, u64::MAX), u64::MAX);
    }

    #[test]
    fn worst_case_grows_with_team_and_capacity() {
        let p = crate::plan::tests::plan();
        let small = worst_case_shm_bytes(&p);
        let mut q = p.clone();
        q.vehicles = 8;
        assert!(worst_case_shm_bytes(&q) > small);
        let mut q = p.clone();
        q.limits.max_components = 3000; // rounds up to 4096 like the default
        assert_eq!(worst_case_shm_bytes(&q), small);
    }

    #[test]
    fn a_recorded_run_adds_one_record_publisher_per_vehicle() {
        let p = crate::plan::tests::plan();
        let q = Plan { record: true, ..p.clone() };
        let sample = 4096 * COMPONENT_BYTES as u64 + std::mem::size_of::<StepRecordHeader>() as u64 + 64;
        // per vehicle: 1 subscriber × (2 + 1) + 1 loaned = 4 samples, doubled
        assert_eq!(worst_case_shm_bytes(&q) - worst_case_shm_bytes(&p), 4 * 8 * sample);
    }

    #[test]
    fn shm_check_names_the_path() {
        assert!(check_shm(1, Path::new(SHM_DIR)).is_ok());
        let e = check_shm(u64::MAX, Path::new(SHM_DIR)).unwrap_err().to_string();
        assert!(e.contains("/dev/shm") && e.contains("max-components"), "{e}");
        assert!(matches!(free_bytes(Path::new("/no/such/dir")), Err(PreflightError::Statvfs { .. })));
    }
}
