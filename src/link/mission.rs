//! Mission protocol server (MAVLink mission microservice, MISSION_INT).
//!
//! - Upload: MISSION_COUNT → we send MISSION_REQUEST_INT(seq) for each item
//!   in turn → MISSION_ITEM_INT (or the float MISSION_ITEM of old pymavlink
//!   scripts; we then ask with MISSION_REQUEST, as PX4 does) → MISSION_ACK
//!   after the last item only (MAVSDK treats an earlier ACK as an error).
//!   The whole mission is validated ([`crate::mission::validate`] around
//!   home) before it replaces the old one; a refused, cancelled or timed-out
//!   upload leaves the previous mission untouched. Refusals carry the
//!   MAV_MISSION_RESULT of the first bad item plus a STATUSTEXT naming it.
//! - Download: MISSION_REQUEST_LIST → MISSION_COUNT; MISSION_REQUEST_INT →
//!   MISSION_ITEM_INT, MISSION_REQUEST → MISSION_ITEM. The client drives a
//!   download; on a clean link it needs no state here. On a link where the
//!   requester's frames go missing ([`super::LossMeter`]) the vehicle also
//!   keeps it moving: when the next request does not come within a
//!   re-request interval, the last item asked for is sent again together
//!   with the two after it ([`SERVE_WINDOW`]). A client that lost the item
//!   takes the first, one whose request was lost the second, one that took
//!   the second and lost its next request the third; MAVSDK ignores the
//!   ones it does not await; MAVSDK would otherwise wait 0.5 s per loss and
//!   give up after 5 in a row. Before the first request it is the
//!   MISSION_COUNT that is sent again. Never on a clean link, where a naive script
//!   reading 'the next MISSION_ITEM' must not see one it did not ask for.
//!   Items ahead of the awaited one go to MAVSDK only ([`serve_window`]):
//!   QGC keeps them in arrival order.
//! - MISSION_CLEAR_ALL → ACK; MISSION_SET_CURRENT → MISSION_CURRENT; a
//!   MISSION_ACK other than ACCEPTED from the client during an upload
//!   cancels it (an ACCEPTED one is the end of a download, perhaps late).
//! - Fence and rally (MAV_MISSION_TYPE_FENCE / _RALLY) go through the same
//!   upload, download and clear paths, each type stored on its own: a fence
//!   upload is validated into zones ([`crate::mission::fence::parse_fence`])
//!   and handed to the vehicle's geofence, a rally upload into points; a
//!   mission upload is then also checked against the fence: a leg that
//!   would leave the allowed area (cross an exclusion zone, leave the
//!   inclusion fence, exceed GF_MAX_*) is refused with MAV_MISSION_INVALID
//!   and a STATUSTEXT naming the item and the fence item. A fence uploaded
//!   under a stored mission that crosses it is accepted with a warning (the
//!   breach check stops the vehicle in flight). All three persist together
//!   in the state dir's `mission.plan`.
//! - One upload per peer (ip:port + sysid/compid) at a time; a new COUNT
//!   from the same peer restarts it. Re-requests run on the wall clock, at
//!   a few round trips ([`Rtt`]): each request answered by its item without
//!   a re-request is a round-trip sample (Karn's rule: a re-requested one
//!   is ambiguous and not sampled); the awaited item is asked for again
//!   after max(3 srtt, srtt + 4 rttvar), bounded to [`RETRY_MIN`,
//!   `RETRY_MAX`] and doubled once while unanswered, and
//!   [`RETRY_INITIAL`] before a sample exists (PX4: a fixed 250 ms). Why not as
//!   fast as possible: MAVSDK counts every request for an item it already
//!   sent against 5 sends per item, so a spurious re-request costs as much
//!   as a lost item; why well under 500 ms: MAVSDK waits 0.5 s for each
//!   request and counts every such wait against the same 5, so a
//!   re-request must reach it within 0.5 s even when one is lost. Every
//!   second re-request asks for the item before the awaited one first
//!   ([`resync`]): MAVSDK starts its count of 5 afresh on that.
//!   The final ACK is repeated to a lossy client ([`ACK_REPEATS`]).
//!   After [`UPLOAD_TIMEOUT`] without progress the upload is cancelled
//!   (ACK OPERATION_CANCELLED).
//!   Duplicates of received items are ignored; out-of-order items are
//!   ignored and the awaited one asked for again.
//! - An item whose command (a vendor or newer command) or frame the dialect
//!   does not know cannot be decoded into a typed message; the codec reads
//!   it from the raw frame and the upload is refused at once
//!   (MAV_MISSION_UNSUPPORTED / UNSUPPORTED_FRAME, STATUSTEXT naming the
//!   item and the id), the previous mission kept.
//! - Item 0 is a real item, except the home row 0 of a `QGC WPL 110` file
//!   as MAVProxy's `wp load` sends it (NAV_WAYPOINT, frame 0, at home, on
//!   the ground, `current` = 1): it is kept for download but not flown.
//!
//! Execution: the validated mission becomes a [`MissionSource`] plugged into
//! the commander (Mission mode). Its events come back here through
//! [`tick`]: MISSION_CURRENT on change (plus the 1 Hz stream),
//! MISSION_ITEM_REACHED, STATUSTEXT.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    MavCmd, MavFrame, MavMessage, MavMissionResult, MavMissionType, MavSeverity, MissionState,
    MISSION_ACK_DATA, MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA, MISSION_CURRENT_DATA,
    MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA, MISSION_ITEM_REACHED_DATA, MISSION_REQUEST_DATA,
    MISSION_REQUEST_INT_DATA, MISSION_REQUEST_LIST_DATA, MISSION_SET_CURRENT_DATA,
};
use num_traits::FromPrimitive;

use crate::math::geo::Geodetic;

use super::codec::UnknownItem;
use super::{Ctx, Dest, Link, PeerId, Sender};
use crate::flight::source::MissionSource;
use crate::flight::FlightMode;
use crate::mission::executor::{self, MissionEvent};
use crate::mission::{self as mis, fence, Action, MissionError, MissionItem, MissionResult};

