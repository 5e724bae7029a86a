//! The commander: arming, flight modes, auto-disarm and the failsafes
//! (GCS link, offboard, GPS, battery; their priority in [`super::failsafe`]).
//! Pure: the caller passes sim time, the state estimate and the controller's
//! thrust set-point each physics step (1 kHz); touchdown comes from the
//! [`LandDetector`] on those, never from the simulator's ground truth. The
//! commander answers with the reference to fly (`None` = motors off) and
//! never reads a clock.
//!
//! What each mode is and does lives in [`super::modes`]: the table says what
//! the commander checks (armable, needs a source, lifts off when armed), the
//! behaviour files say what the mode flies. Mission, Offboard, Orbit and
//! Scenario follow a setpoint source ([`super::source`]) that the mission
//! server, the offboard stream, DO_ORBIT or the headless runner plug in;
//! without one, switching to them is refused.
//!
//! Every target of the commander's own modes goes through the trajectory generator's [`Tracker`],
//! so the controller gets a continuous position/velocity/acceleration
//! reference. World ENU, SI units.

use nalgebra::Vector3;

use super::failsafe::{Action, Failsafe, Request, Trigger, Verdict};
use super::geofence::Geofence;
use super::land_detector::{LandDetector, Observation, Stage};
use super::modes::{FlightMode, FollowTarget, ModeClass};
use super::source::{
    MissionSource, OffboardSource, OrbitSource, ScenarioSource, Source, SourceKind, Sources,
};
use super::sticks::{Manual, Sticks};
use crate::math::tilt;
use crate::msg::{QuadState, Reference};
use crate::params::Params;
use crate::trajectory::{Limits, Tracker};

/// What the vehicle is asked to do (the link turns MAVLink into these).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    Arm {
        /// Skip the pre-arm checks (MAVLink magic 21196).
        force: bool,
    },
    Disarm {
        /// Disarm even in the air (kill).
        force: bool,
    },
    /// Take off to this height above home, m (`None`: `MIS_TAKEOFF_ALT`).
    Takeoff {
        alt_rel: Option<f64>,
    },
    Land,
    ReturnToLaunch,
    SetMode(FlightMode),
    /// Fly to `pos` (ENU, m; `None`: stop here) and hold there, facing `yaw`
    /// (rad ENU) if given, at `speed` (m/s) if given.
    Goto {
        pos: Option<Vector3<f64>>,
        yaw: Option<f64>,
        speed: Option<f64>,
    },
    /// Horizontal cruise speed, m/s (`None`: back to `MPC_XY_CRUISE`).
    SetSpeed(Option<f64>),
    /// A MANUAL_CONTROL sample (the stick-driven modes fly it).
    Sticks(Sticks),
    /// A FOLLOW_TARGET sample: the target's position and velocity (ENU).
    FollowTarget {
        pos: Vector3<f64>,
        vel: Option<Vector3<f64>>,
    },
}

/// What a refusal is about, for callers that treat one kind differently
/// (the link adds a hint to a refused takeoff altitude).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DenyKind {
    /// Not now: the vehicle's state or mode does not allow the command.
    State,
    /// Not as given: an argument is out of range or not a number.
    Argument,
}

/// A refused command, with the reason a ground station shows.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{text}")]
pub struct Denied {
    pub kind: DenyKind,
    pub text: String,
}

impl Denied {
    /// Refused for the vehicle's state or mode.
    pub fn state(text: impl Into<String>) -> Self {
        Self {
            kind: DenyKind::State,
            text: text.into(),
        }
    }

    /// Refused for an argument.
    pub fn argument(text: impl Into<String>) -> Self {
        Self {
            kind: DenyKind::Argument,
            text: text.into(),
        }
    }
}

fn deny<T>(why: impl Into<String>) -> Result<T, Denied> {
    Err(Denied::state(why))
}

fn deny_arg<T>(why: impl Into<String>) -> Result<T, Denied> {
    Err(Denied::argument(why))
}

/// Battery levels of PX4's battery failsafe, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum BatteryLevel {
    Ok,
    Low,
    Critical,
    Emergency,
}

/// MAVLink-style landed state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LandedState {
    OnGround,
    Takeoff,
    InAir,
    Landing,
}

/// Severity of a commander event (mapped to MAV_SEVERITY by the link).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    Info,
    Notice,
    Warning,
    Critical,
}

/// Something a ground station should be told (STATUSTEXT).
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub severity: Severity,
    pub text: String,
}

/// Per-step inputs of the commander.
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    /// Simulation time, s.
    pub t: f64,
    /// Measured state (what the autopilot knows).
    pub state: &'a QuadState,
    /// Collective thrust set-point of the last control step over the hover
    /// thrust of the nominal model (the land detector's input).
    pub thrust: f64,
    /// False once no GCS heartbeat arrived for `COM_DL_LOSS_T` (wall clock,
    /// judged by the daemon).
    pub link_ok: bool,
    /// The state estimate is usable: the estimator has converged (always
    /// true with the paper's measurement, which needs no estimator).
    pub nav_ok: bool,
    /// The estimator has had no GPS fix for its timeout: the horizontal
    /// position estimate is dead reckoning and drifts.
    pub gps_lost: bool,
    /// Remaining battery charge, 0..1, as the power module reports it.
    pub battery: f64,
}

/// Flight-stack parameters, read once per change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Config {
    pub(super) takeoff_alt: f64,
    cruise: f64,
    pub(super) vel_max: f64,
    /// MPC_* limits (horizontal speed = cruise, capped at the maximum).
    limits: Limits,
    pub(super) land_speed: f64,
    pub(super) rtl_alt: f64,
    pub(super) acc_rad: f64,
    dll_act: u8,
    bat_low: f64,
    bat_crit: f64,
    bat_emergency: f64,
    /// The highest of the three: at or above it every level is Ok.
    bat_any: f64,
    bat_act: u8,
    disarm_land: f64,
    disarm_prflt: f64,
    obl_act: u8,
    of_loss_t: f64,
}

impl Config {
    fn from_params(p: &Params) -> Self {
        Self {
            takeoff_alt: p.get("MIS_TAKEOFF_ALT"),
            cruise: p.get("MPC_XY_CRUISE"),
            vel_max: p.get("MPC_XY_VEL_MAX"),
            limits: Limits::from_params(p),
            land_speed: p.get("MPC_LAND_SPEED"),
            rtl_alt: p.get("RTL_RETURN_ALT"),
            acc_rad: p.get("NAV_ACC_RAD"),
            dll_act: p.get("NAV_DLL_ACT") as u8,
            bat_low: p.get("BAT_LOW_THR"),
            bat_crit: p.get("BAT_CRIT_THR"),
            bat_emergency: p.get("BAT_EMERGEN_THR"),
            bat_any: p
                .get("BAT_LOW_THR")
                .max(p.get("BAT_CRIT_THR"))
                .max(p.get("BAT_EMERGEN_THR")),
            bat_act: p.get("COM_LOW_BAT_ACT") as u8,
            disarm_land: p.get("COM_DISARM_LAND"),
            disarm_prflt: p.get("COM_DISARM_PRFLT"),
            obl_act: p.get("COM_OBL_RC_ACT") as u8,
            of_loss_t: p.get("COM_OF_LOSS_T"),
        }
    }
}

