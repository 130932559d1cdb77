//! The colours a user sees a run in: one per UAV, the same in the live map,
//! the GeoJSON (simplestyle `stroke`, `marker-color`) and the MCAP's
//! `foxglove.LocationFix`, so Drone2 is the same colour in QGIS, Foxglove
//! and the browser; and the colours of everything else on the live map
//! (bases, links, sinks by the age of their data), chosen apart from the
//! UAVs'.
//!
//! Sized by a test, not by eye: every UAV colour is at least
//! [`APART_FROM_MARKS`] (CIE76 ΔE) from every mark colour (the sink ramp
//! end to end, bases, links, the white map) and [`APART_FROM_EACH_OTHER`]
//! from every other UAV colour (ΔE 2.3 is a just noticeable difference; 20
//! reads as a different colour at a glance). Eight colours; a ninth UAV
//! takes the first again. Not here: the static SVG figures (`svg.rs`),
//! which have no sink ramp and keep the Okabe-Ito palette.

/// A colour, 8 bits a channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    /// `#rrggbb`.
    pub fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }

    /// Channels in [0, 1] (Foxglove's `Color`).
    pub fn unit(self) -> [f64; 3] {
        [self.0, self.1, self.2].map(|c| (f64::from(c) / 255.0 * 1000.0).round() / 1000.0)
    }

    /// Linear interpolation from `self` (0) to `to` (1), per channel.
    pub fn towards(self, to: Rgb, f: f64) -> Rgb {
        let f = f.clamp(0.0, 1.0);
        let mix = |a: u8, b: u8| (f64::from(a) + f * (f64::from(b) - f64::from(a))).round() as u8;
        Rgb(mix(self.0, to.0), mix(self.1, to.1), mix(self.2, to.2))
    }
}

/// The UAV colours: blue, orange, mauve, sky, purple, yellow, midnight,
/// magenta (Okabe-Ito's without its green and vermillion, which read as
/// the sinks' fresh and old, and four more).
pub const UAVS: [Rgb; 8] = [
    Rgb(0x00, 0x72, 0xb2),
    Rgb(0xe6, 0x9f, 0x00),
    Rgb(0xcc, 0x79, 0xa7),
    Rgb(0x56, 0xb4, 0xe9),
    Rgb(0x6a, 0x3d, 0x9a),
    Rgb(0xf0, 0xe4, 0x42),
    Rgb(0x19, 0x19, 0x70),
    Rgb(0xff, 0x00, 0xff),
];

/// The colour of UAV `u`.
pub fn uav(u: usize) -> Rgb {
    UAVS[u % UAVS.len()]
}

/// A sink with nothing pending.
pub const SINK_IDLE: Rgb = Rgb(0xbb, 0xbb, 0xbb);
/// A sink whose oldest pending reading is fresh; the ramp runs from here
/// to [`SINK_OLD`] (at two revisit periods).
pub const SINK_FRESH: Rgb = Rgb(0x2a, 0x9d, 0x8f);
pub const SINK_OLD: Rgb = Rgb(0xd6, 0x28, 0x28);
/// A sink's colour: [`SINK_IDLE`] with nothing pending, else from
/// [`SINK_FRESH`] to [`SINK_OLD`] as its oldest pending reading ages
/// (`age` minutes) to two revisit periods (or 5 minutes, for a sink that
/// is always ready).
pub fn sink(pending: u64, age: Option<f64>, revisit: f64) -> Rgb {
    match age {
        Some(age) if pending > 0 => SINK_FRESH.towards(SINK_OLD, age / (2.0 * revisit).max(5.0)),
        _ => SINK_IDLE,
    }
}

/// Bases (squares) and links of P.
pub const BASE: Rgb = Rgb(0x33, 0x33, 0x33);
pub const LINK: Rgb = Rgb(0xd0, 0xd0, 0xd0);

/// Least ΔE between a UAV colour and any mark colour.
pub const APART_FROM_MARKS: f64 = 30.0;
/// Least ΔE between two UAV colours.
pub const APART_FROM_EACH_OTHER: f64 = 20.0;

/// CIE L*a*b* (D65) of an sRGB colour.
fn lab(c: Rgb) -> [f64; 3] {
    let lin = |v: u8| {
        let v = f64::from(v) / 255.0;
        if v <= 0.04045 {
            v / 12.92
        } else {
            ((v + 0.055) / 1.055).powf(2.4)
        }
    };
    let (r, g, b) = (lin(c.0), lin(c.1), lin(c.2));
    let x = (0.4124 * r + 0.3576 * g + 0.1805 * b) / 0.95047;
    let y = 0.2126 * r + 0.7152 * g + 0.0722 * b;
    let z = (0.0193 * r + 0.1192 * g + 0.9505 * b) / 1.08883;
    let f = |t: f64| if t > 0.008856 { t.cbrt() } else { 7.787 * t + 16.0 / 116.0 };
    [116.0 * f(y) - 16.0, 500.0 * (f(x) - f(y)), 200.0 * (f(y) - f(z))]
}

/// CIE76 colour difference.
pub fn delta_e(a: Rgb, b: Rgb) -> f64 {
    let (a, b) = (lab(a), lab(b));
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uav_colours_do_not_collide_with_the_marks_or_each_other() {
        let mut marks = vec![SINK_IDLE, BASE, LINK, Rgb(255, 255, 255)];
        marks.extend((0..=20).map(|i| SINK_FRESH.towards(SINK_OLD, f64::from(i) / 20.0)));
        for (i, &u) in UAVS.iter().enumerate() {
            for &m in &marks {
                let d = delta_e(u, m);
                assert!(d >= APART_FROM_MARKS, "UAV colour {} is {d:.1} from mark {}", u.hex(), m.hex());
            }
            for &v in &UAVS[i + 1..] {
                let d = delta_e(u, v);
                assert!(d >= APART_FROM_EACH_OTHER, "UAV colours {} and {} are {d:.1} apart", u.hex(), v.hex());
            }
        }
    }

    #[test]
    fn delta_e_is_zero_for_one_colour_and_large_for_black_and_white() {
        assert_eq!(delta_e(UAVS[0], UAVS[0]), 0.0);
        assert!((delta_e(Rgb(0, 0, 0), Rgb(255, 255, 255)) - 100.0).abs() < 0.5);
        assert_eq!(Rgb(0x2a, 0x9d, 0x8f).hex(), "#2a9d8f");
        assert_eq!(Rgb(0, 0, 0).towards(Rgb(200, 100, 0), 0.5), Rgb(100, 50, 0));
        // A sink's colour: idle with nothing pending, old at two revisits.
        assert_eq!(sink(0, Some(9.0), 1.0), SINK_IDLE);
        assert_eq!(sink(3, None, 1.0), SINK_IDLE);
        assert_eq!(sink(3, Some(0.0), 4.0), SINK_FRESH);
        assert_eq!(sink(3, Some(8.0), 4.0), SINK_OLD);
        assert_eq!(sink(3, Some(20.0), 1.0), SINK_OLD, "5 minutes for a sink always ready");
    }
}
