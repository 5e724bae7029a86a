//! The `"geoFence"` and `"rallyPoints"` sections of a QGroundControl `.plan`
//! (QGC's `GeoFenceController` / `RallyPointController`, version 2):
//!
//! ```json
//! "geoFence": {"version": 2,
//!   "polygons": [{"version": 1, "inclusion": true, "polygon": [[lat, lon], ...]}],
//!   "circles":  [{"version": 1, "inclusion": false,
//!                 "circle": {"center": [lat, lon], "radius": 25.0}}]},
//! "rallyPoints": {"version": 2, "points": [[lat, lon, alt above home], ...]}
//! ```
//!
//! Read into fence and rally [`MissionItem`]s as QGC uploads them (one
//! NAV_FENCE_POLYGON_VERTEX_* item per vertex with p1 = the vertex count,
//! one NAV_FENCE_CIRCLE_* item with p1 = the radius; NAV_RALLY_POINT in the
//! relative-altitude frame), written back the same way. Either section may
//! be missing (an older plan): nothing fenced.

use serde_json::{Map, Value};

use nalgebra::Vector3;

use super::fence::{cmd, kind};
use super::{frame, FileError, MissionItem};
use crate::math::geo::{Geodetic, LocalFrame};

/// Latitude, longitude and altitude above home of an item of any frame.
fn lat_lon_rel(it: &MissionItem, home: Geodetic) -> (f64, f64, f64) {
    let z = it.z as f64;
    match it.frame {
        frame::LOCAL_NED => {
            let ned = Vector3::new(it.x_f64(), it.y_f64(), z);
            let g = LocalFrame::new(home).to_geodetic(&crate::frames::ned_to_enu(&ned));
            (g.lat_deg, g.lon_deg, -z)
        }
        frame::GLOBAL | frame::GLOBAL_INT => (it.x_f64(), it.y_f64(), z - home.alt_m),
        _ => (it.x_f64(), it.y_f64(), z),
    }
}

fn num(v: f64) -> Value {
    serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
}

fn err(file: &str, location: String, field: &str, msg: String) -> FileError {
    FileError::Field {
        file: file.to_string(),
        location,
        item: None,
        field: field.to_string(),
        msg,
    }
}

/// `[lat, lon]` or `[lat, lon, alt]` (`n` numbers) at `location`.
fn coords(
    v: Option<&Value>,
    n: usize,
    file: &str,
    location: &str,
    field: &str,
) -> Result<Vec<f64>, FileError> {
    let a = v.and_then(|v| v.as_array()).ok_or_else(|| {
        err(
            file,
            location.to_string(),
            field,
            format!("expected an array of {n} numbers"),
        )
    })?;
    let nums: Vec<f64> = a.iter().filter_map(|x| x.as_f64()).collect();
    if nums.len() != n || a.len() != n {
        return Err(err(
            file,
            location.to_string(),
            field,
            format!("expected {n} numbers"),
        ));
    }
    if nums[0].abs() > 90.0 || nums[1].abs() > 180.0 {
        return Err(err(
            file,
            location.to_string(),
            field,
            format!("latitude/longitude out of range: {nums:?}"),
        ));
    }
    Ok(nums)
}

fn item(seq: usize, command: u16, mission_type: u8, lat: f64, lon: f64, alt: f64) -> MissionItem {
    let f = frame::GLOBAL_RELATIVE_ALT_INT;
    let mut it = MissionItem::new(seq as u16, f, command);
    it.x = MissionItem::encode_coord(f, lat);
    it.y = MissionItem::encode_coord(f, lon);
    it.z = alt as f32;
    it.mission_type = mission_type;
    it
}

fn array<'a>(
    o: &'a Map<String, Value>,
    name: &str,
    file: &str,
    location: &str,
) -> Result<&'a [Value], FileError> {
    match o.get(name) {
        None => Ok(&[]),
        Some(Value::Array(a)) => Ok(a),
        Some(_) => Err(err(
            file,
            location.to_string(),
            name,
            "expected an array".into(),
        )),
    }
}

