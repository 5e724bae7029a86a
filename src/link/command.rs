//! COMMAND_LONG / COMMAND_INT: every command is answered at once with a
//! COMMAND_ACK (same command id, addressed to the requester), then any
//! message it asked for. NaN parameters mean "unset". Refusals are DENIED
//! with a STATUSTEXT giving the reason; unimplemented commands UNSUPPORTED.
//!
//! Implemented: 400 arm/disarm (21196 = force), 22 takeoff (p7 AMSL with the
//! PX4 personality, relative with `--autopilot generic`; NaN →
//! `MIS_TAKEOFF_ALT`), 21 land, 20 RTL, 176 set mode (PX4 main/sub), 192
//! reposition (frames 0/5 AMSL, 3/6 relative to home), 178 change speed,
//! 300 mission start, 34 orbit, 511 message interval, 512 request message,
//! 520 autopilot capabilities, 420 inject failure (`SYS_FAILURE_EN`;
//! `crate::sim::failure`).
//!
//! Re-sent commands: a client whose ACK was lost sends the same
//! COMMAND_LONG again with a higher `confirmation` (MAVSDK counts its
//! retries there). Within [`RESEND_WINDOW`] of the first, with the same
//! command and bit-identical parameters from the same peer, it gets the
//! first ACK again and is not executed a second time (an arm or a mode
//! switch must not toggle twice). A command that answered with messages (a
//! request for a message) is cheap and harmless to repeat: it runs again.
//! `confirmation` 0 always executes.
//!
//! DO_ORBIT (34): p1 radius (m; > 0 clockwise seen from above, < 0
//! counter-clockwise; NaN = the current orbit's, else [`ORBIT_RADIUS_DEFAULT`]),
//! p2 tangential speed (m/s; NaN = [`ORBIT_SPEED_DEFAULT`]), p3 yaw
//! behaviour (ORBIT_YAW_BEHAVIOUR: 0 or NaN face the centre, 3 tangent,
//! anything else keeps the initial heading), p4 total angle (rad; 0 or NaN
//! = until another mode is chosen), x/y centre (unset = where the vehicle
//! is), z centre altitude **AMSL** whatever the frame says, as PX4 reads
//! it (MAVSDK sends frame 3 with an AMSL z; NaN = current altitude). The
//! vehicle flies to the nearest point of the circle, then around it, in
//! the Orbit mode (PX4 POSCTL.ORBIT); ORBIT_EXECUTION_STATUS streams
//! while it orbits.

use mavlink::dialects::common::{
    MavCmd, MavFrame, MavMessage, MavModeFlag, MavResult, MavSeverity, AUTOPILOT_VERSION_DATA,
    AVAILABLE_MODES_DATA, COMMAND_ACK_DATA, COMMAND_INT_DATA, COMMAND_LONG_DATA,
};
use mavlink::MessageData;
use nalgebra::Vector3;
use std::collections::HashMap;
use std::time::{Duration, Instant};

use super::{identity, streams, Autopilot, Ctx, Dest, Link, Out, OutMsg, PeerId, Sender};
use crate::flight::source::{OrbitSource, Source, SourceKind};
use crate::flight::{Command, Denied, DenyKind, FlightMode};
use crate::frames::{yaw_ned_to_enu, Geo};
use crate::msg::Reference;
use crate::trajectory::{OrbitSpec, OrbitYaw};

/// Magic number of param2 that forces arming/disarming (MAVLink spec).
pub const FORCE_MAGIC: f32 = 21196.0;

/// Orbit radius when p1 is NaN and no orbit is flying, m (the paper's circle).
pub const ORBIT_RADIUS_DEFAULT: f64 = 4.0;
/// Orbit speed when p2 is NaN, m/s.
pub const ORBIT_SPEED_DEFAULT: f64 = 1.0;
/// Slowest orbit accepted, m/s.
pub const ORBIT_SPEED_MIN: f64 = 0.05;
/// Highest orbit centre accepted, m above home.
pub const ORBIT_HEIGHT_MAX: f64 = 1000.0;
/// Accepted orbit radii, m.
pub const ORBIT_RADIUS_RANGE: (f64, f64) = (0.5, 1000.0);

