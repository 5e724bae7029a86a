//! The flight stack around the closed loop: [`commander`] (arming,
//! failsafes, dispatch), [`modes`] (the mode table and each mode's
//! behaviour), [`source`] (mission, offboard, orbit and scenario setpoint
//! sources) and [`Vehicle`], which steps commander and [`Sim`] together on
//! the simulation clock and publishes a [`VehicleStatus`] snapshot after
//! each step, command and parameter change. The snapshot is built lazily,
//! on the first read after a publish: the headless runner never reads it,
//! and the daemon reads it a few hundred times per second, not 1,000.
//!
//! Pure: no sockets, no wall clock. The daemon and the headless runner
//! (`crate::fly`) both step the vehicle at the physics rate (1 kHz) with
//! [`Vehicle::step`] (the headless runner with [`Vehicle::advance`], which
//! leaves the reference where it is instead of copying it out) and call
//! [`Vehicle::command`] / [`Vehicle::set_param`] / [`Vehicle::load_mission`]
//! when something arrives; only the pacing and the link differ. Telemetry
//! reads [`Vehicle::status`] only; the references flown come from
//! [`crate::trajectory`].

pub mod commander;
pub mod failsafe;
pub mod geofence;
pub mod land_detector;
pub mod modes;
pub mod source;
pub mod status;
pub mod sticks;

use nalgebra::Vector3;

pub use commander::{
    BatteryLevel, Command, Commander, Denied, DenyKind, Event, Inputs, LandedState, Severity,
};
pub use modes::FlightMode;
pub use source::{Source, SourceKind, SourceTarget};
pub use status::VehicleStatus;

use crate::control::ControllerKind;
use crate::mission::Mission;
use crate::msg::{QuadState, Reference};
use crate::params::Params;
use crate::scenario::TrajectorySpec;
use crate::sim::record::{loop_row, Row};
pub use crate::sim::SetParamError;
use crate::sim::{SetupError, Sim};
use source::{MissionSource, ScenarioSource};

/// Plant + controller + flight stack.
pub struct Vehicle {
    /// Plant, sensors and controller: internals, read by nobody outside the
    /// flight stack (telemetry reads [`Vehicle::status`]).
    sim: Sim,
    pub commander: Commander,
    kind: ControllerKind,
    /// Plant faults since start.
    pub faults: u32,
    /// The snapshot of the last [`Vehicle::publish`], built on first read
    /// (building it every step cost about 400 instructions, 7 % of a
    /// headless step).
    status: std::cell::OnceCell<VehicleStatus>,
    /// Hover thrust of the nominal model (what the controller assumes, not
    /// the plant), N: the land detector's thrust scale.
    hover_n: f64,
    /// The injected world faults the flight stack's inputs pass through
    /// (`SIM_BAT_FAIL`, `SIM_RC_FAIL`).
    world: WorldFaults,
}

/// Faults between the world and the autopilot's inputs that are not a
/// sensor model's: the power module's reading and the RC radio.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct WorldFaults {
    battery: crate::sensors::fault::BatteryFault,
    rc_off: bool,
}

impl WorldFaults {
    fn from_params(p: &Params) -> Self {
        Self {
            battery: crate::sensors::fault::BatteryFault::from_param(p.get("SIM_BAT_FAIL")),
            rc_off: p.get("SIM_RC_FAIL") != 0.0,
        }
    }
}

impl Vehicle {
    /// A disarmed vehicle standing at the local origin (home).
    pub fn new(params: Params, kind: ControllerKind) -> Result<Self, SetupError> {
        Self::with_state(params, kind, QuadState::default())
    }

