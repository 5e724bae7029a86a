//! Complementary filters on the paper's noisy measurement (not in the
//! paper): the attitude the H∞ law sees (`HINF_MEAS_KC`: Euler angles
//! corrected, Euler rates integrated) and the position the SMDO sees
//! (`SMC_MEAS_KC`: position corrected, velocity integrated).
//!
//! In the paper's measurement model every state carries white noise of
//! the same variance σ² per sample (`SIM_NOISE_VAR`), angles and body rates
//! alike; at 1 kHz σ = 0.032 rad (1.8°) on an angle is large next to what
//! the same σ in rad/s does to the angle once integrated (a random walk of
//! σ·√Δt ≈ 0.001 rad/√s). The attitude law's angle gain (k·a + J·b ≈
//! 3.5 N·m/rad) times the angle noise was the rotors' remaining chatter
//! (docs/results.md, issue 11 note A). A low pass on the angles cuts the
//! noise only by adding lag to the loop; this filter integrates the
//! measured Euler rates and corrects with the measured angles:
//!
//! ```text
//! η̂⁻ = η̂ + Δt·η̇_meas,   η̂ = η̂⁻ + α·wrap(η_meas − η̂⁻),   α = 1 − e^(−k_c Δt)
//! ```
//!
//! i.e. η̂ = k_c/(s + k_c)·η_meas + 1/(s + k_c)·η̇_meas. For a consistent
//! pair (η̇ the derivative of η) that is η itself — no lag at any
//! frequency, so the cascade's phase budget is unchanged; the estimation
//! error decays at −k_c (a real pole, ζ = 1, in `quadsitl analyze`). Noise:
//! the angle noise passes below the cross-over k_c (variance ≈ σ²·k_cΔt/2),
//! the rate noise is integrated (variance ≈ σ²Δt/(2k_c)); the sum is least
//! at k_c = 1 rad/s, σ_η̂ = σ·√Δt ≈ 1 mrad here, against 14 mrad through
//! the 3 ms low pass). A higher k_c trades noise for tolerance of
//! a rate bias b (angle offset b/k_c) — e.g. an EKF's residual gyro bias.
//! The same holds for position and velocity (σ = 3.2 cm on the position,
//! gain K0·c ≈ 19 m/s² per m into the SMDO's law and so straight into the
//! collective thrust). Angles rad (yaw wrapped), positions m, rates rad/s
//! or m/s, k_c rad/s (∞: the measurement itself); one update per control
//! tick.

use nalgebra::Vector3;

use crate::math::wrap_pi;

/// The filter state of one flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Complementary {
    alpha: f64,
    dt: f64,
    /// Euler angles: every error wrapped, yaw kept in (−π, π].
    angles: bool,
    /// The estimate (roll, pitch, yaw rad, or ENU position m).
    pub eta: Vector3<f64>,
}

impl Complementary {
    /// Euler angles, cross-over `k_c` rad/s (> 0) at the control period `dt` s.
    pub fn new(k_c: f64, dt: f64) -> Self {
        Self {
            alpha: 1.0 - (-k_c * dt).exp(),
            dt,
            angles: true,
            eta: Vector3::zeros(),
        }
    }

    /// A vector without wrapping (position from velocity).
    pub fn linear(k_c: f64, dt: f64) -> Self {
        Self {
            angles: false,
            ..Self::new(k_c, dt)
        }
    }

    /// Starts at the measurement.
    pub fn reset(&mut self, euler: &Vector3<f64>) {
        self.eta = *euler;
        if self.angles {
            self.eta.z = wrap_pi(self.eta.z);
        }
    }

    /// One tick: measured angles and Euler rates → the estimate, rad.
    #[inline]
    pub fn update(&mut self, euler: &Vector3<f64>, euler_rate: &Vector3<f64>) -> Vector3<f64> {
        // Two straight-line bodies instead of one loop testing `angles` per
        // axis: this runs twice per control tick (attitude and position).
        if self.angles {
            self.step::<true>(euler, euler_rate)
        } else {
            self.step::<false>(euler, euler_rate)
        }
    }

