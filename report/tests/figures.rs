//! Rendered figures carry their text. Regression: the map SVG asked only
//! for the generic `sans-serif`, which the PNG renderer resolved to a font
//! the machine did not have, so every map PNG came out with no title, no
//! sink or base ids and no legend labels (the plots, which named DejaVu
//! Sans, had theirs).

use datamule_planner::{Cooperative, PlanState, Scenario, Solver};
use datamule_report::{map, plot, png};

/// The SVG without any of its `<text>` elements.
fn without_text(svg: &str) -> String {
    let mut out = String::new();
    let mut rest = svg;
    while let Some(i) = rest.find("<text") {
        out.push_str(&rest[..i]);
        let end = rest[i..].find("</text>").expect("a closed text element") + i + "</text>".len();
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}

/// Pixels that differ between the figure rendered with and without its text.
fn text_pixels(svg: &str) -> usize {
    let fonts = png::fonts();
    let with = png::render(svg, &fonts).unwrap();
    let stripped = without_text(svg);
    assert_ne!(stripped, svg, "the figure has text elements");
    let without = png::render(&stripped, &fonts).unwrap();
    with.pixels().iter().zip(without.pixels()).filter(|(a, b)| a != b).count()
}

#[test]
fn a_rendered_map_has_its_title_ids_and_legend() {
    let s = Scenario::default_scenario();
    let p = &s.problem;
    let plan = Cooperative.solve(p, &PlanState::round_start(p)).unwrap();
    let svg = map::render(p, &plan, "paper-random - cooperative - round 0");
    // 35 ids, a title, 4 legend entries and a line of help: thousands of
    // pixels of text. A map without text differs in none.
    let n = text_pixels(&svg);
    assert!(n > 3_000, "only {n} pixels of text");
}

#[test]
fn a_generic_family_alone_still_gets_a_font() {
    let svg = r#"<svg xmlns="http://www.w3.org/2000/svg" width="200" height="40" font-family="sans-serif">
<rect width="100%" height="100%" fill="white"/><text x="4" y="28" font-size="20">Drone1 B5</text></svg>"#;
    let n = text_pixels(svg);
    assert!(n > 200, "only {n} pixels of text");
}

#[test]
fn a_rendered_plot_has_its_labels() {
    let chart = plot::LineChart {
        title: "unvisited sinks".into(),
        x_label: "threshold (min)".into(),
        y_label: "sinks".into(),
        series: vec![plot::Series {
            name: "cooperative".into(),
            points: vec![(0.0, 3.0), (1.0, 1.0)],
            emphasis: false,
        }],
        steps: true,
    };
    let n = text_pixels(&chart.render());
    assert!(n > 1_000, "only {n} pixels of text");
}
