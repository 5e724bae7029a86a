//! QGroundControl `.plan` files (JSON): reader and writer.
//!
//! Layout (QGC's `PlanMasterController` / `MissionController`, see
//! MAVLINK.md §7): `{"fileType": "Plan", "version": 1, "mission": {"version":
//! 2, "firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed",
//! "plannedHomePosition": [lat, lon, amsl], "items": [...]}, "geoFence",
//! "rallyPoints"}`. A `SimpleItem` carries `command`, `frame`,
//! `autoContinue`, `doJumpId` and `params` = [p1, p2, p3, p4, lat, lon, alt]
//! with NaN written as `null`. A `ComplexItem` (survey, corridor scan,
//! structure scan) is expanded from the simple items QGC stores in its
//! `TransectStyleComplexItem.Items`; one without them is refused.
//!
//! DO_JUMP's p1 in a `.plan` is the target's `doJumpId`, not its sequence
//! number: the reader maps it to the seq, the writer back (doJumpId = seq + 1).
//! Items are numbered from 0 in file order (home is not an item).

use serde_json::{Map, Number, Value};

use super::{cmd, FileError, MissionFile, MissionItem};
use crate::math::geo::Geodetic;

/// Parses `.plan` text; `file` names the file in errors.
pub fn parse(text: &str, file: &str) -> Result<MissionFile, FileError> {
    let root: Value = serde_json::from_str(text).map_err(|e| FileError::Syntax {
        file: file.to_string(),
        line: e.line(),
        column: e.column(),
        msg: e.to_string(),
    })?;
    let field = |location: &str, item: Option<usize>, name: &str, msg: String| FileError::Field {
        file: file.to_string(),
        location: location.to_string(),
        item,
        field: name.to_string(),
        msg,
    };
    let root = root.as_object().ok_or_else(|| {
        field(
            "top level",
            None,
            "(document)",
            "expected a JSON object".into(),
        )
    })?;
    match root.get("fileType") {
        Some(Value::String(s)) if s == "Plan" => {}
        Some(v) => {
            return Err(field(
                "top level",
                None,
                "fileType",
                format!("expected \"Plan\", found {}", show(v)),
            ))
        }
        None => {
            return Err(field(
                "top level",
                None,
                "fileType",
                "missing (expected \"Plan\")".into(),
            ))
        }
    }
    let mission = get_object(root, "mission", "top level", None, file)?;
    let home = get_home(mission, file)?;
    let items_v = match mission.get("items") {
        Some(Value::Array(a)) => a,
        Some(v) => {
            return Err(field(
                "mission",
                None,
                "items",
                format!("expected an array, found {}", show(v)),
            ))
        }
        None => return Err(field("mission", None, "items", "missing".into())),
    };

    // Expand complex items, keeping each simple item's origin for errors.
    let mut simple: Vec<(String, usize, &Map<String, Value>)> = Vec::new();
    for (i, v) in items_v.iter().enumerate() {
        let loc = format!("mission.items[{i}]");
        let obj = v.as_object().ok_or_else(|| {
            field(
                &loc,
                Some(i),
                "(item)",
                format!("expected an object, found {}", show(v)),
            )
        })?;
        let kind = match obj.get("type") {
            Some(Value::String(s)) => s.as_str(),
            Some(v) => {
                return Err(field(
                    &loc,
                    Some(i),
                    "type",
                    format!("expected a string, found {}", show(v)),
                ))
            }
            None => {
                return Err(field(
                    &loc,
                    Some(i),
                    "type",
                    "missing (expected \"SimpleItem\" or \"ComplexItem\")".into(),
                ))
            }
        };
        match kind {
            "SimpleItem" => simple.push((loc, i, obj)),
            "ComplexItem" => {
                let what = obj
                    .get("complexItemType")
                    .and_then(|v| v.as_str())
                    .unwrap_or("unknown");
                let inner = obj
                    .get("TransectStyleComplexItem")
                    .and_then(|t| t.get("Items"))
                    .and_then(|t| t.as_array());
                let Some(inner) = inner else {
                    return Err(field(
                        &loc,
                        Some(i),
                        "TransectStyleComplexItem.Items",
                        format!("complex item '{what}' has no pre-computed items to expand (save the plan from QGC with the survey computed, or convert it to waypoints)"),
                    ));
                };
                for (k, v) in inner.iter().enumerate() {
                    let l = format!("{loc}.TransectStyleComplexItem.Items[{k}]");
                    let o = v.as_object().ok_or_else(|| {
                        field(
                            &l,
                            Some(i),
                            "(item)",
                            format!("expected an object, found {}", show(v)),
                        )
                    })?;
                    simple.push((l, i, o));
                }
            }
            other => {
                return Err(field(
                    &loc,
                    Some(i),
                    "type",
                    format!("expected \"SimpleItem\" or \"ComplexItem\", found \"{other}\""),
                ))
            }
        }
    }

    let mut items = Vec::with_capacity(simple.len());
    let mut jump_ids: Vec<(i64, u16)> = Vec::new();
    for (seq, (loc, i, obj)) in simple.iter().enumerate() {
        let seq = u16::try_from(seq)
            .map_err(|_| field(loc, Some(*i), "(item)", "more than 65535 items".into()))?;
        let command = get_uint(obj, "command", loc, *i, file, u16::MAX as u64)? as u16;
        let frame = get_uint(obj, "frame", loc, *i, file, u8::MAX as u64)? as u8;
        let autocontinue = match obj.get("autoContinue") {
            None => true,
            Some(Value::Bool(b)) => *b,
            Some(v) => {
                return Err(field(
                    loc,
                    Some(*i),
                    "autoContinue",
                    format!("expected true or false, found {}", show(v)),
                ))
            }
        };
        if let Some(v) = obj.get("doJumpId") {
            let id = v.as_i64().ok_or_else(|| {
                field(
                    loc,
                    Some(*i),
                    "doJumpId",
                    format!("expected an integer, found {}", show(v)),
                )
            })?;
            jump_ids.push((id, seq));
        }
        let params = match obj.get("params") {
            Some(Value::Array(a)) if a.len() == 7 => a,
            Some(Value::Array(a)) => {
                return Err(field(
                    loc,
                    Some(*i),
                    "params",
                    format!(
                        "expected 7 values [p1, p2, p3, p4, lat, lon, alt], found {}",
                        a.len()
                    ),
                ))
            }
            Some(v) => {
                return Err(field(
                    loc,
                    Some(*i),
                    "params",
                    format!("expected an array of 7 numbers or null, found {}", show(v)),
                ))
            }
            None => return Err(field(loc, Some(*i), "params", "missing".into())),
        };
        let mut p = [f64::NAN; 7];
        for (k, v) in params.iter().enumerate() {
            p[k] = match v {
                Value::Null => f64::NAN,
                Value::Number(n) => n.as_f64().unwrap_or(f64::NAN),
                other => {
                    return Err(field(
                        loc,
                        Some(*i),
                        &format!("params[{k}]"),
                        format!("expected a number or null, found {}", show(other)),
                    ))
                }
            };
        }
        let mut it = MissionItem::new(seq, frame, command);
        it.autocontinue = autocontinue as u8;
        it.current = (seq == 0) as u8;
        it.param1 = p[0] as f32;
        it.param2 = p[1] as f32;
        it.param3 = p[2] as f32;
        it.param4 = p[3] as f32;
        it.x = MissionItem::encode_coord(frame, p[4]);
        it.y = MissionItem::encode_coord(frame, p[5]);
        it.z = p[6] as f32;
        items.push((loc.clone(), *i, it));
    }
    // DO_JUMP targets: doJumpId → seq.
    for (loc, i, it) in items.iter_mut() {
        if it.command == cmd::DO_JUMP {
            let id = it.param1 as i64;
            let Some((_, seq)) = jump_ids.iter().find(|(j, _)| *j == id) else {
                return Err(field(
                    loc,
                    Some(*i),
                    "params[0]",
                    format!("DO_JUMP target doJumpId {id} is not an item of this plan"),
                ));
            };
            it.param1 = *seq as f32;
        }
    }
    Ok(MissionFile {
        home,
        items: items.into_iter().map(|(_, _, it)| it).collect(),
        fence: super::plan_fence::parse_fence(root, file)?,
        rally: super::plan_fence::parse_rally(root, file)?,
    })
}