    /// A disarmed vehicle starting in `initial` (a scenario's initial state);
    /// home is where it starts.
    pub fn with_state(
        params: Params,
        kind: ControllerKind,
        initial: QuadState,
    ) -> Result<Self, SetupError> {
        let commander = Commander::new(&params, initial.pos_enu);
        let sim = Sim::new(params, kind, initial)?;
        let hover_n = hover_thrust(&sim.params);
        let world = WorldFaults::from_params(&sim.params);
        Ok(Self {
            sim,
            commander,
            kind,
            faults: 0,
            status: std::cell::OnceCell::new(),
            hover_n,
            world,
        })
    }

    /// The published status (as of the last step, command or parameter change).
    pub fn status(&self) -> &VehicleStatus {
        self.status
            .get_or_init(|| Self::status_of(&self.sim, &self.commander, self.faults, self.world))
    }

    /// The parameter table (PARAM_* messages read and write it).
    pub fn params(&self) -> &Params {
        &self.sim.params
    }

    /// Physics step, s.
    pub fn dt(&self) -> f64 {
        self.sim.dt
    }

    /// The closed loop, read-only: for the headless runner's metrics and
    /// records on the true state. Telemetry reads [`Vehicle::status`].
    pub fn sim(&self) -> &Sim {
        &self.sim
    }

    /// The current loop state as one flight-record row (truth, measurement,
    /// reference, controller outputs, injected disturbance, the failsafe in
    /// control and the fence breaches; the [`crate::sim::record`] columns).
    /// Without a reference, the row holds the true pose.
    pub fn record_row(&self) -> Row {
        let r = self
            .commander
            .last_reference()
            .unwrap_or_else(|| Reference::hold(self.truth().pos_enu, self.truth().euler.z));
        self.row_with(&r)
    }

    /// [`Vehicle::record_row`] against reference `r`.
    pub fn row_with(&self, r: &Reference) -> Row {
        let mut row = loop_row(&self.sim, r);
        let k = crate::sim::record::FAILSAFE_COLUMN;
        row[k] = self.commander.failsafe().map_or(0, |(t, _)| t.code()) as f64;
        row[k + 1] = self.commander.fence_breaches() as f64;
        row
    }

    /// Refreshes [`Vehicle::status`] from the sim and the commander. `step`,
    /// `command` and `set_param` call it; a caller that changes the commander
    /// directly (plugging setpoint sources in or out) calls it afterwards.
    pub fn publish(&mut self) {
        // Nothing between a publish and the next read changes what the
        // snapshot is built from (every mutator publishes), so building it
        // at the read gives the same snapshot.
        self.status.take();
    }

    fn status_of(sim: &Sim, c: &Commander, faults: u32, world: WorldFaults) -> VehicleStatus {
        let plant = &sim.plant;
        let armed = c.armed();
        // PREARM_CHECK health: only worth evaluating while disarmed.
        let prearm_check = armed || {
            let inp = Inputs {
                t: sim.time(),
                state: &sim.meas,
                // Disarmed: the land detector is not consulted.
                thrust: 0.0,
                link_ok: true,
                nav_ok: nav_ok(sim),
                gps_lost: gps_lost(sim),
                battery: battery_reading(sim, world).0,
            };
            c.prearm(&inp).is_ok()
        };
        // Throttle as the collective thrust's share of the rotors' maximum.
        let thrust_max = 4.0 * plant.params.kt * plant.params.rotor_max.powi(2);
        VehicleStatus {
            t: sim.time(),
            time_us: sim.time_us(),
            steps: sim.steps,
            measured: sim.meas,
            truth: plant.state,
            armed,
            mode: c.mode(),
            in_air: c.in_air(),
            landed: c.landed_state(),
            home: c.home(),
            target: c.target(),
            reference: c.last_reference(),
            fault: c.fault().is_some(),
            link_lost: c.link_lost(),
            failsafe: c.failsafe(),
            fence_breaches: c.fence_breaches(),
            prearm_check,
            throttle: sim.out.wrench_sp.thrust / thrust_max,
            rotor_speed: plant.rotor_applied,
            rotor_max: plant.params.rotor_max,
            dist_est: sim.out.dist_est,
            faults,
            mission: c
                .mission()
                .map(|m| m.progress(c.mode() == FlightMode::Mission)),
            battery: {
                let b = &plant.battery;
                let (remaining, voltage) = battery_reading(sim, world);
                status::BatteryStatus {
                    voltage,
                    current: b.current,
                    remaining,
                    drawn_mah: b.drawn_c / 3.6,
                    cells: b.cells(),
                    finite: b.finite(),
                    level: c.battery_level(),
                }
            },
            nav: sim.nav.as_ref().map(|n| {
                let e = n.estimate();
                status::NavStatus {
                    imu: n.imu,
                    gps: n.gps,
                    baro: n.baro,
                    mag: n.mag,
                    est: n.status(),
                    ratios: n.test_ratios(),
                    pos_var: e.map_or(Vector3::repeat(1e4), |e| e.pos_var),
                    vel_var: e.map_or(Vector3::repeat(1e2), |e| e.vel_var),
                    gps_off: n.suite.gps.is_off(),
                }
            }),
        }
    }

