//! Missions: the item model of the MAVLink mission protocol, its validation
//! into a local-frame form, the mission files (`.plan`, `QGC WPL 110`) and a
//! pure executor that turns a mission into a smooth [`crate::msg::Reference`].
//!
//! - [`MissionItem`] mirrors MISSION_ITEM_INT field by field (common.xml):
//!   params as f32, `x`/`y` as degE7 for global frames or metres × 1e4 for
//!   the local frame, `z` in metres (AMSL, relative to home, or NED down
//!   depending on the frame). `i32::MAX` in `x`/`y` means "not set"
//!   ([`COORD_UNSET`], as COMMAND_INT), which is also what a NaN coordinate
//!   of the float MISSION_ITEM or a `null` of a `.plan` file becomes.
//! - [`validate`] checks a whole mission against a home position and returns
//!   a [`Mission`] of [`Step`]s in local ENU metres (x east, y north, z up,
//!   origin home), converted through the WGS-84 tangent plane of
//!   [`crate::math::geo`], or the first problem as a [`MissionError`] that
//!   names the item and maps onto the MAV_MISSION_RESULT the protocol server
//!   must answer.
//!
//! Frames: 0/5 (GLOBAL / GLOBAL_INT, AMSL altitude) and 3/6 (relative
//! altitude) are synonyms pairwise (MAVSDK sends 3 on the wire and 6 in its
//! source); 1 (LOCAL_NED, origin home: x north, y east, z down); 2 (MISSION)
//! for items without a position (DO_*, RTL). Yaw in items is a NED heading in
//! degrees; inside it is ENU radians, yaw_enu = π/2 − yaw_ned.

pub mod executor;
pub mod fence;
pub mod plan;
mod plan_fence;
pub mod wpl;

use std::fmt;

use nalgebra::{Vector2, Vector3};

use crate::frames::{heading_deg_to_enu_yaw, ned_to_enu};
use crate::math::geo::{Geodetic, LocalFrame};

/// `x`/`y` value meaning "not set" (INT32_MAX, as COMMAND_INT uses).
pub const COORD_UNSET: i32 = i32::MAX;

/// Farthest a mission position may be from home, m. A typo in a coordinate
/// (or lat = lon = 0) must not send the vehicle across a continent.
pub const MAX_HOME_DISTANCE_M: f64 = 50_000.0;

/// MAV_FRAME values the mission model knows.
pub mod frame {
    pub const GLOBAL: u8 = 0;
    pub const LOCAL_NED: u8 = 1;
    pub const MISSION: u8 = 2;
    pub const GLOBAL_RELATIVE_ALT: u8 = 3;
    pub const GLOBAL_INT: u8 = 5;
    pub const GLOBAL_RELATIVE_ALT_INT: u8 = 6;
}

/// MAV_CMD values the executor flies (common.xml).
pub mod cmd {
    pub const NAV_WAYPOINT: u16 = 16;
    pub const NAV_LOITER_UNLIM: u16 = 17;
    pub const NAV_LOITER_TURNS: u16 = 18;
    pub const NAV_LOITER_TIME: u16 = 19;
    pub const NAV_RETURN_TO_LAUNCH: u16 = 20;
    pub const NAV_LAND: u16 = 21;
    pub const NAV_TAKEOFF: u16 = 22;
    /// Last id of the NAV_* range (MAV_CMD_NAV_LAST).
    pub const NAV_LAST: u16 = 95;
    pub const DO_JUMP: u16 = 177;
    pub const DO_CHANGE_SPEED: u16 = 178;
}

/// MAV_MISSION_RESULT (the MISSION_ACK `type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MissionResult {
    Accepted = 0,
    Error = 1,
    UnsupportedFrame = 2,
    Unsupported = 3,
    NoSpace = 4,
    Invalid = 5,
    InvalidParam1 = 6,
    InvalidParam2 = 7,
    InvalidParam3 = 8,
    InvalidParam4 = 9,
    /// x / latitude.
    InvalidParam5X = 10,
    /// y / longitude.
    InvalidParam6Y = 11,
    /// z / altitude.
    InvalidParam7 = 12,
    InvalidSequence = 13,
    Denied = 14,
    OperationCancelled = 15,
}

impl MissionResult {
    /// The INVALID_PARAMn result for parameter `n` (1..=7).
    pub fn invalid_param(n: u8) -> Self {
        match n {
            1 => Self::InvalidParam1,
            2 => Self::InvalidParam2,
            3 => Self::InvalidParam3,
            4 => Self::InvalidParam4,
            5 => Self::InvalidParam5X,
            6 => Self::InvalidParam6Y,
            7 => Self::InvalidParam7,
            _ => Self::Invalid,
        }
    }
}

