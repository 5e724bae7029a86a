//! Geofence and rally points: the FENCE and RALLY mission types turned into
//! pure geometry in the local ENU frame (metres, x east, y north, z up,
//! origin home), as PX4's `Geofence` and `RallyPoint` read them.
//!
//! - Fence items (MAV_MISSION_TYPE_FENCE): `NAV_FENCE_POLYGON_VERTEX_INCLUSION`
//!   / `_EXCLUSION` (5001/5002; p1 = vertex count, the vertices of one
//!   polygon are consecutive items), `NAV_FENCE_CIRCLE_INCLUSION` /
//!   `_EXCLUSION` (5003/5004; p1 = radius, m), `NAV_FENCE_RETURN_POINT`
//!   (5000; stored, not used). Frames: global (latitude/longitude) or local
//!   NED. Altitudes of fence items are ignored: zones are vertical prisms.
//!   A circle of radius 0 is no zone (MAVSDK sends one at 0°, 0° for "no
//!   circle"); it is kept for download.
//! - Rally items (MAV_MISSION_TYPE_RALLY): `NAV_RALLY_POINT` (5100).
//! - The allowed area ([`Fence::violation`]): inside at least one inclusion
//!   zone when there is any (PX4: the union of the inclusion zones), outside
//!   every exclusion zone, no farther than `GF_MAX_HOR_DIST` from home
//!   horizontally and no higher than `GF_MAX_VER_DIST` above it (0 = no
//!   limit, as PX4).
//! - [`Fence::path_violation`]: the first point of a straight segment that
//!   leaves the allowed area (sampled at [`PATH_STEP_M`]), for the mission
//!   feasibility check at upload ("would cross an exclusion zone").

use std::fmt;

use nalgebra::{Vector2, Vector3};

use super::{Action, Mission, MissionError, MissionItem, Target};
use crate::math::geo::{Geodetic, LocalFrame};

/// MAV_CMD values of the fence and rally types (common.xml).
pub mod cmd {
    pub const FENCE_RETURN_POINT: u16 = 5000;
    pub const FENCE_POLYGON_VERTEX_INCLUSION: u16 = 5001;
    pub const FENCE_POLYGON_VERTEX_EXCLUSION: u16 = 5002;
    pub const FENCE_CIRCLE_INCLUSION: u16 = 5003;
    pub const FENCE_CIRCLE_EXCLUSION: u16 = 5004;
    pub const RALLY_POINT: u16 = 5100;
}

/// MAV_MISSION_TYPE values.
pub mod kind {
    pub const MISSION: u8 = 0;
    pub const FENCE: u8 = 1;
    pub const RALLY: u8 = 2;
}

/// Sampling step of a path check, m (well under NAV_ACC_RAD + 1 m, the
/// accuracy the fence is held to in flight).
pub const PATH_STEP_M: f64 = 0.2;
/// Most samples of one segment (a 50 km leg is checked at 2.5 m).
const PATH_SAMPLES_MAX: usize = 20_000;
/// Most vertices of one polygon.
pub const MAX_VERTICES: usize = 256;

/// The outline of one zone (horizontal, local ENU, m).
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// Vertices in order (either winding), closed implicitly.
    Polygon(Vec<Vector2<f64>>),
    Circle {
        centre: Vector2<f64>,
        radius: f64,
    },
}

impl Shape {
    /// True when `p` is inside (ray casting; the boundary counts as inside).
    pub fn contains(&self, p: Vector2<f64>) -> bool {
        match self {
            Shape::Circle { centre, radius } => (p - centre).norm() <= *radius,
            Shape::Polygon(v) => {
                let mut inside = false;
                let n = v.len();
                for i in 0..n {
                    let (a, b) = (v[i], v[(i + 1) % n]);
                    if (a.y > p.y) != (b.y > p.y) {
                        let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
                        if p.x < x {
                            inside = !inside;
                        }
                    }
                }
                inside || self.boundary_distance(p) < 1e-9
            }
        }
    }