/// Re-request interval before a round trip was measured: the cap (PX4's
/// fixed 250 ms would allow only one try per MAVSDK wait).
pub const RETRY_INITIAL: Duration = RETRY_MAX;
/// Shortest re-request interval: below it a client on a loaded machine
/// (scheduling stalls of tens of ms) would be asked again spuriously, which
/// costs it one of MAVSDK's 5 sends.
pub const RETRY_MIN: Duration = Duration::from_millis(80);
/// Longest re-request interval (also the cap of the back-off): three tries
/// within MAVSDK's 0.5 s wait for each request.
pub const RETRY_MAX: Duration = Duration::from_millis(150);
/// An upload without progress for this long is cancelled.
pub const UPLOAD_TIMEOUT: Duration = Duration::from_secs(3);

/// Smoothed round-trip time of the mission protocol (RFC 6298's estimator,
/// gains 1/8 and 1/4).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Rtt {
    srtt: Option<Duration>,
    var: Duration,
}

impl Rtt {
    pub fn sample(&mut self, d: Duration) {
        match self.srtt {
            None => {
                self.srtt = Some(d);
                self.var = d / 2;
            }
            Some(s) => {
                let err = s.abs_diff(d);
                self.var = (self.var * 3 + err) / 4;
                self.srtt = Some((s * 7 + d) / 8);
            }
        }
    }

    /// The smoothed round trip, if measured.
    pub fn srtt(&self) -> Option<Duration> {
        self.srtt
    }

    /// Re-request interval after `backoff` unanswered re-requests.
    pub fn interval(&self, backoff: u32) -> Duration {
        let base = match self.srtt {
            None => RETRY_INITIAL,
            Some(s) => (s * 3).max(s + self.var * 4).clamp(RETRY_MIN, RETRY_MAX),
        };
        base.saturating_mul(1 << backoff.min(1)).min(RETRY_MAX)
    }
}
/// Most items accepted in one mission.
pub const MAX_ITEMS: u16 = 2000;

/// Finished uploads remembered (for a lost final ACK).
const MAX_FINISHED: usize = 64;
/// Uploads in flight at once (one per peer; a flood of peers is refused).
const MAX_UPLOADS: usize = 16;

/// Extra copies of an upload's final ACK, [`ACK_REPEAT_EVERY`] apart: they
/// span 1.5 s of MAVSDK's 2.5 s wait for it (5 × 0.5 s), so all copies are
/// lost with probability 0.25⁷ at 25 % loss rather than 0.25⁴ (0.4 % of
/// uploads) with three copies a re-request interval apart.
pub const ACK_REPEATS: u8 = 6;
/// Spacing of the final ACK's copies.
pub const ACK_REPEAT_EVERY: Duration = Duration::from_millis(250);

/// A final ACK still to be repeated.
#[derive(Debug, Clone)]
struct Repeat {
    to: Sender,
    msg: MavMessage,
    every: Duration,
    next: Instant,
    left: u8,
}

/// A download served to a lossy requester (module doc).
#[derive(Debug, Clone)]
struct Serving {
    sender: Sender,
    kind: MavMissionType,
    float: bool,
    /// The last item asked for, and when it was sent.
    seq: u16,
    sent_at: Instant,
    /// Next unrequested send.
    next: Instant,
    tries: u32,
    /// Before the first request: the MISSION_COUNT, sent again instead of
    /// items (MAVSDK restarts on a COUNT, its retries reset).
    count: Option<MavMessage>,
}

/// Unrequested sends per item before the vehicle stops pushing.
const SERVE_TRIES: u32 = 10;
/// Items pushed each time, from the last one asked for: that one (its
/// answer lost), the next (the request for it lost), and the one after,
/// for a client that took the pushed next item and whose request for the
/// one after was lost too: every pushed item restarts MAVSDK's 0.5 s
/// wait, so without it MAVSDK asks for nothing until the pushes stop. A
/// Monte Carlo of MAVSDK's download at 25 % loss each way
/// (`sitl/lossy_model.py`): 2 items lose 1.3 % of 50-item downloads,
/// 3 items 0.2 % (and halve its median time, 6.9 → 3.0 s).
const SERVE_WINDOW: u16 = 3;
/// MAVSDK's own system id as a ground station (`Mavsdk::DEFAULT_SYSTEM_ID_GCS`).
pub const MAVSDK_GCS_SYSID: u8 = 245;
/// Pushes of the awaited item alone, for a requester that may keep items
/// out of order: enough for a lost answer (0.25³ at 25 % loss), few
/// enough that its own timer (restarted by every item it receives, in QGC
/// as in MAVSDK) soon re-requests an item whose request was lost.
const SERVE_TRIES_IN_ORDER: u32 = 3;

/// Items pushed ahead of the awaited one, and how often, for requester `s`.
/// QGC's `PlanManager::_handleMissionItem` keeps any requested item that
/// has not come yet, appended in arrival order: if the awaited item n is
/// lost and a pushed n + 1 arrives, QGC's mission comes out with n + 1
/// before n. MAVSDK keeps only the item it awaits, so only to MAVSDK (its
/// default ground-station id) does the vehicle push ahead; everyone else
/// gets the awaited item only, and its own re-requests do the rest.
fn serve_window(s: &Sender) -> (u16, u32) {
    if s.sysid == MAVSDK_GCS_SYSID {
        (SERVE_WINDOW, SERVE_TRIES)
    } else {
        (1, SERVE_TRIES_IN_ORDER)
    }
}

/// Who an upload belongs to.
type PeerKey = (PeerId, u8, u8);

#[derive(Debug, Clone)]
struct Upload {
    sender: Sender,
    kind: MavMissionType,
    count: u16,
    items: Vec<MissionItem>,
    /// The client answers with float MISSION_ITEM: ask with MISSION_REQUEST.
    float: bool,
    /// Next re-request.
    deadline: Instant,
    /// When the awaited item was first asked for.
    asked_at: Instant,
    /// Re-requests of the awaited item so far (0: its answer is an RTT sample).
    backoff: u32,
    /// Last item received (or the COUNT).
    progress_at: Instant,
    rtt: Rtt,
}