/// One mission item exactly as MISSION_ITEM_INT carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionItem {
    pub seq: u16,
    /// MAV_FRAME.
    pub frame: u8,
    /// MAV_CMD.
    pub command: u16,
    /// 1 for the current item (MAVSDK sets it on exactly one item).
    pub current: u8,
    pub autocontinue: u8,
    pub param1: f32,
    pub param2: f32,
    pub param3: f32,
    pub param4: f32,
    /// Latitude degE7 (global frames) or x north in m × 1e4 (local);
    /// [`COORD_UNSET`] when not set.
    pub x: i32,
    /// Longitude degE7 or y east in m × 1e4; [`COORD_UNSET`] when not set.
    pub y: i32,
    /// Altitude, m (AMSL, relative to home, or local down, per frame).
    pub z: f32,
    /// MAV_MISSION_TYPE (0 mission, 1 fence, 2 rally).
    pub mission_type: u8,
}

impl MissionItem {
    /// A mission item with every parameter zero, `autocontinue` set and no
    /// position.
    pub fn new(seq: u16, frame: u8, command: u16) -> Self {
        Self {
            seq,
            frame,
            command,
            current: 0,
            autocontinue: 1,
            param1: 0.0,
            param2: 0.0,
            param3: 0.0,
            param4: 0.0,
            x: COORD_UNSET,
            y: COORD_UNSET,
            z: 0.0,
            mission_type: 0,
        }
    }

    /// True for a frame whose x/y are latitude/longitude.
    pub fn is_global_frame(frame: u8) -> bool {
        matches!(
            frame,
            frame::GLOBAL
                | frame::GLOBAL_INT
                | frame::GLOBAL_RELATIVE_ALT
                | frame::GLOBAL_RELATIVE_ALT_INT
        )
    }

    /// Encodes a float coordinate (degrees for global frames, metres for the
    /// local frame, NaN = not set) as the INT field, as the float MISSION_ITEM
    /// of older pymavlink scripts and file readers provide it.
    pub fn encode_coord(frame: u8, value: f64) -> i32 {
        if !value.is_finite() {
            return COORD_UNSET;
        }
        let scaled = if Self::is_global_frame(frame) {
            value * 1e7
        } else if frame == frame::LOCAL_NED {
            value * 1e4
        } else {
            // MISSION frame: carried through unchanged (DO_* parameters).
            value
        };
        if scaled.abs() >= i32::MAX as f64 {
            COORD_UNSET
        } else {
            scaled.round() as i32
        }
    }

    /// The inverse of [`Self::encode_coord`]: NaN when not set.
    pub fn decode_coord(frame: u8, value: i32) -> f64 {
        if value == COORD_UNSET {
            return f64::NAN;
        }
        if Self::is_global_frame(frame) {
            value as f64 / 1e7
        } else if frame == frame::LOCAL_NED {
            value as f64 / 1e4
        } else {
            value as f64
        }
    }

    /// x as degrees / metres, NaN when not set.
    pub fn x_f64(&self) -> f64 {
        Self::decode_coord(self.frame, self.x)
    }

    /// y as degrees / metres, NaN when not set.
    pub fn y_f64(&self) -> f64 {
        Self::decode_coord(self.frame, self.y)
    }

    /// param1..param4 by number.
    pub fn param(&self, n: u8) -> f32 {
        match n {
            1 => self.param1,
            2 => self.param2,
            3 => self.param3,
            _ => self.param4,
        }
    }
}

/// Why a mission was refused: the first invalid item and what is wrong.
#[derive(Debug, Clone, PartialEq)]
pub enum MissionError {
    /// The item's frame cannot be flown (terrain frames, body frames, …).
    UnsupportedFrame { seq: u16, frame: u8 },
    /// A NAV command the executor cannot fly.
    UnsupportedCommand { seq: u16, command: u16 },
    /// Items that are not MISSION type (fence and rally are not executed).
    UnsupportedType { seq: u16, mission_type: u8 },
    /// A parameter (1..=4, 5 = x, 6 = y, 7 = z) is NaN where required or out
    /// of range.
    InvalidParam { seq: u16, param: u8, reason: String },
    /// The item's altitude is under the ground plane (home altitude).
    BelowGround { seq: u16, alt_m: f64 },
    /// Items must be numbered 0, 1, 2, … in order.
    InvalidSequence { seq: u16, expected: u16 },
    /// The item's path leaves the geofence's allowed area.
    Geofence { seq: u16, reason: String },
}

