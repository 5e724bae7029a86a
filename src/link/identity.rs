//! Who the vehicle says it is: HEARTBEAT (1 Hz, wall clock), the PX4
//! custom-mode encoding (`main << 16 | sub << 24`), AUTOPILOT_VERSION,
//! AVAILABLE_MODES / CURRENT_MODE for QGC's mode menu.
//!
//! Default personality is PX4 (autopilot 12): QGC then offers modes and
//! guided actions, MAVSDK applies its PX4 quirks, pymavlink decodes modes.
//! `--autopilot generic` (0) keeps the PX4 mode encoding but tells clients
//! nothing about the firmware (takeoff altitude then is relative).

use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavModeProperty, MavProtocolCapability, MavState,
    MavType, AUTOPILOT_VERSION_DATA, AVAILABLE_MODES_DATA, CURRENT_MODE_DATA, HEARTBEAT_DATA,
};

use super::Link;
use crate::flight::modes::{ModeClass, PX4_MAIN_AUTO};
use crate::flight::{FlightMode, VehicleStatus};

/// Firmware personality (`--autopilot`, through clap's `ValueEnum`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Autopilot {
    /// PX4: QGC's flight modes and actions; takeoff altitude AMSL.
    #[value(name = "px4")]
    Px4,
    /// Generic MAVLink autopilot; takeoff altitude relative to home.
    #[value(name = "generic")]
    Generic,
}

impl std::str::FromStr for Autopilot {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        <Self as clap::ValueEnum>::from_str(s, false)
            .map_err(|_| format!("unknown autopilot '{s}' (expected px4 or generic)"))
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

/// The modes a client can see, in AVAILABLE_MODES order (1-based index).
fn link_modes() -> impl Iterator<Item = FlightMode> {
    FlightMode::on_link()
}

/// HEARTBEAT.custom_mode of a mode.
pub fn px4_custom_mode(m: FlightMode) -> u32 {
    let i = m.info();
    (i.px4_main as u32) << 16 | (i.px4_sub as u32) << 24
}

/// The mode for PX4 (main, sub), if the vehicle offers it on the link.
pub fn mode_from_px4(main: u8, sub: u8) -> Option<FlightMode> {
    let exact = link_modes().find(|m| (m.info().px4_main, m.info().px4_sub) == (main, sub));
    // POSCTL and OFFBOARD without a known sub-mode: any sub is accepted
    // (clients send 0 or leftovers); POSCTL.ORBIT needs an orbit, so an
    // unknown POSCTL sub-mode means plain Position.
    let fallback = || {
        link_modes().find(|m| {
            let i = m.info();
            i.px4_main == main && i.px4_sub == 0 && i.selectable && main != PX4_MAIN_AUTO
        })
    };
    exact.or_else(fallback)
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
    base |= match v.mode.info().class {
        ModeClass::Manual => {
            MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        }
        ModeClass::Guided => {
            MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        }
        ModeClass::Auto => {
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
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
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

/// Number of modes AVAILABLE_MODES lists.
pub fn mode_count() -> usize {
    link_modes().count()
}

/// AVAILABLE_MODES for `index` (1-based); `None` when out of range.
pub fn available_mode(index: usize) -> Option<MavMessage> {
    let m = link_modes().nth(index.checked_sub(1)?)?;
    let i = m.info();
    let mut props = match i.class {
        ModeClass::Manual => MavModeProperty::empty(),
        ModeClass::Guided => {
            MavModeProperty::MAV_MODE_PROPERTY_AUTO_MODE
                | MavModeProperty::MAV_MODE_PROPERTY_ADVANCED
        }
        ModeClass::Auto => MavModeProperty::MAV_MODE_PROPERTY_AUTO_MODE,
    };
    if !i.selectable {
        props |= MavModeProperty::MAV_MODE_PROPERTY_NOT_USER_SELECTABLE;
    }
    Some(MavMessage::AVAILABLE_MODES(AVAILABLE_MODES_DATA {
        custom_mode: px4_custom_mode(m),
        properties: props,
        number_modes: mode_count() as u8,
        mode_index: index as u8,
        standard_mode: i.standard,
        mode_name: i.name.into(),
    }))
}

pub fn current_mode(v: &VehicleStatus) -> MavMessage {
    let m = v.mode;
    MavMessage::CURRENT_MODE(CURRENT_MODE_DATA {
        custom_mode: px4_custom_mode(m),
        intended_custom_mode: px4_custom_mode(m),
        standard_mode: m.info().standard,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_encoding_round_trips() {
        for m in FlightMode::on_link() {
            assert_eq!(mode_from_custom(px4_custom_mode(m)), Some(m));
        }
        // Orbit's unknown POSCTL sub-modes mean Position; OFFBOARD any sub.
        assert_eq!(mode_from_px4(3, 9), Some(FlightMode::Position));
        assert_eq!(mode_from_px4(6, 2), Some(FlightMode::Offboard));
        assert_eq!(mode_from_px4(0, 0), None, "Scenario is not on the link");
        // AUTO.LOITER as MAVSDK's hold() sends it.
        assert_eq!(mode_from_px4(4, 3), Some(FlightMode::Hold));
        assert_eq!(px4_custom_mode(FlightMode::Hold), 0x0304_0000);
        assert_eq!(mode_from_px4(7, 0), None, "STABILIZED is not offered");
        assert_eq!(mode_from_px4(4, 8), Some(FlightMode::FollowTarget));
        assert_eq!(mode_from_px4(2, 0), Some(FlightMode::Altitude));
        assert!(available_mode(0).is_none());
        assert!(available_mode(mode_count()).is_some());
        assert!(available_mode(FlightMode::ALL.len() + 1).is_none());
    }
}
