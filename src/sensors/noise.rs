//! Shared building blocks of the sensor models: per-sensor seeded
//! generators, the sample clock of a sensor on the simulation time line
//! (µs), and the two coloured-noise processes the models use (a random walk
//! and a first-order Gauss–Markov process), both exact discretisations of
//! their continuous-time definitions for any step.

use nalgebra::Vector3;
use rand::rngs::SmallRng;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// Stream ids: one generator per sensor, so adding a sensor (or changing
/// how many numbers one draws) does not shift the noise of the others.
pub const STREAM_IMU: u64 = 1;
pub const STREAM_GPS: u64 = 2;
pub const STREAM_BARO: u64 = 3;
pub const STREAM_MAG: u64 = 4;

/// Generator of stream `stream` for master seed `seed`. The stream id is
/// spread by a 64-bit odd constant (golden ratio) before seeding, and
/// `seed_from_u64` runs its own mixing, so neighbouring seeds and streams
/// give unrelated sequences.
pub fn sensor_rng(seed: u64, stream: u64) -> SmallRng {
    SmallRng::seed_from_u64(seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// One standard-normal vector.
#[inline]
pub fn gauss3(rng: &mut SmallRng) -> Vector3<f64> {
    let mut n = || -> f64 { StandardNormal.sample(rng) };
    Vector3::new(n(), n(), n())
}

/// When a sensor samples: every `period_us` from its first call on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleClock {
    period_us: u64,
    next_us: Option<u64>,
}

impl SampleClock {
    /// A clock at `rate_hz` (rounded to whole microseconds).
    pub fn new(rate_hz: f64) -> Self {
        Self {
            period_us: ((1e6 / rate_hz).round() as u64).max(1),
            next_us: None,
        }
    }

    /// Sample period, s.
    pub fn period_s(&self) -> f64 {
        self.period_us as f64 * 1e-6
    }

    /// True when a sample falls due at `t_us` (the first call always
    /// samples). A caller stepping slower than the rate gets one sample per
    /// call, never a burst.
    pub fn due(&mut self, t_us: u64) -> bool {
        match self.next_us {
            Some(n) if t_us < n => false,
            _ => {
                let base = self.next_us.unwrap_or(t_us);
                // Catch up without bursts when the caller skipped periods.
                let skipped = t_us.saturating_sub(base) / self.period_us;
                self.next_us = Some(base + (skipped + 1) * self.period_us);
                true
            }
        }
    }
}

/// Random walk b(t) with ḃ = σ w(t), w unit white noise: over a step dt
/// the increment is N(0, σ² dt) per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomWalk3 {
    pub value: Vector3<f64>,
    /// σ, unit/√s.
    pub sigma: f64,
}

impl RandomWalk3 {
    pub fn step(&mut self, rng: &mut SmallRng, dt: f64) {
        if self.sigma > 0.0 {
            self.value += gauss3(rng) * (self.sigma * dt.sqrt());
        }
    }
}

/// First-order Gauss–Markov process ė = −e/τ + w with stationary standard
/// deviation σ per axis; the exact discretisation over dt is
/// e ← a e + σ √(1−a²) n, a = exp(−dt/τ), so the variance stays σ².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaussMarkov3 {
    pub value: Vector3<f64>,
    /// Stationary standard deviation per axis (x, y, z).
    pub sigma: Vector3<f64>,
    /// Correlation time τ, s.
    pub tau_s: f64,
}

impl GaussMarkov3 {
    /// Starts in the stationary distribution, so statistics hold from t = 0.
    pub fn new(rng: &mut SmallRng, sigma: Vector3<f64>, tau_s: f64) -> Self {
        Self {
            value: gauss3(rng).component_mul(&sigma),
            sigma,
            tau_s,
        }
    }

    pub fn step(&mut self, rng: &mut SmallRng, dt: f64) {
        let a = (-dt / self.tau_s).exp();
        let s = (1.0 - a * a).sqrt();
        self.value = self.value * a + gauss3(rng).component_mul(&self.sigma) * s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_samples_at_its_rate_without_bursts() {
        let mut c = SampleClock::new(250.0);
        let n = (0..10_000u64).filter(|k| c.due(k * 1000 + 7)).count();
        // 10 s of 1 kHz calls at 250 Hz.
        assert_eq!(n, 2500);
        let mut slow = SampleClock::new(1000.0);
        let m = (0..100u64).filter(|k| slow.due(k * 5000)).count();
        assert_eq!(m, 100);
    }

    #[test]
    fn streams_are_independent() {
        let mut a = sensor_rng(7, STREAM_IMU);
        let mut b = sensor_rng(7, STREAM_GPS);
        let n = 20_000;
        let corr: f64 = (0..n)
            .map(|_| gauss3(&mut a).x * gauss3(&mut b).x)
            .sum::<f64>()
            / n as f64;
        assert!(corr.abs() < 0.03, "{corr}");
    }

    #[test]
    fn gauss_markov_keeps_its_variance_and_correlation() {
        let mut rng = sensor_rng(3, 99);
        let tau = 2.0;
        let dt = 0.1;
        let mut gm = GaussMarkov3::new(&mut rng, Vector3::repeat(1.5), tau);
        let n = 200_000;
        let (mut s2, mut lag) = (0.0, 0.0);
        for _ in 0..n {
            let prev = gm.value.x;
            gm.step(&mut rng, dt);
            s2 += gm.value.x * gm.value.x;
            lag += gm.value.x * prev;
        }
        let var = s2 / n as f64;
        let rho = lag / s2;
        assert!((var / 2.25 - 1.0).abs() < 0.05, "{var}");
        assert!((rho - (-dt / tau).exp()).abs() < 0.01, "{rho}");
    }
}