impl MissionError {
    /// The MAV_MISSION_RESULT the protocol server answers with.
    pub fn result(&self) -> MissionResult {
        match self {
            MissionError::UnsupportedFrame { .. } => MissionResult::UnsupportedFrame,
            MissionError::UnsupportedCommand { .. } | MissionError::UnsupportedType { .. } => {
                MissionResult::Unsupported
            }
            MissionError::InvalidParam { param, .. } => MissionResult::invalid_param(*param),
            MissionError::BelowGround { .. } => MissionResult::InvalidParam7,
            MissionError::InvalidSequence { .. } => MissionResult::InvalidSequence,
            MissionError::Geofence { .. } => MissionResult::Invalid,
        }
    }

    /// The offending item.
    pub fn seq(&self) -> u16 {
        match self {
            MissionError::UnsupportedFrame { seq, .. }
            | MissionError::UnsupportedCommand { seq, .. }
            | MissionError::UnsupportedType { seq, .. }
            | MissionError::InvalidParam { seq, .. }
            | MissionError::BelowGround { seq, .. }
            | MissionError::InvalidSequence { seq, .. }
            | MissionError::Geofence { seq, .. } => *seq,
        }
    }
}

impl fmt::Display for MissionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MissionError::UnsupportedFrame { seq, frame } => {
                write!(f, "item {seq}: unsupported frame {frame} (use 0/5 AMSL, 3/6 relative altitude, 1 local NED, 2 mission)")
            }
            MissionError::UnsupportedCommand { seq, command } => {
                write!(f, "item {seq}: unsupported command {command}")
            }
            MissionError::UnsupportedType { seq, mission_type } => {
                write!(
                    f,
                    "item {seq}: mission type {mission_type} is not executed (only 0, mission)"
                )
            }
            MissionError::InvalidParam { seq, param, reason } => {
                let name = match param {
                    5 => "x/latitude".to_string(),
                    6 => "y/longitude".to_string(),
                    7 => "z/altitude".to_string(),
                    n => format!("param{n}"),
                };
                write!(f, "item {seq}: invalid {name}: {reason}")
            }
            MissionError::BelowGround { seq, alt_m } => {
                write!(
                    f,
                    "item {seq}: altitude {alt_m:.2} m is below the ground (home)"
                )
            }
            MissionError::InvalidSequence { seq, expected } => {
                write!(f, "item {seq}: out of sequence (expected {expected})")
            }
            MissionError::Geofence { seq, reason } => {
                write!(f, "item {seq}: path violates the geofence: {reason}")
            }
        }
    }
}

impl std::error::Error for MissionError {}

/// A position in the local ENU frame whose horizontal part may be left to
/// the executor ("here", from a not-set latitude/longitude).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// East, north, m; `None` = where the vehicle is when the item starts.
    pub xy: Option<Vector2<f64>>,
    /// Up, m above home.
    pub z: f64,
}

/// What one validated item asks for (local ENU, SI units, ENU yaw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// NAV_WAYPOINT: fly to `pos`, then hold `hold_s`.
    Waypoint {
        pos: Vector3<f64>,
        hold_s: f64,
        /// Acceptance radius, m; `None` = NAV_ACC_RAD.
        accept_radius_m: Option<f64>,
        /// ENU yaw, rad; `None` = face the direction of travel.
        yaw: Option<f64>,
    },
    /// NAV_TAKEOFF: climb vertically to `alt_m` above home (`None` =
    /// MIS_TAKEOFF_ALT).
    Takeoff {
        alt_m: Option<f64>,
        yaw: Option<f64>,
    },
    /// NAV_LAND at `xy` (`None` = straight down where the vehicle is).
    Land { xy: Option<Vector2<f64>> },
    /// NAV_RETURN_TO_LAUNCH: climb to RTL_RETURN_ALT, fly home, land.
    ReturnToLaunch,
    /// NAV_LOITER_UNLIM: hover at the target until told otherwise.
    LoiterUnlimited { target: Target },
    /// NAV_LOITER_TIME: hover at the target for `secs`.
    LoiterTime { target: Target, secs: f64 },
    /// NAV_LOITER_TURNS flown as a circle around the target.
    LoiterTurns {
        centre: Target,
        radius_m: f64,
        /// Seen from above (MAVLink: p3 > 0 is clockwise).
        clockwise: bool,
        turns: f64,
    },
    /// DO_CHANGE_SPEED: horizontal (`kind` 0/1), climb (2) or descent (3)
    /// speed, m/s.
    ChangeSpeed { kind: u8, speed_m_s: f64 },
    /// DO_JUMP to the item with `target_seq`, `repeat` times (−1: forever).
    Jump { target_seq: u16, repeat: i32 },
    /// A non-NAV command the executor does not implement: skipped with a
    /// STATUSTEXT.
    Skip { command: u16 },
}

