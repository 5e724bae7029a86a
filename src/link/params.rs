//! Parameter protocol over the one table of `params::table`.
//!
//! - PARAM_REQUEST_LIST: every parameter to the requester, `param_index` =
//!   table position, `param_count` = table length.
//! - PARAM_REQUEST_READ: by index (≥ 0) or by name (index −1).
//! - PARAM_SET: applied live ([`crate::flight::Vehicle::set_param`]) and echoed to everyone
//!   with the declared type and a bit-identical value.
//!
//! To a requester whose frames go missing ([`super::LossMeter`]) answers
//! are sent more than once ([`copies`]): the list twice over (each pass in
//! index order) and a read's PARAM_VALUE 2 or 3 times. A client tolerates
//! the copies: MAVSDK's get-all overwrites a parameter it already has
//! (`AddNewParamResult::AlreadyExists` falls through to Ok) and its single
//! get ends on the first copy (later ones find no work and are dropped);
//! QGC's ParameterManager updates the value it has. What the copies buy:
//! at 25 % loss each way a read by index fails with 1 − 0.75 (1 − 0.25ᵏ),
//! 0.44 for one copy, 0.26 for three, and a client that gives up after 5
//! reads (MAVSDK's per-parameter gets, QGC's index reads) loses a given
//! parameter with 1.6 % vs 0.12 %; the second pass of the list leaves
//! 1 in 16 parameters for the reads rather than 1 in 4.
//!
//! Encoding is bytewise (AUTOPILOT_VERSION says PARAM_ENCODE_BYTEWISE):
//! floats are REAL32, integers INT32 whose bits sit in the float field.
//! A PARAM_SET of an integer sent as REAL32 (pymavlink's default) is read
//! as a C-cast value. Refusals: PARAM_ERROR (MAVSDK and QGC understand it),
//! then the unchanged value echoed for older clients, and a STATUSTEXT.

use mavlink::dialects::common::{
    MavMessage, MavParamError, MavParamType, MavSeverity, PARAM_ERROR_DATA,
    PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, PARAM_VALUE_DATA,
};

use super::{Ctx, Dest, Link, Sender};
use crate::flight::SetParamError;
use crate::params::{ParamDef, ParamError, ParamType, Params, PARAMS};

/// The wire form of a value: (param_value, param_type).
pub fn to_wire(def: &ParamDef, value: f64) -> (f32, MavParamType) {
    match def.kind {
        ParamType::Float => (value as f32, MavParamType::MAV_PARAM_TYPE_REAL32),
        ParamType::Int => (
            f32::from_bits(value as i32 as u32),
            MavParamType::MAV_PARAM_TYPE_INT32,
        ),
    }
}

/// The value a PARAM_SET means, given the parameter's declared type.
pub fn from_wire(def: &ParamDef, value: f32, kind: MavParamType) -> Result<f64, String> {
    use MavParamType::*;
    let bits = value.to_bits();
    let v = match kind {
        MAV_PARAM_TYPE_REAL32 => value as f64,
        MAV_PARAM_TYPE_INT32 => bits as i32 as f64,
        MAV_PARAM_TYPE_UINT32 => bits as f64,
        MAV_PARAM_TYPE_INT16 => bits as u16 as i16 as f64,
        MAV_PARAM_TYPE_UINT16 => (bits & 0xFFFF) as f64,
        MAV_PARAM_TYPE_INT8 => bits as u8 as i8 as f64,
        MAV_PARAM_TYPE_UINT8 => (bits & 0xFF) as f64,
        other => return Err(format!("{}: type {other:?} not supported", def.name)),
    };
    Ok(v)
}

fn name_of(id: &mavlink::types::CharArray<16>) -> Option<&str> {
    id.to_str().ok()
}

fn value_msg(p: &Params, index: usize) -> Option<MavMessage> {
    let def = PARAMS.get(index)?;
    let (value, kind) = to_wire(def, p.get_index(index)?);
    Some(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value: value,
        param_count: p.count() as u16,
        param_index: index as u16,
        param_id: def.name.into(),
        param_type: kind,
    }))
}

fn error_msg(s: &Sender, id: &str, index: i16, error: MavParamError) -> MavMessage {
    MavMessage::PARAM_ERROR(PARAM_ERROR_DATA {
        param_index: index,
        target_system: s.sysid,
        target_component: s.compid,
        param_id: id.into(),
        error,
    })
}

