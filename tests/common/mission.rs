//! The mission protocol from the client side, as MAVSDK drives it: upload
//! item by item answering the vehicle's requests, download, compare.

use std::time::Duration;

use mavlink::dialects::common::*;
use num_traits::FromPrimitive;
use quadsitl::mission::MissionItem;

use super::Client;

pub fn wire(it: &MissionItem) -> MISSION_ITEM_INT_DATA {
    MISSION_ITEM_INT_DATA {
        param1: it.param1,
        param2: it.param2,
        param3: it.param3,
        param4: it.param4,
        x: it.x,
        y: it.y,
        z: it.z,
        seq: it.seq,
        command: MavCmd::from_u16(it.command).expect("known command"),
        target_system: 1,
        target_component: 1,
        frame: MavFrame::from_u8(it.frame).expect("known frame"),
        current: it.current,
        autocontinue: it.autocontinue,
        mission_type: MavMissionType::from_u8(it.mission_type).expect("known type"),
    }
}

pub fn count(n: u16) -> MavMessage {
    count_of(n, MavMissionType::MAV_MISSION_TYPE_MISSION)
}

pub fn count_of(n: u16, kind: MavMissionType) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: n,
        target_system: 1,
        target_component: 1,
        mission_type: kind,
        opaque_id: 0,
    })
}

pub enum Got {
    Request(u16, bool),
    Ack(MavMissionResult),
}

pub fn next(c: &mut Client, timeout: Duration) -> Option<Got> {
    c.wait(timeout, |m| match m {
        MavMessage::MISSION_REQUEST_INT(r) => Some(Got::Request(r.seq, false)),
        MavMessage::MISSION_REQUEST(r) => Some(Got::Request(r.seq, true)),
        MavMessage::MISSION_ACK(a) => Some(Got::Ack(a.mavtype)),
        _ => None,
    })
}

/// Uploads `items` as MAVSDK does (INT items, answering each request);
/// `float` answers with the float MISSION_ITEM instead. Returns the ACK
/// result and how many plain MISSION_REQUESTs were seen.
pub fn upload_with(
    c: &mut Client,
    items: &[MissionItem],
    float: bool,
) -> (MavMissionResult, usize) {
    let kind = items
        .first()
        .map_or(MavMissionType::MAV_MISSION_TYPE_MISSION, |i| {
            MavMissionType::from_u8(i.mission_type).expect("known type")
        });
    c.send(&count_of(items.len() as u16, kind));
    let mut plain = 0;
    loop {
        match next(c, Duration::from_secs(3)).expect("mission upload: no answer") {
            Got::Request(seq, is_plain) => {
                plain += is_plain as usize;
                let it = &items[seq as usize];
                if float {
                    let w = wire(it);
                    c.send(&MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
                        param1: w.param1,
                        param2: w.param2,
                        param3: w.param3,
                        param4: w.param4,
                        x: it.x_f64() as f32,
                        y: it.y_f64() as f32,
                        z: w.z,
                        seq: w.seq,
                        command: w.command,
                        target_system: 1,
                        target_component: 1,
                        frame: w.frame,
                        current: w.current,
                        autocontinue: w.autocontinue,
                        mission_type: w.mission_type,
                    }));
                } else {
                    c.send(&MavMessage::MISSION_ITEM_INT(wire(it)));
                }
            }
            Got::Ack(r) => return (r, plain),
        }
    }
}

pub fn upload(c: &mut Client, items: &[MissionItem]) -> MavMissionResult {
    upload_with(c, items, false).0
}

pub fn download(c: &mut Client) -> Vec<MISSION_ITEM_INT_DATA> {
    download_of(c, MavMissionType::MAV_MISSION_TYPE_MISSION)
}

