//! Failure injection as PX4 SITL offers it (MAV_CMD_INJECT_FAILURE, gated
//! by `SYS_FAILURE_EN`): a failure unit, a failure type and an instance are
//! mapped onto the simulated world's fault parameters, which the plant and
//! the sensor models read (the autopilot never learns of them except
//! through what its sensors then deliver).
//!
//! | unit | ok | off | stuck | parameter |
//! |---|---|---|---|---|
//! | motor (instance 0 = all, 1..4) | yes | yes | – | `SIM_MOT_EFFn` 1 / 0 |
//! | GPS | yes | yes | – | `SIM_GPS_OFF` |
//! | gyro, accel, mag, baro | yes | yes | yes | `SIM_GYRO_FAIL`, `SIM_ACC_FAIL`, `SIM_MAG_FAIL`, `SIM_BARO_FAIL` |
//! | battery | yes | yes (reads empty) | – (wrong: reads half its charge) | `SIM_BAT_FAIL` 0 / 1 / 2 |
//! | RC signal | yes | yes (the radio delivers no MANUAL_CONTROL) | – | `SIM_RC_FAIL` |
//! | MAVLink signal | yes | yes (the link it came on goes deaf and mute) | – | [`Plan::link`] |
//!
//! As PX4 SITL's simulators: a battery that is off reads empty (its
//! failsafe lands), a wrong one misreports; an RC signal that is off makes
//! the RC-loss failsafe fire `COM_RC_LOSS_T` later; a MAVLink signal that is
//! off is the radio link failing, and the GCS link-loss failsafe fires
//! `COM_DL_LOSS_T` later. Everything else (garbage, slow, delayed,
//! intermittent, drift, the units a quadrotor here does not have) is refused
//! as unsupported with the reason. Sensor faults need the sensor models
//! (`SIM_SENSORS` 1). Pure: returns the parameter writes.

/// MAVLink FAILURE_UNIT values.
pub mod unit {
    pub const GYRO: u32 = 0;
    pub const ACCEL: u32 = 1;
    pub const MAG: u32 = 2;
    pub const BARO: u32 = 3;
    pub const GPS: u32 = 4;
    pub const BATTERY: u32 = 100;
    pub const MOTOR: u32 = 101;
    pub const RC_SIGNAL: u32 = 104;
    pub const MAVLINK_SIGNAL: u32 = 105;
}

/// MAVLink FAILURE_TYPE values.
pub mod kind {
    pub const OK: u32 = 0;
    pub const OFF: u32 = 1;
    pub const STUCK: u32 = 2;
    pub const WRONG: u32 = 4;
}

/// Number of motors of the quadrotor.
const MOTORS: u32 = 4;

/// What an injection does: parameter writes and the STATUSTEXT saying so.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub sets: Vec<(&'static str, f64)>,
    /// MAVLink signal: `Some(true)` silences the link the command came on,
    /// `Some(false)` restores it (the link layer does it; not a parameter,
    /// since it is one link's, not the world's).
    pub link: Option<bool>,
    pub text: String,
}

/// Why an injection is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refused {
    /// `SYS_FAILURE_EN` is 0 (MAV_RESULT_DENIED).
    #[error("failure injection denied: SYS_FAILURE_EN is 0")]
    Disabled,
    /// Not simulated (MAV_RESULT_UNSUPPORTED).
    #[error("failure injection unsupported: {0}")]
    Unsupported(String),
}

fn unit_name(u: u32) -> Option<&'static str> {
    Some(match u {
        unit::GYRO => "gyro",
        unit::ACCEL => "accel",
        unit::MAG => "mag",
        unit::BARO => "baro",
        unit::GPS => "GPS",
        unit::BATTERY => "battery",
        unit::MOTOR => "motor",
        unit::RC_SIGNAL => "RC signal",
        unit::MAVLINK_SIGNAL => "MAVLink signal",
        _ => return None,
    })
}

fn kind_name(k: u32) -> &'static str {
    match k {
        0 => "ok",
        1 => "off",
        2 => "stuck",
        3 => "garbage",
        4 => "wrong",
        5 => "slow",
        6 => "delayed",
        7 => "intermittent",
        8 => "drift",
        _ => "unknown",
    }
}

