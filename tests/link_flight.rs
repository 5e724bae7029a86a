//! Flights over loopback UDP at `--speed 10`, checked against the vehicle's
//! true state (read from the in-process daemon, not from telemetry).

use crate::common;

use std::time::Duration;

use common::*;
use mavlink::dialects::common::*;
use nalgebra::Vector3;

#[test]
fn arm_takeoff_hold_land_disarm_true_altitude() {
    // Centimetre checks of the true position: the paper's measurement.
    let (h, addr) = start_with(10.0, paper());
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    // Arm (pymavlink sends compid 0 targets; accept those too).
    let a = c.arm();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    let hb = c
        .wait(Duration::from_secs(2), |m| match m {
            MavMessage::HEARTBEAT(h)
                if h.base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED) =>
            {
                Some(h.clone())
            }
            _ => None,
        })
        .expect("armed heartbeat");
    assert_eq!(hb.system_status, MavState::MAV_STATE_ACTIVE);
    // PX4's param7 is AMSL: an altitude below home is refused, saying so.
    let below_home = [NAN, NAN, NAN, NAN, NAN, NAN, -1000.0];
    let a = c.command_long(MavCmd::MAV_CMD_NAV_TAKEOFF, below_home);
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
    c.pump(Duration::from_millis(100));
    assert!(
        c.texts()
            .iter()
            .any(|t| t.contains("out of range (param7 is AMSL)")),
        "{:?}",
        c.texts()
    );
    // Takeoff with NaN altitude → MIS_TAKEOFF_ALT (2.5 m).
    let a = c.command_long(MavCmd::MAV_CMD_NAV_TAKEOFF, [NAN; 7]);
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(wait_status(&h, &mut c, Duration::from_secs(5), |s| {
        s.mode == Some(quadsitl::flight::FlightMode::Hold) && s.in_air
    }));
    let z = h.status().truth.pos_enu.z;
    assert!((z - 2.5).abs() < 0.2, "true altitude after takeoff {z}");
    // Hold for 10 s of sim time: the vehicle stays put.
    c.pump(Duration::from_millis(1000));
    let s = h.status();
    assert!(
        (s.truth.pos_enu - Vector3::new(0.0, 0.0, 2.5)).norm() < 0.03,
        "{:?}",
        s.truth.pos_enu
    );
    // Telemetry agrees with the truth (NED, relative altitude in mm).
    let rel = c
        .wait(Duration::from_secs(2), |m| match m {
            MavMessage::GLOBAL_POSITION_INT(g) => Some(g.relative_alt),
            _ => None,
        })
        .unwrap();
    assert!((rel as f64 / 1000.0 - 2.5).abs() < 0.03, "{rel}");
    let ext = c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::EXTENDED_SYS_STATE(e) => Some(e.landed_state),
        _ => None,
    });
    assert_eq!(ext, Some(MavLandedState::MAV_LANDED_STATE_IN_AIR));
    // Disarm in the air is refused.
    let a = c.command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7]);
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
    // Land: touches down and disarms by itself (COM_DISARM_LAND = 2 s).
    let a = c.command_long(MavCmd::MAV_CMD_NAV_LAND, [NAN; 7]);
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(wait_status(&h, &mut c, Duration::from_secs(5), |s| !s.armed));
    let s = h.status();
    assert!(
        s.truth.pos_enu.z.abs() < 1e-6,
        "on the ground: {:?}",
        s.truth.pos_enu
    );
    assert_eq!(s.faults, 0);
    // Events go out at the next link tick.
    c.pump(Duration::from_millis(300));
    assert!(
        c.texts().iter().any(|t| t == "Landed, disarmed"),
        "{:?}",
        c.texts()
    );
}