pub fn download_of(c: &mut Client, kind: MavMissionType) -> Vec<MISSION_ITEM_INT_DATA> {
    c.send(&MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: kind,
        },
    ));
    let n = c
        .wait(Duration::from_secs(2), |m| match m {
            MavMessage::MISSION_COUNT(k) if k.mission_type == kind => Some(k.count),
            _ => None,
        })
        .expect("MISSION_COUNT");
    let mut out = Vec::new();
    for seq in 0..n {
        c.send(&MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 1,
            target_component: 1,
            mission_type: kind,
        }));
        let it = c
            .wait(Duration::from_secs(2), |m| match m {
                MavMessage::MISSION_ITEM_INT(i) if i.seq == seq && i.mission_type == kind => {
                    Some(i.clone())
                }
                _ => None,
            })
            .expect("MISSION_ITEM_INT");
        out.push(it);
    }
    c.send(&accepted());
    out
}

pub fn same(a: &MISSION_ITEM_INT_DATA, b: &MissionItem) -> bool {
    let f = |x: f32, y: f32| x == y || (x.is_nan() && y.is_nan());
    a.seq == b.seq
        && a.command as u16 == b.command
        && a.frame as u8 == b.frame
        && a.x == b.x
        && a.y == b.y
        && f(a.z, b.z)
        && f(a.param1, b.param1)
        && f(a.param2, b.param2)
        && f(a.param3, b.param3)
        && f(a.param4, b.param4)
}

/// The MAVLink 2 bytes of `item` as MISSION_ITEM_INT with its command id
/// replaced by `command` (one the dialect may not know, which the typed API
/// cannot express), CRC redone.
pub fn raw_item_with_command(item: &MISSION_ITEM_INT_DATA, command: u16, sysid: u8) -> Vec<u8> {
    let mut raw = mavlink::MAVLinkV2MessageRaw::new();
    let h = mavlink::MavHeader {
        system_id: sysid as u32,
        component_id: 190,
        sequence: 0,
    };
    raw.serialize_message(h, &MavMessage::MISSION_ITEM_INT(item.clone()));
    let hl = raw.header().len();
    // Untrimmed to the command field at 30..32 at least.
    let plen = (raw.payload_length() as usize).max(32);
    let b = raw.as_mut_slice();
    b[1] = plen as u8;
    b[1 + hl + 30..1 + hl + 32].copy_from_slice(&command.to_le_bytes());
    let crc = mavlink::calculate_crc(
        &b[1..1 + hl + plen],
        <MavMessage as mavlink::Message>::extra_crc(
            <MISSION_ITEM_INT_DATA as mavlink::MessageData>::ID,
        ),
    );
    b[1 + hl + plen..1 + hl + plen + 2].copy_from_slice(&crc.to_le_bytes());
    b[..1 + hl + plen + 2].to_vec()
}

/// MAVSDK's per-step wait (`timeout_s`) and sends per step (`retries`),
/// from `mavlink_mission_transfer_client`.
pub const MAVSDK_TIMEOUT: Duration = Duration::from_millis(500);
pub const MAVSDK_RETRIES: u32 = 5;

/// What the next message during a transfer is, or a timeout.
fn transfer_msg(c: &mut Client, until: std::time::Instant) -> Option<MavMessage> {
    let left = until.saturating_duration_since(std::time::Instant::now());
    c.wait(left, |m| match m {
        MavMessage::MISSION_REQUEST_INT(_)
        | MavMessage::MISSION_ACK(_)
        | MavMessage::MISSION_COUNT(_)
        | MavMessage::MISSION_ITEM_INT(_) => Some(m.clone()),
        _ => None,
    })
}

/// An upload as MAVSDK's UploadWorkItem does it: COUNT resent on timeout
/// until the first request; each item sent when requested; a request for an
/// item already sent counts against [`MAVSDK_RETRIES`]; a timeout while
/// sending items only counts (MAVSDK resends nothing, the vehicle must
/// re-request); the ACK ends it.
pub fn mavsdk_upload(c: &mut Client, items: &[MissionItem]) -> Result<(), String> {
    mavsdk_upload_losing(c, items, |_| false)
}

