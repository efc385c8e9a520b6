//! Loaders for the real datasets of Section VII: UTIAS MRCLAM (VII-B) and Victoria Park (VII-C).
//! File formats are described in `../shared/data/README.md`; every malformed file is a
//! [`DatasetError`] naming the file, line and column.

pub mod gps_smoother;
pub mod mrclam;
pub mod mrclam_team;
pub mod parse;
pub mod victoria;
pub mod victoria_team;

pub use mrclam::{load_mrclam, LandmarkTruth, LoadStats, MrclamDataset, RobotLog, StepInput};
pub use parse::{DatasetError, TIME_BACKWARDS_TOLERANCE};
pub use victoria::{load_victoria_park, VictoriaPark, VirtualVehicle};

/// `../shared/data` resolved from this crate's manifest, for tests that read the real data.
#[cfg(test)]
pub(crate) const SHARED_DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data");

/// The real-data folder `sub` under [`SHARED_DATA`], or `None` (after saying so) when absent.
#[cfg(test)]
pub(crate) fn real_data(sub: &str) -> Option<std::path::PathBuf> {
    let dir = std::path::Path::new(SHARED_DATA).join(sub);
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipped: ../shared/data not found ({} is absent)", dir.display());
        None
    }
}

/// A fresh, empty temporary directory for one test, removed again when dropped.
#[cfg(test)]
pub(crate) struct TempDir(std::path::PathBuf);

#[cfg(test)]
impl std::ops::Deref for TempDir {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

#[cfg(test)]
impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A fresh [`TempDir`] named after the test (removed first if left over).
#[cfg(test)]
pub(crate) fn temp_dir(name: &str) -> TempDir {
    let dir = std::env::temp_dir().join(format!("dmv-datasets-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create temp dir");
    TempDir(dir)
}
