//! A minimal MAVLink ground station over loopback UDP for the link tests:
//! the daemon runs in-process on an ephemeral `udpin` port; the client is a
//! plain std socket using rust-mavlink for framing (not the daemon's codec).

#![allow(dead_code, deprecated)]

pub mod lossy;
pub mod mission;
pub mod vehicle;

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use mavlink::dialects::common::*;
use mavlink::{MavHeader, MavlinkReader};

use quadsitl::control::ControllerKind;
use quadsitl::daemon::{self, Config, DaemonHandle, Speed};
use quadsitl::params::Params;

/// Starts a daemon at `speed` on `udpin:127.0.0.1:0`.
pub fn start(speed: f64) -> (DaemonHandle, SocketAddr) {
    start_with(speed, Params::default())
}

pub fn start_with(speed: f64, params: Params) -> (DaemonHandle, SocketAddr) {
    start_cfg(speed, Config::new(params, ControllerKind::ALL[0]))
}

/// Starts a daemon keeping its state in `dir` (the others keep none).
pub fn start_in(speed: f64, dir: &std::path::Path) -> (DaemonHandle, SocketAddr) {
    let mut cfg = Config::new(Params::default(), ControllerKind::ALL[0]);
    cfg.state_dir = Some(dir.to_path_buf());
    start_cfg(speed, cfg)
}

/// Starts `cfg` at `speed` on `udpin:127.0.0.1:0`.
pub fn start_cfg(speed: f64, mut cfg: Config) -> (DaemonHandle, SocketAddr) {
    cfg.speed = Speed::Factor(speed);
    cfg.links = vec!["udpin:127.0.0.1:0".parse().unwrap()];
    let h = daemon::spawn(cfg).expect("daemon starts");
    let addr = h.local_addrs[0];
    speeds().insert(addr, speed);
    (h, addr)
}

/// The speed factor each daemon of `start_cfg` was started at, by its link
/// address, for `wait_status`.
fn speeds() -> std::sync::MutexGuard<'static, std::collections::HashMap<SocketAddr, f64>> {
    static SPEEDS: std::sync::OnceLock<
        std::sync::Mutex<std::collections::HashMap<SocketAddr, f64>>,
    > = std::sync::OnceLock::new();
    SPEEDS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner())
}

/// Held by a CPU-bound headless flight: until it drops, the calling thread
/// runs under Linux's `SCHED_IDLE`, so the tests beside it in the suite
/// (tests/suite.rs runs many at once on two cores) whose daemons and
/// clients keep wall-clock time (ACK latencies, stream rates, speed
/// factors, RC and offboard timeouts) get a core whenever they wake. The
/// flight's result does not depend on when it runs, only its wall time.
pub struct Background {
    idle: bool,
}

pub fn background() -> Background {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pid 0 is the calling thread and `param` outlives the call;
    // lowering one's own policy needs no privilege.
    let idle = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } == 0;
    Background { idle }
}

impl Drop for Background {
    fn drop(&mut self) {
        if self.idle {
            let param = libc::sched_param { sched_priority: 0 };
            // SAFETY: as above. Back to the default policy at the process's
            // niceness (libtest may run another test on this thread).
            unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
        }
    }
}

/// A fresh, empty directory under the system's temporary directory, unique
/// to this process and `tag`.
pub fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("quadsitl-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temporary directory");
    d
}

pub struct Client {
    pub sock: UdpSocket,
    pub daemon: SocketAddr,
    pub sysid: u8,
    pub compid: u8,
    seq: u8,
    last_hb: Option<Instant>,
    /// Stop heartbeating (to provoke the link-loss failsafe).
    pub silent: bool,
    /// Everything received, in order (for tests that look back).
    pub log: Vec<(Instant, MavHeader, MavMessage)>,
    /// MAVLink 2 signing of what this client sends (rust-mavlink's own).
    pub signer: Option<mavlink::SigningData>,
    /// The last datagram sent (a capture, for replays).
    pub last_sent: Vec<u8>,
}

impl Client {
    pub fn new(daemon: SocketAddr) -> Self {
        Self::with_ids(daemon, 255, 190)
    }

