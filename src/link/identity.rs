//! Who the vehicle says it is: HEARTBEAT (1 Hz, wall clock), the PX4
//! custom-mode encoding (`main << 16 | sub << 24`), AUTOPILOT_VERSION,
//! AVAILABLE_MODES / CURRENT_MODE for QGC's mode menu.
//!
//! Default personality is PX4 (autopilot 12): QGC then offers modes and
//! guided actions, MAVSDK applies its PX4 quirks, pymavlink decodes modes.
//! `--autopilot generic` (0) keeps the PX4 mode encoding but tells clients
//! nothing about the firmware (takeoff altitude then is relative).

use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavModeProperty, MavProtocolCapability, MavStandardMode,
    MavState, MavType, AUTOPILOT_VERSION_DATA, AVAILABLE_MODES_DATA, CURRENT_MODE_DATA,
    HEARTBEAT_DATA,
};

use super::Link;
use crate::flight::{FlightMode, VehicleStatus};

/// Firmware personality.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Autopilot {
    Px4,
    Generic,
}

impl std::str::FromStr for Autopilot {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "px4" => Ok(Autopilot::Px4),
            "generic" => Ok(Autopilot::Generic),
            _ => Err(format!("unknown autopilot '{s}' (expected px4 or generic)")),
        }
    }
}

/// System identity on the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    pub sysid: u8,
    /// Always 1 (MAV_COMP_ID_AUTOPILOT1): MAVSDK and QGC look for it.
    pub compid: u8,
    pub autopilot: Autopilot,
}

impl Identity {
    pub fn new(sysid: u8, autopilot: Autopilot) -> Self {
        Self {
            sysid,
            compid: 1,
            autopilot,
        }
    }
}

/// PX4 main modes.
pub const PX4_MAIN_POSCTL: u8 = 3;
pub const PX4_MAIN_AUTO: u8 = 4;
pub const PX4_MAIN_OFFBOARD: u8 = 6;
/// PX4 AUTO sub-modes.
pub const PX4_AUTO_TAKEOFF: u8 = 2;
/// PX4 POSCTL sub-mode of an orbit.
pub const PX4_POSCTL_ORBIT: u8 = 1;
pub const PX4_AUTO_LOITER: u8 = 3;
pub const PX4_AUTO_MISSION: u8 = 4;
pub const PX4_AUTO_RTL: u8 = 5;
pub const PX4_AUTO_LAND: u8 = 6;

/// (main, sub) of a mode.
pub fn px4_mode(m: FlightMode) -> (u8, u8) {
    match m {
        FlightMode::Position => (PX4_MAIN_POSCTL, 0),
        FlightMode::Hold => (PX4_MAIN_AUTO, PX4_AUTO_LOITER),
        FlightMode::Takeoff => (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF),
        FlightMode::Land => (PX4_MAIN_AUTO, PX4_AUTO_LAND),
        FlightMode::Rtl => (PX4_MAIN_AUTO, PX4_AUTO_RTL),
        FlightMode::Mission => (PX4_MAIN_AUTO, PX4_AUTO_MISSION),
        FlightMode::Offboard => (PX4_MAIN_OFFBOARD, 0),
        FlightMode::Orbit => (PX4_MAIN_POSCTL, PX4_POSCTL_ORBIT),
    }
}

/// HEARTBEAT.custom_mode of a mode.
pub fn px4_custom_mode(m: FlightMode) -> u32 {
    let (main, sub) = px4_mode(m);
    (main as u32) << 16 | (sub as u32) << 24
}

/// The mode for PX4 (main, sub), if the vehicle offers it.
pub fn mode_from_px4(main: u8, sub: u8) -> Option<FlightMode> {
    let exact = FlightMode::ALL
        .into_iter()
        .find(|m| px4_mode(*m) == (main, sub));
    // POSCTL and OFFBOARD without a known sub-mode: any sub is accepted
    // (clients send 0 or leftovers); POSCTL.ORBIT needs an orbit, so an
    // unknown POSCTL sub-mode means plain Position.
    let fallback = match main {
        PX4_MAIN_POSCTL => Some(FlightMode::Position),
        PX4_MAIN_OFFBOARD => Some(FlightMode::Offboard),
        _ => None,
    };
    exact.or(fallback)
}

/// The mode for a full custom_mode word (legacy SET_MODE).
pub fn mode_from_custom(custom: u32) -> Option<FlightMode> {
    mode_from_px4(((custom >> 16) & 0xFF) as u8, ((custom >> 24) & 0xFF) as u8)
}

