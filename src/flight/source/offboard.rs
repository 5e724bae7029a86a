//! Offboard setpoints as a setpoint source: the latest SET_POSITION_TARGET
//! sample (any of position, velocity, acceleration feed-forward, yaw, yaw
//! rate; ENU) turned into a continuous reference.
//!
//! Samples arrive at 20 Hz. Handing them to the controller as they come
//! would hit the SMDO with a step every 50 ms, so the reference is the state
//! of a third-order tracking filter: the sample is extrapolated to the
//! current time with its own velocity and acceleration (p + v τ + ½ a τ²),
//! and the reference's jerk chases it,
//! j = k₁ e_p + k₂ e_v + k₃ e_a with a triple pole at [`OMEGA`]. Position,
//! velocity and acceleration are integrated states, so they are continuous
//! whatever the samples do; a consistent stream (the paper's sinusoid with
//! its derivatives) is tracked without lag, since the extrapolated target
//! then has no jerk of its own between samples. Errors are saturated
//! ([`E_POS_MAX`], [`E_VEL_MAX`]) and the jerk clamped ([`JERK_MAX`]), so a
//! far setpoint is approached at a bounded speed instead of with a jump.
//! Components a sample leaves out are not chased: without a position the
//! filter tracks the velocity; without a velocity it brings the velocity to
//! zero at the position.
//!
//! An attitude sample (SET_ATTITUDE_TARGET, [`AttSetpoint`]) bypasses the
//! filter: the reference carries the attitude and thrust for the
//! controller's attitude law ([`Reference::attitude`]) and the measured
//! position and velocity (nothing to track). Body rates alone (PX4's rate
//! setpoint, attitude ignored) are integrated from the attitude the vehicle
//! had when the rate stream began into the attitude target: the attitude laws
//! here act on angles, with no rate loop of their own. Pure: sim time in,
//! reference out.

use nalgebra::Vector3;

use super::SourceTarget;
use crate::math::{euler_rates, wrap_pi};
use crate::msg::{AttitudeTarget, QuadState, Reference};

/// Pole of the tracking filter, rad/s (settles in about 0.6 s).
pub const OMEGA: f64 = 8.0;
/// Largest position error chased at once, m (sets the approach speed to
/// about ω·E_POS_MAX/3).
pub const E_POS_MAX: f64 = 0.5;
/// Largest velocity error chased at once, m/s.
pub const E_VEL_MAX: f64 = 2.0;
/// Jerk limit of the reference, m/s³.
pub const JERK_MAX: f64 = 40.0;
/// Pole of the yaw filter, rad/s.
const YAW_OMEGA: f64 = 4.0;
/// Yaw rate limit of the reference, rad/s.
const YAW_RATE_MAX: f64 = 1.5;
/// A poll gap longer than this many steps: the commander flew something
/// else meanwhile, restart from the vehicle's state.
const GAP_STEPS: f64 = 1.5;

/// One offboard sample (ENU, SI, ENU yaw); `None` = ignored by type_mask.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    pub pos: Option<Vector3<f64>>,
    pub vel: Option<Vector3<f64>>,
    pub acc: Option<Vector3<f64>>,
    pub yaw: Option<f64>,
    pub yaw_rate: Option<f64>,
    /// Attitude or body rates with thrust (SET_ATTITUDE_TARGET); when set,
    /// the rest is unused.
    pub att: Option<AttSetpoint>,
}

/// An attitude sample (ENU/FLU, SI): the attitude, or body rates when the
/// attitude is ignored, and the normalised thrust (0..1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttSetpoint {
    /// ZYX Euler angles of body FLU in ENU, rad.
    pub euler: Option<Vector3<f64>>,
    /// Body rates FLU, rad/s (used when `euler` is `None`).
    pub rates: Vector3<f64>,
    pub thrust: f64,
}

impl Setpoint {
    /// True when the sample asks for anything at all.
    pub fn is_empty(&self) -> bool {
        self.pos.is_none()
            && self.vel.is_none()
            && self.acc.is_none()
            && self.yaw.is_none()
            && self.yaw_rate.is_none()
            && self.att.is_none()
    }
}

fn sat(v: Vector3<f64>, max: f64) -> Vector3<f64> {
    let n = v.norm();
    if n > max {
        v * (max / n)
    } else {
        v
    }
}