/// How long a re-sent COMMAND_LONG is recognised as a repeat of the first.
pub const RESEND_WINDOW: Duration = Duration::from_secs(5);
/// Senders whose last command is remembered (cleared when full).
const MAX_RECENT: usize = 64;

/// The last executed COMMAND_LONG of one sender.
#[derive(Debug, Clone, Copy)]
struct Executed {
    command: MavCmd,
    params: [u32; 7],
    confirmation: u8,
    result: MavResult,
    at: Instant,
}

/// Last executed COMMAND_LONG per sender, to answer re-sends idempotently.
#[derive(Debug, Default)]
pub struct RecentCommands {
    last: HashMap<(PeerId, u8, u8), Executed>,
}

fn param_bits(m: &COMMAND_LONG_DATA) -> [u32; 7] {
    [
        m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7,
    ]
    .map(f32::to_bits)
}

impl RecentCommands {
    /// The first answer, when `m` re-sends the sender's last command.
    fn repeat(&mut self, s: &Sender, m: &COMMAND_LONG_DATA, now: Instant) -> Option<MavResult> {
        let e = self.last.get_mut(&(s.peer, s.sysid, s.compid))?;
        let same = e.command == m.command
            && e.params == param_bits(m)
            && m.confirmation > e.confirmation
            && now.duration_since(e.at) <= RESEND_WINDOW;
        if !same {
            return None;
        }
        e.confirmation = m.confirmation;
        Some(e.result)
    }

    fn remember(&mut self, s: &Sender, m: &COMMAND_LONG_DATA, result: MavResult, now: Instant) {
        if self.last.len() >= MAX_RECENT {
            self.last.clear();
        }
        self.last.insert(
            (s.peer, s.sysid, s.compid),
            Executed {
                command: m.command,
                params: param_bits(m),
                confirmation: m.confirmation,
                result,
                at: now,
            },
        );
    }
}

/// The orbit being flown, as ORBIT_EXECUTION_STATUS reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitStatus {
    /// Signed radius (MAVLink convention), m.
    pub radius: f32,
    pub lat_e7: i32,
    pub lon_e7: i32,
    /// Centre altitude AMSL, m.
    pub alt_amsl: f32,
}

/// Parameters of a command, unified over COMMAND_LONG and COMMAND_INT.
#[derive(Debug, Clone, Copy)]
struct Args {
    p1: f32,
    p2: f32,
    p3: f32,
    p4: f32,
    /// Latitude / longitude in degrees (`None` = unset).
    lat: Option<f64>,
    lon: Option<f64>,
    /// param7 / z.
    z: f32,
    /// Frame of lat/lon/z (COMMAND_LONG: AMSL, as PX4 assumes).
    frame: MavFrame,
}

fn set(v: f32) -> Option<f32> {
    v.is_finite().then_some(v)
}

/// What a command produced.
enum Reply {
    Done(MavResult),
    Denied(String),
    /// Accepted, then these messages.
    With(Vec<MavMessage>),
}

pub fn handle_command_long(link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &COMMAND_LONG_DATA) {
    let deg = |v: f32| set(v).map(|x| x as f64);
    let a = Args {
        p1: m.param1,
        p2: m.param2,
        p3: m.param3,
        p4: m.param4,
        lat: deg(m.param5),
        lon: deg(m.param6),
        z: m.param7,
        frame: MavFrame::MAV_FRAME_GLOBAL,
    };
    if m.confirmation > 0 {
        if let Some(result) = link.commands.repeat(s, m, ctx.now) {
            tracing::debug!("{:?} re-sent ({}): ACKed again", m.command, m.confirmation);
            ctx.reply(s, ack_msg(s, m.command, result));
            return;
        }
    }
    let r = run(link, ctx, s, m.command, &a);
    let result = match &r {
        Reply::Done(res) => Some(*res),
        Reply::Denied(_) => Some(MavResult::MAV_RESULT_DENIED),
        Reply::With(_) => None,
    };
    if let Some(res) = result {
        link.commands.remember(s, m, res, ctx.now);
    }
    finish(link, ctx, s, m.command, r);
}