    /// Distance from `p` to the outline, m (inside or outside).
    pub fn boundary_distance(&self, p: Vector2<f64>) -> f64 {
        match self {
            Shape::Circle { centre, radius } => ((p - centre).norm() - radius).abs(),
            Shape::Polygon(v) => {
                let n = v.len();
                (0..n)
                    .map(|i| segment_distance(p, v[i], v[(i + 1) % n]))
                    .fold(f64::INFINITY, f64::min)
            }
        }
    }
}

fn segment_distance(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    let ab = b - a;
    let l2 = ab.norm_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(&ab) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t - p).norm()
}

/// One inclusion or exclusion zone and the fence item it starts at.
#[derive(Debug, Clone, PartialEq)]
pub struct Zone {
    pub shape: Shape,
    pub inclusion: bool,
    /// Seq of its first fence item (named in STATUSTEXTs).
    pub seq: u16,
}

/// Why a point is outside the allowed area.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Breach {
    /// Inside the exclusion zone starting at fence item `seq`.
    Exclusion { seq: u16 },
    /// Outside every inclusion zone (the nearest starts at item `seq`).
    Inclusion { seq: u16 },
    /// Farther than GF_MAX_HOR_DIST from home.
    MaxHorizontal { limit_m: f64 },
    /// Higher than GF_MAX_VER_DIST above home.
    MaxVertical { limit_m: f64 },
}

impl fmt::Display for Breach {
    // Short: a STATUSTEXT carries 50 characters, and pymavlink clients see
    // only the first chunk.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Breach::Exclusion { seq } => write!(f, "in exclusion item {seq}"),
            Breach::Inclusion { seq } => write!(f, "out of fence item {seq}"),
            Breach::MaxHorizontal { limit_m } => write!(f, "over GF_MAX_HOR_DIST {limit_m:.0} m"),
            Breach::MaxVertical { limit_m } => write!(f, "over GF_MAX_VER_DIST {limit_m:.0} m"),
        }
    }
}

/// The geofence: zones plus the distance limits, around a home (ENU, m).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Fence {
    pub zones: Vec<Zone>,
    /// GF_MAX_HOR_DIST, m (0: none).
    pub max_hor_m: f64,
    /// GF_MAX_VER_DIST, m (0: none).
    pub max_ver_m: f64,
}

impl Fence {
    /// True when nothing is fenced (no zone, no limit).
    pub fn is_empty(&self) -> bool {
        self.zones.is_empty() && self.max_hor_m <= 0.0 && self.max_ver_m <= 0.0
    }

    /// Why `p` (ENU, m) is outside the allowed area around `home`, if it is.
    pub fn violation(&self, p: Vector3<f64>, home: Vector3<f64>) -> Option<Breach> {
        let rel = p - home;
        if self.max_ver_m > 0.0 && rel.z > self.max_ver_m {
            return Some(Breach::MaxVertical {
                limit_m: self.max_ver_m,
            });
        }
        if self.max_hor_m > 0.0 && rel.xy().norm() > self.max_hor_m {
            return Some(Breach::MaxHorizontal {
                limit_m: self.max_hor_m,
            });
        }
        let xy = p.xy();
        if let Some(z) = self
            .zones
            .iter()
            .find(|z| !z.inclusion && z.shape.contains(xy))
        {
            return Some(Breach::Exclusion { seq: z.seq });
        }
        let mut nearest: Option<(f64, u16)> = None;
        for z in self.zones.iter().filter(|z| z.inclusion) {
            if z.shape.contains(xy) {
                return None;
            }
            let d = z.shape.boundary_distance(xy);
            if nearest.is_none_or(|(best, _)| d < best) {
                nearest = Some((d, z.seq));
            }
        }
        nearest.map(|(_, seq)| Breach::Inclusion { seq })
    }