/// Mission state of the link: the stored mission and the uploads in flight.
#[derive(Debug, Default)]
pub struct MissionServer {
    /// The mission as uploaded (what a download returns).
    items: Vec<MissionItem>,
    /// The fence items as uploaded.
    fence: Vec<MissionItem>,
    /// The rally items as uploaded.
    rally: Vec<MissionItem>,
    uploads: HashMap<PeerKey, Upload>,
    /// Last MISSION_CURRENT content sent (to send on change).
    last_current: Option<(u16, u16, u8)>,
    /// Bumped on every change of the stored mission (MISSION_ACK opaque_id).
    mission_id: u32,
    in_mission_mode: bool,
    /// Round trip measured by the last upload (seeds the next one).
    rtt: Rtt,
    /// Final ACKs still to be repeated.
    repeats: Vec<Repeat>,
    /// Downloads kept moving for lossy requesters.
    serving: HashMap<PeerKey, Serving>,
    /// The last finished upload per peer (the seq of the item that ended
    /// it, kind, result): a client whose ACK was lost resends that item and
    /// gets the ACK again.
    finished: HashMap<PeerKey, (u16, MavMissionType, MavMissionResult)>,
}

impl MissionServer {
    /// The stored mission items.
    pub fn items(&self) -> &[MissionItem] {
        &self.items
    }

    /// The stored items of one mission type (empty for other types).
    pub fn stored(&self, kind: MavMissionType) -> &[MissionItem] {
        match kind {
            MavMissionType::MAV_MISSION_TYPE_MISSION => &self.items,
            MavMissionType::MAV_MISSION_TYPE_FENCE => &self.fence,
            MavMissionType::MAV_MISSION_TYPE_RALLY => &self.rally,
            _ => &[],
        }
    }

    /// Mission, fence and rally items in one list (each item carries its
    /// type): what the state dir keeps.
    pub fn all_items(&self) -> Vec<MissionItem> {
        let mut v = self.items.clone();
        v.extend_from_slice(&self.fence);
        v.extend_from_slice(&self.rally);
        v
    }

    /// Uploads in flight.
    pub fn uploads(&self) -> usize {
        self.uploads.len()
    }

    /// MISSION_CURRENT as of the last tick (the 1 Hz stream sends this).
    pub fn mission_current(&self) -> MavMessage {
        let (seq, total, state) = self.last_current.unwrap_or((0, 0, 1));
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq,
            total,
            mission_state: MissionState::from_u8(state)
                .unwrap_or(MissionState::MISSION_STATE_UNKNOWN),
            mission_mode: if self.in_mission_mode { 1 } else { 2 },
            mission_id: 0,
            fence_id: 0,
            rally_points_id: 0,
        })
    }

    /// Round trip measured by the last upload.
    pub fn rtt(&self) -> Rtt {
        self.rtt
    }

    /// Earliest re-request deadline.
    pub fn next_due(&self) -> Option<Instant> {
        let r = self.repeats.iter().map(|r| r.next);
        let d = self.serving.values().map(|d| d.next);
        self.uploads
            .values()
            .map(|u| u.deadline)
            .chain(r)
            .chain(d)
            .min()
    }
}

/// MISSION_CURRENT now.
pub fn mission_current(v: &crate::flight::Vehicle) -> MavMessage {
    let (seq, total, state) = progress(v);
    MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
        seq,
        total,
        mission_state: state,
        // 1 = in mission mode, 2 = suspended (another mode flies).
        mission_mode: if v.status().mode == FlightMode::Mission {
            1
        } else {
            2
        },
        mission_id: 0,
        fence_id: 0,
        rally_points_id: 0,
    })
}

fn source(v: &mut crate::flight::Vehicle) -> Option<&mut MissionSource> {
    v.commander.mission_mut()
}

fn progress(v: &crate::flight::Vehicle) -> (u16, u16, MissionState) {
    match v.status().mission {
        None => (0, 0, MissionState::MISSION_STATE_NO_MISSION),
        Some((seq, total, st)) => {
            let st = match st {
                executor::MissionState::NoMission => MissionState::MISSION_STATE_NO_MISSION,
                executor::MissionState::NotStarted => MissionState::MISSION_STATE_NOT_STARTED,
                executor::MissionState::Active => MissionState::MISSION_STATE_ACTIVE,
                executor::MissionState::Paused => MissionState::MISSION_STATE_PAUSED,
                executor::MissionState::Complete => MissionState::MISSION_STATE_COMPLETE,
            };
            (seq, total, st)
        }
    }
}

fn ack(s: &Sender, kind: MavMissionType, result: MavMissionResult, id: u32) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: s.sysid,
        target_component: s.compid,
        mavtype: result,
        mission_type: kind,
        opaque_id: id,
    })
}

fn result_of(r: MissionResult) -> MavMissionResult {
    MavMissionResult::from_u8(r as u8).unwrap_or(MavMissionResult::MAV_MISSION_ERROR)
}

fn key(s: &Sender) -> PeerKey {
    (s.peer, s.sysid, s.compid)
}

fn request(u: &Upload, seq: u16) -> MavMessage {
    if u.float {
        MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
            seq,
            target_system: u.sender.sysid,
            target_component: u.sender.compid,
            mission_type: u.kind,
        })
    } else {
        MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
            seq,
            target_system: u.sender.sysid,
            target_component: u.sender.compid,
            mission_type: u.kind,
        })
    }
}

fn count_msg(s: &Sender, kind: MavMissionType, count: u16, id: u32) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count,
        target_system: s.sysid,
        target_component: s.compid,
        mission_type: kind,
        opaque_id: id,
    })
}

pub fn handle_mission_request_list(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &MISSION_REQUEST_LIST_DATA,
) {
    link.mission.serving.remove(&key(s));
    // A client that starts a download is done with its upload: no more
    // copies of that upload's ACK.
    link.mission.repeats.retain(|r| key(&r.to) != key(s));
    let n = link.mission.stored(m.mission_type).len() as u16;
    let msg = count_msg(s, m.mission_type, n, link.mission.mission_id);
    if n > 0 && link.loss.lossy(s) {
        let every = link.mission.rtt.interval(0);
        link.mission.serving.insert(
            key(s),
            Serving {
                sender: *s,
                kind: m.mission_type,
                float: false,
                seq: 0,
                sent_at: ctx.now,
                next: ctx.now + every,
                tries: 0,
                count: Some(msg.clone()),
            },
        );
    }
    ctx.reply(s, msg);
}