pub fn handle_command_int(link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &COMMAND_INT_DATA) {
    // INT32_MAX marks an unset coordinate; (0, 0) is treated the same, as
    // PX4 does, since nobody flies to Null Island on purpose.
    let unset = m.x == i32::MAX || m.y == i32::MAX || (m.x == 0 && m.y == 0);
    let a = Args {
        p1: m.param1,
        p2: m.param2,
        p3: m.param3,
        p4: m.param4,
        lat: (!unset).then_some(m.x as f64 * 1e-7),
        lon: (!unset).then_some(m.y as f64 * 1e-7),
        z: m.z,
        frame: m.frame,
    };
    let r = run(link, ctx, s, m.command, &a);
    finish(link, ctx, s, m.command, r);
}

fn ack_msg(s: &Sender, command: MavCmd, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        progress: 0,
        result_param2: 0,
        target_system: s.sysid,
        target_component: s.compid,
    })
}

fn finish(link: &mut Link, ctx: &mut Ctx, s: &Sender, cmd: MavCmd, r: Reply) {
    match r {
        Reply::Done(res) => ctx.reply(s, ack_msg(s, cmd, res)),
        Reply::Denied(why) => {
            tracing::info!("{cmd:?} denied: {why}");
            ctx.reply(s, ack_msg(s, cmd, MavResult::MAV_RESULT_DENIED));
            link.statustext(ctx, MavSeverity::MAV_SEVERITY_WARNING, &why);
        }
        Reply::With(msgs) => {
            ctx.reply(s, ack_msg(s, cmd, MavResult::MAV_RESULT_ACCEPTED));
            for m in msgs {
                ctx.reply(s, m);
            }
        }
    }
}

/// UNSUPPORTED for a command id the dialect does not even know.
pub fn ack_unknown(ctx: &mut Ctx, s: &Sender, command: u16) {
    tracing::debug!("unknown command {command} from {}:{}", s.sysid, s.compid);
    ctx.out.push(Out {
        to: Dest::Peer(s.peer),
        msg: OutMsg::UnknownCommandAck {
            command,
            target: (s.sysid, s.compid),
        },
    });
}

fn deny(r: Result<(), Denied>) -> Reply {
    match r {
        Ok(()) => Reply::Done(MavResult::MAV_RESULT_ACCEPTED),
        Err(d) => Reply::Denied(d.text),
    }
}

