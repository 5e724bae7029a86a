//! DO_ORBIT as the setpoint source of Orbit mode: a trajectory that flies to
//! the circle and around it, polled every physics step (1 kHz); Hold once a
//! finite orbit is done. World ENU, SI units.

use super::SourceTarget;
use crate::msg::Reference;
use crate::params::Params;
use crate::trajectory::circle::Circle;
use crate::trajectory::{Cmd, Limits, OrbitSpec, Trajectory};

/// DO_ORBIT: a trajectory that flies to the circle and around it; Hold once
/// a finite orbit is done.
pub struct OrbitSource {
    traj: Trajectory,
    pub spec: OrbitSpec,
    limits: Limits,
    /// The reference of the last poll (lent to the commander).
    last: Reference,
}

impl OrbitSource {
    /// An orbit starting from the reference `from` (at rest).
    pub fn new(from: &Reference, spec: OrbitSpec, params: &Params) -> Self {
        let limits = Limits::from_params(params);
        let mut traj = Trajectory::new(from.pos_enu, from.yaw);
        traj.push(Cmd::Orbit { spec, limits });
        Self {
            traj,
            spec,
            limits,
            last: *from,
        }
    }

    /// A new orbit replaces this one: brake smoothly, then fly it.
    pub fn replace(&mut self, spec: OrbitSpec) {
        self.spec = spec;
        self.traj.replace([Cmd::Orbit {
            spec,
            limits: self.limits,
        }]);
    }

    /// The circle being flown and the time on it.
    pub fn circle(&self) -> Option<(f64, Circle)> {
        self.traj.circle_time()
    }

    /// The reference after a step of `dt` s.
    pub fn target(&mut self, dt: f64) -> SourceTarget<'_> {
        self.last = self.traj.step(dt);
        if !self.traj.is_busy() {
            return SourceTarget::Hold;
        }
        SourceTarget::Reference(&self.last)
    }
}