fn item_int(it: &MissionItem, s: &Sender) -> MavMessage {
    MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        param1: it.param1,
        param2: it.param2,
        param3: it.param3,
        param4: it.param4,
        x: it.x,
        y: it.y,
        z: it.z,
        seq: it.seq,
        command: MavCmd::from_u16(it.command).unwrap_or(MavCmd::MAV_CMD_NAV_WAYPOINT),
        target_system: s.sysid,
        target_component: s.compid,
        frame: MavFrame::from_u8(it.frame).unwrap_or(MavFrame::MAV_FRAME_GLOBAL),
        current: it.current,
        autocontinue: it.autocontinue,
        mission_type: MavMissionType::from_u8(it.mission_type)
            .unwrap_or(MavMissionType::MAV_MISSION_TYPE_MISSION),
    })
}

fn item_float(it: &MissionItem, s: &Sender) -> MavMessage {
    MavMessage::MISSION_ITEM(MISSION_ITEM_DATA {
        param1: it.param1,
        param2: it.param2,
        param3: it.param3,
        param4: it.param4,
        x: it.x_f64() as f32,
        y: it.y_f64() as f32,
        z: it.z,
        seq: it.seq,
        command: MavCmd::from_u16(it.command).unwrap_or(MavCmd::MAV_CMD_NAV_WAYPOINT),
        target_system: s.sysid,
        target_component: s.compid,
        frame: MavFrame::from_u8(it.frame).unwrap_or(MavFrame::MAV_FRAME_GLOBAL),
        current: it.current,
        autocontinue: it.autocontinue,
        mission_type: MavMissionType::from_u8(it.mission_type)
            .unwrap_or(MavMissionType::MAV_MISSION_TYPE_MISSION),
    })
}

fn download(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    seq: u16,
    kind: MavMissionType,
    float: bool,
) {
    let item = link.mission.stored(kind).get(seq as usize).copied();
    let k = key(s);
    if let Some(d) = link.mission.serving.get(&k) {
        // The request after the one answered: a round-trip sample if that
        // answer went out once.
        if seq == d.seq.wrapping_add(1) && d.tries == 0 && d.count.is_none() {
            link.mission.rtt.sample(ctx.now.duration_since(d.sent_at));
        }
    }
    match (item, link.loss.lossy(s)) {
        (Some(_), true) => {
            let every = link.mission.rtt.interval(0);
            link.mission.serving.insert(
                k,
                Serving {
                    sender: *s,
                    kind,
                    float,
                    seq,
                    sent_at: ctx.now,
                    next: ctx.now + every,
                    tries: 0,
                    count: None,
                },
            );
        }
        _ => {
            link.mission.serving.remove(&k);
        }
    }
    match item {
        Some(it) if float => ctx.reply(s, item_float(&it, s)),
        Some(it) => ctx.reply(s, item_int(&it, s)),
        None => ctx.reply(
            s,
            ack(
                s,
                kind,
                MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                link.mission.mission_id,
            ),
        ),
    }
}

pub fn handle_mission_request_int(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &MISSION_REQUEST_INT_DATA,
) {
    download(link, ctx, s, m.seq, m.mission_type, false);
}

pub fn handle_mission_request(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &MISSION_REQUEST_DATA,
) {
    download(link, ctx, s, m.seq, m.mission_type, true);
}

pub fn handle_mission_count(link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &MISSION_COUNT_DATA) {
    let id = link.mission.mission_id;
    if !matches!(
        m.mission_type,
        MavMissionType::MAV_MISSION_TYPE_MISSION
            | MavMissionType::MAV_MISSION_TYPE_FENCE
            | MavMissionType::MAV_MISSION_TYPE_RALLY
    ) {
        ctx.reply(
            s,
            ack(
                s,
                m.mission_type,
                MavMissionResult::MAV_MISSION_UNSUPPORTED,
                id,
            ),
        );
        return;
    }
    link.mission.uploads.remove(&key(s));
    link.mission.finished.remove(&key(s));
    link.mission.serving.remove(&key(s));
    link.mission.repeats.retain(|r| key(&r.to) != key(s));
    if m.count == 0 {
        // An empty upload clears the mission (MAVSDK's clear does this too).
        clear(link, ctx, m.mission_type);
        ctx.reply(
            s,
            ack(
                s,
                m.mission_type,
                MavMissionResult::MAV_MISSION_ACCEPTED,
                link.mission.mission_id,
            ),
        );
        return;
    }
    if m.count > MAX_ITEMS {
        link.statustext(
            ctx,
            MavSeverity::MAV_SEVERITY_WARNING,
            &format!("Mission refused: {} items, at most {MAX_ITEMS}", m.count),
        );
        ctx.reply(
            s,
            ack(
                s,
                m.mission_type,
                MavMissionResult::MAV_MISSION_NO_SPACE,
                id,
            ),
        );
        return;
    }
    if link.mission.uploads.len() >= MAX_UPLOADS {
        ctx.reply(
            s,
            ack(s, m.mission_type, MavMissionResult::MAV_MISSION_DENIED, id),
        );
        return;
    }
    let u = Upload {
        sender: *s,
        kind: m.mission_type,
        count: m.count,
        items: Vec::with_capacity(m.count as usize),
        float: false,
        deadline: ctx.now + link.mission.rtt.interval(0),
        asked_at: ctx.now,
        backoff: 0,
        progress_at: ctx.now,
        rtt: link.mission.rtt,
    };
    ctx.reply(s, request(&u, 0));
    link.mission.uploads.insert(key(s), u);
}

pub fn handle_mission_item_int(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &MISSION_ITEM_INT_DATA,
) {
    let it = MissionItem {
        seq: m.seq,
        frame: m.frame as u8,
        command: m.command as u16,
        current: m.current,
        autocontinue: m.autocontinue,
        param1: m.param1,
        param2: m.param2,
        param3: m.param3,
        param4: m.param4,
        x: m.x,
        y: m.y,
        z: m.z,
        mission_type: m.mission_type as u8,
    };
    upload_item(link, ctx, s, it, false);
}

