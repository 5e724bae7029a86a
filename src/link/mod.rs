//! MAVLink v2 link: translates between UDP datagrams and the flight stack.
//!
//! The link only translates. [`Link`] holds the protocol state (identity,
//! stream rates, counters) and turns each datagram into calls on
//! [`crate::flight::Vehicle`] plus a list of [`Out`] messages; the
//! daemon owns the sockets and sends them. Files per protocol, as PX4's
//! mavlink module: [`receiver`] (one `handle_<message>` per message),
//! [`command`], [`params`], [`streams`], [`identity`] (heartbeat, modes,
//! version), [`mission`] (mission protocol server and execution events),
//! [`offboard`] (SET_POSITION_TARGET_* streams), [`logs`] (log download), DO_ORBIT in [`command`],
//! [`codec`] (framing, malformed-byte counting), [`peers`] (the UDP peer
//! table). [`LossMeter`] estimates each sender's incoming loss from the
//! gaps in its frames' sequence numbers (the mission server keeps downloads
//! moving for lossy senders); [`Changed`] tells the daemon what to persist;
//! [`forwarded`] says which received frames the daemon passes on to its
//! other links, as PX4 forwards between its MAVLink instances. Frame conversions (ENU/FLU ↔ NED/FRD, local tangent plane) are
//! [`crate::frames`].
//!
//! Clocks: stream schedules (HEARTBEAT is one, 1 Hz by default) and peer expiry run on the
//! wall clock (`Instant` passed in by the daemon); message contents and
//! `time_boot_ms` come from the simulation clock.

// The clients we serve still send messages common.xml marks superseded
// (SET_MODE from QGC, PING from MAVSDK, REQUEST_AUTOPILOT_CAPABILITIES,
// the *_INT frames): the link must speak them.
#![allow(deprecated)]

pub mod codec;
pub mod command;
pub mod identity;
pub mod logs;
pub mod manual;
pub mod mission;
pub mod offboard;
pub mod params;
pub mod peers;
pub mod receiver;
pub mod signing;
pub mod streams;

use std::net::SocketAddr;
use std::str::FromStr;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{MavCmd, MavMessage, MavSeverity, STATUSTEXT_DATA};

use crate::flight::{Severity, Vehicle, VehicleStatus};
pub use crate::frames::{Geo, Ltp};
pub use identity::{Autopilot, Identity};

/// Why a link could not be configured.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LinkError {
    #[error("link '{0}': expected udpin:HOST:PORT or udpout:HOST:PORT")]
    BadUrl(String),
    #[error("link '{url}': bad address: {why}")]
    BadAddress { url: String, why: String },
}

/// Direction of a UDP link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkMode {
    /// Bind `addr`; talk to whoever sends.
    UdpIn,
    /// Send first to `addr` (from `local`, or an ephemeral port); also talk
    /// to anyone else who sends to the local port.
    UdpOut,
}

/// A `--link` URL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkUrl {
    pub mode: LinkMode,
    pub addr: SocketAddr,
    /// Local port to bind for `udpout` (PX4's 18570 / 14580); `None` = ephemeral.
    pub local: Option<SocketAddr>,
}

impl FromStr for LinkUrl {
    type Err = LinkError;
    fn from_str(s: &str) -> Result<Self, LinkError> {
        let (mode, rest) = if let Some(r) = s.strip_prefix("udpin:") {
            (LinkMode::UdpIn, r)
        } else if let Some(r) = s.strip_prefix("udpout:") {
            (LinkMode::UdpOut, r)
        } else {
            return Err(LinkError::BadUrl(s.to_string()));
        };
        let rest = rest.trim_start_matches("//");
        let addr: SocketAddr =
            rest.parse()
                .map_err(|e: std::net::AddrParseError| LinkError::BadAddress {
                    url: s.to_string(),
                    why: e.to_string(),
                })?;
        Ok(Self {
            mode,
            addr,
            local: None,
        })
    }
}

