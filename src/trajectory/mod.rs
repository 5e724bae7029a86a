//! The trajectory generator: every smooth, jerk-limited reference the
//! vehicle flies comes from here, with one set of [`Limits`] read from the
//! `MPC_*` parameters ([`Limits::from_params`]). Two kinds of motion:
//!
//! - [`Trajectory`] (this file): a queue of manoeuvres flown one after the
//!   other, each starting and ending at rest, plus a time warp for pausing
//!   and braking on the path. The mission executor and DO_ORBIT fly it:
//!   straight legs stay straight and a pause stops on the path.
//! - [`Tracker`] ([`track`]): a reference model that flies to a target from
//!   any state and can be re-targeted at any time; the commander's own modes
//!   (Hold, goto, Takeoff, Land, RTL) fly it, since a goto, a land or a
//!   hand-over from a source arrives while the vehicle moves.
//!
//! - A straight move ([`Cmd::Goto`]) is a jerk-limited [`SCurve`] along the
//!   segment, with the speed and acceleration limits of the segment's
//!   direction (MPC_XY_* horizontally, MPC_Z_VEL_MAX_UP/DN and MPC_ACC_VERT
//!   vertically), and a separate S-curve for the yaw.
//! - An orbit ([`Cmd::Orbit`]) flies to the nearest point of the circle,
//!   turning to the circle's start heading, then flies the [`Circle`].
//! - Pause and interruption slow the manoeuvre's own clock τ with a rate
//!   λ(t) that ramps 1 → 0 by a quintic: the reference stays on its path
//!   and, with p(τ), v = p′λ and a = p″λ² + p′λ̇, position, velocity and
//!   acceleration stay continuous (λ and λ̇ are). A command that arrives
//!   while moving waits until the brake has stopped the vehicle.
//!
//! Frame: local ENU, m, s, rad (ENU yaw). Pure: the caller passes dt.

use std::collections::VecDeque;

use nalgebra::Vector3;

pub mod circle;
pub mod profile;
pub mod track;

pub use track::Tracker;

use crate::math::wrap_pi;
use crate::msg::Reference;
use crate::params::Params;
use circle::{Circle, CircleSpec, CircleYaw};
use profile::{smootherstep, SCurve, SMOOTHERSTEP_MAX_SLOPE};

/// Shortest brake / resume ramp, s.
pub const MIN_BRAKE_S: f64 = 0.5;
/// Horizontal legs shorter than this keep their heading when the item asks
/// to face the direction of travel (a heading of a 10 cm hop is noise).
pub const FACE_MIN_DIST_M: f64 = 1.0;
/// Yaw acceleration limit as a multiple of the yaw rate limit, 1/s.
const YAW_ACC_PER_RATE: f64 = 2.0;
/// Yaw jerk limit as a multiple of the yaw rate limit, 1/s².
const YAW_JERK_PER_RATE: f64 = 8.0;

/// Speed and acceleration limits of generated references (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Horizontal speed, m/s (mission speed ≤ MPC_XY_VEL_MAX).
    pub v_xy: f64,
    pub v_up: f64,
    pub v_dn: f64,
    pub a_xy: f64,
    pub a_z: f64,
    /// Jerk along a segment, m/s³.
    pub jerk: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
}

impl Default for Limits {
    /// The tracker's limits before the parameters are read.
    fn default() -> Self {
        Self {
            v_xy: 2.0,
            v_up: 1.5,
            v_dn: 1.0,
            a_xy: 2.0,
            a_z: 2.0,
            jerk: 8.0,
            yaw_rate: 0.8,
        }
    }
}

impl Limits {
    /// The mission limits: MPC_XY_CRUISE, MPC_Z_VEL_MAX_UP/DN, MPC_ACC_HOR,
    /// MPC_ACC_VERT, MPC_JERK_AUTO, MPC_YAWRAUTO_MAX.
    pub fn from_params(p: &Params) -> Self {
        Self {
            v_xy: p.get("MPC_XY_CRUISE").min(p.get("MPC_XY_VEL_MAX")),
            v_up: p.get("MPC_Z_VEL_MAX_UP"),
            v_dn: p.get("MPC_Z_VEL_MAX_DN"),
            a_xy: p.get("MPC_ACC_HOR"),
            a_z: p.get("MPC_ACC_VERT"),
            jerk: p.get("MPC_JERK_AUTO"),
            yaw_rate: p.get("MPC_YAWRAUTO_MAX").to_radians(),
        }
    }

