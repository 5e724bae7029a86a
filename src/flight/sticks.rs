//! Manual control: the pilot's sticks (MANUAL_CONTROL from QGC's virtual
//! joystick, a joystick through QGC, MAVSDK's `manual_control` plugin), how
//! PX4 shapes them (deadzone `MPC_HOLD_DZ`, expo `MPC_*_EXPO`), the
//! reference Position and Altitude mode fly from them ([`Manual`]), and
//! PX4's RC-loss failsafe (`COM_RC_LOSS_T`, `NAV_RCL_ACT`).
//!
//! Stick axes as MANUAL_CONTROL normalised: `pitch` (x, forward +), `roll`
//! (y, right +), `yaw` (r, clockwise from above +), each −1..1, and
//! `throttle` (z) 0..1 with 0.5 centred (climb rate zero). Sim time in
//! seconds, world ENU, SI units; stepped at the physics rate (1 kHz).
//!
//! Position mode (PX4 POSCTL): the sticks command a horizontal velocity in
//! the heading frame (`MPC_VEL_MANUAL`, capped at `MPC_XY_VEL_MAX`), a
//! climb rate (`MPC_Z_VEL_MAX_UP` / `MPC_Z_VEL_MAX_DN`) and a yaw rate
//! (`MPC_MAN_Y_MAX`). The reference velocity chases the stick velocity with
//! the acceleration (`MPC_ACC_HOR`, `MPC_ACC_VERT`) and jerk limits, and the
//! reference position integrates it: centred sticks brake to a stop and
//! hold that point. Altitude mode (PX4 ALTCTL): the same vertical and yaw
//! channels; roll and pitch sticks tilt the vehicle up to
//! `MPC_MAN_TILT_MAX` (a horizontal acceleration g·tan(tilt) with the
//! measured position and velocity as reference), so nothing holds the
//! horizontal position.

use nalgebra::Vector3;

use super::commander::{Commander, Inputs, Severity};
use super::failsafe::{Action, Request, Trigger};
use super::modes::ModeClass;
use crate::math::wrap_pi;
use crate::model::G;
use crate::msg::{QuadState, Reference};
use crate::params::Params;

/// One MANUAL_CONTROL sample, normalised (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sticks {
    pub pitch: f64,
    pub roll: f64,
    pub throttle: f64,
    pub yaw: f64,
}

impl Sticks {
    /// All sticks centred.
    pub const CENTRED: Sticks = Sticks {
        pitch: 0.0,
        roll: 0.0,
        throttle: 0.5,
        yaw: 0.0,
    };

    /// From MANUAL_CONTROL's raw axes (x, y, r: −1000..1000; z: 0..1000
    /// thrust); out-of-range values are clamped. `None` for the "axis
    /// invalid" marker (i16::MAX) on any of the four.
    pub fn from_mavlink(x: i16, y: i16, z: i16, r: i16) -> Option<Sticks> {
        if [x, y, z, r].contains(&i16::MAX) {
            return None;
        }
        let n = |v: i16| (v as f64 / 1000.0).clamp(-1.0, 1.0);
        Some(Sticks {
            pitch: n(x),
            roll: n(y),
            throttle: n(z).clamp(0.0, 1.0),
            yaw: n(r),
        })
    }

    /// Throttle as a signed climb stick, −1..1.
    fn climb(&self) -> f64 {
        (2.0 * self.throttle - 1.0).clamp(-1.0, 1.0)
    }
}

/// PX4's stick deadzone: zero within `dz`, rescaled to reach ±1 at the end.
pub fn deadzone(x: f64, dz: f64) -> f64 {
    let x = x.clamp(-1.0, 1.0);
    if x.abs() <= dz {
        0.0
    } else {
        x.signum() * (x.abs() - dz) / (1.0 - dz)
    }
}

/// PX4's expo curve (1 − e) x + e x³: fine control near the centre, full
/// scale at the end.
pub fn expo(x: f64, e: f64) -> f64 {
    let x = x.clamp(-1.0, 1.0);
    (1.0 - e) * x + e * x * x * x
}

/// Manual-control parameters (read on every parameter change).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StickConfig {
    /// Horizontal speed at full stick, m/s.
    pub vel: f64,
    pub v_up: f64,
    pub v_dn: f64,
    /// Yaw rate at full stick, rad/s.
    pub yaw_rate: f64,
    pub deadzone: f64,
    pub xy_expo: f64,
    pub z_expo: f64,
    pub yaw_expo: f64,
    /// Tilt at full stick in Altitude mode, rad.
    pub tilt: f64,
    pub acc_xy: f64,
    pub acc_z: f64,
    pub jerk: f64,
    /// Silence after which the sticks count as lost, s.
    pub loss_t: f64,
    /// `NAV_RCL_ACT`: 0 none, 1 hold, 2 return, 3 land.
    pub loss_act: u8,
}

