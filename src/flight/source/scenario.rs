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
    /// The last evaluation and its sim time (NaN before the first): the
    /// headless runner's metrics read the reference at the end of a step,
    /// which is the one the next step flies, and one evaluation (two sin/cos
    /// and a dozen products) serves both. Plain fields, lent by reference:
    /// a `Cell` memo had to be copied out (136 bytes) at every read.
    last_t: f64,
    last: Reference,
}

impl ScenarioSource {
    pub fn new(spec: TrajectorySpec) -> Self {
        Self {
            spec,
            last_t: f64::NAN,
            last: Reference::hold(nalgebra::Vector3::zeros(), 0.0),
        }
    }

    /// The reference at sim time `t`, s. The memo's test is inlined into
    /// the callers (the commander's target, the runner's metrics) and the
    /// evaluation is not, so that neither depends on how the compiler
    /// happens to inline the other.
    #[inline]
    pub fn reference(&mut self, t: f64) -> &Reference {
        if self.last_t != t {
            self.evaluate(t);
        }
        &self.last
    }

    #[inline(never)]
    fn evaluate(&mut self, t: f64) {
        self.last = self.spec.at(t);
        self.last_t = t;
    }

    #[inline]
    pub fn target(&mut self, t: f64) -> SourceTarget<'_> {
        SourceTarget::Reference(self.reference(t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    #[test]
    fn the_memo_gives_what_the_spec_gives() {
        let spec = Scenario::load("circle").unwrap().reference;
        let mut src = ScenarioSource::new(spec);
        for t in [0.0, 0.001, 0.001, 7.5, 0.001] {
            assert_eq!(*src.reference(t), spec.at(t), "t = {t}");
        }
    }
}
