//! A paper scenario's time-indexed reference (CONTROL.md §6: the hover step,
//! the sinusoid, the circle) as the setpoint source of Scenario mode, so that
//! `quadsitl fly` flies the same commander and vehicle as the daemon. The
//! reference is analytic in sim time (s), ENU, SI units; it is evaluated at
//! the time at the start of each physics step.

use super::SourceTarget;
use crate::msg::Reference;
use crate::scenario::TrajectorySpec;

/// The scenario reference plugged into Scenario mode.
pub struct ScenarioSource {
    spec: TrajectorySpec,
}

impl ScenarioSource {
    pub fn new(spec: TrajectorySpec) -> Self {
        Self { spec }
    }

    /// The reference at sim time `t`, s.
    pub fn reference(&self, t: f64) -> Reference {
        self.spec.at(t)
    }

    pub fn target(&mut self, t: f64) -> SourceTarget {
        SourceTarget::Reference(self.spec.at(t))
    }
}
