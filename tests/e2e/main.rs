//! End-to-end tests that start real `dmvslam` processes over real iceoryx2 (one test binary).

/// Helpers: run `dmvslam`, read reports, wait for foreign processes, check /dev/shm.
mod common;
/// `mrclam` and `victoria-park` on the real data: `run`, and `launch` equal to `run`.
mod datasets;
/// SIGKILL of an agent mid-run, and of the supervisor; SIGINT: detection, report, cleanup.
mod faults;
/// A hostile publisher on a vehicle's map service: every defect rejected, counted, never fused.
mod hostile;
/// Two teams on one host at once; preflight of the shared-memory budget.
mod isolation;
/// A full launch with the stand-in estimator equals the in-process reference bit for bit;
/// time-varying topologies; a 32-vehicle team; CLI errors; `bench rounds`.
mod launch;
/// `dmvslam launch --algorithm`: D-FastSLAM(-KA), V1 and (with a fusion centre process)
/// C-EKF-SLAM(-KA) in processes equal `run --algorithm`; hostile feature maps; SIGKILL of the
/// centre; the unknown-name, `--record` and stand-in errors.
mod launch_algorithms;
/// `dmvslam run --record`, `replay` (bit identity, another L, a changed byte, a truncated log)
/// and `report` (summary, PNG and SVG plots, the pose table) through the real binary.
mod record;
/// Run logs of `mrclam` and `victoria-park`: the dataset's scoring rules in `run --record` and
/// `launch --record`, and `replay` from the recorded inputs without the dataset folder.
mod record_datasets;
/// `dmvslam launch --record`: replay bit identity, equality with `run --record`, `report`, and
/// a SIGKILL of a recording launch with every completed step read back.
mod record_launch;
/// `dmvslam run` (the in-process team) and `dmvslam scenarios` through the real binary.
mod run;
/// `dmvslam run --algorithm`, `table1` (and `--known-association --no-clutter`), `table2` (and
/// `--dataset`).
mod tables;
/// The PHD-SLAM vehicles of a scenario in processes equal the in-process `Team` bit for bit.
mod vehicle;