fn show(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(_) => "a boolean".into(),
        Value::Number(n) => format!("the number {n}"),
        Value::String(s) => format!("the string \"{s}\""),
        Value::Array(_) => "an array".into(),
        Value::Object(_) => "an object".into(),
    }
}

fn get_object<'a>(
    obj: &'a Map<String, Value>,
    name: &str,
    location: &str,
    item: Option<usize>,
    file: &str,
) -> Result<&'a Map<String, Value>, FileError> {
    let err = |msg: String| FileError::Field {
        file: file.to_string(),
        location: location.to_string(),
        item,
        field: name.to_string(),
        msg,
    };
    match obj.get(name) {
        Some(Value::Object(o)) => Ok(o),
        Some(v) => Err(err(format!("expected an object, found {}", show(v)))),
        None => Err(err("missing".into())),
    }
}

fn get_uint(
    obj: &Map<String, Value>,
    name: &str,
    location: &str,
    item: usize,
    file: &str,
    max: u64,
) -> Result<u64, FileError> {
    let err = |msg: String| FileError::Field {
        file: file.to_string(),
        location: location.to_string(),
        item: Some(item),
        field: name.to_string(),
        msg,
    };
    match obj.get(name) {
        Some(v) => match v.as_u64() {
            Some(n) if n <= max => Ok(n),
            _ => Err(err(format!(
                "expected an integer 0..={max}, found {}",
                show(v)
            ))),
        },
        None => Err(err("missing".into())),
    }
}

