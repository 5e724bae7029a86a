//! Mission protocol: placeholder until the mission server (issue 5) plugs
//! the executor of `src/mission/` in here.
//!
//! For now every `mission_type` (mission, fence, rally) is empty: LIST is
//! answered with COUNT 0 so QGC's connect sequence completes, CLEAR_ALL is
//! acknowledged, an upload is refused with MAV_MISSION_UNSUPPORTED (an empty
//! upload, COUNT 0, is accepted), and MISSION_CURRENT reports no mission.
//! The mission server replaces [`MissionServer`]; the handlers' signatures
//! are the ones the receiver already dispatches to.

use mavlink::dialects::common::{
    MavMessage, MavMissionResult, MavMissionType, MissionState, MISSION_ACK_DATA,
    MISSION_CLEAR_ALL_DATA, MISSION_COUNT_DATA, MISSION_CURRENT_DATA, MISSION_REQUEST_LIST_DATA,
};

use super::{Ctx, Link, Sender};

/// Mission state shared with telemetry (MISSION_CURRENT).
#[derive(Debug, Clone, Default)]
pub struct MissionServer {}

impl MissionServer {
    pub fn mission_current(&self) -> MavMessage {
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq: 0,
            total: 0,
            mission_state: MissionState::MISSION_STATE_NO_MISSION,
            mission_mode: 0,
            mission_id: 0,
            fence_id: 0,
            rally_points_id: 0,
        })
    }
}

fn ack(s: &Sender, kind: MavMissionType, result: MavMissionResult) -> MavMessage {
    MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: s.sysid,
        target_component: s.compid,
        mavtype: result,
        mission_type: kind,
        opaque_id: 0,
    })
}

pub fn handle_mission_request_list(
    _link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &MISSION_REQUEST_LIST_DATA,
) {
    ctx.reply(
        s,
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 0,
            target_system: s.sysid,
            target_component: s.compid,
            mission_type: m.mission_type,
            opaque_id: 0,
        }),
    );
}

pub fn handle_mission_count(_link: &mut Link, ctx: &mut Ctx, s: &Sender, m: &MISSION_COUNT_DATA) {
    let result = if m.count == 0 {
        MavMissionResult::MAV_MISSION_ACCEPTED
    } else {
        MavMissionResult::MAV_MISSION_UNSUPPORTED
    };
    ctx.reply(s, ack(s, m.mission_type, result));
}

pub fn handle_mission_clear_all(
    _link: &mut Link,
    ctx: &mut Ctx,
    s: &Sender,
    m: &MISSION_CLEAR_ALL_DATA,
) {
    ctx.reply(
        s,
        ack(s, m.mission_type, MavMissionResult::MAV_MISSION_ACCEPTED),
    );
}