pub fn handle_mission_item(link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &MISSION_ITEM_DATA) {
    let frame = m.frame as u8;
    let it = MissionItem {
        seq: m.seq,
        frame,
        command: m.command as u16,
        current: m.current,
        autocontinue: m.autocontinue,
        param1: m.param1,
        param2: m.param2,
        param3: m.param3,
        param4: m.param4,
        x: MissionItem::encode_coord(frame, m.x as f64),
        y: MissionItem::encode_coord(frame, m.y as f64),
        z: m.z,
        mission_type: m.mission_type as u8,
    };
    upload_item(link, ctx, s, it, true);
}

/// True when item `seq` is the one the sender's upload awaits. Otherwise
/// answers what needs an answer: with no upload in progress, the item that
/// ended the last one again means our ACK was lost (it is sent again;
/// anything else is a stray); an item from the future gets the awaited one
/// asked for again (a duplicate does not: the client resends on its own
/// timeout).
fn awaited(link: &mut Link, ctx: &mut Ctx, s: &Sender, seq: u16) -> bool {
    let k = key(s);
    let Some(u) = link.mission.uploads.get_mut(&k) else {
        if let Some((last, kind, r)) = link.mission.finished.get(&k).copied() {
            if seq == last {
                ctx.reply(s, ack(s, kind, r, link.mission.mission_id));
            }
        }
        return false;
    };
    let expected = u.items.len() as u16;
    if seq > expected {
        // Asked again: its answer is no longer a clean round-trip sample.
        u.backoff = u.backoff.max(1);
        let msg = request(u, expected);
        ctx.reply(s, msg);
    }
    seq == expected
}

fn upload_item(link: &mut Link, ctx: &mut Ctx, s: &Sender, it: MissionItem, float: bool) {
    if !awaited(link, ctx, s, it.seq) {
        return;
    }
    let k = key(s);
    let Some(u) = link.mission.uploads.get_mut(&k) else {
        return;
    };
    let expected = u.items.len() as u16;
    u.float |= float;
    // Stored as the type uploaded (some clients leave the item's type 0).
    let mut it = it;
    it.mission_type = u.kind as u8;
    u.items.push(it);
    if u.backoff == 0 {
        u.rtt.sample(ctx.now.duration_since(u.asked_at));
    }
    u.asked_at = ctx.now;
    u.backoff = 0;
    u.progress_at = ctx.now;
    u.deadline = ctx.now + u.rtt.interval(0);
    link.mission.rtt = u.rtt;
    if (u.items.len() as u16) < u.count {
        let msg = request(u, expected + 1);
        ctx.reply(s, msg);
        return;
    }
    let Some(u) = link.mission.uploads.remove(&k) else {
        return;
    };
    finish_upload(link, ctx, s, u);
}

/// Whether the `backoff`-th re-request of item `awaited` (of `count`) is
/// preceded by a request for the item before it (already received; its
/// duplicate is ignored). MAVSDK counts every send of the item it is on, and
/// every 0.5 s wait, against 5 per item, and starts that count afresh only
/// on a request for the item after the one it sent last
/// (`mavlink_mission_transfer_client.cpp`, `process_mission_request_int`):
/// asking for `awaited - 1` first makes the request for `awaited` that
/// fresh start, so a run of lost items or lost requests no longer uses up
/// its 5 sends. Every second re-request only: on the others a lost request
/// costs MAVSDK nothing, and alternating is what a Monte Carlo of MAVSDK's
/// upload at 25 % loss each way found best (`sitl/lossy_model.py`: 6.6 %
/// of 50-item uploads lost with plain re-requests, 1.1 % alternating,
/// 5.4 % asking for the item before on every one).
/// Never for item 0 (there is none before it). For the last item the one
/// before it is asked for alone, the last at the next re-request: a pair
/// that arrived swapped would leave MAVSDK one item back when our final
/// ACK comes, a protocol error to it. Without any resync there, a MAVSDK
/// put one item back by a late request for item n − 2 (a reordered resync
/// pair for n − 1) ignores every request for the last item ("sequence
/// incorrect", its wait not restarted) and gives up: 2 of 20 round trips
/// at 25 % loss with the proxy's 3 % reordering (`tests/link_lossy.rs`,
/// seed 3). QGC (`PlanManager::_handleMissionRequest`) and pymavlink
/// scripts answer any request, so the extra one costs them one item sent
/// twice.
fn resync(backoff: u32, awaited: u16, count: u16) -> bool {
    backoff.is_multiple_of(2) && awaited > 0 && awaited < count
}

/// True for the home row 0 of a WPL file as `wp load` sends it.
fn is_wpl_home_row(it: &MissionItem, home: &Geodetic) -> bool {
    if !(it.seq == 0
        && it.command == mis::cmd::NAV_WAYPOINT
        && matches!(it.frame, mis::frame::GLOBAL | mis::frame::GLOBAL_INT)
        && it.current == 1)
    {
        return false;
    }
    let (lat, lon) = (it.x_f64(), it.y_f64());
    let at_home = (lat - home.lat_deg).abs() < 1e-3 && (lon - home.lon_deg).abs() < 1e-3;
    let unset = !lat.is_finite() || (lat == 0.0 && lon == 0.0);
    (at_home || unset) && (it.z as f64) <= home.alt_m + 1.0
}

/// Validates a mission for this daemon (home = the link's origin).
pub fn validate_for(items: &[MissionItem], home: Geodetic) -> Result<mis::Mission, MissionError> {
    let home_row = items.first().is_some_and(|i| is_wpl_home_row(i, &home));
    let mut checked: Vec<MissionItem> = items.to_vec();
    if home_row {
        // Validate it as what it is (a point at home on the ground) ...
        checked[0].frame = mis::frame::GLOBAL_RELATIVE_ALT;
        checked[0].x = MissionItem::encode_coord(mis::frame::GLOBAL, home.lat_deg);
        checked[0].y = MissionItem::encode_coord(mis::frame::GLOBAL, home.lon_deg);
        checked[0].z = 0.0;
    }
    let mut m = mis::validate(&checked, home)?;
    if home_row {
        // ... but do not fly it: a zero speed change is a no-op item.
        if let Some(first) = m.steps.first_mut() {
            first.action = Action::ChangeSpeed {
                kind: 0,
                speed_m_s: 0.0,
            };
        }
    }
    Ok(m)
}