    /// Speed, acceleration and jerk along a unit direction `u`: the most
    /// restrictive of the horizontal and vertical limits.
    fn along(&self, u: &Vector3<f64>) -> (f64, f64, f64) {
        let h = u.xy().norm();
        let z = u.z.abs();
        let vz = if u.z > 0.0 { self.v_up } else { self.v_dn };
        let lim = |xy: f64, zz: f64| {
            let a = if h > 1e-9 { xy / h } else { f64::INFINITY };
            let b = if z > 1e-9 { zz / z } else { f64::INFINITY };
            a.min(b)
        };
        (lim(self.v_xy, vz), lim(self.a_xy, self.a_z), self.jerk)
    }
}

/// How a straight move treats the heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum YawCmd {
    /// Keep the current heading.
    Keep,
    /// Face the direction of travel (horizontal legs ≥ [`FACE_MIN_DIST_M`]).
    Travel,
    /// Turn to this ENU yaw, rad.
    To(f64),
}

/// Orbit request (DO_ORBIT, NAV_LOITER_TURNS).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitSpec {
    /// Centre, ENU, m (z = altitude).
    pub centre: Vector3<f64>,
    pub radius: f64,
    /// Tangential speed, m/s.
    pub speed: f64,
    pub clockwise: bool,
    /// Swept angle, rad (`None`: until stopped).
    pub total_angle: Option<f64>,
    pub yaw: OrbitYaw,
}

/// Heading on an orbit; `HoldInitial` keeps the heading the vehicle has
/// when it reaches the circle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OrbitYaw {
    HoldInitial,
    FaceCentre,
    Tangent,
}

/// One queued manoeuvre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cmd {
    /// Straight move to `pos` ending at rest.
    Goto {
        pos: Vector3<f64>,
        yaw: YawCmd,
        limits: Limits,
    },
    /// Fly to the circle, then around it.
    Orbit { spec: OrbitSpec, limits: Limits },
    /// A planned circle starting where the vehicle is (internal: an orbit
    /// becomes a goto to the entry plus this).
    Circle(Circle),
}

#[derive(Debug, Clone, Copy)]
enum Motion {
    Rest,
    Line {
        from: Vector3<f64>,
        dir: Vector3<f64>,
        prof: SCurve,
        t0: f64,
    },
    Circle {
        circle: Circle,
        t0: f64,
    },
}

#[derive(Debug, Clone, Copy)]
struct YawMove {
    from: f64,
    sign: f64,
    prof: SCurve,
    t0: f64,
}

#[derive(Debug, Clone, Copy)]
struct Ramp {
    from: f64,
    to: f64,
    elapsed: f64,
    dur: f64,
}

/// The generator.
#[derive(Debug, Clone)]
pub struct Trajectory {
    /// Manoeuvre clock τ, s (advances at λ per second).
    tau: f64,
    lambda: f64,
    lambda_dot: f64,
    ramp: Option<Ramp>,
    /// Hold requested by the user (pause).
    paused: bool,
    /// A queued change of manoeuvre waits for the brake.
    interrupt: bool,
    motion: Motion,
    yaw_move: Option<YawMove>,
    /// Rest position and heading (valid while `motion` is `Rest`).
    rest: Reference,
    queue: VecDeque<Cmd>,
    out: Reference,
    /// Brake acceleration budget, m/s².
    brake_acc: f64,
}

impl Trajectory {
    /// Starts at rest at `pos` with heading `yaw`.
    pub fn new(pos: Vector3<f64>, yaw: f64) -> Self {
        let r = Reference::hold(pos, wrap_pi(yaw));
        Self {
            tau: 0.0,
            lambda: 1.0,
            lambda_dot: 0.0,
            ramp: None,
            paused: false,
            interrupt: false,
            motion: Motion::Rest,
            yaw_move: None,
            rest: r,
            queue: VecDeque::new(),
            out: r,
            brake_acc: 1.0,
        }
    }

    /// The last reference produced.
    pub fn reference(&self) -> Reference {
        self.out
    }

    /// Appends a manoeuvre after the queued ones.
    pub fn push(&mut self, cmd: Cmd) {
        self.queue.push_back(cmd);
    }

