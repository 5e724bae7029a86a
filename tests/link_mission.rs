//! Issue 5 over loopback UDP: the mission protocol (round trip of every
//! shipped mission, interrupted and refused uploads, float items), a
//! mission flown to completion, DO_ORBIT on the paper's circle and an
//! offboard stream (enter, track, time out to Hold). Circle tracking is
//! measured on the vehicle's true state.

// The float MISSION_ITEM / MISSION_REQUEST are exercised on purpose.
#![allow(deprecated)]

use crate::common;

use std::time::{Duration, Instant};

use common::mission::*;
use common::*;
use mavlink::dialects::common::*;
use nalgebra::Vector3;
use quadsitl::flight::FlightMode;
use quadsitl::mission::{MissionFile, MissionItem};

/// The daemon's default home altitude AMSL, m.
const HOME_ALT: f32 = quadsitl::daemon::DEFAULT_HOME.alt_m as f32;

/// The default home's latitude and longitude, degE7.
fn home_e7() -> (i32, i32) {
    let h = quadsitl::daemon::DEFAULT_HOME;
    (
        (h.lat_deg * 1e7).round() as i32,
        (h.lon_deg * 1e7).round() as i32,
    )
}
fn shipped() -> Vec<(String, Vec<MissionItem>)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("missions");
    let mut out = Vec::new();
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .is_some_and(|e| e == "plan" || e == "waypoints")
        })
        .collect();
    paths.sort();
    for p in paths {
        let f = MissionFile::load(&p).unwrap_or_else(|e| panic!("{e}"));
        out.push((p.display().to_string(), f.items));
    }
    assert!(out.len() >= 6, "shipped missions: {out:?}");
    out
}

fn mission_current(c: &mut Client) -> MISSION_CURRENT_DATA {
    c.wait(Duration::from_secs(3), |m| match m {
        MavMessage::MISSION_CURRENT(d) => Some(d.clone()),
        _ => None,
    })
    .expect("MISSION_CURRENT")
}

#[test]
fn every_shipped_mission_round_trips() {
    let (_h, addr) = start(1.0);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    for (name, items) in shipped() {
        assert_eq!(
            upload(&mut c, &items),
            MavMissionResult::MAV_MISSION_ACCEPTED,
            "{name}: {:?}",
            c.texts()
        );
        let back = download(&mut c);
        assert_eq!(back.len(), items.len(), "{name}");
        for (a, b) in back.iter().zip(&items) {
            assert!(same(a, b), "{name}: {a:?} vs {b:?}");
        }
        let mc = mission_current(&mut c);
        assert_eq!(mc.total as usize, items.len(), "{name}");
        assert_eq!(mc.mission_state, MissionState::MISSION_STATE_NOT_STARTED);
    }
    // The ACK was lost: the client resends the last item and gets it again.
    let (_, items) = &shipped()[0];
    assert_eq!(
        upload(&mut c, items),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    c.send(&MavMessage::MISSION_ITEM_INT(wire(items.last().unwrap())));
    assert!(matches!(
        next(&mut c, Duration::from_secs(2)),
        Some(Got::Ack(MavMissionResult::MAV_MISSION_ACCEPTED))
    ));
    // Old pymavlink scripts: float MISSION_ITEM answers make the server ask
    // with MISSION_REQUEST; the stored items are identical.
    let (_, items) = &shipped()[0];
    let (r, plain) = upload_with(&mut c, items, true);
    assert_eq!(r, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert_eq!(
        plain,
        items.len() - 1,
        "requests after the first float item"
    );
    // Equal up to what an f32 latitude carries (about 4e-6 degrees).
    let back = download(&mut c);
    for (a, b) in back.iter().zip(items) {
        let mut a = a.clone();
        assert!(
            (a.x - b.x).abs() <= 50 && (a.y - b.y).abs() <= 50,
            "{a:?} vs {b:?}"
        );
        (a.x, a.y) = (b.x, b.y);
        assert!(same(&a, b), "{a:?} vs {b:?}");
    }
    // Fence and rally are empty; clear-all empties the mission.
    for t in [
        MavMissionType::MAV_MISSION_TYPE_FENCE,
        MavMissionType::MAV_MISSION_TYPE_RALLY,
    ] {
        c.send(&MavMessage::MISSION_REQUEST_LIST(
            MISSION_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
                mission_type: t,
            },
        ));
        let n = c.wait(Duration::from_secs(2), |m| match m {
            MavMessage::MISSION_COUNT(k) if k.mission_type == t => Some(k.count),
            _ => None,
        });
        assert_eq!(n, Some(0));
    }
    c.send(&MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }));
    let a = c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::MISSION_ACK(a) => Some(a.mavtype),
        _ => None,
    });
    assert_eq!(a, Some(MavMissionResult::MAV_MISSION_ACCEPTED));
    assert!(download(&mut c).is_empty());
}