fn finish_upload(link: &mut Link, ctx: &mut Ctx, s: &Sender, u: Upload) {
    match u.kind {
        MavMissionType::MAV_MISSION_TYPE_FENCE | MavMissionType::MAV_MISSION_TYPE_RALLY => {
            return finish_fence_or_rally(link, ctx, s, u);
        }
        _ => {}
    }
    let home = link.ltp.origin;
    let result = validate_for(&u.items, home).and_then(|m| feasible(ctx.vehicle, m));
    let code = match &result {
        Ok(_) => MavMissionResult::MAV_MISSION_ACCEPTED,
        Err(e) => result_of(e.result()),
    };
    remember(link, s, u.count.saturating_sub(1), u.kind, code);
    match result {
        Ok(m) => {
            let n = m.len();
            install(link, ctx, u.items, m);
            tracing::info!("mission: {n} items uploaded by {}:{}", s.sysid, s.compid);
            final_ack(link, ctx, s, u.kind, MavMissionResult::MAV_MISSION_ACCEPTED);
            link.statustext(
                ctx,
                MavSeverity::MAV_SEVERITY_INFO,
                &format!("Mission uploaded: {n} items"),
            );
        }
        Err(e) => refuse(link, ctx, s, u.kind, &e),
    }
}

fn remember(link: &mut Link, s: &Sender, last: u16, kind: MavMissionType, code: MavMissionResult) {
    // Peers come and go (ephemeral ports): keep the memory bounded.
    if link.mission.finished.len() >= MAX_FINISHED {
        link.mission.finished.clear();
    }
    link.mission.finished.insert(key(s), (last, kind, code));
}

/// A MISSION_ITEM(_INT) whose command or frame the dialect does not know
/// (the typed decode failed; [`super::codec`] read the raw frame): the
/// upload is refused at once with MAV_MISSION_UNSUPPORTED (or
/// UNSUPPORTED_FRAME) and a STATUSTEXT naming the item and the id, rather
/// than timing out on an item that can never be stored. The previous
/// mission stays.
pub fn handle_unknown_item(link: &mut Link, ctx: &mut Ctx, s: &Sender, it: &UnknownItem) {
    if !awaited(link, ctx, s, it.seq) {
        return;
    }
    let Some(u) = link.mission.uploads.remove(&key(s)) else {
        return;
    };
    let (code, what) = if it.unknown_command {
        (
            MavMissionResult::MAV_MISSION_UNSUPPORTED,
            format!("command {}", it.command),
        )
    } else {
        (
            MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME,
            format!("frame {}", it.frame),
        )
    };
    remember(link, s, it.seq, u.kind, code);
    let text = format!(
        "Mission refused: item {} has unknown {what}; previous mission kept",
        it.seq
    );
    tracing::info!("{text}");
    final_ack(link, ctx, s, u.kind, code);
    link.statustext(ctx, MavSeverity::MAV_SEVERITY_WARNING, &text);
}

/// The ACK that ends an upload, sent now and, to a sender whose frames go
/// missing ([`super::LossMeter`]), [`ACK_REPEATS`] more times
/// [`ACK_REPEAT_EVERY`] apart: a client (MAVSDK) whose last item was answered by a lost
/// ACK gets no request to answer and only times out, so the one message
/// nothing else recovers is sent redundantly. A new COUNT from the peer
/// stops the repeats. Never on a clean link, where a script waiting for
/// 'the next MISSION_ACK' of its next upload must not get a stale one.
fn final_ack(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    kind: MavMissionType,
    code: MavMissionResult,
) {
    let msg = ack(s, kind, code, link.mission.mission_id);
    ctx.reply(s, msg.clone());
    let every = ACK_REPEAT_EVERY;
    link.mission.repeats.retain(|r| key(&r.to) != key(s));
    if link.loss.lossy(s) && link.mission.repeats.len() < MAX_UPLOADS {
        link.mission.repeats.push(Repeat {
            to: *s,
            msg,
            every,
            next: ctx.now + every,
            left: ACK_REPEATS,
        });
    }
}

fn refuse(link: &mut Link, ctx: &mut Ctx, s: &Sender, kind: MavMissionType, e: &MissionError) {
    tracing::info!("mission refused: {e}");
    final_ack(link, ctx, s, kind, result_of(e.result()));
    link.statustext(
        ctx,
        MavSeverity::MAV_SEVERITY_WARNING,
        &format!("Mission refused: {e}"),
    );
}

/// Replaces the stored mission and the commander's executor.
pub fn install(link: &mut Link, ctx: &mut Ctx, items: Vec<MissionItem>, m: mis::Mission) {
    link.mission.items = items;
    link.mission.mission_id = link.mission.mission_id.wrapping_add(1);
    link.changed.mission = true;
    ctx.vehicle.load_mission(m);
    send_current(link, ctx);
}

fn clear(link: &mut Link, ctx: &mut Ctx, kind: MavMissionType) {
    let all = kind == MavMissionType::MAV_MISSION_TYPE_ALL;
    if all || kind == MavMissionType::MAV_MISSION_TYPE_FENCE {
        link.mission.fence.clear();
        ctx.vehicle.set_fence(Vec::new());
    }
    if all || kind == MavMissionType::MAV_MISSION_TYPE_RALLY {
        link.mission.rally.clear();
        ctx.vehicle.set_rally(Vec::new());
    }
    link.changed.mission = true;
    if !(all || kind == MavMissionType::MAV_MISSION_TYPE_MISSION) {
        return;
    }
    link.mission.items.clear();
    link.mission.mission_id = link.mission.mission_id.wrapping_add(1);
    ctx.vehicle.clear_mission();
    send_current(link, ctx);
}

/// A validated mission checked against the vehicle's geofence (module doc).
fn feasible(v: &crate::flight::Vehicle, m: mis::Mission) -> Result<mis::Mission, MissionError> {
    let p = v.params();
    let g = &v.commander.geofence;
    match fence::mission_violation(
        &m,
        &g.fence,
        v.commander.home(),
        p.get("MIS_TAKEOFF_ALT"),
        p.get("RTL_RETURN_ALT"),
    ) {
        Some((seq, why)) => Err(MissionError::Geofence {
            seq,
            reason: why.to_string(),
        }),
        None => Ok(m),
    }
}

