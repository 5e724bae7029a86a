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

pub mod record;

use crate::control::{self, ControlInput, Controller, ControllerKind};
use crate::msg::{ControlOutput, QuadState, Reference};
use crate::params::Params;
use crate::plant::{Plant, PlantFault};
use crate::sensors::Sensors;

/// Why a simulation could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SetupError {
    #[error("SIM_RATE_HZ ({sim}) must be a multiple of CTL_RATE_HZ ({ctl})")]
    Rates { sim: u32, ctl: u32 },
    #[error("controller design failed: {0}")]
    Control(#[from] control::ControlError),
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

/// Plant, sensors and controller wired at fixed rates.
pub struct Sim {
    pub params: Params,
    pub plant: Plant,
    pub sensors: Sensors,
    pub controller: Box<dyn Controller>,
    pub kind: ControllerKind,
    /// Physics steps taken.
    pub steps: u64,
    /// Physics step, s.
    pub dt: f64,
    ctl_div: u64,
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
        Ok(Self {
            plant: Plant::new(&params, initial),
            sensors: Sensors::new(&params),
            controller,
            kind,
            steps: 0,
            dt: 1.0 / sim_hz as f64,
            ctl_div: (sim_hz / ctl_hz) as u64,
            meas: initial,
            out: ControlOutput::default(),
            active: false,
            params,
        })
    }

    /// Simulation time at the start of the next step, s.
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.dt
    }

    /// Simulation time in microseconds.
    pub fn time_us(&self) -> u64 {
        self.steps * (self.dt * 1e6).round() as u64
    }

    /// True when the next step runs the controller.
    pub fn is_control_tick(&self) -> bool {
        self.steps.is_multiple_of(self.ctl_div)
    }

    /// Advances one physics step. With `reference` the controller flies it;
    /// with `None` the motors are off (disarmed). The first step with a
    /// reference after one without resets the controller.
    pub fn step(&mut self, reference: Option<&Reference>) -> Result<(), Fault> {
        let t = self.time();
        if self.is_control_tick() {
            self.meas = self.sensors.measure(&self.plant.state);
            match reference {
                Some(r) => {
                    if !self.active {
                        self.controller.reset(&self.meas, r);
                        self.active = true;
                    }
                    let input = ControlInput {
                        t,
                        dt: self.dt * self.ctl_div as f64,
                        meas: &self.meas,
                        reference: r,
                    };
                    self.out = self.controller.update(&input);
                    if !self.out.rotor_cmd.iter().all(|w| w.is_finite()) {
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

    /// Sets a parameter and applies it live: `SIM_*` changes reach the plant
    /// and sensors at once; controller gains rebuild the controller (whose
    /// design may refuse, in which case the old value is restored).
    pub fn set_param(&mut self, name: &str, value: f64) -> Result<(), String> {
        let old = self.params.clone();
        self.params.set(name, value).map_err(|e| e.to_string())?;
        if name.starts_with("SIM_RATE") || name.starts_with("CTL_RATE") {
            self.params = old;
            return Err(format!("{name} can only be set at start-up"));
        }
        if name.starts_with("SIM_") {
            self.plant.apply_params(&self.params);
            self.sensors.apply_params(&self.params);
            return Ok(());
        }
        match control::build(self.kind, &self.params) {
            Ok(c) => {
                self.controller = c;
                // The next step resets the new design from the current state.
                self.active = false;
                Ok(())
            }
            Err(e) => {
                self.params = old;
                Err(e.to_string())
            }
        }
    }
}