impl std::fmt::Display for LinkUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let m = match self.mode {
            LinkMode::UdpIn => "udpin",
            LinkMode::UdpOut => "udpout",
        };
        write!(f, "{m}:{}", self.addr)
    }
}

/// PX4 SITL's ports (`ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink`):
/// QGC listens on 14550; instance N binds 18570 + N for the GCS link and
/// 14580 + N for the API/offboard link, which sends to 14540 + N.
const QGC_PORT: u16 = 14550;
const GCS_LOCAL_BASE: u16 = 18570;
const API_LOCAL_BASE: u16 = 14580;
const API_REMOTE_BASE: u16 = 14540;
/// PX4 sends the API link of every instance above 9 to one port, 14549,
/// since 14540 + 10 would be QGC's 14550 (clients tell them apart by sysid).
const API_REMOTE_ABOVE_9: u16 = 14549;

/// The largest `--instance` whose ports (18570 + N) fit in a UDP port.
pub const MAX_INSTANCE: u16 = u16::MAX - GCS_LOCAL_BASE;

/// An instance whose ports do not fit in a UDP port.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "instance {0} is out of range 0..={MAX_INSTANCE} (its GCS port 18570 + N must fit in 65535)"
)]
pub struct BadInstance(pub u64);

/// Checks an instance number before anything binds.
pub fn check_instance(n: u64) -> Result<u16, BadInstance> {
    u16::try_from(n)
        .ok()
        .filter(|n| *n <= MAX_INSTANCE)
        .ok_or(BadInstance(n))
}

/// PX4 SITL's default links for `--instance n`: GCS to 14550 from 18570 + n,
/// API/offboard to 14540 + n (14549 for n > 9, as PX4) from 14580 + n.
pub fn default_links(instance: u16) -> Result<Vec<LinkUrl>, BadInstance> {
    let n = check_instance(instance.into())?;
    let lo = |p: u16| SocketAddr::from(([127, 0, 0, 1], p));
    let any = |p: u16| SocketAddr::from(([0, 0, 0, 0], p));
    let api_remote = if n > 9 {
        API_REMOTE_ABOVE_9
    } else {
        API_REMOTE_BASE + n
    };
    Ok(vec![
        LinkUrl {
            mode: LinkMode::UdpOut,
            addr: lo(QGC_PORT),
            local: Some(any(GCS_LOCAL_BASE + n)),
        },
        LinkUrl {
            mode: LinkMode::UdpOut,
            addr: lo(api_remote),
            local: Some(any(API_LOCAL_BASE + n)),
        },
    ])
}

/// A peer on one of the daemon's sockets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PeerId {
    /// Index of the socket (link) the peer talks to.
    pub link: usize,
    pub addr: SocketAddr,
}

/// Where an outgoing message goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dest {
    /// Every known peer on every link.
    All,
    /// One peer, on the socket it talked to.
    Peer(PeerId),
}

/// An outgoing message.
#[derive(Debug, Clone)]
pub struct Out {
    pub to: Dest,
    pub msg: OutMsg,
}

/// What goes out: a dialect message, or the one thing the typed API cannot
/// express, an ACK for a command id outside the dialect.
#[derive(Debug, Clone)]
// Nearly every message is a `Mav`; boxing it would cost an allocation each.
#[allow(clippy::large_enum_variant)]
pub enum OutMsg {
    Mav(MavMessage),
    UnknownCommandAck { command: u16, target: (u8, u8) },
}

impl Out {
    /// MAVLink 2 bytes of this message with our identity and `seq`.
    pub fn encode(&self, ident: &Identity, seq: u8) -> Vec<u8> {
        let h = mavlink::MavHeader {
            system_id: ident.sysid as u32,
            component_id: ident.compid,
            sequence: seq,
        };
        match &self.msg {
            OutMsg::Mav(m) => codec::encode(h, m),
            OutMsg::UnknownCommandAck { command, target } => codec::encode_ack_raw(
                h,
                *command,
                mavlink::dialects::common::MavResult::MAV_RESULT_UNSUPPORTED,
                *target,
            ),
        }
    }

