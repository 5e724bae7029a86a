//! Issue 12, MAVLink 2 message signing (SPEC §10): with a key, a client
//! signing with it (rust-mavlink's own `SigningData`, not the daemon's code)
//! arms; an unsigned client, a client with another key, a replayed capture
//! and bit-flipped signed frames are ignored; everything the daemon sends is
//! signed; the key and timestamp survive a restart; SETUP_SIGNING installs a
//! key. And the target: 0 of 10,000 unsigned, replayed or altered commands
//! executed (through `Link::handle_datagram`, the daemon's receive path).

use crate::common;

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use common::*;
use mavlink::dialects::common::*;
use mavlink::{MAVLinkMessageRaw, MavHeader, MavlinkReader, SigningConfig, SigningData};
use quadsitl::control::ControllerKind;
use quadsitl::daemon::Config;
use quadsitl::flight::{Command, Vehicle};
use quadsitl::link::signing::timestamp_of_unix;
use quadsitl::link::{Autopilot, Ctx, Identity, Link, Out, PeerId};
use quadsitl::params::Params;

const KEY: [u8; 32] = [0x42; 32];
const OTHER: [u8; 32] = [0x17; 32];

fn signer(key: [u8; 32], link_id: u8) -> SigningData {
    SigningData::from_config(SigningConfig::new(key, link_id, true, false))
}

fn arm_msg(arm: bool) -> MavMessage {
    command_long_msg(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [if arm { 1.0 } else { 0.0 }, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        0,
    )
}

fn got_arm_ack(c: &mut Client, within: Duration) -> Option<MavResult> {
    c.wait(within, |m| match m {
        MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
            Some(a.result)
        }
        _ => None,
    })
}

fn keyed(dir: &std::path::Path, key: Option<[u8; 32]>) -> Config {
    let mut cfg = Config::new(Params::default(), ControllerKind::ALL[0]);
    cfg.state_dir = Some(dir.to_path_buf());
    cfg.signing_key = key;
    cfg
}

/// Every frame of the datagrams received for `d`, raw.
fn raw_frames(sock: &UdpSocket, d: Duration) -> Vec<MAVLinkMessageRaw> {
    let end = Instant::now() + d;
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    while Instant::now() < end {
        if let Ok((n, _)) = sock.recv_from(&mut buf) {
            let mut r = MavlinkReader::new(&buf[..n]);
            while let Ok(f) = r.read_any_raw_message::<MavMessage>() {
                out.push(f);
            }
        }
    }
    out
}

