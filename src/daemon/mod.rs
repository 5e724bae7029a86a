//! `quadsitl run`: the daemon. One thread, one tokio current-thread runtime:
//!
//! - one receive task per UDP socket forwards datagrams to the main loop;
//! - the main loop handles them at once (commands are ACKed within the same
//!   wake-up), runs the physics steps that are due ([`clock::Pacer`]),
//!   then the wall-clock work of the link (heartbeat, streams, events) and
//!   peer expiry, and sends what the link produced.
//!
//! Everything that touches the vehicle runs on the main loop, so there is no
//! locking in the hot path; a small [`Status`] snapshot is published for
//! in-process observers (integration tests read the true altitude from it).
//! Ctrl-C and SIGTERM stop the loop cleanly. [`run`] first prints who the
//! daemon is and how to connect ([`banner`]) on stdout; after that only
//! events are logged, on stderr.
//!
//! With a state directory ([`state`]) the parameters set over MAVLink and
//! the last accepted mission are restored at start and written after each
//! change.

pub mod banner;
pub mod clock;
pub mod records;
pub mod spool;
pub mod state;
pub mod ulog;

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mavlink::dialects::common::{MavMessage, MavSeverity};
use tokio::net::UdpSocket;
use tokio::sync::{mpsc, watch};

pub use clock::Speed;

use crate::control::ControllerKind;
use crate::flight::{FlightMode, Vehicle};
use crate::link::peers::{Heard, PeerTable, PEER_TIMEOUT};
use crate::link::signing::{Signing, SigningStats};
use crate::link::{
    Autopilot, Ctx, Dest, Geo, Identity, Link, LinkMode, LinkStats, LinkUrl, Out, PeerId,
    StreamClock,
};
use crate::mission::MissionItem;
use crate::msg::QuadState;
use crate::params::Params;

/// Everything `quadsitl run` is configured with.
#[derive(Debug, Clone)]
pub struct Config {
    pub speed: Speed,
    pub instance: u16,
    /// Links; empty = the PX4 SITL defaults for `instance`.
    pub links: Vec<LinkUrl>,
    pub autopilot: Autopilot,
    pub home: Geo,
    pub params: Params,
    pub controller: ControllerKind,
    /// Where flight records go (`None`: no records).
    pub log_dir: Option<std::path::PathBuf>,
    /// Mission items preloaded at start (`--mission`), as if uploaded.
    pub mission: Option<Vec<MissionItem>>,
    /// What the vehicle keeps across restarts (`None`: nothing, as
    /// `--no-state`; the library default, so embedding never writes files).
    pub state_dir: Option<std::path::PathBuf>,
    /// Telemetry rates on the wall clock (`--stream-clock wall`) instead of
    /// sim time; always so at `--speed max`.
    pub wall_streams: bool,
    /// `--signing-key`: the MAVLink 2 secret key (replaces a stored one).
    pub signing_key: Option<crate::link::signing::Key>,
}

impl Config {
    pub fn new(params: Params, controller: ControllerKind) -> Self {
        Self {
            speed: Speed::Factor(1.0),
            instance: 0,
            links: Vec::new(),
            autopilot: Autopilot::Px4,
            home: DEFAULT_HOME,
            params,
            controller,
            log_dir: None,
            mission: None,
            state_dir: None,
            wall_streams: false,
            signing_key: None,
        }
    }
}

/// PX4 SITL's home (Zurich), so scripts written for PX4 SITL find their
/// coordinates (SPEC §3; `PX4_HOME_LAT`/`_LON`/`_ALT` override it as for PX4).
pub const DEFAULT_HOME: Geo = Geo {
    lat_deg: 47.397742,
    lon_deg: 8.545594,
    alt_m: 488.0,
};

/// Why the daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error("link {url}: cannot bind {addr}: {err}{hint}")]
    Bind {
        url: String,
        addr: SocketAddr,
        err: std::io::Error,
        hint: &'static str,
    },
    #[error("setting up the simulation: {0}")]
    Setup(#[from] crate::sim::SetupError),
    #[error("{0}")]
    Config(String),
    #[error("runtime: {0}")]
    Runtime(std::io::Error),
}

/// A snapshot of the running daemon for in-process observers.
#[derive(Debug, Clone, Default)]
pub struct Status {
    /// True plant state (ENU/FLU).
    pub truth: QuadState,
    pub armed: bool,
    pub mode: Option<FlightMode>,
    pub in_air: bool,
    /// Sim time, s.
    pub sim_time: f64,
    pub overruns: u64,
    /// Physics steps given up at overruns.
    pub lost_steps: u64,
    pub faults: u32,
    pub stats: LinkStats,
    /// Peers per link (fixed remote included).
    pub peers: Vec<usize>,
    /// Frames signed, and refused by message signing.
    pub signing: SigningStats,
}