/// Phase of a return to launch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum RtlPhase {
    Climb,
    Return,
    Descend,
}

/// The land detector's trigger time, s (PX4 `LNDMC_TRIG_TIME`).
const LAND_TRIGGER_S: f64 = 1.0;
/// Tilt above which arming is refused, rad (a vehicle on its side).
const ARM_TILT_MAX: f64 = 0.35;
/// How long a plant fault stays latched (reported, arming refused), s of
/// sim time: long enough for every client to see it, short enough that the
/// simulation can be flown again without a restart.
pub const FAULT_HOLD_S: f64 = 10.0;
/// Farthest goto target accepted, m from home (a typo in a coordinate
/// should not send the vehicle across the country).
const GOTO_MAX_M: f64 = 10_000.0;
/// Largest takeoff height accepted, m.
const TAKEOFF_MAX: f64 = 1000.0;
/// After lift-off the land detector waits this long, s: the thrust is
/// still spooling up and the reference has not started climbing.
const LIFTOFF_GRACE_S: f64 = 2.0;
/// Estimated speed above which arming is refused, m/s (a vehicle that is
/// moving is not standing on the ground).
const ARM_SPEED_MAX: f64 = 0.5;
/// GPS fused without a break for this long, s of sim time, before a loss
/// is reported over: hysteresis, so a GPS that delivers a fix now and then
/// (each one counts as fusing for the estimator's 1 s timeout) does not flap
/// "GPS lost" / "GPS regained".
pub const GPS_REGAIN_S: f64 = 2.0;

/// Arming, modes and failsafes. The fields are the flight stack's shared
/// state; the mode behaviours in [`super::modes`] read and write them.
pub struct Commander {
    pub(super) cfg: Config,
    armed: bool,
    pub(super) mode: FlightMode,
    pub(super) in_air: bool,
    pub(super) gen: Tracker,
    pub(super) home: Vector3<f64>,
    pub(super) rtl: RtlPhase,
    /// Sim time since which the armed vehicle stands on the ground.
    pub(super) ground_since: f64,
    /// True once the vehicle has flown since arming (selects the disarm delay).
    flew: bool,
    speed_override: Option<f64>,
    pub(super) goto_speed: Option<f64>,
    pub(super) takeoff_target: Vector3<f64>,
    /// Altitude of a NAV_TAKEOFF accepted while disarmed, m above home.
    takeoff_alt: Option<f64>,
    pub(super) sources: Sources,
    link_lost: bool,
    /// True while the GPS-loss failsafe has fired (until GPS returns).
    gps_lost: bool,
    /// Sim time since which GPS is back after a loss ([`GPS_REGAIN_S`]).
    gps_back_since: Option<f64>,
    /// Battery level reached so far (levels only go down in one flight).
    bat_level: BatteryLevel,
    /// Latched fault and the sim time it happened.
    fault: Option<(String, f64)>,
    /// The failsafe in control and the priority between failsafes.
    pub(super) failsafe: Failsafe,
    land: LandDetector,
    /// Sim time of lift-off (the land detector's grace).
    liftoff_t: f64,
    /// Offboard samples seen and the sim time the count last changed.
    obl_seen: (u64, f64),
    /// The offboard-loss failsafe fired for the current silence.
    obl_fired: bool,
    /// The reference of this step once the mode's behaviour has set it
    /// (`None`: motors off); the last step's before.
    pub(super) last_ref: Option<Reference>,
    events: Vec<Event>,
    /// The sticks and the reference the manual modes fly from them.
    pub(super) manual: Manual,
    /// The followed target (FOLLOW_TARGET) and the FLW_TGT_* settings.
    pub(super) follow: FollowTarget,
    /// Fence, rally points and breach state ([`super::geofence`]).
    pub geofence: Geofence,
}

impl Commander {
    /// A disarmed commander in Hold with home at `home` (ENU, m).
    pub fn new(p: &Params, home: Vector3<f64>) -> Self {
        let cfg = Config::from_params(p);
        let mut c = Self {
            cfg,
            armed: false,
            mode: FlightMode::Hold,
            in_air: false,
            gen: Tracker::new(home, 0.0, Limits::default()),
            home,
            rtl: RtlPhase::Climb,
            ground_since: 0.0,
            flew: false,
            speed_override: None,
            goto_speed: None,
            takeoff_target: home,
            takeoff_alt: None,
            sources: Sources::default(),
            link_lost: false,
            gps_lost: false,
            gps_back_since: None,
            bat_level: BatteryLevel::Ok,
            fault: None,
            failsafe: Failsafe::default(),
            land: LandDetector::new(LAND_TRIGGER_S),
            liftoff_t: 0.0,
            obl_seen: (0, 0.0),
            obl_fired: false,
            last_ref: None,
            events: Vec::new(),
            manual: Manual::new(p),
            follow: FollowTarget::new(p),
            geofence: Geofence::new(p),
        };
        c.apply_limits();
        c
    }

    /// Re-reads the flight-stack parameters (live PARAM_SET).
    pub fn apply_params(&mut self, p: &Params) {
        self.cfg = Config::from_params(p);
        self.manual.cfg = super::sticks::StickConfig::from_params(p);
        self.follow.apply_params(p);
        self.geofence.apply_params(p);
        self.apply_limits();
    }

    fn cruise(&self) -> f64 {
        self.goto_speed
            .or(self.speed_override)
            .unwrap_or(self.cfg.cruise)
            .min(self.cfg.vel_max)
    }