/// One validated item.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub seq: u16,
    pub autocontinue: bool,
    pub action: Action,
}

/// A validated mission around its home.
#[derive(Debug, Clone, PartialEq)]
pub struct Mission {
    pub home: Geodetic,
    pub steps: Vec<Step>,
}

impl Mission {
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }
}

fn invalid(seq: u16, param: u8, reason: impl Into<String>) -> MissionError {
    MissionError::InvalidParam {
        seq,
        param,
        reason: reason.into(),
    }
}

/// Converts an item's x/y/z to local ENU. `xy` is `None` when x or y is not
/// set; `z` is NaN when the altitude is NaN.
fn local_position(
    it: &MissionItem,
    lf: &LocalFrame,
) -> Result<(Option<Vector2<f64>>, f64), MissionError> {
    let home = lf.origin();
    let (x, y, z) = (it.x_f64(), it.y_f64(), it.z as f64);
    let set = x.is_finite() && y.is_finite();
    match it.frame {
        frame::LOCAL_NED => {
            let enu = ned_to_enu(&Vector3::new(x, y, z));
            Ok((set.then(|| enu.xy()), enu.z))
        }
        f if MissionItem::is_global_frame(f) => {
            let amsl = if matches!(f, frame::GLOBAL | frame::GLOBAL_INT) {
                z
            } else {
                home.alt_m + z
            };
            if !set {
                // Altitude alone: the local "up" is the altitude difference.
                return Ok((None, amsl - home.alt_m));
            }
            if x.abs() > 90.0 {
                return Err(invalid(it.seq, 5, format!("latitude {x} out of range")));
            }
            if y.abs() > 180.0 {
                return Err(invalid(it.seq, 6, format!("longitude {y} out of range")));
            }
            if !amsl.is_finite() {
                // Callers that need an altitude refuse the NaN; a landing
                // does not, so keep the horizontal position.
                let enu = lf.to_enu(&Geodetic::new(x, y, home.alt_m));
                return Ok((Some(enu.xy()), f64::NAN));
            }
            let enu = lf.to_enu(&Geodetic::new(x, y, amsl));
            Ok((Some(enu.xy()), enu.z))
        }
        f => Err(MissionError::UnsupportedFrame {
            seq: it.seq,
            frame: f,
        }),
    }
}

/// Yaw param (NED heading, degrees, NaN = unset) → ENU yaw, rad.
fn yaw_from_deg(v: f32) -> Option<f64> {
    v.is_finite().then(|| heading_deg_to_enu_yaw(v as f64))
}

/// Validates `items` (seq 0..n) against `home` into a [`Mission`].
pub fn validate(items: &[MissionItem], home: Geodetic) -> Result<Mission, MissionError> {
    let lf = LocalFrame::new(home);
    let n = items.len();
    let mut steps = Vec::with_capacity(n);
    for (i, it) in items.iter().enumerate() {
        let seq = it.seq;
        if seq as usize != i {
            return Err(MissionError::InvalidSequence {
                seq,
                expected: i as u16,
            });
        }
        if it.mission_type != 0 {
            return Err(MissionError::UnsupportedType {
                seq,
                mission_type: it.mission_type,
            });
        }
        let action = validate_one(it, &lf, n)?;
        steps.push(Step {
            seq,
            autocontinue: it.autocontinue != 0,
            action,
        });
    }
    // An endless backward jump must enclose something that moves the
    // vehicle, or the executor would spin through DO items forever.
    for (j, st) in steps.iter().enumerate() {
        if let Action::Jump {
            target_seq,
            repeat: -1,
        } = st.action
        {
            let t = target_seq as usize;
            let moves = t > j
                || steps[t..j]
                    .iter()
                    .any(|s| items[s.seq as usize].command <= cmd::NAV_LAST);
            if !moves {
                return Err(invalid(
                    st.seq,
                    1,
                    "an endless jump loop without a NAV item in it",
                ));
            }
        }
    }
    Ok(Mission { home, steps })
}

fn check_ground_and_distance(
    seq: u16,
    xy: Option<Vector2<f64>>,
    z: f64,
) -> Result<(), MissionError> {
    // Distance first: a far-off point also sits far below the tangent plane.
    if let Some(p) = xy {
        if p.norm() > MAX_HOME_DISTANCE_M {
            return Err(invalid(
                seq,
                5,
                format!(
                    "{:.0} m from home (more than {:.0} m)",
                    p.norm(),
                    MAX_HOME_DISTANCE_M
                ),
            ));
        }
    }
    if !z.is_finite() {
        return Err(invalid(seq, 7, "altitude is NaN"));
    }
    // A centimetre of slack: relative altitude 0 far from home sits a hair
    // under the tangent plane because the earth curves away.
    if z < -0.01 {
        return Err(MissionError::BelowGround { seq, alt_m: z });
    }
    Ok(())
}

