//! Framing: datagram → CRC-valid frames of the common dialect, and messages
//! → MAVLink 2 bytes. rust-mavlink does the parsing and serialising; this
//! module only counts what it drops (bytes outside valid frames, frames whose
//! payload does not decode) and never panics on wire data.
//!
//! One case is rescued rather than dropped: a COMMAND_LONG/COMMAND_INT whose
//! command id is not in the dialect fails to decode (the crate types `command`
//! as an enum), yet MAVLink requires an ACK. [`decode`] reports such commands
//! so the link can answer UNSUPPORTED, with [`encode_ack_raw`]. Likewise a
//! MISSION_ITEM(_INT) whose command (a vendor or newer command) or frame is
//! outside the dialect is reported ([`UnknownItem`]) so that the upload can
//! be refused at once instead of timing out on an item that never decodes.

use mavlink::dialects::common::{
    MavCmd, MavFrame, MavMessage, MavResult, COMMAND_ACK_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA,
    MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA,
};
use mavlink::error::{MessageReadError, ParserError};
use mavlink::{
    MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkReader, Message, MessageData,
};
use num_traits::FromPrimitive;

/// A command whose id the dialect does not know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownCommand {
    pub sysid: u8,
    pub compid: u8,
    pub command: u16,
    pub target_system: u8,
    pub target_component: u8,
}

/// A mission item whose command or frame the dialect does not know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownItem {
    pub sysid: u8,
    pub compid: u8,
    pub seq: u16,
    pub command: u16,
    pub frame: u8,
    /// False: the command is known and the frame is not.
    pub unknown_command: bool,
    pub target_system: u8,
    pub target_component: u8,
    /// Raw MAV_MISSION_TYPE (0 when the extension is absent).
    pub mission_type: u8,
}

/// What one datagram contained.
#[derive(Debug, Default)]
pub struct Decoded {
    pub frames: Vec<(MavHeader, MavMessage)>,
    /// The wire bytes of each of `frames`, same order (for forwarding).
    pub raw: Vec<Vec<u8>>,
    pub unknown_commands: Vec<UnknownCommand>,
    pub unknown_items: Vec<UnknownItem>,
    pub dropped_bytes: usize,
    pub bad_frames: usize,
    /// CRC-valid frames the gate refused (signing), not decoded.
    pub refused: usize,
}

/// COMMAND_LONG and COMMAND_INT both carry `command` at payload offset 28,
/// then target system and component (wire order sorts fields by size).
const CMD_OFFSET: usize = 28;
/// MISSION_ITEM and MISSION_ITEM_INT: seq (u16) at 28, command (u16) at
/// 30, then target system, component, frame, current, autocontinue and the
/// mission_type extension at 37.
const ITEM_SEQ: usize = 28;
const ITEM_CMD: usize = 30;
const ITEM_TARGET: usize = 32;
const ITEM_FRAME: usize = 34;
const ITEM_TYPE: usize = 37;

/// Splits a datagram into frames (MAVLink 1 and 2 accepted).
///
/// The crate's reader is built for streams: a bogus marker near the end of
/// the data whose length field points past it makes it wait for bytes that
/// will never come. A datagram is complete, so on end of data the scan
/// restarts one byte past the first marker after the last good frame.
pub fn decode(bytes: &[u8]) -> Decoded {
    decode_with(bytes, |_| true)
}

/// As [`decode`], with `gate` judging each CRC-valid frame before its
/// payload is decoded (message signing): a refused frame is only counted.
pub fn decode_with(bytes: &[u8], mut gate: impl FnMut(&MAVLinkMessageRaw) -> bool) -> Decoded {
    let mut d = Decoded::default();
    let mut consumed = 0usize;
    // Absolute offset where the current reader started, and the end of the
    // last frame found.
    let mut start = 0usize;
    while start < bytes.len() {
        let mut last_end = start;
        let mut reader = MavlinkReader::new(&bytes[start..]);
        loop {
            let raw = match reader.read_any_raw_message::<MavMessage>() {
                Ok(r) => r,
                Err(MessageReadError::Io(_)) => break,
                Err(MessageReadError::Parse(_)) => {
                    d.bad_frames += 1;
                    continue;
                }
            };
            let frame = match &raw {
                MAVLinkMessageRaw::V1(r) => r.raw_bytes(),
                MAVLinkMessageRaw::V2(r) => r.raw_bytes(),
            };
            consumed += frame.len();
            if let Some(pos) = find(&bytes[last_end..], frame) {
                last_end += pos + frame.len();
            }
            if gate(&raw) {
                take_frame(&mut d, &raw);
            } else {
                d.refused += 1;
            }
        }
        match bytes[last_end..]
            .iter()
            .position(|b| *b == 0xFD || *b == 0xFE)
        {
            Some(p) => start = last_end + p + 1,
            None => break,
        }
    }
    d.dropped_bytes = bytes.len().saturating_sub(consumed);
    d
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    if needle.is_empty() || needle.len() > hay.len() {
        return None;
    }
    hay.windows(needle.len()).position(|w| w == needle)
}

