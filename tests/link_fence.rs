//! Issue 13 item 3 over loopback UDP: fence and rally uploads are stored,
//! downloaded exactly, persisted with the mission across a restart; a
//! mission that would cross an exclusion zone is refused with
//! MAV_MISSION_INVALID and a STATUSTEXT naming the item; bad fence items are
//! refused naming theirs, the previous fence kept.

use crate::common;

use std::time::Duration;

use common::mission::*;
use common::*;
use mavlink::dialects::common::*;
use nalgebra::Vector3;
use quadsitl::math::geo::LocalFrame;
use quadsitl::mission::fence::{cmd, kind};
use quadsitl::mission::{frame, MissionItem};

/// An item at local ENU `(e, n)` m from the daemon's home, global frame.
fn at(seq: u16, mission_type: u8, command: u16, p1: f32, e: f64, n: f64, z: f32) -> MissionItem {
    let lf = LocalFrame::new(quadsitl::daemon::DEFAULT_HOME);
    let g = lf.to_geodetic(&Vector3::new(e, n, 0.0));
    let f = frame::GLOBAL_RELATIVE_ALT_INT;
    let mut it = MissionItem::new(seq, f, command);
    it.param1 = p1;
    it.x = MissionItem::encode_coord(f, g.lat_deg);
    it.y = MissionItem::encode_coord(f, g.lon_deg);
    it.z = z;
    it.mission_type = mission_type;
    it
}

/// An inclusion square of half side 50 m around home and an exclusion
/// circle of 6 m radius 20 m east.
fn fence() -> Vec<MissionItem> {
    let mut v: Vec<MissionItem> = [(-50.0, -50.0), (50.0, -50.0), (50.0, 50.0), (-50.0, 50.0)]
        .iter()
        .enumerate()
        .map(|(k, (e, n))| {
            at(
                k as u16,
                kind::FENCE,
                cmd::FENCE_POLYGON_VERTEX_INCLUSION,
                4.0,
                *e,
                *n,
                0.0,
            )
        })
        .collect();
    v.push(at(
        4,
        kind::FENCE,
        cmd::FENCE_CIRCLE_EXCLUSION,
        6.0,
        20.0,
        0.0,
        0.0,
    ));
    v
}

fn rally() -> Vec<MissionItem> {
    vec![
        at(0, kind::RALLY, cmd::RALLY_POINT, 0.0, -30.0, 10.0, 0.0),
        at(1, kind::RALLY, cmd::RALLY_POINT, 0.0, 10.0, 30.0, 5.0),
    ]
}

fn mission(east: f64) -> Vec<MissionItem> {
    let mut t = MissionItem::new(0, frame::GLOBAL_RELATIVE_ALT_INT, 22);
    t.z = 5.0;
    vec![t, at(1, kind::MISSION, 16, 0.0, east, 0.0, 5.0)]
}

fn assert_same(back: &[MISSION_ITEM_INT_DATA], sent: &[MissionItem]) {
    assert_eq!(back.len(), sent.len());
    for (a, b) in back.iter().zip(sent) {
        assert!(same(a, b), "{a:?} vs {b:?}");
        assert_eq!(a.mission_type as u8, b.mission_type);
    }
}

