//! Land detector, as PX4's multicopter land detector
//! (`src/modules/land_detector/MulticopterLandDetector.cpp`): three stages
//! judged from what the autopilot knows, never from the simulator's ground
//! truth: the collective thrust set-point the controller asked for (as a
//! fraction of the hover thrust of the nominal model), the estimated
//! velocity and body rates, and whether the reference asks for a climb.
//!
//! - **ground contact**: a descent demanded (the reference sinks, or lies
//!   more than [`PUSH_M`] under the estimate: PX4's "in descend") but no
//!   vertical movement (|v_z| < [`Z_VEL_MAX`]), and thrust below
//!   [`GROUND_THRUST`] of hover;
//! - **maybe landed**: ground contact, and thrust below [`LOW_THRUST`] of
//!   hover, no horizontal movement (< [`XY_VEL_MAX`]) and no rotation
//!   (< [`ROT_MAX`]);
//! - **landed**: maybe landed.
//!
//! Each stage must hold for a third of `LNDMC_TRIG_TIME` (PX4's default 1 s)
//! on top of the one before, so touchdown is declared about one trigger
//! time after the vehicle stopped on the ground. Stepped at the physics
//! rate (1 kHz) with sim time in seconds; world ENU, SI units. Pure.

/// Vertical speed below which the vehicle is not moving vertically, m/s
/// (PX4 `LNDMC_Z_VEL_MAX` 0.5 m/s; half of it here, since the estimate of
/// this simulation is cleaner than a real one and a slow final descent at
/// `MPC_LAND_SPEED` must not count as stopped).
pub const Z_VEL_MAX: f64 = 0.25;
/// Horizontal speed below which the vehicle is not moving, m/s (PX4
/// `LNDMC_XY_VEL_MAX`).
pub const XY_VEL_MAX: f64 = 1.5;
/// Body rate below which the vehicle is not rotating, rad/s (PX4
/// `LNDMC_ROT_MAX` 20 °/s).
pub const ROT_MAX: f64 = 20.0 * std::f64::consts::PI / 180.0;
/// Thrust below which a vehicle that does not move vertically is pushing
/// on the ground, fraction of hover thrust (in the air it would sink).
pub const GROUND_THRUST: f64 = 0.9;
/// Thrust below which the vehicle is resting its weight on the ground,
/// fraction of hover thrust (PX4: `LNDMC_LOW_T_THR` 0.3 of the range
/// between minimum and hover thrust, about 0.5 of hover; the controllers
/// here keep about 0.5 of hover while the reference sinks into the ground).
pub const LOW_THRUST: f64 = 0.7;
/// A reference sinking faster than this demands a descent, m/s.
pub const DESCENT_DEMAND: f64 = 0.1;
/// A reference this far under the estimated position pushes the vehicle
/// down (a position set-point under the ground), m.
pub const PUSH_M: f64 = 0.1;

/// What the detector reads each step (the autopilot's own knowledge).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Sim time, s.
    pub t: f64,
    /// Collective thrust set-point of the last control step over the hover
    /// thrust of the nominal model.
    pub thrust: f64,
    /// Estimated velocity, ENU, m/s.
    pub vel: [f64; 3],
    /// Estimated body rates, rad/s.
    pub rate: [f64; 3],
    /// The reference's vertical speed, m/s (up positive).
    pub ref_vz: f64,
    /// How far the reference lies under the estimated position, m.
    pub ref_below: f64,
}

/// Stage reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Stage {
    InAir,
    GroundContact,
    MaybeLanded,
    Landed,
}

/// The detector's state: since when each stage's conditions hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandDetector {
    /// `LNDMC_TRIG_TIME`, s.
    trigger_s: f64,
    contact_since: Option<f64>,
    maybe_since: Option<f64>,
    landed_since: Option<f64>,
    stage: Stage,
}

impl LandDetector {
    pub fn new(trigger_s: f64) -> Self {
        Self {
            trigger_s,
            contact_since: None,
            maybe_since: None,
            landed_since: None,
            stage: Stage::InAir,
        }
    }

    /// Forgets everything: lift-off, or the motors stopped.
    pub fn reset(&mut self) {
        *self = Self::new(self.trigger_s);
    }

    pub fn set_trigger_time(&mut self, s: f64) {
        self.trigger_s = s;
    }

    pub fn stage(&self) -> Stage {
        self.stage
    }

    pub fn landed(&self) -> bool {
        self.stage == Stage::Landed
    }

