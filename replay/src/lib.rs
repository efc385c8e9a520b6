//! The run-log format: record, read, replay, report and plots (issue 4).
