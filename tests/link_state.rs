//! Issue 12, persistence (SPEC §10 `--state-dir`): parameters set over
//! MAVLink and the last accepted mission come back identical after a
//! restart; a truncated state file is reported to the client, set aside as
//! `*.bad`, and the rest of the state is restored.

use crate::common;

use std::time::Duration;

use common::mission::*;
use common::*;
use mavlink::dialects::common::*;
use quadsitl::mission::MissionFile;

fn set_param(c: &mut Client, name: &str, value: f32, kind: MavParamType) -> PARAM_VALUE_DATA {
    c.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: kind,
    }));
    c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::PARAM_VALUE(v) if v.param_id.to_str().unwrap_or("") == name => Some(v.clone()),
        _ => None,
    })
    .unwrap_or_else(|| panic!("no PARAM_VALUE for {name}"))
}

fn read_param(c: &mut Client, name: &str) -> PARAM_VALUE_DATA {
    c.send(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
    }));
    c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::PARAM_VALUE(v) if v.param_id.to_str().unwrap_or("") == name => Some(v.clone()),
        _ => None,
    })
    .unwrap_or_else(|| panic!("no PARAM_VALUE for {name}"))
}

const CHANGED: [(&str, f32, MavParamType); 3] = [
    ("MIS_TAKEOFF_ALT", 7.3, MavParamType::MAV_PARAM_TYPE_REAL32),
    ("MPC_XY_CRUISE", 3.7, MavParamType::MAV_PARAM_TYPE_REAL32),
    // An INT32 whose bits sit in the float field (bytewise encoding).
    ("NAV_DLL_ACT", 2.8e-45, MavParamType::MAV_PARAM_TYPE_INT32),
];

#[test]
fn parameters_and_mission_survive_a_restart_and_a_truncated_file_is_set_aside() {
    let dir = temp_dir("state");
    let items = MissionFile::load(std::path::Path::new("missions/survey.plan"))
        .expect("shipped mission")
        .items;
    assert!(items.len() > 3, "{} items", items.len());

    // First life: change three parameters and upload a mission.
    let (h, addr) = start_in(4.0, &dir);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    let mut echoed = Vec::new();
    for (name, v, kind) in CHANGED {
        echoed.push(set_param(&mut c, name, v, kind));
    }
    assert_eq!(
        upload(&mut c, &items),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    drop(c);
    h.stop();
    assert!(dir.join("params.params").exists() && dir.join("mission.plan").exists());

    // Second life: everything comes back bit for bit.
    let (h, addr) = start_in(4.0, &dir);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    for ((name, _, _), e) in CHANGED.iter().zip(&echoed) {
        let v = read_param(&mut c, name);
        assert_eq!(v.param_value.to_bits(), e.param_value.to_bits(), "{name}");
        assert_eq!(v.param_type, e.param_type, "{name}");
    }
    let back = download(&mut c);
    assert_eq!(back.len(), items.len());
    for (a, b) in back.iter().zip(&items) {
        assert!(same(a, b), "{a:?} vs {b:?}");
    }
    drop(c);
    h.stop();

    // A parameter file cut short: reported, set aside, defaults for the
    // parameters, and the mission is still there.
    let pp = dir.join("params.params");
    let text = std::fs::read_to_string(&pp).unwrap();
    std::fs::write(&pp, &text[..text.len() - 10]).unwrap();
    let (h, addr) = start_in(4.0, &dir);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    c.pump(Duration::from_millis(300));
    assert!(
        c.texts()
            .iter()
            .any(|t| t.contains("params.params") && t.contains(".bad")),
        "{:?}",
        c.texts()
    );
    assert!(dir.join("params.params.bad").exists());
    let v = read_param(&mut c, "MIS_TAKEOFF_ALT");
    assert_eq!(v.param_value, 2.5, "the default");
    let back = download(&mut c);
    assert_eq!(back.len(), items.len(), "the mission is not lost");
    // Clearing the mission is kept too.
    c.send(&MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
    }));
    c.wait(Duration::from_secs(2), |m| {
        matches!(m, MavMessage::MISSION_ACK(_)).then_some(())
    })
    .expect("clear ACK");
    drop(c);
    h.stop();
    assert!(!dir.join("mission.plan").exists());
    std::fs::remove_dir_all(&dir).ok();
}