    /// The dialect message, if it is one.
    pub fn mav(&self) -> Option<&MavMessage> {
        match &self.msg {
            OutMsg::Mav(m) => Some(m),
            OutMsg::UnknownCommandAck { .. } => None,
        }
    }
}

/// Who sent the message being handled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sender {
    pub peer: PeerId,
    pub sysid: u8,
    pub compid: u8,
}

/// Counters shown in SYS_STATUS and the log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub datagrams: u64,
    pub frames: u64,
    /// Bytes that were not part of a CRC-valid frame of the dialect.
    pub dropped_bytes: u64,
    /// CRC-valid frames whose payload did not decode (bad enum values).
    pub bad_frames: u64,
    pub sent: u64,
    pub send_errors: u64,
    /// Datagrams longer than the daemon accepts (dropped unread).
    pub oversized: u64,
}

/// What changed that the daemon keeps across restarts (taken by
/// [`Link::take_changed`] after each datagram).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Changed {
    /// Parameters set over MAVLink: (table index, new value).
    pub params: Vec<(usize, f64)>,
    /// The stored mission was replaced or cleared.
    pub mission: bool,
    /// The signing key was set or removed (SETUP_SIGNING).
    pub signing: bool,
}

/// Incoming loss per sender, estimated from gaps in the MAVLink sequence
/// numbers (every client numbers its frames 0..255 in order): each missing
/// frame is a sample 1, each received one a sample 0, smoothed with gain
/// [`LOSS_GAIN`]. A jump back (reordered or duplicated frame) is ignored.
/// A sender counts as lossy from above [`LOSSY_ABOVE`] until below
/// [`LOSSY_BELOW`]: at 25 % loss the estimate alone dips under 2 % after
/// 18 frames in a row got through (0.75¹⁸, a few times per 50-item
/// download), and each dip stopped the vehicle's help with a download.
#[derive(Debug, Default)]
pub struct LossMeter {
    senders: std::collections::HashMap<(PeerId, u8, u8), (u8, f64, bool)>,
}

/// Gain of the loss estimate per frame.
pub const LOSS_GAIN: f64 = 0.05;
/// Estimated loss above which a sender's link counts as lossy.
pub const LOSSY_ABOVE: f64 = 0.02;
/// ... and below which it no longer does (45 frames in a row after a loss).
pub const LOSSY_BELOW: f64 = 0.005;
/// Senders tracked (cleared when full: a flood of spoofed ports).
const MAX_METERED: usize = 64;

impl LossMeter {
    pub fn frame(&mut self, s: &Sender, seq: u8) {
        if self.senders.len() >= MAX_METERED
            && !self.senders.contains_key(&(s.peer, s.sysid, s.compid))
        {
            self.senders.clear();
        }
        let e = self.senders.entry((s.peer, s.sysid, s.compid)).or_insert((
            seq.wrapping_sub(1),
            0.0,
            false,
        ));
        let gap = seq.wrapping_sub(e.0).wrapping_sub(1);
        if gap >= 128 {
            return;
        }
        for _ in 0..gap.min(20) {
            e.1 += LOSS_GAIN * (1.0 - e.1);
        }
        e.1 *= 1.0 - LOSS_GAIN;
        e.0 = seq;
        if e.1 > LOSSY_ABOVE {
            e.2 = true;
        } else if e.1 < LOSSY_BELOW {
            e.2 = false;
        }
    }

    /// Estimated fraction of `s`'s frames lost on the way in.
    pub fn loss(&self, s: &Sender) -> f64 {
        self.senders
            .get(&(s.peer, s.sysid, s.compid))
            .map_or(0.0, |e| e.1)
    }

    pub fn lossy(&self, s: &Sender) -> bool {
        self.senders
            .get(&(s.peer, s.sysid, s.compid))
            .is_some_and(|e| e.2)
    }
}