struct Endpoint {
    url: LinkUrl,
    socket: Arc<UdpSocket>,
    peers: PeerTable,
    seq: u8,
}

fn bind_all(links: &[LinkUrl]) -> Result<Vec<(LinkUrl, std::net::UdpSocket)>, DaemonError> {
    links
        .iter()
        .map(|u| {
            let addr = match u.mode {
                LinkMode::UdpIn => u.addr,
                LinkMode::UdpOut => u
                    .local
                    .unwrap_or_else(|| SocketAddr::from(([0, 0, 0, 0], 0))),
            };
            let sock = std::net::UdpSocket::bind(addr).map_err(|err| DaemonError::Bind {
                url: u.to_string(),
                addr,
                hint: if err.kind() == std::io::ErrorKind::AddrInUse {
                    " (another quadsitl running? use --instance N)"
                } else {
                    ""
                },
                err,
            })?;
            sock.set_nonblocking(true).map_err(DaemonError::Runtime)?;
            // A burst (a flood, a radio's buffered backlog) must queue in the
            // kernel rather than push a client's datagrams out: 4 MB, or the
            // system's cap. Not fatal: the default still works.
            if let Err(e) = socket2::SockRef::from(&sock).set_recv_buffer_size(RECV_BUFFER) {
                tracing::warn!("link {u}: cannot enlarge the receive buffer: {e}");
            }
            Ok((*u, sock))
        })
        .collect()
}

/// The vehicle with its link, ready to run.
struct State {
    records: Option<records::Records>,
    vehicle: Vehicle,
    link: Link,
    endpoints: Vec<Endpoint>,
    pacer: clock::Pacer,
    status: Arc<Mutex<Status>>,
    /// When the link has periodic work next (wall clock).
    next_link: Instant,
    /// The vehicle has been in the air since it was armed.
    took_off: bool,
    overrun_reported: Option<Instant>,
    overruns_at_report: u64,
    overruns_logged: u64,
    overrun_logged_at: Option<Instant>,
    state: Option<state::StateDir>,
    /// State-directory problems, sent to every new peer.
    notes: Vec<String>,
    abuse_reported_at: Option<Instant>,
    abuse_reported_total: u64,
    signing_saved_at: Instant,
    stats_logged_at: Instant,
}

/// Wall time between two `stats:` log lines (what `sitl/soak.py` reads).
const STATS_EVERY: Duration = Duration::from_secs(10);

/// How often the signing timestamp is written while a key is set; a restart
/// starts this much past the stored one, so no timestamp is used twice.
const SIGNING_SAVE_EVERY: Duration = Duration::from_secs(10);

/// At most one malformed-datagram report per window.
const ABUSE_WINDOW: Duration = Duration::from_secs(10);

/// The vehicle as configured, with what the state directory gave back.
struct Prepared {
    vehicle: Vehicle,
    ident: Identity,
    state: Option<state::StateDir>,
    /// Problems found in the state directory, reported to every new peer.
    notes: Vec<String>,
    /// `--mission`, else the stored mission.
    mission: Option<Vec<MissionItem>>,
    /// Signing key and last timestamp (stored, or `--signing-key`), and the
    /// stored streams.
    signing: Option<(crate::link::signing::Key, u64)>,
    streams: Vec<state::Stream>,
    /// The key came from the command line: write it to the state.
    signing_new: bool,
}