    /// The update with a non-finite measurement: that axis skips its tick,
    /// so it cannot poison the state for the rest of the flight. Out of
    /// line (rare), so the usual path keeps `pred` and `e` in registers.
    #[cold]
    #[inline(never)]
    fn skip_non_finite(&self, pred: [f64; 3], e: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|k| {
            if e[k].is_finite() {
                pred[k] + self.alpha * e[k]
            } else {
                self.eta[k]
            }
        })
    }

    #[inline(always)]
    fn step<const ANGLES: bool>(
        &mut self,
        meas: &Vector3<f64>,
        rate: &Vector3<f64>,
    ) -> Vector3<f64> {
        let (alpha, dt) = (self.alpha, self.dt);
        let pred = [
            self.eta.x + dt * rate.x,
            self.eta.y + dt * rate.y,
            self.eta.z + dt * rate.z,
        ];
        let err = |k: usize| {
            if ANGLES {
                wrap_pi(meas[k] - pred[k])
            } else {
                meas[k] - pred[k]
            }
        };
        let e = [err(0), err(1), err(2)];
        let eta = if crate::math::all_finite(e) {
            [0, 1, 2].map(|k| pred[k] + alpha * e[k])
        } else {
            self.skip_non_finite(pred, e)
        };
        self.eta = Vector3::new(
            eta[0],
            eta[1],
            if ANGLES { wrap_pi(eta[2]) } else { eta[2] },
        );
        self.eta
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn consistent_signals_pass_without_lag() {
        // Given a 2 Hz attitude sine and its exact derivative, the estimate
        // follows with an error far below what a 1/(s/k_c + 1) low pass
        // would leave (k_c = 1: 85° of phase lag, amplitude 8 %); what is
        // left is the rectangle rule's half-tick shift, Δt/2·|η̇| ≈ 2–3 mrad.
        let dt = 1e-3;
        let mut f = Complementary::new(1.0, dt);
        f.reset(&Vector3::new(0.0, -0.2, 3.1));
        let w = 2.0 * std::f64::consts::PI * 2.0;
        let mut worst: f64 = 0.0;
        for k in 0..5000 {
            let t = k as f64 * dt;
            let eta = Vector3::new(
                0.3 * (w * t).sin(),
                -0.2 * (w * t).cos(),
                3.1 + 0.3 * (w * t).sin(),
            );
            let rate = Vector3::new(
                0.3 * w * (w * t).cos(),
                0.2 * w * (w * t).sin(),
                0.3 * w * (w * t).cos(),
            );
            let est = f.update(&eta, &rate);
            if k > 100 {
                let err = est - eta;
                worst = worst
                    .max(err.x.abs())
                    .max(err.y.abs())
                    .max(wrap_pi(err.z).abs());
            }
        }
        assert!(worst < 0.005, "{worst}");
    }

    #[test]
    fn white_angle_noise_is_cut_and_a_start_error_decays_at_k_c() {
        // Given σ = 0.032 rad white on the angle, none on the rate (at rest),
        // the estimate's standard deviation is about σ·√(k_cΔt/2) (< 5 % of σ
        // at k_c = 3 rad/s), and a 0.1 rad start error decays as e^(−k_c t).
        let dt = 1e-3;
        let mut f = Complementary::new(3.0, dt);
        f.eta = Vector3::new(0.1, 0.0, 0.0);
        for _ in 0..1000 {
            f.update(&Vector3::zeros(), &Vector3::zeros());
        }
        assert!(
            (f.eta.x - 0.1 * (-3.0f64).exp()).abs() < 1e-4,
            "{}",
            f.eta.x
        );
        let mut seed = 12345u64;
        let mut gauss = || {
            // Box-Muller on a small LCG: deterministic, no dependency.
            let mut u = || {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        let sigma = 0.001f64.sqrt();
        let mut sum2 = 0.0;
        let n = 200_000;
        for k in 0..n {
            let m = Vector3::new(sigma * gauss(), 0.0, 0.0);
            let e = f.update(&m, &Vector3::zeros());
            if k > 5000 {
                sum2 += e.x * e.x;
            }
        }
        let sd = (sum2 / (n - 5001) as f64).sqrt();
        let expect = sigma * (3.0 * dt / 2.0).sqrt();
        assert!((sd / expect - 1.0).abs() < 0.1, "{sd} vs {expect}");
        assert!(sd < 0.05 * sigma);
    }

    #[test]
    fn an_infinite_cross_over_is_the_measurement_and_positions_do_not_wrap() {
        let mut f = Complementary::linear(f64::INFINITY, 1e-3);
        let p = Vector3::new(10.0, -7.0, 4.0);
        assert_eq!(f.update(&p, &Vector3::new(1.0, 2.0, 3.0)), p);
    }

    #[test]
    fn yaw_crossing_pi_does_not_jump() {
        let dt = 1e-3;
        let mut f = Complementary::new(1.0, dt);
        f.reset(&Vector3::new(0.0, 0.0, 3.1));
        let mut yaw: f64 = 3.1;
        for _ in 0..200 {
            yaw = wrap_pi(yaw + dt * 1.0);
            let e = f.update(&Vector3::new(0.0, 0.0, yaw), &Vector3::new(0.0, 0.0, 1.0));
            assert!(wrap_pi(e.z - yaw).abs() < 1e-9, "{} vs {yaw}", e.z);
        }
    }
}
