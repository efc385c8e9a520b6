//! What every participant the supervisor commands (a vehicle's agent process, the fusion centre
//! of a centralised algorithm) does between phases: wait for its next valid command, blocking on
//! the command listener with a deadline, and check that the supervisor is still alive whenever
//! nothing arrived for `liveness_ms`.

use crate::plan::Plan;
use crate::services::{node_liveness, Command, Receiver, ServiceError, Svc, PROTOCOL_VERSION, SUPERVISOR_NODE};
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// Why no command came.
#[derive(Debug, thiserror::Error)]
pub enum CommandWait {
    /// The supervisor node is dead or gone.
    #[error("the supervisor is gone")]
    SupervisorGone,
    /// No command came within the command deadline.
    #[error("no command from the supervisor within {ms} ms")]
    Timeout { ms: u64 },
    /// A termination signal arrived.
    #[error("terminated by a signal")]
    Terminated,
    /// An iceoryx2 port failed.
    #[error(transparent)]
    Service(#[from] ServiceError),
}

/// Waits for the next command of this run in the current protocol version (others are
/// skipped), checking the supervisor's liveness when idle.
///
/// # Errors
/// [`CommandWait`] when the supervisor is gone, the command deadline passed, a signal arrived,
/// or a port failed.
pub fn next_command(node: &Node<Svc>, cmds: &Receiver<Command>, plan: &Plan) -> Result<Command, CommandWait> {
    let deadline = Instant::now() + Duration::from_millis(plan.deadlines.command_ms);
    let cfg = plan.iceoryx_config();
    loop {
        while let Some(c) = cmds.try_next()? {
            if c.version == PROTOCOL_VERSION && c.run_id == plan.run_id {
                return Ok(c);
            }
        }
        let now = Instant::now();
        if now >= deadline {
            return Err(CommandWait::Timeout { ms: plan.deadlines.command_ms });
        }
        let slice = plan.deadlines.liveness().min(deadline - now);
        let woke = cmds.wait(slice);
        if node.wait(Duration::ZERO).is_err() {
            return Err(CommandWait::Terminated);
        }
        if !woke? {
            check_supervisor(&cfg)?;
        }
    }
}

/// `Ok` while the supervisor's node is alive.
///
/// # Errors
/// [`CommandWait::SupervisorGone`] when it is dead or gone.
pub fn check_supervisor(cfg: &iceoryx2::config::Config) -> Result<(), CommandWait> {
    if node_liveness(cfg, &[SUPERVISOR_NODE.to_string()])?[0] != Some(true) {
        return Err(CommandWait::SupervisorGone);
    }
    Ok(())
}