/// PX4's forwarding rule (`Mavlink::forward_message`): a frame received on
/// one link goes out unchanged on the others unless it is addressed to this
/// vehicle's autopilot alone (target system and component both ours), is a
/// HEARTBEAT (PX4 does not forward those by default), or is our own echo.
/// A message without target fields, or with target 0, is for everyone.
pub fn forwarded(ident: &Identity, sysid: u8, compid: u8, m: &MavMessage) -> bool {
    use mavlink::Message;
    if sysid == ident.sysid && compid == ident.compid {
        return false;
    }
    if matches!(m, MavMessage::HEARTBEAT(_)) {
        return false;
    }
    let ts = m.target_system_id().unwrap_or(0);
    let tc = m.target_component_id().unwrap_or(0);
    !(ts == ident.sysid && tc == ident.compid)
}

/// MAV_CMD_INJECT_FAILURE for the MAVLink signal: the one command a
/// silenced link still hears.
fn restores_signal(msg: &MavMessage) -> bool {
    let unit = crate::sim::failure::unit::MAVLINK_SIGNAL as f32;
    match msg {
        MavMessage::COMMAND_LONG(c) => {
            c.command == MavCmd::MAV_CMD_INJECT_FAILURE && c.param1 == unit
        }
        MavMessage::COMMAND_INT(c) => {
            c.command == MavCmd::MAV_CMD_INJECT_FAILURE && c.param1 == unit
        }
        _ => false,
    }
}

/// Per-call context of a handler.
pub struct Ctx<'a> {
    pub vehicle: &'a mut Vehicle,
    pub out: &'a mut Vec<Out>,
    /// Wall clock.
    pub now: Instant,
}

impl Ctx<'_> {
    pub fn send(&mut self, to: Dest, msg: MavMessage) {
        self.out.push(Out {
            to,
            msg: OutMsg::Mav(msg),
        });
    }

    pub fn reply(&mut self, s: &Sender, msg: MavMessage) {
        self.send(Dest::Peer(s.peer), msg);
    }
}

/// The clock telemetry stream rates are counted on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StreamClock {
    /// Simulation time (PX4 SITL in lockstep): the same samples per
    /// simulated second at any speed; `speed` (sim/wall) converts the next
    /// send time into a wall-clock wake-up.
    Sim { speed: f64 },
    /// Wall time: the same samples per wall second at any speed (`--speed
    /// max`, where no fixed ratio exists, and `--stream-clock wall`).
    Wall,
}

/// Protocol state of the daemon's MAVLink side.
pub struct Link {
    pub ident: Identity,
    pub ltp: Ltp,
    pub streams: streams::Streams,
    /// Streams that stay on the wall clock (HEARTBEAT), times since `started`.
    pub beat: streams::Streams,
    /// Clock of `streams` (wall until the daemon says otherwise).
    pub stream_clock: StreamClock,
    pub mission: mission::MissionServer,
    pub offboard: offboard::OffboardLink,
    /// The log protocol (flight records' ULogs).
    pub logs: logs::LogServer,
    /// The orbit being flown (ORBIT_EXECUTION_STATUS), set by DO_ORBIT.
    pub orbit: Option<command::OrbitStatus>,
    /// Last COMMAND_LONG per sender (re-sends are ACKed, not re-run).
    pub commands: command::RecentCommands,
    pub stats: LinkStats,
    /// Changes to persist since the last [`Link::take_changed`].
    pub changed: Changed,
    /// Frames to pass on to the other links (source link, wire bytes),
    /// taken by [`Link::take_forward`].
    pub forward: Vec<(usize, Vec<u8>)>,
    /// Incoming loss per sender.
    pub loss: LossMeter,
    /// MAVLink 2 signing: key, clock, refused-frame counters.
    pub signing: signing::Signing,
    signing_reported: (Option<Instant>, u64),
    last_gcs_heartbeat: Option<Instant>,
    /// Links whose MAVLink signal an injected failure turned off.
    silenced: Vec<usize>,
    last_mode: Option<(u32, bool)>,
    statustext_id: u16,
    started: Instant,
}