/// Validates fence or rally items and installs them.
fn parse_and_install(
    link: &mut Link,
    ctx: &mut Ctx,
    kind: MavMissionType,
    items: Vec<MissionItem>,
) -> Result<usize, MissionError> {
    let home = link.ltp.origin;
    if kind == MavMissionType::MAV_MISSION_TYPE_FENCE {
        let zones = fence::parse_fence(&items, home)?;
        let n = zones.len();
        ctx.vehicle.set_fence(zones);
        link.mission.fence = items;
        Ok(n)
    } else {
        let pts = fence::parse_rally(&items, home)?;
        let n = pts.len();
        ctx.vehicle.set_rally(pts);
        link.mission.rally = items;
        Ok(n)
    }
}

fn finish_fence_or_rally(link: &mut Link, ctx: &mut Ctx, s: &Sender, u: Upload) {
    let kind = u.kind;
    match parse_and_install(link, ctx, kind, u.items) {
        Ok(n) => {
            remember(
                link,
                s,
                u.count.saturating_sub(1),
                kind,
                MavMissionResult::MAV_MISSION_ACCEPTED,
            );
            link.changed.mission = true;
            final_ack(link, ctx, s, kind, MavMissionResult::MAV_MISSION_ACCEPTED);
            let what = if kind == MavMissionType::MAV_MISSION_TYPE_FENCE {
                format!("Geofence uploaded: {n} zones")
            } else {
                format!("Rally points uploaded: {n}")
            };
            tracing::info!("{what}");
            link.statustext(ctx, MavSeverity::MAV_SEVERITY_INFO, &what);
            if kind == MavMissionType::MAV_MISSION_TYPE_FENCE {
                warn_if_mission_crosses(link, ctx);
            }
        }
        Err(e) => {
            remember(
                link,
                s,
                u.count.saturating_sub(1),
                kind,
                result_of(e.result()),
            );
            let what = if kind == MavMissionType::MAV_MISSION_TYPE_FENCE {
                "Geofence"
            } else {
                "Rally points"
            };
            tracing::info!("{what} refused: {e}");
            final_ack(link, ctx, s, kind, result_of(e.result()));
            link.statustext(
                ctx,
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("{what} refused: {e}; previous kept"),
            );
        }
    }
}

fn warn_if_mission_crosses(link: &mut Link, ctx: &mut Ctx) {
    if link.mission.items.is_empty() {
        return;
    }
    let Ok(m) = validate_for(&link.mission.items, link.ltp.origin) else {
        return;
    };
    if let Err(e) = feasible(ctx.vehicle, m) {
        link.statustext(
            ctx,
            MavSeverity::MAV_SEVERITY_WARNING,
            &format!("Stored mission violates the new geofence: {e}"),
        );
    }
}

/// Installs a stored or `--mission` list of mission, fence and rally items
/// (each item's type says which) as if uploaded: fence and rally first, so
/// that the mission is checked against the fence.
pub fn preload(link: &mut Link, ctx: &mut Ctx, items: Vec<MissionItem>) -> Result<usize, String> {
    let of = |k: u8| -> Vec<MissionItem> {
        items
            .iter()
            .filter(|i| i.mission_type == k)
            .copied()
            .collect()
    };
    for (k, kind) in [
        (fence::kind::FENCE, MavMissionType::MAV_MISSION_TYPE_FENCE),
        (fence::kind::RALLY, MavMissionType::MAV_MISSION_TYPE_RALLY),
    ] {
        let part = of(k);
        if !part.is_empty() {
            parse_and_install(link, ctx, kind, part).map_err(|e| e.to_string())?;
        }
    }
    let mission = of(fence::kind::MISSION);
    if mission.is_empty() {
        return Ok(0);
    }
    let m = validate_for(&mission, link.ltp.origin)
        .and_then(|m| feasible(ctx.vehicle, m))
        .map_err(|e| e.to_string())?;
    let n = m.len();
    install(link, ctx, mission, m);
    Ok(n)
}

/// A MISSION_ACK from the client: the end of a download (nothing to do), or
/// an upload cancelled by the client (MAVSDK's cancel, or its NACK of a
/// request it cannot answer): the upload is dropped, the old mission kept.
pub fn handle_mission_ack(link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &MISSION_ACK_DATA) {
    link.mission.serving.remove(&key(s));
    // An ACCEPTED ACK ends a download; one that a lossy link delivers late,
    // after the same client's next COUNT, must not cancel that upload.
    if m.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED {
        return;
    }
    if link.mission.uploads.remove(&key(s)).is_some() {
        link.statustext(
            ctx,
            MavSeverity::MAV_SEVERITY_WARNING,
            &format!(
                "Mission upload cancelled by the ground station ({:?}): previous mission kept",
                m.mavtype
            ),
        );
    }
}

pub fn handle_mission_clear_all(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &MISSION_CLEAR_ALL_DATA,
) {
    // Its ACK must not be confused with a repeat of an upload's.
    link.mission.repeats.retain(|r| key(&r.to) != key(s));
    clear(link, ctx, m.mission_type);
    ctx.reply(
        s,
        ack(
            s,
            m.mission_type,
            MavMissionResult::MAV_MISSION_ACCEPTED,
            link.mission.mission_id,
        ),
    );
}

pub fn handle_mission_set_current(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &MISSION_SET_CURRENT_DATA,
) {
    let ok = ctx.vehicle.set_mission_current(m.seq);
    if !ok {
        link.statustext(
            ctx,
            MavSeverity::MAV_SEVERITY_WARNING,
            &format!("Set current denied: no mission item {}", m.seq),
        );
    }
    // MAVSDK waits for a MISSION_CURRENT either way.
    let msg = mission_current(ctx.vehicle);
    if let MavMessage::MISSION_CURRENT(d) = &msg {
        link.mission.last_current = Some((d.seq, d.total, d.mission_state as u8));
    }
    ctx.reply(s, msg);
}

