//! Incoming messages: one `handle_<message>` per message type. Messages
//! addressed to another system, or to a component other than 0 (broadcast)
//! or 1 (the autopilot), are ignored, as are our own echoes.

use mavlink::dialects::common::{
    MavCmd, MavMessage, MavModeFlag, MavResult, MavSeverity, MavType, COMMAND_ACK_DATA,
    FILE_TRANSFER_PROTOCOL_DATA, HEARTBEAT_DATA, PING_DATA, SETUP_SIGNING_DATA, SET_MODE_DATA,
    TIMESYNC_DATA,
};
use mavlink::Message;

use super::signing::MAX_TIMESTAMP;
use super::{command, identity, logs, manual, mission, offboard, params, Ctx, Link, Sender};
use crate::flight::{Command, Denied};

/// True when `m` is meant for us.
fn for_us(link: &Link, m: &MavMessage) -> bool {
    let sys_ok = m
        .target_system_id()
        .is_none_or(|t| t == 0 || t == link.ident.sysid);
    let comp_ok = m
        .target_component_id()
        .is_none_or(|t| t == 0 || t == link.ident.compid);
    sys_ok && comp_ok
}

pub fn dispatch(link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &MavMessage) {
    if s.sysid == link.ident.sysid && s.compid == link.ident.compid {
        return;
    }
    if !for_us(link, m) {
        return;
    }
    match m {
        MavMessage::HEARTBEAT(d) => handle_heartbeat(link, ctx, s, d),
        MavMessage::COMMAND_LONG(d) => command::handle_command_long(link, ctx, s, d),
        MavMessage::COMMAND_INT(d) => command::handle_command_int(link, ctx, s, d),
        MavMessage::SET_MODE(d) => handle_set_mode(link, ctx, s, d),
        MavMessage::PARAM_REQUEST_LIST(d) => params::handle_param_request_list(link, ctx, s, d),
        MavMessage::PARAM_REQUEST_READ(d) => params::handle_param_request_read(link, ctx, s, d),
        MavMessage::PARAM_SET(d) => params::handle_param_set(link, ctx, s, d),
        MavMessage::MISSION_REQUEST_LIST(d) => {
            mission::handle_mission_request_list(link, ctx, s, d)
        }
        MavMessage::MISSION_COUNT(d) => mission::handle_mission_count(link, ctx, s, d),
        MavMessage::MISSION_CLEAR_ALL(d) => mission::handle_mission_clear_all(link, ctx, s, d),
        MavMessage::MISSION_ITEM_INT(d) => mission::handle_mission_item_int(link, ctx, s, d),
        MavMessage::MISSION_ITEM(d) => mission::handle_mission_item(link, ctx, s, d),
        MavMessage::MISSION_REQUEST_INT(d) => mission::handle_mission_request_int(link, ctx, s, d),
        MavMessage::MISSION_REQUEST(d) => mission::handle_mission_request(link, ctx, s, d),
        MavMessage::MISSION_SET_CURRENT(d) => mission::handle_mission_set_current(link, ctx, s, d),
        MavMessage::MISSION_ACK(d) => mission::handle_mission_ack(link, ctx, s, d),
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) => {
            offboard::handle_set_position_target_local_ned(link, ctx, s, d)
        }
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(d) => {
            offboard::handle_set_position_target_global_int(link, ctx, s, d)
        }
        MavMessage::SET_ATTITUDE_TARGET(d) => offboard::handle_set_attitude_target(link, ctx, s, d),
        MavMessage::MANUAL_CONTROL(d) => manual::handle_manual_control(link, ctx, s, d),
        MavMessage::FOLLOW_TARGET(d) => manual::handle_follow_target(link, ctx, s, d),
        MavMessage::LOG_REQUEST_LIST(d) => logs::handle_log_request_list(link, ctx, s, d),
        MavMessage::LOG_REQUEST_DATA(d) => logs::handle_log_request_data(link, ctx, s, d),
        MavMessage::LOG_REQUEST_END(d) => logs::handle_log_request_end(link, ctx, s, d),
        MavMessage::LOG_ERASE(d) => logs::handle_log_erase(link, ctx, s, d),
        MavMessage::PING(d) => handle_ping(link, ctx, s, d),
        MavMessage::TIMESYNC(d) => handle_timesync(link, ctx, s, d),
        MavMessage::FILE_TRANSFER_PROTOCOL(d) => handle_file_transfer_protocol(link, ctx, s, d),
        MavMessage::SETUP_SIGNING(d) => handle_setup_signing(link, ctx, s, d),
        _ => {}
    }
}

pub fn handle_heartbeat(link: &mut Link, ctx: &mut Ctx, _s: &Sender, m: &HEARTBEAT_DATA) {
    // Ground stations (QGC, MAVSDK, pymavlink's default) heartbeat as GCS;
    // only they count for the link-loss failsafe.
    if m.mavtype == MavType::MAV_TYPE_GCS {
        link.gcs_heard(ctx.now);
    }
}

