//! Setpoint sources: what Mission, Offboard, Orbit and Scenario modes fly.
//! The commander owns them as typed values ([`Sources`]); the link and the
//! headless runner plug them in as a [`Source`] and reach them again through
//! typed accessors, never by downcasting.
//!
//! Each source is polled once per physics step (1 kHz) while its mode is
//! active, with sim time (s), the step (s) and the state estimate, and
//! answers with a [`SourceTarget`]. A source keeps the reference it answers
//! with and lends it: the commander copies it once, into the reference it
//! flies. World ENU, SI units.

pub mod mission;
pub mod offboard;
pub mod orbit;
pub mod scenario;

pub use mission::MissionSource;
pub use offboard::{AttSetpoint, OffboardSource, Setpoint};
pub use orbit::OrbitSource;
pub use scenario::ScenarioSource;

use crate::msg::{QuadState, Reference};

/// Which source a mode follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SourceKind {
    Mission,
    Offboard,
    Orbit,
    Scenario,
}

impl SourceKind {
    /// Why switching to a mode that follows this source was refused when
    /// the source is missing.
    pub fn missing(self) -> &'static str {
        match self {
            SourceKind::Mission => "no mission uploaded",
            SourceKind::Offboard => "no setpoint stream",
            SourceKind::Orbit => "no orbit commanded (use DO_ORBIT)",
            SourceKind::Scenario => "no scenario loaded",
        }
    }
}

/// What a source wants this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SourceTarget<'a> {
    /// Track this reference as it is (the source makes it smooth itself).
    Reference(&'a Reference),
    /// Hand over to Land.
    Land,
    /// Hand over to RTL.
    Rtl,
    /// Done or no valid setpoint: the commander holds position.
    Hold,
    /// The source has put the vehicle on the ground: motors off, then
    /// auto-disarm after `COM_DISARM_LAND`.
    Landed,
}

/// A source to plug into the commander.
// Moved once, when a source is plugged in, and never stored as this enum:
// the variants' sizes do not matter.
#[allow(clippy::large_enum_variant)]
pub enum Source {
    Mission(MissionSource),
    Offboard(OffboardSource),
    Orbit(OrbitSource),
    Scenario(ScenarioSource),
}

impl Source {
    pub fn kind(&self) -> SourceKind {
        match self {
            Source::Mission(_) => SourceKind::Mission,
            Source::Offboard(_) => SourceKind::Offboard,
            Source::Orbit(_) => SourceKind::Orbit,
            Source::Scenario(_) => SourceKind::Scenario,
        }
    }
}

/// The sources plugged in; each kind at most once.
#[derive(Default)]
pub struct Sources {
    pub mission: Option<MissionSource>,
    pub offboard: Option<OffboardSource>,
    pub orbit: Option<OrbitSource>,
    pub scenario: Option<ScenarioSource>,
}

impl Sources {
    pub fn has(&self, k: SourceKind) -> bool {
        match k {
            SourceKind::Mission => self.mission.is_some(),
            SourceKind::Offboard => self.offboard.is_some(),
            SourceKind::Orbit => self.orbit.is_some(),
            SourceKind::Scenario => self.scenario.is_some(),
        }
    }

    /// Plugs `s` in, replacing a source of the same kind.
    pub fn put(&mut self, s: Source) {
        match s {
            Source::Mission(s) => self.mission = Some(s),
            Source::Offboard(s) => self.offboard = Some(s),
            Source::Orbit(s) => self.orbit = Some(s),
            Source::Scenario(s) => self.scenario = Some(s),
        }
    }

    pub fn remove(&mut self, k: SourceKind) {
        match k {
            SourceKind::Mission => self.mission = None,
            SourceKind::Offboard => self.offboard = None,
            SourceKind::Orbit => self.orbit = None,
            SourceKind::Scenario => self.scenario = None,
        }
    }

    /// Polls the source of kind `k` (Hold when it is missing). Inlined
    /// into its one caller (the follow modes): a dispatch on `k`.
    #[inline]
    pub fn target(
        &mut self,
        k: SourceKind,
        t: f64,
        dt: f64,
        state: &QuadState,
    ) -> SourceTarget<'_> {
        let target = match k {
            SourceKind::Mission => self.mission.as_mut().map(|s| s.target(t, dt, state)),
            SourceKind::Offboard => self.offboard.as_mut().map(|s| s.target(t, dt, state)),
            SourceKind::Orbit => self.orbit.as_mut().map(|s| s.target(dt)),
            SourceKind::Scenario => self.scenario.as_mut().map(|s| s.target(t)),
        };
        target.unwrap_or(SourceTarget::Hold)
    }
}