    /// One step; returns the stage reached. Inlined: in flight it is a
    /// few compares, and the caller's observation need not be built.
    #[inline]
    pub fn update(&mut self, o: &Observation) -> Stage {
        let third = self.trigger_s / 3.0;
        let held = |since: &mut Option<f64>, cond: bool| -> bool {
            if !cond {
                *since = None;
                return false;
            }
            let s = *since.get_or_insert(o.t);
            o.t - s >= third
        };
        let [vx, vy, vz] = o.vel;
        let descend = o.ref_vz < -DESCENT_DEMAND || o.ref_below > PUSH_M;
        let contact_now = descend && vz.abs() < Z_VEL_MAX && o.thrust < GROUND_THRUST;
        if !contact_now {
            // Every later stage needs contact: all timers restart (nearly
            // every step in flight, so the rest is skipped).
            self.contact_since = None;
            self.maybe_since = None;
            self.landed_since = None;
            self.stage = Stage::InAir;
            return self.stage;
        }
        let contact = held(&mut self.contact_since, contact_now);
        let rate = o.rate.iter().map(|w| w * w).sum::<f64>().sqrt();
        let maybe_now =
            contact && o.thrust < LOW_THRUST && vx.hypot(vy) < XY_VEL_MAX && rate < ROT_MAX;
        let maybe = held(&mut self.maybe_since, maybe_now);
        let landed = held(&mut self.landed_since, maybe);
        self.stage = if landed {
            Stage::Landed
        } else if maybe {
            Stage::MaybeLanded
        } else if contact {
            Stage::GroundContact
        } else {
            Stage::InAir
        };
        self.stage
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(t: f64, thrust: f64, vz: f64) -> Observation {
        Observation {
            t,
            thrust,
            vel: [0.0, 0.0, vz],
            rate: [0.0; 3],
            ref_vz: -0.5,
            ref_below: 0.3,
        }
    }

    #[test]
    fn stages_follow_each_other_a_third_of_the_trigger_time_apart() {
        let mut d = LandDetector::new(0.9);
        let mut t = 0.0;
        let mut first = std::collections::BTreeMap::new();
        while t < 2.0 {
            let s = d.update(&obs(t, 0.1, 0.0));
            first.entry(s).or_insert(t);
            t += 0.001;
        }
        assert!(
            (first[&Stage::GroundContact] - 0.3).abs() < 0.002,
            "{first:?}"
        );
        assert!(
            (first[&Stage::MaybeLanded] - 0.6).abs() < 0.003,
            "{first:?}"
        );
        assert!((first[&Stage::Landed] - 0.9).abs() < 0.004, "{first:?}");
    }

    #[test]
    fn hovering_descending_or_climbing_is_not_landed() {
        // Hovering, descending, climbing, and the top of a vertical
        // sinusoid (low thrust, no vertical speed, the reference with it).
        for (thrust, vz, ref_vz, below) in [
            (1.0, 0.0, 0.0, 0.3),
            (0.5, -0.7, -0.7, 0.3),
            (0.3, 0.0, 1.0, -1.0),
            (0.3, 0.0, 0.0, 0.0),
        ] {
            let mut d = LandDetector::new(1.0);
            for k in 0..3000 {
                let mut o = obs(k as f64 * 0.001, thrust, vz);
                o.ref_vz = ref_vz;
                o.ref_below = below;
                d.update(&o);
            }
            assert_eq!(d.stage(), Stage::InAir, "{thrust} {vz} {ref_vz} {below}");
        }
        // Ground contact with some thrust left is not yet maybe landed.
        let mut d = LandDetector::new(1.0);
        for k in 0..3000 {
            d.update(&obs(k as f64 * 0.001, 0.8, 0.0));
        }
        assert_eq!(d.stage(), Stage::GroundContact);
    }

    #[test]
    fn a_bounce_restarts_the_timers() {
        let mut d = LandDetector::new(1.0);
        for k in 0..800 {
            d.update(&obs(k as f64 * 0.001, 0.1, 0.0));
        }
        d.update(&obs(0.8, 0.1, 0.6));
        assert_eq!(d.stage(), Stage::InAir);
        for k in 801..1700 {
            d.update(&obs(k as f64 * 0.001, 0.1, 0.0));
        }
        assert!(!d.landed(), "0.9 s after the bounce");
        for k in 1700..1900 {
            d.update(&obs(k as f64 * 0.001, 0.1, 0.0));
        }
        assert!(d.landed());
    }
}
