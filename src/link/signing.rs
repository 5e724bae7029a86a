//! MAVLink 2 message signing (mavlink.io "Message signing"; SPEC §10).
//!
//! With a secret key the daemon signs every frame it sends and, per
//! `MAV_SIGN_CFG`, refuses what is not signed with that key:
//!
//! - 0: nothing refused (outgoing frames are still signed);
//! - 1: unsigned frames refused except HEARTBEAT and RADIO_STATUS (a radio
//!   modem injects RADIO_STATUS and holds no key; heartbeats let a client
//!   without the key see the vehicle and learn that it must sign);
//! - 2: every unsigned frame refused.
//!
//! A signed frame is accepted when its 48-bit signature (SHA-256 of key,
//! frame and timestamp, computed by rust-mavlink's
//! `MAVLinkV2MessageRaw::calculate_signature`) matches and its timestamp is
//! newer than the last one accepted on its stream (link id, system,
//! component); a new stream must not be more than one minute older than our
//! clock. Anything else is a replay. The crate's `SigningData` is not used
//! for the bookkeeping because it reads the system clock itself and keeps its
//! timestamp private: the daemon must persist that timestamp (so that a
//! restart never reuses one) and the core takes time as an argument.
//!
//! Timestamps are in 10 µs units since 2015-01-01 00:00 UTC. Our clock is
//! the wall time given at start ([`Signing::new`]) advanced by the monotonic
//! `now` of each call, never below the last timestamp used or accepted.
//! A SETUP_SIGNING with an all-zero key and timestamp 0 removes the key.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{HEARTBEAT_DATA, RADIO_STATUS_DATA};
use mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, MessageData};

/// Timestamp units per second (10 µs each).
/// The largest timestamp a signature can carry (48 bits on the wire).
pub const MAX_TIMESTAMP: u64 = (1 << 48) - 1;
pub const UNITS_PER_S: u64 = 100_000;
/// 2015-01-01 00:00:00 UTC as Unix time, s.
pub const EPOCH_2015_UNIX_S: u64 = 1_420_070_400;
/// How much older than our clock a new stream may start.
pub const NEW_STREAM_WINDOW: u64 = 60 * UNITS_PER_S;
/// Streams remembered (only validly signed frames create one; when full the
/// stalest is forgotten).
const MAX_STREAMS: usize = 64;
/// `incompat_flags` bit of a signed frame.
const IFLAG_SIGNED: u8 = 0x01;
/// Link id, 6-byte timestamp, 6-byte signature.
const SIGNATURE_LEN: usize = 13;

/// A 32-byte MAVLink 2 secret key.
pub type Key = [u8; 32];

/// Signing timestamp of a Unix time.
pub fn timestamp_of_unix(since_unix_epoch: Duration) -> u64 {
    let us = since_unix_epoch.as_micros();
    (us.saturating_sub(u128::from(EPOCH_2015_UNIX_S) * 1_000_000) / 10) as u64
}

/// Parses 64 hex digits.
pub fn parse_key(hex: &str) -> Result<Key, String> {
    let hex = hex.trim();
    if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!(
            "signing key: expected 64 hex digits (32 bytes), got {} characters",
            hex.len()
        ));
    }
    let mut k = [0u8; 32];
    for (i, b) in k.iter_mut().enumerate() {
        *b = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
    }
    Ok(k)
}

/// What became of one incoming frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Signed with our key, fresh timestamp.
    Signed,
    /// Unsigned, and allowed (no key, MAV_SIGN_CFG 0, or an exempt message).
    Unsigned,
    /// Unsigned while signing is required.
    RefusedUnsigned,
    /// Signed, but not with our key (or altered on the way).
    BadSignature,
    /// Validly signed but with an old timestamp (a replay).
    Replay,
}

impl Verdict {
    pub fn accepted(self) -> bool {
        matches!(self, Verdict::Signed | Verdict::Unsigned)
    }
}

/// Counts of refused and accepted frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SigningStats {
    pub signed: u64,
    pub unsigned_refused: u64,
    pub bad_signature: u64,
    pub replayed: u64,
}

impl SigningStats {
    pub fn refused(&self) -> u64 {
        self.unsigned_refused + self.bad_signature + self.replayed
    }
}

/// Key, clock and per-stream timestamps.
#[derive(Debug)]
pub struct Signing {
    key: Option<Key>,
    /// Last timestamp used or accepted.
    timestamp: u64,
    /// Wall clock (timestamp units) at an instant.
    anchor: (Instant, u64),
    streams: HashMap<(u8, u32, u8), u64>,
    pub stats: SigningStats,
}

impl Signing {
    /// No key; the clock reads `wall_ts` (signing timestamp units) at `now`.
    pub fn new(now: Instant, wall_ts: u64) -> Self {
        Self {
            key: None,
            timestamp: 0,
            anchor: (now, wall_ts),
            streams: HashMap::new(),
            stats: SigningStats::default(),
        }
    }

    pub fn key(&self) -> Option<&Key> {
        self.key.as_ref()
    }

