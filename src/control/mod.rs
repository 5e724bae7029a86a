//! Controllers: every one maps (measured state, reference) → rotor speeds,
//! behind the [`Controller`] trait, so `--controller` switches them on the
//! same plant, allocator, rates and noise.
//!
//! - [`pid`]: PX4-style cascade (position P → velocity PID → thrust vector →
//!   attitude P → rate PID), the comparison baseline.
//!
//! All of them share [`inversion`] (virtual acceleration → U1, φ_c, θ_c) and
//! [`mixer`] (wrench → rotor speeds with PX4-style saturation).

pub mod inversion;
pub mod mixer;
pub mod pid;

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

/// Which controller to build.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerKind {
    /// PX4-style cascaded PID baseline.
    Pid,
}

impl ControllerKind {
    pub const ALL: &'static [ControllerKind] = &[ControllerKind::Pid];

    pub fn as_str(&self) -> &'static str {
        match self {
            ControllerKind::Pid => "pid",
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
        ControllerKind::ALL
            .iter()
            .find(|k| k.as_str() == s)
            .copied()
            .ok_or_else(|| {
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
        ControllerKind::Pid => Ok(Box::new(pid::PidController::new(p, dt))),
    }
}