/// At most one report of refused (unsigned, badly signed, replayed)
/// frames per window.
pub const SIGNING_REPORT_WINDOW: Duration = Duration::from_secs(10);

/// Longest STATUSTEXT chunk, bytes.
const STATUSTEXT_LEN: usize = 50;

impl Link {
    pub fn new(ident: Identity, home: Geo, now: Instant) -> Self {
        Self {
            ident,
            ltp: Ltp::new(home),
            streams: streams::Streams::default(),
            beat: streams::Streams::with_rates(streams::WALL_RATES, Duration::ZERO),
            stream_clock: StreamClock::Wall,
            mission: mission::MissionServer::default(),
            offboard: offboard::OffboardLink::default(),
            logs: logs::LogServer::default(),
            orbit: None,
            commands: command::RecentCommands::default(),
            stats: LinkStats::default(),
            changed: Changed::default(),
            forward: Vec::new(),
            loss: LossMeter::default(),
            // The daemon sets the wall clock (timestamps since 2015).
            signing: signing::Signing::new(now, 0),
            signing_reported: (None, 0),
            last_gcs_heartbeat: None,
            silenced: Vec::new(),
            last_mode: None,
            statustext_id: 0,
            started: now,
        }
    }

    /// Decodes one datagram from `peer` and handles every frame in it.
    /// Returns true when the datagram held nothing but valid frames.
    pub fn handle_datagram(&mut self, ctx: &mut Ctx, peer: PeerId, bytes: &[u8]) -> bool {
        self.stats.datagrams += 1;
        let cfg = ctx.vehicle.params().get("MAV_SIGN_CFG") as u8;
        let now = ctx.now;
        let sg = &mut self.signing;
        let d = codec::decode_with(bytes, |raw| sg.check(raw, cfg, now).accepted());
        let clean = d.dropped_bytes == 0 && d.bad_frames == 0;
        self.stats.dropped_bytes += d.dropped_bytes as u64;
        self.stats.bad_frames += d.bad_frames as u64;
        let me = self.ident.sysid;
        let ours = |target: u8| target == 0 || target == me;
        let from = |sysid, compid| Sender {
            peer,
            sysid,
            compid,
        };
        // Frames that passed the signing check, the ones of commands and
        // mission items this dialect does not know included.
        self.stats.frames += (d.unknown_commands.len() + d.unknown_items.len()) as u64;
        for unk in d.unknown_commands {
            if ours(unk.target_system) && !self.silenced(peer.link) {
                command::ack_unknown(ctx, &from(unk.sysid, unk.compid), unk.command);
            }
        }
        for unk in d.unknown_items {
            if ours(unk.target_system) && !self.silenced(peer.link) {
                mission::handle_unknown_item(self, ctx, &from(unk.sysid, unk.compid), &unk);
            }
        }
        let deaf = self.silenced(peer.link);
        for ((hdr, msg), raw) in d.frames.into_iter().zip(d.raw) {
            self.stats.frames += 1;
            if deaf && !restores_signal(&msg) {
                continue;
            }
            let Ok(sysid) = u8::try_from(hdr.system_id) else {
                continue;
            };
            if forwarded(&self.ident, sysid, hdr.component_id, &msg) {
                self.forward.push((peer.link, raw));
            }
            let s = Sender {
                peer,
                sysid,
                compid: hdr.component_id,
            };
            self.loss.frame(&s, hdr.sequence);
            receiver::dispatch(self, ctx, &s, &msg);
        }
        clean
    }

    /// Frames received since the last call that go out on the other links.
    pub fn take_forward(&mut self) -> Vec<(usize, Vec<u8>)> {
        std::mem::take(&mut self.forward)
    }

    /// The changes to persist since the last call.
    pub fn take_changed(&mut self) -> Changed {
        std::mem::take(&mut self.changed)
    }