/// The parameter writes for `unit`, `kind` and `instance` (MAVLink values;
/// instance 0 = all, as PX4), given whether the sensor models run.
pub fn plan(unit: u32, kind: u32, instance: u32, sensors: bool) -> Result<Plan, Refused> {
    let Some(uname) = unit_name(unit) else {
        return Err(Refused::Unsupported(format!(
            "failure unit {unit} not simulated"
        )));
    };
    let kname = kind_name(kind);
    let unsupported = || Refused::Unsupported(format!("{uname} {kname} not simulated"));
    let sets: Vec<(&'static str, f64)> = match unit {
        unit::MOTOR => {
            let eff = match kind {
                kind::OK => 1.0,
                kind::OFF => 0.0,
                _ => return Err(unsupported()),
            };
            const EFF: [&str; 4] = [
                "SIM_MOT_EFF1",
                "SIM_MOT_EFF2",
                "SIM_MOT_EFF3",
                "SIM_MOT_EFF4",
            ];
            match instance {
                0 => EFF.iter().map(|n| (*n, eff)).collect(),
                1..=MOTORS => vec![(EFF[instance as usize - 1], eff)],
                _ => {
                    return Err(Refused::Unsupported(format!(
                        "motor {instance}: the quadrotor has motors 1 to {MOTORS}"
                    )))
                }
            }
        }
        unit::GPS | unit::GYRO | unit::ACCEL | unit::MAG | unit::BARO => {
            if instance > 1 {
                return Err(Refused::Unsupported(format!(
                    "{uname} {instance}: the vehicle has one"
                )));
            }
            if !sensors {
                return Err(Refused::Unsupported(format!(
                    "{uname} faults need the sensor models (SIM_SENSORS 1)"
                )));
            }
            let name = match unit {
                unit::GPS => "SIM_GPS_OFF",
                unit::GYRO => "SIM_GYRO_FAIL",
                unit::ACCEL => "SIM_ACC_FAIL",
                unit::MAG => "SIM_MAG_FAIL",
                _ => "SIM_BARO_FAIL",
            };
            let v = match kind {
                kind::OK => 0.0,
                kind::OFF => 1.0,
                kind::STUCK if unit != unit::GPS => 2.0,
                _ => return Err(unsupported()),
            };
            vec![(name, v)]
        }
        unit::BATTERY | unit::RC_SIGNAL => {
            if instance > 1 {
                return Err(Refused::Unsupported(format!(
                    "{uname} {instance}: the vehicle has one"
                )));
            }
            let v = match (unit, kind) {
                (_, kind::OK) => 0.0,
                (_, kind::OFF) => 1.0,
                (unit::BATTERY, kind::WRONG) => 2.0,
                _ => return Err(unsupported()),
            };
            let name = if unit == unit::BATTERY {
                "SIM_BAT_FAIL"
            } else {
                "SIM_RC_FAIL"
            };
            vec![(name, v)]
        }
        unit::MAVLINK_SIGNAL => match kind {
            kind::OK | kind::OFF => Vec::new(),
            _ => return Err(unsupported()),
        },
        _ => return Err(unsupported()),
    };
    let link = (unit == unit::MAVLINK_SIGNAL).then_some(kind == kind::OFF);
    let which = if unit == unit::MOTOR && instance > 0 {
        format!("{uname} {instance}")
    } else {
        uname.to_string()
    };
    let text = if kind == kind::OK {
        format!("Failure injection: {which} back to ok")
    } else {
        format!("Failure injected: {which} {kname}")
    };
    Ok(Plan { sets, link, text })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn supported_units_map_onto_the_world_parameters() {
        let p = plan(unit::GPS, kind::OFF, 0, true).unwrap();
        assert_eq!(p.sets, vec![("SIM_GPS_OFF", 1.0)]);
        assert_eq!(p.text, "Failure injected: GPS off");
        assert_eq!(
            plan(unit::GPS, kind::OK, 0, true).unwrap().sets,
            vec![("SIM_GPS_OFF", 0.0)]
        );
        let m = plan(unit::MOTOR, kind::OFF, 2, false).unwrap();
        assert_eq!(m.sets, vec![("SIM_MOT_EFF2", 0.0)]);
        assert_eq!(m.text, "Failure injected: motor 2 off");
        assert_eq!(plan(unit::MOTOR, kind::OK, 0, false).unwrap().sets.len(), 4);
        assert_eq!(
            plan(unit::GYRO, kind::STUCK, 0, true).unwrap().sets,
            vec![("SIM_GYRO_FAIL", 2.0)]
        );
        assert_eq!(
            plan(unit::BARO, kind::OFF, 1, true).unwrap().sets,
            vec![("SIM_BARO_FAIL", 1.0)]
        );
        // Battery, RC and MAVLink signal need no sensor models.
        assert_eq!(
            plan(unit::BATTERY, kind::OFF, 0, false).unwrap().sets,
            vec![("SIM_BAT_FAIL", 1.0)]
        );
        let w = plan(unit::BATTERY, kind::WRONG, 0, false).unwrap();
        assert_eq!(w.sets, vec![("SIM_BAT_FAIL", 2.0)]);
        assert_eq!(w.text, "Failure injected: battery wrong");
        assert_eq!(
            plan(unit::RC_SIGNAL, kind::OFF, 0, false).unwrap().sets,
            vec![("SIM_RC_FAIL", 1.0)]
        );
        assert_eq!(
            plan(unit::RC_SIGNAL, kind::OK, 0, false).unwrap().sets,
            vec![("SIM_RC_FAIL", 0.0)]
        );
        let l = plan(unit::MAVLINK_SIGNAL, kind::OFF, 0, false).unwrap();
        assert_eq!((l.sets.len(), l.link), (0, Some(true)));
        assert_eq!(
            plan(unit::MAVLINK_SIGNAL, kind::OK, 0, false).unwrap().link,
            Some(false)
        );
        assert_eq!(plan(unit::GPS, kind::OFF, 0, true).unwrap().link, None);
    }

    #[test]
    fn unsupported_combinations_say_why() {
        for (u, k, i, s) in [
            (unit::GPS, kind::STUCK, 0, true),
            (unit::MOTOR, 5, 1, true),
            (unit::MOTOR, kind::OFF, 5, true),
            (unit::BATTERY, kind::STUCK, 0, true),
            (unit::BATTERY, kind::OFF, 2, true),
            (unit::RC_SIGNAL, kind::WRONG, 0, true),
            (unit::MAVLINK_SIGNAL, kind::STUCK, 0, true),
            (unit::MAG, kind::OFF, 0, false),
            (unit::MAG, kind::OFF, 2, true),
            (8, kind::OFF, 0, true),
        ] {
            match plan(u, k, i, s) {
                Err(Refused::Unsupported(why)) => assert!(!why.is_empty()),
                other => panic!("{u} {k} {i}: {other:?}"),
            }
        }
    }
}