    /// Measured state (what telemetry reports).
    pub fn measured(&self) -> &QuadState {
        &self.sim.meas
    }

    /// True state of the plant.
    pub fn truth(&self) -> &QuadState {
        &self.sim.plant.state
    }

    /// Measured state, thrust set-point (over hover) and sim time: the
    /// commander's inputs.
    fn snapshot(&self) -> (QuadState, f64, f64) {
        (self.sim.meas, self.thrust_over_hover(), self.sim.time())
    }

    /// The controller's thrust set-point over the hover thrust.
    fn thrust_over_hover(&self) -> f64 {
        self.sim.out.wrench_sp.thrust / self.hover_n
    }

    /// True when the state estimate is usable (always with the paper's
    /// measurement; with the estimator once it has converged).
    pub fn nav_ok(&self) -> bool {
        nav_ok(&self.sim)
    }

    /// One physics step; returns the reference flown during it (`None`:
    /// motors off). A fault (plant, controller or divergence, judged by
    /// [`Sim::step`]) disarms, latches the reason for the ground station and
    /// puts the vehicle back on the ground where it was, so the daemon keeps
    /// running; the reason and the sim time are returned in `Err`.
    pub fn step(&mut self, link_ok: bool) -> Result<Option<Reference>, StepFault> {
        self.advance(link_ok)?;
        Ok(self.commander.last_reference())
    }

    /// [`Vehicle::step`] without copying the reference out (136 bytes): for
    /// the headless runner, which reads the reference where it is
    /// ([`Commander::last_reference`], the scenario source).
    pub fn advance(&mut self, link_ok: bool) -> Result<(), StepFault> {
        // The commander reads the measurement in place (the sim is not
        // stepped until the commander is done).
        let inp = Inputs {
            t: self.sim.time(),
            state: &self.sim.meas,
            thrust: self.thrust_over_hover(),
            link_ok,
            nav_ok: nav_ok(&self.sim),
            gps_lost: gps_lost(&self.sim),
            battery: battery_reading(&self.sim, self.world).0,
        };
        let r = self.commander.update(&inp, self.sim.dt);
        if let Err(e) = self.sim.step(r) {
            let fault = StepFault {
                reason: e.to_string(),
                t: self.sim.time(),
            };
            self.faults += 1;
            self.commander.fault_stop(&fault.reason, fault.t);
            self.reset_on_ground();
            self.publish();
            return Err(fault);
        }
        self.publish();
        Ok(())
    }

    /// The loop (read-only) and the commander together, for a runner that
    /// reads the one while it polls the other: the headless runner measures
    /// the loop against the scenario source's reference, lent in place.
    pub fn sim_and_commander(&mut self) -> (&Sim, &mut Commander) {
        (&self.sim, &mut self.commander)
    }

