//! The UAV process loop: assignments in, the flight model run up to now at
//! each wake-up (an event, its tick, or the model's next event), the
//! requests a reached waypoint calls for, telemetry at its rate.

use std::time::Duration;

use datamule_planner::model::Node;
use datamule_wire::authority::Member;
use datamule_wire::child::{Child, ChildSetupError};
use datamule_wire::clock::{SimClock, Stamper};
use datamule_wire::files::uav::{Arrival, Arrivals, UavSaved};
use datamule_wire::ipc::IpcError;
use datamule_wire::nodes::node_from_wire;
use datamule_wire::refusals::{Follow, MALFORMED};
use datamule_wire::rundir::{RunDir, RunDirError};
use thiserror::Error;

use crate::agent::{Agent, Need};
use crate::link::{Link, Ports, UavAgent};
use crate::saver::Saver;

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
    let ports = Ports::open(&child, u)?;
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
    let link = ports.start(Stamper::new(u as u32, incarnation, start.clock));
    let mut uav = Uav {
        agent: Agent::new(u, p, at, start.clock.now(), saved),
        link,
        clock: start.clock,
        saver: Saver::spawn(dir.uav_state(u)),
        arrivals: Arrivals::of(dir, u),
    };
    uav.note_memory();
    uav.save();
    let telemetry_period = Duration::from_secs_f64(1.0 / cfg.telemetry_hz);
    // The agent counts what it refuses in its saved state; the refusal
    // file follows it.
    let mut malformed = Follow::new(MALFORMED, uav.agent.refusals());
    uav.link.send_telemetry(&uav.agent);
    child.serve_until(Duration::from_millis(cfg.tick_ms), |_| -> Result<Option<Duration>, UavRunError> {
        // Assignments first, before any hand-over that may block: the
        // flight model runs up to now under the plan it had (a hand-over
        // due on the way waits for the step below), then takes the new one:
        // it cannot have acted on a plan before it heard of it.
        let epoch = uav.agent.epoch();
        uav.link.read_assignments(&mut uav.agent);
        uav.take_heard();
        if uav.agent.epoch() != epoch {
            // Acknowledged at once: the allocator plans from what it flies.
            uav.link.send_telemetry(&uav.agent);
        }
        uav.step();
        uav.link.drop_stale_staged();
        if uav.link.telemetry_due(telemetry_period) {
            uav.link.send_telemetry(&uav.agent);
        }
        malformed.sync(&mut child.refusals(), uav.agent.refusals());
        // Woken at the model's next event (reaching a stop, the end of a
        // wait), not up to a tick after it; an event already due (a
        // hand-over to try again) waits for the tick.
        let now = uav.clock.now();
        Ok(uav.agent.next_event().filter(|&t| t > now).map(|t| uav.clock.wall(t - now)))
    })?;
    uav.save();
    Ok(())
}

/// The agent with what it does not do itself: its ports, the clock, its
/// state's writer and its arrivals' record.
struct Uav<'p, 'c> {
    agent: UavAgent<'p>,
    link: Link<'c>,
    clock: SimClock,
    saver: Saver,
    arrivals: Arrivals,
}

impl Uav<'_, '_> {
    /// One tick: run the flight model up to now, doing the collections and
    /// deliveries it calls for on the way; telemetry at every node reached.
    fn step(&mut self) {
        // A tick can pass several nodes; each due hand-over is done in turn.
        loop {
            let at = self.agent.at();
            let need = self.agent.advance(self.clock.now());
            self.record_arrivals();
            if self.agent.at() != at {
                // Reached a node or left one: the allocator plans from this.
                self.save();
                self.link.send_telemetry(&self.agent);
            }
            let ok = match need {
                None => return,
                Some(Need::Collect(sink)) => {
                    let ok = self.link.collect(&mut self.agent, sink);
                    self.agent.collected(ok, self.clock.now());
                    ok
                }
                Some(Need::Deliver(base)) => {
                    let ok = self.link.deliver(&mut self.agent, base);
                    self.agent.delivered(ok, self.clock.now());
                    ok
                }
            };
            // Assignments read during the hand-over, at the times they came
            // (the telemetry below acknowledges a new one).
            self.take_heard();
            self.save();
            self.link.send_telemetry(&self.agent);
            // After the telemetry the allocator re-plans on, not before it
            // (a sample reads /proc, about 22 us); the next save keeps it.
            self.note_memory();
            if !ok {
                return;
            }
        }
    }

    /// The agent takes the assignments it heard (flying up to each).
    fn take_heard(&mut self) {
        self.agent.take_heard();
        self.record_arrivals();
    }

    /// Append the agent's arrivals to the run directory's record, each
    /// with how far the flight model was behind the clock as it took it:
    /// hand-overs take wall time the plan does not count, and the model
    /// catches up after them in scenario time, so a UAV can fly its plan
    /// exactly and still late.
    fn record_arrivals(&mut self) {
        for a in self.agent.take_arrivals() {
            let lag = (self.clock.now() - a.at).max(0.0);
            if let Err(e) = self.arrivals.append(Arrival { deviation: a.deviation, lag: Some(lag) }) {
                tracing::warn!("cannot record an arrival: {e}");
            }
        }
    }

    /// Hand the agent's state to the writer ([`crate::saver`]).
    fn save(&mut self) {
        self.saver.post(self.agent.to_save());
    }

    /// Sample this process's memory into the agent's peak.
    fn note_memory(&mut self) {
        if let Some(sample) = datamule_wire::resident::of(std::process::id()) {
            self.agent.note_memory(sample);
        }
    }
}
