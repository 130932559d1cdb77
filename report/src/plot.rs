//! Line charts as SVG text, for the experiments (the paper's cost-per-run
//! and unvisited-per-threshold figures). Axes with round tick values, one
//! colour per series (the same palette as the route maps), a legend.
//! Deliberately small: no dependency, nothing but lines and markers.

use std::fmt::Write;

use crate::svg::{colour, escape, FONT_FAMILY};

/// One named series of (x, y) points.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    /// Drawn thicker and dashed (e.g. an average).
    pub emphasis: bool,
}

/// A chart.
#[derive(Debug, Clone, PartialEq)]
pub struct LineChart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Draw steps (value holds until the next x) instead of straight lines.
    pub steps: bool,
}

const W: f64 = 760.0;
const H: f64 = 440.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 170.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 55.0;

/// A "nice" tick step for a span (1, 2 or 5 times a power of ten).
fn tick_step(span: f64, target: f64) -> f64 {
    nice_step(span / target)
}

/// The 1, 2 or 5 times a power of ten nearest to `raw`.
pub fn nice_step(raw: f64) -> f64 {
    let raw = raw.max(f64::MIN_POSITIVE);
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    mag * if f < 1.5 {
        1.0
    } else if f < 3.5 {
        2.0
    } else if f < 7.5 {
        5.0
    } else {
        10.0
    }
}

fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let step = tick_step(hi - lo, 6.0);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + step * 1e-9 {
        out.push(if t.abs() < step * 1e-9 { 0.0 } else { t });
        t += step;
    }
    out
}

fn label(v: f64) -> String {
    if v == v.round() && v.abs() < 1e9 {
        format!("{}", v as i64)
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    }
}

/// The plot area: data ranges and where they land on the picture.
struct Axes {
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    /// Plot width and height.
    pw: f64,
    ph: f64,
}

impl Axes {
    /// Ranges that hold every finite point, y from zero where it is near.
    fn of(series: &[Series]) -> Axes {
        let pts = series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for &(x, y) in pts.filter(|p| p.0.is_finite() && p.1.is_finite()) {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        if x1 <= x0 {
            x1 = x0 + 1.0;
        }
        // Counts and costs read best from zero when it is near.
        if y0 > 0.0 && y0 < 0.5 * y1 {
            y0 = 0.0;
        }
        if y1 <= y0 {
            y1 = y0 + 1.0;
        }
        let pad = (y1 - y0) * 0.05;
        let (y0, y1) = (if y0 == 0.0 { 0.0 } else { y0 - pad }, y1 + pad);
        Axes { x0, x1, y0, y1, pw: W - LEFT - RIGHT, ph: H - TOP - BOTTOM }
    }

    fn sx(&self, x: f64) -> f64 {
        LEFT + (x - self.x0) / (self.x1 - self.x0) * self.pw
    }

    fn sy(&self, y: f64) -> f64 {
        TOP + self.ph - (y - self.y0) / (self.y1 - self.y0) * self.ph
    }
}

impl LineChart {
    /// Render to an SVG document.
    pub fn render(&self) -> String {
        let ax = Axes::of(&self.series);
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="{FONT_FAMILY}">"#
        );
        let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
        let _ = writeln!(s, r#"<text x="{LEFT}" y="24" font-size="15">{}</text>"#, escape(&self.title));
        self.axes(&mut s, &ax);
        for (i, series) in self.series.iter().enumerate() {
            self.series(&mut s, &ax, i, series);
        }
        s.push_str("</svg>\n");
        s
    }

    /// Grid lines and tick labels, the frame, the axis labels.
    fn axes(&self, s: &mut String, ax: &Axes) {
        let (pw, ph) = (ax.pw, ax.ph);
        for t in ticks(ax.y0, ax.y1) {
            let y = ax.sy(t);
            let _ =
                writeln!(s, r##"<line x1="{LEFT}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#e4e4e4"/>"##, LEFT + pw);
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}" font-size="11" text-anchor="end">{}</text>"#,
                LEFT - 6.0,
                y + 4.0,
                label(t)
            );
        }
        for t in ticks(ax.x0, ax.x1) {
            let x = ax.sx(t);
            let _ = writeln!(
                s,
                r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#888888"/>"##,
                TOP + ph,
                TOP + ph + 5.0
            );
            let _ = writeln!(
                s,
                r#"<text x="{x:.1}" y="{:.1}" font-size="11" text-anchor="middle">{}</text>"#,
                TOP + ph + 18.0,
                label(t)
            );
        }
        let _ =
            writeln!(s, r##"<rect x="{LEFT}" y="{TOP}" width="{pw}" height="{ph}" fill="none" stroke="#444444"/>"##);
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" font-size="12" text-anchor="middle">{}</text>"#,
            LEFT + pw / 2.0,
            H - 12.0,
            escape(&self.x_label)
        );
        let _ = writeln!(
            s,
            r#"<text x="16" y="{:.1}" font-size="12" text-anchor="middle" transform="rotate(-90 16 {:.1})">{}</text>"#,
            TOP + ph / 2.0,
            TOP + ph / 2.0,
            escape(&self.y_label)
        );
    }

    /// One series: its line (and markers), and its legend entry.
    fn series(&self, s: &mut String, ax: &Axes, i: usize, series: &Series) {
        let c = if series.emphasis { "#000000" } else { colour(i) };
        let mut path = Vec::new();
        for (k, &(x, y)) in series.points.iter().enumerate() {
            if self.steps && k > 0 {
                let prev_y = series.points[k - 1].1;
                path.push(format!("{:.1},{:.1}", ax.sx(x), ax.sy(prev_y)));
            }
            path.push(format!("{:.1},{:.1}", ax.sx(x), ax.sy(y)));
        }
        let (width, dash) = if series.emphasis { (2.5, r#" stroke-dasharray="6 4""#) } else { (1.8, "") };
        let _ = writeln!(
            s,
            r#"<polyline fill="none" stroke="{c}" stroke-width="{width}"{dash} points="{}"/>"#,
            path.join(" ")
        );
        if !self.steps {
            for &(x, y) in &series.points {
                let _ = writeln!(s, r#"<circle cx="{:.1}" cy="{:.1}" r="2.6" fill="{c}"/>"#, ax.sx(x), ax.sy(y));
            }
        }
        let ly = TOP + 14.0 + 18.0 * i as f64;
        let lx = LEFT + ax.pw + 14.0;
        let _ = writeln!(
            s,
            r#"<line x1="{lx}" y1="{ly}" x2="{}" y2="{ly}" stroke="{c}" stroke-width="{width}"{dash}/>"#,
            lx + 22.0
        );
        let _ =
            writeln!(s, r#"<text x="{}" y="{}" font-size="12">{}</text>"#, lx + 28.0, ly + 4.0, escape(&series.name));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round() {
        assert_eq!(ticks(0.0, 10.0), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert_eq!(ticks(0.0, 1.0), vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]);
        assert_eq!(label(0.6000000000000001), "0.6");
    }
}
