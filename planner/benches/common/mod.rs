//! The benches' networks: the paper's density (30 sinks per km^2),
//! complete sink-sink links, 10 bases, each linked to its nearest
//! max(3, uavs / 10) sinks so that every base can hold the UAVs that start
//! there (and no more: with 100 UAVs, the tight-capacity network of issue
//! 11).

use datamule_planner::scenario::raw::{
    RawBaseSink, RawBaseSinkRule, RawGenerate, RawLinks, RawScenario, RawUav, SinkSinkLinks,
};
use datamule_planner::scenario::Format;
use datamule_planner::Scenario;

/// A generated network of `sinks` sinks and `uavs` UAVs.
pub fn network(sinks: i64, uavs: usize) -> Scenario {
    let bases = 10i64;
    let side = 1000.0 * (sinks as f64 / 30.0).sqrt();
    let raw = RawScenario {
        name: Some(format!("bench-{sinks}-{uavs}")),
        links: Some(RawLinks {
            sink_sink: Some(SinkSinkLinks::Complete.into()),
            base_sink: Some(RawBaseSink::Rule(RawBaseSinkRule {
                nearest: Some((uavs as i64 / bases).max(3)),
                radius: None,
            })),
            extra: Vec::new(),
        }),
        generate: Some(RawGenerate {
            seed: 7,
            sinks,
            bases,
            area: vec![side, side],
            energy: Some(vec![1.0, 20.0]),
            revisit: Some(vec![0.0, 5.0]),
        }),
        uav: (0..uavs)
            .map(|u| RawUav {
                id: format!("U{u}"),
                base: format!("B{}", u as i64 % bases + 1),
                speed: 500.0 + 100.0 * (u % 4) as f64,
                ..RawUav::default()
            })
            .collect(),
        ..RawScenario::default()
    };
    Scenario::from_raw(raw, "", "bench", Format::Json).expect("valid bench network")
}