    /// How far `p` is outside the allowed area, m (0 inside): the largest
    /// single excess (over an altitude or distance limit, into an exclusion
    /// zone, beyond the nearest inclusion zone). With overlapping zones this
    /// can be less than the true distance to the allowed set; with one zone
    /// it is exact.
    pub fn distance_outside(&self, p: Vector3<f64>, home: Vector3<f64>) -> f64 {
        if self.violation(p, home).is_none() {
            return 0.0;
        }
        let rel = p - home;
        let mut d: f64 = 0.0;
        if self.max_ver_m > 0.0 {
            d = d.max(rel.z - self.max_ver_m);
        }
        if self.max_hor_m > 0.0 {
            d = d.max(rel.xy().norm() - self.max_hor_m);
        }
        let xy = p.xy();
        for z in self.zones.iter().filter(|z| !z.inclusion) {
            if z.shape.contains(xy) {
                d = d.max(z.shape.boundary_distance(xy));
            }
        }
        let inc = self
            .zones
            .iter()
            .filter(|z| z.inclusion)
            .map(|z| {
                if z.shape.contains(xy) {
                    0.0
                } else {
                    z.shape.boundary_distance(xy)
                }
            })
            .fold(f64::INFINITY, f64::min);
        if inc.is_finite() {
            d = d.max(inc);
        }
        d
    }

    /// The first point of the segment `a` → `b` outside the allowed area and
    /// why, if any.
    pub fn path_violation(
        &self,
        a: Vector3<f64>,
        b: Vector3<f64>,
        home: Vector3<f64>,
    ) -> Option<(Vector3<f64>, Breach)> {
        if self.is_empty() {
            return None;
        }
        let len = (b - a).norm();
        let n = ((len / PATH_STEP_M).ceil() as usize).clamp(1, PATH_SAMPLES_MAX);
        (0..=n).find_map(|i| {
            let p = a + (b - a) * (i as f64 / n as f64);
            self.violation(p, home).map(|w| (p, w))
        })
    }
}

fn position(it: &MissionItem, lf: &LocalFrame) -> Result<Vector3<f64>, MissionError> {
    let (x, y) = (it.x_f64(), it.y_f64());
    let bad = |param: u8, reason: String| MissionError::InvalidParam {
        seq: it.seq,
        param,
        reason,
    };
    if !(x.is_finite() && y.is_finite()) {
        return Err(bad(5, "position not set".into()));
    }
    match it.frame {
        super::frame::LOCAL_NED => {
            let z = if it.z.is_finite() { it.z as f64 } else { 0.0 };
            Ok(crate::frames::ned_to_enu(&Vector3::new(x, y, z)))
        }
        f if MissionItem::is_global_frame(f) => {
            if x.abs() > 90.0 {
                return Err(bad(5, format!("latitude {x} out of range")));
            }
            if y.abs() > 180.0 {
                return Err(bad(6, format!("longitude {y} out of range")));
            }
            let home = lf.origin();
            let z = if it.z.is_finite() { it.z as f64 } else { 0.0 };
            let amsl = if matches!(f, super::frame::GLOBAL | super::frame::GLOBAL_INT) {
                z
            } else {
                home.alt_m + z
            };
            let p = lf.to_enu(&Geodetic::new(x, y, amsl));
            if p.xy().norm() > super::MAX_HOME_DISTANCE_M {
                return Err(bad(
                    5,
                    format!(
                        "{:.0} m from home (more than {:.0} m)",
                        p.xy().norm(),
                        super::MAX_HOME_DISTANCE_M
                    ),
                ));
            }
            Ok(p)
        }
        f => Err(MissionError::UnsupportedFrame {
            seq: it.seq,
            frame: f,
        }),
    }
}

fn check_sequence(items: &[MissionItem]) -> Result<(), MissionError> {
    for (i, it) in items.iter().enumerate() {
        if it.seq as usize != i {
            return Err(MissionError::InvalidSequence {
                seq: it.seq,
                expected: i as u16,
            });
        }
    }
    Ok(())
}

