//! The flight modes as data: one table row per mode (its name, PX4 main/sub
//! mode, MAVLink standard mode, whether a user may select it, whether it
//! needs a position estimate and which setpoint source it follows) and, per
//! mode, its behaviour in a file of its own beside this one.
//!
//! The commander ([`super::commander`]) and the link (`link/identity.rs`:
//! HEARTBEAT custom mode, AVAILABLE_MODES, CURRENT_MODE, DO_SET_MODE) read
//! only this table. Adding a mode means a variant, a row in [`FlightMode::info`]
//! and a behaviour file; every `match` over [`FlightMode`] is exhaustive, so
//! the compiler points at anything else that must know.
//!
//! World ENU, SI units; behaviours are stepped at the physics rate (1 kHz)
//! with sim time in seconds.

mod follow;
mod follow_target;
mod hold;
mod land;
mod manual;
mod rtl;
mod takeoff;

use mavlink::dialects::common::MavStandardMode;

use super::commander::{Commander, Inputs};
pub use follow_target::FollowTarget;

use super::source::SourceKind;

/// PX4 flight modes the vehicle offers (and the headless scenario mode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FlightMode {
    Position,
    Hold,
    Takeoff,
    Land,
    Rtl,
    Mission,
    Offboard,
    /// DO_ORBIT: circling a point (PX4's POSCTL.ORBIT).
    Orbit,
    /// Sticks tilt, height held (PX4's ALTCTL).
    Altitude,
    /// Keeping station on a FOLLOW_TARGET stream (PX4's AUTO.FOLLOW_TARGET).
    FollowTarget,
    /// A paper scenario's time-indexed reference (`quadsitl fly`); not
    /// offered over MAVLink.
    Scenario,
}

/// How HEARTBEAT.base_mode describes a mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeClass {
    /// Stick-driven (manual input enabled).
    Manual,
    /// Follows external setpoints (guided).
    Guided,
    /// Autonomous (guided and auto).
    Auto,
}

/// What a mode does each physics step, and on entry.
#[derive(Clone, Copy)]
pub struct Behaviour {
    /// Sets the trajectory generator up when the mode is entered in the air.
    pub enter: fn(&mut Commander),
    /// One armed, airborne physics step of `dt` s: sets the reference to
    /// fly, `Commander::last_ref` (the commander sets it to `None` = motors
    /// off before the call). Set in place rather than returned: a follow
    /// mode copies its source's reference once, straight there (returned,
    /// the 136 bytes were copied twice).
    pub step: fn(&mut Commander, &Inputs, f64),
    /// True while the mode is bringing the vehicle down (LANDING state,
    /// landing descent speed limit).
    pub landing: fn(&Commander) -> bool,
}

/// One row of the mode table.
#[derive(Clone, Copy)]
pub struct ModeInfo {
    pub mode: FlightMode,
    /// Name as QGC and PX4 print it.
    pub name: &'static str,
    /// PX4 main mode (HEARTBEAT.custom_mode bits 16–23).
    pub px4_main: u8,
    /// PX4 sub-mode (bits 24–31).
    pub px4_sub: u8,
    /// PX4 `vehicle_status.nav_state` (NAVIGATION_STATE_*), for the ULog.
    pub px4_nav_state: u8,
    /// MAVLink standard mode (AVAILABLE_MODES, CURRENT_MODE).
    pub standard: MavStandardMode,
    /// Offered in the mode menu (AVAILABLE_MODES); a mode that is not is
    /// entered by its own command (DO_ORBIT) or not over MAVLink at all.
    pub selectable: bool,
    /// Offered over MAVLink at all (listed in AVAILABLE_MODES, decoded from
    /// DO_SET_MODE).
    pub on_link: bool,
    /// Needs a position estimate to be entered (for the estimator's
    /// failsafes; every mode offered today does).
    pub needs_position: bool,
    /// The setpoint source the mode follows; switching to the mode without
    /// it is refused.
    pub source: Option<SourceKind>,
    /// The vehicle may be armed in this mode.
    pub armable: bool,
    /// Armed on the ground in this mode, the vehicle lifts off at once
    /// (the source flies the takeoff).
    pub lifts_off: bool,
    /// On disarm the commander falls back to Hold (a mode that only makes
    /// sense in the air).
    pub hold_on_disarm: bool,
    pub class: ModeClass,
    pub behaviour: Behaviour,
}