#[test]
fn an_interrupted_upload_keeps_the_old_mission() {
    let (_h, addr) = start(1.0);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    let all = shipped();
    let (_, old) = all.iter().find(|(n, _)| n.ends_with("hover.plan")).unwrap();
    let (_, new) = all
        .iter()
        .find(|(n, _)| n.ends_with("survey.plan"))
        .unwrap();
    assert_eq!(upload(&mut c, old), MavMissionResult::MAV_MISSION_ACCEPTED);
    // Start the survey, answer half the requests, then go silent.
    c.send(&count(new.len() as u16));
    let half = new.len() / 2;
    let mut sent = 0;
    while sent < half {
        if let Some(Got::Request(seq, _)) = next(&mut c, Duration::from_secs(2)) {
            c.send(&MavMessage::MISSION_ITEM_INT(wire(&new[seq as usize])));
            sent += 1;
        }
    }
    // A duplicate of an item already received changes nothing.
    c.send(&MavMessage::MISSION_ITEM_INT(wire(&new[0])));
    let t0 = Instant::now();
    let mut rerequests = 0;
    let result = loop {
        match next(&mut c, Duration::from_secs(6)).expect("re-requests then a cancel") {
            Got::Request(seq, _) => {
                // Every second re-request asks for the item before first
                // (MAVSDK's fresh start, `resync` in src/link/mission.rs).
                let seq = seq as usize;
                assert!(seq == half || seq + 1 == half, "re-requests {seq}");
                rerequests += (seq == half) as usize;
            }
            Got::Ack(r) => break r,
        }
    };
    assert_eq!(result, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED);
    assert!(rerequests >= 4, "{rerequests}");
    assert!(t0.elapsed() < Duration::from_secs(5));
    let back = download(&mut c);
    assert_eq!(back.len(), old.len());
    for (a, b) in back.iter().zip(old) {
        assert!(same(a, b));
    }
    assert!(
        c.texts()
            .iter()
            .any(|t| t.contains("previous mission kept")),
        "{:?}",
        c.texts()
    );
}

#[test]
fn an_item_with_an_unknown_command_is_refused_at_once() {
    let (_h, addr) = start(2.0);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    let all = shipped();
    let (_, old) = all.iter().find(|(n, _)| n.ends_with("hover.plan")).unwrap();
    assert_eq!(upload(&mut c, old), MavMissionResult::MAV_MISSION_ACCEPTED);
    let (_, new) = all
        .iter()
        .find(|(n, _)| n.ends_with("survey.plan"))
        .unwrap();
    let bad_seq = 2u16;
    assert!(new.len() > bad_seq as usize);
    c.send(&count(new.len() as u16));
    let t0 = Instant::now();
    let (result, took) = loop {
        match next(&mut c, Duration::from_secs(3)).expect("an answer to every item") {
            Got::Request(seq, _) if seq == bad_seq => {
                // A vendor command id common.xml does not define.
                let raw = raw_item_with_command(&wire(&new[seq as usize]), 31337, c.sysid);
                c.send_raw(&raw);
                let t = Instant::now();
                let r = match next(&mut c, Duration::from_secs(3)) {
                    Some(Got::Ack(r)) => r,
                    Some(Got::Request(s, _)) => panic!("asked for item {s} again instead"),
                    None => panic!("no answer to the unknown item"),
                };
                break (r, t.elapsed());
            }
            Got::Request(seq, _) => c.send(&MavMessage::MISSION_ITEM_INT(wire(&new[seq as usize]))),
            Got::Ack(r) => panic!("ACK {r:?} before the unknown item"),
        }
    };
    assert_eq!(result, MavMissionResult::MAV_MISSION_UNSUPPORTED);
    assert!(took < Duration::from_millis(300), "refused after {took:?}");
    assert!(t0.elapsed() < Duration::from_secs(2));
    c.pump(Duration::from_millis(100));
    assert!(
        c.texts()
            .iter()
            .any(|t| t.contains("item 2") && t.contains("31337")),
        "{:?}",
        c.texts()
    );
    // The same item again (our ACK lost): the same answer, at once.
    c.send_raw(&raw_item_with_command(&wire(&new[2]), 31337, c.sysid));
    assert!(matches!(
        next(&mut c, Duration::from_secs(1)),
        Some(Got::Ack(MavMissionResult::MAV_MISSION_UNSUPPORTED))
    ));
    let back = download(&mut c);
    assert_eq!(back.len(), old.len(), "the previous mission stays");
    for (a, b) in back.iter().zip(old) {
        assert!(same(a, b));
    }
}

