//! The one place where the paper's frames meet the outside world's: every
//! NED/ENU and FRD/FLU conversion of the crate (telemetry and commands of the
//! link, mission items, NED-named `SIM_WIND_*` parameters) goes through here.
//!
//! Inside: world ENU (x east, y north, z up), body FLU, ZYX Euler angles.
//! MAVLink, missions and PX4-style parameters: world NED, body FRD.
//! Conversions (SPEC §4):
//!
//! ```text
//! N = y, E = x, D = −z                        positions, velocities, accelerations
//! roll_frd = roll_flu, pitch_frd = −pitch_flu, yaw_ned = π/2 − yaw_enu
//! p_frd = p_flu, q_frd = −q_flu, r_frd = −r_flu   body rates
//! ṙ_ned = −ṙ_enu                               yaw rates (CW vs CCW)
//! ```
//!
//! [`Ltp`] is the local tangent plane around `--home` on the WGS-84
//! ellipsoid (exact geodetic ↔ ECEF ↔ ENU, not a flat-earth approximation;
//! the conversion itself is [`crate::math::geo`], shared with missions),
//! used for GLOBAL_POSITION_INT, GPS_RAW_INT, HOME_POSITION and for incoming
//! latitude/longitude. Altitudes are AMSL; the geoid is taken as the
//! ellipsoid, which is exact enough for a simulator that owns both ends.

use std::f64::consts::FRAC_PI_2;

use nalgebra::{UnitQuaternion, Vector3};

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

/// NED heading in degrees (0 = north, CW; mission yaw params) → ENU yaw, rad.
pub fn heading_deg_to_enu_yaw(deg: f64) -> f64 {
    yaw_ned_to_enu(deg.to_radians())
}

/// ENU yaw rate (CCW positive) → NED yaw rate (CW positive), rad/s.
pub fn yaw_rate_enu_to_ned(rate: f64) -> f64 {
    -rate
}

/// NED yaw rate → ENU yaw rate, rad/s.
pub fn yaw_rate_ned_to_enu(rate: f64) -> f64 {
    -rate
}

/// ZYX Euler angles (roll, pitch, yaw) of body FLU in ENU → of body FRD in NED.
pub fn euler_enu_to_ned(e: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(e.x, -e.y, yaw_enu_to_ned(e.z))
}

/// A body vector FLU → FRD (specific force, magnetic field, rates).
pub fn flu_to_frd(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// Body rates FLU → FRD (a body vector like any other: [`flu_to_frd`]).
pub fn rates_flu_to_frd(w: &Vector3<f64>) -> Vector3<f64> {
    flu_to_frd(w)
}

/// Attitude quaternion (w, x, y, z) of body FRD in NED from ENU/FLU Euler angles.
pub fn quat_ned_frd(euler_enu: &Vector3<f64>) -> [f64; 4] {
    let e = euler_enu_to_ned(euler_enu);
    let q = UnitQuaternion::from_euler_angles(e.x, e.y, e.z);
    [q.w, q.i, q.j, q.k]
}

/// ENU/FLU Euler angles from an attitude quaternion (w, x, y, z) of body
/// FRD in NED (the inverse of [`quat_ned_frd`]); `None` when it is not a
/// rotation (zero norm, not finite).
pub fn euler_enu_from_quat_ned(q: &[f64; 4]) -> Option<Vector3<f64>> {
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !(n.is_finite() && n > 1e-6) {
        return None;
    }
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
    let (r, p, y) = q.euler_angles();
    Some(Vector3::new(r, -p, yaw_ned_to_enu(y)))
}

/// Geodetic position: latitude and longitude in degrees, altitude in m AMSL.
/// The mission model's type: telemetry, commands, offboard GLOBAL_INT and
/// mission items all convert through the same [`LocalFrame`].
pub use crate::math::geo::Geodetic as Geo;
use crate::math::geo::LocalFrame;

/// Local tangent plane (ENU) around an origin: a thin wrapper over
/// [`LocalFrame`] that keeps the origin at hand for AMSL arithmetic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ltp {
    pub origin: Geo,
    frame: LocalFrame,
}

impl Ltp {
    pub fn new(origin: Geo) -> Self {
        Self {
            origin,
            frame: LocalFrame::new(origin),
        }
    }

    /// ENU position (m) → geodetic.
    pub fn to_geo(&self, enu: &Vector3<f64>) -> Geo {
        self.frame.to_geodetic(enu)
    }

    /// Geodetic → ENU position (m).
    pub fn to_enu(&self, g: &Geo) -> Vector3<f64> {
        self.frame.to_enu(g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::rot_zyx;
    use nalgebra::Matrix3;

    #[test]
    fn vectors_and_yaw() {
        let v = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(enu_to_ned(&v), Vector3::new(2.0, 1.0, -3.0));
        assert_eq!(ned_to_enu(&enu_to_ned(&v)), v);
        // Facing east in ENU (0) is 90° in NED; facing north (π/2) is 0.
        assert!((yaw_enu_to_ned(0.0) - FRAC_PI_2).abs() < 1e-12);
        assert!(yaw_enu_to_ned(FRAC_PI_2).abs() < 1e-12);
        assert!((yaw_ned_to_enu(yaw_enu_to_ned(2.5)) - 2.5).abs() < 1e-12);
        // Heading 45° (north-east) is ENU π/4; heading 270° (west) is ±π.
        assert!((heading_deg_to_enu_yaw(45.0) - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert!((heading_deg_to_enu_yaw(270.0).abs() - std::f64::consts::PI).abs() < 1e-12);
        // Turning left (CCW from above) is a negative NED yaw rate.
        assert_eq!(yaw_rate_enu_to_ned(0.3), -0.3);
        assert_eq!(yaw_rate_ned_to_enu(yaw_rate_enu_to_ned(0.3)), 0.3);
    }

    #[test]
    fn quaternion_to_enu_euler_inverts_quat_ned_frd() {
        let e = Vector3::new(0.3, -0.2, 2.5);
        let back = euler_enu_from_quat_ned(&quat_ned_frd(&e)).unwrap();
        assert!((back - e).norm() < 1e-12, "{back}");
        assert!(euler_enu_from_quat_ned(&[0.0; 4]).is_none());
        assert!(euler_enu_from_quat_ned(&[f64::NAN, 0.0, 0.0, 0.0]).is_none());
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