fn prepare(cfg: &Config) -> Result<Prepared, DaemonError> {
    let mut params = cfg.params.clone();
    let mut state = cfg.state_dir.as_ref().map(state::StateDir::new);
    let restored = state
        .as_mut()
        .map(|s| s.restore(&mut params))
        .unwrap_or_default();
    let mut notes = restored.notes;
    let stored_key = match state.as_ref().map(|s| s.load_signing()) {
        Some(Ok(k)) => k,
        Some(Err(n)) => {
            notes.push(n);
            None
        }
        None => None,
    };
    let streams = match state.as_ref().map(|s| s.load_streams()) {
        Some((v, note)) => {
            notes.extend(note);
            v
        }
        None => Vec::new(),
    };
    // A --signing-key that is the stored one keeps the stored streams.
    let signing_new = cfg.signing_key.is_some() && cfg.signing_key != stored_key.map(|s| s.0);
    let signing = match (cfg.signing_key, stored_key) {
        (Some(k), stored) => Some((k, stored.map_or(0, |s| s.1))),
        (None, stored) => stored,
    };
    for n in &notes {
        tracing::error!("{n}");
    }
    if let Some(s) = &state {
        tracing::info!(
            "state {}: {} parameters{} restored",
            s.dir().display(),
            restored.params.len(),
            if restored.mission.is_some() {
                " and the mission"
            } else {
                ""
            }
        );
    }
    let default_sysid = Params::def("MAV_SYS_ID").map(|d| d.default).unwrap_or(1.0);
    let sysid = if params.get("MAV_SYS_ID") != default_sysid {
        params.get("MAV_SYS_ID")
    } else {
        1.0 + cfg.instance as f64
    };
    params.set("MAV_SYS_ID", sysid).map_err(|e| {
        DaemonError::Config(format!(
            "--instance {}: its system id 1 + N: {e}; set MAV_SYS_ID (--param) to run it",
            cfg.instance
        ))
    })?;
    let mut vehicle = Vehicle::new(params, cfg.controller)?;
    vehicle.set_home_amsl(cfg.home.alt_m);
    Ok(Prepared {
        vehicle,
        ident: Identity::new(sysid as u8, cfg.autopilot),
        state,
        notes,
        mission: cfg.mission.clone().or(restored.mission),
        signing,
        streams,
        signing_new,
    })
}