impl StickConfig {
    pub fn from_params(p: &Params) -> Self {
        Self {
            vel: p.get("MPC_VEL_MANUAL").min(p.get("MPC_XY_VEL_MAX")),
            v_up: p.get("MPC_Z_VEL_MAX_UP"),
            v_dn: p.get("MPC_Z_VEL_MAX_DN"),
            yaw_rate: p.get("MPC_MAN_Y_MAX").to_radians(),
            deadzone: p.get("MPC_HOLD_DZ"),
            xy_expo: p.get("MPC_XY_MAN_EXPO"),
            z_expo: p.get("MPC_Z_MAN_EXPO"),
            yaw_expo: p.get("MPC_YAW_EXPO"),
            tilt: p.get("MPC_MAN_TILT_MAX").to_radians(),
            acc_xy: p.get("MPC_ACC_HOR"),
            acc_z: p.get("MPC_ACC_VERT"),
            jerk: JERK,
            loss_t: p.get("COM_RC_LOSS_T"),
            loss_act: p.get("NAV_RCL_ACT") as u8,
        }
    }

    fn shape(&self, x: f64, e: f64) -> f64 {
        expo(deadzone(x, self.deadzone), e)
    }
}

/// Jerk limit of the stick reference, m/s³ (PX4's MPC_JERK_MAX default).
const JERK: f64 = 8.0;
/// Gain from velocity error to demanded acceleration, 1/s: with the jerk
/// limit a full-stick step settles in about a second without overshoot
/// worth the name.
const K_VEL: f64 = 3.0;
/// Below these the braking reference counts as stopped (m/s, m/s²).
const SNAP_V: f64 = 0.01;
const SNAP_A: f64 = 0.05;
/// Time constant of the yaw-rate smoothing, s.
const YAW_TAU: f64 = 0.1;
/// Largest tilt the Altitude mode stick may ask for, rad (tan stays finite).
const TILT_CAP: f64 = 1.2;

/// The sticks as last heard, and the reference the manual modes fly.
#[derive(Debug, Clone)]
pub struct Manual {
    pub cfg: StickConfig,
    /// The last sample and the sim time it arrived, s.
    last: Option<(Sticks, f64)>,
    /// The stick reference (None: seed it from the state at the next step).
    r: Option<Reference>,
    /// The RC-loss failsafe has fired (until the sticks come back).
    pub lost: bool,
}

impl Manual {
    pub fn new(p: &Params) -> Self {
        Self {
            cfg: StickConfig::from_params(p),
            last: None,
            r: None,
            lost: false,
        }
    }

    /// A new sample at sim time `t`.
    pub fn set(&mut self, s: Sticks, t: f64) {
        self.last = Some((s, t));
    }

    /// The sticks if heard within `COM_RC_LOSS_T` of `t`.
    pub fn live(&self, t: f64) -> Option<Sticks> {
        self.last
            .filter(|(_, at)| t - at <= self.cfg.loss_t)
            .map(|(s, _)| s)
    }

    /// True once any sample has arrived (a vehicle never flown on sticks
    /// has no RC to lose).
    pub fn ever(&self) -> bool {
        self.last.is_some()
    }

    /// Forget the reference: the next manual step starts from the state.
    pub fn restart(&mut self) {
        self.r = None;
    }

    /// The climb stick asks for a climb (outside the deadzone).
    pub fn wants_climb(&self, t: f64) -> bool {
        self.live(t)
            .is_some_and(|s| deadzone(s.climb(), self.cfg.deadzone) > 0.0)
    }

    /// Commanded climb rate, m/s (up positive).
    fn climb_rate(&self, s: &Sticks) -> f64 {
        let c = self.cfg.shape(s.climb(), self.cfg.z_expo);
        if c >= 0.0 {
            c * self.cfg.v_up
        } else {
            c * self.cfg.v_dn
        }
    }

    /// True while the sticks ask for no climb (or none are live): on the
    /// ground, the vehicle then counts as landed.
    pub fn descending_or_idle(&self, t: f64) -> bool {
        self.live(t).is_none_or(|s| self.climb_rate(&s) <= 0.0)
    }

    fn seed(&mut self, state: &QuadState) -> Reference {
        *self.r.get_or_insert(Reference::at_state(state))
    }