fn run(link: &mut Link, ctx: &mut Ctx, s: &Sender, cmd: MavCmd, a: &Args) -> Reply {
    let v = &mut *ctx.vehicle;
    match cmd {
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
            let force = a.p2 == FORCE_MAGIC;
            if a.p1 == 1.0 {
                deny(v.command(Command::Arm { force }, true))
            } else if a.p1 == 0.0 {
                deny(v.command(Command::Disarm { force }, true))
            } else {
                Reply::Denied(format!("arm/disarm denied: param1 {} is not 0 or 1", a.p1))
            }
        }
        MavCmd::MAV_CMD_NAV_TAKEOFF => {
            let alt_rel = set(a.z).map(|z| match link.ident.autopilot {
                Autopilot::Px4 => z as f64 - home_amsl(link, ctx),
                Autopilot::Generic => z as f64,
            });
            let v = &mut *ctx.vehicle;
            match v.command(Command::Takeoff { alt_rel }, true) {
                // The only argument of a takeoff is its altitude.
                Err(d)
                    if d.kind == DenyKind::Argument && link.ident.autopilot == Autopilot::Px4 =>
                {
                    Reply::Denied(format!("{} (param7 is AMSL)", d.text))
                }
                r => deny(r),
            }
        }
        MavCmd::MAV_CMD_NAV_LAND => deny(v.command(Command::Land, true)),
        MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => deny(v.command(Command::ReturnToLaunch, true)),
        MavCmd::MAV_CMD_MISSION_START => {
            deny(v.command(Command::SetMode(FlightMode::Mission), true))
        }
        MavCmd::MAV_CMD_DO_SET_MODE => {
            let base = a.p1 as u32;
            if base & MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as u32 == 0 {
                return Reply::Denied("mode denied: only PX4 custom modes are supported".into());
            }
            let (main, sub) = (a.p2 as u8, if a.p3.is_finite() { a.p3 as u8 } else { 0 });
            match identity::mode_from_px4(main, sub) {
                Some(m) => deny(v.command(Command::SetMode(m), true)),
                None => Reply::Denied(format!("mode denied: mode {main}/{sub} not supported")),
            }
        }
        MavCmd::MAV_CMD_DO_REPOSITION => reposition(link, ctx, a),
        MavCmd::MAV_CMD_DO_ORBIT => orbit(link, ctx, a),
        MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
            let kind = a.p1;
            if !(kind == 0.0 || kind == 1.0 || kind.is_nan()) {
                return Reply::Done(MavResult::MAV_RESULT_UNSUPPORTED);
            }
            if a.p2 == -2.0 {
                return Reply::Done(MavResult::MAV_RESULT_ACCEPTED);
            }
            let speed = set(a.p2).filter(|s| *s != -1.0).map(|s| s as f64);
            deny(v.command(Command::SetSpeed(speed), true))
        }
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
            let id = a.p1;
            if !(id.is_finite() && id >= 0.0) {
                return Reply::Denied("message interval denied: bad message id".into());
            }
            let id = id as u32;
            let set = if streams::WALL_RATES.iter().any(|(i, _)| *i == id) {
                let t = ctx.now.saturating_duration_since(link.started);
                link.beat.set_interval(id, a.p2, t)
            } else {
                let t = link.stream_time(ctx.vehicle.status(), ctx.now);
                link.streams.set_interval(id, a.p2, t)
            };
            match set {
                Ok(()) => Reply::Done(MavResult::MAV_RESULT_ACCEPTED),
                Err(e) => Reply::Denied(format!("message interval denied: {e}")),
            }
        }
        MavCmd::MAV_CMD_REQUEST_MESSAGE => request_message(link, ctx, a),
        MavCmd::MAV_CMD_INJECT_FAILURE => inject_failure(link, ctx, s, a),
        MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
            Reply::With(vec![identity::autopilot_version(link)])
        }
        _ => Reply::Done(MavResult::MAV_RESULT_UNSUPPORTED),
    }
}

/// MAV_CMD_INJECT_FAILURE (420): p1 failure unit, p2 failure type, p3
/// instance (0 = all), as PX4. DENIED while `SYS_FAILURE_EN` is 0,
/// UNSUPPORTED (with a STATUSTEXT naming why) for what the simulation does
/// not model; an accepted injection is announced by STATUSTEXT too. A
/// MAVLink-signal failure silences the link the command came on
/// ([`Link::silenced`]).
fn inject_failure(link: &mut Link, ctx: &mut Ctx, s: &Sender, a: &Args) -> Reply {
    use crate::sim::failure::Refused;
    let int = |x: f32| (x.is_finite() && x >= 0.0 && x.fract() == 0.0).then_some(x as u32);
    let (Some(unit), Some(kind)) = (int(a.p1), int(a.p2)) else {
        return Reply::Denied("failure injection denied: unit and type must be set".into());
    };
    let instance = if a.p3.is_nan() { Some(0) } else { int(a.p3) };
    let Some(instance) = instance else {
        return Reply::Denied("failure injection denied: bad instance".into());
    };
    match ctx.vehicle.inject_failure(unit, kind, instance) {
        Ok(plan) => {
            let text = plan.text;
            tracing::warn!("{text}");
            // Told before the link goes quiet (the other links and the
            // flight record hear it either way).
            link.statustext(ctx, MavSeverity::MAV_SEVERITY_WARNING, &text);
            if let Some(off) = plan.link {
                link.silence(s.peer.link, off);
            }
            Reply::Done(MavResult::MAV_RESULT_ACCEPTED)
        }
        Err(e @ Refused::Disabled) => Reply::Denied(e.to_string()),
        Err(e @ Refused::Unsupported(_)) => {
            link.statustext(ctx, MavSeverity::MAV_SEVERITY_WARNING, &e.to_string());
            Reply::Done(MavResult::MAV_RESULT_UNSUPPORTED)
        }
    }
}