#[test]
fn invalid_items_are_refused_with_the_matching_result() {
    let (_h, addr) = start(1.0);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    let all = shipped();
    let (_, good) = all.iter().find(|(n, _)| n.ends_with("hover.plan")).unwrap();
    assert_eq!(upload(&mut c, good), MavMissionResult::MAV_MISSION_ACCEPTED);
    let base = good.clone();
    let last = base.len() - 1;
    let mut cases: Vec<(Vec<MissionItem>, MavMissionResult, &str)> = Vec::new();
    // A terrain frame the executor cannot fly.
    let mut m = base.clone();
    m[0].frame = 10;
    cases.push((m, MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME, "item 0"));
    // A waypoint with a NaN altitude.
    let mut m = base.clone();
    let wp = m
        .iter()
        .position(|i| i.command == 16)
        .expect("hover.plan has a waypoint");
    m[wp].z = f32::NAN;
    cases.push((
        m,
        MavMissionResult::MAV_MISSION_INVALID_PARAM7,
        "z/altitude",
    ));
    // An altitude below the ground (AMSL under home).
    let mut m = base.clone();
    m[wp].frame = 0;
    m[wp].z = 300.0;
    cases.push((m, MavMissionResult::MAV_MISSION_INVALID_PARAM7, "below"));
    // A latitude out of range.
    let mut m = base.clone();
    m[wp].x = 950_000_000;
    cases.push((
        m,
        MavMissionResult::MAV_MISSION_INVALID_PARAM5_X,
        "latitude",
    ));
    for (items, want, text) in cases {
        let n_before = c.texts().len();
        assert_eq!(upload(&mut c, &items), want, "{items:?}");
        c.pump(Duration::from_millis(100));
        let texts = c.texts();
        assert!(
            texts[n_before..]
                .iter()
                .any(|t| t.starts_with("Mission refused: item") && t.contains(text)),
            "{text}: {texts:?}"
        );
        let back = download(&mut c);
        assert_eq!(back.len(), good.len());
    }
    let _ = last;
    // Fence and rally uploads: tests/link_fence.rs.
}

fn set_mode(c: &mut Client, main: u8, sub: u8) -> MavResult {
    c.command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, main as f32, sub as f32, 0.0, 0.0, 0.0, 0.0],
    )
    .result
}

fn arm(c: &mut Client) -> MavResult {
    c.arm().result
}

/// Radial error statistics of the true track around `centre` (radius `r`)
/// once the vehicle is on the circle: from the first sample, after it came
/// within 1 cm of the circle, that has moved 0.02 rad along it (the radial
/// approach to the entry point is not circle tracking).
fn radial(samples: &[Vector3<f64>], centre: Vector3<f64>, r: f64) -> (f64, f64, f64, usize) {
    let d = |p: &Vector3<f64>| (p - centre).xy().norm() - r;
    let ang = |p: &Vector3<f64>| (p.y - centre.y).atan2(p.x - centre.x);
    let near = samples
        .iter()
        .position(|p| d(p).abs() < 0.01)
        .unwrap_or(samples.len());
    let start = samples
        .get(near)
        .map(|p0| {
            samples[near..]
                .iter()
                .position(|p| quadsitl::math::wrap_pi(ang(p) - ang(p0)).abs() > 0.02)
                .map_or(samples.len(), |k| near + k)
        })
        .unwrap_or(samples.len());
    let on = &samples[start..];
    let max = on.iter().map(|p| d(p).abs()).fold(0.0, f64::max);
    let rms = (on.iter().map(|p| d(p).powi(2)).sum::<f64>() / on.len().max(1) as f64).sqrt();
    let dz = on
        .iter()
        .map(|p| (p.z - centre.z).abs())
        .fold(0.0, f64::max);
    (max, rms, dz, on.len())
}