/// Estimated loss at or above which a read is answered three times.
const HIGH_LOSS: f64 = 0.15;

/// How many times an answer goes to `s`: (list passes, copies of a read).
fn copies(link: &Link, s: &Sender) -> (usize, usize) {
    if !link.loss.lossy(s) {
        (1, 1)
    } else if link.loss.loss(s) >= HIGH_LOSS {
        (2, 3)
    } else {
        (2, 2)
    }
}

pub fn handle_param_request_list(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    _m: &PARAM_REQUEST_LIST_DATA,
) {
    for _ in 0..copies(link, s).0 {
        for i in 0..ctx.vehicle.params().count() {
            if let Some(m) = value_msg(ctx.vehicle.params(), i) {
                ctx.reply(s, m);
            }
        }
    }
}

pub fn handle_param_request_read(
    link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &PARAM_REQUEST_READ_DATA,
) {
    let name = name_of(&m.param_id).unwrap_or("");
    let index = if m.param_index >= 0 {
        Some(m.param_index as usize).filter(|i| *i < PARAMS.len())
    } else {
        Params::index_of(name)
    };
    match index.and_then(|i| value_msg(ctx.vehicle.params(), i)) {
        Some(v) => {
            for _ in 1..copies(link, s).1 {
                ctx.reply(s, v.clone());
            }
            ctx.reply(s, v);
        }
        None => ctx.reply(
            s,
            error_msg(
                s,
                name,
                m.param_index,
                MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
            ),
        ),
    }
}

pub fn handle_param_set(link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &PARAM_SET_DATA) {
    let name = name_of(&m.param_id).unwrap_or("").to_string();
    let Some(index) = Params::index_of(&name) else {
        ctx.reply(
            s,
            error_msg(s, &name, -1, MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST),
        );
        let text = format!("param {name}: unknown");
        link.statustext(ctx, MavSeverity::MAV_SEVERITY_WARNING, &text);
        return;
    };
    let def = &PARAMS[index];
    let result = from_wire(def, m.param_value, m.param_type)
        .map_err(|e| (MavParamError::MAV_PARAM_ERROR_TYPE_UNSUPPORTED, e))
        .and_then(|v| {
            ctx.vehicle.set_param(&name, v).map_err(|e| {
                let code = match e {
                    SetParamError::StartUpOnly { .. } => MavParamError::MAV_PARAM_ERROR_READ_ONLY,
                    SetParamError::Invalid(ParamError::Unknown(_)) => {
                        MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST
                    }
                    SetParamError::Invalid(_) | SetParamError::Design(_) => {
                        MavParamError::MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
                    }
                };
                (code, e.to_string())
            })
        });
    match result {
        Ok(()) => {
            let v = ctx.vehicle.params().get(&name);
            tracing::info!("param {name} = {v}");
            link.changed.params.push((index, v));
            if let Some(v) = value_msg(ctx.vehicle.params(), index) {
                ctx.send(Dest::All, v);
            }
        }
        Err((code, why)) => {
            tracing::info!("param {name} refused: {why}");
            ctx.reply(s, error_msg(s, &name, index as i16, code));
            if let Some(v) = value_msg(ctx.vehicle.params(), index) {
                ctx.reply(s, v);
            }
            link.statustext(ctx, MavSeverity::MAV_SEVERITY_WARNING, &why);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bytewise_round_trip() {
        let sysid = Params::def("MAV_SYS_ID").unwrap();
        let (w, t) = to_wire(sysid, 1.0);
        assert_eq!(t, MavParamType::MAV_PARAM_TYPE_INT32);
        assert_eq!(w.to_bits(), 1, "1.4e-45 on the wire, as MAVSDK sends it");
        assert_eq!(from_wire(sysid, w, t).unwrap(), 1.0);
        // C-cast from pymavlink's default REAL32.
        assert_eq!(
            from_wire(sysid, 7.0, MavParamType::MAV_PARAM_TYPE_REAL32).unwrap(),
            7.0
        );
        let alt = Params::def("MIS_TAKEOFF_ALT").unwrap();
        let (w, t) = to_wire(alt, 2.5);
        assert_eq!((w, t), (2.5, MavParamType::MAV_PARAM_TYPE_REAL32));
        assert!(from_wire(alt, 1.0, MavParamType::MAV_PARAM_TYPE_REAL64).is_err());
    }
}
