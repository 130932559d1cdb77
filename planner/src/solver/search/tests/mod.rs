//! Tests of the search: its pricing against the cost model
//! ([`pricing`]) and its plans ([`solve`]), on random networks of several
//! kinds.

mod pricing;
mod solve;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::ctx::Ctx;
use super::route::End;
use crate::cost::evaluate_route;
use crate::graph::DeliveryPath;
use crate::model::Node;
use crate::scenario::raw::{
    BaseSinkWord, RawBaseSink, RawBaseSinkRule, RawBounds, RawCost, RawGenerate, RawLinks, RawScenario, RawUav,
    SinkSinkLinks,
};
use crate::scenario::{Format, Scenario};
use crate::state::{Location, PlanState};

/// A random network of one of several kinds.
pub(super) fn network(seed: u64, kind: u64) -> Scenario {
    network_of(seed, kind, 4..=25)
}

/// [`network`] with a number of sinks drawn from `sinks`.
pub(super) fn network_of(seed: u64, kind: u64, sinks: std::ops::RangeInclusive<i64>) -> Scenario {
    let mut rng = ChaCha8Rng::seed_from_u64(seed * 31 + kind);
    let sinks = rng.random_range(sinks);
    let bases = rng.random_range(1..=4);
    let uavs = rng.random_range(1..=bases.min(3) as usize);
    let weight = if kind % 2 == 0 { 0.5 } else { 80.0 };
    let sparse = kind % 5 == 4;
    let raw = RawScenario {
        name: Some(format!("t{seed}-{kind}")),
        cost: Some(RawCost { alpha: Some(weight), beta: Some(weight * 1.3), gamma: Some(1.0) }),
        bounds: (kind % 3 == 1).then(|| RawBounds {
            max_wait: Some(rng.random_range(0.0..1.0)),
            max_late: Some(rng.random_range(2.0..8.0)),
        }),
        links: Some(RawLinks {
            sink_sink: Some(if sparse { SinkSinkLinks::None } else { SinkSinkLinks::Complete }.into()),
            base_sink: Some(if sparse {
                RawBaseSink::Word(BaseSinkWord::Complete.into())
            } else {
                RawBaseSink::Rule(RawBaseSinkRule { nearest: Some(2), radius: None })
            }),
            extra: Vec::new(),
        }),
        generate: Some(RawGenerate {
            seed,
            sinks,
            bases,
            area: vec![800.0, 800.0],
            energy: Some(vec![1.0, 20.0]),
            revisit: Some(vec![0.0, 4.0]),
        }),
        uav: (0..uavs)
            .map(|u| RawUav {
                id: format!("U{u}"),
                base: format!("B{}", u + 1),
                speed: [300.0, 450.0, 700.0][u],
                energy_per_m: Some([1.0, 1.4, 0.8][u]),
                battery: (kind % 4 == 2).then_some(rng.random_range(1500.0..4000.0)),
                memory: (kind % 4 == 3).then_some(rng.random_range(30..120)),
            })
            .collect(),
        ..RawScenario::default()
    };
    let mut s = Scenario::from_raw(raw, "", "test", Format::Json).expect("valid");
    if kind % 3 == 2 {
        for sink in &mut s.problem.sinks {
            sink.service = rng.random_range(0.0..0.5);
        }
    }
    for sink in &mut s.problem.sinks {
        sink.bytes = rng.random_range(0..20);
    }
    s
}

/// A round start, or a live state with time running and UAVs away.
pub(super) fn state_for(s: &Scenario, live: bool, rng: &mut ChaCha8Rng) -> PlanState {
    let p = &s.problem;
    let mut st = PlanState::round_start(p);
    if live {
        st.now = rng.random_range(0.0..3.0);
        for sink in &mut st.sinks {
            sink.taken = rng.random::<f64>() < 0.2;
            sink.ready_at += st.now * 0.5;
        }
        let u = rng.random_range(0..p.uavs.len());
        let a = rng.random_range(0..p.sinks.len());
        st.uavs[u].at = if rng.random() {
            Location::Sink(a)
        } else {
            Location::Flying { from: Node::Base(p.uavs[u].base), to: Node::Sink(a), remaining_m: 40.0 }
        };
        st.uavs[u].carried_bytes = 5;
    }
    st
}

pub(super) fn delivery_of(end: &End) -> Option<DeliveryPath> {
    match end {
        End::Stay(_) => None,
        End::Deliver { base, via, length } => Some(DeliveryPath { base: *base, via: via.clone(), length: *length }),
    }
}

/// The cost model's total of UAV `u` flying `seq` then `end`, and whether
/// it is feasible.
pub(super) fn truth(ctx: &Ctx<'_>, u: usize, seq: &[usize], end: &End) -> (f64, bool) {
    let e = evaluate_route(ctx.problem, ctx.state, u, seq, delivery_of(end).as_ref());
    (e.terms.total, e.violations.is_empty())
}