    /// Turns link `k`'s MAVLink signal off (an injected failure) or back on.
    /// Silenced, the link hears nothing but MAV_CMD_INJECT_FAILURE for the
    /// MAVLink signal (the simulation's way back) and sends nothing but
    /// that command's COMMAND_ACK ([`Link::may_send`]), so its GCS's
    /// heartbeats stop counting and the link-loss failsafe fires.
    pub fn silence(&mut self, k: usize, off: bool) {
        self.silenced.retain(|&l| l != k);
        if off {
            self.silenced.push(k);
        }
    }

    /// True while link `k`'s MAVLink signal is off.
    pub fn silenced(&self, k: usize) -> bool {
        self.silenced.contains(&k)
    }

    /// Whether `msg` may go out on link `k` (see [`Link::silence`]).
    pub fn may_send(&self, k: usize, msg: Option<&MavMessage>) -> bool {
        !self.silenced(k)
            || matches!(msg, Some(MavMessage::COMMAND_ACK(a))
                if a.command == MavCmd::MAV_CMD_INJECT_FAILURE)
    }

    /// Records a GCS heartbeat (for the link-loss failsafe).
    pub fn gcs_heard(&mut self, now: Instant) {
        self.last_gcs_heartbeat = Some(now);
    }

    /// False once a GCS that was heard has been silent for `COM_DL_LOSS_T`.
    pub fn gcs_link_ok(&self, now: Instant, loss_s: f64) -> bool {
        match self.last_gcs_heartbeat {
            None => true,
            Some(t) => now.duration_since(t) < Duration::from_secs_f64(loss_s),
        }
    }

    /// Periodic work on the wall clock: heartbeat, streams, commander events
    /// as STATUSTEXT, CURRENT_MODE on change. Returns the next instant at
    /// which something is due.
    pub fn tick(&mut self, ctx: &mut Ctx) -> Instant {
        for e in ctx.vehicle.commander.take_events() {
            let sev = match e.severity {
                Severity::Info => MavSeverity::MAV_SEVERITY_INFO,
                Severity::Notice => MavSeverity::MAV_SEVERITY_NOTICE,
                Severity::Warning => MavSeverity::MAV_SEVERITY_WARNING,
                Severity::Critical => MavSeverity::MAV_SEVERITY_CRITICAL,
            };
            tracing::info!("statustext: {}", e.text);
            self.statustext(ctx, sev, &e.text);
        }
        let st = ctx.vehicle.status();
        let mode = (identity::px4_custom_mode(st.mode), st.armed);
        if self.last_mode != Some(mode) {
            if self.last_mode.is_some() {
                // A mode or arming change: tell clients now, not at the next 1 Hz beat.
                ctx.send(Dest::All, identity::heartbeat(self, ctx.vehicle.status()));
                ctx.send(Dest::All, identity::current_mode(ctx.vehicle.status()));
            }
            self.last_mode = Some(mode);
        }
        self.report_refused(ctx);
        mission::tick(self, ctx);
        offboard::tick(self, ctx);
        logs::tick(self, ctx);
        if ctx.vehicle.status().mode != crate::flight::FlightMode::Orbit {
            self.orbit = None;
        }
        let now = ctx.now;
        // The heartbeat first, so a client's first datagram from us names the vehicle.
        let wall = now.saturating_duration_since(self.started);
        for id in self.beat.due(wall) {
            if let Some(m) = streams::build(self, ctx.vehicle.status(), id) {
                ctx.send(Dest::All, m);
            }
        }
        let t = self.stream_time(ctx.vehicle.status(), now);
        for id in self.streams.due(t) {
            if let Some(m) = streams::build(self, ctx.vehicle.status(), id) {
                ctx.send(Dest::All, m);
            }
        }
        let mut next = self.next_stream_wall(t, now);
        if let Some(b) = self.beat.next_due() {
            next = next.min(self.started + b);
        }
        if let Some(t) = self.mission.next_due() {
            next = next.min(t);
        }
        if let Some(t) = self.offboard.next_due() {
            next = next.min(t);
        }
        if let Some(t) = self.logs.next_due() {
            next = next.min(t);
        }
        next
    }

