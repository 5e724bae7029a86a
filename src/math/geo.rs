//! Geodetic ↔ local tangent plane (ENU) conversion on the WGS-84 ellipsoid.
//!
//! Missions carry positions as latitude/longitude (degrees, or degE7 on the
//! wire) and altitude; the plant and controllers work in a local ENU frame
//! (x east, y north, z up, metres) whose origin is home. The conversion goes
//! through Earth-centred Earth-fixed (ECEF) coordinates, so it stays exact
//! (to the ellipsoid) at any distance, unlike a flat-earth scaling.
//!
//! Altitudes are treated as heights above the ellipsoid: the daemon reports
//! them back through the same conversion, so AMSL in == AMSL out and the
//! geoid separation (tens of metres, constant over a flight) cancels out.
//! The daemon reuses [`LocalFrame`] for GLOBAL_POSITION_INT and HOME_POSITION.

use nalgebra::Vector3;

/// WGS-84 semi-major axis, m.
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS-84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// First eccentricity squared, e² = f (2 − f).
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// A geodetic position: latitude and longitude in degrees (north and east
/// positive), altitude in metres (AMSL, see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geodetic {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

impl Geodetic {
    pub fn new(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Self {
        Self {
            lat_deg,
            lon_deg,
            alt_m,
        }
    }

    /// True when latitude and longitude are finite and in range.
    pub fn is_valid(&self) -> bool {
        self.lat_deg.is_finite()
            && self.lon_deg.is_finite()
            && self.alt_m.is_finite()
            && self.lat_deg.abs() <= 90.0
            && self.lon_deg.abs() <= 180.0
    }

    /// ECEF coordinates, m.
    pub fn to_ecef(&self) -> Vector3<f64> {
        let (sl, cl) = self.lat_deg.to_radians().sin_cos();
        let (so, co) = self.lon_deg.to_radians().sin_cos();
        let n = WGS84_A / (1.0 - WGS84_E2 * sl * sl).sqrt();
        let h = self.alt_m;
        Vector3::new(
            (n + h) * cl * co,
            (n + h) * cl * so,
            (n * (1.0 - WGS84_E2) + h) * sl,
        )
    }

    /// Geodetic coordinates of an ECEF point (fixed-point iteration on the
    /// latitude; converges to below a micrometre in a few rounds anywhere
    /// near the surface).
    pub fn from_ecef(p: &Vector3<f64>) -> Self {
        let lon = p.y.atan2(p.x);
        let rho = (p.x * p.x + p.y * p.y).sqrt();
        let mut lat = p.z.atan2(rho * (1.0 - WGS84_E2));
        let mut h = 0.0;
        for _ in 0..8 {
            let sl = lat.sin();
            let n = WGS84_A / (1.0 - WGS84_E2 * sl * sl).sqrt();
            // Near the poles rho/cos(lat) is ill-conditioned: use the z form.
            h = if lat.cos().abs() > 1e-6 {
                rho / lat.cos() - n
            } else {
                p.z / sl - n * (1.0 - WGS84_E2)
            };
            lat = p.z.atan2(rho * (1.0 - WGS84_E2 * n / (n + h)));
        }
        Self {
            lat_deg: lat.to_degrees(),
            lon_deg: lon.to_degrees(),
            alt_m: h,
        }
    }
}

/// A local ENU tangent plane anchored at an origin (home).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    origin: Geodetic,
    origin_ecef: Vector3<f64>,
    /// Rows: east, north, up unit vectors in ECEF.
    rot: nalgebra::Matrix3<f64>,
}

impl LocalFrame {
    pub fn new(origin: Geodetic) -> Self {
        let (sl, cl) = origin.lat_deg.to_radians().sin_cos();
        let (so, co) = origin.lon_deg.to_radians().sin_cos();
        let rot =
            nalgebra::Matrix3::new(-so, co, 0.0, -sl * co, -sl * so, cl, cl * co, cl * so, sl);
        Self {
            origin,
            origin_ecef: origin.to_ecef(),
            rot,
        }
    }

    pub fn origin(&self) -> Geodetic {
        self.origin
    }

    /// ENU position of `g` relative to the origin, m.
    pub fn to_enu(&self, g: &Geodetic) -> Vector3<f64> {
        self.rot * (g.to_ecef() - self.origin_ecef)
    }

    /// Geodetic position of a local ENU point.
    pub fn to_geodetic(&self, enu: &Vector3<f64>) -> Geodetic {
        Geodetic::from_ecef(&(self.origin_ecef + self.rot.transpose() * enu))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn epfl() -> Geodetic {
        Geodetic::new(46.5191, 6.5668, 400.0)
    }

    #[test]
    fn origin_maps_to_zero_and_back() {
        let f = LocalFrame::new(epfl());
        assert!(f.to_enu(&epfl()).norm() < 1e-9);
        let g = f.to_geodetic(&Vector3::zeros());
        assert!((g.lat_deg - 46.5191).abs() < 1e-12);
        assert!((g.lon_deg - 6.5668).abs() < 1e-12);
        assert!((g.alt_m - 400.0).abs() < 1e-6);
    }

    #[test]
    fn axes_point_east_north_up() {
        // Given small offsets in latitude, longitude and altitude,
        // then they land on the north, east and up axes with the WGS-84
        // meridian/prime-vertical radii at 46.5° (about 111.16 km and
        // 76.74 km per degree).
        let f = LocalFrame::new(epfl());
        let north = f.to_enu(&Geodetic::new(46.5201, 6.5668, 400.0));
        assert!(
            (north.y - 111.16).abs() < 0.05 && north.x.abs() < 1e-6,
            "{north}"
        );
        let east = f.to_enu(&Geodetic::new(46.5191, 6.5678, 400.0));
        assert!(
            (east.x - 76.74).abs() < 0.01 && east.y.abs() < 0.01,
            "{east}"
        );
        let up = f.to_enu(&Geodetic::new(46.5191, 6.5668, 410.0));
        assert!((up.z - 10.0).abs() < 1e-6 && up.xy().norm() < 1e-6);
    }

    #[test]
    fn tangent_plane_drops_below_at_distance() {
        // The earth curves away from the tangent plane: 10 km east the
        // surface is about d²/(2R) ≈ 7.8 m below it.
        let f = LocalFrame::new(epfl());
        let g = f.to_geodetic(&Vector3::new(10_000.0, 0.0, 0.0));
        assert!((g.alt_m - 400.0 - 7.85).abs() < 0.05, "{}", g.alt_m);
    }

    #[test]
    fn round_trip_is_exact_over_mission_distances() {
        let f = LocalFrame::new(epfl());
        for p in [
            Vector3::new(4.0, 0.0, 5.0),
            Vector3::new(-1234.5, 987.6, 120.0),
            Vector3::new(30_000.0, -20_000.0, -50.0),
        ] {
            let back = f.to_enu(&f.to_geodetic(&p));
            assert!((back - p).norm() < 1e-6, "{p} -> {back}");
        }
    }

    #[test]
    fn ecef_of_equator_and_pole() {
        let e = Geodetic::new(0.0, 0.0, 0.0).to_ecef();
        assert!((e - Vector3::new(WGS84_A, 0.0, 0.0)).norm() < 1e-6);
        let p = Geodetic::new(90.0, 0.0, 0.0).to_ecef();
        let b = WGS84_A * (1.0 - WGS84_F);
        assert!((p.z - b).abs() < 1e-6 && p.xy().norm() < 1e-6);
        let g = Geodetic::from_ecef(&p);
        assert!((g.lat_deg - 90.0).abs() < 1e-9 && g.alt_m.abs() < 1e-6);
    }
}