    /// Limits of the generator for the current mode (a landing descends at
    /// `MPC_LAND_SPEED`).
    pub(super) fn apply_limits(&mut self) {
        let c = self.cfg;
        let down = if (self.mode.info().behaviour.landing)(self) {
            c.land_speed.min(c.limits.v_dn.max(c.land_speed))
        } else {
            c.limits.v_dn
        };
        self.gen.limits = Limits {
            v_xy: self.cruise(),
            v_dn: down,
            ..c.limits
        };
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    pub fn mode(&self) -> FlightMode {
        self.mode
    }

    pub fn in_air(&self) -> bool {
        self.in_air
    }

    /// Home position (ENU, m): where the vehicle was armed.
    pub fn home(&self) -> Vector3<f64> {
        self.home
    }

    /// Where the setpoint generator is heading (ENU, m): the Hold point.
    pub fn target(&self) -> Vector3<f64> {
        self.gen.target()
    }

    /// The reference of the last step (`None` while the motors are off).
    pub fn last_reference(&self) -> Option<Reference> {
        self.last_ref
    }

    /// Latched fault (plant failure): blocks arming for [`FAULT_HOLD_S`].
    pub fn fault(&self) -> Option<&str> {
        self.fault.as_ref().map(|(f, _)| f.as_str())
    }

    /// True while a failsafe has taken control.
    pub fn link_lost(&self) -> bool {
        self.link_lost
    }

    /// The land detector's stage (ground contact, maybe landed, landed).
    pub fn land_stage(&self) -> Stage {
        if self.in_air {
            self.land.stage()
        } else {
            Stage::Landed
        }
    }

    /// The failsafe in control, if any.
    pub fn failsafe(&self) -> Option<(Trigger, Action)> {
        self.failsafe.active()
    }

    pub fn landed_state(&self) -> LandedState {
        if !self.in_air {
            LandedState::OnGround
        } else if self.mode == FlightMode::Takeoff {
            LandedState::Takeoff
        } else if (self.mode.info().behaviour.landing)(self) || self.land.stage() > Stage::InAir {
            // A landing mode, or any mode whose setpoints put the vehicle on
            // the ground (the detector sees contact before it says landed).
            LandedState::Landing
        } else {
            LandedState::InAir
        }
    }

    /// Events since the last call (STATUSTEXT material).
    pub fn take_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    pub(super) fn event(&mut self, severity: Severity, text: impl Into<String>) {
        self.events.push(Event {
            severity,
            text: text.into(),
        });
    }

    /// Plugs in a setpoint source, replacing one of the same kind (a
    /// mission gets the rally points its NAV_RETURN_TO_LAUNCH chooses from).
    pub fn set_source(&mut self, src: Source) {
        self.sources.put(src);
        self.share_rally();
    }

    /// Replaces the rally points (ENU, m) RTL mode and a mission's
    /// NAV_RETURN_TO_LAUNCH go to.
    pub fn set_rally(&mut self, points: Vec<Vector3<f64>>) {
        self.geofence.rally = points;
        self.share_rally();
    }

    fn share_rally(&mut self) {
        if let Some(m) = self.sources.mission.as_mut() {
            m.exec.set_rally(self.geofence.rally.clone());
        }
    }

    /// Removes a setpoint source. Removing the one the current mode follows
    /// falls back to Hold (an offboard stream that stopped says so).
    pub fn remove_source(&mut self, kind: SourceKind) {
        self.sources.remove(kind);
        if self.mode.info().source == Some(kind) {
            if kind == SourceKind::Offboard && !self.obl_fired {
                // The link's own stream timeout (wall clock) came first.
                self.obl_fired = true;
                let r = self.offboard_request();
                self.run_failsafes(vec![r]);
            }
            if self.mode.info().source == Some(kind) {
                self.enter(FlightMode::Hold);
            }
        }
    }

    pub fn has_source(&self, kind: SourceKind) -> bool {
        self.sources.has(kind)
    }

    /// The plugged-in mission executor, if any.
    pub fn mission(&self) -> Option<&MissionSource> {
        self.sources.mission.as_ref()
    }

    pub fn mission_mut(&mut self) -> Option<&mut MissionSource> {
        self.sources.mission.as_mut()
    }

    /// The plugged-in offboard stream, if any.
    pub fn offboard_mut(&mut self) -> Option<&mut OffboardSource> {
        self.sources.offboard.as_mut()
    }

    /// The plugged-in orbit, if any.
    pub fn orbit_mut(&mut self) -> Option<&mut OrbitSource> {
        self.sources.orbit.as_mut()
    }

    /// The plugged-in scenario, if any.
    pub fn scenario(&self) -> Option<&ScenarioSource> {
        self.sources.scenario.as_ref()
    }

    pub fn scenario_mut(&mut self) -> Option<&mut ScenarioSource> {
        self.sources.scenario.as_mut()
    }

    /// Why arming would be refused now (`Ok` = armable; SYS_STATUS PREARM_CHECK).
    pub fn prearm(&self, inp: &Inputs) -> Result<(), Denied> {
        if let Some((f, _)) = &self.fault {
            return deny(format!("arming denied: {f}"));
        }
        if inp.state.vel_enu.norm() > ARM_SPEED_MAX {
            return deny("arming denied: vehicle moving (not landed)");
        }
        if !inp.nav_ok {
            return deny("arming denied: estimator not converged (EKF aligning)");
        }
        if tilt(&inp.state.euler) > ARM_TILT_MAX {
            return deny("arming denied: vehicle tilted");
        }
        let info = self.mode.info();
        if !info.armable {
            return deny(format!("arming denied: {} mode is not armable", info.name));
        }
        match info.source {
            Some(k) if !self.sources.has(k) => deny(format!("arming denied: {}", k.missing())),
            _ => Ok(()),
        }
    }

    /// Forced stop after a plant fault at sim time `t`: motors off, fault
    /// latched (reported, arming refused) for [`FAULT_HOLD_S`].
    pub fn fault_stop(&mut self, reason: &str, t: f64) {
        self.armed = false;
        self.in_air = false;
        self.mode = FlightMode::Hold;
        self.fault = Some((reason.to_string(), t));
        self.last_ref = None;
        self.event(Severity::Critical, format!("Fault: {reason}; disarmed"));
    }

    /// Clears the latched fault.
    pub fn clear_fault(&mut self) {
        self.fault = None;
    }

    /// Applies a command; `Err` carries the reason for the ground station.
    pub fn handle(&mut self, cmd: Command, inp: &Inputs) -> Result<(), Denied> {
        match cmd {
            Command::Arm { force } => self.arm(force, inp),
            Command::Disarm { force } => self.disarm(force),
            Command::Takeoff { alt_rel } => self.takeoff(alt_rel, inp),
            Command::Land => {
                if !self.armed || !self.in_air {
                    return deny("land denied: not flying");
                }
                self.enter(FlightMode::Land);
                Ok(())
            }
            Command::ReturnToLaunch => {
                if !self.armed || !self.in_air {
                    return deny("RTL denied: not flying");
                }
                self.enter(FlightMode::Rtl);
                Ok(())
            }
            Command::SetMode(m) => self.set_mode(m, inp),
            Command::Goto { pos, yaw, speed } => {
                if !self.armed || !self.in_air {
                    return deny("goto denied: not flying");
                }
                if let Some(p) = pos {
                    if !p.iter().all(|x| x.is_finite()) {
                        return deny_arg("goto denied: target is not a number");
                    }
                    if p.z < self.home.z - 1.0 {
                        return deny_arg("goto denied: target below home");
                    }
                    if (p - self.home).norm() > GOTO_MAX_M {
                        return deny_arg("goto denied: target more than 10 km from home");
                    }
                    if let Some(why) = self.geofence.check_target(p, self.home) {
                        return deny_arg(format!(
                            "goto denied: target outside the geofence: {why}"
                        ));
                    }
                }
                if let Some(s) = speed {
                    if !(s.is_finite() && s > 0.0) {
                        return deny_arg("goto denied: bad speed");
                    }
                }
                self.enter(FlightMode::Hold);
                self.goto_speed = speed;
                self.apply_limits();
                if let Some(p) = pos {
                    self.gen.set_target(p);
                }
                if let Some(y) = yaw {
                    self.gen.set_target_yaw(y);
                }
                Ok(())
            }
            Command::SetSpeed(s) => {
                match s {
                    Some(v) if !(v.is_finite() && v > 0.0) => {
                        return deny_arg("speed change denied: speed must be positive")
                    }
                    Some(v) if v > self.cfg.vel_max => {
                        self.event(
                            Severity::Notice,
                            format!(
                                "Speed {v:.1} m/s limited to MPC_XY_VEL_MAX {:.1}",
                                self.cfg.vel_max
                            ),
                        );
                    }
                    _ => {}
                }
                self.speed_override = s;
                self.goto_speed = None;
                self.apply_limits();
                Ok(())
            }
            Command::Sticks(s) => {
                self.sticks(s, inp);
                Ok(())
            }
            Command::FollowTarget { pos, vel } => {
                self.follow.set(pos, vel, inp.t);
                Ok(())
            }
        }
    }

    fn arm(&mut self, force: bool, inp: &Inputs) -> Result<(), Denied> {
        if self.armed {
            return Ok(());
        }
        if !force {
            self.prearm(inp)?;
        }
        self.armed = true;
        // Disarmed, the land detector says landed (as PX4's): arming starts
        // on the ground; a mode that lifts off takes it into the air.
        self.in_air = false;
        self.flew = false;
        self.fault = None;
        self.failsafe.clear();
        self.ground_since = inp.t;
        self.home = inp.state.pos_enu;
        self.gen
            .reset(inp.state.pos_enu, inp.state.vel_enu, inp.state.euler.z);
        self.event(Severity::Info, "Armed");
        if self.mode == FlightMode::Takeoff {
            let alt = self.takeoff_alt.take().unwrap_or(self.cfg.takeoff_alt);
            self.start_takeoff(alt, inp);
        }
        Ok(())
    }

    fn disarm(&mut self, force: bool) -> Result<(), Denied> {
        if !self.armed {
            return Ok(());
        }
        if self.in_air && !force {
            return deny("disarm denied: vehicle in air (force 21196 kills)");
        }
        self.do_disarm(if self.in_air {
            "Disarmed in air (forced)"
        } else {
            "Disarmed"
        });
        Ok(())
    }

    fn do_disarm(&mut self, why: &str) {
        self.armed = false;
        self.in_air = false;
        self.failsafe.clear();
        self.last_ref = None;
        if self.mode.info().hold_on_disarm {
            self.mode = FlightMode::Hold;
        }
        self.event(Severity::Info, why);
    }

    /// NAV_TAKEOFF. Disarmed, it is a mode switch to Takeoff that keeps the
    /// altitude, and the next arm takes off, as PX4 does: QGC's one-click
    /// Takeoff sends NAV_TAKEOFF first and arms only once it is accepted.
    fn takeoff(&mut self, alt_rel: Option<f64>, inp: &Inputs) -> Result<(), Denied> {
        if self.in_air {
            return deny("takeoff denied: already flying");
        }
        let alt = alt_rel.unwrap_or(self.cfg.takeoff_alt);
        if !(alt.is_finite() && alt > 0.0 && alt <= TAKEOFF_MAX) {
            return deny_arg(format!("takeoff denied: altitude {alt:.1} m out of range"));
        }
        if !self.armed {
            self.takeoff_alt = Some(alt);
            self.enter(FlightMode::Takeoff);
            self.event(
                Severity::Info,
                format!("Takeoff to {alt:.1} m: ready, arm to take off"),
            );
            return Ok(());
        }
        self.start_takeoff(alt, inp);
        Ok(())
    }

    pub(super) fn start_takeoff(&mut self, alt: f64, inp: &Inputs) {
        self.mode = FlightMode::Takeoff;
        self.lift_off(inp.t);
        let p = inp.state.pos_enu;
        self.gen.reset(p, Vector3::zeros(), inp.state.euler.z);
        self.takeoff_target = Vector3::new(p.x, p.y, self.home.z + alt);
        self.apply_limits();
        self.gen.set_target(self.takeoff_target);
        self.event(Severity::Info, format!("Taking off to {alt:.1} m"));
    }

    fn set_mode(&mut self, m: FlightMode, inp: &Inputs) -> Result<(), Denied> {
        let info = m.info();
        if let Some(k) = info.source {
            if !self.sources.has(k) {
                return deny(format!("{} denied: {}", info.name, k.missing()));
            }
        }
        if !info.armable && info.source.is_some() && !(self.armed && self.in_air) {
            // A source mode that cannot be armed (Orbit) needs a flying vehicle.
            return deny(format!("{} denied: not flying", info.name));
        }
        if m == FlightMode::Takeoff && self.armed && self.in_air && self.mode != m {
            return deny("Takeoff denied: already flying");
        }
        if self.mode == m {
            return Ok(());
        }
        if m == FlightMode::Takeoff && self.armed {
            self.start_takeoff(self.cfg.takeoff_alt, inp);
            return Ok(());
        }
        self.enter(m);
        Ok(())
    }

    /// Switches mode and lets the mode set the generator up.
    pub(super) fn enter(&mut self, m: FlightMode) {
        let was = self.mode;
        if m != FlightMode::Takeoff {
            self.takeoff_alt = None;
        }
        self.mode = m;
        self.goto_speed = None;
        self.rtl = RtlPhase::Climb;
        self.apply_limits();
        if !self.in_air {
            return;
        }
        (m.info().behaviour.enter)(self);
        if was != m {
            self.event(Severity::Info, format!("Mode: {}", m.name()));
        }
    }

    /// One physics step of `dt` seconds: mode logic, failsafes, and the
    /// reference to fly (`None` = motors off), lent: it is also
    /// [`Commander::last_reference`] until the next step.
    pub fn update(&mut self, inp: &Inputs, dt: f64) -> Option<&Reference> {
        if let Some((_, t)) = &self.fault {
            if !self.armed && inp.t - t >= FAULT_HOLD_S {
                self.fault = None;
                self.event(
                    Severity::Notice,
                    "Vehicle reset after the fault: ready to arm",
                );
            }
        }
        // Every failsafe judges its condition; the priority decides. Almost
        // every step asks for nothing: an empty Vec costs no allocation, and
        // pushing the few requests there are avoids building and dropping an
        // array of six `Option<Request>` (about 90 instructions per step).
        let mut requests = Vec::new();
        let checks: [fn(&mut Self, &Inputs) -> Option<Request>; 5] = [
            Self::link_failsafe,
            Self::offboard_failsafe,
            Self::gps_failsafe,
            Self::battery_failsafe,
            Self::rc_failsafe,
        ];
        for check in checks {
            if let Some(r) = check(self, inp) {
                requests.push(r);
            }
        }
        let fence = self.geofence_failsafe(inp);
        let fenced = fence.is_some();
        if let Some(r) = fence {
            requests.push(r);
        }
        if !requests.is_empty() {
            self.run_failsafes(requests);
            if fenced {
                // Applied or outranked, this breach is being handled.
                self.geofence_handled();
            }
        }
        if self.armed {
            self.armed_step(inp, dt);
        } else {
            self.last_ref = None;
        }
        self.last_ref.as_ref()
    }

    /// What the current mode already amounts to, for the priority.
    fn mode_action(&self) -> Action {
        match self.mode {
            FlightMode::Land => Action::Land,
            FlightMode::Rtl if self.rtl == RtlPhase::Descend => Action::Land,
            FlightMode::Rtl => Action::Rtl,
            _ => Action::Warn,
        }
    }

    /// Applies the most severe of this step's failsafe requests (see
    /// [`super::failsafe`]) and reports every one (STATUSTEXT).
    fn run_failsafes(&mut self, requests: Vec<Request>) {
        if requests.is_empty() {
            return;
        }
        let flying = self.armed && self.in_air;
        let decided = self.failsafe.decide(requests, self.mode_action(), flying);
        for (r, v) in decided {
            let what = if r.detail.is_empty() {
                capitalise(r.trigger.name())
            } else {
                r.detail.clone()
            };
            match v {
                Verdict::Apply(a) => {
                    self.event(
                        Severity::Critical,
                        format!("Failsafe: {what}, {}", a.name()),
                    );
                    self.take_action(a, r.target);
                }
                Verdict::Report { outranked_by } if flying && r.action > Action::Warn => {
                    self.event(
                        Severity::Warning,
                        format!(
                            "Failsafe: {what} ({} wanted, {} in control)",
                            r.action.name(),
                            outranked_by.name()
                        ),
                    );
                }
                Verdict::Report { .. } => self.event(Severity::Warning, what),
            }
        }
    }

    /// Takes action `a`; a Hold holds at `target`, a Land lands under it.
    fn take_action(&mut self, a: Action, target: Option<Vector3<f64>>) {
        match a {
            Action::Warn => {}
            Action::Hold => {
                self.enter(FlightMode::Hold);
                if let Some(p) = target {
                    self.gen.set_target(p);
                }
            }
            Action::Rtl => self.enter(FlightMode::Rtl),
            Action::Land => {
                self.enter(FlightMode::Land);
                if let Some(p) = target {
                    self.gen.set_target_descend(p.xy(), -self.cfg.land_speed);
                }
            }
            Action::Disarm | Action::Terminate => {
                self.do_disarm(&format!("{}: motors off", a.name()));
            }
        }
    }

    /// The offboard-loss request (`COM_OBL_RC_ACT`).
    fn offboard_request(&self) -> Request {
        Request::new(
            Trigger::Offboard,
            Action::from_obl_rc_act(self.cfg.obl_act),
            "",
        )
    }

    /// Offboard setpoints stopped for `COM_OF_LOSS_T` of sim time while in
    /// Offboard (the link also drops the stream after its wall-clock
    /// timeout, which lands in [`Commander::remove_source`]).
    fn offboard_failsafe(&mut self, inp: &Inputs) -> Option<Request> {
        let n = self.sources.offboard.as_ref().map_or(0, |o| o.samples());
        if n != self.obl_seen.0 || self.mode != FlightMode::Offboard {
            self.obl_seen = (n, inp.t);
            self.obl_fired = false;
            return None;
        }
        if self.obl_fired || inp.t - self.obl_seen.1 < self.cfg.of_loss_t {
            return None;
        }
        self.obl_fired = true;
        Some(self.offboard_request())
    }

    /// GPS lost in flight in a mode that needs a position: land, as PX4
    /// does when the position estimate is gone and no pilot can take over
    /// (`COM_POSCTL_NAVL`: land). Height still comes from the barometer, so
    /// the descent is controlled; the horizontal estimate drifts slowly on
    /// the IMU. A returning GPS ends the warning, not the landing, once it
    /// has been back for [`GPS_REGAIN_S`].
    fn gps_failsafe(&mut self, inp: &Inputs) -> Option<Request> {
        if !inp.gps_lost {
            if self.gps_lost {
                let since = *self.gps_back_since.get_or_insert(inp.t);
                if inp.t - since >= GPS_REGAIN_S {
                    self.gps_lost = false;
                    self.gps_back_since = None;
                    self.event(Severity::Info, "GPS regained");
                }
            }
            return None;
        }
        self.gps_back_since = None;
        if self.gps_lost {
            return None;
        }
        self.gps_lost = true;
        let action = if self.mode.info().needs_position {
            Action::Land
        } else {
            Action::Warn
        };
        Some(Request::new(Trigger::Gps, action, ""))
    }

    /// PX4's battery failsafe: a warning below `BAT_LOW_THR`; below
    /// `BAT_CRIT_THR` the `COM_LOW_BAT_ACT` action (2: land, 3: return);
    /// below `BAT_EMERGEN_THR` land (actions 2 and 3). Each level fires once.
    fn battery_failsafe(&mut self, inp: &Inputs) -> Option<Request> {
        let c = self.cfg;
        if inp.battery >= c.bat_any {
            // Level Ok, the lowest: nothing can fire (nearly every step).
            return None;
        }
        let level = if inp.battery < c.bat_emergency {
            BatteryLevel::Emergency
        } else if inp.battery < c.bat_crit {
            BatteryLevel::Critical
        } else if inp.battery < c.bat_low {
            BatteryLevel::Low
        } else {
            BatteryLevel::Ok
        };
        if level <= self.bat_level {
            return None;
        }
        self.bat_level = level;
        let pct = (inp.battery * 100.0).round();
        let action = match (level, c.bat_act) {
            (BatteryLevel::Critical, 2) | (BatteryLevel::Emergency, 2 | 3) => Action::Land,
            (BatteryLevel::Critical, 3) => Action::Rtl,
            _ => Action::Warn,
        };
        let what = match level {
            BatteryLevel::Low => "Low battery",
            BatteryLevel::Critical => "Critical battery",
            BatteryLevel::Emergency => "Emergency battery",
            BatteryLevel::Ok => return None,
        };
        Some(Request::new(
            Trigger::Battery,
            action,
            format!("{what} ({pct}% left)"),
        ))
    }

    /// The battery level the failsafe has reached.
    pub fn battery_level(&self) -> BatteryLevel {
        self.bat_level
    }

    /// True while the GPS-loss failsafe holds (SYS_STATUS, STATUSTEXT).
    pub fn gps_lost(&self) -> bool {
        self.gps_lost
    }

    /// GCS link lost (`NAV_DLL_ACT`); regained is only reported.
    fn link_failsafe(&mut self, inp: &Inputs) -> Option<Request> {
        if inp.link_ok {
            if self.link_lost {
                self.link_lost = false;
                self.event(Severity::Info, "GCS link regained");
            }
            return None;
        }
        if self.link_lost {
            return None;
        }
        self.link_lost = true;
        let action = Action::from_nav_dll_act(self.cfg.dll_act)?;
        Some(Request::new(Trigger::GcsLink, action, ""))
    }

    /// Sets this step's reference, `last_ref` (`None`: motors off); until
    /// then it holds the last step's, which the land detector reads.
    fn armed_step(&mut self, inp: &Inputs, dt: f64) {
        if !self.in_air {
            let stick_liftoff =
                self.mode.info().class == ModeClass::Manual && self.manual.wants_climb(inp.t);
            if stick_liftoff {
                self.manual.restart();
            }
            if self.mode.info().lifts_off || stick_liftoff {
                // The source flies the takeoff.
                self.lift_off(inp.t);
                self.gen
                    .reset(inp.state.pos_enu, Vector3::zeros(), inp.state.euler.z);
            } else {
                // Armed on the ground: idle until a mode lifts off, or disarm.
                let delay = if self.flew {
                    self.cfg.disarm_land
                } else {
                    self.cfg.disarm_prflt
                };
                if delay > 0.0 && inp.t - self.ground_since >= delay {
                    self.do_disarm(if self.flew {
                        "Landed, disarmed"
                    } else {
                        "Disarmed: no takeoff"
                    });
                }
                self.last_ref = None;
                return;
            }
        }
        if inp.t - self.liftoff_t >= LIFTOFF_GRACE_S {
            let s = inp.state;
            let stage = self.land.update(&Observation {
                t: inp.t,
                thrust: inp.thrust,
                vel: s.vel_enu.into(),
                rate: s.omega_flu.into(),
                ref_vz: self.last_ref.as_ref().map_or(0.0, |r| r.vel_enu.z),
                ref_below: self
                    .last_ref
                    .as_ref()
                    .map_or(0.0, |r| s.pos_enu.z - r.pos_enu.z),
            });
            if stage == Stage::Landed {
                self.touch_down(inp);
                self.last_ref = None;
                return;
            }
        }
        self.last_ref = None;
        (self.mode.info().behaviour.step)(self, inp, dt);
    }

    fn lift_off(&mut self, t: f64) {
        self.in_air = true;
        self.flew = true;
        self.liftoff_t = t;
        self.land.reset();
    }

    /// Touchdown: motors off, Hold on the ground, auto-disarm timer running.
    pub(super) fn touch_down(&mut self, inp: &Inputs) {
        self.in_air = false;
        self.ground_since = inp.t;
        self.failsafe.clear();
        self.event(Severity::Info, "Landed");
        if self.mode.info().class == ModeClass::Manual {
            // A pilot lands in Position mode and takes off again in it (PX4).
            self.manual.restart();
        } else {
            self.mode = FlightMode::Hold;
        }
        self.apply_limits();
    }
}

/// "GPS lost" → "GPS lost"; "battery" → "Battery".
fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    /// A point-mass stand-in for the plant: the vehicle follows the reference
    /// exactly and touches the ground at z = 0.
    struct World {
        c: Commander,
        s: QuadState,
        t: f64,
        on_ground: bool,
        link_ok: bool,
        /// Thrust over hover: low while the reference pushes into the ground.
        thrust: f64,
        battery: f64,
        gps_lost: bool,
    }

