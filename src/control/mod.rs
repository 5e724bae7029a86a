//! Controllers: every one maps (measured state, reference) → rotor speeds,
//! behind the [`Controller`] trait, so `--controller` switches them on the
//! same plant, allocator, rates and noise.
//!
//! - [`smdo_hinf`] (default): the paper's SMDO translation control
//!   ([`smdo`]) with the nonlinear H∞ attitude controller ([`hinf`]);
//! - [`se3`]: geometric SE(3) baseline (Lee, Leok & McClamroch 2010);
//! - [`pid`]: PX4-style cascade (position P → velocity PID → thrust vector →
//!   attitude P → rate PID), the comparison baseline.
//!
//! All of them share [`inversion`] (virtual acceleration → U1, φ_c, θ_c) and
//! [`mixer`] (wrench → rotor speeds with PX4-style saturation).

pub mod complementary;
pub mod hinf;
pub mod inversion;
pub mod mixer;
pub mod pid;
pub mod se3;
pub mod smdo;
pub mod smdo_hinf;

use std::fmt;
use std::str::FromStr;

use crate::msg::{ControlOutput, QuadState, Reference};
use crate::params::Params;

/// One control tick's inputs.
#[derive(Debug, Clone, Copy)]
pub struct ControlInput<'a> {
    /// Simulation time, s.
    pub t: f64,
    /// Control period, s.
    pub dt: f64,
    /// Measured state (never the truth).
    pub meas: &'a QuadState,
    /// Reference to track.
    pub reference: &'a Reference,
}

/// A flight controller: pure, stepped by the caller at a fixed rate.
pub trait Controller: Send {
    /// Short name as accepted by `--controller`.
    fn name(&self) -> &'static str;
    /// Clears internal state (integrators, observers, filters) so that the
    /// controller starts from `meas` tracking `reference` (arming, takeoff).
    fn reset(&mut self, meas: &QuadState, reference: &Reference);
    /// One control tick.
    fn update(&mut self, input: &ControlInput) -> ControlOutput;
}

/// Which controller to build. `--controller` takes the names of
/// [`ControllerKind::as_str`] (clap's `ValueEnum`, kept equal by a test).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ControllerKind {
    /// The paper's SMDO + nonlinear H∞ (the default).
    #[value(name = "smdo-hinf")]
    SmdoHinf,
    /// PX4-style cascaded PID baseline.
    #[value(name = "pid")]
    Pid,
    /// Geometric SE(3) baseline (Lee et al. 2010, RotorPy gains).
    #[value(name = "se3")]
    Se3,
}

impl ControllerKind {
    pub const ALL: &'static [ControllerKind] = &[
        ControllerKind::SmdoHinf,
        ControllerKind::Pid,
        ControllerKind::Se3,
    ];

    /// What `fly`, `bench` and `run` use when `--controller` is not given:
    /// the paper's controller.
    pub const DEFAULT: ControllerKind = ControllerKind::SmdoHinf;

    pub const fn as_str(&self) -> &'static str {
        match self {
            ControllerKind::SmdoHinf => "smdo-hinf",
            ControllerKind::Pid => "pid",
            ControllerKind::Se3 => "se3",
        }
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        <Self as clap::ValueEnum>::from_str(s, false).map_err(|_| {
            let names: Vec<_> = ControllerKind::ALL.iter().map(|k| k.as_str()).collect();
            format!(
                "unknown controller '{s}' (expected one of: {})",
                names.join(", ")
            )
        })
    }
}

/// Why a controller could not be built from the parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("{0}")]
    Design(String),
}

/// Builds a controller of `kind` from the parameters, at the control rate
/// `CTL_RATE_HZ`.
pub fn build(kind: ControllerKind, p: &Params) -> Result<Box<dyn Controller>, ControlError> {
    let dt = 1.0 / p.get("CTL_RATE_HZ");
    match kind {
        ControllerKind::SmdoHinf => Ok(Box::new(smdo_hinf::SmdoHinf::new(p, dt)?)),
        ControllerKind::Pid => Ok(Box::new(pid::PidController::new(p, dt))),
        ControllerKind::Se3 => Ok(Box::new(se3::Se3Controller::new(p, dt))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    #[test]
    fn command_line_names_are_the_display_names() {
        assert_eq!(ControllerKind::value_variants(), ControllerKind::ALL);
        for k in ControllerKind::ALL {
            let v = k.to_possible_value().unwrap();
            assert_eq!(v.get_name(), k.as_str());
            assert_eq!(k.as_str().parse::<ControllerKind>(), Ok(*k));
        }
        let e = "lqr".parse::<ControllerKind>().unwrap_err();
        assert!(
            e.contains("lqr") && e.contains("smdo-hinf, pid, se3"),
            "{e}"
        );
    }
}