#[test]
fn the_circle_mission_flies_to_completion_over_mavlink() {
    // Centimetre checks of the true track: the paper's measurement.
    let (h, addr) = start_with(10.0, paper());
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    let all = shipped();
    let (_, items) = all
        .iter()
        .find(|(n, _)| n.ends_with("circle.plan"))
        .unwrap();
    assert_eq!(
        upload(&mut c, items),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    // MAVSDK's start_mission(): DO_SET_MODE AUTO.MISSION; then arm: the
    // mission's NAV_TAKEOFF lifts off.
    assert_eq!(set_mode(&mut c, 4, 4), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(arm(&mut c), MavResult::MAV_RESULT_ACCEPTED);
    let loiter = items.iter().position(|i| i.command == 18).unwrap() as u16;
    let mut track = Vec::new();
    let mut seq_now = 0;
    let mut reached = Vec::new();
    let mut states = Vec::new();
    let mut left_loiter = None;
    let end = Instant::now() + Duration::from_secs(40);
    let done = loop {
        assert!(
            Instant::now() < end,
            "mission never completed: {:?}",
            c.texts()
        );
        for m in c.pump(Duration::from_millis(10)) {
            match m {
                MavMessage::MISSION_CURRENT(d) => {
                    seq_now = d.seq;
                    if states.last() != Some(&d.mission_state) {
                        states.push(d.mission_state);
                    }
                }
                MavMessage::MISSION_ITEM_REACHED(r) => reached.push(r.seq),
                _ => {}
            }
        }
        let s = h.status();
        if seq_now == loiter {
            track.push((s.sim_time, s.truth.pos_enu));
        } else if left_loiter.is_none() && !track.is_empty() {
            left_loiter = Some(s.sim_time);
        }
        if states.last() == Some(&MissionState::MISSION_STATE_COMPLETE) && !s.armed {
            break s;
        }
    };
    assert_eq!(done.faults, 0);
    assert!(done.truth.pos_enu.xy().norm() < 0.3, "RTL lands at home");
    assert!(
        states.contains(&MissionState::MISSION_STATE_ACTIVE),
        "{states:?}"
    );
    assert!(reached.contains(&loiter), "{reached:?}");
    // MISSION_CURRENT reaches us on the 1 Hz / on-change wall-clock tick,
    // up to about 0.5 s of sim time (at --speed 10) after the executor moved
    // on to RTL: drop the last second of sim time before we saw it.
    let cut = left_loiter.expect("left the loiter item") - 1.0;
    let track: Vec<_> = track
        .into_iter()
        .filter(|(t, _)| *t < cut)
        .map(|(_, p)| p)
        .collect();
    let (max, rms, dz, n) = radial(&track, Vector3::new(0.0, 0.0, 5.0), 4.0);
    println!(
        "circle mission (true state, {n} samples on the circle): radial max {:.3} mm, rms {:.3} mm, altitude max {:.3} mm",
        max * 1e3,
        rms * 1e3,
        dz * 1e3
    );
    assert!(n > 50, "{n}");
    assert!(max < 0.10, "radial error {max}");
}

#[test]
fn do_orbit_flies_the_papers_circle_with_status() {
    // Centimetre checks of the true track: the paper's measurement.
    let (h, addr) = start_with(10.0, paper());
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    assert_eq!(arm(&mut c), MavResult::MAV_RESULT_ACCEPTED);
    // QGC's takeoff: p7 AMSL (5 m above home).
    let a = c.command_long(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [NAN, NAN, NAN, NAN, NAN, NAN, HOME_ALT + 5.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(wait_status(&h, &mut c, Duration::from_secs(5), |s| {
        s.mode == Some(FlightMode::Hold) && s.in_air
    }));
    // Not on the ground, not a zero radius.
    let orbit = |c: &mut Client, r: f32| {
        c.send(&MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            param1: r,
            param2: 0.4,
            param3: 0.0,
            param4: NAN,
            x: home_e7().0,
            y: home_e7().1,
            z: HOME_ALT + 5.0,
            command: MavCmd::MAV_CMD_DO_ORBIT,
            target_system: 1,
            target_component: 1,
            // MAVSDK's frame (z is AMSL nonetheless).
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            current: 0,
            autocontinue: 0,
        }));
        c.wait(Duration::from_secs(2), |m| match m {
            MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_DO_ORBIT => Some(a.result),
            _ => None,
        })
        .expect("orbit ACK")
    };
    assert_eq!(orbit(&mut c, 0.0), MavResult::MAV_RESULT_DENIED);
    assert_eq!(orbit(&mut c, -4.0), MavResult::MAV_RESULT_ACCEPTED);
    let st = c
        .wait(Duration::from_secs(2), |m| match m {
            MavMessage::ORBIT_EXECUTION_STATUS(o) => Some(o.clone()),
            _ => None,
        })
        .expect("ORBIT_EXECUTION_STATUS while orbiting");
    assert_eq!(st.radius, -4.0);
    assert_eq!((st.x, st.y), home_e7());
    assert!((st.z - (HOME_ALT + 5.0)).abs() < 0.01);
    let hb = c.heartbeat_of_vehicle();
    assert_eq!(hb.custom_mode, 3 << 16 | 1 << 24, "POSCTL.ORBIT");
    // One and a half laps (about 95 s of sim time).
    let mut track = Vec::new();
    let mut statuses = 0;
    let end = Instant::now() + Duration::from_secs(12);
    while Instant::now() < end {
        for m in c.pump(Duration::from_millis(10)) {
            statuses += matches!(m, MavMessage::ORBIT_EXECUTION_STATUS(_)) as usize;
        }
        track.push(h.status().truth.pos_enu);
    }
    assert!(statuses >= 15, "{statuses}");
    let (max, rms, dz, n) = radial(&track, Vector3::new(0.0, 0.0, 5.0), 4.0);
    println!(
        "DO_ORBIT (true state, {n} samples on the circle): radial max {:.3} mm, rms {:.3} mm, altitude max {:.3} mm",
        max * 1e3,
        rms * 1e3,
        dz * 1e3
    );
    assert!(n > 200, "{n}");
    assert!(max < 0.10, "radial error {max}");
    // Counter-clockwise seen from above: the angle grows.
    let ang = |p: &Vector3<f64>| p.y.atan2(p.x);
    let k = track.len() - 1;
    let da = quadsitl::math::wrap_pi(ang(&track[k]) - ang(&track[k - 20]));
    assert!(da > 0.0, "counter-clockwise: {da}");
    // Hold ends the orbit; the status stops.
    assert_eq!(set_mode(&mut c, 4, 3), MavResult::MAV_RESULT_ACCEPTED);
    c.pump(Duration::from_millis(600));
    let more = c.pump(Duration::from_millis(1500));
    assert!(!more
        .iter()
        .any(|m| matches!(m, MavMessage::ORBIT_EXECUTION_STATUS(_))));
    assert_eq!(h.status().mode, Some(FlightMode::Hold));
}

fn local_sp(mask: u16, p: Vector3<f64>, v: Vector3<f64>, a: Vector3<f64>) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        x: p.x as f32,
        y: p.y as f32,
        z: p.z as f32,
        vx: v.x as f32,
        vy: v.y as f32,
        vz: v.z as f32,
        afx: a.x as f32,
        afy: a.y as f32,
        afz: a.z as f32,
        yaw: 0.0,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(mask),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

#[test]
fn offboard_stream_enters_tracks_and_times_out_to_hold() {
    // Centimetre checks of the true track: the paper's measurement. The
    // commander's own offboard-loss failsafe (COM_OF_LOSS_T, 1 s of sim
    // time) is 0.5 s of wall time at speed 2, the link's STREAM_TIMEOUT
    // exactly, and the pacer can run a few microseconds ahead of the wall
    // clock: it once fired first (499.994 ms). This test times the link's
    // wall-clock timeout, so the sim-time failsafe is moved out of its way
    // (tests/failsafes.rs times that one).
    let mut p = paper();
    p.set("COM_OF_LOSS_T", 5.0).unwrap();
    let (h, addr) = start_with(2.0, p);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    assert_eq!(arm(&mut c), MavResult::MAV_RESULT_ACCEPTED);
    let a = c.command_long(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [NAN, NAN, NAN, NAN, NAN, NAN, HOME_ALT + 3.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(wait_status(&h, &mut c, Duration::from_secs(10), |s| {
        s.mode == Some(FlightMode::Hold) && s.in_air
    }));
    // No stream: OFFBOARD is refused with a reason.
    assert_eq!(set_mode(&mut c, 6, 0), MavResult::MAV_RESULT_DENIED);
    c.pump(Duration::from_millis(100));
    assert!(
        c.texts().iter().any(|t| t.contains("no setpoint stream")),
        "{:?}",
        c.texts()
    );
    // The paper's sinusoid along north, 1 m amplitude, 0.5 rad/s, at 3 m,
    // streamed at 20 Hz (wall) with velocity and acceleration feed-forward
    // (type_mask 0xC00: yaw and yaw rate ignored).
    let (amp, w, alt) = (1.0, 0.5, 3.0);
    let sine = |t: f64| {
        (
            Vector3::new(amp * (w * t).sin(), 0.0, -alt),
            Vector3::new(amp * w * (w * t).cos(), 0.0, 0.0),
            Vector3::new(-amp * w * w * (w * t).sin(), 0.0, 0.0),
        )
    };
    let t_start = h.status().sim_time;
    let mut errs = Vec::new();
    let mut echoes = Vec::new();
    let mut entered = false;
    let end = Instant::now() + Duration::from_secs(14);
    let mut next = Instant::now();
    let mut last_sent = next;
    while Instant::now() < end {
        if Instant::now() >= next {
            next += Duration::from_millis(50);
            let s = h.status();
            let (p, v, a) = sine(s.sim_time - t_start);
            last_sent = Instant::now();
            c.send(&local_sp(0xC00, p, v, a));
            if !entered {
                assert_eq!(set_mode(&mut c, 6, 0), MavResult::MAV_RESULT_ACCEPTED);
                entered = true;
            }
            // After 10 s of sim time the entry transient is over.
            if s.sim_time - t_start > 10.0 {
                let (p, _, _) = sine(s.sim_time - t_start);
                let truth_ned =
                    Vector3::new(s.truth.pos_enu.y, s.truth.pos_enu.x, -s.truth.pos_enu.z);
                errs.push((truth_ned - p).norm());
            }
        }
        for m in c.pump(Duration::from_millis(5)) {
            if let MavMessage::POSITION_TARGET_LOCAL_NED(t) = m {
                echoes.push(t);
            }
        }
    }
    assert_eq!(h.status().mode, Some(FlightMode::Offboard));
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    let max = errs.iter().cloned().fold(0.0, f64::max);
    println!(
        "offboard sinusoid (true state vs setpoint, {} samples): rms {:.1} mm, max {:.1} mm",
        errs.len(),
        rms * 1e3,
        max * 1e3
    );
    assert!(errs.len() > 100);
    assert!(rms < 0.05 && max < 0.10, "{rms} {max}");
    // The echo is the tracked reference: on the sinusoid's line.
    let last = echoes.last().expect("POSITION_TARGET_LOCAL_NED");
    assert!(
        (last.z + alt as f32).abs() < 0.05 && last.y.abs() < 0.05,
        "{last:?}"
    );
    // Stop streaming: Hold STREAM_TIMEOUT of wall time after the last
    // setpoint, never earlier (the daemon heard it no earlier than it left).
    // Timed from that setpoint, not from the end of the loop as before (up to
    // 55 ms later), so the lower bound is the timeout itself. The upper one
    // leaves the 450 ms it left before for this thread's 50 ms polling and
    // the wake-up of a daemon on a loaded machine.
    assert!(wait_status(&h, &mut c, Duration::from_secs(2), |s| {
        s.mode == Some(FlightMode::Hold)
    }));
    let dt = last_sent.elapsed();
    let timeout = quadsitl::link::offboard::STREAM_TIMEOUT;
    assert!(
        dt >= timeout && dt < timeout + Duration::from_millis(450),
        "{dt:?}"
    );
    c.pump(Duration::from_millis(300));
    assert!(c
        .texts()
        .iter()
        .any(|t| t.contains("Offboard setpoints lost")));
}

#[test]
fn a_preloaded_mission_downloads_as_loaded() {
    let file = MissionFile::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/missions/survey.plan"
    )))
    .unwrap();
    let mut cfg = quadsitl::daemon::Config::new(
        quadsitl::params::Params::default(),
        quadsitl::control::ControllerKind::ALL[0],
    );
    cfg.links = vec!["udpin:127.0.0.1:0".parse().unwrap()];
    cfg.mission = Some(file.items.clone());
    let h = quadsitl::daemon::spawn(cfg).unwrap();
    let mut c = Client::new(h.local_addrs[0]);
    c.heartbeat_of_vehicle();
    let back = download(&mut c);
    assert_eq!(back.len(), file.items.len());
    for (a, b) in back.iter().zip(&file.items) {
        assert!(same(a, b));
    }
    let mc = mission_current(&mut c);
    assert_eq!(mc.total as usize, file.items.len());
}

fn it(seq: u16, frame: u8, cmd: u16, p: [f32; 4], n_m: f64, e_m: f64, z: f32) -> MissionItem {
    // Positions as metres from home (EPFL) through the same tangent plane.
    let ltp = quadsitl::link::Ltp::new(quadsitl::daemon::DEFAULT_HOME);
    let g = ltp.to_geo(&Vector3::new(e_m, n_m, 0.0));
    let mut i = MissionItem::new(seq, frame, cmd);
    (i.param1, i.param2, i.param3, i.param4) = (p[0], p[1], p[2], p[3]);
    if frame != 2 {
        i.x = MissionItem::encode_coord(frame, g.lat_deg);
        i.y = MissionItem::encode_coord(frame, g.lon_deg);
    }
    i.z = z;
    i.current = u8::from(seq == 0);
    i
}

#[test]
fn hold_pauses_the_mission_and_set_mode_resumes_it() {
    // Centimetre checks of the true track: the paper's measurement.
    let (h, addr) = start_with(5.0, paper());
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    let items = vec![
        it(0, 3, 22, [0.0, 0.0, 0.0, NAN], 0.0, 0.0, 3.0),
        // 30 m: long enough to reach MPC_XY_CRUISE (5 m/s, PX4's) and brake short of it.
        it(1, 3, 16, [0.0, 0.3, 0.0, NAN], 30.0, 0.0, 3.0),
        // An unknown DO_* item is skipped with a STATUSTEXT.
        it(2, 2, 183, [1.0, 1500.0, 0.0, 0.0], 0.0, 0.0, 0.0),
        it(3, 3, 21, [0.0, 0.0, 0.0, NAN], 30.0, 0.0, 0.0),
    ];
    assert_eq!(
        upload(&mut c, &items),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    // Arm in Hold, then MAV_CMD_MISSION_START: the mission's takeoff lifts off.
    assert_eq!(arm(&mut c), MavResult::MAV_RESULT_ACCEPTED);
    let a = c.command_long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]);
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    // On the way to the waypoint: Hold.
    assert!(wait_status(&h, &mut c, Duration::from_secs(20), |s| {
        s.truth.pos_enu.y > 5.0
    }));
    assert_eq!(set_mode(&mut c, 4, 3), MavResult::MAV_RESULT_ACCEPTED);
    let paused = c.wait(Duration::from_secs(3), |m| match m {
        MavMessage::MISSION_CURRENT(d) if d.mission_state == MissionState::MISSION_STATE_PAUSED => {
            Some(d.seq)
        }
        _ => None,
    });
    assert_eq!(paused, Some(1));
    c.pump(Duration::from_millis(1500));
    let stopped = h.status().truth;
    assert!(stopped.vel_enu.norm() < 0.05, "{:?}", stopped.vel_enu);
    // Braking from 5 m/s at MPC_ACC_HOR takes about v²/a = 8 m.
    assert!(stopped.pos_enu.y < 20.0, "{:?}", stopped.pos_enu);
    // QGC resumes with the legacy SET_MODE (AUTO.MISSION custom mode).
    c.send(&MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: 4 << 16 | 4 << 24,
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    }));
    let end = Instant::now() + Duration::from_secs(30);
    let mut complete = false;
    while Instant::now() < end {
        for m in c.pump(Duration::from_millis(50)) {
            if let MavMessage::MISSION_CURRENT(d) = m {
                complete |= d.mission_state == MissionState::MISSION_STATE_COMPLETE;
            }
        }
        if complete && !h.status().armed {
            break;
        }
    }
    assert!(complete && !h.status().armed, "{:?}", c.texts());
    let p = h.status().truth.pos_enu;
    assert!(
        (p - Vector3::new(0.0, 30.0, 0.0)).norm() < 0.3,
        "landed at the last item: {p}"
    );
    assert!(
        c.texts()
            .iter()
            .any(|t| t.contains("item 2") && t.contains("not supported")),
        "{:?}",
        c.texts()
    );
}

