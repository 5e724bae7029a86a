//! The UDP peer table of one socket: peers are learnt from the source address
//! of every datagram (except one whose every frame message signing refused:
//! the daemon does not call [`PeerTable::heard`] for it) and expire after
//! [`PEER_TIMEOUT`] of silence (MAVSDK
//! drops its own peers after 10 s, so a shorter timeout would flap). A
//! `udpout` link also has a fixed remote that never expires, because it must
//! be sent to before it ever answers (MAVSDK's `udpin` waits for us).
//!
//! The table is bounded ([`MAX_PEERS`] learnt addresses per socket), and a
//! flood from spoofed source ports cannot evict a real client. The rule: a
//! peer is *established* once a datagram from it held nothing but valid
//! MAVLink frames. When the table is full, a new address takes the place of
//! the stalest peer that is not established, else of the stalest one
//! silent for more than [`EVICT_SILENT`]; when every place is held by a live
//! established peer, the new address is not learnt (its datagrams are still
//! handled, and answered, but telemetry is not streamed to it). Per peer the
//! table counts malformed datagrams (bytes outside valid frames) and
//! oversized ones (longer than the daemon accepts, dropped unread).

use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// Silence after which a learnt peer is forgotten.
pub const PEER_TIMEOUT: Duration = Duration::from_secs(15);

/// Silence after which even an established peer may give its place to a
/// new address when the table is full.
pub const EVICT_SILENT: Duration = Duration::from_secs(5);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Peer {
    addr: SocketAddr,
    last_heard: Instant,
    established: bool,
    malformed: u64,
    oversized: u64,
}

/// What the table did with a datagram's source.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heard {
    Known,
    New,
    /// The table is full of live established peers: not learnt.
    Refused,
}

/// Peers of one socket.
#[derive(Debug, Clone, Default)]
pub struct PeerTable {
    fixed: Option<SocketAddr>,
    learnt: Vec<Peer>,
    /// Counts of the fixed remote (malformed, oversized).
    fixed_counts: (u64, u64),
    /// Datagrams whose source was not learnt (table full).
    pub refused: u64,
}

/// Upper bound on learnt peers per socket: a flood of spoofed source
/// addresses must not grow memory without limit.
pub const MAX_PEERS: usize = 32;

impl PeerTable {
    pub fn new(fixed: Option<SocketAddr>) -> Self {
        Self {
            fixed,
            learnt: Vec::new(),
            fixed_counts: (0, 0),
            refused: 0,
        }
    }