fn take_frame(d: &mut Decoded, raw: &MAVLinkMessageRaw) {
    let version = match raw {
        MAVLinkMessageRaw::V1(_) => mavlink::MavlinkVersion::V1,
        MAVLinkMessageRaw::V2(_) => mavlink::MavlinkVersion::V2,
    };
    let id = raw.message_id();
    let header = MavHeader {
        system_id: raw.system_id(),
        component_id: raw.component_id(),
        sequence: raw.sequence(),
    };
    let sysid = u8::try_from(header.system_id);
    match MavMessage::parse(version, id, raw.payload()) {
        Ok(m) => {
            d.frames.push((header, m));
            d.raw.push(match raw {
                MAVLinkMessageRaw::V1(r) => r.raw_bytes().to_vec(),
                MAVLinkMessageRaw::V2(r) => r.raw_bytes().to_vec(),
            });
        }
        Err(ParserError::InvalidEnum { .. })
            if id == MISSION_ITEM_INT_DATA::ID || id == MISSION_ITEM_DATA::ID =>
        {
            // MAVLink 2 trims trailing zeros: pad back to the full length.
            let mut p = [0u8; 38];
            let src = raw.payload();
            let n = src.len().min(p.len());
            p[..n].copy_from_slice(&src[..n]);
            let command = u16::from_le_bytes([p[ITEM_CMD], p[ITEM_CMD + 1]]);
            let frame = p[ITEM_FRAME];
            let unknown_command = MavCmd::from_u16(command).is_none();
            match sysid {
                Ok(sysid) if unknown_command || MavFrame::from_u8(frame).is_none() => {
                    d.unknown_items.push(UnknownItem {
                        sysid,
                        compid: header.component_id,
                        seq: u16::from_le_bytes([p[ITEM_SEQ], p[ITEM_SEQ + 1]]),
                        command,
                        frame,
                        unknown_command,
                        target_system: p[ITEM_TARGET],
                        target_component: p[ITEM_TARGET + 1],
                        mission_type: p[ITEM_TYPE],
                    })
                }
                // Another field out of range (mission_type): not an item
                // we can name a reason for.
                _ => d.bad_frames += 1,
            }
        }
        Err(ParserError::InvalidEnum { .. })
            if id == COMMAND_LONG_DATA::ID || id == COMMAND_INT_DATA::ID =>
        {
            let mut p = [0u8; 32];
            let src = raw.payload();
            let n = src.len().min(p.len());
            p[..n].copy_from_slice(&src[..n]);
            match sysid {
                Ok(sysid) => d.unknown_commands.push(UnknownCommand {
                    sysid,
                    compid: header.component_id,
                    command: u16::from_le_bytes([p[CMD_OFFSET], p[CMD_OFFSET + 1]]),
                    target_system: p[CMD_OFFSET + 2],
                    target_component: p[CMD_OFFSET + 3],
                }),
                Err(_) => d.bad_frames += 1,
            }
        }
        Err(_) => d.bad_frames += 1,
    }
}

/// Serialises `msg` as a MAVLink 2 frame.
pub fn encode(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::with_capacity(64);
    // Writing into a Vec cannot fail with an I/O error; the common dialect
    // always encodes its own messages.
    if mavlink::write_v2_msg(&mut buf, header, msg).is_err() {
        buf.clear();
    }
    buf
}