#[test]
fn signed_client_arms_unsigned_and_replayed_are_ignored_and_the_key_survives_a_restart() {
    let dir = temp_dir("signing");
    let (h, addr) = start_cfg(1.0, keyed(&dir, Some(KEY)));

    // The unsigned client sees the vehicle (signed heartbeats parse without a
    // key) but its arm command is neither ACKed nor executed.
    let mut plain = Client::new(addr);
    plain.heartbeat_of_vehicle();
    plain.send(&arm_msg(true));
    assert_eq!(got_arm_ack(&mut plain, Duration::from_millis(1500)), None);
    assert!(!h.status().armed);
    // Another key: the same.
    let mut wrong = Client::with_ids(addr, 254, 190);
    wrong.signer = Some(signer(OTHER, 0));
    wrong.send(&arm_msg(true));
    assert_eq!(got_arm_ack(&mut wrong, Duration::from_millis(1000)), None);
    assert!(!h.status().armed);

    // The signed client arms; the daemon's frames to it are signed with the key.
    let mut gcs = Client::with_ids(addr, 253, 190);
    gcs.signer = Some(signer(KEY, 1));
    gcs.heartbeat();
    gcs.send(&arm_msg(true));
    let captured_arm = gcs.last_sent.clone();
    assert_eq!(
        got_arm_ack(&mut gcs, Duration::from_secs(2)),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert!(wait_status(&h, &mut gcs, Duration::from_secs(2), |s| s.armed));
    let check = signer(KEY, 0);
    let frames = raw_frames(&gcs.sock, Duration::from_millis(1200));
    assert!(frames.len() > 5, "{} frames", frames.len());
    for f in &frames {
        let MAVLinkMessageRaw::V2(r) = f else {
            panic!("a MAVLink 1 frame from the daemon")
        };
        assert!(
            check.verify_signature(r),
            "frame {} not signed",
            r.message_id()
        );
    }
    gcs.send(&arm_msg(false));
    assert_eq!(
        got_arm_ack(&mut gcs, Duration::from_secs(2)),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert!(wait_status(&h, &mut gcs, Duration::from_secs(2), |s| !s.armed));

    // The captured arm, replayed from the client's own port and from another.
    gcs.send_raw(&captured_arm);
    plain.send_raw(&captured_arm);
    assert_eq!(got_arm_ack(&mut gcs, Duration::from_millis(1000)), None);
    assert!(!h.status().armed);
    let st = h.status().signing;
    assert!(st.unsigned_refused >= 1, "{st:?}");
    assert!(st.bad_signature >= 1, "{st:?}");
    assert_eq!(st.replayed, 2, "{st:?}");
    // The refusals are reported (STATUSTEXT, at most one per 10 s: the
    // unsigned client was there for the first).
    plain.pump(Duration::from_millis(200));
    assert!(
        plain
            .texts()
            .iter()
            .any(|t| t.starts_with("Signing: ignored")),
        "{:?}",
        plain.texts()
    );
    let last_ts = frames
        .iter()
        .filter_map(|f| match f {
            MAVLinkMessageRaw::V2(r) => Some(r.signature_timestamp()),
            _ => None,
        })
        .max()
        .unwrap();
    h.stop();

    // Kept: 0600, and a restart without --signing-key still requires it, with
    // timestamps past the old ones (the old capture stays a replay).
    let key_file = dir.join("signing.key");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&key_file).unwrap().permissions().mode();
        assert_eq!(mode & 0o777, 0o600);
    }
    let (h, addr) = start_cfg(1.0, keyed(&dir, None));
    let mut plain = Client::new(addr);
    plain.send(&arm_msg(true));
    assert_eq!(got_arm_ack(&mut plain, Duration::from_millis(1000)), None);
    let mut gcs = Client::with_ids(addr, 253, 190);
    gcs.signer = Some(signer(KEY, 1));
    gcs.send_raw(&captured_arm);
    assert_eq!(got_arm_ack(&mut gcs, Duration::from_millis(1000)), None);
    assert_eq!(h.status().signing.replayed, 1);
    let frames = raw_frames(&gcs.sock, Duration::from_millis(1200));
    let first = frames
        .iter()
        .filter_map(|f| match f {
            MAVLinkMessageRaw::V2(r) if check.verify_signature(r) => Some(r.signature_timestamp()),
            _ => None,
        })
        .min()
        .expect("signed frames after the restart");
    assert!(first > last_ts, "timestamp {first} not past {last_ts}");
    gcs.send(&arm_msg(true));
    assert_eq!(
        got_arm_ack(&mut gcs, Duration::from_secs(2)),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    h.stop();
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_sender_without_the_key_is_not_streamed_to() {
    // MAV_SIGN_CFG 2 refuses every unsigned frame: a sender without the key
    // (a spoofed source address, say) must not become a peer that the
    // telemetry is streamed to, which would make the vehicle a reflector.
    let dir = temp_dir("signing-peers");
    let mut cfg = keyed(&dir, Some(KEY));
    cfg.params.set("MAV_SIGN_CFG", 2.0).unwrap();
    let (h, addr) = start_cfg(1.0, cfg);
    let mut plain = Client::new(addr);
    plain.send(&arm_msg(true));
    let mut wrong = Client::with_ids(addr, 254, 190);
    wrong.signer = Some(signer(OTHER, 0));
    wrong.heartbeat();
    // Nor does a datagram with no frame in it: garbage, empty, oversized.
    let junk: Vec<UdpSocket> = (0..3)
        .map(|_| {
            let s = UdpSocket::bind("127.0.0.1:0").unwrap();
            s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
            s
        })
        .collect();
    junk[0].send_to(&[0x55; 40], addr).unwrap();
    junk[1].send_to(&[], addr).unwrap();
    junk[2].send_to(&[0xFD; 6000], addr).unwrap();
    let mut senders = vec![("unsigned", &plain.sock), ("foreign key", &wrong.sock)];
    senders.extend(["garbage", "empty", "oversized"].into_iter().zip(&junk));
    for (who, sock) in senders {
        let n = raw_frames(sock, Duration::from_millis(1200)).len();
        assert_eq!(n, 0, "{who}: {n} frames streamed to it");
    }
    let st = h.status().signing;
    assert!(st.unsigned_refused >= 3 && st.bad_signature >= 1, "{st:?}");
    // The key holder is streamed to.
    let mut gcs = Client::with_ids(addr, 253, 190);
    gcs.signer = Some(signer(KEY, 1));
    gcs.heartbeat();
    let n = raw_frames(&gcs.sock, Duration::from_millis(1200)).len();
    assert!(n > 5, "{n} frames to the key holder");
    h.stop();
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn setup_signing_installs_a_key_that_only_its_holder_can_change() {
    let dir = temp_dir("setup-signing");
    let (h, addr) = start_cfg(1.0, keyed(&dir, None));
    let mut plain = Client::new(addr);
    plain.heartbeat_of_vehicle();
    // The estimator converges before anyone may arm (pre-arm check).
    assert!(plain.wait_ready(Duration::from_secs(30)));
    let now_ts = timestamp_of_unix(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap(),
    );
    let setup = |key: [u8; 32]| {
        MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
            initial_timestamp: now_ts,
            target_system: 1,
            target_component: 1,
            secret_key: key,
        })
    };
    plain.send(&setup(KEY));
    assert!(plain
        .wait(Duration::from_secs(2), |m| match m {
            MavMessage::STATUSTEXT(s) if s.text.to_str().unwrap_or("").contains("key set") =>
                Some(()),
            _ => None,
        })
        .is_some());
    // From now on the unsigned client is ignored, also when it tries to
    // replace the key.
    plain.send(&setup(OTHER));
    plain.send(&arm_msg(true));
    assert_eq!(got_arm_ack(&mut plain, Duration::from_millis(1000)), None);
    let mut gcs = Client::with_ids(addr, 253, 190);
    gcs.signer = Some(signer(KEY, 0));
    gcs.send(&arm_msg(true));
    assert_eq!(
        got_arm_ack(&mut gcs, Duration::from_secs(2)),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert!(dir.join("signing.key").exists());
    // The holder removes it (all zeros, timestamp 0): unsigned works again.
    gcs.send(&MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
        initial_timestamp: 0,
        target_system: 1,
        target_component: 1,
        secret_key: [0; 32],
    }));
    gcs.pump(Duration::from_millis(300));
    plain.send(&arm_msg(false));
    assert_eq!(
        got_arm_ack(&mut plain, Duration::from_secs(2)),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert!(!dir.join("signing.key").exists() && !dir.join("signing.streams").exists());
    h.stop();
    std::fs::remove_dir_all(&dir).ok();
}

/// Small deterministic generator (no seed file needed).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        self.0 >> 33
    }
}