    /// Notes a datagram from `addr` (module doc for the rule when full).
    pub fn heard(&mut self, addr: SocketAddr, now: Instant) -> Heard {
        if let Some(p) = self.learnt.iter_mut().find(|p| p.addr == addr) {
            p.last_heard = now;
            return Heard::Known;
        }
        if Some(addr) == self.fixed {
            return Heard::Known;
        }
        if self.learnt.len() >= MAX_PEERS {
            let stalest = |pred: &dyn Fn(&Peer) -> bool| {
                self.learnt
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| pred(p))
                    .min_by_key(|(_, p)| p.last_heard)
                    .map(|(i, _)| i)
            };
            let victim = stalest(&|p| !p.established)
                .or_else(|| stalest(&|p| now.duration_since(p.last_heard) > EVICT_SILENT));
            match victim {
                Some(i) => {
                    self.learnt.swap_remove(i);
                }
                None => {
                    self.refused += 1;
                    return Heard::Refused;
                }
            }
        }
        self.learnt.push(Peer {
            addr,
            last_heard: now,
            established: false,
            malformed: 0,
            oversized: 0,
        });
        Heard::New
    }

    /// Notes what a datagram from `addr` held: only valid frames
    /// (`clean`, which establishes the peer) or not (counted as malformed).
    pub fn judged(&mut self, addr: SocketAddr, clean: bool) {
        if Some(addr) == self.fixed {
            self.fixed_counts.0 += u64::from(!clean);
        } else if let Some(p) = self.learnt.iter_mut().find(|p| p.addr == addr) {
            p.established |= clean;
            p.malformed += u64::from(!clean);
        }
    }

    /// Counts an oversized datagram from `addr`.
    pub fn oversized(&mut self, addr: SocketAddr) {
        if Some(addr) == self.fixed {
            self.fixed_counts.1 += 1;
        } else if let Some(p) = self.learnt.iter_mut().find(|p| p.addr == addr) {
            p.oversized += 1;
        }
    }

    /// (address, malformed, oversized) of every peer that sent either.
    pub fn abuse(&self) -> Vec<(SocketAddr, u64, u64)> {
        let fixed = self
            .fixed
            .map(|a| (a, self.fixed_counts.0, self.fixed_counts.1));
        fixed
            .into_iter()
            .chain(
                self.learnt
                    .iter()
                    .map(|p| (p.addr, p.malformed, p.oversized)),
            )
            .filter(|(_, m, o)| m + o > 0)
            .collect()
    }

    /// Forgets peers silent for longer than `timeout`; returns them.
    pub fn expire(&mut self, now: Instant, timeout: Duration) -> Vec<SocketAddr> {
        let mut gone = Vec::new();
        self.learnt.retain(|p| {
            let keep = now.duration_since(p.last_heard) <= timeout;
            if !keep {
                gone.push(p.addr);
            }
            keep
        });
        gone
    }

    /// Every address to send broadcast traffic to.
    pub fn targets(&self) -> impl Iterator<Item = SocketAddr> + '_ {
        self.fixed
            .into_iter()
            .chain(self.learnt.iter().map(|p| p.addr))
    }

    pub fn len(&self) -> usize {
        self.fixed.is_some() as usize + self.learnt.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn a(p: u16) -> SocketAddr {
        SocketAddr::from(([127, 0, 0, 1], p))
    }

    #[test]
    fn learns_dedups_and_expires() {
        let t0 = Instant::now();
        let mut t = PeerTable::new(Some(a(14550)));
        assert_eq!(t.heard(a(5000), t0), Heard::New);
        assert_eq!(t.heard(a(5000), t0), Heard::Known);
        assert_eq!(
            t.heard(a(14550), t0),
            Heard::Known,
            "the fixed remote is not learnt twice"
        );
        assert_eq!(t.heard(a(5001), t0 + Duration::from_secs(10)), Heard::New);
        assert_eq!(t.targets().count(), 3);
        let gone = t.expire(t0 + Duration::from_secs(20), PEER_TIMEOUT);
        assert_eq!(gone, vec![a(5000)]);
        let left: Vec<_> = t.targets().collect();
        assert_eq!(left, vec![a(14550), a(5001)]);
    }

    #[test]
    fn is_bounded_and_a_flood_cannot_evict_a_live_client() {
        let t0 = Instant::now();
        let mut t = PeerTable::new(None);
        let gcs = a(14550);
        t.heard(gcs, t0);
        t.judged(gcs, true);
        for p in 0..10_000u16 {
            let at = t0 + Duration::from_micros(p as u64 * 100);
            t.heard(a(20_000 + p), at);
            t.judged(a(20_000 + p), false);
            if p % 1000 == 0 {
                t.heard(gcs, at);
            }
        }
        assert_eq!(t.len(), MAX_PEERS);
        assert!(t.targets().any(|x| x == gcs), "the GCS keeps its place");
        // Spoofed addresses replace one another, never the GCS.
        assert!(t.targets().any(|x| x == a(29_999)));
        // A table full of live clients refuses newcomers ...
        let mut full = PeerTable::new(None);
        for p in 0..MAX_PEERS as u16 {
            full.heard(a(7000 + p), t0);
            full.judged(a(7000 + p), true);
        }
        assert_eq!(full.heard(a(9000), t0), Heard::Refused);
        assert_eq!(full.refused, 1);
        // ... until one has been silent long enough.
        let later = t0 + EVICT_SILENT + Duration::from_secs(1);
        assert_eq!(full.heard(a(9000), later), Heard::New);
        // Counters per peer.
        full.judged(a(9000), false);
        full.oversized(a(9000));
        assert_eq!(full.abuse(), vec![(a(9000), 1, 1)]);
    }
}
