//! A map of the network and one round's routes, as in the paper's figures:
//! bases as squares, sinks as dots, the base-sink links of P in grey, one
//! colour per UAV (collection solid, delivery dashed), unvisited sinks
//! crossed in red. Plain SVG text; the caller writes it where it wants.
//! Complete sink-sink links are not drawn (they would cover the map).

use std::collections::HashSet;
use std::fmt::Write;

use datamule_planner::model::{Node, Pos, Problem};
use datamule_planner::plan::RoundPlan;

use crate::svg::{colour, escape, FONT_FAMILY};

const SIZE: f64 = 900.0;
const MARGIN: f64 = 40.0;

/// Scenario metres to picture coordinates: the network's bounding square
/// fills the map, north up.
struct Frame<'a> {
    problem: &'a Problem,
    x0: f64,
    y0: f64,
    scale: f64,
}

impl Frame<'_> {
    fn of(problem: &Problem) -> Frame<'_> {
        let all: Vec<Pos> = problem.bases.iter().map(|b| b.pos).chain(problem.sinks.iter().map(|s| s.pos)).collect();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in &all {
            x0 = x0.min(p.x);
            y0 = y0.min(p.y);
            x1 = x1.max(p.x);
            y1 = y1.max(p.y);
        }
        let span = (x1 - x0).max(y1 - y0).max(1.0);
        Frame { problem, x0, y0, scale: (SIZE - 2.0 * MARGIN) / span }
    }

    fn at(&self, n: Node) -> (f64, f64) {
        let p = self.problem.pos(n);
        (MARGIN + (p.x - self.x0) * self.scale, SIZE - MARGIN - (p.y - self.y0) * self.scale)
    }
}

/// Render the network and `plan` as an SVG document.
pub fn render(problem: &Problem, plan: &RoundPlan, title: &str) -> String {
    let frame = Frame::of(problem);
    let legend_h = 18.0 * problem.uavs.len() as f64 + 30.0;
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="{FONT_FAMILY}">"#,
        w = SIZE + 200.0,
        h = SIZE.max(legend_h)
    );
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(s, r#"<text x="{MARGIN}" y="24" font-size="16">{}</text>"#, escape(title));
    links(&mut s, &frame);
    routes(&mut s, &frame, plan);
    let unvisited: HashSet<usize> = plan.unvisited.iter().copied().collect();
    nodes(&mut s, &frame, &unvisited);
    legend(&mut s, problem, unvisited.len());
    s.push_str("</svg>\n");
    s
}

/// The links of P a map draws: all of them but the sink-sink links of a
/// complete P (they would cover the map). The live map draws the same.
pub fn drawn_links(problem: &Problem) -> impl Iterator<Item = (Node, Node)> + '_ {
    let metric = &problem.metric;
    metric.links().filter(move |(a, b)| !(matches!((a, b), (Node::Sink(_), Node::Sink(_))) && metric.is_complete()))
}

/// The links of P, in grey (complete sink-sink links left out).
fn links(s: &mut String, frame: &Frame<'_>) {
    let _ = writeln!(s, r##"<g stroke="#cccccc" stroke-width="0.8">"##);
    for (a, b) in drawn_links(frame.problem) {
        let ((ax, ay), (bx, by)) = (frame.at(a), frame.at(b));
        let _ = writeln!(s, r#"<line x1="{ax:.1}" y1="{ay:.1}" x2="{bx:.1}" y2="{by:.1}"/>"#);
    }
    let _ = writeln!(s, "</g>");
}

/// Each UAV's collection (solid) and delivery (dashed) in its colour.
fn routes(s: &mut String, frame: &Frame<'_>, plan: &RoundPlan) {
    for r in &plan.routes {
        let c = colour(r.uav);
        let mut pts = vec![frame.at(r.start)];
        pts.extend(r.collect.iter().map(|&k| frame.at(Node::Sink(k))));
        if pts.len() > 1 {
            let _ = writeln!(s, r#"<polyline fill="none" stroke="{c}" stroke-width="2.5" points="{}"/>"#, points(&pts));
        }
        if let Some(d) = &r.delivery {
            let mut dp = vec![*pts.last().expect("a route has a start")];
            dp.extend(d.via.iter().map(|&k| frame.at(Node::Sink(k))));
            dp.push(frame.at(Node::Base(d.base)));
            let _ = writeln!(
                s,
                r#"<polyline fill="none" stroke="{c}" stroke-width="2" stroke-dasharray="7 4" points="{}"/>"#,
                points(&dp)
            );
        }
    }
}

/// Sinks as dots (crossed when unvisited) and bases as squares, with ids.
fn nodes(s: &mut String, frame: &Frame<'_>, unvisited: &HashSet<usize>) {
    for (k, sink) in frame.problem.sinks.iter().enumerate() {
        let (x, y) = frame.at(Node::Sink(k));
        let _ = writeln!(s, r##"<circle cx="{x:.1}" cy="{y:.1}" r="4" fill="#444444"/>"##);
        if unvisited.contains(&k) {
            let _ = writeln!(
                s,
                r##"<path d="M{:.1} {:.1}L{:.1} {:.1}M{:.1} {:.1}L{:.1} {:.1}" stroke="#D00000" stroke-width="2.5"/>"##,
                x - 7.0,
                y - 7.0,
                x + 7.0,
                y + 7.0,
                x - 7.0,
                y + 7.0,
                x + 7.0,
                y - 7.0
            );
        }
        let _ =
            writeln!(s, r#"<text x="{:.1}" y="{:.1}" font-size="11">{}</text>"#, x + 5.0, y - 5.0, escape(&sink.id));
    }
    for (b, base) in frame.problem.bases.iter().enumerate() {
        let (x, y) = frame.at(Node::Base(b));
        let _ = writeln!(s, r##"<rect x="{:.1}" y="{:.1}" width="14" height="14" fill="#222222"/>"##, x - 7.0, y - 7.0);
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" font-size="13" font-weight="bold">{}</text>"#,
            x + 9.0,
            y + 14.0,
            escape(&base.id)
        );
    }
}

/// One line per UAV in its colour, what the strokes mean, the unvisited count.
fn legend(s: &mut String, problem: &Problem, unvisited: usize) {
    let lx = SIZE + 10.0;
    for (u, uav) in problem.uavs.iter().enumerate() {
        let y = 50.0 + 18.0 * u as f64;
        let _ = writeln!(
            s,
            r#"<line x1="{lx}" y1="{y}" x2="{}" y2="{y}" stroke="{}" stroke-width="3"/>"#,
            lx + 24.0,
            colour(u)
        );
        let _ = writeln!(s, r#"<text x="{}" y="{}" font-size="12">{}</text>"#, lx + 30.0, y + 4.0, escape(&uav.id));
    }
    let y = 50.0 + 18.0 * problem.uavs.len() as f64 + 10.0;
    let _ = writeln!(s, r#"<text x="{lx}" y="{y}" font-size="11">solid: collect, dashed: deliver</text>"#);
    if unvisited > 0 {
        let _ = writeln!(
            s,
            r##"<text x="{lx}" y="{}" font-size="11" fill="#D00000">x: unvisited ({unvisited})</text>"##,
            y + 16.0
        );
    }
}

fn points(p: &[(f64, f64)]) -> String {
    p.iter().map(|(x, y)| format!("{x:.1},{y:.1}")).collect::<Vec<_>>().join(" ")
}