    /// Position mode: one step of `dt` s with sticks `s` (centred when none
    /// are live).
    pub fn position(&mut self, s: Option<Sticks>, state: &QuadState, dt: f64) -> Reference {
        let s = s.unwrap_or(Sticks::CENTRED);
        let mut r = self.seed(state);
        let c = self.cfg;
        let fwd = c.shape(s.pitch, c.xy_expo) * c.vel;
        let right = c.shape(s.roll, c.xy_expo) * c.vel;
        let (sy, cy) = r.yaw.sin_cos();
        // Heading frame → ENU: forward (cψ, sψ), right (sψ, −cψ).
        let mut v_sp = Vector3::new(cy * fwd + sy * right, sy * fwd - cy * right, 0.0);
        crate::math::limit_xy(&mut v_sp, c.vel);
        v_sp.z = self.climb_rate(&s);
        let mut a_des = (v_sp - r.vel_enu) * K_VEL;
        crate::math::limit_xy(&mut a_des, c.acc_xy);
        a_des.z = a_des.z.clamp(-c.acc_z, c.acc_z);
        let da = a_des - r.acc_enu;
        let step = c.jerk * dt;
        let n = da.norm();
        let da = if n > step { da * (step / n) } else { da };
        r.pos_enu += r.vel_enu * dt + 0.5 * r.acc_enu * dt * dt;
        r.vel_enu += r.acc_enu * dt;
        r.acc_enu += da;
        if v_sp == Vector3::zeros() && r.vel_enu.norm() < SNAP_V && r.acc_enu.norm() < SNAP_A {
            // Stopped: hold the point instead of creeping towards it.
            r.vel_enu = Vector3::zeros();
            r.acc_enu = Vector3::zeros();
        }
        self.yaw_step(&mut r, &s, dt);
        self.r = Some(r);
        r
    }

    /// Altitude mode: height and yaw from the sticks as in Position mode;
    /// roll and pitch sticks tilt, nothing holds the horizontal position.
    pub fn altitude(&mut self, s: Option<Sticks>, state: &QuadState, dt: f64) -> Reference {
        let s = s.unwrap_or(Sticks::CENTRED);
        // The vertical channel is Position mode's with the sticks level.
        let level = Sticks {
            pitch: 0.0,
            roll: 0.0,
            ..s
        };
        let mut r = self.position(Some(level), state, dt);
        let c = self.cfg;
        let tilt = |x: f64| (c.shape(x, c.xy_expo) * c.tilt).clamp(-TILT_CAP, TILT_CAP);
        // Nose down (pitch stick forward) accelerates forward.
        let fwd = G * tilt(s.pitch).tan();
        let right = G * tilt(s.roll).tan();
        let (sy, cy) = r.yaw.sin_cos();
        r.pos_enu.x = state.pos_enu.x;
        r.pos_enu.y = state.pos_enu.y;
        r.vel_enu.x = state.vel_enu.x;
        r.vel_enu.y = state.vel_enu.y;
        r.acc_enu.x = cy * fwd + sy * right;
        r.acc_enu.y = sy * fwd - cy * right;
        r.follow_xy = true;
        // Keep the stored reference on the vehicle, so that a switch to
        // Position mode brakes from where it is.
        if let Some(stored) = &mut self.r {
            stored.pos_enu = r.pos_enu;
            stored.vel_enu = r.vel_enu;
            stored.acc_enu.x = 0.0;
            stored.acc_enu.y = 0.0;
        }
        r
    }

    fn yaw_step(&self, r: &mut Reference, s: &Sticks, dt: f64) {
        let c = self.cfg;
        // Stick right turns clockwise seen from above: negative ENU yaw rate.
        let want = -c.shape(s.yaw, c.yaw_expo) * c.yaw_rate;
        r.yaw_rate += (want - r.yaw_rate) * (dt / YAW_TAU).min(1.0);
        r.yaw = wrap_pi(r.yaw + r.yaw_rate * dt);
    }
}

impl Commander {
    /// Stores a MANUAL_CONTROL sample; sticks that come back after a loss
    /// end the warning (the pilot then picks a mode again, as in PX4).
    pub(super) fn sticks(&mut self, s: Sticks, inp: &Inputs) {
        self.manual.set(s, inp.t);
        if self.manual.lost {
            self.manual.lost = false;
            self.event(Severity::Info, "Manual control regained");
        }
    }

