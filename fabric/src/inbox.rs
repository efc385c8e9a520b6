//! What every participant the supervisor commands (a vehicle's agent process, the fusion centre
//! of a centralised algorithm) does between phases: wait for its next valid command, blocking on
//! the command listener with a deadline, and check that the supervisor is still alive whenever
//! nothing arrived for `liveness_ms`; and [`wait_slice`], the one bounded WaitSet wait of every
//! collecting loop (an agent's consensus round, the centre's scans, the recorder).

use crate::plan::Plan;
use crate::services::{node_liveness, port, Command, Receiver, ServiceError, Svc, PROTOCOL_VERSION, SUPERVISOR_NODE};
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSet, WaitSetRunResult};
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

/// What one bounded wait on a WaitSet ([`wait_slice`]) saw.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// A notification arrived: drain the services again.
    Event,
    /// The slice passed without one: time for the caller's liveness checks.
    Quiet,
    /// SIGINT or SIGTERM arrived.
    Terminated,
}

/// The one blocking wait of every collecting loop (an agent's consensus round, the centre's
/// scans, the recorder): blocks on `waitset` for at most `slice` (the caller passes
/// `min(liveness, deadline − now)`), never busy-waits. The callers drain, check what is
/// complete and what is late by their own rules; only this wait is shared.
///
/// # Errors
/// [`ServiceError::Port`] when the WaitSet fails.
pub fn wait_slice(waitset: &WaitSet<Svc>, slice: Duration) -> Result<Wake, ServiceError> {
    let mut woke = false;
    let r = waitset.wait_and_process_once_with_timeout(
        |_| {
            woke = true;
            CallbackProgression::Continue
        },
        slice,
    );
    Ok(match port("waitset", r)? {
        WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt => Wake::Terminated,
        _ if woke => Wake::Event,
        _ => Wake::Quiet,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::services::{create_node, map_service};

    /// Real iceoryx2 in one process: a quiet slice is `Quiet`, a notification wakes the wait as
    /// `Event` (within a generous slice, so a slow machine cannot make it `Quiet`), and the
    /// listener drained, the next slice is quiet again.
    #[test]
    fn wait_slice_tells_an_event_from_a_quiet_slice() {
        let plan = Plan { run_id: crate::launch::fresh_run_id(), ..crate::plan::tests::plan() };
        {
            let node = create_node("inbox-wait-test", &plan.iceoryx_config()).unwrap();
            let (name, _maps, events) = map_service(&node, &plan, 0).unwrap();
            let listener = port(&name, events.listener_builder().create()).unwrap();
            let notifier = port(&name, events.notifier_builder().create()).unwrap();
            let waitset = port("waitset", WaitSetBuilder::new().create::<Svc>()).unwrap();
            let _guard = port(&name, waitset.attach_notification(&listener)).unwrap();
            assert_eq!(wait_slice(&waitset, Duration::from_millis(5)).unwrap(), Wake::Quiet);
            notifier.notify().unwrap();
            assert_eq!(wait_slice(&waitset, Duration::from_secs(10)).unwrap(), Wake::Event);
            port(&name, listener.try_wait(|_| {})).unwrap();
            assert_eq!(wait_slice(&waitset, Duration::from_millis(5)).unwrap(), Wake::Quiet);
        }
        // every port and the node are gone: what is left of the run in /dev/shm can go
        crate::preflight::remove_run_leftovers(plan.run_id);
        let prefix = format!("dmv{:016x}", plan.run_id);
        let left: Vec<String> = std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.filter_map(|e| e.ok()?.file_name().into_string().ok()).filter(|n| n.starts_with(&prefix)).collect()
            })
            .unwrap_or_default();
        assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    }
}