/// The offboard stream plugged into Offboard mode.
pub struct OffboardSource {
    sp: Setpoint,
    /// Sim time of the sample (for the extrapolation).
    sp_t: Option<f64>,
    /// Filter state = the reference.
    r: Reference,
    /// The last attitude poll's reference: `r` with the attitude target
    /// (lent to the commander).
    att_out: Reference,
    started: bool,
    /// Start from the measured state rather than `from` (the daemon).
    seed_from_state: bool,
    last_t: Option<f64>,
    /// The attitude a rate stream has integrated so far (ENU Euler, rad).
    rate_att: Option<Vector3<f64>>,
    /// Samples received (the commander's offboard-loss failsafe watches it
    /// change, on sim time).
    samples: u64,
}

impl OffboardSource {
    /// A source whose reference starts at `from`.
    pub fn new(from: Reference) -> Self {
        Self {
            sp: Setpoint::default(),
            sp_t: None,
            r: from,
            att_out: from,
            started: false,
            seed_from_state: false,
            last_t: None,
            rate_att: None,
            samples: 0,
        }
    }

    /// A source that starts from the vehicle's state when first polled
    /// (plugged in while another mode flies).
    pub fn from_state() -> Self {
        let mut s = Self::new(Reference::hold(Vector3::zeros(), 0.0));
        s.seed_from_state = true;
        s
    }

    /// A new sample; its time is taken at the next poll.
    pub fn set(&mut self, sp: Setpoint) {
        self.sp = sp;
        self.sp_t = None;
        self.samples += 1;
    }

    /// Samples received so far.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    pub fn setpoint(&self) -> Setpoint {
        self.sp
    }
}