#[test]
fn goto_and_return_to_launch_with_command_int() {
    // Centimetre checks of the true position: the paper's measurement.
    let (h, addr) = start_with(10.0, paper());
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    c.arm();
    // QGC style: takeoff to an AMSL altitude, 4 m above home.
    let amsl = quadsitl::daemon::DEFAULT_HOME.alt_m as f32 + 4.0;
    let a = c.command_long(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [-1.0, 0.0, 0.0, NAN, NAN, NAN, amsl],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(wait_status(&h, &mut c, Duration::from_secs(5), |s| {
        s.mode == Some(quadsitl::flight::FlightMode::Hold) && s.in_air
    }));
    assert!((h.status().truth.pos_enu.z - 4.0).abs() < 0.2);
    // Goto 10 m north, 5 m east at 6 m relative, as MAVSDK's goto_location
    // sends it (COMMAND_INT, degE7).
    let home = quadsitl::link::Ltp::new(quadsitl::daemon::DEFAULT_HOME);
    let g = home.to_geo(&Vector3::new(5.0, 10.0, 6.0));
    c.send(&MavMessage::COMMAND_INT(COMMAND_INT_DATA {
        param1: -1.0,
        param2: 1.0,
        param3: 0.0,
        param4: NAN,
        x: (g.lat_deg * 1e7).round() as i32,
        y: (g.lon_deg * 1e7).round() as i32,
        z: 6.0,
        command: MavCmd::MAV_CMD_DO_REPOSITION,
        target_system: 1,
        target_component: 1,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        current: 0,
        autocontinue: 0,
    }));
    let ack = c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_DO_REPOSITION => Some(a.result),
        _ => None,
    });
    assert_eq!(ack, Some(MavResult::MAV_RESULT_ACCEPTED));
    assert!(
        wait_status(&h, &mut c, Duration::from_secs(5), |s| {
            (s.truth.pos_enu - Vector3::new(5.0, 10.0, 6.0)).norm() < 0.15
        }),
        "reached {:?}",
        h.status().truth.pos_enu
    );
    // RTL via DO_SET_MODE (129, 4, 5) as MAVSDK's return_to_launch().
    let a = c.command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [129.0, 4.0, 5.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    let mut max_z: f64 = 0.0;
    let landed = wait_status(&h, &mut c, Duration::from_secs(8), |s| !s.armed);
    for (_, _, m) in &c.log {
        if let MavMessage::GLOBAL_POSITION_INT(g) = m {
            max_z = max_z.max(g.relative_alt as f64 / 1000.0);
        }
    }
    assert!(landed, "RTL landed and disarmed");
    assert!(max_z > 9.8, "climbed to RTL_RETURN_ALT: {max_z}");
    let p = h.status().truth.pos_enu;
    assert!(p.xy().norm() < 0.35 && p.z.abs() < 1e-6, "at home: {p:?}");
}

fn take_off(h: &quadsitl::daemon::DaemonHandle, c: &mut Client) {
    c.heartbeat_of_vehicle();
    let a = c.arm();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    let a = c.command_long(MavCmd::MAV_CMD_NAV_TAKEOFF, [NAN; 7]);
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(
        wait_status(h, c, Duration::from_secs(5), |s| {
            s.mode == Some(quadsitl::flight::FlightMode::Hold) && s.in_air
        }),
        "{:?} {:?}",
        h.status().mode,
        c.texts()
    );
}

#[test]
fn gcs_link_loss_lands_the_vehicle() {
    let mut p = quadsitl::params::Params::default();
    p.set("NAV_DLL_ACT", 3.0).unwrap();
    // Twice the client's 1 Hz heartbeat period: at 1 s, one late beat on a
    // loaded machine already counts as a loss.
    p.set("COM_DL_LOSS_T", 2.0).unwrap();
    let (h, addr) = start_with(5.0, p);
    let mut c = Client::new(addr);
    take_off(&h, &mut c);
    // The GCS goes quiet (still listening): after 2 s of wall time, Land.
    c.silent = true;
    assert!(wait_status(&h, &mut c, Duration::from_secs(4), |s| {
        s.mode == Some(quadsitl::flight::FlightMode::Land)
    }));
    let hb = c.heartbeat_of_vehicle();
    assert_eq!(hb.system_status, MavState::MAV_STATE_CRITICAL);
    assert!(wait_status(&h, &mut c, Duration::from_secs(6), |s| !s.in_air));
    c.pump(Duration::from_millis(300));
    assert!(
        c.texts().iter().any(|t| t.contains("GCS link lost")),
        "{:?}",
        c.texts()
    );
}

