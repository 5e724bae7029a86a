//! Exact kinematic truth for the sensor models without the plant: an
//! analytic flight (rest, then the paper's circle with a tilt and heading
//! wobble and a slow climb), giving the state and the IMU truth (body rates
//! from ZYX Euler rates, paper eq. 4; specific force f = Rᵀ (a − g)) in
//! closed form. Used by the estimator tests and the cost example.
//!
//! Frames and units: world ENU, body FLU, SI, radians, time s.

use nalgebra::Vector3;

use super::imu::ImuTruth;
use crate::math::{body_rates, rot_zyx};
use crate::msg::QuadState;

/// A circle of `radius` at `height` around the origin, entered from rest at
/// (radius, 0, height) after `rest_s`, with the angular rate rising to
/// `omega` with time constant `ramp_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CircleFlight {
    pub rest_s: f64,
    pub radius: f64,
    pub height: f64,
    /// Circle rate, rad/s.
    pub omega: f64,
    pub ramp_s: f64,
    /// Heading at rest, rad (ENU).
    pub yaw0: f64,
    /// Wobble amplitudes (roll, pitch, yaw), rad, and rates, rad/s.
    pub wobble_amp: Vector3<f64>,
    pub wobble_rate: Vector3<f64>,
    /// Vertical excursion: z = height + climb (1 − cos(climb_rate u)).
    pub climb: f64,
    pub climb_rate: f64,
}

impl CircleFlight {
    /// The circle of missions/circle.toml (radius 4 m at 5 m, 0.1 rad/s,
    /// yaw 0.1 rad) after 2 s at rest, with a few degrees of tilt wobble, a
    /// ±17° heading swing and a 1 m climb and descent.
    pub fn paper() -> Self {
        Self {
            rest_s: 2.0,
            radius: 4.0,
            height: 5.0,
            omega: 0.1,
            ramp_s: 2.0,
            yaw0: 0.1,
            wobble_amp: Vector3::new(0.1, 0.08, 0.3),
            wobble_rate: Vector3::new(0.8, 0.6, 0.15),
            climb: 0.5,
            climb_rate: 0.3,
        }
    }

    /// State and IMU truth at `t` (s).
    pub fn at(&self, t: f64) -> (QuadState, ImuTruth) {
        let u = (t - self.rest_s).max(0.0);
        let moving = if t > self.rest_s { 1.0 } else { 0.0 };
        let e = (-u / self.ramp_s).exp();
        let phi = self.omega * (u - self.ramp_s * (1.0 - e));
        let phi_d = self.omega * (1.0 - e) * moving;
        let phi_dd = self.omega / self.ramp_s * e * moving;
        let (s, c) = phi.sin_cos();
        let r = self.radius;
        let (sz, cz) = (self.climb_rate * u).sin_cos();
        let w = self.climb_rate;
        let pos = Vector3::new(r * c, r * s, self.height + self.climb * (1.0 - cz));
        let vel = Vector3::new(-r * s * phi_d, r * c * phi_d, self.climb * w * sz * moving);
        let acc = Vector3::new(
            -r * s * phi_dd - r * c * phi_d * phi_d,
            r * c * phi_dd - r * s * phi_d * phi_d,
            self.climb * w * w * cz * moving,
        );
        let (a, k) = (self.wobble_amp, self.wobble_rate);
        let euler = Vector3::new(
            a.x * (k.x * u).sin(),
            a.y * (k.y * u).sin(),
            self.yaw0 + a.z * (k.z * u).sin(),
        );
        let euler_d = Vector3::new(
            a.x * k.x * (k.x * u).cos(),
            a.y * k.y * (k.y * u).cos(),
            a.z * k.z * (k.z * u).cos(),
        ) * moving;
        let omega = body_rates(&euler, &euler_d);
        let g = Vector3::new(0.0, 0.0, crate::model::G);
        let f = rot_zyx(&euler).transpose() * (acc + g);
        (
            QuadState {
                pos_enu: pos,
                vel_enu: vel,
                euler,
                omega_flu: omega,
            },
            ImuTruth {
                omega_flu: omega,
                specific_force_flu: f,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_are_consistent() {
        // Velocity is the derivative of position, and the specific force plus
        // gravity (rotated to the world) that of velocity (central differences).
        let fl = CircleFlight::paper();
        for t in [3.0, 10.0, 33.3, 60.0] {
            let h = 1e-5;
            let (a, _) = fl.at(t - h);
            let (b, _) = fl.at(t + h);
            let (x, imu) = fl.at(t);
            let v_fd = (b.pos_enu - a.pos_enu) / (2.0 * h);
            assert!((v_fd - x.vel_enu).amax() < 1e-6);
            let acc_fd = (b.vel_enu - a.vel_enu) / (2.0 * h);
            let acc = rot_zyx(&x.euler) * imu.specific_force_flu
                - Vector3::new(0.0, 0.0, crate::model::G);
            assert!((acc_fd - acc).amax() < 1e-6, "{t}");
        }
        // At rest the accelerometer truth is +g along body z (level here
        // apart from the heading).
        let (_, rest) = fl.at(1.0);
        assert!((rest.specific_force_flu - Vector3::new(0.0, 0.0, crate::model::G)).amax() < 1e-12);
        assert_eq!(rest.omega_flu, Vector3::zeros());
    }
}
