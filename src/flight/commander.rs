//! The commander: arming, PX4-style flight modes, auto-disarm and the GCS
//! link-loss failsafe. Pure: the caller passes sim time, the measured state
//! and the ground-contact flag each physics step; the commander answers with
//! the reference to fly (`None` = motors off) and never reads a clock.
//!
//! Modes (PX4 names): Hold (AUTO.LOITER), Position (hold in place without
//! sticks), Takeoff, Land, RTL (climb to `RTL_RETURN_ALT` above home, fly
//! home at `MPC_XY_CRUISE`, land), Mission, Offboard and Orbit. Those three
//! take their targets from a [`SetpointSource`] plugged in by the mission
//! server, the offboard stream and DO_ORBIT; without one, switching to them
//! is refused.
//!
//! Every target goes through [`SetpointGen`], so the controller gets a
//! continuous position/velocity/acceleration reference. World ENU, SI units.

use nalgebra::{Vector2, Vector3};

use super::setpoint::{Limits, SetpointGen};
use crate::math::tilt;
use crate::msg::{QuadState, Reference};
use crate::params::Params;

/// PX4 flight modes the vehicle offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FlightMode {
    Hold,
    Position,
    Takeoff,
    Land,
    Rtl,
    Mission,
    Offboard,
    /// DO_ORBIT: circling a point (PX4's POSCTL.ORBIT).
    Orbit,
}

impl FlightMode {
    pub const ALL: [FlightMode; 8] = [
        FlightMode::Position,
        FlightMode::Hold,
        FlightMode::Takeoff,
        FlightMode::Land,
        FlightMode::Rtl,
        FlightMode::Mission,
        FlightMode::Offboard,
        FlightMode::Orbit,
    ];

    /// Human name as QGC and PX4 print it.
    pub fn name(&self) -> &'static str {
        match self {
            FlightMode::Hold => "Hold",
            FlightMode::Position => "Position",
            FlightMode::Takeoff => "Takeoff",
            FlightMode::Land => "Land",
            FlightMode::Rtl => "Return",
            FlightMode::Mission => "Mission",
            FlightMode::Offboard => "Offboard",
            FlightMode::Orbit => "Orbit",
        }
    }
}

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

/// What an external setpoint source (mission executor, offboard stream) wants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SourceTarget {
    /// Fly to this ENU position through the setpoint generator.
    Position {
        pos: Vector3<f64>,
        yaw: Option<f64>,
        speed: Option<f64>,
    },
    /// Track this reference as it is (the source makes it smooth itself).
    Reference(Reference),
    /// Hand over to Land.
    Land,
    /// Hand over to RTL.
    Rtl,
    /// Done or no valid setpoint: the commander holds position.
    Hold,
    /// The source has put the vehicle on the ground: motors off, then
    /// auto-disarm after `COM_DISARM_LAND`.
    Landed,
}

/// A source of targets for Mission or Offboard, polled every physics step.
///
/// The mission server keeps its executor here and reaches it again through
/// [`Commander::mission_source_mut`] and [`SetpointSource::as_any_mut`]
/// (progress for MISSION_CURRENT, set-current, pause), so the commander
/// needs to know nothing about missions.
pub trait SetpointSource: Send {
    /// The target at sim time `t` after a step of `dt` (s), given the
    /// measured state.
    fn target(&mut self, t: f64, dt: f64, state: &QuadState) -> SourceTarget;
    /// For downcasting to the concrete source.
    fn as_any_mut(&mut self) -> &mut dyn std::any::Any;
}

/// Per-step inputs of the commander.
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    /// Simulation time, s.
    pub t: f64,
    /// Measured state (what the autopilot knows).
    pub state: &'a QuadState,
    /// Ground contact (the landing detector of a simulated vehicle).
    pub on_ground: bool,
    /// False once no GCS heartbeat arrived for `COM_DL_LOSS_T` (wall clock,
    /// judged by the daemon).
    pub link_ok: bool,
}

/// Flight-stack parameters, read once per change.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Config {
    takeoff_alt: f64,
    cruise: f64,
    vel_max: f64,
    vel_up: f64,
    vel_down: f64,
    acc_hor: f64,
    acc_vert: f64,
    jerk: f64,
    yaw_rate: f64,
    land_speed: f64,
    rtl_alt: f64,
    acc_rad: f64,
    dll_act: u8,
    disarm_land: f64,
    disarm_prflt: f64,
}