/// The fence items of the plan's `"geoFence"` (empty when absent).
pub fn parse_fence(root: &Map<String, Value>, file: &str) -> Result<Vec<MissionItem>, FileError> {
    let Some(gf) = root.get("geoFence") else {
        return Ok(Vec::new());
    };
    let gf = gf.as_object().ok_or_else(|| {
        err(
            file,
            "top level".into(),
            "geoFence",
            "expected an object".into(),
        )
    })?;
    let mut items = Vec::new();
    for (i, p) in array(gf, "polygons", file, "geoFence")?.iter().enumerate() {
        let loc = format!("geoFence.polygons[{i}]");
        let o = p
            .as_object()
            .ok_or_else(|| err(file, loc.clone(), "(polygon)", "expected an object".into()))?;
        let inclusion = o.get("inclusion").and_then(|v| v.as_bool()).unwrap_or(true);
        let verts = o.get("polygon").and_then(|v| v.as_array()).ok_or_else(|| {
            err(
                file,
                loc.clone(),
                "polygon",
                "expected an array of [lat, lon]".into(),
            )
        })?;
        if verts.len() < 3 {
            return Err(err(
                file,
                loc,
                "polygon",
                format!("{} vertices (at least 3)", verts.len()),
            ));
        }
        let command = if inclusion {
            cmd::FENCE_POLYGON_VERTEX_INCLUSION
        } else {
            cmd::FENCE_POLYGON_VERTEX_EXCLUSION
        };
        for (k, v) in verts.iter().enumerate() {
            let c = coords(Some(v), 2, file, &loc, &format!("polygon[{k}]"))?;
            let mut it = item(items.len(), command, kind::FENCE, c[0], c[1], 0.0);
            it.param1 = verts.len() as f32;
            items.push(it);
        }
    }
    for (i, c) in array(gf, "circles", file, "geoFence")?.iter().enumerate() {
        let loc = format!("geoFence.circles[{i}]");
        let o = c
            .as_object()
            .ok_or_else(|| err(file, loc.clone(), "(circle)", "expected an object".into()))?;
        let inclusion = o.get("inclusion").and_then(|v| v.as_bool()).unwrap_or(true);
        let circle = o
            .get("circle")
            .and_then(|v| v.as_object())
            .ok_or_else(|| err(file, loc.clone(), "circle", "expected an object".into()))?;
        let centre = coords(circle.get("center"), 2, file, &loc, "circle.center")?;
        let r = circle
            .get("radius")
            .and_then(|v| v.as_f64())
            .unwrap_or(f64::NAN);
        if !(r.is_finite() && r >= 0.0) {
            return Err(err(
                file,
                loc,
                "circle.radius",
                "expected a number >= 0".into(),
            ));
        }
        let command = if inclusion {
            cmd::FENCE_CIRCLE_INCLUSION
        } else {
            cmd::FENCE_CIRCLE_EXCLUSION
        };
        let mut it = item(items.len(), command, kind::FENCE, centre[0], centre[1], 0.0);
        it.param1 = r as f32;
        items.push(it);
    }
    Ok(items)
}

/// The rally items of the plan's `"rallyPoints"` (empty when absent).
pub fn parse_rally(root: &Map<String, Value>, file: &str) -> Result<Vec<MissionItem>, FileError> {
    let Some(rp) = root.get("rallyPoints") else {
        return Ok(Vec::new());
    };
    let rp = rp.as_object().ok_or_else(|| {
        err(
            file,
            "top level".into(),
            "rallyPoints",
            "expected an object".into(),
        )
    })?;
    array(rp, "points", file, "rallyPoints")?
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let c = coords(Some(p), 3, file, "rallyPoints", &format!("points[{i}]"))?;
            Ok(item(i, cmd::RALLY_POINT, kind::RALLY, c[0], c[1], c[2]))
        })
        .collect()
}