fn get_home(mission: &Map<String, Value>, file: &str) -> Result<Geodetic, FileError> {
    let err = |msg: String| FileError::Field {
        file: file.to_string(),
        location: "mission".to_string(),
        item: None,
        field: "plannedHomePosition".to_string(),
        msg,
    };
    let a = match mission.get("plannedHomePosition") {
        Some(Value::Array(a)) => a,
        Some(v) => return Err(err(format!("expected [lat, lon, alt], found {}", show(v)))),
        None => return Err(err("missing (expected [lat, lon, alt AMSL])".into())),
    };
    let nums: Vec<f64> = a.iter().filter_map(|v| v.as_f64()).collect();
    if a.len() != 3 || nums.len() != 3 {
        return Err(err("expected three numbers [lat, lon, alt AMSL]".into()));
    }
    let g = Geodetic::new(nums[0], nums[1], nums[2]);
    if !g.is_valid() {
        return Err(err(format!("latitude/longitude out of range: {nums:?}")));
    }
    Ok(g)
}

/// A JSON number for an f32 parameter: its shortest decimal form (0.4, not
/// 0.4000000059604645), null for NaN.
fn num_f32(v: f32) -> Value {
    if !v.is_finite() {
        return Value::Null;
    }
    let shortest: f64 = format!("{v}").parse().unwrap_or(v as f64);
    Number::from_f64(shortest).map_or(Value::Null, Value::Number)
}

fn num_f64(v: f64) -> Value {
    Number::from_f64(v).map_or(Value::Null, Value::Number)
}

