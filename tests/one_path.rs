//! One vehicle, one path: a mission flown headless (`quadsitl fly FILE.plan`)
//! is the flight the daemon flies. The daemon side here is the real MAVLink
//! handling (`Link::handle_datagram`: the mission upload protocol, DO_SET_MODE,
//! arming) without sockets, so both runs arm at sim time 0 and step the same
//! `flight::Vehicle`; the true tracks must agree bit for bit.

use std::net::SocketAddr;
use std::path::Path;
use std::time::Instant;

use crate::common;

use mavlink::dialects::common::{MavCmd, MavMessage, MavMissionType, MISSION_COUNT_DATA};
use mavlink::MavHeader;
use nalgebra::Vector3;
use quadsitl::control::ControllerKind;
use quadsitl::flight::{FlightMode, Vehicle};
use quadsitl::fly::{fly_mission, FlyOptions, MISSION_TIME_LIMIT_S};
use quadsitl::link::{Autopilot, Ctx, Identity, Link, Out, PeerId};
use quadsitl::mission::{MissionFile, MissionItem};
use quadsitl::msg::Reference;
use quadsitl::params::Params;

fn frame(seq: &mut u8, msg: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::new();
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: *seq,
    };
    *seq = seq.wrapping_add(1);
    mavlink::write_v2_msg(&mut buf, h, msg).expect("encodes");
    buf
}

fn item(it: &MissionItem) -> MavMessage {
    MavMessage::MISSION_ITEM_INT(common::mission::wire(it))
}

/// Uploads `file` over the link's mission protocol, selects Mission mode and
/// arms, as a ground station does; returns the messages the link answered.
fn upload_and_arm(link: &mut Link, v: &mut Vehicle, file: &MissionFile) -> Vec<MavMessage> {
    let peer = PeerId {
        link: 0,
        addr: SocketAddr::from(([127, 0, 0, 1], 14550)),
    };
    let mut seq = 0u8;
    let mut out: Vec<Out> = Vec::new();
    let mut send = |link: &mut Link, v: &mut Vehicle, out: &mut Vec<Out>, m: &MavMessage| {
        let bytes = frame(&mut seq, m);
        let mut ctx = Ctx {
            vehicle: v,
            out,
            now: Instant::now(),
        };
        assert!(link.handle_datagram(&mut ctx, peer, &bytes));
    };
    let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: file.items.len() as u16,
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        opaque_id: 0,
    });
    send(link, v, &mut out, &count);
    // Answer each MISSION_REQUEST_INT with its item until the vehicle ACKs.
    let mut answered = 0;
    let mut seen = Vec::new();
    while answered < out.len() {
        let msg = out[answered].mav().cloned();
        answered += 1;
        if let Some(MavMessage::MISSION_REQUEST_INT(r)) = &msg {
            let it = &file.items[r.seq as usize];
            send(link, v, &mut out, &item(it));
        }
        seen.extend(msg);
    }
    // PX4 AUTO.MISSION, then arm.
    let mode = common::command_long_msg(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0],
        0,
    );
    send(link, v, &mut out, &mode);
    let arm = common::command_long_msg(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        0,
    );
    send(link, v, &mut out, &arm);
    seen.extend(out[answered..].iter().filter_map(|o| o.mav().cloned()));
    seen
}

#[test]
fn a_mission_headless_is_the_mission_the_daemon_flies() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("missions/circle.plan");
    let file = MissionFile::load(&path).unwrap();
    let mission = file.validate("circle.plan").unwrap();
    let kind = ControllerKind::DEFAULT;

    // Headless: the true track of every step.
    let mut headless: Vec<(Vector3<f64>, Reference)> = Vec::new();
    let mut obs = |v: &Vehicle, r: &Reference| headless.push((v.truth().pos_enu, *r));
    // The paper's measurement on both sides: with the estimator the
    // daemon side would first wait for it to converge (tests/link_sensors.rs).
    let opt = FlyOptions {
        controller: kind,
        overrides: vec![("SIM_SENSORS".into(), 0.0)],
        ..Default::default()
    };
    let report = fly_mission(
        "circle.plan",
        &mission,
        &opt,
        MISSION_TIME_LIMIT_S,
        None,
        Some(&mut obs),
    )
    .unwrap();
    assert!(report.ok, "{}", report.summary());
    assert!(headless.len() > 60_000, "{} steps", headless.len());

    // Daemon side: the same vehicle behind the real MAVLink handlers.
    let mut p = Params::default();
    p.set("SIM_SENSORS", 0.0).unwrap();
    let mut v = Vehicle::new(p, kind).unwrap();
    let mut link = Link::new(Identity::new(1, Autopilot::Px4), file.home, Instant::now());
    let replies = upload_and_arm(&mut link, &mut v, &file);
    let accepted = replies.iter().any(|m| {
        matches!(m, MavMessage::MISSION_ACK(a)
            if a.mavtype == mavlink::dialects::common::MavMissionResult::MAV_MISSION_ACCEPTED)
    });
    assert!(accepted, "upload not accepted: {replies:?}");
    let acks: Vec<_> = replies
        .iter()
        .filter_map(|m| match m {
            MavMessage::COMMAND_ACK(a) => Some(a.result),
            _ => None,
        })
        .collect();
    assert_eq!(
        acks,
        vec![mavlink::dialects::common::MavResult::MAV_RESULT_ACCEPTED; 2],
        "mode and arm"
    );
    assert_eq!(v.commander.mode(), FlightMode::Mission);
    assert!(v.commander.armed());
    assert_eq!(v.sim().steps, 0, "armed at the same sim time as headless");

    for (i, (p, r)) in headless.iter().enumerate() {
        let flown = v.step(true).expect("no fault");
        let truth = v.truth().pos_enu;
        assert_eq!(truth, *p, "true position differs at step {i}");
        if let Some(f) = flown {
            assert_eq!(f, *r, "reference differs at step {i}");
        }
    }
}
