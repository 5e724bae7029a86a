//! The mission executor as the setpoint source of Mission mode: the
//! commander polls it every physics step (1 kHz) in Mission mode; the
//! mission server reaches it through [`crate::flight::Commander::mission`]
//! (progress, set-current, events). Pure: sim time (s) and the state
//! estimate come in, references (ENU, SI) and events go out.

use super::SourceTarget;
use crate::mission::executor::{Executor, MissionEvent, MissionState};
use crate::mission::Mission;
use crate::msg::{QuadState, Reference};
use crate::params::Params;

/// A gap between two polls longer than this many steps means the commander
/// flew something else in between (Hold while paused).
const GAP_STEPS: f64 = 1.5;

/// The executor plugged into Mission mode.
pub struct MissionSource {
    pub exec: Executor,
    events: Vec<MissionEvent>,
    last_t: Option<f64>,
    /// The reference of the last poll (lent to the commander).
    last: Reference,
}

impl MissionSource {
    pub fn new(mission: Mission, params: &Params) -> Self {
        Self {
            exec: Executor::new(mission, params),
            events: Vec::new(),
            last_t: None,
            last: Reference::hold(nalgebra::Vector3::zeros(), 0.0),
        }
    }

    /// Events since the last call (MISSION_CURRENT, ITEM_REACHED, STATUSTEXT).
    pub fn take_events(&mut self) -> Vec<MissionEvent> {
        std::mem::take(&mut self.events)
    }

    /// MISSION_CURRENT (seq, total, state); `flying` = the commander is in
    /// Mission mode (an active mission outside it is paused).
    pub fn progress(&self, flying: bool) -> (u16, u16, MissionState) {
        let st = match self.exec.state() {
            MissionState::Active if !flying => MissionState::Paused,
            s => s,
        };
        (self.exec.current_seq(), self.exec.total(), st)
    }
}

impl MissionSource {
    /// The reference at sim time `t` after a step of `dt` (s), given the
    /// state estimate.
    pub fn target(&mut self, t: f64, dt: f64, state: &QuadState) -> SourceTarget<'_> {
        match self.last_t {
            // Resumed after Hold: the vehicle is no longer where the
            // executor left its reference.
            Some(last) if t - last > GAP_STEPS * dt => self.exec.restart_from(state),
            // Armed again after the mission ended on the ground: fly it again.
            None if self.exec.is_complete() => self.exec.restart_from(state),
            _ => {}
        }
        self.last_t = Some(t);
        let out = self.exec.step(t, dt, state);
        let landed = out.events.contains(&MissionEvent::DisarmRequested);
        self.events.extend(out.events);
        if landed {
            // Next poll (a restart) must not treat the ground time as a gap
            // to bridge from the old reference.
            self.last_t = None;
            return SourceTarget::Landed;
        }
        self.last = out.reference;
        SourceTarget::Reference(&self.last)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::geo::Geodetic;
    use crate::mission::{cmd, frame, validate, MissionItem};
    use nalgebra::Vector3;

    fn mission() -> Mission {
        let home = Geodetic::new(46.5191, 6.5668, 400.0);
        let mut t = MissionItem::new(0, frame::GLOBAL_RELATIVE_ALT, cmd::NAV_TAKEOFF);
        t.z = 2.0;
        let l = MissionItem::new(1, frame::GLOBAL_RELATIVE_ALT, cmd::NAV_LAND);
        validate(&[t, l], home).unwrap()
    }

    /// The vehicle follows the reference exactly (a point mass); true when
    /// the source said it has landed.
    fn fly(src: &mut MissionSource, s: &mut QuadState, t: &mut f64, secs: f64) -> bool {
        let dt = 0.001;
        for _ in 0..(secs / dt) as usize {
            let target = src.target(*t, dt, s);
            if let SourceTarget::Reference(r) = target {
                s.pos_enu = r.pos_enu;
                s.vel_enu = r.vel_enu;
            }
            *t += dt;
            if target == SourceTarget::Landed {
                return true;
            }
        }
        false
    }

    #[test]
    fn landed_at_the_end_then_flown_again_and_resumed_after_a_gap() {
        let mut src = MissionSource::new(mission(), &Params::default());
        let mut s = QuadState::default();
        let mut t = 0.0;
        assert!(fly(&mut src, &mut s, &mut t, 60.0), "not landed");
        assert!(src.exec.is_complete());
        let ev = src.take_events();
        assert!(ev.contains(&MissionEvent::Complete), "{ev:?}");
        // Armed again in Mission mode: starts over with the takeoff.
        t += 5.0;
        fly(&mut src, &mut s, &mut t, 1.0);
        assert!(!src.exec.is_complete());
        assert_eq!(src.exec.current_seq(), 0);
        // A gap (Hold moved the vehicle): the reference restarts from there.
        t += 3.0;
        s.pos_enu += Vector3::new(1.0, 0.0, 0.0);
        let here = s.pos_enu;
        let SourceTarget::Reference(r) = src.target(t, 0.001, &s) else {
            panic!("reference expected");
        };
        assert!((r.pos_enu - here).norm() < 1e-3, "{} vs {here}", r.pos_enu);
    }
}