/// `"geoFence"` of the fence items (polygons are runs of vertex items).
pub fn fence_json(items: &[MissionItem], home: Geodetic) -> Value {
    let ll = |it: &MissionItem| {
        let (lat, lon, _) = lat_lon_rel(it, home);
        [num(lat), num(lon)]
    };
    let mut polygons = Vec::new();
    let mut circles = Vec::new();
    let mut i = 0;
    while i < items.len() {
        let it = &items[i];
        match it.command {
            cmd::FENCE_POLYGON_VERTEX_INCLUSION | cmd::FENCE_POLYGON_VERTEX_EXCLUSION => {
                let n = (it.param1.max(1.0) as usize).min(items.len() - i);
                let verts: Vec<Value> = items[i..i + n]
                    .iter()
                    .map(|v| Value::Array(ll(v).to_vec()))
                    .collect();
                polygons.push(serde_json::json!({
                    "version": 1,
                    "inclusion": it.command == cmd::FENCE_POLYGON_VERTEX_INCLUSION,
                    "polygon": verts,
                }));
                i += n;
            }
            cmd::FENCE_CIRCLE_INCLUSION | cmd::FENCE_CIRCLE_EXCLUSION => {
                circles.push(serde_json::json!({
                    "version": 1,
                    "inclusion": it.command == cmd::FENCE_CIRCLE_INCLUSION,
                    "circle": {"center": ll(it), "radius": num(it.param1 as f64)},
                }));
                i += 1;
            }
            _ => i += 1,
        }
    }
    serde_json::json!({"version": 2, "polygons": polygons, "circles": circles})
}

/// `"rallyPoints"` of the rally items.
pub fn rally_json(items: &[MissionItem], home: Geodetic) -> Value {
    let points: Vec<Value> = items
        .iter()
        .map(|it| {
            let (lat, lon, alt) = lat_lon_rel(it, home);
            Value::Array(vec![num(lat), num(lon), num(alt)])
        })
        .collect();
    serde_json::json!({"version": 2, "points": points})
}

#[cfg(test)]
mod tests {
    use crate::mission::fence::{cmd, kind};
    use crate::mission::plan;

    /// A QGC plan as QGC 4 writes it: one inclusion polygon, one exclusion
    /// circle, two rally points.
    const PLAN: &str = r#"{"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
 "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15,
  "hoverSpeed": 5, "plannedHomePosition": [47.397742, 8.545594, 488], "items": []},
 "geoFence": {"version": 2, "circles": [{"version": 1, "inclusion": false,
   "circle": {"center": [47.3978, 8.5458], "radius": 12.5}}],
  "polygons": [{"version": 1, "inclusion": true, "polygon": [[47.3970, 8.5450],
   [47.3985, 8.5450], [47.3985, 8.5465], [47.3970, 8.5465]]}]},
 "rallyPoints": {"version": 2, "points": [[47.3976, 8.5453, 0], [47.3988, 8.5452, 15]]}}"#;

    #[test]
    fn qgc_fence_and_rally_sections_read_and_write_back() {
        let f = plan::parse(PLAN, "f.plan").unwrap();
        assert_eq!(f.fence.len(), 5);
        assert!(f.fence[..4]
            .iter()
            .all(|i| i.command == cmd::FENCE_POLYGON_VERTEX_INCLUSION && i.param1 == 4.0));
        assert_eq!(f.fence[4].command, cmd::FENCE_CIRCLE_EXCLUSION);
        assert_eq!(f.fence[4].param1, 12.5);
        assert!(f.fence.iter().all(|i| i.mission_type == kind::FENCE));
        assert_eq!(f.rally.len(), 2);
        assert_eq!((f.rally[1].x, f.rally[1].z), (473_988_000, 15.0));
        let back = plan::parse(&plan::to_string(&f), "g.plan").unwrap();
        assert_eq!(back, f);
        // A bad section names itself.
        let bad = PLAN.replace("\"radius\": 12.5", "\"radius\": -1");
        let e = plan::parse(&bad, "b.plan").unwrap_err().to_string();
        assert!(
            e.contains("geoFence.circles[0]") && e.contains("radius"),
            "{e}"
        );
    }
}