/// Home altitude AMSL, m.
fn home_amsl(link: &Link, ctx: &Ctx) -> f64 {
    link.ltp.origin.alt_m + ctx.vehicle.status().home.z
}

fn request_message(link: &mut Link, ctx: &mut Ctx, a: &Args) -> Reply {
    if !(a.p1.is_finite() && a.p1 >= 0.0) {
        return Reply::Done(MavResult::MAV_RESULT_DENIED);
    }
    let id = a.p1 as u32;
    match id {
        AUTOPILOT_VERSION_DATA::ID => Reply::With(vec![identity::autopilot_version(link)]),
        AVAILABLE_MODES_DATA::ID => {
            // param2: 0 = all modes, else the one 1-based index.
            let idx = if a.p2.is_finite() { a.p2 as usize } else { 0 };
            let msgs: Vec<_> = if idx == 0 {
                (1..=identity::mode_count())
                    .filter_map(identity::available_mode)
                    .collect()
            } else {
                identity::available_mode(idx).into_iter().collect()
            };
            if msgs.is_empty() {
                Reply::Done(MavResult::MAV_RESULT_DENIED)
            } else {
                Reply::With(msgs)
            }
        }
        _ => match streams::build(link, ctx.vehicle.status(), id) {
            Some(m) => Reply::With(vec![m]),
            // Answer at once: QGC stalls its connect sequence for 3 s per
            // unanswered request (COMPONENT_METADATA and friends).
            None => Reply::Done(MavResult::MAV_RESULT_UNSUPPORTED),
        },
    }
}

fn reposition(link: &mut Link, ctx: &mut Ctx, a: &Args) -> Reply {
    let target = ctx.vehicle.status().target;
    let relative = matches!(
        a.frame,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
    );
    let absolute = matches!(
        a.frame,
        MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT
    );
    if !(relative || absolute) {
        return Reply::Done(MavResult::MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME);
    }
    if a.lat.is_some_and(|l| !(-90.0..=90.0).contains(&l))
        || a.lon.is_some_and(|l| !(-180.0..=180.0).contains(&l))
    {
        return Reply::Denied("goto denied: latitude/longitude out of range".into());
    }
    let home_amsl = home_amsl(link, ctx);
    let cur_geo = link.ltp.to_geo(&target);
    let pos = match (a.lat, a.lon, set(a.z)) {
        (None, None, None) => None,
        (lat, lon, z) => {
            let alt_amsl = match z {
                Some(z) if relative => home_amsl + z as f64,
                Some(z) => z as f64,
                None => cur_geo.alt_m,
            };
            let g = Geo {
                lat_deg: lat.unwrap_or(cur_geo.lat_deg),
                lon_deg: lon.unwrap_or(cur_geo.lon_deg),
                alt_m: alt_amsl,
            };
            let p: Vector3<f64> = link.ltp.to_enu(&g);
            Some(p)
        }
    };
    let yaw = set(a.p4).map(|y| yaw_ned_to_enu(y as f64));
    let speed = set(a.p1).filter(|s| *s > 0.0).map(|s| s as f64);
    deny(ctx.vehicle.command(Command::Goto { pos, yaw, speed }, true))
}