    /// Installs `key` (None: signing off); our clock is at least `timestamp`
    /// (at most [`MAX_TIMESTAMP`]) afterwards. Forgets every stream: they
    /// were signed with the old key.
    pub fn set_key(&mut self, key: Option<Key>, timestamp: u64) {
        self.key = key;
        self.timestamp = self.timestamp.max(timestamp.min(MAX_TIMESTAMP));
        self.streams.clear();
    }

    /// Last accepted timestamp per stream (link id, system, component), for
    /// the state directory: a capture replayed after a restart is still old.
    pub fn streams(&self) -> Vec<((u8, u32, u8), u64)> {
        let mut v: Vec<_> = self.streams.iter().map(|(k, t)| (*k, *t)).collect();
        v.sort();
        v
    }

    /// Restores [`Signing::streams`] (after [`Signing::set_key`]).
    pub fn restore_streams(&mut self, streams: &[((u8, u32, u8), u64)]) {
        for (k, t) in streams.iter().take(MAX_STREAMS) {
            self.streams.insert(*k, *t);
        }
    }

    /// The last timestamp used or accepted (what the daemon persists).
    pub fn timestamp(&self) -> u64 {
        self.timestamp
    }

    /// Our clock at `now`, never going back.
    pub fn clock(&mut self, now: Instant) -> u64 {
        let dt = now.saturating_duration_since(self.anchor.0);
        let wall = self.anchor.1 + (dt.as_micros() / 10) as u64;
        self.timestamp = self.timestamp.max(wall);
        self.timestamp
    }

    /// Judges one incoming frame under `MAV_SIGN_CFG` = `cfg`, and counts it.
    pub fn check(&mut self, raw: &MAVLinkMessageRaw, cfg: u8, now: Instant) -> Verdict {
        let v = self.judge(raw, cfg, now);
        let s = &mut self.stats;
        match v {
            Verdict::Signed => s.signed += 1,
            Verdict::Unsigned => {}
            Verdict::RefusedUnsigned => s.unsigned_refused += 1,
            Verdict::BadSignature => s.bad_signature += 1,
            Verdict::Replay => s.replayed += 1,
        }
        v
    }

    fn judge(&mut self, raw: &MAVLinkMessageRaw, cfg: u8, now: Instant) -> Verdict {
        let Some(key) = self.key else {
            return Verdict::Unsigned;
        };
        if cfg == 0 {
            return Verdict::Unsigned;
        }
        let r = match raw {
            MAVLinkMessageRaw::V2(r) if r.incompatibility_flags() & IFLAG_SIGNED != 0 => r,
            _ => {
                let id = raw.message_id();
                let exempt = id == HEARTBEAT_DATA::ID || id == RADIO_STATUS_DATA::ID;
                return if cfg == 1 && exempt {
                    Verdict::Unsigned
                } else {
                    Verdict::RefusedUnsigned
                };
            }
        };
        let mut sig = [0u8; 6];
        r.calculate_signature(&key, &mut sig);
        if sig != r.signature_value() {
            return Verdict::BadSignature;
        }
        let ts = r.signature_timestamp();
        let stream = (r.signature_link_id(), r.system_id(), r.component_id());
        let ours = self.clock(now);
        match self.streams.get(&stream) {
            Some(last) if ts <= *last => return Verdict::Replay,
            None if ts.saturating_add(NEW_STREAM_WINDOW) < ours => return Verdict::Replay,
            _ => {}
        }
        if self.streams.len() >= MAX_STREAMS && !self.streams.contains_key(&stream) {
            if let Some(stalest) = self
                .streams
                .iter()
                .min_by_key(|(_, t)| **t)
                .map(|(k, _)| *k)
            {
                self.streams.remove(&stalest);
            }
        }
        self.streams.insert(stream, ts);
        self.timestamp = self.timestamp.max(ts);
        Verdict::Signed
    }