#[test]
fn wild_mission_and_offboard_messages_break_nothing() {
    let (h, addr) = start(1.0);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut rnd = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let wild = [
        f32::NAN,
        f32::INFINITY,
        -f32::INFINITY,
        f32::MAX,
        -1e30,
        0.0,
        -1.0,
        4.0,
    ];
    let ints = [i32::MAX, i32::MIN, 0, 465_191_000, -900_000_000];
    let seqs = [0u16, 1, 2, u16::MAX, u16::MAX - 1, 1999, 2000];
    for k in 0..600 {
        let f = |r: u64| wild[(r % wild.len() as u64) as usize];
        let msg = match k % 6 {
            0 => count(seqs[(rnd() % seqs.len() as u64) as usize]),
            1 | 2 => {
                let mut it = MissionItem::new(
                    seqs[(rnd() % seqs.len() as u64) as usize],
                    [0u8, 1, 2, 3, 5, 6, 10][(rnd() % 7) as usize],
                    [16u16, 17, 18, 19, 20, 21, 22, 177, 178, 183][(rnd() % 10) as usize],
                );
                (it.param1, it.param2, it.param3, it.param4) =
                    (f(rnd()), f(rnd()), f(rnd()), f(rnd()));
                (it.x, it.y, it.z) = (
                    ints[(rnd() % ints.len() as u64) as usize],
                    ints[(rnd() % ints.len() as u64) as usize],
                    f(rnd()),
                );
                MavMessage::MISSION_ITEM_INT(wire(&it))
            }
            3 => MavMessage::MISSION_SET_CURRENT(MISSION_SET_CURRENT_DATA {
                seq: seqs[(rnd() % seqs.len() as u64) as usize],
                target_system: 1,
                target_component: 1,
            }),
            4 => local_sp(
                (rnd() % 4096) as u16,
                Vector3::new(f(rnd()) as f64, f(rnd()) as f64, f(rnd()) as f64),
                Vector3::new(f(rnd()) as f64, f(rnd()) as f64, f(rnd()) as f64),
                Vector3::new(f(rnd()) as f64, f(rnd()) as f64, f(rnd()) as f64),
            ),
            _ => MavMessage::COMMAND_INT(COMMAND_INT_DATA {
                param1: f(rnd()),
                param2: f(rnd()),
                param3: f(rnd()),
                param4: f(rnd()),
                x: ints[(rnd() % ints.len() as u64) as usize],
                y: ints[(rnd() % ints.len() as u64) as usize],
                z: f(rnd()),
                command: MavCmd::MAV_CMD_DO_ORBIT,
                target_system: 1,
                target_component: 1,
                frame: MavFrame::MAV_FRAME_GLOBAL,
                current: 0,
                autocontinue: 0,
            }),
        };
        c.send(&msg);
        if k % 50 == 0 {
            c.pump(Duration::from_millis(20));
        }
    }
    // Still answering, nothing crashed, a good upload still works.
    c.pump(Duration::from_millis(200));
    let all = shipped();
    let (_, good) = all.iter().find(|(n, _)| n.ends_with("hover.plan")).unwrap();
    assert_eq!(upload(&mut c, good), MavMissionResult::MAV_MISSION_ACCEPTED);
    assert_eq!(download(&mut c).len(), good.len());
    let s = h.status();
    assert_eq!(s.faults, 0);
    assert!(!s.armed);
}

