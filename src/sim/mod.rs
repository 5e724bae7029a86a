//! The closed loop: plant → sensors → controller → mixer → plant, stepped on
//! the simulation clock (an integer step counter; never the wall clock).
//!
//! Rates: physics at `SIM_RATE_HZ` (RK4, default 1 kHz), the controller every
//! `SIM_RATE_HZ / CTL_RATE_HZ` physics steps with the rotor commands held in
//! between (zero-order hold). The same [`Sim`] runs inside
//! [`crate::flight::Vehicle`], headless (`quadsitl fly`) and in the daemon.
//! Every step is checked here, once: a plant fault, a controller output that
//! is not finite, or a tracking error beyond [`DIVERGED_M`] ends the step with
//! a [`Fault`]. [`record`] is the one CSV schema of the loop.

pub mod analyze;
pub mod failure;
pub mod nav;
pub mod record;

use crate::control::{self, ControlInput, Controller, ControllerKind};
use crate::msg::{ControlOutput, QuadState, Reference};
use crate::params::{Apply, ParamError, Params};
use crate::plant::{Plant, PlantFault};
use crate::sensors::imu::ImuTruth;
use crate::sensors::Sensors;

/// Why a simulation could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetupError {
    #[error("SIM_RATE_HZ ({sim}) must be a multiple of CTL_RATE_HZ ({ctl})")]
    Rates { sim: u32, ctl: u32 },
    #[error("controller design failed: {0}")]
    Control(#[from] control::ControlError),
}

/// The paper's cascade is refused before flight when its loop linearised
/// about hover is unstable or its slow modes are under-damped
/// ([`analyze::check`]); the baselines have no such check.
fn design_check(kind: ControllerKind, p: &Params) -> Result<(), control::ControlError> {
    if kind != ControllerKind::SmdoHinf {
        return Ok(());
    }
    analyze::check(p).map_err(control::ControlError::Design)
}

/// Position error beyond which the flight counts as diverged, m.
pub const DIVERGED_M: f64 = 100.0;

/// Why a step failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Fault {
    #[error(transparent)]
    Plant(#[from] PlantFault),
    #[error("controller output is not finite")]
    ControllerNotFinite,
    #[error("diverged: position error {0:.0} m")]
    Tracking(f64),
}