    /// Replaces whatever is flying and queued by `cmds`: the current
    /// manoeuvre brakes to a stop first (smoothly), then `cmds` run.
    pub fn replace(&mut self, cmds: impl IntoIterator<Item = Cmd>) {
        self.queue.clear();
        self.queue.extend(cmds);
        if self.is_moving() {
            self.interrupt = true;
            self.start_ramp(0.0);
        }
    }

    /// Brakes to a stop and holds where it stops (Hold mode), dropping the
    /// queue.
    pub fn stop(&mut self) {
        self.replace(std::iter::empty());
    }

    /// Pauses: the manoeuvre slows to a stop on its path and waits.
    pub fn pause(&mut self) {
        if !self.paused {
            self.paused = true;
            self.start_ramp(0.0);
        }
    }

    /// Resumes a paused manoeuvre where it stopped.
    pub fn resume(&mut self) {
        if self.paused {
            self.paused = false;
            if !self.interrupt {
                self.start_ramp(1.0);
            }
        }
    }

    pub fn is_paused(&self) -> bool {
        self.paused
    }

    /// True while a manoeuvre is under way or queued.
    pub fn is_busy(&self) -> bool {
        self.is_moving() || !self.queue.is_empty()
    }

    /// Manoeuvres waiting behind the current one.
    pub fn queued(&self) -> usize {
        self.queue.len()
    }

    /// True while the current manoeuvre (position or yaw) is not finished.
    pub fn is_moving(&self) -> bool {
        !matches!(self.motion, Motion::Rest) || self.yaw_move.is_some()
    }

    /// True when the current manoeuvre is a circle.
    pub fn on_circle(&self) -> bool {
        matches!(self.motion, Motion::Circle { .. })
    }

    /// Time flown on the current circle (manoeuvre clock), s.
    pub fn circle_time(&self) -> Option<(f64, Circle)> {
        match self.motion {
            Motion::Circle { circle, t0 } => Some((self.tau - t0, circle)),
            _ => None,
        }
    }

    /// Ends an open orbit: the circle ramps down and stops.
    pub fn stop_orbit(&mut self) {
        if let Motion::Circle { circle, t0 } = &mut self.motion {
            circle.request_stop(self.tau - *t0);
        }
    }

    fn peak_speed(&self) -> f64 {
        match self.motion {
            Motion::Rest => 0.0,
            Motion::Line { prof, .. } => prof.peak_speed(),
            Motion::Circle { circle, .. } => circle.speed(),
        }
    }

    fn start_ramp(&mut self, to: f64) {
        // Brake time so that the p′·λ̇ term stays within the brake budget.
        let dur = (SMOOTHERSTEP_MAX_SLOPE * self.peak_speed() / self.brake_acc).max(MIN_BRAKE_S);
        match &mut self.ramp {
            // A ramp under way finishes first (λ̇ stays continuous); the
            // new target is picked up when it ends.
            Some(_) => {}
            None => {
                if (self.lambda - to).abs() > 0.0 {
                    self.ramp = Some(Ramp {
                        from: self.lambda,
                        to,
                        elapsed: 0.0,
                        dur: dur * (self.lambda - to).abs(),
                    })
                }
            }
        }
    }

    fn lambda_target(&self) -> f64 {
        if self.paused || self.interrupt {
            0.0
        } else {
            1.0
        }
    }

