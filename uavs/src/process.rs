//! The UAV process loop: assignments in, the flight model run up to now at
//! each wake-up (an event, its tick, or the model's next event), the
//! requests a reached waypoint calls for, telemetry at its rate.

use std::time::Duration;

use datamule_planner::model::Node;
use datamule_wire::authority::Member;
use datamule_wire::child::{Child, ChildSetupError};
use datamule_wire::clock::Stamper;
use datamule_wire::ipc::IpcError;
use datamule_wire::nodes::node_from_wire;
use datamule_wire::refusals::{Follow, MALFORMED};
use datamule_wire::rundir::{RunDir, RunDirError};
use thiserror::Error;

use crate::agent::{Agent, Need};
use crate::link::Link;
use datamule_wire::files::uav::UavSaved;

/// Why a UAV process stopped.
#[derive(Debug, Error)]
pub enum UavRunError {
    #[error(transparent)]
    Setup(#[from] ChildSetupError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
}

/// Run UAV `u` until SIGTERM.
pub fn run(dir: &RunDir, u: usize, incarnation: u32) -> Result<(), UavRunError> {
    let child = Child::open(dir, Member::uav(u), incarnation)?;
    let p = &child.scenario.problem;
    let cfg = &child.cfg;
    let link = Link::open(&child, u)?;
    // Real-time before the start, if asked ([runtime] uav_rt_priority);
    // the summary says which it got.
    let scheduling = datamule_wire::sched::request_fifo(cfg.uav_rt_priority);
    tracing::info!("UAV {u} scheduling: {scheduling}");
    let sched_path = dir.uav_scheduling(u);
    std::fs::write(&sched_path, format!("{scheduling}\n"))
        .map_err(|source| RunDirError::Io { path: sched_path.clone(), source })?;
    let Some(start) = child.start() else { return Ok(()) };
    let saved = UavSaved::read(dir, u).unwrap_or(UavSaved { at: p.uavs[u].base as i32, ..UavSaved::default() });
    let at = node_from_wire(p, saved.at).unwrap_or(Node::Base(p.uavs[u].base));
    let stamp = Stamper::new(u as u32, incarnation, start.clock);
    let mut agent = Agent::new(u, p, start.clock, cfg.sinks_per_process, dir.clone(), at, stamp, saved);
    agent.note_memory();
    agent.save();
    let telemetry_period = Duration::from_secs_f64(1.0 / cfg.telemetry_hz);
    // The agent counts what it refuses in its saved state; the refusal
    // file follows it.
    let mut malformed = Follow::new(MALFORMED, agent.saved.dropped_messages);
    link.send_telemetry(&mut agent);
    child.serve_until(Duration::from_millis(cfg.tick_ms), |_| -> Result<Option<Duration>, UavRunError> {
        // Assignments first, before any hand-over that may block: the
        // flight model runs up to now under the plan it had (a hand-over
        // due on the way waits for the step below), then takes the new one:
        // it cannot have acted on a plan before it heard of it.
        let epoch = agent.epoch;
        link.read_assignments(&mut agent);
        agent.take_heard();
        if agent.epoch != epoch {
            // Acknowledged at once: the allocator plans from what it flies.
            link.send_telemetry(&mut agent);
        }
        step(&mut agent, &link);
        link.drop_stale_staged();
        if agent.last_telemetry.elapsed() >= telemetry_period {
            link.send_telemetry(&mut agent);
        }
        malformed.sync(&mut child.refusals(), agent.saved.dropped_messages);
        // Woken at the model's next event (reaching a stop, the end of a
        // wait), not up to a tick after it; an event already due (a
        // hand-over to try again) waits for the tick.
        let now = agent.clock.now();
        Ok(agent.next_event().filter(|&t| t > now).map(|t| agent.clock.wall(t - now)))
    })?;
    agent.save();
    Ok(())
}

/// One tick: run the flight model up to now, doing the collections and
/// deliveries it calls for on the way; telemetry at every node reached.
fn step(agent: &mut Agent<'_>, link: &Link<'_>) {
    // A tick can pass several nodes; each due hand-over is done in turn.
    loop {
        let at = agent.at;
        let need = agent.advance(agent.clock.now());
        if agent.at != at {
            // Reached a node or left one: the allocator plans from this.
            agent.save();
            link.send_telemetry(agent);
        }
        let ok = match need {
            None => return,
            Some(Need::Collect(sink)) => {
                let ok = link.collect(agent, sink);
                agent.collected(ok, agent.clock.now());
                ok
            }
            Some(Need::Deliver(base)) => {
                let ok = link.deliver(agent, base);
                agent.delivered(ok, agent.clock.now());
                ok
            }
        };
        // Assignments read during the hand-over, at the times they came
        // (the telemetry below acknowledges a new one).
        agent.take_heard();
        agent.save();
        link.send_telemetry(agent);
        // After the telemetry the allocator re-plans on, not before it (a
        // sample reads /proc, about 22 us); the next save keeps it.
        agent.note_memory();
        if !ok {
            return;
        }
    }
}