/// Validates fence items (seq 0..n) around `home` into zones; the distance
/// limits come from the parameters ([`Fence::max_hor_m`], set by the caller).
pub fn parse_fence(items: &[MissionItem], home: Geodetic) -> Result<Vec<Zone>, MissionError> {
    check_sequence(items)?;
    let lf = LocalFrame::new(home);
    let mut zones = Vec::new();
    let mut i = 0;
    while i < items.len() {
        let it = &items[i];
        let bad = |param: u8, reason: String| MissionError::InvalidParam {
            seq: it.seq,
            param,
            reason,
        };
        match it.command {
            cmd::FENCE_RETURN_POINT => {
                position(it, &lf)?;
                i += 1;
            }
            cmd::FENCE_CIRCLE_INCLUSION | cmd::FENCE_CIRCLE_EXCLUSION => {
                let r = it.param1 as f64;
                if !(r.is_finite() && r >= 0.0) {
                    return Err(bad(1, format!("circle radius {r} must be positive")));
                }
                if r == 0.0 {
                    // MAVSDK's geofence example sends a zero circle at
                    // 0°, 0° when it means "no circle" (PX4 stores it and
                    // it fences nothing): kept for download, not a zone.
                    i += 1;
                    continue;
                }
                let c = position(it, &lf)?;
                zones.push(Zone {
                    shape: Shape::Circle {
                        centre: c.xy(),
                        radius: r,
                    },
                    inclusion: it.command == cmd::FENCE_CIRCLE_INCLUSION,
                    seq: it.seq,
                });
                i += 1;
            }
            cmd::FENCE_POLYGON_VERTEX_INCLUSION | cmd::FENCE_POLYGON_VERTEX_EXCLUSION => {
                let n = it.param1;
                if !(n.is_finite() && n.fract() == 0.0 && (3.0..=MAX_VERTICES as f32).contains(&n))
                {
                    return Err(bad(
                        1,
                        format!("vertex count {n} (a polygon has 3 to {MAX_VERTICES} vertices)"),
                    ));
                }
                let n = n as usize;
                if i + n > items.len() {
                    return Err(bad(
                        1,
                        format!(
                            "polygon of {n} vertices but only {} items left",
                            items.len() - i
                        ),
                    ));
                }
                let mut v = Vec::with_capacity(n);
                for vit in &items[i..i + n] {
                    if vit.command != it.command || vit.param1 != it.param1 {
                        return Err(MissionError::InvalidParam {
                            seq: vit.seq,
                            param: 1,
                            reason: format!(
                                "vertex {} of the polygon starting at item {} differs in command or vertex count",
                                vit.seq - it.seq,
                                it.seq
                            ),
                        });
                    }
                    v.push(position(vit, &lf)?.xy());
                }
                let area2: f64 = (0..n)
                    .map(|k| {
                        let (a, b) = (v[k], v[(k + 1) % n]);
                        a.x * b.y - b.x * a.y
                    })
                    .sum();
                if area2.abs() < 1e-6 {
                    return Err(bad(5, "polygon has no area".into()));
                }
                zones.push(Zone {
                    shape: Shape::Polygon(v),
                    inclusion: it.command == cmd::FENCE_POLYGON_VERTEX_INCLUSION,
                    seq: it.seq,
                });
                i += n;
            }
            c => {
                return Err(MissionError::UnsupportedCommand {
                    seq: it.seq,
                    command: c,
                })
            }
        }
    }
    Ok(zones)
}

