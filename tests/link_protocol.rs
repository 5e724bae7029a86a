//! MAVLink protocol over loopback UDP: connect, heartbeat, refusals,
//! parameters, message intervals, several peers at once.

#![allow(deprecated)] // PING and SET_MODE are what clients still send

use crate::common;

use std::time::{Duration, Instant};

use common::*;
use mavlink::dialects::common::*;
use quadsitl::daemon::clock;

#[test]
fn connect_and_heartbeat_rate_on_the_wall_clock() {
    // Speed 5 must not change the heartbeat rate (wall clock, 1 Hz).
    let (_h, addr) = start(5.0);
    let mut c = Client::new(addr);
    let hb = c.heartbeat_of_vehicle();
    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert!(hb
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED));
    assert!(!hb
        .base_mode
        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    assert_eq!(hb.custom_mode, 4 << 16 | 3 << 24, "AUTO.LOITER");
    assert_eq!(hb.system_status, MavState::MAV_STATE_STANDBY);
    let t0 = Instant::now();
    let msgs = c.pump(Duration::from_millis(4500));
    let beats = c.arrivals(t0, |m| matches!(m, MavMessage::HEARTBEAT(_)));
    assert_period(&beats, Duration::from_secs(1), "HEARTBEAT at --speed 5");
    // Streams flow, with the sender's identity sysid 1 / compid 1.
    assert!(msgs.iter().any(|m| matches!(m, MavMessage::ATTITUDE(_))));
    assert!(msgs
        .iter()
        .any(|m| matches!(m, MavMessage::HOME_POSITION(_))));
    assert!(c
        .log
        .iter()
        .all(|(_, h, _)| h.system_id == 1 && h.component_id == 1));
    // The newest: the first ones may predate the estimator's convergence.
    let sys = msgs.iter().rev().find_map(|m| match m {
        MavMessage::SYS_STATUS(s) => Some(s.clone()),
        _ => None,
    });
    let sys = sys.expect("SYS_STATUS");
    assert!(sys.onboard_control_sensors_health.contains(
        MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
    ));
}

#[test]
fn every_refusal_path_answers_with_a_reason() {
    let (_h, addr) = start(5.0);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    // Land on the ground: DENIED and a STATUSTEXT that says why.
    let a = c.command_long(
        MavCmd::MAV_CMD_NAV_LAND,
        [0.0, 0.0, 0.0, NAN, NAN, NAN, NAN],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
    assert_eq!((a.target_system, a.target_component), (255, 190));
    let why = c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap_or("").to_string()),
        _ => None,
    });
    assert_eq!(why.as_deref(), Some("land denied: not flying"));
    // A command in the dialect that is not implemented: UNSUPPORTED.
    let a = c.command_long(
        MavCmd::MAV_CMD_DO_SET_SERVO,
        [1.0, 1500.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_UNSUPPORTED);
    // A command id outside the dialect (31337): still an UNSUPPORTED ACK.
    let mut raw = mavlink::MAVLinkV2MessageRaw::new();
    let cl = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        target_system: 1,
        target_component: 1,
        param1: 1.0,
        ..Default::default()
    });
    raw.serialize_message(
        mavlink::MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        },
        &cl,
    );
    let hl = raw.header().len();
    let plen = raw.payload_length() as usize;
    let b = raw.as_mut_slice();
    b[1 + hl + 28..1 + hl + 30].copy_from_slice(&31337u16.to_le_bytes());
    let crc = mavlink::calculate_crc(
        &b[1..1 + hl + plen],
        <MavMessage as mavlink::Message>::extra_crc(76),
    );
    b[1 + hl + plen..1 + hl + plen + 2].copy_from_slice(&crc.to_le_bytes());
    let bytes = b[..1 + hl + plen + 2].to_vec();
    c.send_raw(&bytes);
    // The ACK's command does not decode either: check the raw frame, a
    // CRC-valid COMMAND_ACK (id 77) whose first payload field is 31337.
    let mut buf = [0u8; 2048];
    let end = Instant::now() + Duration::from_secs(2);
    let mut seen = false;
    while Instant::now() < end && !seen {
        if let Ok((n, _)) = c.sock.recv_from(&mut buf) {
            let f = &buf[..n];
            let d = quadsitl::link::codec::decode(f);
            seen = n > 14
                && f[0] == 0xFD
                && f[7] == 77
                && u16::from_le_bytes([f[10], f[11]]) == 31337
                && f[12] == MavResult::MAV_RESULT_UNSUPPORTED as u8
                && d.dropped_bytes == 0;
        }
    }
    assert!(seen, "UNSUPPORTED ACK for command 31337");
    // A mode the vehicle does not offer (STABILIZED): DENIED.
    let a = c.command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 7.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
    // Offboard without a setpoint stream: DENIED.
    let a = c.command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
    // Land and RTL on the ground: DENIED; disarm when disarmed: ACCEPTED.
    let a = c.command_long(MavCmd::MAV_CMD_NAV_LAND, [NAN; 7]);
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
    let a = c.command_long(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH, [NAN; 7]);
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
    // Arm with a bad param1: DENIED.
    let a = c.command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
    c.pump(Duration::from_millis(200));
    let texts = c.texts();
    assert!(
        texts.iter().any(|t| t.contains("mode 7/0 not supported")),
        "{texts:?}"
    );
    assert!(
        texts.iter().any(|t| t.contains("Offboard denied")),
        "{texts:?}"
    );
    // A legacy SET_MODE to Position: the next heartbeat shows it.
    c.send(&MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: 3 << 16,
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    }));
    let ok = c.wait(Duration::from_secs(3), |m| match m {
        MavMessage::HEARTBEAT(h) if h.custom_mode == 3 << 16 => Some(()),
        _ => None,
    });
    assert!(ok.is_some(), "heartbeat shows POSCTL");
}