#[test]
fn fence_and_rally_round_trip_refuse_crossing_missions_and_survive_a_restart() {
    let dir = temp_dir("fence");
    let (h, addr) = start_in(4.0, &dir);
    let mut c = Client::new(addr);
    let hb = c.heartbeat_of_vehicle();
    let caps = MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
        | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY;
    let _ = hb;
    let v = c.request_message(148);
    assert_eq!(v, MavResult::MAV_RESULT_ACCEPTED);
    let ver = c
        .wait(Duration::from_secs(2), |m| match m {
            MavMessage::AUTOPILOT_VERSION(v) => Some(v.capabilities),
            _ => None,
        })
        .expect("AUTOPILOT_VERSION");
    assert!(ver.contains(caps), "{ver:?}");

    assert_eq!(
        upload(&mut c, &fence()),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    assert_eq!(
        upload(&mut c, &rally()),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    assert_same(
        &download_of(&mut c, MavMissionType::MAV_MISSION_TYPE_FENCE),
        &fence(),
    );
    assert_same(
        &download_of(&mut c, MavMissionType::MAV_MISSION_TYPE_RALLY),
        &rally(),
    );

    // A mission beside the exclusion zone is accepted; one through it is
    // refused naming item 1 and the fence item, and the first one stays.
    let north = {
        let mut m = mission(0.0);
        m[1] = at(1, kind::MISSION, 16, 0.0, 0.0, 30.0, 5.0);
        m
    };
    assert_eq!(
        upload(&mut c, &north),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    let before = c.texts().len();
    assert_eq!(
        upload(&mut c, &mission(40.0)),
        MavMissionResult::MAV_MISSION_INVALID
    );
    c.pump(Duration::from_millis(200));
    let texts = c.texts();
    assert!(
        texts[before..]
            .iter()
            .any(|t| t.contains("Mission refused: item 1") && t.contains("in exclusion item 4")),
        "{texts:?}"
    );
    // Leaving the inclusion square is refused too.
    let mut out = mission(0.0);
    out[1] = at(1, kind::MISSION, 16, 0.0, -10.0, 70.0, 5.0);
    assert_eq!(upload(&mut c, &out), MavMissionResult::MAV_MISSION_INVALID);
    assert_same(&download(&mut c), &north);

    // A polygon whose vertex count disagrees: refused naming the item, the
    // fence kept.
    let mut bad = fence();
    bad[2].param1 = 5.0;
    let before = c.texts().len();
    assert_eq!(
        upload(&mut c, &bad),
        MavMissionResult::MAV_MISSION_INVALID_PARAM1
    );
    c.pump(Duration::from_millis(200));
    let texts = c.texts();
    assert!(
        texts[before..]
            .iter()
            .any(|t| t.starts_with("Geofence refused: item 2")),
        "{texts:?}"
    );
    assert_same(
        &download_of(&mut c, MavMissionType::MAV_MISSION_TYPE_FENCE),
        &fence(),
    );
    drop(c);
    h.stop();

    // The state dir keeps all three.
    let plan = std::fs::read_to_string(dir.join("mission.plan")).unwrap();
    assert!(plan.contains("\"geoFence\"") && plan.contains("\"rallyPoints\""));
    let (h, addr) = start_in(4.0, &dir);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    let f = download_of(&mut c, MavMissionType::MAV_MISSION_TYPE_FENCE);
    assert_eq!(f.len(), 5);
    for (a, b) in f.iter().zip(&fence()) {
        // Through the .plan's degrees: the same point to 1e-7°.
        assert!(
            (a.x - b.x).abs() <= 1 && (a.y - b.y).abs() <= 1,
            "{a:?} vs {b:?}"
        );
        assert_eq!((a.command as u16, a.param1), (b.command, b.param1));
    }
    let r = download_of(&mut c, MavMissionType::MAV_MISSION_TYPE_RALLY);
    assert_eq!(r.len(), 2);
    assert!((r[1].z - 5.0).abs() < 1e-3);
    assert_eq!(download(&mut c).len(), 2, "the mission too");
    // Clearing the fence only: the crossing mission is now accepted.
    c.send(&MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_FENCE,
    }));
    c.pump(Duration::from_millis(200));
    assert!(download_of(&mut c, MavMissionType::MAV_MISSION_TYPE_FENCE).is_empty());
    assert_eq!(
        download_of(&mut c, MavMissionType::MAV_MISSION_TYPE_RALLY).len(),
        2
    );
    assert_eq!(
        upload(&mut c, &mission(40.0)),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    drop(c);
    h.stop();
    let _ = std::fs::remove_dir_all(&dir);
}