fn orbit(link: &mut Link, ctx: &mut Ctx, a: &Args) -> Reply {
    let v = &mut *ctx.vehicle;
    let st = *v.status();
    if !(st.armed && st.in_air) {
        return Reply::Denied("orbit denied: not flying".into());
    }
    let radius = match set(a.p1) {
        Some(r) => r as f64,
        None => link
            .orbit
            .map(|o| o.radius as f64)
            .unwrap_or(ORBIT_RADIUS_DEFAULT),
    };
    let (rmin, rmax) = ORBIT_RADIUS_RANGE;
    if !(radius.abs() >= rmin && radius.abs() <= rmax) {
        return Reply::Denied(format!(
            "orbit denied: radius {radius:.1} m outside {rmin}..{rmax} m"
        ));
    }
    let vmax = v.params().get("MPC_XY_VEL_MAX");
    let speed = set(a.p2)
        .map(|s| s.abs() as f64)
        .unwrap_or(ORBIT_SPEED_DEFAULT);
    if !(speed >= ORBIT_SPEED_MIN && speed <= vmax) {
        return Reply::Denied(format!(
            "orbit denied: speed {speed:.2} m/s outside {ORBIT_SPEED_MIN}..{vmax:.1} (MPC_XY_VEL_MAX)"
        ));
    }
    let yaw = match set(a.p3).map(|y| y as i32) {
        None | Some(0) => OrbitYaw::FaceCentre,
        Some(3) => OrbitYaw::Tangent,
        Some(_) => OrbitYaw::HoldInitial,
    };
    let total_angle = set(a.p4).filter(|x| *x != 0.0).map(|x| x.abs() as f64);
    let here = st
        .reference
        .unwrap_or_else(|| Reference::hold(st.measured.pos_enu, st.measured.euler.z));
    let origin_amsl = link.ltp.origin.alt_m;
    // z is AMSL in every frame (see the module docs).
    let z_amsl = set(a.z).map(|z| z as f64);
    let centre = match (a.lat, a.lon) {
        (Some(lat), Some(lon)) => {
            let g = Geo {
                lat_deg: lat,
                lon_deg: lon,
                alt_m: z_amsl.unwrap_or(origin_amsl + here.pos_enu.z),
            };
            if !g.is_valid() {
                return Reply::Denied("orbit denied: centre is not a valid position".into());
            }
            link.ltp.to_enu(&g)
        }
        _ => Vector3::new(
            here.pos_enu.x,
            here.pos_enu.y,
            z_amsl.map_or(here.pos_enu.z, |z| z - origin_amsl),
        ),
    };
    if centre.z > st.home.z + ORBIT_HEIGHT_MAX {
        return Reply::Denied(format!(
            "orbit denied: centre more than {ORBIT_HEIGHT_MAX} m above home"
        ));
    }
    if centre.z < st.home.z + 0.5 {
        return Reply::Denied(format!(
            "orbit denied: centre altitude {:.1} m AMSL is at or below the ground",
            centre.z + origin_amsl
        ));
    }
    if (centre - here.pos_enu).xy().norm() > crate::mission::MAX_HOME_DISTANCE_M {
        return Reply::Denied("orbit denied: centre too far away".into());
    }
    let spec = OrbitSpec {
        centre,
        radius: radius.abs(),
        speed,
        clockwise: radius > 0.0,
        total_angle,
        yaw,
    };
    let replaced =
        st.mode == FlightMode::Orbit && v.commander.orbit_mut().map(|s| s.replace(spec)).is_some();
    if !replaced {
        let src = OrbitSource::new(&here, spec, v.params());
        v.plug(Source::Orbit(src));
        if let Err(d) = v.command(Command::SetMode(FlightMode::Orbit), true) {
            v.unplug(SourceKind::Orbit);
            return Reply::Denied(d.text);
        }
    }
    let g = link.ltp.to_geo(&centre);
    link.orbit = Some(OrbitStatus {
        radius: radius as f32,
        lat_e7: (g.lat_deg * 1e7).round() as i32,
        lon_e7: (g.lon_deg * 1e7).round() as i32,
        alt_amsl: g.alt_m as f32,
    });
    Reply::Done(MavResult::MAV_RESULT_ACCEPTED)
}