#[test]
fn request_message_and_intervals() {
    let (_h, addr) = start(2.0);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    assert_eq!(c.request_message(148), MavResult::MAV_RESULT_ACCEPTED);
    let v = c
        .wait(Duration::from_secs(2), |m| match m {
            MavMessage::AUTOPILOT_VERSION(v) => Some(v.clone()),
            _ => None,
        })
        .expect("AUTOPILOT_VERSION");
    assert!(v.capabilities.contains(
        MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    ));
    assert!(v.flight_sw_version >= (1 << 24 | 4 << 16 | 1 << 8));
    assert_ne!(v.uid, 0);
    // AVAILABLE_MODES: all of them with param2 = 0.
    assert_eq!(c.request_message(435), MavResult::MAV_RESULT_ACCEPTED);
    let msgs = c.pump(Duration::from_millis(300));
    let modes: Vec<_> = msgs
        .iter()
        .filter_map(|m| match m {
            MavMessage::AVAILABLE_MODES(a) => Some(a.mode_name.to_str().unwrap_or("").to_string()),
            _ => None,
        })
        .collect();
    // With Orbit (DO_ORBIT), Altitude and Follow Me.
    assert_eq!(modes.len(), 10, "{modes:?}");
    // Component metadata is not implemented: UNSUPPORTED at once.
    let a = c.command_long(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [397.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_UNSUPPORTED);
    // ATTITUDE at 20 Hz by default; set it to 2 Hz, then off, then default.
    // Rates are in sim time (tests/stream_clock.rs): at --speed 2 the wall
    // periods are half the nominal ones.
    let count = |c: &mut Client, ms: u64| {
        c.pump(Duration::from_millis(ms))
            .iter()
            .filter(|m| matches!(m, MavMessage::ATTITUDE(_)))
            .count()
    };
    let attitude_every = |c: &mut Client, pump_ms: u64, nominal_ms: u64, what: &str| {
        let t0 = Instant::now();
        c.pump(Duration::from_millis(pump_ms));
        let got = c.arrivals(t0, |m| matches!(m, MavMessage::ATTITUDE(_)));
        assert_period(&got, Duration::from_millis(nominal_ms), what);
    };
    attitude_every(&mut c, 1000, 25, "default ATTITUDE");
    let a = c.command_long(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [30.0, 500_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    c.pump(Duration::from_millis(100)); // 20 Hz ones still in flight
    attitude_every(&mut c, 2000, 250, "ATTITUDE at 2 Hz");
    c.command_long(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [30.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    c.pump(Duration::from_millis(100));
    assert_eq!(count(&mut c, 1000), 0, "off");
    c.command_long(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    attitude_every(&mut c, 1000, 25, "ATTITUDE back to default");
    // A message that is not a stream: DENIED.
    let a = c.command_long(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [9999.0, 1000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
    // PING and TIMESYNC are answered.
    c.send(&MavMessage::PING(PING_DATA {
        time_usec: 42,
        seq: 7,
        target_system: 0,
        target_component: 0,
    }));
    let p = c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::PING(p) => Some(p.clone()),
        _ => None,
    });
    let p = p.expect("PING reply");
    assert_eq!((p.time_usec, p.seq, p.target_system), (42, 7, 255));
    c.send(&MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: 123,
        target_system: 1,
        target_component: 1,
    }));
    let t = c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::TIMESYNC(t) if t.ts1 == 123 => Some(t.clone()),
        _ => None,
    });
    assert!(t.is_some_and(|t| t.tc1 > 0));
    // QGC's connect sequence: mission, fence and rally lists are empty.
    for kind in [
        MavMissionType::MAV_MISSION_TYPE_MISSION,
        MavMissionType::MAV_MISSION_TYPE_FENCE,
        MavMissionType::MAV_MISSION_TYPE_RALLY,
    ] {
        c.send(&MavMessage::MISSION_REQUEST_LIST(
            MISSION_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
                mission_type: kind,
            },
        ));
        let n = c.wait(Duration::from_secs(2), |m| match m {
            MavMessage::MISSION_COUNT(n) if n.mission_type == kind => Some(n.count),
            _ => None,
        });
        assert_eq!(n, Some(0));
    }
}

fn param_id(s: &str) -> mavlink::types::CharArray<16> {
    s.into()
}

#[test]
fn parameters_list_read_set_refuse() {
    let (h, addr) = start(2.0);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    // LIST: every parameter once, consistent count and index.
    c.send(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    let msgs = c.pump(Duration::from_millis(800));
    let vals: Vec<_> = msgs
        .iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(v) => Some(v.clone()),
            _ => None,
        })
        .collect();
    let count = quadsitl::params::PARAMS.len();
    assert_eq!(vals.len(), count);
    let mut idx: Vec<_> = vals.iter().map(|v| v.param_index as usize).collect();
    idx.sort();
    assert_eq!(idx, (0..count).collect::<Vec<_>>());
    assert!(vals.iter().all(|v| v.param_count as usize == count));
    for name in [
        "MIS_TAKEOFF_ALT",
        "MPC_XY_CRUISE",
        "MPC_XY_VEL_MAX",
        "RTL_RETURN_ALT",
        "NAV_ACC_RAD",
        "SYS_AUTOSTART",
        "COM_RC_IN_MODE",
    ] {
        assert!(
            vals.iter().any(|v| v.param_id.to_str().unwrap() == name),
            "{name}"
        );
    }
    // Integers are bytewise INT32.
    let sysid = vals
        .iter()
        .find(|v| v.param_id.to_str().unwrap() == "MAV_SYS_ID")
        .unwrap();
    assert_eq!(sysid.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
    assert_eq!(sysid.param_value.to_bits(), 1);
    // READ by name and by index.
    c.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: param_id("RTL_RETURN_ALT"),
    }));
    let v = c
        .wait(Duration::from_secs(2), |m| match m {
            MavMessage::PARAM_VALUE(v) if v.param_id.to_str().unwrap() == "RTL_RETURN_ALT" => {
                Some(v.clone())
            }
            _ => None,
        })
        .expect("read by name");
    let index = v.param_index;
    c.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: index as i16,
        target_system: 1,
        target_component: 1,
        param_id: param_id(""),
    }));
    let v2 = c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::PARAM_VALUE(v) if v.param_index == index => Some(v.clone()),
        _ => None,
    });
    assert_eq!(v2.map(|v| v.param_value), Some(v.param_value));
    // SET a float: echoed with identical type and bits.
    let value = 7.3f32;
    c.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: param_id("MIS_TAKEOFF_ALT"),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    let echo = c
        .wait(Duration::from_secs(2), |m| match m {
            MavMessage::PARAM_VALUE(v) if v.param_id.to_str().unwrap() == "MIS_TAKEOFF_ALT" => {
                Some(v.clone())
            }
            _ => None,
        })
        .expect("echo");
    assert_eq!(echo.param_value.to_bits(), value.to_bits());
    assert_eq!(echo.param_type, MavParamType::MAV_PARAM_TYPE_REAL32);
    // SET an int bytewise (as MAVSDK does): applied live to the plant.
    c.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::from_bits(3),
        target_system: 1,
        target_component: 1,
        param_id: param_id("SIM_MOT_FAIL"),
        param_type: MavParamType::MAV_PARAM_TYPE_INT32,
    }));
    let echo = c
        .wait(Duration::from_secs(2), |m| match m {
            MavMessage::PARAM_VALUE(v) if v.param_id.to_str().unwrap() == "SIM_MOT_FAIL" => {
                Some(v.clone())
            }
            _ => None,
        })
        .expect("int echo");
    assert_eq!(echo.param_value.to_bits(), 3);
    assert_eq!(echo.param_type, MavParamType::MAV_PARAM_TYPE_INT32);
    // Refusals: out of range keeps the old value; unknown names.
    c.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: -50.0,
        target_system: 1,
        target_component: 1,
        param_id: param_id("MIS_TAKEOFF_ALT"),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    let err = c
        .wait(Duration::from_secs(2), |m| match m {
            MavMessage::PARAM_ERROR(e) => Some(e.clone()),
            _ => None,
        })
        .expect("PARAM_ERROR");
    assert_eq!(err.error, MavParamError::MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE);
    let old = c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::PARAM_VALUE(v) if v.param_id.to_str().unwrap() == "MIS_TAKEOFF_ALT" => {
            Some(v.param_value)
        }
        _ => None,
    });
    assert_eq!(old, Some(value), "old value echoed");
    c.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 1.0,
        target_system: 1,
        target_component: 1,
        param_id: param_id("NO_SUCH_PARAM"),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    }));
    let err = c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::PARAM_ERROR(e) => Some(e.clone()),
        _ => None,
    });
    assert_eq!(
        err.map(|e| e.error),
        Some(MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST)
    );
    c.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::from_bits(500),
        target_system: 1,
        target_component: 1,
        param_id: param_id("SIM_RATE_HZ"),
        param_type: MavParamType::MAV_PARAM_TYPE_INT32,
    }));
    let err = c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::PARAM_ERROR(e) => Some(e.clone()),
        _ => None,
    });
    assert_eq!(
        err.map(|e| e.error),
        Some(MavParamError::MAV_PARAM_ERROR_READ_ONLY)
    );
    c.pump(Duration::from_millis(200));
    assert!(
        c.texts().iter().any(|t| t.contains("out of range")),
        "{:?}",
        c.texts()
    );
    drop(h);
}

