//! The mission executor: a validated [`Mission`] in, one smooth
//! [`Reference`] per step out, plus the events the MAVLink layer reports
//! (MISSION_CURRENT on change, MISSION_ITEM_REACHED, STATUSTEXT, mission
//! complete) and a disarm request after a landing. Pure: no sockets, no
//! clock; the caller passes the time step and the vehicle's state estimate.
//!
//! Items (common.xml MAV_CMD, flown as a multicopter):
//! - NAV_WAYPOINT: fly straight to the point, stop, wait until within the
//!   acceptance radius (p2, or NAV_ACC_RAD), hold p1 s. Yaw p4 (NED
//!   heading, deg) or, when NaN, face the direction of travel.
//! - NAV_TAKEOFF: climb vertically to the altitude (MIS_TAKEOFF_ALT if 0).
//! - NAV_LAND: fly to the point (if given) at the current altitude, descend
//!   at MPC_LAND_SPEED until landed (low, still, for [`LAND_DETECT_S`]).
//! - NAV_RETURN_TO_LAUNCH: climb to RTL_RETURN_ALT if lower, fly to the
//!   nearest of home and the rally points (as RTL mode does), land there.
//! - NAV_LOITER_UNLIM / NAV_LOITER_TIME: hover at the point (the radius of
//!   a fixed-wing loiter does not apply), forever / p1 s.
//! - NAV_LOITER_TURNS: a circle of radius |p3| (p3 > 0 clockwise seen from
//!   above), p1 turns. The vehicle flies to the nearest point of the circle
//!   (ahead of its heading when at the centre), waits until it has settled
//!   there ([`CIRCLE_ENTRY_TOL_M`], at most [`CIRCLE_ENTRY_WAIT_S`]), then
//!   leaves tangentially with the angular rate ramped up to the mission
//!   speed ([`crate::trajectory::circle`]) and stops where it entered. p2 (heading
//!   required) and p4 (exit track) concern fixed wings and are ignored.
//! - DO_CHANGE_SPEED: p1 type (0/1 horizontal, 2 climb, 3 descent), p2 m/s.
//! - DO_JUMP: to item p1, p2 times (−1 forever).
//! - Any other non-NAV command: skipped with a STATUSTEXT.
//!
//! Every manoeuvre starts and ends at rest and is an S-curve or a ramped
//! circle ([`crate::trajectory`]), so position, velocity and acceleration of
//! the reference are continuous and within the MPC_* limits. Pause (Hold)
//! brakes along the path; set-current brakes and then flies the new item.

use std::f64::consts::TAU;

use nalgebra::Vector3;

use super::{Action, Mission, Target};
use crate::msg::{QuadState, Reference};
use crate::params::Params;
use crate::trajectory::circle::Circle;
use crate::trajectory::{Cmd, Limits, OrbitSpec, OrbitYaw, Trajectory, YawCmd};

/// Landed: below this height above home, m …
pub const LAND_DETECT_ALT_M: f64 = 0.15;
/// … with a vertical speed under this, m/s …
pub const LAND_DETECT_VZ: f64 = 0.25;
/// … for this long, s.
pub const LAND_DETECT_S: f64 = 1.0;
/// The circle of a LOITER_TURNS starts when the vehicle is this close to
/// the entry point, m …
pub const CIRCLE_ENTRY_TOL_M: f64 = 0.02;
/// … or after waiting this long there, s.
pub const CIRCLE_ENTRY_WAIT_S: f64 = 5.0;
/// The descent aims this far under the ground so that touchdown happens at
/// the landing speed, not at the end of a slow-down, m.
pub const LAND_UNDERSHOOT_M: f64 = 0.5;

/// MAV_SEVERITY of a STATUSTEXT.
pub mod severity {
    pub const WARNING: u8 = 4;
    pub const NOTICE: u8 = 5;
    pub const INFO: u8 = 6;
}

/// What happened during a step, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum MissionEvent {
    /// The current item changed (MISSION_CURRENT).
    CurrentChanged { seq: u16 },
    /// A NAV item was reached (MISSION_ITEM_REACHED).
    ItemReached { seq: u16 },
    /// The last item is done (MISSION_CURRENT mission_state COMPLETE).
    Complete,
    /// Tell the operator (STATUSTEXT with MAV_SEVERITY).
    StatusText { severity: u8, text: String },
    /// Landed: the flight core should disarm.
    DisarmRequested,
}

/// MISSION_STATE of MISSION_CURRENT (common.xml).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MissionState {
    NoMission = 1,
    NotStarted = 2,
    Active = 3,
    Paused = 4,
    Complete = 5,
}

/// One step's output.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutorOutput {
    pub reference: Reference,
    pub events: Vec<MissionEvent>,
}

/// The executor's tunables, from the parameter table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExecutorConfig {
    pub limits: Limits,
    /// MPC_XY_VEL_MAX, m/s: DO_CHANGE_SPEED is capped to it.
    pub xy_vel_max: f64,
    pub z_vel_max_up: f64,
    pub z_vel_max_dn: f64,
    /// NAV_ACC_RAD, m.
    pub acc_radius: f64,
    /// MIS_TAKEOFF_ALT, m.
    pub takeoff_alt: f64,
    /// MPC_LAND_SPEED, m/s.
    pub land_speed: f64,
    /// RTL_RETURN_ALT, m.
    pub rtl_alt: f64,
}

