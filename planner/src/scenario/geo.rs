//! Geographic positions (WGS84 latitude, longitude, altitude) projected to
//! the local east-north-up frame around the scenario's centroid, through
//! Earth-centred coordinates: exact for the ellipsoid, so a city-sized
//! network keeps its true distances (to well under a metre per kilometre).

use nalgebra::{Matrix3, Vector3};

use crate::node::Pos;

const WGS84_A: f64 = 6_378_137.0;
const WGS84_F: f64 = 1.0 / 298.257_223_563;

fn ecef(lat_deg: f64, lon_deg: f64, alt: f64) -> Vector3<f64> {
    let (lat, lon) = (lat_deg.to_radians(), lon_deg.to_radians());
    let e2 = WGS84_F * (2.0 - WGS84_F);
    let n = WGS84_A / (1.0 - e2 * lat.sin().powi(2)).sqrt();
    Vector3::new(
        (n + alt) * lat.cos() * lon.cos(),
        (n + alt) * lat.cos() * lon.sin(),
        (n * (1.0 - e2) + alt) * lat.sin(),
    )
}

/// Project `[lat, lon, alt]` points to metres east, north and up of their
/// centroid (the mean latitude and longitude, at altitude 0).
pub fn project(points: &[[f64; 3]]) -> Vec<Pos> {
    if points.is_empty() {
        return Vec::new();
    }
    let n = points.len() as f64;
    let lat0 = points.iter().map(|p| p[0]).sum::<f64>() / n;
    let lon0 = points.iter().map(|p| p[1]).sum::<f64>() / n;
    let origin = ecef(lat0, lon0, 0.0);
    let (la, lo) = (lat0.to_radians(), lon0.to_radians());
    #[rustfmt::skip]
    let rot = Matrix3::new(
        -lo.sin(),            lo.cos(),             0.0,
        -la.sin() * lo.cos(), -la.sin() * lo.sin(), la.cos(),
        la.cos() * lo.cos(),  la.cos() * lo.sin(),  la.sin(),
    );
    points.iter().map(|p| Pos::from(rot * (ecef(p[0], p[1], p[2]) - origin))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_degree_of_latitude_is_about_111_km() {
        let p = project(&[[-34.5, 18.5, 0.0], [-33.5, 18.5, 0.0]]);
        let d = (p[1] - p[0]).norm();
        // WGS84 meridian degree at 34 S: 110.9 km.
        assert!((d - 110_900.0).abs() < 300.0, "{d}");
        assert!(p[1].y > p[0].y, "north is +y");
        let q = project(&[[0.0, 10.0, 0.0], [0.0, 10.001, 0.0]]);
        assert!(q[1].x > q[0].x, "east is +x");
    }
}