/// Why a live parameter change was refused (the old value is kept).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetParamError {
    /// Unknown name, or a value the table refuses (range, type, NaN).
    #[error("{0}")]
    Invalid(#[from] ParamError),
    /// The row is [`Apply::StartUp`]: only `--param`, `--params` or the
    /// state file set it.
    #[error("{name} can only be set at start-up")]
    StartUpOnly { name: &'static str },
    /// The controller's design refused the new value.
    #[error("{0}")]
    Design(control::ControlError),
}

/// Plant, sensors and controller wired at fixed rates.
pub struct Sim {
    pub params: Params,
    pub plant: Plant,
    pub sensors: Sensors,
    /// Sensor models and estimator (`SIM_SENSORS=1`); `None` for the
    /// paper's measurement (truth plus white noise).
    pub nav: Option<Box<nav::Nav>>,
    pub controller: Box<dyn Controller>,
    pub kind: ControllerKind,
    /// Physics steps taken.
    pub steps: u64,
    /// Physics step, s.
    pub dt: f64,
    /// The step in µs, rounded once here: `time_us` runs every step (the
    /// sensors' clock) and `round` is a libm call of about 24 instructions.
    dt_us: u64,
    ctl_div: u64,
    /// The control period, s (`dt` times `ctl_div`, once here).
    ctl_dt: f64,
    /// Last measurement the controller saw.
    pub meas: QuadState,
    /// Last controller output (held between control ticks).
    pub out: ControlOutput,
    /// True while a reference is being tracked (motors running).
    active: bool,
}

impl Sim {
    pub fn new(
        params: Params,
        kind: ControllerKind,
        initial: QuadState,
    ) -> Result<Self, SetupError> {
        let sim_hz = params.get("SIM_RATE_HZ") as u32;
        let ctl_hz = params.get("CTL_RATE_HZ") as u32;
        if ctl_hz == 0 || !sim_hz.is_multiple_of(ctl_hz) {
            return Err(SetupError::Rates {
                sim: sim_hz,
                ctl: ctl_hz,
            });
        }
        let controller = control::build(kind, &params)?;
        design_check(kind, &params)?;
        let dt = 1.0 / sim_hz as f64;
        let ctl_div = (sim_hz / ctl_hz) as u64;
        Ok(Self {
            plant: Plant::new(&params, initial),
            sensors: Sensors::new(&params),
            nav: (params.get("SIM_SENSORS") != 0.0).then(|| Box::new(nav::Nav::new(&params))),
            controller,
            kind,
            steps: 0,
            dt,
            dt_us: (dt * 1e6).round() as u64,
            ctl_div,
            ctl_dt: dt * ctl_div as f64,
            meas: initial,
            out: ControlOutput::default(),
            active: false,
            params,
        })
    }

    /// Simulation time at the start of the next step, s.
    pub fn time(&self) -> f64 {
        // Through i64: one conversion instruction (cvtsi2sd) where u64 takes
        // six, read four times a step; the same value below 2^63 steps.
        self.steps as i64 as f64 * self.dt
    }

    /// Simulation time in microseconds.
    pub fn time_us(&self) -> u64 {
        self.steps * self.dt_us
    }

    /// True when the next step runs the controller.
    pub fn is_control_tick(&self) -> bool {
        // Controller at the physics rate (the default): no division.
        self.ctl_div == 1 || self.steps.is_multiple_of(self.ctl_div)
    }

    /// Advances one physics step. With `reference` the controller flies it;
    /// with `None` the motors are off (disarmed). The first step with a
    /// reference after one without resets the controller. Inlined into
    /// its one caller in the loop, [`crate::flight::Vehicle::advance`].
    #[inline]
    pub fn step(&mut self, reference: Option<&Reference>) -> Result<(), Fault> {
        let t = self.time();
        let t_us = self.time_us();
        if let Some(n) = &mut self.nav {
            let imu_truth = ImuTruth {
                omega_flu: self.plant.angular_rate_flu(),
                specific_force_flu: self.plant.specific_force_flu(),
            };
            n.step(t_us, &self.plant.state, &imu_truth);
        }
        if self.is_control_tick() {
            self.meas = match &self.nav {
                // Until the filter is aligned the last estimate stands (the
                // commander refuses to arm before it has converged).
                Some(n) => n.estimate().map_or(self.meas, |e| e.as_state()),
                None => self.sensors.measure(&self.plant.state),
            };
            match reference {
                Some(r) => {
                    if !self.active {
                        self.controller.reset(&self.meas, r);
                        self.active = true;
                    }
                    let input = ControlInput {
                        t,
                        dt: self.ctl_dt,
                        meas: &self.meas,
                        reference: r,
                    };
                    self.out = self.controller.update(&input);
                    if !crate::math::all_finite(self.out.rotor_cmd) {
                        return Err(Fault::ControllerNotFinite);
                    }
                }
                None => {
                    self.active = false;
                    self.out = ControlOutput::default();
                }
            }
        }
        self.plant.step(t, self.dt, &self.out.rotor_cmd)?;
        self.steps += 1;
        if let Some(r) = reference {
            // Squared: the root only when it fails.
            let e2 = (r.pos_enu - self.plant.state.pos_enu).norm_squared();
            if e2 > DIVERGED_M * DIVERGED_M {
                return Err(Fault::Tracking(e2.sqrt()));
            }
        }
        Ok(())
    }

    /// Sets a parameter and applies it live to what its table row names
    /// ([`Apply`]): plant and sensors re-read their parameters at once, the
    /// controller is redesigned (a design that fails refuses the change and
    /// keeps the old value); start-up-only rows are refused. Flight-stack
    /// rows are only stored here: the commander is outside the loop, so the
    /// row's [`Apply`] is returned for [`crate::flight::Vehicle::set_param`].
    pub fn set_param(&mut self, name: &str, value: f64) -> Result<Apply, SetParamError> {
        let def = Params::def(name).ok_or_else(|| ParamError::Unknown(name.to_string()))?;
        Params::check(def, value)?;
        let apply = def.apply;
        if apply == Apply::StartUp {
            return Err(SetParamError::StartUpOnly { name: def.name });
        }
        let old = self.params.clone();
        self.params.set(name, value)?;
        if apply.controller() {
            let built = control::build(self.kind, &self.params)
                .and_then(|c| design_check(self.kind, &self.params).map(|_| c));
            match built {
                Ok(c) => {
                    self.controller = c;
                    // The next step resets the new design from the current state.
                    self.active = false;
                }
                Err(e) => {
                    self.params = old;
                    return Err(SetParamError::Design(e));
                }
            }
        }
        if apply.plant() {
            self.plant.apply_params(&self.params);
        }
        if apply.sensors() {
            self.sensors.apply_params(&self.params);
            if let Some(n) = &mut self.nav {
                n.apply_params(&self.params);
            }
        }
        Ok(apply)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flying() -> Sim {
        let mut sim = Sim::new(
            Params::default(),
            ControllerKind::DEFAULT,
            QuadState::default(),
        )
        .unwrap();
        let r = Reference::hold(nalgebra::Vector3::new(0.0, 0.0, 1.0), 0.0);
        sim.step(Some(&r)).unwrap();
        assert!(sim.active);
        sim
    }

    #[test]
    fn a_live_change_reaches_what_its_row_names() {
        let mut sim = flying();
        // Plant only: the controller keeps running (not rebuilt).
        assert_eq!(sim.set_param("SIM_MOT_FAIL", 1.0), Ok(Apply::Plant));
        assert_eq!(sim.plant.motor_fail, 1);
        assert!(sim.active);
        // Flight stack only: stored, nothing in the loop rebuilt.
        assert_eq!(sim.set_param("MPC_XY_CRUISE", 3.0), Ok(Apply::FlightStack));
        assert_eq!(sim.params.get("MPC_XY_CRUISE"), 3.0);
        assert!(sim.active);
        // The airframe: the plant's mass and the controller's nominal model.
        assert_eq!(sim.set_param("SIM_MASS", 0.8), Ok(Apply::Airframe));
        assert_eq!(sim.plant.params.mass, sim.params.get("SIM_MASS"));
        assert!((sim.plant.params.mass - 0.8).abs() < 1e-6);
        assert!(!sim.active, "the controller was not redesigned");
        // PID's velocity limits are the flight stack's too.
        let mut pid =
            Sim::new(Params::default(), ControllerKind::Pid, QuadState::default()).unwrap();
        pid.step(Some(&Reference::hold(nalgebra::Vector3::zeros(), 0.0)))
            .unwrap();
        assert_eq!(
            pid.set_param("MPC_XY_VEL_MAX", 3.0),
            Ok(Apply::FlightStackAndController)
        );
        assert!(!pid.active, "PID kept the old velocity limit");
    }

    #[test]
    fn a_new_seed_restarts_the_noise_stream_and_an_old_one_does_not() {
        let noisy = |sim: &mut Sim| sim.sensors.measure(&QuadState::default()).pos_enu.x;
        let mut a = flying();
        a.set_param("SIM_NOISE_VAR", 0.01).unwrap();
        let first = noisy(&mut a);
        // Same seed again: the stream goes on.
        assert_eq!(a.set_param("SIM_SEED", 1.0), Ok(Apply::World));
        let second = noisy(&mut a);
        assert_ne!(first, second);
        // A new seed and then the first one back: the stream starts over.
        a.set_param("SIM_SEED", 2.0).unwrap();
        a.set_param("SIM_SEED", 1.0).unwrap();
        assert_eq!(noisy(&mut a), first);
    }

    #[test]
    fn a_live_gain_that_breaks_the_loop_is_refused_before_it_flies() {
        // SMC_K0 = 30 is inside the table's range but its loop, linearised
        // about hover, is unstable: refused, the old controller keeps flying.
        let mut sim = flying();
        match sim.set_param("SMC_K0", 30.0) {
            Err(SetParamError::Design(e)) => {
                assert!(e.to_string().contains("SMC_K0 = 30"), "{e}")
            }
            other => panic!("expected a design refusal, got {other:?}"),
        }
        assert_eq!(sim.params.get("SMC_K0"), 15.0);
        assert!(sim.active);
        assert_eq!(sim.set_param("SMC_K0", 7.5), Ok(Apply::Controller));
        // The baselines have no such check.
        let mut p = Params::default();
        p.set("SMC_K0", 30.0).unwrap();
        assert!(Sim::new(p.clone(), ControllerKind::Pid, QuadState::default()).is_ok());
        assert!(matches!(
            Sim::new(p, ControllerKind::SmdoHinf, QuadState::default()),
            Err(SetupError::Control(_))
        ));
    }

    #[test]
    fn refused_changes_are_typed_and_keep_the_old_value() {
        let mut sim = flying();
        assert_eq!(
            sim.set_param("CTL_RATE_HZ", 500.0),
            Err(SetParamError::StartUpOnly {
                name: "CTL_RATE_HZ"
            })
        );
        assert_eq!(sim.params.get("CTL_RATE_HZ"), 1000.0);
        // Inside the table's range, refused by the SMDO design at 1 kHz.
        assert!(matches!(
            sim.set_param("SMC_TAU", 0.001),
            Err(SetParamError::Design(_))
        ));
        assert_eq!(sim.params.get("SMC_TAU"), Params::default().get("SMC_TAU"));
        assert!(sim.active, "a refused design replaced the controller");
        assert!(matches!(
            sim.set_param("SIM_MASS", -1.0),
            Err(SetParamError::Invalid(ParamError::OutOfRange { .. }))
        ));
        assert!(matches!(
            sim.set_param("NOPE", 1.0),
            Err(SetParamError::Invalid(ParamError::Unknown(_)))
        ));
    }
}