#[test]
fn a_plant_fault_disarms_reports_and_the_daemon_stays_up() {
    let (h, addr) = start(5.0);
    let mut c = Client::new(addr);
    take_off(&h, &mut c);
    // Every motor fails: the vehicle falls 2.5 m and hits the ground.
    c.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::from_bits(15),
        target_system: 1,
        target_component: 1,
        param_id: "SIM_MOT_FAIL".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_INT32,
    }));
    assert!(wait_status(&h, &mut c, Duration::from_secs(3), |s| s
        .faults
        == 1));
    assert!(!h.status().armed);
    // Still serving; arming is refused with the reason while the fault is
    // latched (10 s of sim time).
    let a = c.command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_DENIED);
    c.pump(Duration::from_millis(300));
    let texts = c.texts();
    assert!(
        texts.iter().any(|t| t.starts_with("Fault: crashed")),
        "{texts:?}"
    );
    assert!(
        texts
            .iter()
            .any(|t| t.starts_with("arming denied: crashed")),
        "{texts:?}"
    );
    let critical = c.log.iter().any(|(_, _, m)| {
        matches!(m, MavMessage::HEARTBEAT(h) if h.system_status == MavState::MAV_STATE_CRITICAL)
    });
    assert!(critical, "heartbeat reported CRITICAL");
    // Once the latch expires the vehicle can fly again (motors repaired).
    c.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::from_bits(0),
        target_system: 1,
        target_component: 1,
        param_id: "SIM_MOT_FAIL".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_INT32,
    }));
    c.pump(Duration::from_millis(2500));
    let a = c.arm();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
}

#[test]
fn a_flight_leaves_a_tlog_and_a_csv() {
    let dir = std::env::temp_dir().join(format!("quadsitl-records-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut cfg = quadsitl::daemon::Config::new(
        quadsitl::params::Params::default(),
        quadsitl::control::ControllerKind::ALL[0],
    );
    cfg.speed = quadsitl::daemon::Speed::Factor(10.0);
    cfg.links = vec!["udpin:127.0.0.1:0".parse().unwrap()];
    cfg.log_dir = Some(dir.clone());
    let h = quadsitl::daemon::spawn(cfg).unwrap();
    let mut c = Client::new(h.local_addrs[0]);
    take_off(&h, &mut c);
    c.command_long(MavCmd::MAV_CMD_NAV_LAND, [NAN; 7]);
    assert!(wait_status(&h, &mut c, Duration::from_secs(5), |s| !s.armed));
    c.pump(Duration::from_millis(100));
    h.stop();
    let files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let tlog = files
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "tlog"));
    let csv = files
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "csv"));
    let (tlog, csv) = (tlog.expect("tlog"), csv.expect("csv"));
    // tlog: [u64 BE µs][MAVLink 2 frame] repeated, timestamps non-decreasing.
    let b = std::fs::read(tlog).unwrap();
    let (mut i, mut n, mut last) = (0usize, 0usize, 0u64);
    while i + 8 < b.len() {
        let ts = u64::from_be_bytes(b[i..i + 8].try_into().unwrap());
        assert!(ts >= last);
        last = ts;
        let f = &b[i + 8..];
        assert_eq!(f[0], 0xFD, "frame {n} at {i}");
        let signed = f[2] & 1 != 0;
        i += 8 + 12 + f[1] as usize + if signed { 13 } else { 0 };
        n += 1;
    }
    assert_eq!(i, b.len());
    assert!(n > 50, "{n} frames");
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with("t,x,y,z,"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let z_max = rows.iter().map(|r| r[3]).fold(0.0, f64::max);
    assert!(
        (z_max - 2.5).abs() < 0.2,
        "csv true altitude peaks at {z_max}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