    impl World {
        fn new() -> Self {
            Self::with(Params::default())
        }
        fn with(p: Params) -> Self {
            Self {
                c: Commander::new(&p, Vector3::zeros()),
                s: QuadState::default(),
                t: 0.0,
                on_ground: true,
                link_ok: true,
                thrust: 0.0,
                battery: 1.0,
                gps_lost: false,
            }
        }
        fn cmd(&mut self, c: Command) -> Result<(), Denied> {
            let s = self.s;
            let inp = Inputs {
                t: self.t,
                state: &s,
                thrust: self.thrust,
                link_ok: self.link_ok,
                nav_ok: true,
                gps_lost: self.gps_lost,
                battery: self.battery,
            };
            self.c.handle(c, &inp)
        }
        /// Plugs an offboard stream in with one sample.
        fn offboard_to(&mut self, p: Vector3<f64>) {
            let mut src = OffboardSource::from_state();
            src.set(crate::flight::source::Setpoint {
                pos: Some(p),
                ..Default::default()
            });
            self.c.set_source(Source::Offboard(src));
        }
        /// Streams position setpoints at 20 Hz for `secs`.
        fn stream(&mut self, p: Vector3<f64>, secs: f64) {
            for _ in 0..(secs / 0.05).round() as usize {
                if let Some(o) = self.c.offboard_mut() {
                    o.set(crate::flight::source::Setpoint {
                        pos: Some(p),
                        ..Default::default()
                    });
                }
                self.run(0.05);
            }
        }
        fn run(&mut self, secs: f64) {
            for _ in 0..(secs / DT) as usize {
                let s = self.s;
                let inp = Inputs {
                    t: self.t,
                    state: &s,
                    thrust: self.thrust,
                    link_ok: self.link_ok,
                    nav_ok: true,
                    gps_lost: self.gps_lost,
                    battery: self.battery,
                };
                self.thrust = 1.0;
                if let Some(r) = self.c.update(&inp, DT) {
                    self.s.pos_enu = r.pos_enu;
                    self.s.vel_enu = r.vel_enu;
                    self.s.euler.z = r.yaw;
                }
                if self.s.pos_enu.z <= 0.0 {
                    // Standing: a reference under the ground unloads the rotors.
                    if self.s.pos_enu.z < 0.0 {
                        self.thrust = 0.1;
                    }
                    self.s.pos_enu.z = 0.0;
                    self.s.vel_enu = Vector3::zeros();
                    self.on_ground = true;
                } else {
                    self.on_ground = false;
                }
                self.t += DT;
            }
        }
    }