/// PX4 main modes.
pub const PX4_MAIN_ALTCTL: u8 = 2;
pub const PX4_MAIN_POSCTL: u8 = 3;
pub const PX4_MAIN_AUTO: u8 = 4;
pub const PX4_MAIN_OFFBOARD: u8 = 6;
/// PX4 POSCTL sub-mode of an orbit.
pub const PX4_POSCTL_ORBIT: u8 = 1;
/// PX4 AUTO sub-modes.
pub const PX4_AUTO_TAKEOFF: u8 = 2;
pub const PX4_AUTO_LOITER: u8 = 3;
pub const PX4_AUTO_MISSION: u8 = 4;
pub const PX4_AUTO_RTL: u8 = 5;
pub const PX4_AUTO_LAND: u8 = 6;
pub const PX4_AUTO_FOLLOW_TARGET: u8 = 8;

const POSITION: ModeInfo = ModeInfo {
    mode: FlightMode::Position,
    name: "Position",
    px4_main: PX4_MAIN_POSCTL,
    px4_sub: 0,
    px4_nav_state: 2,
    standard: MavStandardMode::MAV_STANDARD_MODE_POSITION_HOLD,
    selectable: true,
    on_link: true,
    needs_position: true,
    source: None,
    armable: true,
    lifts_off: false,
    hold_on_disarm: false,
    class: ModeClass::Manual,
    behaviour: manual::POSITION,
};

const HOLD: ModeInfo = ModeInfo {
    mode: FlightMode::Hold,
    name: "Hold",
    px4_main: PX4_MAIN_AUTO,
    px4_sub: PX4_AUTO_LOITER,
    px4_nav_state: 4,
    standard: MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD,
    class: ModeClass::Auto,
    behaviour: hold::BEHAVIOUR,
    ..POSITION
};

const ALTITUDE: ModeInfo = ModeInfo {
    mode: FlightMode::Altitude,
    name: "Altitude",
    px4_main: PX4_MAIN_ALTCTL,
    px4_sub: 0,
    px4_nav_state: 1,
    standard: MavStandardMode::MAV_STANDARD_MODE_ALTITUDE_HOLD,
    // Height from the barometer; no horizontal position needed.
    needs_position: false,
    behaviour: manual::ALTITUDE,
    ..POSITION
};

const FOLLOW_TARGET: ModeInfo = ModeInfo {
    mode: FlightMode::FollowTarget,
    name: "Follow Me",
    px4_main: PX4_MAIN_AUTO,
    px4_sub: PX4_AUTO_FOLLOW_TARGET,
    px4_nav_state: 19,
    standard: MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD,
    // MAVSDK sends FOLLOW_TARGET only once the mode is on: no source needed
    // to enter it (it holds until the first sample).
    armable: false,
    hold_on_disarm: true,
    class: ModeClass::Auto,
    behaviour: follow_target::BEHAVIOUR,
    ..POSITION
};

const TAKEOFF: ModeInfo = ModeInfo {
    mode: FlightMode::Takeoff,
    name: "Takeoff",
    px4_main: PX4_MAIN_AUTO,
    px4_sub: PX4_AUTO_TAKEOFF,
    px4_nav_state: 17,
    standard: MavStandardMode::MAV_STANDARD_MODE_TAKEOFF,
    hold_on_disarm: true,
    class: ModeClass::Auto,
    behaviour: takeoff::BEHAVIOUR,
    ..POSITION
};

const LAND: ModeInfo = ModeInfo {
    mode: FlightMode::Land,
    name: "Land",
    px4_main: PX4_MAIN_AUTO,
    px4_sub: PX4_AUTO_LAND,
    px4_nav_state: 18,
    standard: MavStandardMode::MAV_STANDARD_MODE_LAND,
    armable: false,
    hold_on_disarm: true,
    class: ModeClass::Auto,
    behaviour: land::BEHAVIOUR,
    ..POSITION
};

const RTL: ModeInfo = ModeInfo {
    mode: FlightMode::Rtl,
    name: "Return",
    px4_main: PX4_MAIN_AUTO,
    px4_sub: PX4_AUTO_RTL,
    px4_nav_state: 5,
    standard: MavStandardMode::MAV_STANDARD_MODE_SAFE_RECOVERY,
    armable: false,
    hold_on_disarm: true,
    class: ModeClass::Auto,
    behaviour: rtl::BEHAVIOUR,
    ..POSITION
};

