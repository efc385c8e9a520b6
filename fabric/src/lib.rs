//! `dmv-fabric`: the runtime around the estimator. The in-process team runner and its report
//! (the reference execution), the wire layout, iceoryx2 services, supervisor, agent process loop
//! and launcher.

pub mod inprocess;
pub mod report;