fn validate_one(it: &MissionItem, lf: &LocalFrame, n: usize) -> Result<Action, MissionError> {
    let seq = it.seq;
    let c = it.command;
    let needs_position = matches!(
        c,
        cmd::NAV_WAYPOINT
            | cmd::NAV_LOITER_UNLIM
            | cmd::NAV_LOITER_TURNS
            | cmd::NAV_LOITER_TIME
            | cmd::NAV_LAND
            | cmd::NAV_TAKEOFF
    );
    let pos = if needs_position {
        Some(local_position(it, lf)?)
    } else {
        None
    };
    let finite_nonneg = |n: u8, what: &str| -> Result<f64, MissionError> {
        let v = it.param(n);
        if v.is_nan() {
            return Ok(0.0);
        }
        if !v.is_finite() || v < 0.0 {
            return Err(invalid(seq, n, format!("{what} must be >= 0 (got {v})")));
        }
        Ok(v as f64)
    };
    let target = |pos: (Option<Vector2<f64>>, f64)| -> Result<Target, MissionError> {
        check_ground_and_distance(seq, pos.0, pos.1)?;
        Ok(Target {
            xy: pos.0,
            z: pos.1.max(0.0),
        })
    };
    match c {
        cmd::NAV_WAYPOINT => {
            let (xy, z) = pos.expect("positional");
            let Some(xy) = xy else {
                let p = if it.x_f64().is_finite() { 6 } else { 5 };
                return Err(invalid(
                    seq,
                    p,
                    "a waypoint needs a position (NaN or not set)",
                ));
            };
            check_ground_and_distance(seq, Some(xy), z)?;
            let r = finite_nonneg(2, "acceptance radius")?;
            Ok(Action::Waypoint {
                pos: Vector3::new(xy.x, xy.y, z.max(0.0)),
                hold_s: finite_nonneg(1, "hold time")?,
                accept_radius_m: (r > 0.0).then_some(r),
                yaw: yaw_from_deg(it.param4),
            })
        }
        cmd::NAV_TAKEOFF => {
            let (_, z) = pos.expect("positional");
            if !z.is_finite() {
                return Err(invalid(seq, 7, "takeoff altitude is NaN"));
            }
            if z < -0.01 {
                return Err(MissionError::BelowGround { seq, alt_m: z });
            }
            Ok(Action::Takeoff {
                alt_m: (z > 0.01).then_some(z),
                yaw: yaw_from_deg(it.param4),
            })
        }
        cmd::NAV_LAND => {
            let (xy, _) = pos.expect("positional");
            // lat = lon = 0 is how several tools say "here" for a landing.
            let xy = if it.x == 0 && it.y == 0 && it.frame != frame::LOCAL_NED {
                None
            } else {
                xy
            };
            if let Some(p) = xy {
                check_ground_and_distance(seq, Some(p), 0.0)?;
            }
            Ok(Action::Land { xy })
        }
        cmd::NAV_RETURN_TO_LAUNCH => Ok(Action::ReturnToLaunch),
        cmd::NAV_LOITER_UNLIM => Ok(Action::LoiterUnlimited {
            target: target(pos.expect("positional"))?,
        }),
        cmd::NAV_LOITER_TIME => Ok(Action::LoiterTime {
            target: target(pos.expect("positional"))?,
            secs: finite_nonneg(1, "loiter time")?,
        }),
        cmd::NAV_LOITER_TURNS => {
            let turns = it.param1;
            if !(turns.is_finite() && turns > 0.0) {
                return Err(invalid(seq, 1, format!("turns must be > 0 (got {turns})")));
            }
            let r = it.param3;
            if !(r.is_finite() && r != 0.0) {
                return Err(invalid(
                    seq,
                    3,
                    format!("radius must be non-zero (got {r})"),
                ));
            }
            Ok(Action::LoiterTurns {
                centre: target(pos.expect("positional"))?,
                radius_m: r.abs() as f64,
                clockwise: r > 0.0,
                turns: turns as f64,
            })
        }
        cmd::DO_CHANGE_SPEED => {
            let kind = it.param1;
            let kind = if kind.is_finite() && (0.0..=3.0).contains(&kind) && kind.fract() == 0.0 {
                kind as u8
            } else {
                return Err(invalid(
                    seq,
                    1,
                    format!("speed type must be 0..3 (got {kind})"),
                ));
            };
            let s = it.param2;
            // −1 (and NaN) mean "no change" in common.xml.
            let speed = if s.is_nan() || s == -1.0 {
                -1.0
            } else if s.is_finite() && s > 0.0 {
                s as f64
            } else {
                return Err(invalid(
                    seq,
                    2,
                    format!("speed must be > 0 or -1 (got {s})"),
                ));
            };
            Ok(Action::ChangeSpeed {
                kind,
                speed_m_s: speed,
            })
        }
        cmd::DO_JUMP => {
            let t = it.param1;
            if !(t.is_finite() && t >= 0.0 && t.fract() == 0.0 && (t as usize) < n) {
                return Err(invalid(
                    seq,
                    1,
                    format!("jump target {t} is not an item of this mission"),
                ));
            }
            if t as u16 == seq {
                return Err(invalid(seq, 1, "a jump to itself never ends"));
            }
            let r = it.param2;
            if !(r.is_finite() && r >= -1.0 && r.fract() == 0.0) {
                return Err(invalid(
                    seq,
                    2,
                    format!("repeat count must be an integer >= -1 (got {r})"),
                ));
            }
            Ok(Action::Jump {
                target_seq: t as u16,
                repeat: r as i32,
            })
        }
        c if c <= cmd::NAV_LAST => Err(MissionError::UnsupportedCommand { seq, command: c }),
        c => Ok(Action::Skip { command: c }),
    }
}

