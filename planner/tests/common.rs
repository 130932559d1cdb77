//! Helpers shared by the planner's integration tests.
#![allow(dead_code)]

use datamule_planner::scenario::raw::{
    BaseSinkWord, RawBase, RawBaseSink, RawBaseSinkRule, RawGenerate, RawLinks, RawScenario, RawSink, RawUav,
    SinkSinkLinks,
};
use datamule_planner::scenario::Format;
use datamule_planner::Scenario;

pub fn toml(text: &str) -> Scenario {
    Scenario::parse(text, "test.toml", Format::Toml).unwrap_or_else(|e| panic!("{e}"))
}

pub fn refused(text: &str) -> String {
    match Scenario::parse(text, "bad.toml", Format::Toml) {
        Ok(_) => panic!("scenario was accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

pub fn base(id: &str, x: f64, y: f64) -> RawBase {
    RawBase { id: id.into(), pos: Some(vec![x, y, 0.0]), ..RawBase::default() }
}

pub fn sink(id: &str, x: f64, y: f64, revisit: f64, energy: f64) -> RawSink {
    RawSink {
        id: id.into(),
        pos: Some(vec![x, y, 0.0]),
        revisit: Some(revisit),
        energy: Some(energy),
        ..RawSink::default()
    }
}

pub fn uav(id: &str, base: &str, speed: f64) -> RawUav {
    RawUav { id: id.into(), base: base.into(), speed, ..RawUav::default() }
}

/// A generated network with `uavs` UAVs on the first bases.
pub fn generated(seed: u64, sinks: i64, bases: i64, uavs: usize, nearest: Option<i64>, speeds: &[f64]) -> RawScenario {
    RawScenario {
        name: Some(format!("gen-{seed}")),
        links: Some(RawLinks {
            sink_sink: Some(SinkSinkLinks::Complete.into()),
            base_sink: Some(match nearest {
                Some(k) => RawBaseSink::Rule(RawBaseSinkRule { nearest: Some(k), radius: None }),
                None => RawBaseSink::Word(BaseSinkWord::Complete.into()),
            }),
            extra: Vec::new(),
        }),
        generate: Some(RawGenerate {
            seed,
            sinks,
            bases,
            area: vec![1000.0, 1000.0],
            energy: Some(vec![1.0, 20.0]),
            revisit: Some(vec![0.0, 5.0]),
        }),
        uav: (0..uavs)
            .map(|u| uav(&format!("U{}", u + 1), &format!("B{}", (u as i64 % bases) + 1), speeds[u % speeds.len()]))
            .collect(),
        ..RawScenario::default()
    }
}

pub fn build(raw: RawScenario) -> Scenario {
    Scenario::from_raw(raw, "", "generated", Format::Json).unwrap_or_else(|e| panic!("{e}"))
}