/// The `.plan` text of a mission (QGC's layout, PX4 firmware type, pretty
/// printed).
pub fn to_string(m: &MissionFile) -> String {
    let items: Vec<Value> = m
        .items
        .iter()
        .map(|it| {
            let p1 = if it.command == cmd::DO_JUMP {
                // seq → doJumpId.
                it.param1 + 1.0
            } else {
                it.param1
            };
            let frame_rel = matches!(
                it.frame,
                super::frame::GLOBAL_RELATIVE_ALT | super::frame::GLOBAL_RELATIVE_ALT_INT
            );
            let mut o = Map::new();
            o.insert("autoContinue".into(), Value::Bool(it.autocontinue != 0));
            o.insert("command".into(), Value::from(it.command));
            o.insert("doJumpId".into(), Value::from(it.seq as u32 + 1));
            o.insert("frame".into(), Value::from(it.frame));
            o.insert(
                "params".into(),
                Value::Array(vec![
                    num_f32(p1),
                    num_f32(it.param2),
                    num_f32(it.param3),
                    num_f32(it.param4),
                    num_f64(it.x_f64()),
                    num_f64(it.y_f64()),
                    num_f32(it.z),
                ]),
            );
            o.insert("type".into(), Value::from("SimpleItem"));
            if MissionItem::is_global_frame(it.frame) {
                // QGC's altitude mode: 1 relative, 2 AMSL.
                o.insert(
                    "AltitudeMode".into(),
                    Value::from(if frame_rel { 1 } else { 2 }),
                );
                o.insert("Altitude".into(), num_f32(it.z));
                o.insert("AMSLAltAboveTerrain".into(), Value::Null);
            }
            Value::Object(o)
        })
        .collect();
    let doc = serde_json::json!({
        "fileType": "Plan",
        "version": 1,
        "groundStation": "QGroundControl",
        "mission": {
            "version": 2,
            "firmwareType": 12,
            "vehicleType": 2,
            "cruiseSpeed": 15,
            "hoverSpeed": 5,
            "globalPlanAltitudeMode": 1,
            "plannedHomePosition": [num_f64(m.home.lat_deg), num_f64(m.home.lon_deg), num_f64(m.home.alt_m)],
            "items": items,
        },
        "geoFence": super::plan_fence::fence_json(&m.fence, m.home),
        "rallyPoints": super::plan_fence::rally_json(&m.rally, m.home),
    });
    let mut s = serde_json::to_string_pretty(&doc).expect("a JSON value serialises");
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::frame;

    const GOOD: &str = r#"{"fileType":"Plan","version":1,"groundStation":"QGroundControl",
 "mission":{"version":2,"firmwareType":12,"vehicleType":2,"cruiseSpeed":15,"hoverSpeed":5,
   "plannedHomePosition":[46.5191,6.5668,400],
   "items":[
     {"type":"SimpleItem","command":22,"frame":3,"autoContinue":true,"doJumpId":1,"params":[0,0,0,null,46.5191,6.5668,5]},
     {"type":"SimpleItem","command":178,"frame":2,"autoContinue":true,"doJumpId":2,"params":[1,0.4,-1,0,0,0,0]},
     {"type":"ComplexItem","complexItemType":"survey","TransectStyleComplexItem":{"Items":[
        {"type":"SimpleItem","command":16,"frame":3,"autoContinue":true,"doJumpId":3,"params":[0,0,0,null,46.5192,6.5668,5]},
        {"type":"SimpleItem","command":16,"frame":3,"autoContinue":true,"doJumpId":4,"params":[0,0,0,null,46.5192,6.5669,5]}]}},
     {"type":"SimpleItem","command":177,"frame":2,"autoContinue":true,"doJumpId":5,"params":[3,1,0,0,0,0,0]},
     {"type":"SimpleItem","command":20,"frame":2,"autoContinue":true,"doJumpId":6,"params":[0,0,0,0,0,0,0]}]},
 "geoFence":{"version":2,"polygons":[],"circles":[]},"rallyPoints":{"version":2,"points":[]}}"#;

    #[test]
    fn reads_simple_and_complex_items_and_maps_jump_ids() {
        let m = parse(GOOD, "good.plan").unwrap();
        assert_eq!(m.home, Geodetic::new(46.5191, 6.5668, 400.0));
        assert_eq!(m.items.len(), 6);
        assert_eq!(m.items[0].command, 22);
        assert!(m.items[0].param4.is_nan());
        assert_eq!(m.items[0].x, 465_191_000);
        assert_eq!(m.items[1].param2, 0.4);
        assert_eq!(m.items[3].y, 65_669_000);
        // doJumpId 3 is the first survey item, seq 2.
        assert_eq!((m.items[4].command, m.items[4].param1), (177, 2.0));
        assert_eq!(
            m.items.iter().map(|i| i.seq).collect::<Vec<_>>(),
            vec![0, 1, 2, 3, 4, 5]
        );
        assert_eq!(m.items[0].current, 1);
        assert!(m.validate("good.plan").is_ok());
    }

    #[test]
    fn round_trip_is_exact() {
        let m = parse(GOOD, "good.plan").unwrap();
        let text = to_string(&m);
        let back = parse(&text, "written.plan").unwrap();
        assert_eq!(format!("{m:?}"), format!("{back:?}"));
        // NaN is written as null, floats in their short form.
        assert!(text.contains("null") && text.contains("0.4") && !text.contains("0.400000"));
    }

    fn err(text: &str) -> FileError {
        parse(text, "bad.plan").unwrap_err()
    }

    #[test]
    fn bad_files_name_the_file_item_and_field() {
        let e = err(&GOOD.replace(r#""command":178,"#, ""));
        let FileError::Field { item, field, .. } = &e else {
            panic!("{e}")
        };
        assert_eq!((*item, field.as_str()), (Some(1), "command"));
        assert!(
            e.to_string()
                .starts_with("bad.plan: mission.items[1]: field 'command'"),
            "{e}"
        );

        let e = err(&GOOD.replace(r#""command":178"#, r#""command":"178""#));
        assert!(
            e.to_string()
                .contains("field 'command': expected an integer"),
            "{e}"
        );

        let e = err(&GOOD.replace("[1,0.4,-1,0,0,0,0]", "[1,\"fast\",-1,0,0,0,0]"));
        assert!(
            e.to_string()
                .contains("mission.items[1]: field 'params[1]'"),
            "{e}"
        );

        let e = err(&GOOD.replace("[1,0.4,-1,0,0,0,0]", "[1,0.4]"));
        assert!(
            e.to_string().contains("field 'params': expected 7 values"),
            "{e}"
        );

        let e = err(&GOOD.replace(r#""plannedHomePosition":[46.5191,6.5668,400],"#, ""));
        assert!(
            e.to_string()
                .contains("field 'plannedHomePosition': missing"),
            "{e}"
        );

        let e = err(&GOOD.replace(
            r#""params":[0,0,0,null,46.5192,6.5669,5]"#,
            r#""params":[0,0,0,null,46.5192,true,5]"#,
        ));
        assert!(
            e.to_string()
                .contains("mission.items[2].TransectStyleComplexItem.Items[1]: field 'params[5]'"),
            "{e}"
        );

        let e = err(&GOOD.replace(r#""TransectStyleComplexItem""#, r#""Other""#));
        assert!(e.to_string().contains("complex item 'survey'"), "{e}");

        let e = err(&GOOD.replace(r#""Plan""#, r#""Fence""#));
        assert!(e.to_string().contains("field 'fileType'"), "{e}");

        let e = err(&GOOD.replace("[3,1,0,0,0,0,0]", "[9,1,0,0,0,0,0]"));
        assert!(e.to_string().contains("doJumpId 9"), "{e}");

        let e = err("{\"fileType\": ");
        assert!(matches!(e, FileError::Syntax { line: 1, .. }), "{e}");
        assert!(e.to_string().starts_with("bad.plan: line 1"), "{e}");
    }

    #[test]
    fn local_frame_items_keep_metres() {
        let mut it = MissionItem::new(0, frame::LOCAL_NED, cmd::NAV_WAYPOINT);
        it.x = MissionItem::encode_coord(frame::LOCAL_NED, 1.5);
        it.y = MissionItem::encode_coord(frame::LOCAL_NED, -2.0);
        it.z = -3.0;
        let m = MissionFile::new(Geodetic::new(46.5191, 6.5668, 400.0), vec![it]);
        let back = parse(&to_string(&m), "x.plan").unwrap();
        assert_eq!(back.items[0].x, 15_000);
        assert_eq!(back.items[0].y, -20_000);
    }
}