/// A mission as stored in a file: its home and its raw items (seq 0 is the
/// first mission item; home is not an item, as PX4 and QGC's PX4 plugin
/// number them).
#[derive(Debug, Clone, PartialEq)]
pub struct MissionFile {
    pub home: Geodetic,
    pub items: Vec<MissionItem>,
    /// Fence items (MAV_MISSION_TYPE_FENCE; a `.plan`'s "geoFence").
    pub fence: Vec<MissionItem>,
    /// Rally items (MAV_MISSION_TYPE_RALLY; a `.plan`'s "rallyPoints").
    pub rally: Vec<MissionItem>,
}

/// Why a mission file could not be used. Every variant names the file;
/// field errors name the item and the field.
#[derive(Debug, Clone, PartialEq)]
pub enum FileError {
    /// The file could not be read or written.
    Io { file: String, msg: String },
    /// Not JSON / not a WPL text at this line and column.
    Syntax {
        file: String,
        line: usize,
        column: usize,
        msg: String,
    },
    /// A field is missing or has the wrong type or value.
    Field {
        file: String,
        /// Where, e.g. `mission.items[3]` or `line 5`.
        location: String,
        /// Item index in the file, when the problem is in an item.
        item: Option<usize>,
        field: String,
        msg: String,
    },
    /// The items parse but the mission is not flyable.
    Mission { file: String, error: MissionError },
    /// The extension says neither `.plan` nor WPL.
    UnknownType { file: String },
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FileError::Io { file, msg } => write!(f, "{file}: {msg}"),
            FileError::Syntax {
                file,
                line,
                column,
                msg,
            } => write!(f, "{file}: line {line}, column {column}: {msg}"),
            FileError::Field {
                file,
                location,
                field,
                msg,
                ..
            } => write!(f, "{file}: {location}: field '{field}': {msg}"),
            FileError::Mission { file, error } => write!(f, "{file}: {error}"),
            FileError::UnknownType { file } => write!(
                f,
                "{file}: unknown mission file type (expected .plan, or .waypoints/.txt in QGC WPL 110)"
            ),
        }
    }
}

impl std::error::Error for FileError {}

/// Mission file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileFormat {
    /// QGroundControl `.plan` JSON.
    Plan,
    /// `QGC WPL 110` text (`.waypoints`, `.txt`, `.mission`).
    Wpl,
}

impl FileFormat {
    /// The format a path's extension names, if any.
    pub fn of(path: &std::path::Path) -> Option<Self> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .as_deref()
        {
            Some("plan") => Some(Self::Plan),
            Some("waypoints") | Some("txt") | Some("mission") => Some(Self::Wpl),
            _ => None,
        }
    }
}

impl MissionFile {
    /// A file of mission items only.
    pub fn new(home: Geodetic, items: Vec<MissionItem>) -> Self {
        Self {
            home,
            items,
            fence: Vec::new(),
            rally: Vec::new(),
        }
    }

    /// A file of a list of mission, fence and rally items (each item's
    /// `mission_type` says which).
    pub fn from_all(home: Geodetic, all: &[MissionItem]) -> Self {
        let of = |k: u8| -> Vec<MissionItem> {
            all.iter()
                .filter(|i| i.mission_type == k)
                .copied()
                .collect()
        };
        Self {
            home,
            items: of(fence::kind::MISSION),
            fence: of(fence::kind::FENCE),
            rally: of(fence::kind::RALLY),
        }
    }