    fn reset_on_ground(&mut self) {
        let p = self.sim.plant.state.pos_enu;
        let pos = if p.x.is_finite() && p.y.is_finite() {
            Vector3::new(p.x, p.y, 0.0)
        } else {
            Vector3::zeros()
        };
        let initial = QuadState {
            pos_enu: pos,
            ..Default::default()
        };
        let steps = self.sim.steps;
        // The same parameters built this controller before, so this succeeds;
        // if it ever did not, keeping the old (grounded, disarmed) sim is safe.
        if let Ok(mut sim) = Sim::new(self.sim.params.clone(), self.kind, initial) {
            // Keep the clock running: telemetry timestamps must not jump back.
            sim.steps = steps;
            self.sim = sim;
        }
    }

    /// Applies a command with the current state. With the RC signal failed
    /// (`SIM_RC_FAIL`) stick samples never reach the commander.
    pub fn command(&mut self, cmd: Command, link_ok: bool) -> Result<(), Denied> {
        if self.world.rc_off && matches!(cmd, Command::Sticks(_)) {
            return Ok(());
        }
        let (state, thrust, t) = self.snapshot();
        let inp = Inputs {
            t,
            state: &state,
            thrust,
            link_ok,
            nav_ok: nav_ok(&self.sim),
            gps_lost: gps_lost(&self.sim),
            battery: battery_reading(&self.sim, self.world).0,
        };
        let res = self.commander.handle(cmd, &inp);
        self.publish();
        res
    }

    /// The home altitude AMSL, m, for the barometer model (the daemon's
    /// `--home`; headless flights keep sea level).
    pub fn set_home_amsl(&mut self, amsl_m: f64) {
        if let Some(n) = &mut self.sim.nav {
            n.suite.baro.set_home_amsl(amsl_m);
        }
    }

    /// Plugs a setpoint source into the commander, replacing one of the
    /// same kind (the offboard stream, DO_ORBIT).
    pub fn plug(&mut self, src: Source) {
        self.commander.set_source(src);
        self.publish();
    }

    /// Removes a setpoint source; the mode that followed it falls back to
    /// Hold.
    pub fn unplug(&mut self, kind: SourceKind) {
        self.commander.remove_source(kind);
        self.publish();
    }

    /// Installs a validated mission as Mission mode's source (replacing any
    /// earlier one): what the mission server does after an upload, and what
    /// `quadsitl fly FILE.plan` does before arming.
    pub fn load_mission(&mut self, mission: Mission) {
        let src = MissionSource::new(mission, &self.sim.params);
        self.plug(Source::Mission(src));
    }

    /// Replaces the geofence zones (a fence upload; empty: no zones, the
    /// GF_MAX_* limits still apply).
    pub fn set_fence(&mut self, zones: Vec<crate::mission::fence::Zone>) {
        self.commander.geofence.set_zones(zones);
        self.publish();
    }

    /// Replaces the rally points (ENU, m) an RTL may go to.
    pub fn set_rally(&mut self, points: Vec<Vector3<f64>>) {
        self.commander.set_rally(points);
        self.publish();
    }

    /// Removes the mission (MISSION_CLEAR_ALL); Mission mode falls back to Hold.
    pub fn clear_mission(&mut self) {
        self.unplug(SourceKind::Mission);
    }

    /// Makes item `seq` the mission's current one (MISSION_SET_CURRENT);
    /// false when there is no mission or no such item.
    pub fn set_mission_current(&mut self, seq: u16) -> bool {
        let ok = self
            .commander
            .mission_mut()
            .is_some_and(|m| m.exec.set_current(seq));
        self.publish();
        ok
    }

    /// Plugs a scenario reference in and selects Scenario mode (headless).
    pub fn load_scenario(&mut self, reference: TrajectorySpec) -> Result<(), Denied> {
        self.plug(Source::Scenario(ScenarioSource::new(reference)));
        self.command(Command::SetMode(FlightMode::Scenario), true)
    }