    #[test]
    fn arm_takeoff_hold_land_autodisarm() {
        let mut w = World::new();
        // Given a disarmed vehicle, takeoff is refused with a reason when
        // the altitude is out of range, and otherwise only selects Takeoff
        // (PX4: QGC's one-click Takeoff arms after this is accepted)
        let e = w
            .cmd(Command::Takeoff {
                alt_rel: Some(-1.0),
            })
            .unwrap_err();
        assert_eq!(e.kind, DenyKind::Argument);
        w.cmd(Command::Takeoff { alt_rel: None }).unwrap();
        assert_eq!(w.c.mode(), FlightMode::Takeoff);
        assert!(!w.c.armed() && !w.c.in_air());
        w.run(1.0);
        assert_eq!(w.s.pos_enu.z, 0.0, "no takeoff before arming");
        w.cmd(Command::SetMode(FlightMode::Hold)).unwrap();
        // When armed and told to take off (NaN altitude → MIS_TAKEOFF_ALT)
        w.cmd(Command::Arm { force: false }).unwrap();
        assert!(w.c.armed());
        let e = w
            .cmd(Command::Takeoff {
                alt_rel: Some(-3.0),
            })
            .unwrap_err();
        assert_eq!(e.kind, DenyKind::Argument, "{e}");
        w.cmd(Command::Takeoff { alt_rel: None }).unwrap();
        assert_eq!(w.c.mode(), FlightMode::Takeoff);
        assert_eq!(w.c.landed_state(), LandedState::Takeoff);
        w.run(10.0);
        // Then it climbs to 2.5 m and switches to Hold
        assert_eq!(w.c.mode(), FlightMode::Hold);
        assert!((w.s.pos_enu.z - 2.5).abs() < 0.1, "z {}", w.s.pos_enu.z);
        assert_eq!(w.c.landed_state(), LandedState::InAir);
        // Disarming in the air is refused
        assert!(w.cmd(Command::Disarm { force: false }).is_err());
        // Land descends, touches down, and disarms after COM_DISARM_LAND
        w.cmd(Command::Land).unwrap();
        assert_eq!(w.c.landed_state(), LandedState::Landing);
        for _ in 0..100 {
            if !w.c.in_air() {
                break;
            }
            w.run(0.1);
        }
        assert!(!w.c.in_air());
        assert!(w.c.armed(), "still armed right after touchdown");
        w.run(2.5);
        assert!(!w.c.armed());
        let texts: Vec<_> = w.c.take_events().into_iter().map(|e| e.text).collect();
        assert!(texts.iter().any(|t| t == "Landed, disarmed"), "{texts:?}");
    }