/// The first item of `m` whose path leaves the allowed area, and why: the
/// legs as the executor flies them (from home on the ground: takeoff
/// straight up, waypoints in straight lines, a landing over its point and
/// down, RTL up to `rtl_alt` and home, loiter circles sampled every 10°).
/// Positions left to the vehicle ("here") are where the previous leg ended.
pub fn mission_violation(
    m: &Mission,
    fence: &Fence,
    home: Vector3<f64>,
    takeoff_alt: f64,
    rtl_alt: f64,
) -> Option<(u16, Breach)> {
    if fence.is_empty() {
        return None;
    }
    let mut at = home;
    let up = |z: f64| home.z + z;
    for st in &m.steps {
        let mut legs: Vec<Vector3<f64>> = Vec::new();
        let here_or = |t: &Target, at: Vector3<f64>| {
            let xy = t.xy.unwrap_or(at.xy());
            Vector3::new(xy.x, xy.y, up(t.z))
        };
        match st.action {
            Action::Takeoff { alt_m, .. } => {
                legs.push(Vector3::new(at.x, at.y, up(alt_m.unwrap_or(takeoff_alt))))
            }
            Action::Waypoint { pos, .. } => legs.push(home + pos),
            Action::Land { xy } => {
                let xy = xy.map_or(at.xy(), |p| p + home.xy());
                legs.push(Vector3::new(xy.x, xy.y, at.z));
                legs.push(Vector3::new(xy.x, xy.y, home.z));
            }
            Action::ReturnToLaunch => {
                let z = at.z.max(up(rtl_alt));
                legs.push(Vector3::new(at.x, at.y, z));
                legs.push(Vector3::new(home.x, home.y, z));
                legs.push(home);
            }
            Action::LoiterUnlimited { target } | Action::LoiterTime { target, .. } => {
                legs.push(here_or(&target, at))
            }
            Action::LoiterTurns {
                centre, radius_m, ..
            } => {
                let c = here_or(&centre, at);
                for k in 0..=36 {
                    let a = k as f64 * std::f64::consts::TAU / 36.0;
                    legs.push(c + Vector3::new(radius_m * a.cos(), radius_m * a.sin(), 0.0));
                }
                legs.push(c);
            }
            Action::ChangeSpeed { .. } | Action::Jump { .. } | Action::Skip { .. } => {}
        }
        for p in legs {
            if let Some((_, why)) = fence.path_violation(at, p, home) {
                return Some((st.seq, why));
            }
            at = p;
        }
    }
    None
}

/// Validates rally items (seq 0..n) around `home` into points (ENU, m).
pub fn parse_rally(
    items: &[MissionItem],
    home: Geodetic,
) -> Result<Vec<Vector3<f64>>, MissionError> {
    check_sequence(items)?;
    let lf = LocalFrame::new(home);
    items
        .iter()
        .map(|it| {
            if it.command != cmd::RALLY_POINT {
                return Err(MissionError::UnsupportedCommand {
                    seq: it.seq,
                    command: it.command,
                });
            }
            position(it, &lf)
        })
        .collect()
}