    /// Pre-arm check result now.
    pub fn prearm(&self) -> Result<(), Denied> {
        let (state, thrust, t) = self.snapshot();
        let inp = Inputs {
            t,
            state: &state,
            thrust,
            link_ok: true,
            nav_ok: nav_ok(&self.sim),
            gps_lost: gps_lost(&self.sim),
            battery: battery_reading(&self.sim, self.world).0,
        };
        self.commander.prearm(&inp)
    }

    /// MAV_CMD_INJECT_FAILURE: refused while `SYS_FAILURE_EN` is 0, else
    /// the fault parameters of [`crate::sim::failure::plan`] are set (the
    /// commander learns of the failure only through its sensors). Returns
    /// the plan: its STATUSTEXT, and for the MAVLink signal what the link
    /// layer must do (a vehicle has no link of its own).
    pub fn inject_failure(
        &mut self,
        unit: u32,
        kind: u32,
        instance: u32,
    ) -> Result<crate::sim::failure::Plan, crate::sim::failure::Refused> {
        use crate::sim::failure::{plan, Refused};
        if self.sim.params.get("SYS_FAILURE_EN") == 0.0 {
            return Err(Refused::Disabled);
        }
        let p = plan(unit, kind, instance, self.sim.nav.is_some())?;
        for (name, v) in &p.sets {
            self.set_param(name, *v)
                .map_err(|e| Refused::Unsupported(format!("{name}: {e}")))?;
        }
        Ok(p)
    }

    /// Sets a parameter and applies it live to what its table row names:
    /// [`Sim::set_param`] stores it and reaches plant, sensors and controller;
    /// flight-stack rows then reach the commander.
    pub fn set_param(&mut self, name: &str, value: f64) -> Result<(), SetParamError> {
        let applied = self.sim.set_param(name, value);
        if applied.as_ref().is_ok_and(|a| a.flight_stack()) {
            self.commander.apply_params(&self.sim.params);
        }
        self.hover_n = hover_thrust(&self.sim.params);
        self.world = WorldFaults::from_params(&self.sim.params);
        self.publish();
        applied.map(|_| ())
    }
}

/// Hover thrust of the nominal model, N.
fn hover_thrust(p: &Params) -> f64 {
    p.get("SIM_MASS") * crate::model::G
}

/// What the power module reports: (remaining 0..1, voltage V).
fn battery_reading(sim: &Sim, world: WorldFaults) -> (f64, f64) {
    let b = &sim.plant.battery;
    if world.battery == crate::sensors::fault::BatteryFault::Ok {
        return (b.remaining(), b.voltage);
    }
    world
        .battery
        .read(b.remaining(), b.voltage, f64::from(b.cells()))
}

/// Whether the loop's state estimate is usable.
fn nav_ok(sim: &Sim) -> bool {
    sim.nav.as_ref().is_none_or(|n| n.status().converged)
}

/// Whether the estimator has lost GPS.
fn gps_lost(sim: &Sim) -> bool {
    sim.nav.as_ref().is_some_and(|n| n.status().gps_lost)
}

/// A fault that stopped the vehicle: why, and the sim time, s.
#[derive(Debug, Clone, PartialEq)]
pub struct StepFault {
    pub reason: String,
    pub t: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fly(v: &mut Vehicle, secs: f64) {
        for _ in 0..(secs / v.sim.dt) as usize {
            let _ = v.step(true);
        }
    }

    /// The paper's measurement (no estimator to wait for, and centimetre
    /// figures not hidden by the GPS's metre-level error): these tests are
    /// about the flight stack, `tests/closed_loop_ekf.rs` about the sensors.
    fn paper_params() -> Params {
        let mut p = Params::default();
        p.set("SIM_SENSORS", 0.0).unwrap();
        p
    }