impl Config {
    fn from_params(p: &Params) -> Self {
        Self {
            takeoff_alt: p.get("MIS_TAKEOFF_ALT"),
            cruise: p.get("MPC_XY_CRUISE"),
            vel_max: p.get("MPC_XY_VEL_MAX"),
            vel_up: p.get("MPC_Z_VEL_MAX_UP"),
            vel_down: p.get("MPC_Z_VEL_MAX_DN"),
            acc_hor: p.get("MPC_ACC_HOR"),
            acc_vert: p.get("MPC_ACC_VERT"),
            jerk: p.get("MPC_JERK_AUTO"),
            yaw_rate: p.get("MPC_YAWRAUTO_MAX").to_radians(),
            land_speed: p.get("MPC_LAND_SPEED"),
            rtl_alt: p.get("RTL_RETURN_ALT"),
            acc_rad: p.get("NAV_ACC_RAD"),
            dll_act: p.get("NAV_DLL_ACT") as u8,
            disarm_land: p.get("COM_DISARM_LAND"),
            disarm_prflt: p.get("COM_DISARM_PRFLT"),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RtlPhase {
    Climb,
    Return,
    Descend,
}

/// Tilt above which arming is refused, rad (a vehicle on its side).
const ARM_TILT_MAX: f64 = 0.35;
/// Takeoff is complete within this height of the target, m.
const TAKEOFF_TOL: f64 = 0.15;
/// How long a plant fault stays latched (reported, arming refused), s of
/// sim time: long enough for every client to see it, short enough that the
/// simulation can be flown again without a restart.
pub const FAULT_HOLD_S: f64 = 10.0;
/// Farthest goto target accepted, m from home (a typo in a coordinate
/// should not send the vehicle across the country).
const GOTO_MAX_M: f64 = 10_000.0;
/// Largest takeoff height accepted, m.
const TAKEOFF_MAX: f64 = 1000.0;

/// Arming, modes and failsafes.
pub struct Commander {
    cfg: Config,
    armed: bool,
    mode: FlightMode,
    in_air: bool,
    gen: SetpointGen,
    home: Vector3<f64>,
    rtl: RtlPhase,
    /// Sim time since which the armed vehicle stands on the ground.
    ground_since: f64,
    /// True once the vehicle has flown since arming (selects the disarm delay).
    flew: bool,
    speed_override: Option<f64>,
    goto_speed: Option<f64>,
    takeoff_target: Vector3<f64>,
    mission: Option<Box<dyn SetpointSource>>,
    offboard: Option<Box<dyn SetpointSource>>,
    orbit: Option<Box<dyn SetpointSource>>,
    link_lost: bool,
    /// Latched fault and the sim time it happened.
    fault: Option<(String, f64)>,
    last_ref: Option<Reference>,
    events: Vec<Event>,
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
            gen: SetpointGen::new(home, 0.0, Limits::default()),
            home,
            rtl: RtlPhase::Climb,
            ground_since: 0.0,
            flew: false,
            speed_override: None,
            goto_speed: None,
            takeoff_target: home,
            mission: None,
            offboard: None,
            orbit: None,
            link_lost: false,
            fault: None,
            last_ref: None,
            events: Vec::new(),
        };
        c.apply_limits();
        c
    }

    /// Re-reads the flight-stack parameters (live PARAM_SET).
    pub fn apply_params(&mut self, p: &Params) {
        self.cfg = Config::from_params(p);
        self.apply_limits();
    }

    fn cruise(&self) -> f64 {
        self.goto_speed
            .or(self.speed_override)
            .unwrap_or(self.cfg.cruise)
            .min(self.cfg.vel_max)
    }

    fn apply_limits(&mut self) {
        let c = self.cfg;
        let down = if self.mode == FlightMode::Land
            || (self.mode == FlightMode::Rtl && self.rtl == RtlPhase::Descend)
        {
            c.land_speed.min(c.vel_down.max(c.land_speed))
        } else {
            c.vel_down
        };
        self.gen.limits = Limits {
            vel_xy: self.cruise(),
            vel_up: c.vel_up,
            vel_down: down,
            acc_xy: c.acc_hor,
            acc_z: c.acc_vert,
            jerk: c.jerk,
            yaw_rate: c.yaw_rate,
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

    pub fn landed_state(&self) -> LandedState {
        if !self.in_air {
            LandedState::OnGround
        } else if self.mode == FlightMode::Takeoff {
            LandedState::Takeoff
        } else if self.mode == FlightMode::Land
            || (self.mode == FlightMode::Rtl && self.rtl == RtlPhase::Descend)
        {
            LandedState::Landing
        } else {
            LandedState::InAir
        }
    }

    /// Events since the last call (STATUSTEXT material).
    pub fn take_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    fn event(&mut self, severity: Severity, text: impl Into<String>) {
        self.events.push(Event {
            severity,
            text: text.into(),
        });
    }

    /// Plugs in (or removes) the mission executor.
    pub fn set_mission_source(&mut self, src: Option<Box<dyn SetpointSource>>) {
        self.mission = src;
        if self.mission.is_none() && self.mode == FlightMode::Mission {
            self.enter(FlightMode::Hold);
        }
    }

    /// Plugs in (or removes) the offboard setpoint stream. Removing it while
    /// in Offboard falls back to Hold (the stream stopped).
    pub fn set_offboard_source(&mut self, src: Option<Box<dyn SetpointSource>>) {
        self.offboard = src;
        if self.offboard.is_none() && self.mode == FlightMode::Offboard {
            self.event(Severity::Warning, "Offboard setpoints lost, holding");
            self.enter(FlightMode::Hold);
        }
    }

    /// Plugs in (or removes) the orbit of a DO_ORBIT. Removing it while
    /// orbiting holds.
    pub fn set_orbit_source(&mut self, src: Option<Box<dyn SetpointSource>>) {
        self.orbit = src;
        if self.orbit.is_none() && self.mode == FlightMode::Orbit {
            self.enter(FlightMode::Hold);
        }
    }

    /// The plugged-in orbit, if any.
    pub fn orbit_source_mut(&mut self) -> Option<&mut (dyn SetpointSource + 'static)> {
        self.orbit.as_deref_mut()
    }

    pub fn has_offboard_source(&self) -> bool {
        self.offboard.is_some()
    }

    /// The plugged-in mission executor, if any.
    pub fn mission_source_mut(&mut self) -> Option<&mut (dyn SetpointSource + 'static)> {
        self.mission.as_deref_mut()
    }

    /// The plugged-in offboard stream, if any.
    pub fn offboard_source_mut(&mut self) -> Option<&mut (dyn SetpointSource + 'static)> {
        self.offboard.as_deref_mut()
    }

    /// Why arming would be refused now (`Ok` = armable; SYS_STATUS PREARM_CHECK).
    pub fn prearm(&self, inp: &Inputs) -> Result<(), Denied> {
        if let Some((f, _)) = &self.fault {
            return deny(format!("arming denied: {f}"));
        }
        if !inp.on_ground {
            return deny("arming denied: not landed");
        }
        if tilt(&inp.state.euler) > ARM_TILT_MAX {
            return deny("arming denied: vehicle tilted");
        }
        match self.mode {
            FlightMode::Land | FlightMode::Rtl | FlightMode::Orbit => deny(format!(
                "arming denied: {} mode is not armable",
                self.mode.name()
            )),
            FlightMode::Mission if self.mission.is_none() => {
                deny("arming denied: no mission uploaded")
            }
            FlightMode::Offboard if self.offboard.is_none() => {
                deny("arming denied: no offboard setpoints")
            }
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
        self.in_air = !inp.on_ground;
        self.flew = self.in_air;
        self.fault = None;
        self.ground_since = inp.t;
        if !self.in_air {
            self.home = inp.state.pos_enu;
        }
        self.gen
            .reset(inp.state.pos_enu, inp.state.vel_enu, inp.state.euler.z);
        self.event(Severity::Info, "Armed");
        if self.mode == FlightMode::Takeoff {
            self.start_takeoff(self.cfg.takeoff_alt, inp);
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
        self.last_ref = None;
        if matches!(
            self.mode,
            FlightMode::Takeoff | FlightMode::Land | FlightMode::Rtl
        ) {
            self.mode = FlightMode::Hold;
        }
        self.event(Severity::Info, why);
    }

    fn takeoff(&mut self, alt_rel: Option<f64>, inp: &Inputs) -> Result<(), Denied> {
        if !self.armed {
            return deny("takeoff denied: not armed");
        }
        if self.in_air {
            return deny("takeoff denied: already flying");
        }
        let alt = alt_rel.unwrap_or(self.cfg.takeoff_alt);
        if !(alt.is_finite() && alt > 0.0 && alt <= TAKEOFF_MAX) {
            return deny_arg(format!("takeoff denied: altitude {alt:.1} m out of range"));
        }
        self.start_takeoff(alt, inp);
        Ok(())
    }

    fn start_takeoff(&mut self, alt: f64, inp: &Inputs) {
        self.mode = FlightMode::Takeoff;
        self.in_air = true;
        self.flew = true;
        let p = inp.state.pos_enu;
        self.gen.reset(p, Vector3::zeros(), inp.state.euler.z);
        self.takeoff_target = Vector3::new(p.x, p.y, self.home.z + alt);
        self.apply_limits();
        self.gen.set_target(self.takeoff_target);
        self.event(Severity::Info, format!("Taking off to {alt:.1} m"));
    }

    fn set_mode(&mut self, m: FlightMode, inp: &Inputs) -> Result<(), Denied> {
        match m {
            FlightMode::Offboard if self.offboard.is_none() => {
                return deny("Offboard denied: no setpoint stream")
            }
            FlightMode::Mission if self.mission.is_none() => {
                return deny("Mission denied: no mission uploaded")
            }
            FlightMode::Orbit if self.orbit.is_none() => {
                return deny("Orbit denied: no orbit commanded (use DO_ORBIT)")
            }
            FlightMode::Orbit if !(self.armed && self.in_air) => {
                return deny("Orbit denied: not flying")
            }
            FlightMode::Takeoff if self.armed && self.in_air && self.mode != m => {
                return deny("Takeoff denied: already flying")
            }
            _ => {}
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

    /// Switches mode and sets the generator up for it.
    fn enter(&mut self, m: FlightMode) {
        let was = self.mode;
        self.mode = m;
        self.goto_speed = None;
        self.rtl = RtlPhase::Climb;
        self.apply_limits();
        if !self.in_air {
            return;
        }
        match m {
            FlightMode::Hold | FlightMode::Position => {
                let sp = self.gen.stop_point();
                self.gen.set_target(sp);
            }
            FlightMode::Land => {
                let sp = self.gen.stop_point();
                self.gen
                    .set_target_descend(Vector2::new(sp.x, sp.y), -self.cfg.land_speed);
            }
            FlightMode::Rtl => {
                let sp = self.gen.stop_point();
                let z = sp.z.max(self.home.z + self.cfg.rtl_alt);
                self.gen.set_target(Vector3::new(sp.x, sp.y, z));
            }
            _ => {}
        }
        if was != m {
            self.event(Severity::Info, format!("Mode: {}", m.name()));
        }
    }

    /// One physics step of `dt` seconds: mode logic, failsafes, and the
    /// reference to fly (`None` = motors off).
    pub fn update(&mut self, inp: &Inputs, dt: f64) -> Option<Reference> {
        if let Some((_, t)) = &self.fault {
            if !self.armed && inp.t - t >= FAULT_HOLD_S {
                self.fault = None;
                self.event(
                    Severity::Notice,
                    "Vehicle reset after the fault: ready to arm",
                );
            }
        }
        self.link_failsafe(inp);
        let r = if self.armed {
            self.armed_step(inp, dt)
        } else {
            None
        };
        self.last_ref = r;
        r
    }

    fn link_failsafe(&mut self, inp: &Inputs) {
        if inp.link_ok {
            if self.link_lost {
                self.link_lost = false;
                self.event(Severity::Info, "GCS link regained");
            }
            return;
        }
        if self.link_lost {
            return;
        }
        self.link_lost = true;
        if !(self.armed && self.in_air) {
            return;
        }
        let action = match self.cfg.dll_act {
            1 => FlightMode::Hold,
            2 => FlightMode::Rtl,
            3 => FlightMode::Land,
            _ => return,
        };
        self.event(
            Severity::Warning,
            format!("Failsafe: GCS link lost, {}", action.name()),
        );
        self.enter(action);
    }

    fn armed_step(&mut self, inp: &Inputs, dt: f64) -> Option<Reference> {
        if !self.in_air {
            // Armed on the ground: idle until a mode lifts off, or disarm.
            match self.mode {
                FlightMode::Mission | FlightMode::Offboard => {
                    self.in_air = true;
                    self.flew = true;
                    self.gen
                        .reset(inp.state.pos_enu, Vector3::zeros(), inp.state.euler.z);
                }
                _ => {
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
                    return None;
                }
            }
        }
        match self.mode {
            FlightMode::Takeoff => {
                let r = self.gen.step(dt);
                if self.gen.settled(0.05)
                    && (inp.state.pos_enu.z - self.takeoff_target.z).abs() < TAKEOFF_TOL
                {
                    self.event(Severity::Info, "Takeoff complete");
                    self.enter(FlightMode::Hold);
                    // Hold at the takeoff altitude itself, not at the point
                    // where the reference was declared close enough.
                    self.gen.set_target(self.takeoff_target);
                }
                Some(r)
            }
            FlightMode::Hold | FlightMode::Position => Some(self.gen.step(dt)),
            FlightMode::Land => self.landing_step(inp, dt),
            FlightMode::Rtl => match self.rtl {
                RtlPhase::Climb => {
                    let r = self.gen.step(dt);
                    if self.gen.settled(0.2) {
                        self.rtl = RtlPhase::Return;
                        let z = self.gen.target().z;
                        self.gen
                            .set_target(Vector3::new(self.home.x, self.home.y, z));
                    }
                    Some(r)
                }
                RtlPhase::Return => {
                    let r = self.gen.step(dt);
                    let e = self.gen.pos() - self.gen.target();
                    if (e.x * e.x + e.y * e.y).sqrt() < self.cfg.acc_rad
                        && self.gen.vel().norm() < 0.2
                    {
                        self.rtl = RtlPhase::Descend;
                        self.apply_limits();
                        self.gen.set_target_descend(
                            Vector2::new(self.home.x, self.home.y),
                            -self.cfg.land_speed,
                        );
                        self.event(Severity::Info, "RTL: landing at home");
                    }
                    Some(r)
                }
                RtlPhase::Descend => self.landing_step(inp, dt),
            },
            FlightMode::Mission | FlightMode::Offboard | FlightMode::Orbit => {
                let src = match self.mode {
                    FlightMode::Mission => self.mission.as_mut(),
                    FlightMode::Offboard => self.offboard.as_mut(),
                    _ => self.orbit.as_mut(),
                };
                let target = match src {
                    Some(s) => s.target(inp.t, dt, inp.state),
                    None => SourceTarget::Hold,
                };
                match target {
                    SourceTarget::Position { pos, yaw, speed } => {
                        if self.goto_speed != speed {
                            self.goto_speed = speed;
                            self.apply_limits();
                        }
                        if self.gen.target() != pos {
                            self.gen.set_target(pos);
                        }
                        if let Some(y) = yaw {
                            self.gen.set_target_yaw(y);
                        }
                        Some(self.gen.step(dt))
                    }
                    SourceTarget::Reference(r) => {
                        // Keep the generator on the reference so that a later
                        // hand-over to Hold starts from where the vehicle is.
                        self.gen.reset(r.pos_enu, r.vel_enu, r.yaw);
                        Some(r)
                    }
                    SourceTarget::Land => {
                        self.enter(FlightMode::Land);
                        Some(self.gen.step(dt))
                    }
                    SourceTarget::Rtl => {
                        self.enter(FlightMode::Rtl);
                        Some(self.gen.step(dt))
                    }
                    SourceTarget::Hold => {
                        self.enter(FlightMode::Hold);
                        Some(self.gen.step(dt))
                    }
                    SourceTarget::Landed => {
                        self.in_air = false;
                        self.ground_since = inp.t;
                        self.event(Severity::Info, "Landed");
                        self.mode = FlightMode::Hold;
                        self.apply_limits();
                        None
                    }
                }
            }
        }
    }

    fn landing_step(&mut self, inp: &Inputs, dt: f64) -> Option<Reference> {
        if inp.on_ground {
            self.in_air = false;
            self.ground_since = inp.t;
            self.event(Severity::Info, "Landed");
            self.mode = FlightMode::Hold;
            self.apply_limits();
            return None;
        }
        Some(self.gen.step(dt))
    }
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
            }
        }
        fn cmd(&mut self, c: Command) -> Result<(), Denied> {
            let s = self.s;
            let inp = Inputs {
                t: self.t,
                state: &s,
                on_ground: self.on_ground,
                link_ok: self.link_ok,
            };
            self.c.handle(c, &inp)
        }
        fn run(&mut self, secs: f64) {
            for _ in 0..(secs / DT) as usize {
                let s = self.s;
                let inp = Inputs {
                    t: self.t,
                    state: &s,
                    on_ground: self.on_ground,
                    link_ok: self.link_ok,
                };
                if let Some(r) = self.c.update(&inp, DT) {
                    self.s.pos_enu = r.pos_enu;
                    self.s.vel_enu = r.vel_enu;
                    self.s.euler.z = r.yaw;
                }
                if self.s.pos_enu.z <= 0.0 {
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
        // Given a disarmed vehicle, takeoff is refused with a reason
        let e = w.cmd(Command::Takeoff { alt_rel: None }).unwrap_err();
        assert!(e.text.contains("not armed"), "{e}");
        assert_eq!(e.kind, DenyKind::State);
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

    struct Fixed(Vector3<f64>);
    impl SetpointSource for Fixed {
        fn as_any_mut(&mut self) -> &mut dyn std::any::Any {
            self
        }
        fn target(&mut self, _t: f64, _dt: f64, _s: &QuadState) -> SourceTarget {
            SourceTarget::Position {
                pos: self.0,
                yaw: None,
                speed: None,
            }
        }
    }

    #[test]
    fn offboard_source_flies_and_loss_falls_back_to_hold() {
        let mut w = World::new();
        w.cmd(Command::Arm { force: false }).unwrap();
        w.cmd(Command::Takeoff { alt_rel: Some(2.0) }).unwrap();
        w.run(6.0);
        w.c.set_offboard_source(Some(Box::new(Fixed(Vector3::new(3.0, 0.0, 4.0)))));
        w.cmd(Command::SetMode(FlightMode::Offboard)).unwrap();
        w.run(10.0);
        assert!((w.s.pos_enu - Vector3::new(3.0, 0.0, 4.0)).norm() < 0.05);
        w.c.set_offboard_source(None);
        assert_eq!(w.c.mode(), FlightMode::Hold);
    }

    /// A mission stand-in: climbs to 2 m, comes back down, reports Landed.
    struct UpDown {
        steps: u32,
    }
    impl SetpointSource for UpDown {
        fn as_any_mut(&mut self) -> &mut dyn std::any::Any {
            self
        }
        fn target(&mut self, _t: f64, _dt: f64, s: &QuadState) -> SourceTarget {
            self.steps += 1;
            match self.steps {
                0..=5000 => SourceTarget::Position {
                    pos: Vector3::new(0.0, 0.0, 2.0),
                    yaw: None,
                    speed: None,
                },
                _ if s.pos_enu.z > 0.0 => SourceTarget::Position {
                    pos: Vector3::new(0.0, 0.0, -1.0),
                    yaw: None,
                    speed: None,
                },
                _ => SourceTarget::Landed,
            }
        }
    }

    #[test]
    fn mission_source_flies_lands_and_is_reachable_for_the_server() {
        let mut w = World::new();
        w.c.set_mission_source(Some(Box::new(UpDown { steps: 0 })));
        // QGC's Start Mission: mode first, then arm.
        w.cmd(Command::SetMode(FlightMode::Mission)).unwrap();
        w.cmd(Command::Arm { force: false }).unwrap();
        w.run(4.0);
        assert!(w.s.pos_enu.z > 1.5, "{}", w.s.pos_enu.z);
        let steps =
            w.c.mission_source_mut()
                .and_then(|s| s.as_any_mut().downcast_mut::<UpDown>())
                .map(|u| u.steps);
        assert_eq!(steps, Some(4000));
        w.run(10.0);
        assert!(!w.c.in_air());
        assert!(!w.c.armed(), "auto-disarmed after the mission landed");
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
        // Braked within a few metres, well short of the goto target.
        assert!(stop.x > x_switch && stop.x < x_switch + 4.0, "{stop}");
        w.cmd(Command::SetMode(FlightMode::Hold)).unwrap();
        w.run(5.0);
        assert!((w.s.pos_enu - stop).norm() < 1e-3);
        assert_eq!(w.c.mode(), FlightMode::Hold);
        assert_eq!(w.c.landed_state(), LandedState::InAir);
    }
}
