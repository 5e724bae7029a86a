//! The one place where the paper's frames meet MAVLink's.
//!
//! Inside: world ENU (x east, y north, z up), body FLU, ZYX Euler angles.
//! MAVLink: world NED, body FRD. Conversions (SPEC §4):
//!
//! ```text
//! N = y, E = x, D = −z                        positions, velocities, accelerations
//! roll_frd = roll_flu, pitch_frd = −pitch_flu, yaw_ned = π/2 − yaw_enu
//! p_frd = p_flu, q_frd = −q_flu, r_frd = −r_flu   body rates
//! ```
//!
//! [`Ltp`] is the local tangent plane around `--home` on the WGS-84
//! ellipsoid (exact geodetic ↔ ECEF ↔ ENU, not a flat-earth approximation),
//! used for GLOBAL_POSITION_INT, GPS_RAW_INT, HOME_POSITION and for incoming
//! latitude/longitude. Altitudes are AMSL; the geoid is taken as the
//! ellipsoid, which is exact enough for a simulator that owns both ends.

use std::f64::consts::FRAC_PI_2;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use crate::math::wrap_pi;

/// ENU vector → NED vector.
pub fn enu_to_ned(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// NED vector → ENU vector (the same swap, it is its own inverse).
pub fn ned_to_enu(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// ENU yaw (0 = east, CCW) → NED yaw (0 = north, CW), wrapped to (−π, π].
pub fn yaw_enu_to_ned(yaw: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - yaw)
}

/// NED yaw → ENU yaw.
pub fn yaw_ned_to_enu(yaw: f64) -> f64 {
    wrap_pi(FRAC_PI_2 - yaw)
}

/// ZYX Euler angles (roll, pitch, yaw) of body FLU in ENU → of body FRD in NED.
pub fn euler_enu_to_ned(e: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(e.x, -e.y, yaw_enu_to_ned(e.z))
}

/// Body rates FLU → FRD.
pub fn rates_flu_to_frd(w: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(w.x, -w.y, -w.z)
}

/// Attitude quaternion (w, x, y, z) of body FRD in NED from ENU/FLU Euler angles.
pub fn quat_ned_frd(euler_enu: &Vector3<f64>) -> [f64; 4] {
    let e = euler_enu_to_ned(euler_enu);
    let q = UnitQuaternion::from_euler_angles(e.x, e.y, e.z);
    [q.w, q.i, q.j, q.k]
}

/// WGS-84 semi-major axis, m.
const WGS84_A: f64 = 6_378_137.0;
/// WGS-84 first eccentricity squared.
const WGS84_E2: f64 = 6.694_379_990_14e-3;

/// Geodetic position: latitude and longitude in degrees, altitude in m AMSL.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geo {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

fn geo_to_ecef(g: &Geo) -> Vector3<f64> {
    let (sl, cl) = g.lat_deg.to_radians().sin_cos();
    let (so, co) = g.lon_deg.to_radians().sin_cos();
    let n = WGS84_A / (1.0 - WGS84_E2 * sl * sl).sqrt();
    Vector3::new(
        (n + g.alt_m) * cl * co,
        (n + g.alt_m) * cl * so,
        (n * (1.0 - WGS84_E2) + g.alt_m) * sl,
    )
}

fn ecef_to_geo(p: &Vector3<f64>) -> Geo {
    let lon = p.y.atan2(p.x);
    let r = (p.x * p.x + p.y * p.y).sqrt();
    // Fixed-point iteration on latitude: converges to < 1e-12 rad in a few
    // rounds anywhere but at the poles' centre, which a SITL never visits.
    let mut lat = p.z.atan2(r * (1.0 - WGS84_E2));
    let mut h = 0.0;
    for _ in 0..6 {
        let s = lat.sin();
        let n = WGS84_A / (1.0 - WGS84_E2 * s * s).sqrt();
        h = r / lat.cos() - n;
        lat = p.z.atan2(r * (1.0 - WGS84_E2 * n / (n + h)));
    }
    Geo {
        lat_deg: lat.to_degrees(),
        lon_deg: lon.to_degrees(),
        alt_m: h,
    }
}

/// Local tangent plane (ENU) around an origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ltp {
    pub origin: Geo,
    ecef0: Vector3<f64>,
    /// Rotation ECEF → ENU.
    r: Matrix3<f64>,
}