#[test]
fn two_peers_are_served_at_once() {
    let (h, addr) = start(2.0);
    let mut a = Client::new(addr);
    let mut b = Client::with_ids(addr, 245, 190);
    a.heartbeat_of_vehicle();
    b.heartbeat_of_vehicle();
    // Both get the streams.
    let na = a
        .pump(Duration::from_millis(500))
        .iter()
        .filter(|m| matches!(m, MavMessage::ATTITUDE(_)))
        .count();
    let nb = b
        .pump(Duration::from_millis(500))
        .iter()
        .filter(|m| matches!(m, MavMessage::ATTITUDE(_)))
        .count();
    assert!(na >= 5 && nb >= 5, "{na} {nb}");
    // A command from b is acknowledged to b only, addressed to b.
    let ack = b.command_long(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!((ack.target_system, ack.target_component), (245, 190));
    let a_got_ack = a
        .pump(Duration::from_millis(300))
        .iter()
        .any(|m| matches!(m, MavMessage::COMMAND_ACK(_)));
    assert!(!a_got_ack, "ACK went to the requester only");
    assert_eq!(h.status().peers, vec![2]);
}

#[test]
fn a_speed_the_cpu_cannot_reach_counts_overruns_and_still_serves() {
    // Flying (a grounded, disarmed vehicle is cheap enough to keep up).
    let mut p = quadsitl::params::Params::default();
    p.set("COM_DISARM_PRFLT", 0.0).unwrap();
    const SPEED: f64 = 10_000.0;
    // Streams on the wall clock (`--stream-clock wall`): on the sim clock a
    // daemon running 1000-3000x sends its telemetry that many times over,
    // which overflows this client's socket buffer whenever the suite's other
    // tests hold the CPU and drops the ACK there (seen at 8 test threads).
    // That flood is not what is measured here: the requested
    // SERVO_OUTPUT_RAW and the ACKs are sent at once on either clock.
    let mut cfg = quadsitl::daemon::Config::new(p, quadsitl::control::ControllerKind::ALL[0]);
    cfg.wall_streams = true;
    let (h, addr) = start_cfg(SPEED, cfg);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    let a = c.command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 2.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    let a = c.arm();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    // Commands are answered between physics batches (MAVSDK gives up after
    // 0.5 s of wall time), not once the loop has run every step it owes.
    // Bounded on the simulation clock: the requested SERVO_OUTPUT_RAW (not a
    // default stream) carries the sim time at which the daemon handled the
    // request, and the status it publishes after every loop the sim time just
    // before the request left. In between it runs a few STEP_BUDGETs of
    // physics: at most 30 s of sim measured here under a load of 8 on 2
    // cores (about 1000x); on a CPU that keeps up, BATCH at --speed (50 s).
    // A daemon that ran all it owes before reading its sockets climbs to
    // MAX_LAG at --speed (1000 s) between overruns; measured with the budget
    // removed: the largest of ten 1020-1160 s in three runs. Load shortens
    // only what the daemon gets done, where the former 300 ms wall bound
    // flaked. The maximum, not a median: request after request lands right
    // after an overrun's reset, on the rising ladder of catch-up batches, so
    // only the largest of ten sees its top.
    let bound = 2.0 * clock::BATCH.as_secs_f64() * SPEED;
    let mut lags: Vec<f64> = (0..10)
        .map(|_| {
            let s0 = h.status().sim_time;
            assert_eq!(c.request_message(36), MavResult::MAV_RESULT_ACCEPTED);
            let t_us = c
                .wait(Duration::from_secs(2), |m| match m {
                    MavMessage::SERVO_OUTPUT_RAW(s) => Some(s.time_usec),
                    _ => None,
                })
                .expect("the requested SERVO_OUTPUT_RAW");
            // time_usec is the sim time in µs modulo 2^32 (71 min of sim).
            let s0_us = (s0 * 1e6).round() as u64 as u32;
            t_us.wrapping_sub(s0_us) as f64 * 1e-6
        })
        .collect();
    lags.sort_by(f64::total_cmp);
    println!("sim time from request to answer, s: {lags:?}");
    assert!(lags[9] < bound, "{lags:?} s of sim, bound {bound} s");
    let t0 = Instant::now();
    c.pump(Duration::from_millis(3500));
    let beats = c.arrivals(t0, |m| matches!(m, MavMessage::HEARTBEAT(_)));
    assert_period(
        &beats,
        Duration::from_secs(1),
        "HEARTBEAT while overrunning",
    );
    assert!(h.status().overruns > 0);
    assert!(
        c.texts().iter().any(|t| t.starts_with("Sim overrun")),
        "{:?}",
        c.texts()
    );
}

/// QGC's PX4 plugin: one click on Takeoff sends NAV_TAKEOFF while disarmed
/// and arms only once that is ACCEPTED; the vehicle then climbs to the
/// commanded altitude (PX4 behaviour; the first version refused it).
#[test]
fn qgc_one_click_takeoff_from_disarmed() {
    let (h, addr) = start(5.0);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    // param7: altitude AMSL; NaN lets the vehicle use MIS_TAKEOFF_ALT.
    let a = c.command_long(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [-1.0, 0.0, 0.0, NAN, NAN, NAN, NAN],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    // The in-process status is published by the daemon's loop, not with the
    // ACK: wait for it.
    assert!(wait_status(&h, &mut c, Duration::from_secs(2), |s| s.mode
        == Some(quadsitl::flight::FlightMode::Takeoff)
        && !s.armed));
    let a = c.arm();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    let alt = quadsitl::params::Params::default().get("MIS_TAKEOFF_ALT");
    assert!(
        wait_status(&h, &mut c, Duration::from_secs(10), |s| (s.truth.pos_enu.z
            - alt)
            .abs()
            < 0.15
            && s.mode == Some(quadsitl::flight::FlightMode::Hold)),
        "{:?}",
        h.status().truth
    );
}