    /// `frame` (one unsigned MAVLink 2 frame, as the codec writes it) signed
    /// on link `link_id` with the next timestamp; `None` without a key or
    /// when `frame` is not an unsigned MAVLink 2 frame.
    pub fn sign(&mut self, frame: &[u8], link_id: u8, now: Instant) -> Option<Vec<u8>> {
        let key = self.key?;
        // STX, len, incompat, compat, seq, sys, comp, 3-byte id.
        const HDR: usize = 10;
        if frame.len() < HDR + 2 || frame[0] != mavlink::MAV_STX_V2 || frame[2] != 0 {
            return None;
        }
        let plen = frame[1] as usize;
        if frame.len() != HDR + plen + 2 {
            return None;
        }
        let mut raw = MAVLinkV2MessageRaw::new();
        let buf = raw.as_mut_slice();
        buf[..frame.len()].copy_from_slice(frame);
        // The flag is covered by the CRC: set it, then redo the CRC.
        buf[2] = IFLAG_SIGNED;
        let id = u32::from_le_bytes([buf[7], buf[8], buf[9], 0]);
        let extra = <mavlink::dialects::common::MavMessage as mavlink::Message>::extra_crc(id);
        let crc = mavlink::calculate_crc(&buf[1..HDR + plen], extra);
        buf[HDR + plen..HDR + plen + 2].copy_from_slice(&crc.to_le_bytes());
        let ts = self.clock(now);
        // Strictly increasing per stream: the next frame gets ts + 1 (held at
        // the 48-bit limit rather than wrapping to an "old" timestamp).
        self.timestamp = ts.saturating_add(1).min(MAX_TIMESTAMP);
        *raw.signature_link_id_mut() = link_id;
        raw.signature_timestamp_bytes_mut()
            .copy_from_slice(&ts.to_le_bytes()[..6]);
        let mut sig = [0u8; 6];
        raw.calculate_signature(&key, &mut sig);
        raw.signature_value_mut().copy_from_slice(&sig);
        let out = raw.raw_bytes().to_vec();
        debug_assert_eq!(out.len(), frame.len() + SIGNATURE_LEN);
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::codec;
    use mavlink::dialects::common::{MavMessage, COMMAND_LONG_DATA};
    use mavlink::{MavHeader, MavlinkReader};

    fn raw_of(bytes: &[u8]) -> MAVLinkMessageRaw {
        MavlinkReader::new(bytes)
            .read_any_raw_message::<MavMessage>()
            .expect("a frame")
    }

    fn frame(seq: u8) -> Vec<u8> {
        codec::encode(
            MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: seq,
            },
            &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA::default()),
        )
    }

    #[test]
    fn key_parsing() {
        let k = parse_key(&"0a".repeat(32)).unwrap();
        assert_eq!(k, [10u8; 32]);
        assert!(parse_key("abc").is_err());
        assert!(parse_key(&"zz".repeat(32)).is_err());
    }

    #[test]
    fn a_timestamp_at_the_48_bit_limit_stays_there() {
        let t0 = Instant::now();
        let mut s = Signing::new(t0, 1_000);
        s.set_key(Some([7; 32]), u64::MAX);
        assert_eq!(s.timestamp(), MAX_TIMESTAMP);
        for seq in 0..3 {
            let out = s.sign(&frame(seq), 0, t0).expect("signed");
            let MAVLinkMessageRaw::V2(r) = raw_of(&out) else {
                panic!("not MAVLink 2")
            };
            assert_eq!(r.signature_timestamp(), MAX_TIMESTAMP);
        }
    }

    #[test]
    fn timestamp_units() {
        let t = timestamp_of_unix(Duration::from_secs(EPOCH_2015_UNIX_S + 1));
        assert_eq!(t, UNITS_PER_S);
        assert_eq!(timestamp_of_unix(Duration::from_secs(0)), 0);
    }

    #[test]
    fn signed_accepted_once_then_replay_and_tamper_refused() {
        let t0 = Instant::now();
        let mut gcs = Signing::new(t0, 1_000_000_000);
        let mut fc = Signing::new(t0, 1_000_000_000);
        gcs.set_key(Some([7; 32]), 0);
        fc.set_key(Some([7; 32]), 0);
        let signed = gcs.sign(&frame(1), 3, t0).unwrap();
        assert_eq!(fc.check(&raw_of(&signed), 1, t0), Verdict::Signed);
        assert_eq!(fc.check(&raw_of(&signed), 1, t0), Verdict::Replay);
        let later = gcs.sign(&frame(2), 3, t0).unwrap();
        let mut bad = later.clone();
        let n = bad.len();
        bad[n - 1] ^= 1;
        assert_eq!(fc.check(&raw_of(&bad), 1, t0), Verdict::BadSignature);
        assert_eq!(fc.check(&raw_of(&later), 1, t0), Verdict::Signed);
        // Unsigned: refused unless exempt or signing off.
        assert_eq!(
            fc.check(&raw_of(&frame(3)), 1, t0),
            Verdict::RefusedUnsigned
        );
        assert_eq!(fc.check(&raw_of(&frame(3)), 0, t0), Verdict::Unsigned);
        let hb = codec::encode(
            MavHeader::default(),
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        );
        assert_eq!(fc.check(&raw_of(&hb), 1, t0), Verdict::Unsigned);
        assert_eq!(fc.check(&raw_of(&hb), 2, t0), Verdict::RefusedUnsigned);
        // Another key.
        let mut other = Signing::new(t0, 1_000_000_000);
        other.set_key(Some([8; 32]), 0);
        let foreign = other.sign(&frame(4), 3, t0).unwrap();
        assert_eq!(fc.check(&raw_of(&foreign), 1, t0), Verdict::BadSignature);
        assert_eq!(fc.stats.refused(), 5);
    }

    #[test]
    fn a_new_stream_more_than_a_minute_old_is_a_replay() {
        let t0 = Instant::now();
        let mut old = Signing::new(t0, 1_000_000_000);
        old.set_key(Some([1; 32]), 0);
        let captured = old.sign(&frame(1), 0, t0).unwrap();
        let mut fc = Signing::new(t0, 1_000_000_000 + NEW_STREAM_WINDOW + 1);
        fc.set_key(Some([1; 32]), 0);
        assert_eq!(fc.check(&raw_of(&captured), 1, t0), Verdict::Replay);
        // The clock never goes back, even after a far-future timestamp.
        let ts = fc.timestamp();
        assert!(fc.clock(t0) >= ts);
    }
}