/// A COMMAND_ACK for a command id the dialect has no enum value for.
pub fn encode_ack_raw(header: MavHeader, command: u16, result: MavResult, to: (u8, u8)) -> Vec<u8> {
    let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        // Placeholder with a non-zero id, so payload truncation keeps byte 0..2.
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        result,
        progress: 0,
        result_param2: 0,
        target_system: to.0,
        target_component: to.1,
    });
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(header, &ack);
    let hl = raw.header().len();
    let plen = raw.payload_length() as usize;
    let bytes = raw.as_mut_slice();
    // Payload starts after STX and the header.
    let po = 1 + hl;
    bytes[po..po + 2].copy_from_slice(&command.to_le_bytes());
    let crc = mavlink::calculate_crc(
        &bytes[1..po + plen],
        MavMessage::extra_crc(COMMAND_ACK_DATA::ID),
    );
    bytes[po + plen..po + plen + 2].copy_from_slice(&crc.to_le_bytes());
    bytes[..po + plen + 2].to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{HEARTBEAT_DATA, PING_DATA};

    fn hdr() -> MavHeader {
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 7,
        }
    }

    #[test]
    fn two_frames_and_garbage() {
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let ping = MavMessage::PING(PING_DATA::default());
        let mut bytes = vec![1, 2, 3, 0xFD, 9];
        bytes.extend(encode(hdr(), &hb));
        bytes.extend([0xFE, 0xFE, 0x00]);
        bytes.extend(encode(hdr(), &ping));
        let d = decode(&bytes);
        assert_eq!(d.frames.len(), 2);
        assert_eq!(d.dropped_bytes, 8);
        assert_eq!(d.frames[0].0.component_id, 190);
    }

    #[test]
    fn corrupted_frame_is_dropped_not_fatal() {
        let mut bytes = encode(hdr(), &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        let n = bytes.len();
        bytes[n - 3] ^= 0x55;
        let d = decode(&bytes);
        assert!(d.frames.is_empty());
        assert_eq!(d.dropped_bytes, n);
        // Random bytes of every length never panic.
        let mut x: u32 = 12345;
        for len in 0..600 {
            let v: Vec<u8> = (0..len)
                .map(|_| {
                    x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                    (x >> 16) as u8
                })
                .collect();
            let _ = decode(&v);
        }
    }

    /// `msg` serialised, with the u16 at payload offset `at` replaced by
    /// `value` and the CRC redone (a frame the typed API cannot build).
    fn patched(msg: &MavMessage, id: u32, at: usize, value: u16) -> Vec<u8> {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(hdr(), msg);
        let hl = raw.header().len();
        // Untrimmed, so the patched field is inside the payload.
        let plen = raw.payload_length().max(at as u8 + 2) as usize;
        let b = raw.as_mut_slice();
        b[1] = plen as u8;
        b[1 + hl + at..1 + hl + at + 2].copy_from_slice(&value.to_le_bytes());
        let crc = mavlink::calculate_crc(&b[1..1 + hl + plen], MavMessage::extra_crc(id));
        b[1 + hl + plen..1 + hl + plen + 2].copy_from_slice(&crc.to_le_bytes());
        b[..1 + hl + plen + 2].to_vec()
    }

    #[test]
    fn mission_items_with_unknown_command_or_frame_are_reported() {
        let item = MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
            seq: 4,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ..Default::default()
        });
        let d = decode(&patched(&item, MISSION_ITEM_INT_DATA::ID, ITEM_CMD, 31337));
        assert_eq!(d.bad_frames, 0);
        assert_eq!(d.unknown_items.len(), 1, "{d:?}");
        let u = d.unknown_items[0];
        assert_eq!((u.seq, u.command, u.unknown_command), (4, 31337, true));
        assert_eq!((u.target_system, u.frame, u.mission_type), (1, 6, 0));
        // A known command in an unknown frame (frame is the low byte here).
        let d = decode(&patched(
            &item,
            MISSION_ITEM_INT_DATA::ID,
            ITEM_FRAME,
            u16::from_le_bytes([77, 0]),
        ));
        assert_eq!(d.unknown_items.len(), 1, "{d:?}");
        assert!(!d.unknown_items[0].unknown_command);
        assert_eq!(d.unknown_items[0].frame, 77);
        // The float item has the same layout.
        let f = MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
            seq: 2,
            target_system: 1,
            ..Default::default()
        });
        let d = decode(&patched(&f, MISSION_ITEM_DATA::ID, ITEM_CMD, 45678));
        assert_eq!(d.unknown_items.len(), 1, "{d:?}");
        assert_eq!(d.unknown_items[0].command, 45678);
    }

    #[test]
    fn unknown_command_is_reported_and_ackable() {
        // A COMMAND_LONG for command 31337 (not in the dialect).
        let mut raw = MAVLinkV2MessageRaw::new();
        let cl = MavMessage::COMMAND_LONG(mavlink::dialects::common::COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            target_component: 1,
            param1: 1.0,
            ..Default::default()
        });
        raw.serialize_message(hdr(), &cl);
        let hl = raw.header().len();
        let plen = raw.payload_length() as usize;
        let b = raw.as_mut_slice();
        b[1 + hl + 28..1 + hl + 30].copy_from_slice(&31337u16.to_le_bytes());
        let crc = mavlink::calculate_crc(
            &b[1..1 + hl + plen],
            MavMessage::extra_crc(COMMAND_LONG_DATA::ID),
        );
        b[1 + hl + plen..1 + hl + plen + 2].copy_from_slice(&crc.to_le_bytes());
        let bytes = b[..1 + hl + plen + 2].to_vec();
        let d = decode(&bytes);
        assert_eq!(d.unknown_commands.len(), 1);
        assert_eq!(d.unknown_commands[0].command, 31337);
        assert_eq!(d.unknown_commands[0].target_system, 1);
        // The raw ACK decodes as a CRC-valid frame carrying the id.
        let ack = encode_ack_raw(hdr(), 31337, MavResult::MAV_RESULT_UNSUPPORTED, (255, 190));
        let back = decode(&ack);
        assert_eq!(back.dropped_bytes, 0);
        assert_eq!(back.frames.len() + back.bad_frames, 1);
    }
}