    #[test]
    fn a_takeoff_accepted_while_disarmed_flies_its_altitude_on_arming() {
        let mut w = World::new();
        w.cmd(Command::Takeoff { alt_rel: Some(4.0) }).unwrap();
        w.cmd(Command::Arm { force: false }).unwrap();
        assert_eq!(w.c.mode(), FlightMode::Takeoff);
        w.run(10.0);
        assert_eq!(w.c.mode(), FlightMode::Hold);
        assert!((w.s.pos_enu.z - 4.0).abs() < 0.1, "z {}", w.s.pos_enu.z);
    }

    #[test]
    fn rtl_climbs_returns_and_lands_at_home() {
        let mut p = Params::default();
        p.set("RTL_RETURN_ALT", 6.0).unwrap();
        let mut w = World::with(p);
        w.cmd(Command::Arm { force: false }).unwrap();
        w.cmd(Command::Takeoff { alt_rel: Some(3.0) }).unwrap();
        w.run(8.0);
        w.cmd(Command::Goto {
            pos: Some(Vector3::new(10.0, 5.0, 3.0)),
            yaw: None,
            speed: None,
        })
        .unwrap();
        w.run(15.0);
        assert!((w.s.pos_enu - Vector3::new(10.0, 5.0, 3.0)).norm() < 0.1);
        w.cmd(Command::ReturnToLaunch).unwrap();
        let mut max_z: f64 = 0.0;
        for _ in 0..400 {
            w.run(0.1);
            max_z = max_z.max(w.s.pos_enu.z);
        }
        assert!(max_z > 5.9, "climbed to {max_z}");
        assert!(!w.c.armed(), "landed and disarmed");
        assert!(w.s.pos_enu.xy().norm() < 0.3, "at home: {:?}", w.s.pos_enu);
    }