    /// Mission, fence and rally items in one list.
    pub fn all_items(&self) -> Vec<MissionItem> {
        let mut v = self.items.clone();
        v.extend_from_slice(&self.fence);
        v.extend_from_slice(&self.rally);
        v
    }

    /// Parses `text` in `format`; `origin` names the file in errors.
    pub fn parse(text: &str, format: FileFormat, origin: &str) -> Result<Self, FileError> {
        match format {
            FileFormat::Plan => plan::parse(text, origin),
            FileFormat::Wpl => wpl::parse(text, origin),
        }
    }

    /// Reads a `.plan` or WPL file, chosen by extension.
    pub fn load(path: &std::path::Path) -> Result<Self, FileError> {
        let file = path.display().to_string();
        let format =
            FileFormat::of(path).ok_or_else(|| FileError::UnknownType { file: file.clone() })?;
        let text = std::fs::read_to_string(path).map_err(|e| FileError::Io {
            file: file.clone(),
            msg: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, format, &file)
    }

    /// The file's text in `format`.
    pub fn to_text(&self, format: FileFormat) -> String {
        match format {
            FileFormat::Plan => plan::to_string(self),
            FileFormat::Wpl => wpl::to_string(self),
        }
    }

    /// Writes the file in the format its extension names.
    pub fn save(&self, path: &std::path::Path) -> Result<(), FileError> {
        let file = path.display().to_string();
        let format =
            FileFormat::of(path).ok_or_else(|| FileError::UnknownType { file: file.clone() })?;
        std::fs::write(path, self.to_text(format)).map_err(|e| FileError::Io {
            file,
            msg: format!("cannot write: {e}"),
        })
    }

    /// Validates the items against the file's home; `origin` names the file.
    pub fn validate(&self, origin: &str) -> Result<Mission, FileError> {
        validate(&self.items, self.home).map_err(|error| FileError::Mission {
            file: origin.to_string(),
            error,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn home() -> Geodetic {
        Geodetic::new(46.5191, 6.5668, 400.0)
    }

    fn wp(seq: u16, frame: u8, lat: f64, lon: f64, z: f32) -> MissionItem {
        let mut it = MissionItem::new(seq, frame, cmd::NAV_WAYPOINT);
        it.x = MissionItem::encode_coord(frame, lat);
        it.y = MissionItem::encode_coord(frame, lon);
        it.z = z;
        it
    }

    #[test]
    fn relative_and_amsl_frames_agree() {
        let lf = LocalFrame::new(home());
        let g = lf.to_geodetic(&Vector3::new(3.0, 4.0, 5.0));
        let a = validate(
            &[wp(0, frame::GLOBAL_RELATIVE_ALT, g.lat_deg, g.lon_deg, 5.0)],
            home(),
        )
        .unwrap();
        let b = validate(
            &[wp(0, frame::GLOBAL_INT, g.lat_deg, g.lon_deg, 405.0)],
            home(),
        )
        .unwrap();
        let (Action::Waypoint { pos: pa, .. }, Action::Waypoint { pos: pb, .. }) =
            (a.steps[0].action, b.steps[0].action)
        else {
            panic!("not waypoints")
        };
        // degE7 quantisation: about a centimetre.
        assert!((pa - Vector3::new(3.0, 4.0, 5.0)).norm() < 0.02, "{pa}");
        assert!((pa - pb).norm() < 1e-9);
    }

    #[test]
    fn local_ned_maps_to_enu() {
        let it = wp(0, frame::LOCAL_NED, 1.0, 2.0, -3.0);
        let m = validate(&[it], home()).unwrap();
        let Action::Waypoint { pos, .. } = m.steps[0].action else {
            panic!()
        };
        assert!((pos - Vector3::new(2.0, 1.0, 3.0)).norm() < 1e-9);
    }

    #[test]
    fn yaw_param_is_ned_heading_in_degrees() {
        let mut it = wp(0, frame::GLOBAL_RELATIVE_ALT, 46.5191, 6.5668, 2.0);
        it.param4 = 45.0;
        let m = validate(&[it], home()).unwrap();
        let Action::Waypoint { yaw, .. } = m.steps[0].action else {
            panic!()
        };
        assert!((yaw.unwrap() - std::f64::consts::FRAC_PI_4).abs() < 1e-6);
        it.param4 = f32::NAN;
        let m = validate(&[it], home()).unwrap();
        assert!(matches!(
            m.steps[0].action,
            Action::Waypoint { yaw: None, .. }
        ));
    }

    #[test]
    fn errors_name_the_item_and_map_to_mission_results() {
        // Given a bad item at seq 1 after a good one, the error names seq 1.
        let good = wp(0, frame::GLOBAL_RELATIVE_ALT, 46.5191, 6.5668, 5.0);
        let cases: Vec<(MissionItem, MissionResult)> = vec![
            (
                wp(1, 10, 46.5191, 6.5668, 5.0),
                MissionResult::UnsupportedFrame,
            ),
            (
                wp(1, frame::GLOBAL_RELATIVE_ALT, f64::NAN, 6.5668, 5.0),
                MissionResult::InvalidParam5X,
            ),
            (
                wp(1, frame::GLOBAL_RELATIVE_ALT, 46.5191, 6.5668, f32::NAN),
                MissionResult::InvalidParam7,
            ),
            (
                wp(1, frame::GLOBAL_RELATIVE_ALT, 46.5191, 6.5668, -2.0),
                MissionResult::InvalidParam7,
            ),
            (
                wp(1, frame::GLOBAL_INT, 46.5191, 6.5668, 390.0),
                MissionResult::InvalidParam7,
            ),
            (
                wp(1, frame::GLOBAL_RELATIVE_ALT, 0.0, 0.0, 5.0),
                MissionResult::InvalidParam5X,
            ),
            (
                wp(1, frame::MISSION, 46.5191, 6.5668, 5.0),
                MissionResult::UnsupportedFrame,
            ),
            (
                MissionItem::new(1, frame::GLOBAL_RELATIVE_ALT, 31),
                MissionResult::Unsupported,
            ),
            (
                {
                    let mut j = MissionItem::new(1, frame::MISSION, cmd::DO_JUMP);
                    j.param1 = 7.0;
                    j
                },
                MissionResult::InvalidParam1,
            ),
            (
                {
                    let mut t = wp(1, frame::GLOBAL_RELATIVE_ALT, 46.5191, 6.5668, 5.0);
                    t.command = cmd::NAV_LOITER_TURNS;
                    t.param1 = 1.0;
                    t
                },
                MissionResult::InvalidParam3,
            ),
            (
                {
                    let mut t = good;
                    t.seq = 2;
                    t
                },
                MissionResult::InvalidSequence,
            ),
            (
                {
                    let mut j = MissionItem::new(1, frame::MISSION, cmd::DO_JUMP);
                    j.param1 = 1.0;
                    j.param2 = -1.0;
                    j
                },
                MissionResult::InvalidParam1,
            ),
        ];
        for (bad, want) in cases {
            let e = validate(&[good, bad], home()).unwrap_err();
            assert_eq!(e.result(), want, "{e}");
            assert_eq!(e.seq(), bad.seq);
            assert!(
                e.to_string().starts_with(&format!("item {}:", bad.seq)),
                "{e}"
            );
        }
    }

    #[test]
    fn endless_jump_loops_need_a_nav_item() {
        let good = wp(0, frame::GLOBAL_RELATIVE_ALT, 46.5191, 6.5668, 5.0);
        let mut speed = MissionItem::new(1, frame::MISSION, cmd::DO_CHANGE_SPEED);
        speed.param1 = 1.0;
        speed.param2 = 2.0;
        let mut jump = MissionItem::new(2, frame::MISSION, cmd::DO_JUMP);
        jump.param1 = 1.0;
        jump.param2 = -1.0;
        let e = validate(&[good, speed, jump], home()).unwrap_err();
        assert_eq!(
            (e.seq(), e.result()),
            (2, MissionResult::InvalidParam1),
            "{e}"
        );
        // Around the waypoint it is a legitimate endless patrol.
        jump.param1 = 0.0;
        assert!(validate(&[good, speed, jump], home()).is_ok());
    }

    #[test]
    fn unknown_do_commands_are_kept_as_skips() {
        let it = MissionItem::new(0, frame::MISSION, 206);
        let m = validate(&[it], home()).unwrap();
        assert_eq!(m.steps[0].action, Action::Skip { command: 206 });
    }

    #[test]
    fn coordinates_round_trip_through_the_int_encoding() {
        for (frame, v) in [
            (frame::GLOBAL_RELATIVE_ALT, 46.5191),
            (frame::LOCAL_NED, -3.25),
        ] {
            let e = MissionItem::encode_coord(frame, v);
            assert_eq!(MissionItem::decode_coord(frame, e), v);
        }
        assert_eq!(
            MissionItem::encode_coord(frame::GLOBAL, f64::NAN),
            COORD_UNSET
        );
        assert!(MissionItem::decode_coord(frame::GLOBAL, COORD_UNSET).is_nan());
    }
}
