//! A seeded lossy UDP proxy between one client and the daemon: each way it
//! drops, duplicates and reorders datagrams with the given probabilities,
//! from its own seeded random stream, as a telemetry radio does. A
//! reordered datagram is held back and sent after the next one (or after
//! [`HOLD`] when nothing follows).

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// Longest a reordered datagram is held back.
pub const HOLD: Duration = Duration::from_millis(30);

/// What the proxy does to each datagram, per direction.
#[derive(Debug, Clone, Copy)]
pub struct Impair {
    pub drop: f64,
    pub duplicate: f64,
    pub reorder: f64,
    pub seed: u64,
}

impl Impair {
    /// `drop` each way, with 3 % duplicated and 3 % reordered.
    pub fn loss(drop: f64, seed: u64) -> Self {
        Self {
            drop,
            duplicate: 0.03,
            reorder: 0.03,
            seed,
        }
    }
}

/// Counts of one direction.
#[derive(Debug, Default)]
pub struct Counts {
    pub seen: AtomicU64,
    pub dropped: AtomicU64,
    pub duplicated: AtomicU64,
    pub reordered: AtomicU64,
}

pub struct LossyProxy {
    /// Where the client sends (the proxy's client-side socket).
    pub addr: SocketAddr,
    /// client → daemon, daemon → client.
    pub counts: Arc<[Counts; 2]>,
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl LossyProxy {
    pub fn start(daemon: SocketAddr, imp: Impair) -> Self {
        let front = UdpSocket::bind("127.0.0.1:0").expect("proxy front socket");
        let back = UdpSocket::bind("127.0.0.1:0").expect("proxy back socket");
        for s in [&front, &back] {
            s.set_read_timeout(Some(Duration::from_millis(5))).unwrap();
        }
        let addr = front.local_addr().unwrap();
        let client: Arc<Mutex<Option<SocketAddr>>> = Arc::new(Mutex::new(None));
        let stop = Arc::new(AtomicBool::new(false));
        let counts: Arc<[Counts; 2]> = Arc::new(Default::default());
        let (f2, b2) = (front.try_clone().unwrap(), back.try_clone().unwrap());
        let up = {
            let (stop, counts, client) = (stop.clone(), counts.clone(), client.clone());
            std::thread::spawn(move || {
                pump(&front, &b2, imp.seed, imp, &stop, &counts[0], |from| {
                    if let Ok(mut c) = client.lock() {
                        *c = Some(from);
                    }
                    Some(daemon)
                })
            })
        };
        let down = {
            let (stop, counts) = (stop.clone(), counts.clone());
            std::thread::spawn(move || {
                pump(
                    &back,
                    &f2,
                    imp.seed ^ 0x9E37_79B9,
                    imp,
                    &stop,
                    &counts[1],
                    |_| client.lock().ok().and_then(|c| *c),
                )
            })
        };
        Self {
            addr,
            counts,
            stop,
            threads: vec![up, down],
        }
    }

    /// (seen, dropped) of one direction: 0 up (to the daemon), 1 down.
    pub fn seen_dropped(&self, dir: usize) -> (u64, u64) {
        let c = &self.counts[dir];
        (
            c.seen.load(Ordering::Relaxed),
            c.dropped.load(Ordering::Relaxed),
        )
    }
}

impl Drop for LossyProxy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Forwards datagrams from `rx` out of `tx` to where `dest` says.
fn pump(
    rx: &UdpSocket,
    tx: &UdpSocket,
    seed: u64,
    imp: Impair,
    stop: &AtomicBool,
    counts: &Counts,
    mut dest: impl FnMut(SocketAddr) -> Option<SocketAddr>,
) {
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut held: Option<(Vec<u8>, SocketAddr, Instant)> = None;
    let mut buf = [0u8; 65536];
    while !stop.load(Ordering::Relaxed) {
        if let Some((_, _, t)) = &held {
            if t.elapsed() >= HOLD {
                if let Some((b, to, _)) = held.take() {
                    let _ = tx.send_to(&b, to);
                }
            }
        }
        let Ok((n, from)) = rx.recv_from(&mut buf) else {
            continue;
        };
        let Some(to) = dest(from) else {
            continue;
        };
        counts.seen.fetch_add(1, Ordering::Relaxed);
        if rng.random::<f64>() < imp.drop {
            counts.dropped.fetch_add(1, Ordering::Relaxed);
            continue;
        }
        let bytes = buf[..n].to_vec();
        if held.is_none() && rng.random::<f64>() < imp.reorder {
            counts.reordered.fetch_add(1, Ordering::Relaxed);
            held = Some((bytes, to, Instant::now()));
            continue;
        }
        let _ = tx.send_to(&bytes, to);
        if rng.random::<f64>() < imp.duplicate {
            counts.duplicated.fetch_add(1, Ordering::Relaxed);
            let _ = tx.send_to(&bytes, to);
        }
        if let Some((b, to, _)) = held.take() {
            let _ = tx.send_to(&b, to);
        }
    }
}
