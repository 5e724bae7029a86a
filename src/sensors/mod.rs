//! Measurement model: the controller never sees the truth. Each of the 12
//! states gets white Gaussian noise of variance `SIM_NOISE_VAR` per sample
//! (CONTROL.md §6.3 reading (a)), from a generator seeded by `SIM_SEED`
//! (xoshiro256++, rand's `SmallRng`: fast, and bit-stable on one platform;
//! N(0, 1) by the ziggurat of [`crate::math::normal`]), so
//! the same seed gives the same flight bit for bit.

pub mod baro;
pub mod fault;
pub mod gps;
pub mod imu;
pub mod mag;
pub mod noise;
pub mod suite;
pub mod synthetic;

use rand::SeedableRng;

use crate::math::wrap_pi;
use crate::msg::QuadState;
use crate::params::Params;

/// Seeded noisy measurement of the plant state.
#[derive(Debug, Clone)]
pub struct Sensors {
    sigma: f64,
    /// `SIM_SEED` the generator was seeded with.
    seed: u64,
    rng: rand::rngs::SmallRng,
}

impl Sensors {
    pub fn new(p: &Params) -> Self {
        let seed = p.get("SIM_SEED") as u64;
        Self {
            sigma: p.get("SIM_NOISE_VAR").sqrt(),
            seed,
            rng: rand::rngs::SmallRng::seed_from_u64(seed),
        }
    }

    /// A live change: the new variance at once; a new `SIM_SEED` restarts
    /// the noise stream (an unchanged one keeps it going, so setting the
    /// variance does not replay the noise).
    pub fn apply_params(&mut self, p: &Params) {
        self.sigma = p.get("SIM_NOISE_VAR").sqrt();
        let seed = p.get("SIM_SEED") as u64;
        if seed != self.seed {
            *self = Self::new(p);
        }
    }

    /// Truth plus noise (exactly the truth when the variance is zero).
    pub fn measure(&mut self, truth: &QuadState) -> QuadState {
        if self.sigma == 0.0 {
            return *truth;
        }
        let mut m = *truth;
        let s = self.sigma;
        // The ziggurat of `math::normal`, twelve draws in one batch: exact
        // N(0, 1) at about half of rand_distr's cost in this 1 kHz loop.
        let mut z = [0.0; 12];
        crate::math::normal::fill(&mut self.rng, &mut z);
        for i in 0..3 {
            m.pos_enu[i] += s * z[i];
            m.vel_enu[i] += s * z[3 + i];
            m.euler[i] += s * z[6 + i];
            m.omega_flu[i] += s * z[9 + i];
        }
        m.euler.z = wrap_pi(m.euler.z);
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_has_the_configured_variance() {
        let mut p = Params::default();
        p.set("SIM_NOISE_VAR", 0.001).unwrap();
        let mut s = Sensors::new(&p);
        let truth = QuadState::default();
        let n = 20_000;
        let var: f64 = (0..n)
            .map(|_| s.measure(&truth).pos_enu.x.powi(2))
            .sum::<f64>()
            / n as f64;
        assert!((var - 0.001).abs() < 0.0001, "{var}");
    }
}