    /// Advances by `dt` seconds and returns the reference.
    pub fn step(&mut self, dt: f64) -> Reference {
        // 1. The time warp.
        if let Some(r) = &mut self.ramp {
            r.elapsed += dt;
            let x = (r.elapsed / r.dur).min(1.0);
            let (s, ds, _) = smootherstep(x);
            self.lambda = r.from + (r.to - r.from) * s;
            self.lambda_dot = (r.to - r.from) * ds / r.dur;
            if x >= 1.0 {
                self.lambda = r.to;
                self.lambda_dot = 0.0;
                self.ramp = None;
            }
        }
        if self.ramp.is_none() && self.lambda != self.lambda_target() && self.is_moving() {
            let to = self.lambda_target();
            self.start_ramp(to);
        }
        self.tau += self.lambda * dt;

        // 2. A braked interruption: freeze where we stopped.
        if self.interrupt && self.lambda == 0.0 && self.ramp.is_none() {
            self.freeze();
            self.interrupt = false;
        }
        // 3. Start the next manoeuvre when the current one is done.
        if !self.is_moving() {
            self.lambda = if self.paused { 0.0 } else { 1.0 };
            self.lambda_dot = 0.0;
            self.ramp = None;
            while !self.is_moving() {
                let Some(cmd) = self.queue.pop_front() else {
                    break;
                };
                self.begin(cmd);
            }
        }

        // 4. Evaluate.
        let (l, ld) = (self.lambda, self.lambda_dot);
        let mut out = self.rest;
        match self.motion {
            Motion::Rest => {}
            Motion::Line {
                from,
                dir,
                prof,
                t0,
            } => {
                let (s, v, a) = prof.eval(self.tau - t0);
                out.pos_enu = from + dir * s;
                out.vel_enu = dir * (v * l);
                out.acc_enu = dir * (a * l * l + v * ld);
                if self.tau - t0 >= prof.duration() {
                    self.rest.pos_enu = from + dir * prof.distance();
                    self.motion = Motion::Rest;
                }
            }
            Motion::Circle { circle, t0 } => {
                let t = self.tau - t0;
                let r = circle.eval(t);
                out.pos_enu = r.pos_enu;
                out.vel_enu = r.vel_enu * l;
                out.acc_enu = r.acc_enu * (l * l) + r.vel_enu * ld;
                out.yaw = r.yaw;
                out.yaw_rate = r.yaw_rate * l;
                if circle.duration().is_some_and(|d| t >= d) {
                    self.rest.pos_enu = r.pos_enu;
                    self.rest.yaw = r.yaw;
                    self.motion = Motion::Rest;
                }
            }
        }
        if let Some(y) = self.yaw_move {
            let (s, v, _) = y.prof.eval(self.tau - y.t0);
            out.yaw = wrap_pi(y.from + y.sign * s);
            out.yaw_rate = y.sign * v * l;
            if self.tau - y.t0 >= y.prof.duration() {
                self.rest.yaw = wrap_pi(y.from + y.sign * y.prof.distance());
                self.yaw_move = None;
            }
        }
        self.out = out;
        out
    }

    /// Stops the current manoeuvre where the time warp froze it.
    fn freeze(&mut self) {
        self.rest = Reference::hold(self.out.pos_enu, self.out.yaw);
        self.motion = Motion::Rest;
        self.yaw_move = None;
    }

    fn begin(&mut self, cmd: Cmd) {
        let here = self.rest.pos_enu;
        let yaw_now = self.rest.yaw;
        match cmd {
            Cmd::Goto { pos, yaw, limits } => {
                self.brake_acc = limits.a_xy.min(limits.a_z);
                let d = pos - here;
                let dist = d.norm();
                if dist > 1e-6 {
                    let dir = d / dist;
                    let (v, a, j) = limits.along(&dir);
                    self.motion = Motion::Line {
                        from: here,
                        dir,
                        prof: SCurve::new(dist, v, a, j),
                        t0: self.tau,
                    };
                }
                let target = match yaw {
                    YawCmd::Keep => None,
                    YawCmd::To(y) => Some(y),
                    YawCmd::Travel => (d.xy().norm() >= FACE_MIN_DIST_M).then(|| d.y.atan2(d.x)),
                };
                if let Some(y) = target {
                    self.turn_to(y, &limits);
                }
            }
            Cmd::Orbit { spec, limits } => {
                let start = Circle::angle_of(&spec.centre, &here, yaw_now);
                let yaw = match spec.yaw {
                    OrbitYaw::HoldInitial => CircleYaw::Hold(yaw_now),
                    OrbitYaw::FaceCentre => CircleYaw::FaceCentre,
                    OrbitYaw::Tangent => CircleYaw::Tangent,
                };
                let circle = Circle::new(
                    CircleSpec {
                        centre: spec.centre,
                        radius: spec.radius,
                        speed: spec.speed,
                        clockwise: spec.clockwise,
                        total_angle: spec.total_angle,
                        start_angle: start,
                        yaw,
                    },
                    limits.a_xy,
                );
                let entry = circle.start_point();
                let far = (entry - here).norm() > 1e-3;
                let turn = wrap_pi(circle.start_yaw() - yaw_now).abs() > 1e-3;
                if far || turn {
                    // Reach the entry point at rest, already on the heading
                    // the circle starts with.
                    self.queue.push_front(Cmd::Circle(circle));
                    self.begin(Cmd::Goto {
                        pos: entry,
                        yaw: YawCmd::To(circle.start_yaw()),
                        limits,
                    });
                } else {
                    self.begin(Cmd::Circle(circle));
                }
            }
            Cmd::Circle(circle) => {
                self.motion = Motion::Circle {
                    circle,
                    t0: self.tau,
                };
            }
        }
    }