fn send_current(link: &mut Link, ctx: &mut Ctx) {
    let msg = mission_current(ctx.vehicle);
    if let MavMessage::MISSION_CURRENT(d) = &msg {
        link.mission.last_current = Some((d.seq, d.total, d.mission_state as u8));
    }
    ctx.send(Dest::All, msg);
}

/// Wall-clock work: upload re-requests and time-outs, executor events
/// (MISSION_ITEM_REACHED, STATUSTEXT), MISSION_CURRENT on change.
pub fn tick(link: &mut Link, ctx: &mut Ctx) {
    let now = ctx.now;
    let mut cancelled = Vec::new();
    for (k, u) in link.mission.uploads.iter_mut() {
        if now < u.deadline {
            continue;
        }
        if now.duration_since(u.progress_at) >= UPLOAD_TIMEOUT {
            cancelled.push(*k);
            continue;
        }
        u.backoff += 1;
        u.deadline = now + u.rtt.interval(u.backoff);
        let awaited = u.items.len() as u16;
        let resync = resync(u.backoff, awaited, u.count);
        if resync {
            ctx.send(Dest::Peer(u.sender.peer), request(u, awaited - 1));
        }
        if !resync || awaited + 1 < u.count {
            ctx.send(Dest::Peer(u.sender.peer), request(u, awaited));
        }
    }
    for k in cancelled {
        if let Some(u) = link.mission.uploads.remove(&k) {
            let id = link.mission.mission_id;
            ctx.send(
                Dest::Peer(u.sender.peer),
                ack(
                    &u.sender,
                    u.kind,
                    MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
                    id,
                ),
            );
            link.statustext(
                ctx,
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!(
                    "Mission upload timed out at item {} of {}: previous mission kept",
                    u.items.len(),
                    u.count
                ),
            );
        }
    }
    for r in link.mission.repeats.iter_mut() {
        if now >= r.next && r.left > 0 {
            ctx.send(Dest::Peer(r.to.peer), r.msg.clone());
            r.left -= 1;
            r.next = now + r.every;
        }
    }
    link.mission.repeats.retain(|r| r.left > 0);
    let every = link.mission.rtt.interval(1);
    let mut serving = std::mem::take(&mut link.mission.serving);
    for d in serving.values_mut() {
        if now < d.next {
            continue;
        }
        d.tries += 1;
        d.next = now + every;
        if let Some(c) = &d.count {
            ctx.send(Dest::Peer(d.sender.peer), c.clone());
            continue;
        }
        let (window, tries) = serve_window(&d.sender);
        if d.tries > tries {
            continue;
        }
        for seq in (0..window).map(|k| d.seq.wrapping_add(k)) {
            if let Some(it) = link.mission.stored(d.kind).get(seq as usize) {
                let msg = if d.float {
                    item_float(it, &d.sender)
                } else {
                    item_int(it, &d.sender)
                };
                ctx.send(Dest::Peer(d.sender.peer), msg);
            }
        }
    }
    serving.retain(|_, d| d.tries < SERVE_TRIES);
    link.mission.serving = serving;
    let events = source(ctx.vehicle)
        .map(|s| s.take_events())
        .unwrap_or_default();
    for e in events {
        match e {
            MissionEvent::ItemReached { seq } => ctx.send(
                Dest::All,
                MavMessage::MISSION_ITEM_REACHED(MISSION_ITEM_REACHED_DATA { seq }),
            ),
            MissionEvent::StatusText { severity, text } => {
                let sev = MavSeverity::from_u8(severity).unwrap_or(MavSeverity::MAV_SEVERITY_INFO);
                link.statustext(ctx, sev, &text);
            }
            MissionEvent::Complete => {
                link.statustext(ctx, MavSeverity::MAV_SEVERITY_INFO, "Mission complete");
            }
            MissionEvent::CurrentChanged { .. } | MissionEvent::DisarmRequested => {}
        }
    }
    link.mission.in_mission_mode = ctx.vehicle.status().mode == FlightMode::Mission;
    let msg = mission_current(ctx.vehicle);
    if let MavMessage::MISSION_CURRENT(d) = &msg {
        let now_c = (d.seq, d.total, d.mission_state as u8);
        if link.mission.last_current != Some(now_c) {
            link.mission.last_current = Some(now_c);
            ctx.send(Dest::All, msg);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_second_re_request_but_of_the_first_item_resyncs() {
        // Item 7 of 50: re-requests 2, 4, ... ask for item 6 first.
        let asks: Vec<bool> = (1..=6).map(|b| resync(b, 7, 50)).collect();
        assert_eq!(asks, [false, true, false, true, false, true]);
        assert!(!resync(2, 0, 50), "no item before the first");
        assert!(resync(2, 49, 50), "the last (item 48 alone)");
        assert!(resync(2, 48, 50));
        assert!(!resync(2, 50, 50), "nothing awaited past the end");
    }

    #[test]
    fn re_request_interval_follows_the_round_trip_within_bounds() {
        let ms = Duration::from_millis;
        let mut r = Rtt::default();
        assert_eq!(r.interval(0), RETRY_INITIAL);
        // Loopback: a fast client is asked again at the floor, not at once.
        for _ in 0..20 {
            r.sample(ms(1));
        }
        assert_eq!(r.interval(0), RETRY_MIN);
        // A slow radio: a few round trips.
        let mut r = Rtt::default();
        for _ in 0..50 {
            r.sample(ms(60));
        }
        let i = r.interval(0);
        assert_eq!(i, RETRY_MAX, "capped");
        let mut r = Rtt::default();
        for _ in 0..50 {
            r.sample(ms(30));
        }
        let i = r.interval(0);
        assert!(i >= ms(85) && i <= ms(100), "{i:?}");
        // Unanswered re-requests back off to the cap.
        assert_eq!(r.interval(1), (i * 2).min(RETRY_MAX));
        assert_eq!(r.interval(10), RETRY_MAX);
        assert!(RETRY_MAX * 3 < Duration::from_millis(500));
        // Jitter widens it.
        let mut j = Rtt::default();
        for k in 0..50 {
            j.sample(ms(if k % 2 == 0 { 10 } else { 70 }));
        }
        assert!(j.interval(0) > ms(100), "{:?}", j.interval(0));
    }
}