    #[test]
    fn refusals_say_why() {
        let mut w = World::new();
        assert!(w.cmd(Command::Land).is_err());
        assert!(w.cmd(Command::ReturnToLaunch).is_err());
        assert!(w
            .cmd(Command::SetMode(FlightMode::Offboard))
            .unwrap_err()
            .text
            .contains("setpoint"));
        assert!(w.cmd(Command::SetMode(FlightMode::Mission)).is_err());
        // Goto far away or underground is refused even when flying.
        let mut f = World::new();
        f.cmd(Command::Arm { force: false }).unwrap();
        f.cmd(Command::Takeoff { alt_rel: Some(2.0) }).unwrap();
        f.run(5.0);
        for p in [Vector3::new(2e4, 0.0, 2.0), Vector3::new(0.0, 0.0, -5.0)] {
            assert!(f
                .cmd(Command::Goto {
                    pos: Some(p),
                    yaw: None,
                    speed: None
                })
                .is_err());
        }
        assert!(w
            .cmd(Command::Goto {
                pos: None,
                yaw: None,
                speed: None
            })
            .is_err());
        // Land mode is not armable, unless forced
        w.cmd(Command::SetMode(FlightMode::Land)).unwrap();
        assert!(w.cmd(Command::Arm { force: false }).is_err());
        w.cmd(Command::Arm { force: true }).unwrap();
        assert!(w.c.armed());
        w.cmd(Command::Disarm { force: false }).unwrap();
        // A latched fault blocks arming, for FAULT_HOLD_S
        w.c.fault_stop("crashed", w.t);
        let e = w.cmd(Command::Arm { force: false }).unwrap_err();
        assert!(e.text.contains("crashed"));
        w.run(FAULT_HOLD_S + 0.01);
        assert!(w.c.fault().is_none());
        w.cmd(Command::Arm { force: false }).unwrap();
    }

    #[test]
    fn takeoff_mode_then_arm_takes_off_and_preflight_disarm() {
        let mut w = World::new();
        w.cmd(Command::Arm { force: false }).unwrap();
        w.run(10.5);
        assert!(!w.c.armed(), "COM_DISARM_PRFLT disarms an idle vehicle");
        w.cmd(Command::SetMode(FlightMode::Takeoff)).unwrap();
        w.cmd(Command::Arm { force: false }).unwrap();
        w.run(8.0);
        assert!(w.s.pos_enu.z > 2.3);
        assert_eq!(w.c.mode(), FlightMode::Hold);
    }

    #[test]
    fn link_loss_triggers_the_configured_action() {
        let mut p = Params::default();
        p.set("NAV_DLL_ACT", 3.0).unwrap();
        let mut w = World::with(p);
        w.cmd(Command::Arm { force: false }).unwrap();
        w.cmd(Command::Takeoff { alt_rel: Some(2.0) }).unwrap();
        w.run(6.0);
        w.link_ok = false;
        w.run(0.01);
        assert_eq!(w.c.mode(), FlightMode::Land);
        w.link_ok = true;
        w.run(10.0);
        assert!(!w.c.in_air());
    }

    #[test]
    fn offboard_source_flies_and_loss_falls_back_to_hold() {
        let mut w = World::new();
        w.cmd(Command::Arm { force: false }).unwrap();
        w.cmd(Command::Takeoff { alt_rel: Some(2.0) }).unwrap();
        w.run(6.0);
        w.offboard_to(Vector3::new(3.0, 0.0, 4.0));
        w.cmd(Command::SetMode(FlightMode::Offboard)).unwrap();
        w.stream(Vector3::new(3.0, 0.0, 4.0), 10.0);
        assert!((w.s.pos_enu - Vector3::new(3.0, 0.0, 4.0)).norm() < 0.05);
        assert_eq!(
            w.c.mode(),
            FlightMode::Offboard,
            "a live stream keeps Offboard"
        );
        w.c.remove_source(SourceKind::Offboard);
        assert_eq!(w.c.mode(), FlightMode::Hold);
        let texts: Vec<_> = w.c.take_events().into_iter().map(|e| e.text).collect();
        assert!(
            texts.contains(&"Failsafe: Offboard setpoints lost, Hold".to_string()),
            "{texts:?}"
        );
    }

    #[test]
    fn offboard_loss_fires_com_obl_rc_act_after_com_of_loss_t_of_sim_time() {
        for (act, mode) in [
            (0.0, FlightMode::Hold),
            (3.0, FlightMode::Rtl),
            (4.0, FlightMode::Land),
        ] {
            let mut p = Params::default();
            p.set("COM_OBL_RC_ACT", act).unwrap();
            let mut w = World::with(p);
            w.cmd(Command::Arm { force: false }).unwrap();
            w.cmd(Command::Takeoff { alt_rel: Some(2.0) }).unwrap();
            w.run(6.0);
            w.offboard_to(Vector3::new(1.0, 0.0, 3.0));
            w.cmd(Command::SetMode(FlightMode::Offboard)).unwrap();
            w.stream(Vector3::new(1.0, 0.0, 3.0), 3.0);
            // The stream stops (its last sample came 0.05 s ago): Offboard
            // for COM_OF_LOSS_T (1 s) after it, then the action.
            let stop = w.t - 0.05;
            let mut fired = None;
            for _ in 0..2000 {
                w.run(0.001);
                if w.c.mode() != FlightMode::Offboard {
                    fired = Some(w.t - stop);
                    break;
                }
            }
            let dt = fired.expect("the failsafe fired");
            assert!((1.0..1.0 + 0.01).contains(&dt), "act {act}: after {dt} s");
            assert_eq!(w.c.mode(), mode, "act {act}");
            assert_eq!(w.c.failsafe().map(|f| f.0), Some(Trigger::Offboard));
            let texts: Vec<_> = w.c.take_events().into_iter().map(|e| e.text).collect();
            let want = format!("Failsafe: Offboard setpoints lost, {}", mode.name());
            assert!(texts.contains(&want), "{texts:?}");
        }
    }

