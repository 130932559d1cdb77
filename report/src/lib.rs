//! Presentation of plans and experiments: the paper's delivery tables, SVG
//! maps of a round, line charts, PNG copies of any of them, and the paper's
//! §4 experiments as pure functions from a network to a CSV table,
//! figures and a printed summary.
//!
//! [`export`] writes QGroundControl missions and GeoJSON maps of a round.
//! [`model`] writes the resolved problem for solvers outside datamule.
//! [`palette`] is the one set of colours a run is shown in (live map,
//! GeoJSON, MCAP).
//!
//! Everything here is computed from the planner's [`RoundPlan`]s; no
//! figure is recomputed or adjusted for display. Files are written by the
//! caller (the CLI), except [`png::svg_to_png`], which writes the PNG it
//! is asked for.
//!
//! [`RoundPlan`]: datamule_planner::RoundPlan
#![forbid(unsafe_code)]

pub mod experiments;
pub mod export;
pub mod map;
pub mod model;
pub mod palette;
pub mod plot;
pub mod png;
pub mod svg;
pub mod table;
