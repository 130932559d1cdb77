//! Plans for the tools users already have: QGroundControl missions
//! ([`qgc`]) and GeoJSON maps ([`geojson`]). Both draw the path a UAV flies
//! ([`datamule_planner::flight`]), the same path the runtime sends it, at
//! the latitude and longitude of each node: the scenario's own for a
//! geographic scenario, or around an origin the user gives for one in
//! metres.

pub mod geojson;
pub mod qgc;

use datamule_planner::flight::{flown_path, Waypoint};
use datamule_planner::model::{Node, Problem};
use datamule_planner::scenario::geo::{self, GeoFrame};
use datamule_planner::{PlanState, RoundPlan, Scenario};
use thiserror::Error;

/// Why an export cannot be made.
#[derive(Debug, Error, PartialEq)]
pub enum ExportError {
    #[error(
        "{file}: positions are in metres (`pos`), and {what} needs latitude and longitude: give --origin LAT,LON \
         (the latitude and longitude of the scenario's (0, 0))"
    )]
    NoOrigin { file: String, what: &'static str },
    #[error("{file}: positions are already geographic (`geo`): --origin is only for scenarios in metres")]
    OriginNotNeeded { file: String },
    #[error("{0}")]
    BadOrigin(String),
    #[error("UAV {uav}: P does not connect two consecutive nodes of its route")]
    Unconnected { uav: String },
}

/// Parse `LAT,LON` (degrees).
pub fn parse_origin(s: &str) -> Result<(f64, f64), ExportError> {
    let bad = || ExportError::BadOrigin(format!("expected LAT,LON in degrees (e.g. -33.92,18.42), got {s:?}"));
    let (a, b) = s.split_once(',').ok_or_else(bad)?;
    let (lat, lon): (f64, f64) = (a.trim().parse().map_err(|_| bad())?, b.trim().parse().map_err(|_| bad())?);
    if !geo::on_earth(lat, lon) {
        return Err(ExportError::BadOrigin(format!("latitude in [-90, 90] and longitude in [-180, 180], got {s:?}")));
    }
    Ok((lat, lon))
}

/// The frame that maps the scenario's metres to latitude and longitude:
/// its own for a geographic scenario, the origin's otherwise. `what` names
/// the export in the error.
pub fn frame(scenario: &Scenario, origin: Option<(f64, f64)>, what: &'static str) -> Result<GeoFrame, ExportError> {
    match (scenario.geo, origin) {
        (Some(f), None) => Ok(f),
        (Some(_), Some(_)) => Err(ExportError::OriginNotNeeded { file: scenario.source.clone() }),
        (None, Some((lat, lon))) => Ok(GeoFrame::at(lat, lon)),
        (None, None) => Err(ExportError::NoOrigin { file: scenario.source.clone(), what }),
    }
}

/// One UAV's flight in a round: where it starts and the path it flies.
#[derive(Debug, Clone)]
pub struct Flight {
    pub uav: usize,
    pub start: Node,
    pub path: Vec<Waypoint>,
}

/// Every UAV's flight of `plan` from `state`, in UAV order.
pub fn flights(problem: &Problem, state: &PlanState, plan: &RoundPlan) -> Result<Vec<Flight>, ExportError> {
    plan.routes
        .iter()
        .map(|r| {
            let path = flown_path(problem, state, r)
                .ok_or_else(|| ExportError::Unconnected { uav: problem.uavs[r.uav].id.clone() })?;
            Ok(Flight { uav: r.uav, start: r.start, path })
        })
        .collect()
}

/// `[lat, lon, alt]` of a node.
fn geo_of(problem: &Problem, frame: &GeoFrame, n: Node) -> [f64; 3] {
    frame.to_geo(problem.pos(n))
}