    /// Now on the stream clock: sim time, or wall time since the link started.
    pub fn stream_time(&self, v: &VehicleStatus, now: Instant) -> Duration {
        match self.stream_clock {
            StreamClock::Sim { .. } => Duration::from_micros(v.time_us),
            StreamClock::Wall => now.saturating_duration_since(self.started),
        }
    }

    /// Wall instant of the next stream send, given the stream clock reads `t`
    /// at `now` (a guess at the sim clock's pace; the daemon also stops its
    /// physics at that sim time and ticks the link there).
    fn next_stream_wall(&self, t: Duration, now: Instant) -> Instant {
        let Some(next) = self.streams.next_due() else {
            return now + Duration::from_secs(1);
        };
        match self.stream_clock {
            StreamClock::Sim { speed } => {
                now + Duration::from_secs_f64(next.saturating_sub(t).as_secs_f64() / speed)
            }
            StreamClock::Wall => self.started + next,
        }
    }

    /// Sim-clock streams: physics steps of `dt` s until the next stream is
    /// due (at least 1), so the daemon can sample it at its own sim time.
    /// `None` on the wall clock or with every stream off.
    pub fn steps_to_stream(&self, v: &VehicleStatus, dt: f64) -> Option<u64> {
        let StreamClock::Sim { .. } = self.stream_clock else {
            return None;
        };
        let next = self.streams.next_due()?;
        let left = next.saturating_sub(Duration::from_micros(v.time_us));
        Some(((left.as_secs_f64() / dt).ceil() as u64).max(1))
    }

    /// At most once per [`SIGNING_REPORT_WINDOW`], when frames were refused
    /// since the last report: a STATUSTEXT with the counts.
    fn report_refused(&mut self, ctx: &mut Ctx) {
        let s = self.signing.stats;
        let quiet = self
            .signing_reported
            .0
            .is_none_or(|t| ctx.now.duration_since(t) >= SIGNING_REPORT_WINDOW);
        if !quiet || s.refused() <= self.signing_reported.1 {
            return;
        }
        self.signing_reported = (Some(ctx.now), s.refused());
        let text = format!(
            "Signing: ignored {} unsigned, {} badly signed, {} replayed",
            s.unsigned_refused, s.bad_signature, s.replayed
        );
        tracing::warn!("{text}");
        self.statustext(ctx, MavSeverity::MAV_SEVERITY_WARNING, &text);
    }

    /// Sends a STATUSTEXT to everyone, chunked when longer than 50 bytes.
    pub fn statustext(&mut self, ctx: &mut Ctx, severity: MavSeverity, text: &str) {
        self.statustext_to(ctx, Dest::All, severity, text);
    }