#[test]
fn offboard_global_int_positions_use_the_same_tangent_plane() {
    // Centimetre checks of the true track: the paper's measurement.
    let (h, addr) = start_with(5.0, paper());
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    assert_eq!(arm(&mut c), MavResult::MAV_RESULT_ACCEPTED);
    let a = c.command_long(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [NAN, NAN, NAN, NAN, NAN, NAN, HOME_ALT + 3.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(wait_status(&h, &mut c, Duration::from_secs(10), |s| {
        s.mode == Some(FlightMode::Hold) && s.in_air
    }));
    // 2 m east, 1 m north of home, 4 m above it (relative-altitude frame),
    // position only with a yaw (MAVSDK's 0x9F8 mask).
    let ltp = quadsitl::link::Ltp::new(quadsitl::daemon::DEFAULT_HOME);
    let goal = Vector3::new(2.0, 1.0, 4.0);
    let g = ltp.to_geo(&goal);
    let sp = MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        time_boot_ms: 0,
        lat_int: (g.lat_deg * 1e7).round() as i32,
        lon_int: (g.lon_deg * 1e7).round() as i32,
        alt: 4.0,
        vx: 0.0,
        vy: 0.0,
        vz: 0.0,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: 0.0,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(0x9F8),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    });
    let end = Instant::now() + Duration::from_secs(6);
    let mut entered = false;
    while Instant::now() < end {
        c.send(&sp);
        if !entered {
            c.pump(Duration::from_millis(60));
            assert_eq!(set_mode(&mut c, 6, 0), MavResult::MAV_RESULT_ACCEPTED);
            entered = true;
        }
        c.pump(Duration::from_millis(50));
    }
    let s = h.status();
    assert_eq!(s.mode, Some(FlightMode::Offboard));
    // Within a centimetre (the 1e-7 degree grid is about 1 cm).
    assert!(
        (s.truth.pos_enu - goal).norm() < 0.02,
        "{} vs {goal}",
        s.truth.pos_enu
    );
    // Yaw 0 in NED = facing north = π/2 in ENU.
    assert!(
        (s.truth.euler.z - std::f64::consts::FRAC_PI_2).abs() < 0.02,
        "{}",
        s.truth.euler.z
    );
}