pub fn handle_set_mode(link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &SET_MODE_DATA) {
    let result = if !m
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    {
        Err(Denied::argument(
            "mode denied: only PX4 custom modes are supported",
        ))
    } else {
        match identity::mode_from_custom(m.custom_mode) {
            Some(mode) => ctx.vehicle.command(Command::SetMode(mode), true),
            None => Err(Denied::argument(format!(
                "mode denied: custom mode {:#x} not supported",
                m.custom_mode
            ))),
        }
    };
    // PX4 turns SET_MODE into DO_SET_MODE and acknowledges that; clients
    // that do not expect an ACK ignore it, and the next HEARTBEAT shows the mode.
    let res = match &result {
        Ok(()) => MavResult::MAV_RESULT_ACCEPTED,
        Err(_) => MavResult::MAV_RESULT_DENIED,
    };
    ctx.reply(
        s,
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            result: res,
            progress: 0,
            result_param2: 0,
            target_system: s.sysid,
            target_component: s.compid,
        }),
    );
    if let Err(d) = result {
        link.statustext(ctx, MavSeverity::MAV_SEVERITY_WARNING, &d.text);
    }
}

pub fn handle_ping(_link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &PING_DATA) {
    // A request has target 0/0; anything else is a reply to someone.
    if m.target_system != 0 || m.target_component != 0 {
        return;
    }
    ctx.reply(
        s,
        MavMessage::PING(PING_DATA {
            time_usec: m.time_usec,
            seq: m.seq,
            target_system: s.sysid,
            target_component: s.compid,
        }),
    );
}

pub fn handle_timesync(link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &TIMESYNC_DATA) {
    // tc1 = 0 marks a request; answer with our clock in ns.
    if m.tc1 != 0 {
        return;
    }
    let now_ns = (link.uptime_ms(ctx.now) as i64).saturating_mul(1_000_000);
    ctx.reply(
        s,
        MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: now_ns,
            ts1: m.ts1,
            target_system: s.sysid,
            target_component: s.compid,
        }),
    );
}

/// MAVLink FTP opcode of a negative acknowledgement, and the error code
/// "file not found" (mavlink.io FTP protocol).
const FTP_NAK: u8 = 129;
const FTP_ERR_FILE_NOT_FOUND: u8 = 10;

/// There is no file system: every FTP request gets a NAK at once, so that
/// MAVProxy falls back to the parameter protocol without waiting for its
/// FTP timeout. (FTP is not in AUTOPILOT_VERSION, so QGC never asks.)
pub fn handle_file_transfer_protocol(
    _link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &FILE_TRANSFER_PROTOCOL_DATA,
) {
    let req = &m.payload;
    if req[3] >= 128 {
        return; // an ACK/NAK from someone else's server
    }
    let mut p = [0u8; 251];
    let seq = u16::from_le_bytes([req[0], req[1]]).wrapping_add(1);
    p[0..2].copy_from_slice(&seq.to_le_bytes());
    p[2] = req[2]; // session
    p[3] = FTP_NAK;
    p[4] = 1; // size of data
    p[5] = req[3]; // the opcode being answered
    p[12] = FTP_ERR_FILE_NOT_FOUND;
    ctx.reply(
        s,
        MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
            target_network: 0,
            target_system: s.sysid,
            target_component: s.compid,
            payload: p,
        }),
    );
}

/// SETUP_SIGNING installs the key (all zeros with timestamp 0 removes it).
/// Once a key is required (MAV_SIGN_CFG > 0) this message, like any other,
/// only gets here signed with the current key; without a key anyone on the
/// link may set one, as PX4 over USB.
pub fn handle_setup_signing(link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &SETUP_SIGNING_DATA) {
    let off = m.secret_key.iter().all(|b| *b == 0) && m.initial_timestamp == 0;
    if m.initial_timestamp > MAX_TIMESTAMP {
        // A signature carries 48 bits: a clock set beyond them would sign
        // every later frame with a truncated, "replayed" timestamp.
        link.statustext(
            ctx,
            MavSeverity::MAV_SEVERITY_WARNING,
            "SETUP_SIGNING refused: initial_timestamp beyond 48 bits",
        );
        return;
    }
    let text = if off {
        link.signing.set_key(None, 0);
        "Signing disabled by SETUP_SIGNING".to_string()
    } else {
        link.signing
            .set_key(Some(m.secret_key), m.initial_timestamp);
        format!("Signing key set by {}/{}", s.sysid, s.compid)
    };
    link.changed.signing = true;
    tracing::info!("{text}");
    link.statustext(ctx, MavSeverity::MAV_SEVERITY_NOTICE, &text);
}