    pub fn with_ids(daemon: SocketAddr, sysid: u8, compid: u8) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let mut c = Self {
            sock,
            daemon,
            sysid,
            compid,
            seq: 0,
            last_hb: None,
            silent: false,
            log: Vec::new(),
            signer: None,
            last_sent: Vec::new(),
        };
        c.heartbeat();
        c
    }

    pub fn send(&mut self, msg: &MavMessage) {
        let mut buf = Vec::new();
        let h = MavHeader {
            system_id: self.sysid as u32,
            component_id: self.compid,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        mavlink::write_v2_msg_signed(&mut buf, h, msg, self.signer.as_ref()).unwrap();
        self.sock.send_to(&buf, self.daemon).unwrap();
        self.last_sent = buf;
    }

    pub fn send_raw(&mut self, bytes: &[u8]) {
        self.sock.send_to(bytes, self.daemon).unwrap();
    }

    pub fn heartbeat(&mut self) {
        if self.silent {
            return;
        }
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }));
        self.last_hb = Some(Instant::now());
    }

    /// Receives for up to `timeout`, heartbeating at 1 Hz as a GCS does.
    pub fn pump(&mut self, timeout: Duration) -> Vec<MavMessage> {
        let end = Instant::now() + timeout;
        let mut got = Vec::new();
        let mut buf = [0u8; 4096];
        while Instant::now() < end {
            if self
                .last_hb
                .is_none_or(|t| t.elapsed() > Duration::from_secs(1))
            {
                self.heartbeat();
            }
            match self.sock.recv_from(&mut buf) {
                Ok((n, _)) => {
                    let mut r = MavlinkReader::new(&buf[..n]);
                    while let Ok((h, m)) = r.read_any_message::<MavMessage>() {
                        self.log.push((Instant::now(), h, m.clone()));
                        got.push(m);
                    }
                }
                Err(_) => continue,
            }
        }
        got
    }

    /// Waits for the first message matching `f`.
    pub fn wait<T>(
        &mut self,
        timeout: Duration,
        mut f: impl FnMut(&MavMessage) -> Option<T>,
    ) -> Option<T> {
        let end = Instant::now() + timeout;
        let mut buf = [0u8; 4096];
        while Instant::now() < end {
            if self
                .last_hb
                .is_none_or(|t| t.elapsed() > Duration::from_secs(1))
            {
                self.heartbeat();
            }
            if let Ok((n, _)) = self.sock.recv_from(&mut buf) {
                let mut r = MavlinkReader::new(&buf[..n]);
                while let Ok((h, m)) = r.read_any_message::<MavMessage>() {
                    self.log.push((Instant::now(), h, m.clone()));
                    if let Some(t) = f(&m) {
                        return Some(t);
                    }
                }
            }
        }
        None
    }

    pub fn command_long(&mut self, cmd: MavCmd, p: [f32; 7]) -> COMMAND_ACK_DATA {
        self.send(&command_long_msg(cmd, p, 0));
        self.wait(Duration::from_secs(2), |m| match m {
            MavMessage::COMMAND_ACK(a) if a.command == cmd => Some(a.clone()),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no COMMAND_ACK for {cmd:?}"))
    }

    /// MAV_CMD_REQUEST_MESSAGE for message `id`: the ACK's result.
    pub fn request_message(&mut self, id: u32) -> MavResult {
        self.command_long(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .result
    }

    pub fn heartbeat_of_vehicle(&mut self) -> HEARTBEAT_DATA {
        self.wait(Duration::from_secs(3), |m| match m {
            MavMessage::HEARTBEAT(h) => Some(h.clone()),
            _ => None,
        })
        .expect("vehicle heartbeat")
    }

    /// Waits until SYS_STATUS reports the pre-arm check healthy (with the
    /// sensor suite, the daemon's default, once the estimator has
    /// converged; QGC reads the same bit): true if it did within `timeout`.
    pub fn wait_ready(&mut self, timeout: Duration) -> bool {
        self.wait(timeout, |m| match m {
            MavMessage::SYS_STATUS(s)
                if s.onboard_control_sensors_health
                    .contains(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK) =>
            {
                Some(())
            }
            _ => None,
        })
        .is_some()
    }

    /// Arms as a ground station does: once the vehicle reports itself ready
    /// (at most 30 s of wall time; the estimator needs a few simulated
    /// seconds), then MAV_CMD_COMPONENT_ARM_DISARM, asked again after a
    /// refusal (the readiness bit may be a stream period old). The last ACK.
    pub fn arm(&mut self) -> COMMAND_ACK_DATA {
        assert!(
            self.wait_ready(Duration::from_secs(30)),
            "the vehicle never reported the pre-arm check healthy"
        );
        let mut ack = self.command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM);
        for _ in 0..5 {
            if ack.result == MavResult::MAV_RESULT_ACCEPTED {
                break;
            }
            self.pump(Duration::from_millis(300));
            ack = self.command_long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, ARM);
        }
        ack
    }

    /// Arrival times of the logged messages since `since` that match `f`.
    pub fn arrivals(&self, since: Instant, f: impl Fn(&MavMessage) -> bool) -> Vec<Instant> {
        self.log
            .iter()
            .filter(|(t, _, m)| *t >= since && f(m))
            .map(|(t, _, _)| *t)
            .collect()
    }

    /// Texts of STATUSTEXTs received so far, chunks (same non-zero id) joined.
    pub fn texts(&self) -> Vec<String> {
        let mut out: Vec<(u16, String)> = Vec::new();
        for (_, _, m) in &self.log {
            if let MavMessage::STATUSTEXT(s) = m {
                let t = s.text.to_str().unwrap_or("").to_string();
                match out.last_mut() {
                    Some((id, acc)) if s.id != 0 && *id == s.id => acc.push_str(&t),
                    _ => out.push((s.id, t)),
                }
            }
        }
        out.into_iter().map(|(_, t)| t).collect()
    }
}