/// The place an RTL goes to: the nearest (horizontally, from `from`) of
/// home and the rally points; `None` for home.
pub fn rtl_destination(
    from: Vector3<f64>,
    home: Vector3<f64>,
    rally: &[Vector3<f64>],
) -> (Vector3<f64>, Option<usize>) {
    let d = |p: &Vector3<f64>| (p.xy() - from.xy()).norm();
    let mut best = (home, None, d(&home));
    for (i, r) in rally.iter().enumerate() {
        let dr = d(r);
        if dr < best.2 {
            best = (*r, Some(i), dr);
        }
    }
    (best.0, best.1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::frame;

    fn home() -> Geodetic {
        Geodetic::new(47.397_742, 8.545_594, 488.0)
    }

    /// A fence item at local ENU `(e, n)` metres from home, global frame.
    fn at(seq: u16, command: u16, p1: f32, e: f64, n: f64) -> MissionItem {
        let lf = LocalFrame::new(home());
        let g = lf.to_geodetic(&Vector3::new(e, n, 0.0));
        let mut it = MissionItem::new(seq, frame::GLOBAL_INT, command);
        it.param1 = p1;
        it.x = MissionItem::encode_coord(frame::GLOBAL_INT, g.lat_deg);
        it.y = MissionItem::encode_coord(frame::GLOBAL_INT, g.lon_deg);
        it.mission_type = kind::FENCE;
        it
    }

    fn square(seq0: u16, command: u16, c: (f64, f64), half: f64) -> Vec<MissionItem> {
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .enumerate()
            .map(|(k, (sx, sy))| {
                at(
                    seq0 + k as u16,
                    command,
                    4.0,
                    c.0 + sx * half,
                    c.1 + sy * half,
                )
            })
            .collect()
    }

    #[test]
    fn polygons_and_circles_make_the_allowed_area() {
        let mut items = square(0, cmd::FENCE_POLYGON_VERTEX_INCLUSION, (0.0, 0.0), 50.0);
        items.push(at(4, cmd::FENCE_CIRCLE_EXCLUSION, 5.0, 20.0, 0.0));
        let zones = parse_fence(&items, home()).unwrap();
        assert_eq!(zones.len(), 2);
        let f = Fence {
            zones,
            max_hor_m: 0.0,
            max_ver_m: 30.0,
        };
        let h = Vector3::zeros();
        assert_eq!(f.violation(Vector3::new(0.0, 0.0, 5.0), h), None);
        assert_eq!(
            f.violation(Vector3::new(20.0, 1.0, 5.0), h),
            Some(Breach::Exclusion { seq: 4 })
        );
        assert_eq!(
            f.violation(Vector3::new(0.0, 51.0, 5.0), h),
            Some(Breach::Inclusion { seq: 0 })
        );
        assert!(matches!(
            f.violation(Vector3::new(0.0, 0.0, 31.0), h),
            Some(Breach::MaxVertical { .. })
        ));
        let d = f.distance_outside(Vector3::new(0.0, 53.0, 5.0), h);
        assert!((d - 3.0).abs() < 0.05, "{d}");
        let d = f.distance_outside(Vector3::new(20.0, 0.0, 5.0), h);
        assert!((d - 5.0).abs() < 0.05, "{d}");
        // A leg across the exclusion circle is caught before its centre.
        let (p, why) = f
            .path_violation(Vector3::new(0.0, 0.0, 5.0), Vector3::new(40.0, 0.0, 5.0), h)
            .unwrap();
        assert_eq!(why, Breach::Exclusion { seq: 4 });
        assert!((p.x - 15.0).abs() < 0.3, "{p:?}");
        assert!(f
            .path_violation(
                Vector3::new(0.0, 10.0, 5.0),
                Vector3::new(40.0, 10.0, 5.0),
                h
            )
            .is_none());
    }

    #[test]
    fn bad_fence_and_rally_items_name_the_item() {
        let mut items = square(0, cmd::FENCE_POLYGON_VERTEX_EXCLUSION, (0.0, 0.0), 5.0);
        items[2].param1 = 5.0;
        let e = parse_fence(&items, home()).unwrap_err();
        assert_eq!(e.seq(), 2);
        let e = parse_fence(&items[..2], home()).unwrap_err();
        assert_eq!(e.seq(), 0, "{e}");
        let e = parse_fence(
            &[at(0, cmd::FENCE_CIRCLE_INCLUSION, -1.0, 0.0, 0.0)],
            home(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("radius"), "{e}");
        // MAVSDK's "no circle": radius 0 at 0°, 0° is no zone, not an error.
        let mut none = MissionItem::new(0, frame::GLOBAL_INT, cmd::FENCE_CIRCLE_INCLUSION);
        (none.x, none.y) = (0, 0);
        assert_eq!(parse_fence(&[none], home()), Ok(vec![]));
        let e = parse_fence(&[at(0, 16, 0.0, 0.0, 0.0)], home()).unwrap_err();
        assert!(matches!(
            e,
            MissionError::UnsupportedCommand {
                seq: 0,
                command: 16
            }
        ));
        let mut r = at(0, cmd::RALLY_POINT, 0.0, 30.0, -40.0);
        r.mission_type = kind::RALLY;
        let pts = parse_rally(&[r], home()).unwrap();
        assert!((pts[0] - Vector3::new(30.0, -40.0, pts[0].z)).norm() < 0.01);
        r.x = crate::mission::COORD_UNSET;
        assert_eq!(parse_rally(&[r], home()).unwrap_err().seq(), 0);
    }

    #[test]
    fn rtl_goes_to_the_nearest_of_home_and_the_rally_points() {
        let h = Vector3::zeros();
        let rally = [Vector3::new(100.0, 0.0, 0.0), Vector3::new(0.0, 60.0, 0.0)];
        assert_eq!(
            rtl_destination(Vector3::new(10.0, 0.0, 5.0), h, &rally).1,
            None
        );
        assert_eq!(
            rtl_destination(Vector3::new(80.0, 5.0, 5.0), h, &rally).1,
            Some(0)
        );
        assert_eq!(
            rtl_destination(Vector3::new(0.0, 40.0, 5.0), h, &rally).1,
            Some(1)
        );
    }
}