impl Ltp {
    pub fn new(origin: Geo) -> Self {
        let (sl, cl) = origin.lat_deg.to_radians().sin_cos();
        let (so, co) = origin.lon_deg.to_radians().sin_cos();
        let r = Matrix3::new(-so, co, 0.0, -sl * co, -sl * so, cl, cl * co, cl * so, sl);
        Self {
            origin,
            ecef0: geo_to_ecef(&origin),
            r,
        }
    }

    /// ENU position (m) → geodetic.
    pub fn to_geo(&self, enu: &Vector3<f64>) -> Geo {
        ecef_to_geo(&(self.ecef0 + self.r.transpose() * enu))
    }

    /// Geodetic → ENU position (m).
    pub fn to_enu(&self, g: &Geo) -> Vector3<f64> {
        self.r * (geo_to_ecef(g) - self.ecef0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::rot_zyx;

    #[test]
    fn vectors_and_yaw() {
        let v = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(enu_to_ned(&v), Vector3::new(2.0, 1.0, -3.0));
        assert_eq!(ned_to_enu(&enu_to_ned(&v)), v);
        // Facing east in ENU (0) is 90° in NED; facing north (π/2) is 0.
        assert!((yaw_enu_to_ned(0.0) - FRAC_PI_2).abs() < 1e-12);
        assert!(yaw_enu_to_ned(FRAC_PI_2).abs() < 1e-12);
        assert!((yaw_ned_to_enu(yaw_enu_to_ned(2.5)) - 2.5).abs() < 1e-12);
    }

    #[test]
    fn attitude_conversion_matches_the_frame_change() {
        // R_ned_frd = T R_enu_flu B with T: ENU→NED, B: FRD→FLU.
        let t = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
        let b = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        for e in [
            Vector3::new(0.3, -0.2, 1.1),
            Vector3::new(-0.5, 0.4, -2.9),
            Vector3::new(0.0, 0.0, 0.0),
        ] {
            let expect = t * rot_zyx(&e) * b;
            let got = rot_zyx(&euler_enu_to_ned(&e));
            assert!((expect - got).norm() < 1e-12, "{e}");
            let q = quat_ned_frd(&e);
            let uq =
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
            assert!((uq.to_rotation_matrix().matrix() - expect).norm() < 1e-12);
        }
        // Body rates: ω_frd = B ω_flu.
        let w = Vector3::new(0.1, 0.2, 0.3);
        assert_eq!(rates_flu_to_frd(&w), b * w);
    }

    #[test]
    fn tangent_plane_round_trip_and_scale() {
        let home = Geo {
            lat_deg: 46.5191,
            lon_deg: 6.5668,
            alt_m: 400.0,
        };
        let ltp = Ltp::new(home);
        let g0 = ltp.to_geo(&Vector3::zeros());
        assert!((g0.lat_deg - home.lat_deg).abs() < 1e-10);
        assert!((g0.alt_m - 400.0).abs() < 1e-6);
        // 1 km north is about 1/111.2 km of latitude, 100 m up is +100 m.
        let g = ltp.to_geo(&Vector3::new(0.0, 1000.0, 100.0));
        assert!(((g.lat_deg - home.lat_deg) * 111_170.0 - 1000.0).abs() < 5.0);
        assert!((g.alt_m - 500.08).abs() < 0.1, "{}", g.alt_m);
        let back = ltp.to_enu(&g);
        assert!((back - Vector3::new(0.0, 1000.0, 100.0)).norm() < 1e-6);
        // East is +longitude.
        assert!(ltp.to_geo(&Vector3::new(50.0, 0.0, 0.0)).lon_deg > home.lon_deg);
    }
}