    /// Sends a STATUSTEXT to `to`, chunked when longer than 50 bytes.
    pub fn statustext_to(&mut self, ctx: &mut Ctx, to: Dest, severity: MavSeverity, text: &str) {
        let bytes = text.as_bytes();
        if bytes.len() <= STATUSTEXT_LEN {
            ctx.send(
                to,
                MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                    severity,
                    text: text.into(),
                    id: 0,
                    chunk_seq: 0,
                }),
            );
            return;
        }
        self.statustext_id = self.statustext_id.wrapping_add(1).max(1);
        for (k, chunk) in bytes.chunks(STATUSTEXT_LEN).enumerate() {
            let mut buf = [0u8; STATUSTEXT_LEN];
            buf[..chunk.len()].copy_from_slice(chunk);
            ctx.send(
                to,
                MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                    severity,
                    text: buf.into(),
                    id: self.statustext_id,
                    chunk_seq: k as u8,
                }),
            );
        }
    }

    /// Wall time since the link started, ms (our TIMESYNC clock).
    pub fn uptime_ms(&self, now: Instant) -> u64 {
        now.duration_since(self.started).as_millis() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lossy_sender_stays_lossy_through_a_run_of_good_frames() {
        let s = Sender {
            peer: PeerId {
                link: 0,
                addr: "127.0.0.1:1".parse().unwrap(),
            },
            sysid: 245,
            compid: 190,
        };
        let mut m = LossMeter::default();
        let mut seq = 0u8;
        let mut feed = |m: &mut LossMeter, n: usize, skip: u8| {
            for _ in 0..n {
                seq = seq.wrapping_add(1 + skip);
                m.frame(&s, seq);
            }
        };
        feed(&mut m, 100, 0);
        assert!(!m.lossy(&s), "a clean link");
        // One frame in five lost.
        for _ in 0..20 {
            feed(&mut m, 3, 0);
            feed(&mut m, 1, 1);
        }
        assert!(m.lossy(&s));
        // 50 good frames: the estimate is under 2 %, the link still lossy.
        feed(&mut m, 50, 0);
        assert!(m.loss(&s) < LOSSY_ABOVE, "{}", m.loss(&s));
        assert!(m.lossy(&s));
        // Clean for long: no longer.
        feed(&mut m, 100, 0);
        assert!(!m.lossy(&s));
    }

    #[test]
    fn urls_parse() {
        let u: LinkUrl = "udpin:127.0.0.1:0".parse().unwrap();
        assert_eq!(u.mode, LinkMode::UdpIn);
        let u: LinkUrl = "udpout://10.0.0.2:14550".parse().unwrap();
        assert_eq!(u.mode, LinkMode::UdpOut);
        assert_eq!(u.addr.port(), 14550);
        assert!("tcp:1.2.3.4:5".parse::<LinkUrl>().is_err());
        assert!("udpin:nohost".parse::<LinkUrl>().is_err());
    }

    #[test]
    fn forwards_as_px4_does() {
        use mavlink::dialects::common::{HEARTBEAT_DATA, PARAM_REQUEST_LIST_DATA, STATUSTEXT_DATA};
        let me = Identity::new(1, Autopilot::Px4);
        let text = MavMessage::STATUSTEXT(STATUSTEXT_DATA::default());
        assert!(forwarded(&me, 245, 190, &text), "untargeted: for everyone");
        assert!(!forwarded(&me, 1, 1, &text), "our own echo");
        assert!(!forwarded(
            &me,
            245,
            190,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
        ));
        let req = |ts, tc| {
            MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
                target_system: ts,
                target_component: tc,
            })
        };
        assert!(
            !forwarded(&me, 255, 190, &req(1, 1)),
            "for our autopilot alone"
        );
        assert!(
            forwarded(&me, 255, 190, &req(1, 0)),
            "every component of ours"
        );
        assert!(forwarded(&me, 255, 190, &req(0, 0)), "broadcast");
        assert!(forwarded(&me, 255, 190, &req(2, 1)), "another vehicle");
        assert!(forwarded(&me, 255, 190, &req(1, 100)), "our camera");
    }

    #[test]
    fn default_ports_follow_px4_sitl() {
        let ports = |n: u16| {
            let d = default_links(n).unwrap();
            [
                d[0].addr.port(),
                d[0].local.unwrap().port(),
                d[1].addr.port(),
                d[1].local.unwrap().port(),
            ]
        };
        assert_eq!(ports(0), [14550, 18570, 14540, 14580]);
        assert_eq!(ports(2), [14550, 18572, 14542, 14582]);
        assert_eq!(ports(9), [14550, 18579, 14549, 14589]);
        // Above 9 every API link goes to 14549, never to QGC's 14550.
        assert_eq!(ports(10), [14550, 18580, 14549, 14590]);
        assert_eq!(ports(MAX_INSTANCE), [14550, 65535, 14549, 61545]);
        assert_eq!(
            default_links(MAX_INSTANCE + 1),
            Err(BadInstance(u64::from(MAX_INSTANCE) + 1))
        );
        assert_eq!(check_instance(70_000), Err(BadInstance(70_000)));
        assert_eq!(check_instance(7), Ok(7));
    }
}
