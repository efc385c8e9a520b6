//! Memory figures of a launch: each process's peak resident set (VmHWM of /proc/self/status,
//! read by the agent at `Finish` and sent in its status) and the shared memory of the run's
//! iceoryx2 files in /dev/shm, sampled by the supervisor after `Finish` and before the agents
//! exit: *reserved* is the sum of the file sizes (what the segments may grow into), *touched*
//! the blocks actually allocated (`st_blocks × 512`; tmpfs allocates pages on first write).

use crate::plan::prefix_for;
use crate::preflight::SHM_DIR;
use serde::{Deserialize, Serialize};
use std::os::unix::fs::MetadataExt;
use std::path::Path;

/// A `kB` field (`VmHWM`, `VmRSS`, …) of a `/proc/<pid>/status` text, in KiB.
#[must_use]
pub fn status_field_kib(status: &str, key: &str) -> Option<u64> {
    status.lines().find_map(|l| {
        let rest = l.strip_prefix(key)?.strip_prefix(':')?;
        let mut it = rest.split_whitespace();
        let v = it.next()?.parse().ok()?;
        (it.next() == Some("kB")).then_some(v)
    })
}

/// `(VmHWM, VmRSS)` of this process in KiB (0 where /proc does not say).
#[must_use]
pub fn own_rss_kib() -> (u64, u64) {
    let text = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    (status_field_kib(&text, "VmHWM").unwrap_or(0), status_field_kib(&text, "VmRSS").unwrap_or(0))
}

/// The shared memory of a run at one moment.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShmUsage {
    /// Files of the run in /dev/shm.
    pub files: usize,
    /// Sum of their sizes \[bytes\].
    pub reserved_bytes: u64,
    /// Sum of their allocated blocks \[bytes\].
    pub touched_bytes: u64,
}

/// The files in `dir` whose names start with `prefix`, summed (not recursive: iceoryx2 puts its
/// segments flat into /dev/shm).
#[must_use]
pub fn shm_usage_in(dir: &Path, prefix: &str) -> ShmUsage {
    let mut u = ShmUsage::default();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return u;
    };
    for e in rd.flatten() {
        if !e.file_name().to_str().is_some_and(|n| n.starts_with(prefix)) {
            continue;
        }
        if let Ok(m) = e.metadata() {
            if m.is_file() {
                u.files += 1;
                u.reserved_bytes += m.len();
                u.touched_bytes += m.blocks() * 512;
            }
        }
    }
    u
}

/// The shared memory of run `run_id` in /dev/shm now.
#[must_use]
pub fn shm_usage(run_id: u64) -> ShmUsage {
    shm_usage_in(Path::new(SHM_DIR), &prefix_for(run_id))
}

/// Memory of a launch, in the report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MemoryReport {
    /// Peak RSS of each agent process \[KiB\], by vehicle (`None`: it did not finish).
    pub agent_peak_rss_kib: Vec<Option<u64>>,
    /// The largest of them \[KiB\].
    pub max_agent_peak_rss_kib: Option<u64>,
    /// Peak RSS of the launcher (the supervisor's process) \[KiB\].
    pub supervisor_peak_rss_kib: u64,
    /// The run's shared memory after `Finish`, before shutdown.
    pub shm: ShmUsage,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn status_fields_are_read_in_kib() {
        let text = "Name:\tdmvslam\nVmPeak:\t  300000 kB\nVmHWM:\t   23456 kB\nVmRSS:\t   20000 kB\nThreads:\t3\n";
        assert_eq!(status_field_kib(text, "VmHWM"), Some(23456));
        assert_eq!(status_field_kib(text, "VmRSS"), Some(20000));
        assert_eq!(status_field_kib(text, "Threads"), None, "no unit");
        assert_eq!(status_field_kib(text, "VmSwap"), None);
        let (hwm, rss) = own_rss_kib();
        assert!(hwm >= rss && rss > 0, "{hwm} {rss}");
    }

    #[test]
    fn shm_usage_separates_reserved_from_touched() {
        let dir = std::env::temp_dir().join(format!("dmv-memory-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let prefix = "dmvtest_";
        // a sparse file of 1 MiB (reserved, nothing touched) and one with 8 KiB written
        std::fs::File::create(dir.join(format!("{prefix}sparse"))).unwrap().set_len(1 << 20).unwrap();
        std::fs::File::create(dir.join(format!("{prefix}dense"))).unwrap().write_all(&[7u8; 8192]).unwrap();
        std::fs::write(dir.join("other_file"), [1u8; 4096]).unwrap();
        let u = shm_usage_in(&dir, prefix);
        assert_eq!(u.files, 2);
        assert_eq!(u.reserved_bytes, (1 << 20) + 8192);
        assert!(u.touched_bytes >= 8192 && u.touched_bytes < (1 << 20), "{u:?}");
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(shm_usage_in(&dir, prefix), ShmUsage::default());
    }
}