/// [`mavsdk_upload`] on a link that loses the item sends for which
/// `lose(seq)` is true (called once per send of an item).
pub fn mavsdk_upload_losing(
    c: &mut Client,
    items: &[MissionItem],
    mut lose: impl FnMut(u16) -> bool,
) -> Result<(), String> {
    use std::time::Instant;
    let mut retries = 0u32;
    let mut counting = true;
    let mut next: u16 = 0;
    c.send(&count(items.len() as u16));
    retries += 1;
    let mut timer = Instant::now() + MAVSDK_TIMEOUT;
    loop {
        match transfer_msg(c, timer) {
            Some(MavMessage::MISSION_REQUEST_INT(r)) => {
                counting = false;
                if next < r.seq {
                    continue;
                } else if next > r.seq {
                    if retries >= MAVSDK_RETRIES {
                        return Err(format!("item {}: retries exceeded", r.seq));
                    }
                } else {
                    retries = 0;
                }
                timer = Instant::now() + MAVSDK_TIMEOUT;
                next = r.seq;
                let it = items
                    .get(next as usize)
                    .ok_or_else(|| format!("request for item {next} out of range"))?;
                if !lose(next) {
                    c.send(&MavMessage::MISSION_ITEM_INT(wire(it)));
                }
                next += 1;
                retries += 1;
            }
            Some(MavMessage::MISSION_ACK(a)) => {
                if a.mavtype != MavMissionResult::MAV_MISSION_ACCEPTED {
                    return Err(format!("ACK {:?}", a.mavtype));
                }
                return if next as usize == items.len() {
                    Ok(())
                } else {
                    Err(format!("ACK after item {next} of {}", items.len()))
                };
            }
            Some(_) => {}
            None => {
                if retries >= MAVSDK_RETRIES {
                    return Err(format!("timeout at item {next} (counting: {counting})"));
                }
                if counting {
                    c.send(&count(items.len() as u16));
                }
                retries += 1;
                timer = Instant::now() + MAVSDK_TIMEOUT;
            }
        }
    }
}

/// A download as MAVSDK's DownloadWorkItem does it: REQUEST_LIST, then
/// each item in turn, the request resent on every timeout (five sends per
/// step); items other than the awaited one are ignored; ACK at the end.
pub fn mavsdk_download(c: &mut Client) -> Result<Vec<MISSION_ITEM_INT_DATA>, String> {
    use std::time::Instant;
    let list = MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    });
    let req = |seq| {
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        })
    };
    let mut out = Vec::new();
    let mut expected: Option<u16> = None;
    let mut next = 0u16;
    c.send(&list);
    let mut retries = 1u32;
    let mut timer = Instant::now() + MAVSDK_TIMEOUT;
    loop {
        match transfer_msg(c, timer) {
            Some(MavMessage::MISSION_COUNT(k)) => {
                if k.count == 0 {
                    return Ok(out);
                }
                timer = Instant::now() + MAVSDK_TIMEOUT;
                next = 0;
                out.clear();
                expected = Some(k.count);
                c.send(&req(next));
                retries = 1;
            }
            Some(MavMessage::MISSION_ITEM_INT(it)) => {
                timer = Instant::now() + MAVSDK_TIMEOUT;
                if expected.is_none() || it.seq != next {
                    continue;
                }
                out.push(it);
                if Some(next + 1) == expected {
                    c.send(&accepted());
                    return Ok(out);
                }
                next += 1;
                c.send(&req(next));
                retries = 1;
            }
            Some(_) => {}
            None => {
                if retries >= MAVSDK_RETRIES {
                    return Err(format!("download timeout at item {next}"));
                }
                match expected {
                    None => c.send(&list),
                    Some(_) => c.send(&req(next)),
                }
                retries += 1;
                timer = Instant::now() + MAVSDK_TIMEOUT;
            }
        }
    }
}

/// The client's MISSION_ACK ending a download.
pub fn accepted() -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: 1,
        target_component: 1,
        mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    })
}