impl ExecutorConfig {
    pub fn from_params(p: &Params) -> Self {
        Self {
            limits: Limits::from_params(p),
            xy_vel_max: p.get("MPC_XY_VEL_MAX"),
            z_vel_max_up: p.get("MPC_Z_VEL_MAX_UP"),
            z_vel_max_dn: p.get("MPC_Z_VEL_MAX_DN"),
            acc_radius: p.get("NAV_ACC_RAD"),
            takeoff_alt: p.get("MIS_TAKEOFF_ALT"),
            land_speed: p.get("MPC_LAND_SPEED"),
            rtl_alt: p.get("RTL_RETURN_ALT"),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// The current item has not started yet.
    Begin,
    /// Flying to `target`; reached within `radius`, then hold `hold_s`.
    Approach {
        target: Vector3<f64>,
        radius: f64,
        hold_s: f64,
    },
    /// Holding after reaching (infinite for LOITER_UNLIM).
    Hold { left_s: f64 },
    /// Flying to the entry point of a circle; the circle starts once the
    /// vehicle has settled there.
    CircleEntry {
        entry: Vector3<f64>,
        orbit: OrbitSpec,
        waited_s: f64,
    },
    /// Flying a circle (LOITER_TURNS).
    Circling,
    /// Descending to land; `still_s` counts the time on the ground.
    Landing { still_s: f64 },
    /// Item done without autocontinue: waits for [`Executor::resume`].
    WaitContinue,
    /// Mission complete: hold where the last item left the vehicle.
    Done,
}

/// The executor.
#[derive(Debug, Clone)]
pub struct Executor {
    mission: Mission,
    cfg: ExecutorConfig,
    /// Current limits (DO_CHANGE_SPEED changes them).
    limits: Limits,
    traj: Option<Trajectory>,
    index: usize,
    phase: Phase,
    paused: bool,
    /// Remaining repeats per DO_JUMP item (None = not yet used).
    jumps: Vec<Option<i32>>,
    events: Vec<MissionEvent>,
    /// The mission has disarmed the vehicle (landed); a following item
    /// starts from where it stands.
    landed: bool,
    /// Rally points (local ENU, m) a NAV_RETURN_TO_LAUNCH may go to.
    rally: Vec<Vector3<f64>>,
}

impl Executor {
    /// Builds an executor for `mission` (local ENU around its home) with the
    /// limits of `params`. Nothing moves until the first [`Self::step`],
    /// which takes the vehicle's state as the starting point.
    pub fn new(mission: Mission, params: &Params) -> Self {
        let cfg = ExecutorConfig::from_params(params);
        let n = mission.len();
        Self {
            mission,
            limits: cfg.limits,
            cfg,
            traj: None,
            index: 0,
            phase: if n == 0 { Phase::Done } else { Phase::Begin },
            paused: false,
            jumps: vec![None; n],
            events: Vec::new(),
            landed: false,
            rally: Vec::new(),
        }
    }

    /// The rally points (local ENU, m) a NAV_RETURN_TO_LAUNCH chooses from.
    pub fn set_rally(&mut self, rally: Vec<Vector3<f64>>) {
        self.rally = rally;
    }

    pub fn mission(&self) -> &Mission {
        &self.mission
    }

    /// Sequence number of the current item (MISSION_CURRENT.seq); once
    /// complete, the item count (one past the last item; `state()` says
    /// COMPLETE as well).
    pub fn current_seq(&self) -> u16 {
        if self.phase == Phase::Done {
            self.mission.len() as u16
        } else {
            self.mission.steps[self.index].seq
        }
    }

    /// Item count (MISSION_CURRENT.total).
    pub fn total(&self) -> u16 {
        self.mission.len() as u16
    }

    /// MISSION_CURRENT.mission_state.
    pub fn state(&self) -> MissionState {
        if self.mission.is_empty() {
            MissionState::NoMission
        } else if self.phase == Phase::Done {
            MissionState::Complete
        } else if self.traj.is_none() {
            MissionState::NotStarted
        } else if self.paused || self.phase == Phase::WaitContinue {
            MissionState::Paused
        } else {
            MissionState::Active
        }
    }

    pub fn is_complete(&self) -> bool {
        self.phase == Phase::Done
    }

    pub fn is_paused(&self) -> bool {
        self.paused
    }

    /// The circle being flown and the time on it, if any (for DO_ORBIT-style
    /// status and for measuring circle tracking).
    pub fn circle(&self) -> Option<(f64, Circle)> {
        self.traj.as_ref().and_then(|t| t.circle_time())
    }

    /// The last reference produced (or `None` before the first step).
    pub fn reference(&self) -> Option<Reference> {
        self.traj.as_ref().map(|t| t.reference())
    }

    /// Hold: brake along the path and wait (timers stop).
    pub fn pause(&mut self) {
        self.paused = true;
        if let Some(t) = &mut self.traj {
            t.pause();
        }
    }

    /// Resumes after [`Self::pause`], or continues after an item without
    /// autocontinue.
    pub fn resume(&mut self) {
        self.paused = false;
        if let Some(t) = &mut self.traj {
            t.resume();
        }
        if self.phase == Phase::WaitContinue {
            self.advance();
        }
    }

    /// Takes over again after something else flew the vehicle (Hold while
    /// the mission was paused): the generator restarts at rest at `state`
    /// and the current item begins again from there; a complete mission
    /// starts over from its first item.
    pub fn restart_from(&mut self, state: &QuadState) {
        if self.traj.is_none() {
            return;
        }
        self.traj = Some(Trajectory::new(state.pos_enu, state.euler.z));
        self.paused = false;
        self.landed = false;
        if self.phase == Phase::Done {
            if let Some(first) = self.mission.steps.first().map(|s| s.seq) {
                self.set_current(first);
            }
        } else if self.phase != Phase::WaitContinue {
            self.phase = Phase::Begin;
        }
    }

    /// MISSION_SET_CURRENT: brake, then fly item `seq` (also restarts a
    /// complete mission). Returns false if there is no such item.
    pub fn set_current(&mut self, seq: u16) -> bool {
        let Some(i) = self.mission.steps.iter().position(|s| s.seq == seq) else {
            return false;
        };
        self.index = i;
        self.phase = Phase::Begin;
        if let Some(t) = &mut self.traj {
            t.stop();
        }
        self.events.push(MissionEvent::CurrentChanged { seq });
        true
    }

    /// One step of `dt` seconds at sim time `t` with the vehicle's state
    /// estimate `state` (ENU).
    pub fn step(&mut self, _t: f64, dt: f64, state: &QuadState) -> ExecutorOutput {
        if self.traj.is_none() {
            let mut tr = Trajectory::new(state.pos_enu, state.euler.z);
            if self.paused {
                tr.pause();
            }
            self.traj = Some(tr);
            if !self.mission.is_empty() {
                self.events.push(MissionEvent::CurrentChanged {
                    seq: self.mission.steps[0].seq,
                });
            }
        }
        if self.landed && self.phase == Phase::Begin {
            // Disarmed on the ground: restart the generator where we stand.
            self.traj = Some(Trajectory::new(state.pos_enu, state.euler.z));
            self.landed = false;
        }
        if !self.paused {
            // Instant items (DO_*, jumps) chain within one step; a bound on
            // the chain keeps a jump loop without NAV items from spinning.
            for _ in 0..=self.mission.len() {
                if !self.update(dt, state) {
                    break;
                }
            }
        }
        let reference = self.traj.as_mut().expect("initialised").step(dt);
        ExecutorOutput {
            reference,
            events: std::mem::take(&mut self.events),
        }
    }

    fn traj(&mut self) -> &mut Trajectory {
        self.traj.as_mut().expect("initialised")
    }

    /// Runs the phase logic once; true when it should run again this step
    /// (an item finished instantly).
    fn update(&mut self, dt: f64, state: &QuadState) -> bool {
        match self.phase {
            Phase::Begin => {
                self.begin_item();
                self.phase == Phase::Begin
            }
            Phase::Approach {
                target,
                radius,
                hold_s,
            } => {
                let tr = self.traj();
                if !tr.is_busy() && (state.pos_enu - target).norm() <= radius {
                    self.reached();
                    self.phase = Phase::Hold { left_s: hold_s };
                }
                false
            }
            Phase::Hold { left_s } => {
                let left = left_s - dt;
                if left <= 0.0 {
                    self.finish_item();
                } else {
                    self.phase = Phase::Hold { left_s: left };
                }
                false
            }
            Phase::CircleEntry {
                entry,
                orbit,
                waited_s,
            } => {
                if self.traj().is_busy() {
                    return false;
                }
                // Start the circle from a settled vehicle: a lag left over
                // from the approach would otherwise carry into the circle.
                let settled = (state.pos_enu - entry).norm() <= CIRCLE_ENTRY_TOL_M;
                if settled || waited_s >= CIRCLE_ENTRY_WAIT_S {
                    let limits = self.limits;
                    self.traj().push(Cmd::Orbit {
                        spec: orbit,
                        limits,
                    });
                    self.phase = Phase::Circling;
                } else {
                    self.phase = Phase::CircleEntry {
                        entry,
                        orbit,
                        waited_s: waited_s + dt,
                    };
                }
                false
            }
            Phase::Circling => {
                if !self.traj().is_busy() {
                    self.reached();
                    self.finish_item();
                }
                false
            }
            Phase::Landing { still_s } => {
                let on_final = self.traj().queued() == 0;
                let low =
                    state.pos_enu.z < LAND_DETECT_ALT_M && state.vel_enu.z.abs() < LAND_DETECT_VZ;
                let still = if on_final && low { still_s + dt } else { 0.0 };
                if still >= LAND_DETECT_S {
                    self.reached();
                    self.events.push(MissionEvent::DisarmRequested);
                    self.landed = true;
                    self.finish_item();
                } else {
                    self.phase = Phase::Landing { still_s: still };
                }
                false
            }
            Phase::WaitContinue | Phase::Done => false,
        }
    }

    fn reached(&mut self) {
        let seq = self.mission.steps[self.index].seq;
        self.events.push(MissionEvent::ItemReached { seq });
    }

    /// A NAV item is done: next item, or wait when autocontinue is off.
    fn finish_item(&mut self) {
        if self.mission.steps[self.index].autocontinue {
            self.advance();
        } else {
            self.phase = Phase::WaitContinue;
            let seq = self.mission.steps[self.index].seq;
            self.status(
                severity::INFO,
                format!("Mission: item {seq} done, waiting (autocontinue off)"),
            );
        }
    }

    fn advance(&mut self) {
        self.index += 1;
        if self.index >= self.mission.len() {
            self.index = self.mission.len() - 1;
            self.phase = Phase::Done;
            self.events.push(MissionEvent::Complete);
        } else {
            self.phase = Phase::Begin;
            let seq = self.mission.steps[self.index].seq;
            self.events.push(MissionEvent::CurrentChanged { seq });
        }
    }

    fn jump_to(&mut self, i: usize) {
        self.index = i;
        self.phase = Phase::Begin;
        let seq = self.mission.steps[i].seq;
        self.events.push(MissionEvent::CurrentChanged { seq });
    }

    fn status(&mut self, severity: u8, text: String) {
        self.events
            .push(MissionEvent::StatusText { severity, text });
    }

    fn here(&self) -> Reference {
        self.traj.as_ref().expect("initialised").reference()
    }

    fn resolve(&self, t: &Target) -> Vector3<f64> {
        let xy = t.xy.unwrap_or_else(|| self.here().pos_enu.xy());
        Vector3::new(xy.x, xy.y, t.z)
    }

    /// Queues the descent of a landing at the current horizontal reference.
    fn push_descent(&mut self, xy: nalgebra::Vector2<f64>) {
        let mut lim = self.limits;
        lim.v_dn = self.cfg.land_speed;
        self.traj().push(Cmd::Goto {
            pos: Vector3::new(xy.x, xy.y, -LAND_UNDERSHOOT_M),
            yaw: YawCmd::Keep,
            limits: lim,
        });
        self.phase = Phase::Landing { still_s: 0.0 };
    }

    fn begin_item(&mut self) {
        let step = self.mission.steps[self.index];
        let lim = self.limits;
        let here = self.here().pos_enu;
        match step.action {
            Action::Waypoint {
                pos,
                hold_s,
                accept_radius_m,
                yaw,
            } => {
                self.traj().push(Cmd::Goto {
                    pos,
                    yaw: yaw.map_or(YawCmd::Travel, YawCmd::To),
                    limits: lim,
                });
                self.phase = Phase::Approach {
                    target: pos,
                    radius: accept_radius_m.unwrap_or(self.cfg.acc_radius),
                    hold_s,
                };
            }
            Action::Takeoff { alt_m, yaw } => {
                let target = Vector3::new(here.x, here.y, alt_m.unwrap_or(self.cfg.takeoff_alt));
                self.traj().push(Cmd::Goto {
                    pos: target,
                    yaw: yaw.map_or(YawCmd::Keep, YawCmd::To),
                    limits: lim,
                });
                self.phase = Phase::Approach {
                    target,
                    radius: self.cfg.acc_radius,
                    hold_s: 0.0,
                };
            }
            Action::Land { xy } => {
                let xy = xy.unwrap_or(here.xy());
                if (xy - here.xy()).norm() > self.cfg.acc_radius {
                    self.traj().push(Cmd::Goto {
                        pos: Vector3::new(xy.x, xy.y, here.z),
                        yaw: YawCmd::Keep,
                        limits: lim,
                    });
                }
                self.push_descent(xy);
            }
            Action::ReturnToLaunch => {
                let (dest, _) = super::fence::rtl_destination(here, Vector3::zeros(), &self.rally);
                let z = here.z.max(self.cfg.rtl_alt);
                if z > here.z + 1e-3 {
                    self.traj().push(Cmd::Goto {
                        pos: Vector3::new(here.x, here.y, z),
                        yaw: YawCmd::Keep,
                        limits: lim,
                    });
                }
                self.traj().push(Cmd::Goto {
                    pos: Vector3::new(dest.x, dest.y, z),
                    yaw: YawCmd::Travel,
                    limits: lim,
                });
                self.push_descent(dest.xy());
            }
            Action::LoiterUnlimited { target } | Action::LoiterTime { target, .. } => {
                let pos = self.resolve(&target);
                self.traj().push(Cmd::Goto {
                    pos,
                    yaw: YawCmd::Keep,
                    limits: lim,
                });
                let hold_s = match step.action {
                    Action::LoiterTime { secs, .. } => secs,
                    _ => f64::INFINITY,
                };
                self.phase = Phase::Approach {
                    target: pos,
                    radius: self.cfg.acc_radius,
                    hold_s,
                };
            }
            Action::LoiterTurns {
                centre,
                radius_m,
                clockwise,
                turns,
            } => {
                let centre = self.resolve(&centre);
                let orbit = OrbitSpec {
                    centre,
                    radius: radius_m,
                    speed: lim.v_xy,
                    clockwise,
                    total_angle: Some(TAU * turns),
                    yaw: OrbitYaw::HoldInitial,
                };
                // The nearest point of the circle (ahead of the heading when
                // at the centre), at the circle's altitude.
                let here_ref = self.here();
                let a = Circle::angle_of(&centre, &here_ref.pos_enu, here_ref.yaw);
                let entry = centre + Vector3::new(radius_m * a.cos(), radius_m * a.sin(), 0.0);
                self.traj().push(Cmd::Goto {
                    pos: entry,
                    yaw: YawCmd::Keep,
                    limits: lim,
                });
                self.phase = Phase::CircleEntry {
                    entry,
                    orbit,
                    waited_s: 0.0,
                };
            }
            Action::ChangeSpeed { kind, speed_m_s } => {
                if speed_m_s > 0.0 {
                    let (slot, max, what) = match kind {
                        2 => (&mut self.limits.v_up, self.cfg.z_vel_max_up, "climb"),
                        3 => (&mut self.limits.v_dn, self.cfg.z_vel_max_dn, "descent"),
                        _ => (&mut self.limits.v_xy, self.cfg.xy_vel_max, "horizontal"),
                    };
                    *slot = speed_m_s.min(max);
                    if speed_m_s > max {
                        self.status(
                            severity::WARNING,
                            format!(
                                "Mission: item {}: {what} speed {speed_m_s:.1} m/s capped to {max:.1} m/s",
                                step.seq
                            ),
                        );
                    }
                }
                self.advance();
            }
            Action::Jump { target_seq, repeat } => {
                let left = self.jumps[self.index].unwrap_or(repeat);
                let Some(target) = self.mission.steps.iter().position(|s| s.seq == target_seq)
                else {
                    // Not possible after `validate`; a hand-built mission
                    // gets a message rather than a panic in the loop.
                    self.status(
                        severity::WARNING,
                        format!(
                            "Mission: item {}: jump target {target_seq} does not exist, skipped",
                            step.seq
                        ),
                    );
                    self.advance();
                    return;
                };
                if left < 0 {
                    self.jump_to(target);
                } else if left > 0 {
                    self.jumps[self.index] = Some(left - 1);
                    self.jump_to(target);
                } else {
                    // Done repeating: reset so that an outer loop repeats it again.
                    self.jumps[self.index] = None;
                    self.advance();
                }
            }
            Action::Skip { command } => {
                self.status(
                    severity::NOTICE,
                    format!(
                        "Mission: item {}: command {command} not supported, skipped",
                        step.seq
                    ),
                );
                self.advance();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::geo::Geodetic;
    use crate::math::wrap_pi;
    use crate::mission::Step;
    use crate::trajectory::tests::check_step;
    use nalgebra::Vector2;

    const DT: f64 = 1e-3;

    fn mission(actions: &[Action]) -> Mission {
        Mission {
            home: Geodetic::new(46.5191, 6.5668, 400.0),
            steps: actions
                .iter()
                .enumerate()
                .map(|(i, a)| Step {
                    seq: i as u16,
                    autocontinue: true,
                    action: *a,
                })
                .collect(),
        }
    }

    fn wp(x: f64, y: f64, z: f64) -> Action {
        Action::Waypoint {
            pos: Vector3::new(x, y, z),
            hold_s: 0.0,
            accept_radius_m: None,
            yaw: None,
        }
    }

    fn takeoff(z: f64) -> Action {
        Action::Takeoff {
            alt_m: Some(z),
            yaw: None,
        }
    }

    /// A vehicle that tracks the reference perfectly, standing on the
    /// ground when the reference goes below it.
    fn follow(r: &Reference) -> QuadState {
        let mut s = QuadState {
            pos_enu: r.pos_enu,
            vel_enu: r.vel_enu,
            ..Default::default()
        };
        if s.pos_enu.z <= 0.0 {
            s.pos_enu.z = 0.0;
            s.vel_enu = Vector3::zeros();
        }
        s.euler.z = r.yaw;
        s
    }

    struct Run {
        t: f64,
        refs: Vec<(f64, Reference)>,
        events: Vec<(f64, MissionEvent)>,
    }

    /// Flies `ex` from `start` until complete or `max_s`, checking that the
    /// reference is smooth within `slack` × the limits at every step.
    fn fly(ex: &mut Executor, start: QuadState, max_s: f64, slack: f64) -> Run {
        let lim = Limits::from_params(&Params::default());
        let mut run = Run {
            t: 0.0,
            refs: Vec::new(),
            events: Vec::new(),
        };
        let mut state = start;
        let mut prev: Option<Reference> = None;
        while run.t < max_s && !ex.is_complete() {
            let out = ex.step(run.t, DT, &state);
            if let Some(p) = prev {
                check_step(&p, &out.reference, &lim, DT, slack, run.t);
            }
            prev = Some(out.reference);
            state = follow(&out.reference);
            run.events
                .extend(out.events.into_iter().map(|e| (run.t, e)));
            run.refs.push((run.t, out.reference));
            run.t += DT;
        }
        run
    }

    fn reached(run: &Run) -> Vec<u16> {
        run.events
            .iter()
            .filter_map(|(_, e)| match e {
                MissionEvent::ItemReached { seq } => Some(*seq),
                _ => None,
            })
            .collect()
    }

    fn at_home() -> QuadState {
        QuadState::default()
    }

    #[test]
    fn waypoints_are_reached_in_order_with_hold_and_yaw() {
        // Given takeoff to 5 m and a waypoint 10 m east with a 2 s hold and
        // NED heading 0 (north = ENU π/2), when flown, then both are reached,
        // the hold lasts 2 s and the heading is north.
        let mut w = wp(10.0, 0.0, 5.0);
        if let Action::Waypoint { hold_s, yaw, .. } = &mut w {
            *hold_s = 2.0;
            *yaw = Some(std::f64::consts::FRAC_PI_2);
        }
        let mut ex = Executor::new(mission(&[takeoff(5.0), w]), &Params::default());
        let run = fly(&mut ex, at_home(), 120.0, 1.0);
        assert!(ex.is_complete());
        assert_eq!(reached(&run), vec![0, 1]);
        let t_reached = run
            .events
            .iter()
            .find(|(_, e)| *e == MissionEvent::ItemReached { seq: 1 })
            .unwrap()
            .0;
        let t_done = run
            .events
            .iter()
            .find(|(_, e)| *e == MissionEvent::Complete)
            .unwrap()
            .0;
        assert!(
            (t_done - t_reached - 2.0).abs() < 0.01,
            "{t_reached} {t_done}"
        );
        let end = run.refs.last().unwrap().1;
        assert!((end.pos_enu - Vector3::new(10.0, 0.0, 5.0)).norm() < 1e-9);
        assert!((end.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert_eq!(ex.state(), MissionState::Complete);
        assert_eq!(ex.current_seq(), 2);
    }

    #[test]
    fn takeoff_without_altitude_uses_mis_takeoff_alt() {
        let mut ex = Executor::new(
            mission(&[Action::Takeoff {
                alt_m: None,
                yaw: None,
            }]),
            &Params::default(),
        );
        let run = fly(&mut ex, at_home(), 60.0, 1.0);
        let end = run.refs.last().unwrap().1;
        assert!((end.pos_enu.z - Params::default().get("MIS_TAKEOFF_ALT")).abs() < 1e-9);
        // Straight up.
        assert!(run.refs.iter().all(|(_, r)| r.pos_enu.xy().norm() < 1e-12));
    }

    #[test]
    fn land_descends_at_land_speed_and_requests_disarm() {
        let mut ex = Executor::new(
            mission(&[
                takeoff(3.0),
                Action::Land {
                    xy: Some(Vector2::new(2.0, 0.0)),
                },
            ]),
            &Params::default(),
        );
        let run = fly(&mut ex, at_home(), 120.0, 1.0);
        assert!(ex.is_complete());
        assert!(run
            .events
            .iter()
            .any(|(_, e)| *e == MissionEvent::DisarmRequested));
        let vmin = run
            .refs
            .iter()
            .map(|(_, r)| r.vel_enu.z)
            .fold(0.0, f64::min);
        assert!(
            (vmin + Params::default().get("MPC_LAND_SPEED")).abs() < 1e-6,
            "{vmin}"
        );
        let end = follow(&run.refs.last().unwrap().1);
        assert!((end.pos_enu - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn rtl_climbs_returns_home_and_lands() {
        let mut ex = Executor::new(
            mission(&[takeoff(5.0), wp(10.0, 10.0, 5.0), Action::ReturnToLaunch]),
            &Params::default(),
        );
        let run = fly(&mut ex, at_home(), 300.0, 1.0);
        assert!(ex.is_complete());
        let zmax = run
            .refs
            .iter()
            .map(|(_, r)| r.pos_enu.z)
            .fold(0.0, f64::max);
        assert!((zmax - Params::default().get("RTL_RETURN_ALT")).abs() < 1e-9);
        let end = follow(&run.refs.last().unwrap().1);
        assert!(end.pos_enu.norm() < 1e-9, "{}", end.pos_enu);
        assert_eq!(reached(&run), vec![0, 1, 2]);
    }

    #[test]
    fn rtl_lands_at_the_nearest_rally_point() {
        let mut ex = Executor::new(
            mission(&[takeoff(5.0), wp(40.0, 0.0, 5.0), Action::ReturnToLaunch]),
            &Params::default(),
        );
        // Home is 40 m away, the first rally point 10 m, the second 60 m.
        ex.set_rally(vec![
            Vector3::new(30.0, 0.0, 0.0),
            Vector3::new(-20.0, 0.0, 0.0),
        ]);
        let run = fly(&mut ex, at_home(), 300.0, 1.0);
        assert!(ex.is_complete());
        let end = follow(&run.refs.last().unwrap().1);
        assert!(
            (end.pos_enu - Vector3::new(30.0, 0.0, 0.0)).norm() < 1e-6,
            "{}",
            end.pos_enu
        );
    }

    #[test]
    fn loiter_time_holds_and_loiter_unlim_never_ends() {
        let t = Target { xy: None, z: 4.0 };
        let mut ex = Executor::new(
            mission(&[
                takeoff(2.0),
                Action::LoiterTime {
                    target: t,
                    secs: 5.0,
                },
            ]),
            &Params::default(),
        );
        let run = fly(&mut ex, at_home(), 60.0, 1.0);
        let tr = run
            .events
            .iter()
            .find(|(_, e)| *e == MissionEvent::ItemReached { seq: 1 })
            .unwrap()
            .0;
        let tc = run
            .events
            .iter()
            .find(|(_, e)| *e == MissionEvent::Complete)
            .unwrap()
            .0;
        assert!((tc - tr - 5.0).abs() < 0.01);
        assert!((run.refs.last().unwrap().1.pos_enu.z - 4.0).abs() < 1e-9);

        let mut ex = Executor::new(
            mission(&[takeoff(2.0), Action::LoiterUnlimited { target: t }]),
            &Params::default(),
        );
        let run = fly(&mut ex, at_home(), 60.0, 1.0);
        assert!(!ex.is_complete());
        assert_eq!(reached(&run), vec![0, 1]);
        assert_eq!(ex.state(), MissionState::Active);
    }

    #[test]
    fn loiter_turns_flies_the_circle_in_the_right_direction() {
        // Clockwise (p3 > 0) seen from above, from the east entry point: the
        // first quarter goes south.
        for clockwise in [true, false] {
            let mut ex = Executor::new(
                mission(&[
                    takeoff(5.0),
                    Action::ChangeSpeed {
                        kind: 1,
                        speed_m_s: 0.8,
                    },
                    Action::LoiterTurns {
                        centre: Target {
                            xy: Some(Vector2::zeros()),
                            z: 5.0,
                        },
                        radius_m: 4.0,
                        clockwise,
                        turns: 1.0,
                    },
                ]),
                &Params::default(),
            );
            let mut saw_circle = false;
            let mut first_y = None;
            let mut state = at_home();
            let mut t = 0.0;
            while !ex.is_complete() && t < 200.0 {
                let out = ex.step(t, DT, &state);
                state = follow(&out.reference);
                if let Some((tc, c)) = ex.circle() {
                    saw_circle = true;
                    let r = out.reference;
                    assert!((r.pos_enu.xy().norm() - 4.0).abs() < 1e-9 && r.pos_enu.z == 5.0);
                    assert!(r.vel_enu.norm() <= 0.8 + 1e-9);
                    if first_y.is_none() && tc > 2.0 {
                        first_y = Some(r.pos_enu.y);
                    }
                    assert!((c.speed() - 0.8).abs() < 1e-9);
                }
                t += DT;
            }
            assert!(saw_circle && ex.is_complete());
            let y = first_y.unwrap();
            assert!(
                if clockwise { y < 0.0 } else { y > 0.0 },
                "cw {clockwise}: y {y}"
            );
            let end = state.pos_enu;
            assert!((end - Vector3::new(4.0, 0.0, 5.0)).norm() < 1e-6, "{end}");
        }
    }

    #[test]
    fn change_speed_sets_the_leg_speed_and_caps_at_the_maximum() {
        // A cap the 30 m leg can reach (PX4's 12 m/s would need 48 m at MPC_ACC_HOR).
        let mut p = Params::default();
        p.set("MPC_XY_VEL_MAX", 5.0).unwrap();
        let mut ex = Executor::new(
            mission(&[
                takeoff(2.0),
                Action::ChangeSpeed {
                    kind: 1,
                    speed_m_s: 3.0,
                },
                wp(30.0, 0.0, 2.0),
                Action::ChangeSpeed {
                    kind: 0,
                    speed_m_s: 50.0,
                },
                wp(0.0, 0.0, 2.0),
            ]),
            &p,
        );
        // The check's speed bound is MPC_XY_CRUISE (5 m/s) × slack.
        let run = fly(&mut ex, at_home(), 200.0, 1.0);
        assert!(ex.is_complete());
        let leg = |lo: f64, hi: f64| {
            run.refs
                .iter()
                .filter(|(_, r)| r.vel_enu.x * (hi - lo) > 0.0)
                .map(|(_, r)| r.vel_enu.x.abs())
                .fold(0.0, f64::max)
        };
        assert!((leg(0.0, 1.0) - 3.0).abs() < 1e-9);
        assert!((leg(1.0, 0.0) - p.get("MPC_XY_VEL_MAX")).abs() < 1e-9);
        assert!(run.events.iter().any(|(_, e)| matches!(e, MissionEvent::StatusText { severity: 4, text } if text.contains("capped"))));
    }

    #[test]
    fn do_jump_repeats_and_unknown_do_items_are_skipped() {
        let mut ex = Executor::new(
            mission(&[
                takeoff(2.0),
                wp(2.0, 0.0, 2.0),
                wp(0.0, 2.0, 2.0),
                Action::Skip { command: 206 },
                Action::Jump {
                    target_seq: 1,
                    repeat: 2,
                },
            ]),
            &Params::default(),
        );
        let run = fly(&mut ex, at_home(), 300.0, 1.0);
        assert!(ex.is_complete());
        assert_eq!(reached(&run), vec![0, 1, 2, 1, 2, 1, 2]);
        let skips = run
            .events
            .iter()
            .filter(
                |(_, e)| matches!(e, MissionEvent::StatusText { text, .. } if text.contains("206")),
            )
            .count();
        assert_eq!(skips, 3);
    }

    #[test]
    fn pause_brakes_smoothly_and_resume_finishes() {
        let mut ex = Executor::new(
            mission(&[takeoff(2.0), wp(20.0, 0.0, 2.0)]),
            &Params::default(),
        );
        let lim = Limits::from_params(&Params::default());
        let mut state = at_home();
        let mut prev: Option<Reference> = None;
        let mut t = 0.0;
        let mut paused_at = None;
        let mut resumed = false;
        while !ex.is_complete() && t < 200.0 {
            if paused_at.is_none() && state.pos_enu.x > 8.0 {
                ex.pause();
                paused_at = Some(t);
                assert_eq!(ex.state(), MissionState::Paused);
            }
            if let Some(tp) = paused_at {
                if !resumed && t > tp + 10.0 {
                    // Stopped on the leg, not at its end.
                    assert!(state.vel_enu.norm() < 1e-9 && state.pos_enu.x < 20.0);
                    ex.resume();
                    resumed = true;
                }
            }
            let out = ex.step(t, DT, &state);
            if let Some(p) = prev {
                check_step(&p, &out.reference, &lim, DT, 2.0, t);
            }
            prev = Some(out.reference);
            state = follow(&out.reference);
            t += DT;
        }
        assert!(resumed && ex.is_complete());
    }

    #[test]
    fn set_current_brakes_and_flies_the_new_item() {
        let mut ex = Executor::new(
            mission(&[takeoff(2.0), wp(20.0, 0.0, 2.0), wp(0.0, 10.0, 2.0)]),
            &Params::default(),
        );
        let lim = Limits::from_params(&Params::default());
        let mut state = at_home();
        let mut prev: Option<Reference> = None;
        let mut t = 0.0;
        let mut switched = false;
        let mut events = Vec::new();
        while !ex.is_complete() && t < 200.0 {
            if !switched && state.pos_enu.x > 5.0 {
                assert!(ex.set_current(2));
                assert!(!ex.set_current(9));
                switched = true;
            }
            let out = ex.step(t, DT, &state);
            if let Some(p) = prev {
                check_step(&p, &out.reference, &lim, DT, 2.0, t);
            }
            prev = Some(out.reference);
            state = follow(&out.reference);
            events.extend(out.events);
            t += DT;
        }
        assert!(ex.is_complete());
        assert!(events.contains(&MissionEvent::CurrentChanged { seq: 2 }));
        assert!(!events.contains(&MissionEvent::ItemReached { seq: 1 }));
        assert!((state.pos_enu - Vector3::new(0.0, 10.0, 2.0)).norm() < 1e-9);
    }

    #[test]
    fn autocontinue_off_waits_for_resume() {
        let mut m = mission(&[takeoff(2.0), wp(2.0, 0.0, 2.0)]);
        m.steps[0].autocontinue = false;
        let mut ex = Executor::new(m, &Params::default());
        let run = fly(&mut ex, at_home(), 30.0, 1.0);
        assert!(!ex.is_complete());
        assert_eq!(ex.state(), MissionState::Paused);
        assert_eq!(reached(&run), vec![0]);
        ex.resume();
        let run = fly(&mut ex, follow(&run.refs.last().unwrap().1), 60.0, 1.0);
        assert!(ex.is_complete());
        assert_eq!(reached(&run), vec![1]);
    }

    #[test]
    fn a_whole_mission_is_smooth_within_the_limits() {
        // Given every item type in one mission, the reference never jumps:
        // consecutive steps differ by at most the limits times dt.
        let c = Target {
            xy: Some(Vector2::new(5.0, 5.0)),
            z: 4.0,
        };
        let mut ex = Executor::new(
            mission(&[
                takeoff(3.0),
                wp(5.0, 0.0, 3.0),
                Action::ChangeSpeed {
                    kind: 1,
                    speed_m_s: 1.5,
                },
                Action::LoiterTurns {
                    centre: c,
                    radius_m: 3.0,
                    clockwise: true,
                    turns: 1.5,
                },
                Action::LoiterTime {
                    target: c,
                    secs: 1.0,
                },
                wp(-5.0, 2.0, 6.0),
                Action::ReturnToLaunch,
            ]),
            &Params::default(),
        );
        let run = fly(&mut ex, at_home(), 600.0, 1.0);
        assert!(ex.is_complete(), "{:?}", ex.state());
        assert!(run.refs.iter().all(|(_, r)| wrap_pi(r.yaw).is_finite()));
        let seen: Vec<_> = run
            .events
            .iter()
            .filter_map(|(_, e)| match e {
                MissionEvent::CurrentChanged { seq } => Some(*seq),
                _ => None,
            })
            .collect();
        assert_eq!(seen, vec![0, 1, 2, 3, 4, 5, 6]);
    }
}