    fn turn_to(&mut self, yaw: f64, limits: &Limits) {
        let delta = wrap_pi(yaw - self.rest.yaw);
        if delta.abs() < 1e-6 {
            return;
        }
        let w = limits.yaw_rate;
        self.yaw_move = Some(YawMove {
            from: self.rest.yaw,
            sign: delta.signum(),
            prof: SCurve::new(delta.abs(), w, w * YAW_ACC_PER_RATE, w * YAW_JERK_PER_RATE),
            t0: self.tau,
        });
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn limits() -> Limits {
        Limits::from_params(&Params::default())
    }

    /// Steps until idle (or `max_s`), checking continuity at every step;
    /// returns the references.
    pub(crate) fn run(tr: &mut Trajectory, dt: f64, max_s: f64, slack: f64) -> Vec<Reference> {
        let l = limits();
        let mut prev = tr.reference();
        let mut out = vec![prev];
        let mut t = 0.0;
        while t < max_s {
            let r = tr.step(dt);
            check_step(&prev, &r, &l, dt, slack, t);
            prev = r;
            out.push(r);
            t += dt;
            if !tr.is_busy() {
                break;
            }
        }
        out
    }

    /// One step of a reference may move, speed up and change acceleration
    /// only as much as the limits allow in `dt` (per horizontal and vertical
    /// component, times `slack`); jerk allows for the S-curve's jerk spread
    /// over both components.
    pub(crate) fn check_step(
        prev: &Reference,
        r: &Reference,
        l: &Limits,
        dt: f64,
        slack: f64,
        t: f64,
    ) {
        let tol = 1.01 * slack * dt;
        let d = r.pos_enu - prev.pos_enu;
        assert!(d.xy().norm() <= l.v_xy * tol + 1e-9, "xy pos jump at {t}");
        assert!(
            d.z.abs() <= l.v_up.max(l.v_dn) * tol + 1e-9,
            "z pos jump at {t}"
        );
        let d = r.vel_enu - prev.vel_enu;
        assert!(
            d.xy().norm() <= l.a_xy * tol + 1e-9,
            "xy vel jump at {t}: {} -> {}",
            prev.vel_enu,
            r.vel_enu
        );
        assert!(d.z.abs() <= l.a_z * tol + 1e-9, "z vel jump at {t}");
        let d = r.acc_enu - prev.acc_enu;
        assert!(
            d.norm() <= 2.0 * l.jerk * tol + 1e-9,
            "acc jump at {t}: {} -> {}",
            prev.acc_enu,
            r.acc_enu
        );
        assert!(
            wrap_pi(r.yaw - prev.yaw).abs() <= l.yaw_rate * tol + 1e-9,
            "yaw jump at {t}"
        );
    }

    #[test]
    fn goto_arrives_at_rest_with_the_heading() {
        let mut tr = Trajectory::new(Vector3::zeros(), 0.0);
        tr.push(Cmd::Goto {
            pos: Vector3::new(10.0, 5.0, 3.0),
            yaw: YawCmd::To(1.0),
            limits: limits(),
        });
        let refs = run(&mut tr, 1e-3, 60.0, 1.0);
        let end = refs.last().unwrap();
        assert!((end.pos_enu - Vector3::new(10.0, 5.0, 3.0)).norm() < 1e-9);
        assert!(end.vel_enu.norm() < 1e-12 && (end.yaw - 1.0).abs() < 1e-9);
        let vmax = refs
            .iter()
            .map(|r| r.vel_enu.xy().norm())
            .fold(0.0, f64::max);
        assert!(vmax <= limits().v_xy + 1e-9);
        let vz = refs.iter().map(|r| r.vel_enu.z).fold(0.0, f64::max);
        assert!(vz <= limits().v_up + 1e-9);
    }

    #[test]
    fn travel_yaw_faces_the_leg() {
        let mut tr = Trajectory::new(Vector3::zeros(), 0.0);
        tr.push(Cmd::Goto {
            pos: Vector3::new(0.0, 5.0, 0.0),
            yaw: YawCmd::Travel,
            limits: limits(),
        });
        let end = *run(&mut tr, 1e-3, 60.0, 1.0).last().unwrap();
        assert!((end.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    }

    #[test]
    fn pause_and_resume_stay_smooth_and_on_the_path() {
        let mut tr = Trajectory::new(Vector3::zeros(), 0.0);
        tr.push(Cmd::Goto {
            pos: Vector3::new(20.0, 0.0, 0.0),
            yaw: YawCmd::Keep,
            limits: limits(),
        });
        for _ in 0..4000 {
            tr.step(1e-3);
        }
        tr.pause();
        let refs = run(&mut tr, 1e-3, 5.0, 2.0);
        let stopped = *refs.last().unwrap();
        assert!(stopped.vel_enu.norm() < 1e-9 && stopped.pos_enu.y == 0.0);
        assert!(stopped.pos_enu.x < 20.0);
        tr.resume();
        let end = *run(&mut tr, 1e-3, 60.0, 2.0).last().unwrap();
        assert!((end.pos_enu.x - 20.0).abs() < 1e-9);
    }

    #[test]
    fn replace_brakes_then_flies_the_new_goal() {
        let mut tr = Trajectory::new(Vector3::zeros(), 0.0);
        tr.push(Cmd::Goto {
            pos: Vector3::new(20.0, 0.0, 0.0),
            yaw: YawCmd::Keep,
            limits: limits(),
        });
        for _ in 0..4000 {
            tr.step(1e-3);
        }
        tr.replace([Cmd::Goto {
            pos: Vector3::new(0.0, 10.0, 0.0),
            yaw: YawCmd::Keep,
            limits: limits(),
        }]);
        let end = *run(&mut tr, 1e-3, 60.0, 2.0).last().unwrap();
        assert!((end.pos_enu - Vector3::new(0.0, 10.0, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn orbit_goes_to_the_circle_then_around_it() {
        let mut tr = Trajectory::new(Vector3::new(0.0, 0.0, 5.0), 0.0);
        tr.push(Cmd::Orbit {
            spec: OrbitSpec {
                centre: Vector3::new(0.0, 0.0, 5.0),
                radius: 4.0,
                speed: 0.4,
                clockwise: false,
                total_angle: Some(std::f64::consts::TAU),
                yaw: OrbitYaw::HoldInitial,
            },
            limits: limits(),
        });
        let refs = run(&mut tr, 1e-3, 200.0, 1.0);
        let end = refs.last().unwrap();
        // Entry east of the centre (the heading), back there after a turn.
        assert!((end.pos_enu - Vector3::new(4.0, 0.0, 5.0)).norm() < 1e-9);
        let on: Vec<_> = refs
            .iter()
            .filter(|r| (r.pos_enu.xy().norm() - 4.0).abs() < 1e-9)
            .collect();
        assert!(on.len() > 60_000, "{}", on.len());
        assert!(refs.iter().any(|r| r.pos_enu.y > 3.99));
    }

    #[test]
    fn open_orbit_runs_until_stopped_then_ramps_down() {
        // Given a DO_ORBIT-style open orbit facing the centre, when stopped
        // after 30 s, then it slows to rest on the circle, smoothly.
        let mut tr = Trajectory::new(Vector3::new(0.0, -3.0, 5.0), 0.0);
        tr.push(Cmd::Orbit {
            spec: OrbitSpec {
                centre: Vector3::new(0.0, 0.0, 5.0),
                radius: 4.0,
                speed: 1.0,
                clockwise: true,
                total_angle: None,
                yaw: OrbitYaw::FaceCentre,
            },
            limits: limits(),
        });
        let l = limits();
        let mut prev = tr.reference();
        let mut t = 0.0;
        let mut stopped = false;
        while tr.is_busy() && t < 300.0 {
            if let Some((tc, _)) = tr.circle_time() {
                if tc > 30.0 && !stopped {
                    tr.stop_orbit();
                    stopped = true;
                }
            }
            let r = tr.step(1e-3);
            check_step(&prev, &r, &l, 1e-3, 1.0, t);
            if tr.on_circle() {
                // Nose to the centre.
                let to_c = -r.pos_enu.xy();
                assert!(wrap_pi(r.yaw - to_c.y.atan2(to_c.x)).abs() < 1e-6);
            }
            prev = r;
            t += 1e-3;
        }
        assert!(stopped && !tr.is_busy());
        assert!((prev.pos_enu.xy().norm() - 4.0).abs() < 1e-9 && prev.vel_enu.norm() < 1e-12);
    }
}