pub fn heartbeat(link: &Link, v: &VehicleStatus) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if v.armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    base |= match v.mode {
        FlightMode::Position => {
            MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        }
        FlightMode::Offboard => {
            MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        }
        _ => {
            MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED
        }
    };
    let status = if v.fault || (v.link_lost && v.armed) {
        MavState::MAV_STATE_CRITICAL
    } else if v.armed {
        MavState::MAV_STATE_ACTIVE
    } else {
        MavState::MAV_STATE_STANDBY
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: px4_custom_mode(v.mode),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: match link.ident.autopilot {
            Autopilot::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
            Autopilot::Generic => MavAutopilot::MAV_AUTOPILOT_GENERIC,
        },
        base_mode: base,
        system_status: status,
        mavlink_version: 3,
    })
}

/// PX4-style version word: major.minor.patch, release type 0xFF. QGC's PX4
/// plugin warns below 1.4.1; 1.15.0 is what these clients are tested with.
pub const FLIGHT_SW_VERSION: u32 = 1 << 24 | 15 << 16 | 0xFF;

/// Protocol capabilities actually implemented.
pub fn capabilities() -> MavProtocolCapability {
    MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
}

pub fn autopilot_version(link: &Link) -> MavMessage {
    // A stable, non-zero uid per system id ("QSITL" + sysid).
    let uid = 0x5153_4954_4C00_0000u64 | link.ident.sysid as u64;
    let mut custom = [0u8; 8];
    custom[..7].copy_from_slice(b"quadsit");
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        capabilities: capabilities(),
        uid,
        flight_sw_version: FLIGHT_SW_VERSION,
        middleware_sw_version: FLIGHT_SW_VERSION,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        flight_custom_version: custom,
        middleware_custom_version: [0; 8],
        os_custom_version: [0; 8],
        uid2: [0; 18],
    })
}

fn standard_mode(m: FlightMode) -> MavStandardMode {
    match m {
        FlightMode::Position => MavStandardMode::MAV_STANDARD_MODE_POSITION_HOLD,
        FlightMode::Mission => MavStandardMode::MAV_STANDARD_MODE_MISSION,
        FlightMode::Land => MavStandardMode::MAV_STANDARD_MODE_LAND,
        FlightMode::Takeoff => MavStandardMode::MAV_STANDARD_MODE_TAKEOFF,
        FlightMode::Rtl => MavStandardMode::MAV_STANDARD_MODE_SAFE_RECOVERY,
        FlightMode::Orbit => MavStandardMode::MAV_STANDARD_MODE_ORBIT,
        FlightMode::Hold | FlightMode::Offboard => MavStandardMode::MAV_STANDARD_MODE_NON_STANDARD,
    }
}

/// AVAILABLE_MODES for `index` (1-based); `None` when out of range.
pub fn available_mode(index: usize) -> Option<MavMessage> {
    let m = *FlightMode::ALL.get(index.checked_sub(1)?)?;
    let props = match m {
        FlightMode::Position => MavModeProperty::empty(),
        FlightMode::Offboard => {
            MavModeProperty::MAV_MODE_PROPERTY_AUTO_MODE
                | MavModeProperty::MAV_MODE_PROPERTY_ADVANCED
        }
        // Entered by DO_ORBIT (it needs a centre), not from a mode menu.
        FlightMode::Orbit => {
            MavModeProperty::MAV_MODE_PROPERTY_AUTO_MODE
                | MavModeProperty::MAV_MODE_PROPERTY_NOT_USER_SELECTABLE
        }
        _ => MavModeProperty::MAV_MODE_PROPERTY_AUTO_MODE,
    };
    Some(MavMessage::AVAILABLE_MODES(AVAILABLE_MODES_DATA {
        custom_mode: px4_custom_mode(m),
        properties: props,
        number_modes: FlightMode::ALL.len() as u8,
        mode_index: index as u8,
        standard_mode: standard_mode(m),
        mode_name: m.name().into(),
    }))
}

pub fn current_mode(v: &VehicleStatus) -> MavMessage {
    let m = v.mode;
    MavMessage::CURRENT_MODE(CURRENT_MODE_DATA {
        custom_mode: px4_custom_mode(m),
        intended_custom_mode: px4_custom_mode(m),
        standard_mode: standard_mode(m),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_encoding_round_trips() {
        for m in FlightMode::ALL {
            assert_eq!(mode_from_custom(px4_custom_mode(m)), Some(m));
        }
        // AUTO.LOITER as MAVSDK's hold() sends it.
        assert_eq!(mode_from_px4(4, 3), Some(FlightMode::Hold));
        assert_eq!(px4_custom_mode(FlightMode::Hold), 0x0304_0000);
        assert_eq!(mode_from_px4(7, 0), None, "STABILIZED is not offered");
        assert_eq!(mode_from_px4(4, 8), None, "FOLLOW is not offered");
        assert!(available_mode(0).is_none());
        assert!(available_mode(FlightMode::ALL.len()).is_some());
        assert!(available_mode(FlightMode::ALL.len() + 1).is_none());
    }
}
