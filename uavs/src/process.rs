//! The UAV process loop: assignments in, one kinematics tick per wake-up,
//! the requests a reached waypoint calls for, telemetry at its rate.

use std::time::{Duration, Instant};

use datamule_planner::model::Node;
use datamule_wire::abi::uav_to_allocator::UavPhase;
use datamule_wire::child::{Child, ChildSetupError};
use datamule_wire::clock::Stamper;
use datamule_wire::ipc::{self, IpcError};
use datamule_wire::nodes::node_from_wire;
use datamule_wire::rundir::{read_json, RunDir};
use thiserror::Error;

use crate::agent::{Agent, UavSaved, Waypoint};
use crate::link::Link;

/// Why a UAV process stopped.
#[derive(Debug, Error)]
pub enum UavRunError {
    #[error(transparent)]
    Setup(#[from] ChildSetupError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Run UAV `u` until SIGTERM.
pub fn run(dir: &RunDir, u: usize, incarnation: u32) -> Result<(), UavRunError> {
    let child = Child::open(dir, &format!("uav-{u}-{incarnation}"), &ipc::wake_uav(u), incarnation)?;
    let p = &child.scenario.problem;
    let cfg = &child.cfg;
    let link = Link::open(&child)?;
    let Some(start) = child.start() else { return Ok(()) };
    let saved: UavSaved =
        read_json(&dir.uav_state(u)).unwrap_or(UavSaved { at: p.uavs[u].base as i32, ..UavSaved::default() });
    let at = node_from_wire(p, saved.at).unwrap_or(Node::Base(p.uavs[u].base));
    let mut agent = Agent {
        u,
        p,
        clock: start.clock,
        per_proc: cfg.sinks_per_process,
        dir: dir.clone(),
        pos: p.pos(at),
        at: Some(at),
        leg: None,
        waypoints: Vec::new(),
        epoch: 0,
        epoch_recv_ns: 0,
        done: 0,
        last_collected: -1,
        energy_used: saved.energy_used,
        carried: Vec::new(),
        phase: if matches!(at, Node::Base(_)) { UavPhase::Idle } else { UavPhase::Waiting },
        stamp: Stamper::new(u as u32, incarnation, start.clock),
        saved: UavSaved { carried: Vec::new(), ..saved },
        last_tick: Instant::now(),
        last_telemetry: Instant::now(),
    };
    agent.save();
    let telemetry_period = Duration::from_secs_f64(1.0 / cfg.telemetry_hz);
    link.send_telemetry(&mut agent);
    child.serve(Duration::from_millis(cfg.tick_ms), |_| -> Result<(), UavRunError> {
        while let Ok(Some(a)) = link.assignments.receive() {
            agent.assign(a.payload());
        }
        step(&mut agent, &link);
        if agent.last_telemetry.elapsed() >= telemetry_period {
            link.send_telemetry(&mut agent);
        }
        Ok(())
    })?;
    agent.save();
    Ok(())
}

/// One tick of the state machine: fly, and act at a reached waypoint.
fn step(agent: &mut Agent<'_>, link: &Link<'_>) {
    let Some(reached) = agent.fly() else {
        if agent.waypoints.is_empty() && matches!(agent.at, Some(Node::Base(_))) {
            agent.phase = UavPhase::Idle;
        }
        return;
    };
    match reached {
        Waypoint::Pass(Node::Base(base)) if !agent.carried.is_empty() => {
            // Passing over a base with readings on board: deliver them.
            agent.phase = UavPhase::Delivering;
            if link.deliver(agent, base) {
                agent.waypoints.remove(0);
                agent.energy_used = 0.0;
                agent.save();
                link.send_telemetry(agent);
            }
        }
        Waypoint::Pass(_) => {
            agent.waypoints.remove(0);
            agent.save();
        }
        Waypoint::Collect { sink, ready_at } => {
            if agent.clock.now() < ready_at {
                agent.phase = UavPhase::Waiting;
                return;
            }
            if link.collect(agent, sink) {
                agent.waypoints.remove(0);
                agent.done += 1;
                agent.last_collected = sink as i32;
                agent.phase = UavPhase::Flying;
                agent.save();
                link.send_telemetry(agent);
            }
        }
        Waypoint::Land(base) => {
            agent.phase = UavPhase::Delivering;
            if link.deliver(agent, base) {
                agent.waypoints.remove(0);
                agent.energy_used = 0.0;
                agent.phase = UavPhase::Idle;
                agent.save();
                link.send_telemetry(agent);
            }
        }
    }
}