/// A daemon running on its own thread (for tests and embedding).
pub struct DaemonHandle {
    /// Local address of each link's socket, in `--link` order.
    pub local_addrs: Vec<SocketAddr>,
    status: Arc<Mutex<Status>>,
    stop: watch::Sender<bool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl DaemonHandle {
    pub fn status(&self) -> Status {
        self.status.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Stops the daemon and waits for its thread.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        let _ = self.stop.send(true);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for DaemonHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn effective_links(cfg: &Config) -> Result<Vec<LinkUrl>, DaemonError> {
    if cfg.links.is_empty() {
        crate::link::default_links(cfg.instance)
            .map_err(|e| DaemonError::Config(format!("--instance: {e}")))
    } else {
        Ok(cfg.links.clone())
    }
}

/// Starts the daemon on a new thread; returns once its sockets are bound.
pub fn spawn(cfg: Config) -> Result<DaemonHandle, DaemonError> {
    // Everything the configuration can refuse is checked before anything binds.
    let links = effective_links(&cfg)?;
    let prep = prepare(&cfg)?;
    let socks = bind_all(&links)?;
    let local_addrs = socks
        .iter()
        .map(|(_, s)| s.local_addr().map_err(DaemonError::Runtime))
        .collect::<Result<Vec<_>, _>>()?;
    let status = Arc::new(Mutex::new(Status::default()));
    let (stop_tx, mut stop_rx) = watch::channel(false);
    let st = status.clone();
    let speed = cfg.speed;
    let clock = stream_clock(&cfg);
    let home = cfg.home;
    let log_dir = cfg.log_dir.clone();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(DaemonError::Runtime)?;
    let thread = std::thread::Builder::new()
        .name("quadsitl-daemon".into())
        .spawn(move || {
            rt.block_on(async move {
                let stop = async move {
                    while !*stop_rx.borrow() {
                        if stop_rx.changed().await.is_err() {
                            break;
                        }
                    }
                };
                if let Err(e) =
                    main_loop(prep, home, (speed, clock), log_dir, socks, st, stop).await
                {
                    tracing::error!("daemon: {e}");
                }
            })
        })
        .map_err(DaemonError::Runtime)?;
    Ok(DaemonHandle {
        local_addrs,
        status,
        stop: stop_tx,
        thread: Some(thread),
    })
}

/// Runs the daemon in the calling thread until Ctrl-C or SIGTERM.
pub fn run(cfg: Config) -> Result<(), DaemonError> {
    // Everything the configuration can refuse is checked before anything binds.
    let links = effective_links(&cfg)?;
    let prep = prepare(&cfg)?;
    let ident = prep.ident;
    let socks = bind_all(&links)?;
    let bound: Vec<(LinkUrl, SocketAddr)> = socks
        .iter()
        .map(|(u, s)| (*u, s.local_addr().unwrap_or(u.addr)))
        .collect();
    {
        // A closed stdout must not stop the daemon: the block is a courtesy.
        use std::io::Write;
        let text = banner::banner(&cfg, &ident, &bound, cfg.log_dir.as_deref());
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{text}").and_then(|_| out.flush());
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(DaemonError::Runtime)?;
    let status = Arc::new(Mutex::new(Status::default()));
    rt.block_on(async move {
        let stop = shutdown_signal();
        main_loop(
            prep,
            cfg.home,
            (cfg.speed, stream_clock(&cfg)),
            cfg.log_dir.clone(),
            socks,
            status,
            stop,
        )
        .await
    })?;
    tracing::info!("stopped");
    Ok(())
}

/// The clock telemetry streams follow (module docs of [`crate::link::streams`]).
fn stream_clock(cfg: &Config) -> StreamClock {
    match cfg.speed {
        Speed::Factor(speed) if !cfg.wall_streams => StreamClock::Sim { speed },
        _ => StreamClock::Wall,
    }
}

async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
    tracing::info!("shutdown requested");
}

/// Receive buffer asked for each link socket, bytes.
const RECV_BUFFER: usize = 4 << 20;

/// Largest datagram accepted (MAVLink 2 frames are ≤ 280 bytes; several may
/// share a datagram).
const MAX_DATAGRAM: usize = 4096;

type Datagram = (usize, SocketAddr, Vec<u8>);

async fn main_loop(
    prep: Prepared,
    home: Geo,
    (speed, stream_clock): (Speed, StreamClock),
    log_dir: Option<std::path::PathBuf>,
    socks: Vec<(LinkUrl, std::net::UdpSocket)>,
    status: Arc<Mutex<Status>>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<(), DaemonError> {
    let now = Instant::now();
    let (tx, mut rx) = mpsc::channel::<Datagram>(512);
    let mut endpoints = Vec::new();
    for (k, (url, s)) in socks.into_iter().enumerate() {
        let socket = Arc::new(UdpSocket::from_std(s).map_err(DaemonError::Runtime)?);
        let fixed = (url.mode == LinkMode::UdpOut).then_some(url.addr);
        endpoints.push(Endpoint {
            url,
            socket: socket.clone(),
            peers: PeerTable::new(fixed),
            seq: 0,
        });
        let tx = tx.clone();
        tokio::spawn(async move {
            // Room for the largest UDP payload, so an oversized datagram is
            // seen (and counted) whole rather than truncated into frames.
            let mut buf = vec![0u8; 65536];
            loop {
                match socket.recv_from(&mut buf).await {
                    Ok((n, from)) => {
                        // An oversized one travels as its length only.
                        let keep = if n > MAX_DATAGRAM {
                            MAX_DATAGRAM + 1
                        } else {
                            n
                        };
                        if tx.send((k, from, buf[..keep].to_vec())).await.is_err() {
                            break;
                        }
                    }
                    // ICMP errors from a udpout target that is not listening
                    // yet (no QGC running): expected, keep going.
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::ConnectionRefused
                                | std::io::ErrorKind::ConnectionReset
                        ) => {}
                    Err(e) => {
                        tracing::warn!("link {url}: receive error: {e}");
                        tokio::time::sleep(Duration::from_millis(100)).await;
                    }
                }
            }
        });
    }
    drop(tx);
    let Prepared {
        vehicle,
        ident,
        state,
        notes,
        mission,
        signing,
        streams,
        signing_new,
    } = prep;
    let steps = vehicle.status().steps;
    let dt = vehicle.dt();
    let records = log_dir
        .as_ref()
        .map(|d| records::Records::new(d, ident.sysid, home));
    let mut link = Link::new(ident, home, now);
    link.stream_clock = stream_clock;
    let mut st = State {
        records,
        link,
        next_link: now,
        took_off: false,
        vehicle,
        endpoints,
        pacer: clock::Pacer::new(speed, dt, now, steps),
        status,
        overrun_reported: None,
        overruns_at_report: 0,
        overruns_logged: 0,
        overrun_logged_at: None,
        state,
        notes,
        abuse_reported_at: None,
        abuse_reported_total: 0,
        signing_saved_at: now,
        stats_logged_at: now,
    };
    st.link.logs = crate::link::logs::LogServer::new(log_dir);
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    st.link.signing = Signing::new(now, crate::link::signing::timestamp_of_unix(wall));
    if let Some((key, ts)) = signing {
        // Past anything signed after the last save.
        let skip = SIGNING_SAVE_EVERY.as_secs() * crate::link::signing::UNITS_PER_S;
        let ts = if ts > 0 { ts.saturating_add(skip) } else { 0 };
        st.link.signing.set_key(Some(key), ts);
        // Only a stored key's streams (a new key starts afresh).
        if !signing_new {
            st.link.signing.restore_streams(&streams);
        }
        st.link.changed.signing = signing_new;
        tracing::info!(
            "signing: key set, MAV_SIGN_CFG {}",
            st.vehicle.params().get("MAV_SIGN_CFG")
        );
    }
    if let Some(items) = mission {
        st.preload(items, now);
    }
    st.persist();
    tokio::pin!(stop);
    let mut next_expire = now + Duration::from_secs(1);
    loop {
        let now = Instant::now();
        let wake = st.pacer.next_wake(now).min(st.next_link);
        let free_run = st.pacer.free_running();
        let idle = async {
            if free_run {
                // No timer (1 ms granularity would cap the speed): just let
                // the receive tasks run, then go on with the next batch.
                tokio::task::yield_now().await
            } else {
                tokio::time::sleep_until(wake.into()).await
            }
        };
        tokio::select! {
            biased;
            _ = &mut stop => break,
            d = rx.recv() => match d {
                Some((k, from, bytes)) => st.datagram(k, from, &bytes),
                None => break,
            },
            _ = idle => {}
        }
        // Drain whatever else arrived, so a burst is handled in one wake-up.
        while let Ok((k, from, bytes)) = rx.try_recv() {
            st.datagram(k, from, &bytes);
        }
        let now = Instant::now();
        st.physics(now);
        // A log download started by a datagram is paced from now on, not
        // from the next telemetry instant.
        if let Some(t) = st.link.logs.next_due() {
            st.next_link = st.next_link.min(t);
        }
        if now >= st.next_link {
            st.next_link = st.link_tick(now);
        }
        if now >= next_expire {
            st.expire(now);
            next_expire = now + Duration::from_secs(1);
        }
        st.publish();
    }
    if let Some(r) = &mut st.records {
        r.stop();
    }
    st.save_signing();
    Ok(())
}

/// Steps between two looks at the wall clock while catching up.
const CHUNK_STEPS: u64 = 100;

/// At most one overrun STATUSTEXT per window.
const OVERRUN_WINDOW: Duration = Duration::from_secs(10);
/// New overruns since the last report that make them "persistent".
const OVERRUNS_PERSISTENT: u64 = 3;

/// Learns `from` as a peer of link `k`; true when it is new.
fn learn(endpoints: &mut [Endpoint], k: usize, from: SocketAddr, now: Instant) -> bool {
    let Some(ep) = endpoints.get_mut(k) else {
        return false;
    };
    match ep.peers.heard(from, now) {
        Heard::New => {
            tracing::info!("link {}: new peer {from}", ep.url);
            return true;
        }
        Heard::Refused if ep.peers.refused.is_power_of_two() => tracing::warn!(
            "link {}: peer table full of live peers, {from} not learnt ({} so far)",
            ep.url,
            ep.peers.refused
        ),
        _ => {}
    }
    false
}

impl State {
    /// Installs a `--mission` as if it had been uploaded.
    fn preload(&mut self, items: Vec<MissionItem>, now: Instant) {
        let mut out = Vec::new();
        {
            let mut ctx = Ctx {
                vehicle: &mut self.vehicle,
                out: &mut out,
                now,
            };
            match crate::link::mission::preload(&mut self.link, &mut ctx, items) {
                Ok(n) => tracing::info!("mission preloaded: {n} items"),
                // main() validated --mission already; a stored mission that
                // no longer validates (another --home) is reported, and its
                // file kept until a new upload replaces it.
                Err(e) => {
                    let n = format!("Stored mission not loaded: {e}");
                    tracing::error!("{n}");
                    self.notes.push(n);
                }
            }
        }
        self.flush(out);
    }

    fn datagram(&mut self, k: usize, from: SocketAddr, bytes: &[u8]) {
        let now = Instant::now();
        // With signing enforced only a frame that passed it teaches a peer:
        // without the key a sender (a spoofed source address, say) must not
        // have the telemetry streamed to it, whether its datagram held
        // refused frames, garbage, nothing at all, or too much.
        let enforced =
            self.link.signing.key().is_some() && self.vehicle.params().get("MAV_SIGN_CFG") != 0.0;
        if bytes.len() > MAX_DATAGRAM {
            if !enforced {
                learn(&mut self.endpoints, k, from, now);
            }
            if let Some(ep) = self.endpoints.get_mut(k) {
                ep.peers.oversized(from);
                self.link.stats.oversized += 1;
            }
            return;
        }
        let peer = PeerId {
            link: k,
            addr: from,
        };
        let frames = self.link.stats.frames;
        let mut out = Vec::new();
        let mut ctx = Ctx {
            vehicle: &mut self.vehicle,
            out: &mut out,
            now,
        };
        let clean = self.link.handle_datagram(&mut ctx, peer, bytes);
        let teaches = !enforced || self.link.stats.frames > frames;
        if teaches && learn(&mut self.endpoints, k, from, now) {
            for n in &self.notes {
                self.link.statustext_to(
                    &mut ctx,
                    Dest::Peer(peer),
                    MavSeverity::MAV_SEVERITY_ERROR,
                    n,
                );
            }
        }
        // A refused datagram neither establishes a peer (so that a flood
        // could no longer evict it) nor counts as its malformed traffic.
        if let Some(ep) = self.endpoints.get_mut(k).filter(|_| teaches) {
            ep.peers.judged(from, clean);
        }
        self.forward();
        self.flush(out);
        self.persist();
    }

    /// Writes the signing key and timestamp, when there is a key.
    fn save_signing(&mut self) {
        self.signing_saved_at = Instant::now();
        if let (Some(sd), Some(k)) = (&self.state, self.link.signing.key()) {
            if let Err(e) = sd.save_signing(Some(k), self.link.signing.timestamp()) {
                tracing::error!("{}: {e}", state::SIGNING_FILE);
            }
            if let Err(e) = sd.save_streams(&self.link.signing.streams()) {
                tracing::error!("{}: {e}", state::STREAMS_FILE);
            }
        }
    }

    /// Writes what changed to the state directory (a failed write is
    /// logged and told to clients; the vehicle flies on).
    fn persist(&mut self) {
        let changed = self.link.take_changed();
        let Some(sd) = &mut self.state else {
            return;
        };
        let mut errors = Vec::new();
        if !changed.params.is_empty() {
            for (i, v) in changed.params {
                sd.keep_param(i, v);
            }
            if let Err(e) = sd.save_params(self.link.ident.sysid) {
                errors.push(format!("{}: {e}", state::PARAMS_FILE));
            }
        }
        if changed.mission {
            if let Err(e) = sd.save_mission(&self.link.mission.all_items(), self.link.ltp.origin) {
                errors.push(format!("{}: {e}", state::MISSION_FILE));
            }
        }
        if changed.signing {
            let ts = self.link.signing.timestamp();
            if let Err(e) = sd.save_signing(self.link.signing.key(), ts) {
                errors.push(format!("{}: {e}", state::SIGNING_FILE));
            }
            if self.link.signing.key().is_some() {
                if let Err(e) = sd.save_streams(&self.link.signing.streams()) {
                    errors.push(format!("{}: {e}", state::STREAMS_FILE));
                }
            }
            self.signing_saved_at = Instant::now();
        }
        if errors.is_empty() {
            return;
        }
        let mut out = Vec::new();
        {
            let mut ctx = Ctx {
                vehicle: &mut self.vehicle,
                out: &mut out,
                now: Instant::now(),
            };
            for e in errors {
                let text = format!("State not saved: {e}");
                tracing::error!("{text}");
                self.link
                    .statustext(&mut ctx, MavSeverity::MAV_SEVERITY_ERROR, &text);
            }
        }
        self.flush(out);
    }

    fn physics(&mut self, now: Instant) {
        let v = self.vehicle.status();
        if !v.armed {
            self.took_off = false;
        } else if v.in_air {
            self.took_off = true;
        }
        // Waiting for a client (clock module docs): at max on the ground,
        // at any speed between an arm and its takeoff.
        let held = match self.pacer.speed() {
            Speed::Max => !v.in_air,
            Speed::Factor(_) => v.armed && !v.in_air && !self.took_off,
        };
        self.pacer.hold(held, now, v.steps);
        let n = self.pacer.due(now, v.steps);
        if n == 0 {
            return;
        }
        let loss = self.vehicle.params().get("COM_DL_LOSS_T");
        let link_ok = self.link.gcs_link_ok(now, loss);
        // Never hold the loop for longer than the step budget: clients must
        // be served even when the CPU cannot keep up with --speed (the lag
        // then grows until the pacer counts an overrun and lets it go).
        let deadline = now + clock::STEP_BUDGET;
        let mut done = 0;
        let dt = self.vehicle.dt();
        while done < n {
            // Sim-clock streams are sampled at their own sim time: the
            // chunk ends where the next one is due and the link ticks there.
            let to_stream = self.link.steps_to_stream(self.vehicle.status(), dt);
            let chunk = (n - done)
                .min(CHUNK_STEPS)
                .min(to_stream.unwrap_or(u64::MAX));
            for _ in 0..chunk {
                // A fault is latched and reported by the commander; the
                // daemon keeps running on the reset vehicle.
                let _ = self.vehicle.step(link_ok);
                if let Some(r) = &mut self.records {
                    if r.recording() {
                        r.step(&self.vehicle);
                    }
                }
            }
            done += chunk;
            if to_stream.is_some_and(|k| k <= chunk) {
                self.next_link = self.link_tick(Instant::now());
            }
            if Instant::now() >= deadline {
                break;
            }
        }
        if let Some(r) = &mut self.records {
            let was = r.recording();
            r.follow(&self.vehicle);
            if r.reap() || was != r.recording() {
                self.link.logs.recording = r.current_ulog();
                self.link.logs.finishing = r.finishing_ulogs().cloned().collect();
            }
        }
    }

    fn link_tick(&mut self, now: Instant) -> Instant {
        let mut out = Vec::new();
        let next = {
            let mut ctx = Ctx {
                vehicle: &mut self.vehicle,
                out: &mut out,
                now,
            };
            let next = self.link.tick(&mut ctx);
            let o = self.pacer.overruns;
            let log_due = self
                .overrun_logged_at
                .is_none_or(|t| now.duration_since(t) >= Duration::from_secs(1));
            if o > self.overruns_logged && log_due {
                tracing::warn!("scheduling overrun: the loop fell behind --speed ({o} in total)");
                self.overruns_logged = o;
                self.overrun_logged_at = Some(now);
            }
            // Persistent: several since the last report, reported at most
            // once per window.
            let quiet = self
                .overrun_reported
                .is_none_or(|t| now.duration_since(t) >= OVERRUN_WINDOW);
            if quiet && o >= self.overruns_at_report + OVERRUNS_PERSISTENT {
                let text = format!("Sim overrun: cannot keep up ({o} overruns)");
                self.link
                    .statustext(&mut ctx, MavSeverity::MAV_SEVERITY_WARNING, &text);
                self.overrun_reported = Some(now);
                self.overruns_at_report = o;
            }
            next
        };
        self.flush(out);
        next
    }

    fn expire(&mut self, now: Instant) {
        for ep in &mut self.endpoints {
            for gone in ep.peers.expire(now, PEER_TIMEOUT) {
                tracing::info!("link {}: peer {gone} silent, forgotten", ep.url);
            }
        }
        self.report_abuse(now);
        if now.duration_since(self.signing_saved_at) >= SIGNING_SAVE_EVERY {
            self.save_signing();
        }
        if now.duration_since(self.stats_logged_at) >= STATS_EVERY {
            self.stats_logged_at = now;
            self.log_stats();
        }
    }

    /// One `stats:` line: loop health and traffic since start, for soak
    /// runs and operators (missed ticks = physics steps given up).
    fn log_stats(&self) {
        let s = &self.link.stats;
        let v = self.vehicle.status();
        tracing::info!(
            "stats: sim_t {:.1} s, steps {}, overruns {}, lost_steps {}, faults {}, \
             datagrams {}, frames {}, bad_frames {}, sent {}, send_errors {}, peers {}, \
             signing_refused {}, armed {}",
            v.t,
            v.steps,
            self.pacer.overruns,
            self.pacer.lost_steps,
            v.faults,
            s.datagrams,
            s.frames,
            s.bad_frames,
            s.sent,
            s.send_errors,
            self.endpoints.iter().map(|e| e.peers.len()).sum::<usize>(),
            self.link.signing.stats.refused(),
            v.armed
        );
    }

    /// At most every [`ABUSE_WINDOW`], when the counts grew: a STATUSTEXT
    /// naming the peers that sent the most malformed or oversized datagrams.
    fn report_abuse(&mut self, now: Instant) {
        if self
            .abuse_reported_at
            .is_some_and(|t| now.duration_since(t) < ABUSE_WINDOW)
        {
            return;
        }
        let mut all: Vec<(usize, SocketAddr, u64, u64)> = self
            .endpoints
            .iter()
            .enumerate()
            .flat_map(|(k, ep)| {
                ep.peers
                    .abuse()
                    .into_iter()
                    .map(move |(a, m, o)| (k, a, m, o))
            })
            .collect();
        let total: u64 = all.iter().map(|(_, _, m, o)| m + o).sum();
        if total <= self.abuse_reported_total {
            return;
        }
        self.abuse_reported_total = total;
        self.abuse_reported_at = Some(now);
        all.sort_by_key(|(_, _, m, o)| std::cmp::Reverse(m + o));
        let mut out = Vec::new();
        {
            let mut ctx = Ctx {
                vehicle: &mut self.vehicle,
                out: &mut out,
                now,
            };
            for (k, a, m, o) in all.into_iter().take(3) {
                let text = format!("Link {k}: {a} sent {m} malformed, {o} oversized datagrams");
                tracing::warn!("{text}");
                self.link
                    .statustext(&mut ctx, MavSeverity::MAV_SEVERITY_WARNING, &text);
            }
        }
        self.flush(out);
    }

    /// Passes received frames on to every peer of the other links, as PX4
    /// forwards between its MAVLink instances (rule: [`crate::link::forwarded`]).
    fn forward(&mut self) {
        for (from_link, bytes) in self.link.take_forward() {
            for (k, ep) in self.endpoints.iter().enumerate() {
                if k == from_link || self.link.silenced(k) {
                    continue;
                }
                for addr in ep.peers.targets() {
                    send(&ep.socket, &bytes, addr, &mut self.link.stats);
                }
            }
        }
    }

    fn flush(&mut self, out: Vec<Out>) {
        let now = Instant::now();
        for o in out {
            if let (Some(r), Some(MavMessage::STATUSTEXT(t))) = (&mut self.records, o.mav()) {
                // PX4's logger levels: '0' emergency .. '7' debug, as MAV_SEVERITY.
                let level = b'0' + (t.severity as u8).min(7);
                let text = String::from_utf8_lossy(&t.text[..]);
                r.event(
                    level,
                    self.vehicle.status().time_us,
                    text.trim_end_matches('\0'),
                );
            }
            match o.to {
                Dest::All => {
                    let mut recorded = false;
                    for (k, ep) in self.endpoints.iter_mut().enumerate() {
                        if ep.peers.is_empty() || !self.link.may_send(k, o.mav()) {
                            continue;
                        }
                        let mut bytes = o.encode(&self.link.ident, ep.seq);
                        ep.seq = ep.seq.wrapping_add(1);
                        if let Some(b) = self.link.signing.sign(&bytes, k as u8, now) {
                            bytes = b;
                        }
                        if let (false, Some(r)) = (recorded, &mut self.records) {
                            r.frame(&bytes);
                            recorded = true;
                        }
                        for addr in ep.peers.targets() {
                            send(&ep.socket, &bytes, addr, &mut self.link.stats);
                        }
                    }
                }
                Dest::Peer(p) => {
                    if !self.link.may_send(p.link, o.mav()) {
                        continue;
                    }
                    if let Some(ep) = self.endpoints.get_mut(p.link) {
                        let mut bytes = o.encode(&self.link.ident, ep.seq);
                        ep.seq = ep.seq.wrapping_add(1);
                        // Link id = socket index (one signing stream each).
                        if let Some(b) = self.link.signing.sign(&bytes, p.link as u8, now) {
                            bytes = b;
                        }
                        if let Some(r) = &mut self.records {
                            r.frame(&bytes);
                        }
                        send(&ep.socket, &bytes, p.addr, &mut self.link.stats);
                    }
                }
            }
        }
    }

    fn publish(&self) {
        if let Ok(mut s) = self.status.lock() {
            let v = self.vehicle.status();
            *s = Status {
                truth: v.truth,
                armed: v.armed,
                mode: Some(v.mode),
                in_air: v.in_air,
                sim_time: v.t,
                overruns: self.pacer.overruns,
                lost_steps: self.pacer.lost_steps,
                faults: v.faults,
                stats: self.link.stats,
                peers: self.endpoints.iter().map(|e| e.peers.len()).collect(),
                signing: self.link.signing.stats,
            };
        }
    }
}

fn send(sock: &UdpSocket, bytes: &[u8], addr: SocketAddr, stats: &mut LinkStats) {
    if bytes.is_empty() {
        return;
    }
    match sock.try_send_to(bytes, addr) {
        Ok(_) => stats.sent += 1,
        // A full socket buffer or an unreachable peer loses one message;
        // telemetry is periodic and requests are retried by clients.
        Err(_) => stats.send_errors += 1,
    }
}
