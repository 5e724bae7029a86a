//! The UDP peer table of one socket: peers are learnt from the source address
//! of every datagram and expire after [`PEER_TIMEOUT`] of silence (MAVSDK
//! drops its own peers after 10 s, so a shorter timeout would flap). A
//! `udpout` link also has a fixed remote that never expires, because it must
//! be sent to before it ever answers (MAVSDK's `udpin` waits for us).

use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// Silence after which a learnt peer is forgotten.
pub const PEER_TIMEOUT: Duration = Duration::from_secs(15);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Peer {
    addr: SocketAddr,
    last_heard: Instant,
}

/// Peers of one socket.
#[derive(Debug, Clone, Default)]
pub struct PeerTable {
    fixed: Option<SocketAddr>,
    learnt: Vec<Peer>,
}

/// Upper bound on learnt peers per socket: a flood of spoofed source
/// addresses must not grow memory without limit.
const MAX_PEERS: usize = 32;

impl PeerTable {
    pub fn new(fixed: Option<SocketAddr>) -> Self {
        Self {
            fixed,
            learnt: Vec::new(),
        }
    }

    /// Notes a datagram from `addr`; true when the peer is new.
    pub fn heard(&mut self, addr: SocketAddr, now: Instant) -> bool {
        if let Some(p) = self.learnt.iter_mut().find(|p| p.addr == addr) {
            p.last_heard = now;
            return false;
        }
        if Some(addr) == self.fixed {
            return false;
        }
        if self.learnt.len() >= MAX_PEERS {
            // Replace the stalest one.
            if let Some(i) = self
                .learnt
                .iter()
                .enumerate()
                .min_by_key(|(_, p)| p.last_heard)
                .map(|(i, _)| i)
            {
                self.learnt.swap_remove(i);
            }
        }
        self.learnt.push(Peer {
            addr,
            last_heard: now,
        });
        true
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
        assert!(t.heard(a(5000), t0));
        assert!(!t.heard(a(5000), t0));
        assert!(
            !t.heard(a(14550), t0),
            "the fixed remote is not learnt twice"
        );
        assert!(t.heard(a(5001), t0 + Duration::from_secs(10)));
        assert_eq!(t.targets().count(), 3);
        let gone = t.expire(t0 + Duration::from_secs(20), PEER_TIMEOUT);
        assert_eq!(gone, vec![a(5000)]);
        let left: Vec<_> = t.targets().collect();
        assert_eq!(left, vec![a(14550), a(5001)]);
    }

    #[test]
    fn is_bounded() {
        let t0 = Instant::now();
        let mut t = PeerTable::new(None);
        for p in 0..100 {
            t.heard(a(6000 + p), t0 + Duration::from_millis(p as u64));
        }
        assert_eq!(t.len(), MAX_PEERS);
        assert!(t.targets().any(|x| x == a(6099)));
    }
}