const MISSION: ModeInfo = ModeInfo {
    mode: FlightMode::Mission,
    name: "Mission",
    px4_main: PX4_MAIN_AUTO,
    px4_sub: PX4_AUTO_MISSION,
    px4_nav_state: 3,
    standard: MavStandardMode::MAV_STANDARD_MODE_MISSION,
    source: Some(SourceKind::Mission),
    lifts_off: true,
    class: ModeClass::Auto,
    behaviour: follow::BEHAVIOUR,
    ..POSITION
};

const OFFBOARD: ModeInfo = ModeInfo {
    mode: FlightMode::Offboard,
    name: "Offboard",
    px4_main: PX4_MAIN_OFFBOARD,
    px4_sub: 0,
    px4_nav_state: 14,
    standard: MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD,
    source: Some(SourceKind::Offboard),
    class: ModeClass::Guided,
    ..MISSION
};

const ORBIT: ModeInfo = ModeInfo {
    mode: FlightMode::Orbit,
    name: "Orbit",
    px4_main: PX4_MAIN_POSCTL,
    px4_sub: PX4_POSCTL_ORBIT,
    px4_nav_state: 21,
    standard: MavStandardMode::MAV_STANDARD_MODE_ORBIT,
    // Entered by DO_ORBIT (it needs a centre), not from a mode menu.
    selectable: false,
    source: Some(SourceKind::Orbit),
    armable: false,
    lifts_off: false,
    ..MISSION
};

const SCENARIO: ModeInfo = ModeInfo {
    mode: FlightMode::Scenario,
    name: "Scenario",
    // Never on the wire; PX4 has no such mode.
    px4_main: 0,
    px4_sub: 0,
    // A paper scenario's reference is an external setpoint stream.
    px4_nav_state: 14,
    standard: MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD,
    selectable: false,
    on_link: false,
    source: Some(SourceKind::Scenario),
    ..MISSION
};

impl FlightMode {
    /// Every mode, in the order AVAILABLE_MODES lists those on the link.
    pub const ALL: [FlightMode; 11] = [
        FlightMode::Position,
        FlightMode::Hold,
        FlightMode::Takeoff,
        FlightMode::Land,
        FlightMode::Rtl,
        FlightMode::Mission,
        FlightMode::Offboard,
        FlightMode::Orbit,
        FlightMode::Altitude,
        FlightMode::FollowTarget,
        FlightMode::Scenario,
    ];

    /// This mode's table row.
    pub const fn info(self) -> &'static ModeInfo {
        match self {
            FlightMode::Position => &POSITION,
            FlightMode::Hold => &HOLD,
            FlightMode::Takeoff => &TAKEOFF,
            FlightMode::Land => &LAND,
            FlightMode::Rtl => &RTL,
            FlightMode::Mission => &MISSION,
            FlightMode::Offboard => &OFFBOARD,
            FlightMode::Orbit => &ORBIT,
            FlightMode::Altitude => &ALTITUDE,
            FlightMode::FollowTarget => &FOLLOW_TARGET,
            FlightMode::Scenario => &SCENARIO,
        }
    }

    /// Human name as QGC and PX4 print it.
    pub const fn name(self) -> &'static str {
        self.info().name
    }

    /// The modes a MAVLink client sees, in table order.
    pub fn on_link() -> impl Iterator<Item = FlightMode> {
        Self::ALL.into_iter().filter(|m| m.info().on_link)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_belongs_to_its_mode_and_px4_codes_are_unique() {
        for m in FlightMode::ALL {
            assert_eq!(m.info().mode, m);
        }
        let codes: Vec<_> = FlightMode::on_link()
            .map(|m| (m.info().px4_main, m.info().px4_sub))
            .collect();
        for (i, c) in codes.iter().enumerate() {
            assert!(!codes[i + 1..].contains(c), "{c:?} used twice");
        }
        // A source-driven mode that lifts off must be armable.
        for m in FlightMode::ALL {
            let i = m.info();
            assert!(!i.lifts_off || (i.armable && i.source.is_some()), "{m:?}");
        }
    }
}