impl OffboardSource {
    /// The reference at sim time `t` after a step of `dt` (s), given the
    /// state estimate.
    pub fn target(&mut self, t: f64, dt: f64, state: &QuadState) -> SourceTarget<'_> {
        let gap = self.last_t.is_some_and(|l| t - l > GAP_STEPS * dt);
        if (!self.started && self.seed_from_state) || gap {
            // Taking over from another mode: start where the vehicle is
            // (the source may have been plugged in long before).
            self.r = Reference::at_state(state);
        }
        self.started = true;
        self.last_t = Some(t);
        if let Some(a) = self.sp.att {
            return self.attitude(&a, dt, state, gap);
        }
        self.rate_att = None;
        let t0 = *self.sp_t.get_or_insert(t);
        let tau = (t - t0).max(0.0);
        let sp = self.sp;
        let acc_t = sp.acc.unwrap_or_else(Vector3::zeros);
        let vel_t = sp.vel.map(|v| v + acc_t * tau);
        let pos_t = sp
            .pos
            .map(|p| p + sp.vel.unwrap_or_else(Vector3::zeros) * tau + 0.5 * acc_t * tau * tau);
        let w = OMEGA;
        let r = &mut self.r;
        let e_a = acc_t - r.acc_enu;
        let jerk = match (pos_t, vel_t) {
            (Some(p), v) => {
                let e_p = sat(p - r.pos_enu, E_POS_MAX);
                let e_v = sat(v.unwrap_or_else(Vector3::zeros) - r.vel_enu, E_VEL_MAX);
                e_p * w * w * w + e_v * 3.0 * w * w + e_a * 3.0 * w
            }
            // Velocity only: a double pole on the velocity error.
            (None, Some(v)) => sat(v - r.vel_enu, E_VEL_MAX) * w * w + e_a * 2.0 * w,
            // Acceleration only (or nothing): chase the acceleration.
            (None, None) => e_a * w,
        };
        let jerk = sat(jerk, JERK_MAX);
        r.pos_enu += r.vel_enu * dt + 0.5 * r.acc_enu * dt * dt;
        r.vel_enu += r.acc_enu * dt;
        r.acc_enu += jerk * dt;
        // Yaw: second-order filter on the (wrapped) heading error, or the
        // rate alone.
        let yaw_acc = match (sp.yaw, sp.yaw_rate) {
            (Some(y), rate) => {
                let e = wrap_pi(y - r.yaw);
                YAW_OMEGA * YAW_OMEGA * e + 2.0 * YAW_OMEGA * (rate.unwrap_or(0.0) - r.yaw_rate)
            }
            (None, Some(rate)) => 2.0 * YAW_OMEGA * (rate - r.yaw_rate),
            (None, None) => -2.0 * YAW_OMEGA * r.yaw_rate,
        };
        r.yaw = wrap_pi(r.yaw + r.yaw_rate * dt);
        r.yaw_rate = (r.yaw_rate + yaw_acc * dt).clamp(-YAW_RATE_MAX, YAW_RATE_MAX);
        SourceTarget::Reference(r)
    }

    /// An attitude or rate sample: the reference holds the measured
    /// position and velocity (so a later position sample starts from the
    /// vehicle) and carries the attitude target.
    fn attitude(
        &mut self,
        a: &AttSetpoint,
        dt: f64,
        state: &QuadState,
        gap: bool,
    ) -> SourceTarget<'_> {
        let (euler, yaw_rate) = match a.euler {
            Some(e) => {
                self.rate_att = None;
                (e, 0.0)
            }
            None => {
                let att = match self.rate_att {
                    Some(e) if !gap => e,
                    _ => state.euler,
                };
                let d = euler_rates(&att, &a.rates);
                let mut next = att + d * dt;
                next.z = wrap_pi(next.z);
                self.rate_att = Some(next);
                (next, d.z)
            }
        };
        self.r = Reference {
            yaw: euler.z,
            yaw_rate,
            ..Reference::at_state(state)
        };
        self.att_out = Reference {
            attitude: Some(AttitudeTarget {
                euler,
                thrust: a.thrust,
            }),
            ..self.r
        };
        SourceTarget::Reference(&self.att_out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    fn run(src: &mut OffboardSource, t: &mut f64, secs: f64, mut f: impl FnMut(f64) -> Setpoint) {
        let s = QuadState::default();
        let mut prev: Option<Reference> = None;
        let mut next_sample = *t;
        for _ in 0..(secs / DT) as usize {
            if *t >= next_sample {
                src.set(f(*t));
                next_sample += 0.05;
            }
            let SourceTarget::Reference(r) = src.target(*t, DT, &s) else {
                panic!("not a reference");
            };
            if let Some(p) = prev {
                // Continuity: nothing jumps at the 20 Hz sample instants.
                assert!((r.pos_enu - p.pos_enu).norm() < 0.01, "{r:?} {p:?}");
                assert!((r.vel_enu - p.vel_enu).norm() < 0.01);
                assert!((r.acc_enu - p.acc_enu).norm() < JERK_MAX * DT * 1.01);
            }
            prev = Some(*r);
            *t += DT;
        }
    }

    #[test]
    fn a_20_hz_sinusoid_with_derivatives_is_tracked_smoothly() {
        let mut src = OffboardSource::new(Reference::hold(Vector3::new(0.0, 0.0, 5.0), 0.0));
        let mut t = 0.0;
        let (a, w) = (1.0, 0.5);
        let sine = |t: f64| Setpoint {
            pos: Some(Vector3::new(a * (w * t).sin(), 0.0, 5.0)),
            vel: Some(Vector3::new(a * w * (w * t).cos(), 0.0, 0.0)),
            acc: Some(Vector3::new(-a * w * w * (w * t).sin(), 0.0, 0.0)),
            yaw: Some(0.0),
            yaw_rate: None,
            att: None,
        };
        run(&mut src, &mut t, 20.0, sine);
        let r = src.r;
        let want = sine(t).pos.unwrap();
        assert!(
            (r.pos_enu - want).norm() < 2e-3,
            "{} vs {}",
            r.pos_enu,
            want
        );
    }

    #[test]
    fn a_far_position_is_approached_at_bounded_speed() {
        let mut src = OffboardSource::new(Reference::hold(Vector3::new(0.0, 0.0, 5.0), 0.0));
        let mut t = 0.0;
        let goal = Vector3::new(5.0, 0.0, 5.0);
        let mut vmax: f64 = 0.0;
        for _ in 0..200 {
            run(&mut src, &mut t, 0.1, |_| Setpoint {
                pos: Some(goal),
                ..Default::default()
            });
            vmax = vmax.max(src.r.vel_enu.norm());
        }
        assert!((src.r.pos_enu - goal).norm() < 0.01, "{}", src.r.pos_enu);
        assert!(vmax < 2.0, "{vmax}");
    }

    #[test]
    fn velocity_only_follows_the_velocity() {
        let mut src = OffboardSource::new(Reference::hold(Vector3::zeros(), 0.0));
        let mut t = 0.0;
        run(&mut src, &mut t, 3.0, |_| Setpoint {
            vel: Some(Vector3::new(0.0, 1.0, 0.0)),
            ..Default::default()
        });
        assert!((src.r.vel_enu - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-3);
    }
}
