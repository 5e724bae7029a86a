//! The flight stack around the closed loop: [`commander`] (arming, modes,
//! failsafes), [`setpoint`] (smooth reference generator) and [`Vehicle`],
//! which steps commander and [`Sim`] together on the simulation clock and
//! publishes a [`VehicleStatus`] snapshot after each step.
//!
//! Pure: no sockets, no wall clock. The daemon calls [`Vehicle::step`] at
//! the physics rate and [`Vehicle::command`] / [`Vehicle::set_param`] when
//! the link delivers something; the tests below do the same without sockets.
//! Telemetry reads [`Vehicle::status`] only.

pub mod commander;
pub mod offboard;
pub mod setpoint;
pub mod status;

use nalgebra::Vector3;

pub use commander::{
    Command, Commander, Denied, Event, FlightMode, Inputs, LandedState, SetpointSource, Severity,
    SourceTarget,
};
pub use status::VehicleStatus;

use crate::control::ControllerKind;
use crate::msg::{QuadState, Reference};
use crate::params::{ParamError, Params};
use crate::sim::flight::{loop_row, Row};
use crate::sim::{SetupError, Sim};

/// Parameters the flight stack reads; setting them never rebuilds the controller.
const FLIGHT_STACK_MPC: &[&str] = &[
    "MPC_XY_CRUISE",
    "MPC_XY_VEL_MAX",
    "MPC_Z_VEL_MAX_UP",
    "MPC_Z_VEL_MAX_DN",
    "MPC_ACC_HOR",
    "MPC_ACC_VERT",
    "MPC_LAND_SPEED",
    "MPC_JERK_AUTO",
    "MPC_YAWRAUTO_MAX",
];

/// True for parameters of the flight stack (not plant, not controller).
pub fn is_flight_stack_param(name: &str) -> bool {
    ["MIS_", "RTL_", "NAV_", "COM_", "SYS_", "MAV_"]
        .iter()
        .any(|g| name.starts_with(g))
        || FLIGHT_STACK_MPC.contains(&name)
}

/// Why a parameter change was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetParamError {
    #[error("{0}")]
    Invalid(#[from] ParamError),
    #[error("{0}")]
    Refused(String),
}

/// Plant + controller + flight stack.
pub struct Vehicle {
    /// Plant, sensors and controller: internals, read by nobody outside the
    /// flight stack (telemetry reads [`Vehicle::status`]).
    sim: Sim,
    pub commander: Commander,
    kind: ControllerKind,
    /// Plant faults since start.
    pub faults: u32,
    /// The snapshot of the last [`Vehicle::publish`].
    status: VehicleStatus,
}

impl Vehicle {
    /// A disarmed vehicle standing at the local origin (home).
    pub fn new(params: Params, kind: ControllerKind) -> Result<Self, SetupError> {
        let commander = Commander::new(&params, Vector3::zeros());
        let sim = Sim::new(params, kind, QuadState::default())?;
        let status = Self::status_of(&sim, &commander, 0);
        Ok(Self {
            sim,
            commander,
            kind,
            faults: 0,
            status,
        })
    }

    /// The published status (as of the last step, command or parameter change).
    pub fn status(&self) -> &VehicleStatus {
        &self.status
    }

    /// The parameter table (PARAM_* messages read and write it).
    pub fn params(&self) -> &Params {
        &self.sim.params
    }

    /// Physics step, s.
    pub fn dt(&self) -> f64 {
        self.sim.dt
    }

    /// The current loop state as one flight-record row (truth, measurement,
    /// reference, controller outputs, injected disturbance; `sim::flight`'s
    /// CSV columns). Without a reference, the row holds the true pose.
    pub fn record_row(&self) -> Row {
        let r = self
            .commander
            .last_reference()
            .unwrap_or_else(|| Reference::hold(self.truth().pos_enu, self.truth().euler.z));
        loop_row(&self.sim, &r)
    }

    /// Refreshes [`Vehicle::status`] from the sim and the commander. `step`,
    /// `command` and `set_param` call it; a caller that changes the commander
    /// directly (plugging setpoint sources in or out) calls it afterwards.
    pub fn publish(&mut self) {
        self.status = Self::status_of(&self.sim, &self.commander, self.faults);
    }