pub const NAN: f32 = f32::NAN;

/// MAV_CMD_COMPONENT_ARM_DISARM parameters that arm.
pub const ARM: [f32; 7] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];

/// The paper's measurement (true state plus white noise, no estimator):
/// for tests that check the flight stack to the centimetre, which the
/// daemon's default sensor suite (GPS error of metres) would hide.
pub fn paper() -> Params {
    let mut p = Params::default();
    p.set("SIM_SENSORS", 0.0).unwrap();
    p
}

/// COMMAND_LONG to system 1 with parameters `p`.
pub fn command_long_msg(cmd: MavCmd, p: [f32; 7], confirmation: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command: cmd,
        target_system: 1,
        target_component: 1,
        confirmation,
    })
}

/// Asserts that `stamps` (arrival times, in order) come every `nominal` of
/// wall time, within ±20 % in rate, over at least three of them.
///
/// The mean interval from the first to the last arrival, not a count in a
/// window: on a loaded machine one late message crosses a window's edge and
/// changes a count by one, while a delay only moves the mean by
/// delay / intervals. A stream that stops (fewer than three) or runs at
/// another rate still fails.
pub fn assert_period(stamps: &[Instant], nominal: Duration, what: &str) {
    assert!(stamps.len() >= 3, "{what}: {} arrivals", stamps.len());
    let span = stamps[stamps.len() - 1].duration_since(stamps[0]);
    let period = span.as_secs_f64() / (stamps.len() - 1) as f64;
    let want = nominal.as_secs_f64();
    assert!(
        want / 1.2 < period && period < want / 0.8,
        "{what}: every {:.1} ms, nominal {:.1} ms ({} arrivals)",
        period * 1e3,
        want * 1e3,
        stamps.len()
    );
}

/// Arms (once ready), takes off to `MIS_TAKEOFF_ALT` and waits (at most
/// `timeout` of wall time) for the vehicle to hover in Hold: the start of
/// every test that needs a flying vehicle.
pub fn airborne(h: &DaemonHandle, c: &mut Client, timeout: Duration) {
    let a = c.arm();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED, "{:?}", c.texts());
    let a = c.command_long(MavCmd::MAV_CMD_NAV_TAKEOFF, [NAN; 7]);
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED, "{:?}", c.texts());
    assert!(
        wait_status(h, c, timeout, |s| s.in_air
            && s.mode == Some(quadsitl::flight::FlightMode::Hold)),
        "never hovering in Hold: {:?}",
        c.texts()
    );
}

/// Polls `f` on the daemon status until it holds or `timeout` passes. For a
/// daemon of `start_cfg` at factor S, `timeout` also means `timeout` × S of
/// sim time: while a loaded machine keeps the sim behind its factor
/// ("Sim overrun: cannot keep up"), the wait goes on until the vehicle has
/// had that sim time (at most 4 × `timeout` of wall), so what a test allows
/// the vehicle is the same on a busy machine as on a quiet one.
pub fn wait_status(
    h: &DaemonHandle,
    c: &mut Client,
    timeout: Duration,
    f: impl Fn(&daemon::Status) -> bool,
) -> bool {
    let t0 = Instant::now();
    let sim_budget = h
        .local_addrs
        .first()
        .and_then(|a| speeds().get(a).copied())
        .map(|speed| (h.status().sim_time, timeout.as_secs_f64() * speed));
    loop {
        let st = h.status();
        if f(&st) {
            return true;
        }
        let wall = t0.elapsed();
        let sim_short = sim_budget.is_some_and(|(sim0, budget)| st.sim_time - sim0 < budget);
        if wall >= timeout && !(sim_short && wall < 4 * timeout) {
            return false;
        }
        c.pump(Duration::from_millis(50));
    }
}
