//! External disturbances on the plant: the paper's collision shock (a
//! rectangular force/torque pulse, `SIM_SHOVE_*`), steady wind and seeded
//! gusts acting through the drag model (`SIM_WIND_*`). Evaluated once per
//! physics step (zero-order hold), so a 10 ms pulse at 1 kHz is exactly ten
//! steps long.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

use crate::frames::ned_to_enu;
use crate::params::Params;

/// Disturbance state and configuration.
#[derive(Debug, Clone)]
pub struct Disturbance {
    /// Shock force, world ENU, N.
    pub shove_force: Vector3<f64>,
    /// Shock torque, body FLU, N·m.
    pub shove_torque: Vector3<f64>,
    /// Shock start, sim s (negative: none).
    pub shove_t: f64,
    /// Shock duration, s.
    pub shove_dur: f64,
    /// Steady wind, world ENU, m/s.
    pub wind_steady: Vector3<f64>,
    /// Gust standard deviation per axis, m/s.
    pub gust_sigma: f64,
    /// Current wind incl. gust, world ENU, m/s.
    pub wind: Vector3<f64>,
    gust: Vector3<f64>,
    /// `SIM_SEED` the gust generator was seeded with.
    seed: u64,
    rng: rand::rngs::SmallRng,
    /// Force applied in the last step, world ENU, N (for logs).
    pub last_force: Vector3<f64>,
    /// Torque applied in the last step, body FLU, N·m (for logs).
    pub last_torque: Vector3<f64>,
}

/// Correlation time of the gust process, s.
const GUST_TAU: f64 = 1.0;

/// The gust generator for `SIM_SEED`, a stream apart from the sensor noise.
fn gust_rng(seed: u64) -> rand::rngs::SmallRng {
    rand::rngs::SmallRng::seed_from_u64(seed ^ 0x9057)
}

impl Disturbance {
    pub fn new(p: &Params) -> Self {
        let seed = p.get("SIM_SEED") as u64;
        let mut d = Self {
            shove_force: Vector3::zeros(),
            shove_torque: Vector3::zeros(),
            shove_t: -1.0,
            shove_dur: 0.0,
            wind_steady: Vector3::zeros(),
            gust_sigma: 0.0,
            wind: Vector3::zeros(),
            gust: Vector3::zeros(),
            seed,
            rng: gust_rng(seed),
            last_force: Vector3::zeros(),
            last_torque: Vector3::zeros(),
        };
        d.apply_params(p);
        d
    }

    /// A live change. A new `SIM_SEED` restarts the gust stream; an
    /// unchanged one keeps it going.
    pub fn apply_params(&mut self, p: &Params) {
        let seed = p.get("SIM_SEED") as u64;
        if seed != self.seed {
            self.seed = seed;
            self.rng = gust_rng(seed);
        }
        self.shove_force = Vector3::new(
            p.get("SIM_SHOVE_FX"),
            p.get("SIM_SHOVE_FY"),
            p.get("SIM_SHOVE_FZ"),
        );
        self.shove_torque = Vector3::new(
            p.get("SIM_SHOVE_MX"),
            p.get("SIM_SHOVE_MY"),
            p.get("SIM_SHOVE_MZ"),
        );
        self.shove_t = p.get("SIM_SHOVE_T");
        self.shove_dur = p.get("SIM_SHOVE_DUR");
        // The wind parameters are NED, as PX4's.
        self.wind_steady = ned_to_enu(&Vector3::new(
            p.get("SIM_WIND_N"),
            p.get("SIM_WIND_E"),
            p.get("SIM_WIND_D"),
        ));
        self.gust_sigma = p.get("SIM_WIND_GUST");
        self.wind = self.wind_steady + self.gust;
    }

    /// True while the shock pulse acts at sim time `t`.
    pub fn shove_active(&self, t: f64) -> bool {
        // Half a microsecond of slack: t comes from an integer step counter.
        self.shove_t >= 0.0 && t >= self.shove_t - 5e-7 && t < self.shove_t + self.shove_dur - 5e-7
    }

    /// Force (world) and torque (body) for the step starting at `t`;
    /// advances the gust process by `dt`.
    #[inline]
    pub fn at(&mut self, t: f64, dt: f64) -> (Vector3<f64>, Vector3<f64>) {
        if self.gust_sigma > 0.0 {
            // Exact discretisation of a first-order Gauss–Markov process.
            let a = (-dt / GUST_TAU).exp();
            let k = self.gust_sigma * (1.0 - a * a).sqrt();
            for i in 0..3 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                self.gust[i] = a * self.gust[i] + k * n;
            }
        }
        self.wind = self.wind_steady + self.gust;
        let (f, m) = if self.shove_active(t) {
            (self.shove_force, self.shove_torque)
        } else {
            (Vector3::zeros(), Vector3::zeros())
        };
        self.last_force = f;
        self.last_torque = m;
        (f, m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shove_is_exactly_dur_long() {
        let mut p = Params::default();
        p.set("SIM_SHOVE_T", 20.0).unwrap();
        p.set("SIM_SHOVE_DUR", 0.01).unwrap();
        p.set("SIM_SHOVE_FZ", -8.0).unwrap();
        let mut d = Disturbance::new(&p);
        let steps = (0..30_000)
            .filter(|k| d.at(*k as f64 * 0.001, 0.001).0.z != 0.0)
            .count();
        assert_eq!(steps, 10);
    }
}
