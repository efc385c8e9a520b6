//! `dmv-replay`: the run-log format of dmvslam — record, read, replay, report and plots.
//!
//! A run log is an MCAP file with one JSON channel per stream ([`writer`] lists them), every
//! record a plain serde struct ([`record`]) whose `f64` values round-trip bit-exactly. The
//! writer makes every finished step durable before the next begins; the reader recovers every
//! complete step of a truncated or damaged file and says where it stops ([`reader`]). [`plots`]
//! draws the figures of Section VII of the paper from a log; [`pose_table`] writes its
//! estimates beside the truth, one CSV row per vehicle and step, for scripts.

pub mod compare;
mod container;
pub mod plots;
pub mod pose_table;
pub mod reader;
pub mod record;
pub mod schema;
pub mod writer;

pub use compare::{compare_steps, Mismatch};
pub use plots::{render_all, PlotError, PlotInfo};
pub use pose_table::{pose_rows, write_pose_table, PoseRow, PoseTableError};
pub use reader::{read_log, read_log_bytes_lenient, read_log_lenient, LogError};
pub use record::*;
pub use writer::{LogCompression, LogSummary, LogWriter, RecordError, RecordOptions, TOPICS};