fn frame_with(seq: u8, sysid: u8, msg: &MavMessage, s: Option<&SigningData>) -> Vec<u8> {
    let mut buf = Vec::new();
    let h = MavHeader {
        system_id: sysid as u32,
        component_id: 190,
        sequence: seq,
    };
    mavlink::write_v2_msg_signed(&mut buf, h, msg, s).unwrap();
    buf
}

/// The frame with bit `bit` flipped and, when `recrc`, the CRC redone (an
/// attacker can always do that; only the signature stops it).
fn flipped(frame: &[u8], bit: usize, recrc: bool) -> Vec<u8> {
    let mut b = frame.to_vec();
    b[bit / 8] ^= 1 << (bit % 8);
    if recrc && b[0] == 0xFD {
        let plen = b[1] as usize;
        let id = u32::from_le_bytes([b[7], b[8], b[9], 0]);
        if let Some(extra) = Some(<MavMessage as mavlink::Message>::extra_crc(id)) {
            if b.len() >= 12 + plen {
                let crc = mavlink::calculate_crc(&b[1..10 + plen], extra);
                b[10 + plen..12 + plen].copy_from_slice(&crc.to_le_bytes());
            }
        }
    }
    b
}

#[test]
fn none_of_10000_unsigned_replayed_or_altered_commands_is_executed() {
    let mut params = Params::default();
    params.set("MAV_SIGN_CFG", 1.0).unwrap();
    // The link is judged here, not the estimator: this vehicle is never
    // stepped, so it flies the paper's measurement (no convergence wait).
    params.set("SIM_SENSORS", 0.0).unwrap();
    let mut v = Vehicle::new(params, ControllerKind::ALL[0]).unwrap();
    let t0 = Instant::now();
    let mut link = Link::new(
        Identity::new(1, Autopilot::Px4),
        quadsitl::daemon::DEFAULT_HOME,
        t0,
    );
    let wall = timestamp_of_unix(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap(),
    );
    link.signing = quadsitl::link::signing::Signing::new(t0, wall);
    link.signing.set_key(Some(KEY), 0);
    let peer = PeerId {
        link: 0,
        addr: SocketAddr::from(([127, 0, 0, 1], 14550)),
    };
    let gcs = signer(KEY, 0);
    let feed = |link: &mut Link, v: &mut Vehicle, bytes: &[u8]| -> Vec<Out> {
        let mut out = Vec::new();
        let mut ctx = Ctx {
            vehicle: v,
            out: &mut out,
            now: Instant::now(),
        };
        link.handle_datagram(&mut ctx, peer, bytes);
        out
    };
    let acked = |out: &[Out]| {
        out.iter().any(|o| {
            matches!(o.mav(), Some(MavMessage::COMMAND_ACK(a))
                if a.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)
        })
    };
    // Positive control: a signed arm arms (and is ACKed); keep it as the capture.
    let captured = frame_with(0, 255, &arm_msg(true), Some(&gcs));
    assert!(acked(&feed(&mut link, &mut v, &captured)));
    assert!(v.status().armed, "the signed arm must arm");
    v.command(Command::Disarm { force: true }, true).unwrap();
    assert!(!v.status().armed);

    let mut rng = Lcg(12);
    let mut executed = 0;
    let mut kinds = [0u32; 5];
    for k in 0..10_000u32 {
        let seq = (k % 256) as u8;
        let kind = (k % 5) as usize;
        kinds[kind] += 1;
        let bytes = match kind {
            // Unsigned, from the GCS's own ids and from others.
            0 => frame_with(seq, 255 - (k % 3) as u8, &arm_msg(true), None),
            // The captured signed arm, replayed.
            1 => captured.clone(),
            // A fresh signed arm with one bit flipped (CRC left as is).
            2 => {
                let f = frame_with(seq, 255, &arm_msg(true), Some(&gcs));
                let bit = rng.next() as usize % (f.len() * 8);
                flipped(&f, bit, false)
            }
            // A fresh signed arm with one bit flipped after the STX and the
            // CRC redone: only the signature can tell. (Not a bit of the CRC
            // itself: redoing it would undo the flip.)
            3 => {
                let f = frame_with(seq, 255, &arm_msg(true), Some(&gcs));
                let crc_at = 10 + f[1] as usize;
                let mut bit = 8 + rng.next() as usize % ((f.len() - 3) * 8);
                if bit >= crc_at * 8 {
                    bit += 16;
                }
                flipped(&f, bit, true)
            }
            // Signed with another key.
            _ => {
                let other = signer(OTHER, 0);
                frame_with(seq, 255, &arm_msg(true), Some(&other))
            }
        };
        let out = feed(&mut link, &mut v, &bytes);
        if v.status().armed || acked(&out) {
            executed += 1;

            let _ = v.command(Command::Disarm { force: true }, true);
        }
    }
    let st = link.signing.stats;
    println!("10000 tries {kinds:?}: {executed} executed, refused {st:?}");
    assert_eq!(executed, 0, "{st:?}");
    assert_eq!(kinds.iter().sum::<u32>(), 10_000);
    // Each kind really reached the gate (not all stopped by the CRC).
    // (A flip of the signed flag makes a frame unsigned.)
    assert!(st.unsigned_refused >= 2000, "{st:?}");
    assert_eq!(st.replayed, 2000);
    assert!(st.bad_signature >= 4000, "{st:?}");
    // And the signed GCS still commands after all that.
    let ok = frame_with(7, 255, &arm_msg(true), Some(&gcs));
    assert!(acked(&feed(&mut link, &mut v, &ok)));
    assert!(v.status().armed);
}
