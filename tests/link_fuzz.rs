//! Fuzz-style robustness: random bytes, truncated and bit-flipped frames,
//! and CRC-valid frames with mutated payloads hit the daemon for a few
//! seconds while it hovers. It must stay up, keep streaming telemetry and
//! keep its position; the garbage shows up in the counters.

#![allow(deprecated)]

use crate::common;

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use common::*;
use mavlink::dialects::common::*;
use mavlink::{MAVLinkV2MessageRaw, MavHeader, Message};
use nalgebra::Vector3;

/// xorshift64*: deterministic, no dependency.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn frame(msg: &MavMessage) -> Vec<u8> {
    let mut v = Vec::new();
    let h = MavHeader {
        system_id: 200,
        component_id: 1,
        sequence: 0,
    };
    mavlink::write_v2_msg(&mut v, h, msg).unwrap();
    v
}

/// A frame of `msg` whose payload bytes are randomised, with a valid CRC so
/// that the payload decoder itself is exercised.
fn mutated_valid(msg: &MavMessage, rng: &mut Rng) -> Vec<u8> {
    let mut raw = MAVLinkV2MessageRaw::new();
    raw.serialize_message(
        MavHeader {
            system_id: 200,
            component_id: 1,
            sequence: 0,
        },
        msg,
    );
    let hl = raw.header().len();
    let plen = raw.payload_length() as usize;
    let b = raw.as_mut_slice();
    for k in 0..plen {
        if rng.below(3) == 0 {
            b[1 + hl + k] = rng.next() as u8;
        }
    }
    let crc = mavlink::calculate_crc(
        &b[1..1 + hl + plen],
        MavMessage::extra_crc(msg.message_id()),
    );
    b[1 + hl + plen..1 + hl + plen + 2].copy_from_slice(&crc.to_le_bytes());
    b[..1 + hl + plen + 2].to_vec()
}

/// A COMMAND_LONG for `cmd` with random bits in its seven float params (the
/// command id and target stay), CRC-valid: exercises the NaN/inf/huge-value
/// paths of the command handlers.
fn command_random_params(cmd: MavCmd, rng: &mut Rng) -> Vec<u8> {
    let f = |rng: &mut Rng| f32::from_bits(rng.next() as u32);
    let m = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: f(rng),
        param2: f(rng),
        param3: f(rng),
        param4: f(rng),
        param5: f(rng),
        param6: f(rng),
        param7: f(rng),
        command: cmd,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    });
    frame(&m)
}

#[test]
fn garbage_while_hovering_changes_nothing() {
    // Centimetre checks of the true track: the paper's measurement.
    let (h, addr) = start_with(5.0, paper());
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    c.arm();
    let a = c.command_long(MavCmd::MAV_CMD_NAV_TAKEOFF, [NAN; 7]);
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(wait_status(&h, &mut c, Duration::from_secs(5), |s| {
        s.mode == Some(quadsitl::flight::FlightMode::Hold) && s.in_air
    }));
    let hover = h.status().truth.pos_enu;

    // Harmless to the flight even when their payload is random.
    let harmless = [
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        MavMessage::PING(PING_DATA::default()),
        MavMessage::TIMESYNC(TIMESYNC_DATA::default()),
        MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA::default()),
        MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA::default()),
        MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA::default()),
    ];
    // Dangerous if they decoded: only ever sent with a broken CRC.
    let dangerous = [
        frame(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 0.0,
            param2: 21196.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })),
        frame(&MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 15.0,
            target_system: 1,
            target_component: 1,
            param_id: "SIM_MOT_FAIL".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })),
    ];
    let fuzzer = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let t0 = Instant::now();
    let mut sent = 0usize;
    let mut telemetry = 0usize;
    while t0.elapsed() < Duration::from_secs(3) {
        for _ in 0..20 {
            let pkt: Vec<u8> = match rng.below(6) {
                0 => (0..rng.below(600)).map(|_| rng.next() as u8).collect(),
                1 => {
                    // Markers with random lengths, the resynchronisation worst case.
                    (0..rng.below(300))
                        .map(|_| {
                            if rng.below(4) == 0 {
                                0xFD
                            } else {
                                rng.next() as u8
                            }
                        })
                        .collect()
                }
                2 => {
                    let mut f = dangerous[rng.below(dangerous.len())].clone();
                    let k = rng.below(f.len());
                    f[k] ^= 1 << rng.below(8);
                    if f.len() > 12 && rng.below(2) == 0 {
                        f.truncate(rng.below(f.len()));
                    }
                    f
                }
                3 => {
                    let m = &harmless[rng.below(harmless.len())];
                    mutated_valid(m, &mut rng)
                }
                4 => {
                    let cmds = [
                        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                        MavCmd::MAV_CMD_REQUEST_MESSAGE,
                        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
                        MavCmd::MAV_CMD_NAV_TAKEOFF,
                    ];
                    command_random_params(cmds[rng.below(cmds.len())], &mut rng)
                }
                _ => {
                    // Valid frames glued to garbage in one datagram.
                    let mut v: Vec<u8> = (0..rng.below(20)).map(|_| rng.next() as u8).collect();
                    v.extend(frame(&harmless[rng.below(harmless.len())]));
                    v.extend((0..rng.below(20)).map(|_| rng.next() as u8));
                    v
                }
            };
            let _ = fuzzer.send_to(&pkt, addr);
            sent += 1;
        }
        telemetry += c
            .pump(Duration::from_millis(10))
            .iter()
            .filter(|m| {
                matches!(
                    m,
                    MavMessage::ATTITUDE(_) | MavMessage::GLOBAL_POSITION_INT(_)
                )
            })
            .count();
    }
    let s = h.status();
    assert!(s.armed && s.in_air, "still flying");
    assert!(
        (s.truth.pos_enu - hover).norm() < 0.1
            && (hover - Vector3::new(0.0, 0.0, 2.5)).norm() < 0.2,
        "position kept: {:?} vs {hover:?}",
        s.truth.pos_enu
    );
    assert!(
        telemetry > 60,
        "telemetry kept flowing ({telemetry} in 3 s)"
    );
    assert!(s.stats.dropped_bytes > 10_000, "{:?}", s.stats);
    assert!(
        s.stats.datagrams as usize >= sent / 2,
        "{:?} of {sent}",
        s.stats
    );
    // And the daemon still answers commands.
    let a = c.command_long(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
}