    fn status_of(sim: &Sim, c: &Commander, faults: u32) -> VehicleStatus {
        let plant = &sim.plant;
        let armed = c.armed();
        // PREARM_CHECK health: only worth evaluating while disarmed.
        let prearm_check = armed || {
            let inp = Inputs {
                t: sim.time(),
                state: &sim.meas,
                on_ground: plant.on_ground,
                link_ok: true,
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
            prearm_check,
            throttle: sim.out.wrench_sp.thrust / thrust_max,
            rotor_speed: plant.rotor_applied,
            rotor_max: plant.params.rotor_max,
            dist_est: sim.out.dist_est,
            faults,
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

    /// Measured state, ground contact and sim time: the commander's inputs.
    fn snapshot(&self) -> (QuadState, bool, f64) {
        (self.sim.meas, self.sim.plant.on_ground, self.sim.time())
    }

    /// One physics step. A plant fault disarms, latches the reason for the
    /// ground station and puts the vehicle back on the ground where it was,
    /// so the daemon keeps running.
    pub fn step(&mut self, link_ok: bool) {
        let (state, on_ground, t) = self.snapshot();
        let inp = Inputs {
            t,
            state: &state,
            on_ground,
            link_ok,
        };
        let r = self.commander.update(&inp, self.sim.dt);
        let res = self.sim.step(r.as_ref());
        let bad_output = !self.sim.out.rotor_cmd.iter().all(|w| w.is_finite());
        let fault = match res {
            Err(e) => Some(e.to_string()),
            Ok(()) if bad_output => Some("controller output is not finite".to_string()),
            Ok(()) => None,
        };
        if let Some(reason) = fault {
            self.faults += 1;
            self.commander.fault_stop(&reason, self.sim.time());
            self.reset_on_ground();
        }
        self.publish();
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

    /// Applies a command with the current state.
    pub fn command(&mut self, cmd: Command, link_ok: bool) -> Result<(), Denied> {
        let (state, on_ground, t) = self.snapshot();
        let inp = Inputs {
            t,
            state: &state,
            on_ground,
            link_ok,
        };
        let res = self.commander.handle(cmd, &inp);
        self.publish();
        res
    }

    /// Pre-arm check result now.
    pub fn prearm(&self) -> Result<(), Denied> {
        let (state, on_ground, t) = self.snapshot();
        let inp = Inputs {
            t,
            state: &state,
            on_ground,
            link_ok: true,
        };
        self.commander.prearm(&inp)
    }

    /// Sets a parameter and applies it live. Flight-stack parameters reach the
    /// commander; every other one goes through [`Sim::set_param`] (plant at
    /// once, controller rebuilt or the change refused).
    pub fn set_param(&mut self, name: &str, value: f64) -> Result<(), SetParamError> {
        if Params::def(name).is_none() {
            return Err(ParamError::Unknown(name.to_string()).into());
        }
        if is_flight_stack_param(name) {
            self.sim.params.set(name, value)?;
            self.commander.apply_params(&self.sim.params);
            self.publish();
            return Ok(());
        }
        // Validate first so range errors come back typed.
        let mut probe = self.sim.params.clone();
        probe.set(name, value)?;
        let res = self
            .sim
            .set_param(name, value)
            .map_err(SetParamError::Refused);
        self.publish();
        res
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fly(v: &mut Vehicle, secs: f64) {
        for _ in 0..(secs / v.sim.dt) as usize {
            v.step(true);
        }
    }

    #[test]
    fn closed_loop_takeoff_hold_land_on_the_real_plant() {
        let mut v = Vehicle::new(Params::default(), ControllerKind::ALL[0]).unwrap();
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
        let mut v = Vehicle::new(Params::default(), ControllerKind::ALL[0]).unwrap();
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
        v.step(true);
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
        assert!(matches!(
            v.set_param("SIM_RATE_HZ", 500.0),
            Err(SetParamError::Refused(_))
        ));
        assert!(v.set_param("NOPE", 1.0).is_err());
    }

    #[test]
    fn a_plant_fault_disarms_and_resets_on_the_ground() {
        let mut v = Vehicle::new(Params::default(), ControllerKind::ALL[0]).unwrap();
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