    #[test]
    fn closed_loop_takeoff_hold_land_on_the_real_plant() {
        let mut v = Vehicle::new(paper_params(), ControllerKind::ALL[0]).unwrap();
        v.command(Command::Arm { force: false }, true).unwrap();
        v.command(Command::Takeoff { alt_rel: Some(3.0) }, true)
            .unwrap();
        fly(&mut v, 8.0);
        assert_eq!(v.commander.mode(), FlightMode::Hold);
        assert!((v.truth().pos_enu.z - 3.0).abs() < 0.2, "{:?}", v.truth());
        fly(&mut v, 3.0);
        assert!((v.truth().pos_enu - Vector3::new(0.0, 0.0, 3.0)).norm() < 0.1);
        v.command(Command::Land, true).unwrap();
        fly(&mut v, 12.0);
        assert!(v.sim.plant.on_ground);
        assert!(!v.commander.armed());
        assert_eq!(v.faults, 0);
    }

    #[test]
    fn the_status_is_published_after_each_step_and_command() {
        let mut v = Vehicle::new(paper_params(), ControllerKind::ALL[0]).unwrap();
        assert_eq!(v.status().steps, 0);
        assert!(!v.status().armed && v.status().prearm_check);
        v.command(Command::Arm { force: false }, true).unwrap();
        // A command shows at once, not only after the next step.
        assert!(v.status().armed);
        v.command(Command::Takeoff { alt_rel: Some(2.0) }, true)
            .unwrap();
        assert_eq!(v.status().mode, FlightMode::Takeoff);
        fly(&mut v, 1.0);
        let s = *v.status();
        assert_eq!(s.steps, v.sim.steps);
        assert_eq!(s.t, v.sim.time());
        assert_eq!(s.time_us, v.sim.time_us());
        assert_eq!(s.measured, v.sim.meas);
        assert_eq!(s.truth, v.sim.plant.state);
        assert_eq!(s.rotor_speed, v.sim.plant.rotor_applied);
        assert_eq!(s.dist_est, v.sim.out.dist_est);
        assert_eq!(s.reference, v.commander.last_reference());
        assert!(s.in_air && s.throttle > 0.2 && s.throttle < 1.0, "{s:?}");
        v.step(true).unwrap();
        assert_eq!(v.status().steps, s.steps + 1);
        assert!(v.status().t > s.t);
    }

    #[test]
    fn flight_stack_params_do_not_touch_the_controller() {
        let mut v = Vehicle::new(Params::default(), ControllerKind::ALL[0]).unwrap();
        v.set_param("MIS_TAKEOFF_ALT", 4.0).unwrap();
        assert_eq!(v.sim.params.get("MIS_TAKEOFF_ALT"), 4.0);
        assert!(matches!(
            v.set_param("MIS_TAKEOFF_ALT", -3.0),
            Err(SetParamError::Invalid(_))
        ));
        assert_eq!(
            v.set_param("SIM_RATE_HZ", 500.0),
            Err(SetParamError::StartUpOnly {
                name: "SIM_RATE_HZ"
            })
        );
        assert_eq!(v.sim.params.get("SIM_RATE_HZ"), 1000.0);
        assert!(v.set_param("NOPE", 1.0).is_err());
    }

    #[test]
    fn a_plant_fault_disarms_and_resets_on_the_ground() {
        let mut v = Vehicle::new(paper_params(), ControllerKind::ALL[0]).unwrap();
        v.command(Command::Arm { force: false }, true).unwrap();
        v.command(Command::Takeoff { alt_rel: Some(5.0) }, true)
            .unwrap();
        fly(&mut v, 6.0);
        // All four motors fail: the vehicle falls and crashes.
        v.set_param("SIM_MOT_FAIL", 15.0).unwrap();
        fly(&mut v, 4.0);
        assert_eq!(v.faults, 1);
        assert!(!v.commander.armed());
        assert!(v.commander.fault().is_some());
        assert!(v.sim.plant.on_ground);
        assert!(v.prearm().is_err());
    }
}
