//! A paper scenario's time-indexed reference (CONTROL.md §6: the hover step,
//! the sinusoid, the circle) as the setpoint source of Scenario mode, so that
//! `quadsitl fly` flies the same commander and vehicle as the daemon. The
//! reference is analytic in sim time (s), ENU, SI units; it is evaluated at
//! the time at the start of each physics step.

use std::cell::Cell;

use super::SourceTarget;
use crate::msg::Reference;
use crate::scenario::TrajectorySpec;

/// The scenario reference plugged into Scenario mode.
pub struct ScenarioSource {
    spec: TrajectorySpec,
    /// The last evaluation: the headless runner's metrics read the reference
    /// at the end of a step, which is the one the next step flies, and one
    /// evaluation (two sin/cos and a dozen products) serves both.
    last: Cell<Option<(f64, Reference)>>,
}

impl ScenarioSource {
    pub fn new(spec: TrajectorySpec) -> Self {
        Self {
            spec,
            last: Cell::new(None),
        }
    }

    /// The reference at sim time `t`, s. The memo's test is inlined into
    /// the callers (the commander's target, the runner's metrics) and the
    /// evaluation is not, so that neither depends on how the compiler
    /// happens to inline the other.
    #[inline]
    pub fn reference(&self, t: f64) -> Reference {
        match self.last.get() {
            Some((tl, r)) if tl == t => r,
            _ => self.evaluate(t),
        }
    }

    #[inline(never)]
    fn evaluate(&self, t: f64) -> Reference {
        let r = self.spec.at(t);
        self.last.set(Some((t, r)));
        r
    }

    #[inline]
    pub fn target(&mut self, t: f64) -> SourceTarget {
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
        let src = ScenarioSource::new(spec);
        for t in [0.0, 0.001, 0.001, 7.5, 0.001] {
            assert_eq!(src.reference(t), spec.at(t), "t = {t}");
        }
    }
}
