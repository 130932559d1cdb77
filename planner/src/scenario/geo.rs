//! Geographic positions (WGS84 latitude, longitude, altitude) and the local
//! east-north-up frame around a reference point, through Earth-centred
//! coordinates: exact for the ellipsoid both ways, so a city-sized network
//! keeps its true distances (to well under a metre per kilometre) and a
//! projected position maps back to its latitude and longitude.

use nalgebra::{Matrix3, Vector3};

use crate::node::Pos;

const WGS84_A: f64 = 6_378_137.0;
const WGS84_F: f64 = 1.0 / 298.257_223_563;
const E2: f64 = WGS84_F * (2.0 - WGS84_F);

fn ecef(lat_deg: f64, lon_deg: f64, alt: f64) -> Vector3<f64> {
    let (lat, lon) = (lat_deg.to_radians(), lon_deg.to_radians());
    let n = WGS84_A / (1.0 - E2 * lat.sin().powi(2)).sqrt();
    Vector3::new(
        (n + alt) * lat.cos() * lon.cos(),
        (n + alt) * lat.cos() * lon.sin(),
        (n * (1.0 - E2) + alt) * lat.sin(),
    )
}

/// Earth-centred coordinates to `[lat, lon, alt]` (degrees, metres), by
/// fixed-point iteration on the latitude (converges to far below a
/// millimetre near the surface in a few steps).
fn geodetic(v: Vector3<f64>) -> [f64; 3] {
    let p = (v.x * v.x + v.y * v.y).sqrt();
    let lon = v.y.atan2(v.x);
    let mut lat = v.z.atan2(p * (1.0 - E2));
    let mut alt = 0.0;
    for _ in 0..8 {
        let n = WGS84_A / (1.0 - E2 * lat.sin().powi(2)).sqrt();
        alt = p / lat.cos() - n;
        lat = v.z.atan2(p * (1.0 - E2 * n / (n + alt)));
    }
    [lat.to_degrees(), lon.to_degrees(), alt]
}

/// Whether `lat`, `lon` are a latitude in [-90, 90] and a longitude in
/// [-180, 180] (degrees; NaN is neither).
pub fn on_earth(lat: f64, lon: f64) -> bool {
    (-90.0..=90.0).contains(&lat) && (-180.0..=180.0).contains(&lon)
}

/// A local east-north-up frame: metres east (x), north (y) and up (z) of a
/// reference latitude and longitude at altitude 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoFrame {
    pub lat0: f64,
    pub lon0: f64,
    origin: Vector3<f64>,
    /// Earth-centred to east-north-up.
    rot: Matrix3<f64>,
}

impl GeoFrame {
    /// The frame at `lat0`, `lon0` (degrees).
    pub fn at(lat0: f64, lon0: f64) -> GeoFrame {
        let (la, lo) = (lat0.to_radians(), lon0.to_radians());
        #[rustfmt::skip]
        let rot = Matrix3::new(
            -lo.sin(),            lo.cos(),             0.0,
            -la.sin() * lo.cos(), -la.sin() * lo.sin(), la.cos(),
            la.cos() * lo.cos(),  la.cos() * lo.sin(),  la.sin(),
        );
        GeoFrame { lat0, lon0, origin: ecef(lat0, lon0, 0.0), rot }
    }

    /// The frame at the centroid (mean latitude and longitude) of `points`.
    pub fn centroid(points: &[[f64; 3]]) -> GeoFrame {
        let n = points.len().max(1) as f64;
        GeoFrame::at(points.iter().map(|p| p[0]).sum::<f64>() / n, points.iter().map(|p| p[1]).sum::<f64>() / n)
    }

    /// `[lat, lon, alt]` to metres in this frame.
    pub fn to_local(&self, geo: [f64; 3]) -> Pos {
        Pos::from(self.rot * (ecef(geo[0], geo[1], geo[2]) - self.origin))
    }

    /// Metres in this frame to `[lat, lon, alt]`.
    pub fn to_geo(&self, pos: Pos) -> [f64; 3] {
        geodetic(self.rot.transpose() * pos.coords + self.origin)
    }
}

/// Project `[lat, lon, alt]` points to their centroid's frame.
pub fn project(points: &[[f64; 3]]) -> (GeoFrame, Vec<Pos>) {
    let frame = GeoFrame::centroid(points);
    (frame, points.iter().map(|&p| frame.to_local(p)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_degree_of_latitude_is_about_111_km() {
        let (_, p) = project(&[[-34.5, 18.5, 0.0], [-33.5, 18.5, 0.0]]);
        let d = (p[1] - p[0]).norm();
        // WGS84 meridian degree at 34 S: 110.9 km.
        assert!((d - 110_900.0).abs() < 300.0, "{d}");
        assert!(p[1].y > p[0].y, "north is +y");
        let (_, q) = project(&[[0.0, 10.0, 0.0], [0.0, 10.001, 0.0]]);
        assert!(q[1].x > q[0].x, "east is +x");
    }

    #[test]
    fn local_positions_map_back_to_their_coordinates() {
        let pts = [[-33.9715, 18.6021, 0.0], [-34.0125, 18.4950, 12.0], [-33.9002, 18.4983, 3.5]];
        let (frame, local) = project(&pts);
        for (g, p) in pts.iter().zip(&local) {
            let back = frame.to_geo(*p);
            assert!((back[0] - g[0]).abs() < 1e-9 && (back[1] - g[1]).abs() < 1e-9, "{back:?} vs {g:?}");
            assert!((back[2] - g[2]).abs() < 1e-4, "{back:?} vs {g:?}");
        }
        // And a frame given by hand: its origin is (0, 0, 0), 1 km north is
        // about 0.009 degrees of latitude.
        let f = GeoFrame::at(-33.92, 18.42);
        let o = f.to_geo(Pos::origin());
        assert!((o[0] + 33.92).abs() < 1e-12 && (o[1] - 18.42).abs() < 1e-12 && o[2].abs() < 1e-6);
        let n = f.to_geo(Pos::new(0.0, 1000.0, 0.0));
        assert!((n[0] - o[0] - 0.00902).abs() < 1e-4, "{n:?}");
    }
}