    #[test]
    fn a_vehicle_set_down_by_offboard_setpoints_is_detected_landed_and_disarms() {
        let mut w = World::new();
        w.cmd(Command::Arm { force: false }).unwrap();
        w.cmd(Command::Takeoff { alt_rel: Some(2.0) }).unwrap();
        w.run(6.0);
        w.offboard_to(Vector3::new(0.0, 0.0, 2.0));
        w.cmd(Command::SetMode(FlightMode::Offboard)).unwrap();
        // Setpoint half a metre under the ground, as a script landing on
        // position setpoints does.
        let mut down = None;
        let mut landed_at = None;
        for k in 0..200 {
            w.stream(Vector3::new(0.0, 0.0, -0.5), 0.05);
            if down.is_none() && w.s.pos_enu.z <= 0.0 {
                down = Some(w.t);
            }
            if w.c.landed_state() == LandedState::OnGround {
                landed_at = Some(w.t);
                break;
            }
            assert!(k < 199, "never detected as landed");
        }
        let dt = landed_at.unwrap() - down.unwrap();
        // The three stages of LNDMC_TRIG_TIME (1 s) after standing still.
        assert!((0.95..1.2).contains(&dt), "landed {dt} s after touchdown");
        assert!(w.c.armed());
        w.stream(Vector3::new(0.0, 0.0, -0.5), 2.1);
        assert!(!w.c.armed(), "COM_DISARM_LAND disarms");
    }

    #[test]
    fn simultaneous_failsafes_the_most_severe_wins_and_all_are_reported() {
        let mut p = Params::default();
        p.set("NAV_DLL_ACT", 1.0).unwrap();
        p.set("COM_LOW_BAT_ACT", 3.0).unwrap();
        let mut w = World::with(p);
        w.cmd(Command::Arm { force: false }).unwrap();
        w.cmd(Command::Takeoff { alt_rel: Some(2.0) }).unwrap();
        w.run(6.0);
        // Link loss (hold) and critical battery (return) in the same step.
        w.link_ok = false;
        w.battery = 0.06;
        w.run(0.001);
        assert_eq!(w.c.mode(), FlightMode::Rtl);
        let texts: Vec<_> = w.c.take_events().into_iter().map(|e| e.text).collect();
        assert!(
            texts
                .iter()
                .any(|t| t == "Failsafe: Critical battery (6% left), Return"),
            "{texts:?}"
        );
        assert!(
            texts
                .iter()
                .any(|t| t == "Failsafe: GCS link lost (Hold wanted, Return in control)"),
            "{texts:?}"
        );
        // The GPS goes later: land outranks the return.
        w.gps_lost = true;
        w.run(0.001);
        assert_eq!(w.c.mode(), FlightMode::Land);
        assert_eq!(w.c.failsafe(), Some((Trigger::Gps, Action::Land)));
    }

    /// Takeoff to 2 m, then land: a real mission through the real executor.
    fn up_down() -> crate::mission::Mission {
        use crate::math::geo::Geodetic;
        use crate::mission::{cmd, frame, validate, MissionItem};
        let mut t = MissionItem::new(0, frame::GLOBAL_RELATIVE_ALT, cmd::NAV_TAKEOFF);
        t.z = 2.0;
        let l = MissionItem::new(1, frame::GLOBAL_RELATIVE_ALT, cmd::NAV_LAND);
        validate(&[t, l], Geodetic::new(46.5191, 6.5668, 400.0)).unwrap()
    }

    #[test]
    fn mission_source_flies_lands_and_is_reachable_for_the_server() {
        let mut w = World::new();
        let src = MissionSource::new(up_down(), &Params::default());
        w.c.set_source(Source::Mission(src));
        // QGC's Start Mission: mode first, then arm.
        w.cmd(Command::SetMode(FlightMode::Mission)).unwrap();
        w.cmd(Command::Arm { force: false }).unwrap();
        let mut top: f64 = 0.0;
        for _ in 0..40 {
            w.run(0.1);
            top = top.max(w.s.pos_enu.z);
        }
        assert!((top - 2.0).abs() < 0.05, "climbed to {top} m");
        // The server reaches the executor through a typed accessor.
        assert_eq!(w.c.mission().map(|m| m.exec.current_seq()), Some(1));
        for _ in 0..300 {
            if !w.c.armed() {
                break;
            }
            w.run(0.1);
        }
        assert!(!w.c.in_air());
        assert!(!w.c.armed(), "auto-disarmed after the mission landed");
        assert!(w.c.mission().unwrap().exec.is_complete());
    }

    #[test]
    fn position_mode_interrupts_a_goto_smoothly_then_hold_keeps_the_point() {
        let mut w = World::new();
        w.cmd(Command::Arm { force: false }).unwrap();
        w.cmd(Command::Takeoff { alt_rel: Some(3.0) }).unwrap();
        w.run(8.0);
        w.cmd(Command::Goto {
            pos: Some(Vector3::new(50.0, 0.0, 3.0)),
            yaw: None,
            speed: None,
        })
        .unwrap();
        w.run(6.0);
        let v_before = w.s.vel_enu;
        assert!(v_before.x > 1.5, "cruising: {v_before}");
        w.cmd(Command::SetMode(FlightMode::Position)).unwrap();
        let x_switch = w.s.pos_enu.x;
        w.run(0.001);
        assert!((w.s.vel_enu - v_before).norm() < 0.01, "no velocity step");
        w.run(8.0);
        assert!(w.s.vel_enu.norm() < 0.01);
        let stop = w.s.pos_enu;
        // Braked on the tracker's braking curve (v²/(2 · BRAKE_FRAC · MPC_ACC_HOR)
        // = v²/a) plus the jerk-limited onset, well short of the goto target.
        let a = Params::default().get("MPC_ACC_HOR");
        let bound = v_before.norm().powi(2) / a + 2.0;
        assert!(
            stop.x > x_switch && stop.x < x_switch + bound && stop.x < 45.0,
            "{stop} (switched at {x_switch}, bound {bound})"
        );
        w.cmd(Command::SetMode(FlightMode::Hold)).unwrap();
        w.run(5.0);
        assert!((w.s.pos_enu - stop).norm() < 1e-3);
        assert_eq!(w.c.mode(), FlightMode::Hold);
        assert_eq!(w.c.landed_state(), LandedState::InAir);
    }
}