    /// PX4's RC-loss failsafe: flying in a stick-driven mode on sticks that
    /// fall silent for `COM_RC_LOSS_T`, the `NAV_RCL_ACT` action (0 none, 1
    /// hold, 2 return, 3 land) with a STATUSTEXT. A vehicle never flown on
    /// sticks has no RC to lose.
    pub(super) fn rc_failsafe(&mut self, inp: &Inputs) -> Option<Request> {
        let m = &self.manual;
        if m.lost || !m.ever() || m.live(inp.t).is_some() {
            return None;
        }
        if !(self.armed() && self.in_air) || self.mode.info().class != ModeClass::Manual {
            return None;
        }
        self.manual.lost = true;
        // NAV_RCL_ACT shares NAV_DLL_ACT's values (0 none, 1 hold, 2 return, 3 land).
        let action = Action::from_nav_dll_act(self.manual.cfg.loss_act).unwrap_or(Action::Warn);
        Some(Request::new(Trigger::Rc, action, "manual control lost"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    fn manual() -> Manual {
        Manual::new(&Params::default())
    }

    #[test]
    fn shaping_has_a_deadzone_and_reaches_full_scale() {
        assert_eq!(deadzone(0.05, 0.1), 0.0);
        assert_eq!(deadzone(1.0, 0.1), 1.0);
        assert!((deadzone(-0.55, 0.1) + 0.5).abs() < 1e-12);
        assert_eq!(expo(1.0, 0.6), 1.0);
        assert!((expo(0.5, 0.6) - (0.2 + 0.6 * 0.125)).abs() < 1e-12);
        assert_eq!(Sticks::from_mavlink(0, 0, i16::MAX, 0), None);
        let s = Sticks::from_mavlink(2000, -500, 500, 1000).unwrap();
        assert_eq!((s.pitch, s.roll, s.throttle, s.yaw), (1.0, -0.5, 0.5, 1.0));
    }

    #[test]
    fn full_forward_stick_reaches_the_manual_speed_then_centred_holds() {
        let mut m = manual();
        let state = QuadState {
            pos_enu: Vector3::new(0.0, 0.0, 5.0),
            euler: Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2),
            ..Default::default()
        };
        let fwd = Sticks {
            pitch: 1.0,
            ..Sticks::CENTRED
        };
        let mut r = m.position(Some(fwd), &state, DT);
        // 10 s: PX4's defaults (10 m/s at 3 m/s²) take about 4 s to get there.
        for _ in 0..10_000 {
            r = m.position(Some(fwd), &state, DT);
        }
        // Facing north: forward is +y, at MPC_VEL_MANUAL capped by MPC_XY_VEL_MAX.
        let v = m.cfg.vel;
        assert!(
            (r.vel_enu - Vector3::new(0.0, v, 0.0)).norm() < 1e-3,
            "{r:?}"
        );
        let released = r.pos_enu;
        for _ in 0..10_000 {
            r = m.position(None, &state, DT);
        }
        // Braked: the stopping distance is about v²/2a (plus the jerk
        // ramps), the height untouched, and what is left of the velocity is creep.
        let stop = r.pos_enu;
        assert!(
            r.vel_enu == Vector3::zeros() && (stop.z - 5.0).abs() < 1e-9,
            "{r:?}"
        );
        let braking = stop.y - released.y;
        let ideal = v * v / (2.0 * m.cfg.acc_xy);
        assert!(
            braking > ideal && braking < ideal + 3.0,
            "{braking} vs {ideal}"
        );
        for _ in 0..1000 {
            r = m.position(Some(Sticks::CENTRED), &state, DT);
        }
        assert_eq!(r.pos_enu, stop);
    }

    #[test]
    fn throttle_climbs_and_yaw_stick_turns_clockwise() {
        let mut m = manual();
        let state = QuadState::default();
        let s = Sticks {
            throttle: 1.0,
            yaw: 1.0,
            ..Sticks::CENTRED
        };
        let mut r = m.position(Some(s), &state, DT);
        for _ in 0..3000 {
            r = m.position(Some(s), &state, DT);
        }
        assert!((r.vel_enu.z - m.cfg.v_up).abs() < 1e-3);
        assert!((r.yaw_rate + m.cfg.yaw_rate).abs() < 1e-3);
    }

    #[test]
    fn altitude_mode_tilts_without_holding_position() {
        let mut m = manual();
        let state = QuadState {
            pos_enu: Vector3::new(3.0, 4.0, 5.0),
            vel_enu: Vector3::new(1.0, 0.0, 0.0),
            ..Default::default()
        };
        let s = Sticks {
            roll: 1.0,
            ..Sticks::CENTRED
        };
        let r = m.altitude(Some(s), &state, DT);
        assert_eq!(r.pos_enu.xy(), state.pos_enu.xy());
        assert_eq!(r.vel_enu.xy(), state.vel_enu.xy());
        // Facing east, roll right accelerates south at g tan(tilt).
        let a = G * m.cfg.tilt.tan();
        assert!((r.acc_enu.xy() - nalgebra::Vector2::new(0.0, -a)).norm() < 1e-9);
    }

    #[test]
    fn sticks_go_stale_after_the_loss_time() {
        let mut m = manual();
        assert!(!m.ever() && m.live(0.0).is_none());
        m.set(Sticks::CENTRED, 1.0);
        assert!(m.live(1.0 + m.cfg.loss_t).is_some());
        assert!(m.live(1.0 + m.cfg.loss_t + 0.01).is_none());
    }
}
