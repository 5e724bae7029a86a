//! Telemetry on the simulation clock (issue 16): stream rates follow sim
//! time at a fixed speed (the same samples per simulated second at any
//! `--speed`), `--stream-clock wall` and `--speed max` keep wall-clock
//! rates, heartbeats stay at 1 Hz wall; held at 1× while waiting for a
//! client (at `max` on the ground, at any speed between arm and takeoff), so
//! a client has the real seconds of `COM_DISARM_PRFLT`.

use crate::common;

use std::time::{Duration, Instant};

use common::*;
use mavlink::dialects::common::*;
use quadsitl::control::ControllerKind;
use quadsitl::daemon::{self, Config, DaemonHandle, Speed};
use quadsitl::params::Params;

fn start_speed(speed: Speed, wall_streams: bool) -> (DaemonHandle, Client) {
    let mut cfg = Config::new(Params::default(), ControllerKind::ALL[0]);
    cfg.speed = speed;
    cfg.wall_streams = wall_streams;
    cfg.links = vec!["udpin:127.0.0.1:0".parse().unwrap()];
    let h = daemon::spawn(cfg).expect("daemon starts");
    let mut c = Client::new(h.local_addrs[0]);
    c.heartbeat_of_vehicle();
    (h, c)
}

/// ATTITUDE over `wall` of pumping: (wall arrival times, sim stamps in ms).
fn attitudes(c: &mut Client, wall: Duration) -> (Vec<Instant>, Vec<u32>) {
    let t0 = Instant::now();
    let msgs = c.pump(wall);
    let sim = msgs
        .iter()
        .filter_map(|m| match m {
            MavMessage::ATTITUDE(a) => Some(a.time_boot_ms),
            _ => None,
        })
        .collect();
    (
        c.arrivals(t0, |m| matches!(m, MavMessage::ATTITUDE(_))),
        sim,
    )
}

/// Mean sim-time interval between consecutive samples, ms.
fn sim_period_ms(stamps: &[u32]) -> f64 {
    assert!(stamps.len() >= 3, "{} samples", stamps.len());
    (stamps[stamps.len() - 1] - stamps[0]) as f64 / (stamps.len() - 1) as f64
}

/// Sends NAV_TAKEOFF and returns the sim time per wall second over the
/// next wall second.
fn take_off_and_measure_speed(h: &DaemonHandle, c: &mut Client) -> f64 {
    let nan = f32::NAN;
    let a = c.command_long(
        MavCmd::MAV_CMD_NAV_TAKEOFF,
        [nan, nan, nan, nan, nan, nan, nan],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    let (s1, t1) = (h.status().sim_time, Instant::now());
    c.pump(Duration::from_secs(1));
    (h.status().sim_time - s1) / t1.elapsed().as_secs_f64()
}

#[test]
fn streams_follow_sim_time_at_a_fixed_speed_and_wall_time_on_request() {
    // Sim clock at --speed 5: ATTITUDE every 50 ms of sim time, each sample
    // taken at its own sim time (the physics batch stops there), so the sim
    // stamps are 50 ms apart, not a batch's 25 ms grid; 10 ms wall apart.
    let (_h, mut c) = start_speed(Speed::Factor(5.0), false);
    let (wall, sim) = attitudes(&mut c, Duration::from_millis(1500));
    assert_period(&wall, Duration::from_millis(10), "sim-clock ATTITUDE at 5x");
    let p = sim_period_ms(&sim);
    assert!((p - 50.0).abs() < 1.0, "sim period {p} ms");
    let exact = sim.windows(2).filter(|w| w[1] - w[0] == 50).count();
    assert!(exact * 10 >= (sim.len() - 1) * 9, "{sim:?}");
    // Heartbeats stay on the wall clock.
    let t0 = Instant::now();
    c.pump(Duration::from_millis(3200));
    let beats = c.arrivals(t0, |m| matches!(m, MavMessage::HEARTBEAT(_)));
    assert_period(&beats, Duration::from_secs(1), "HEARTBEAT at 5x");

    // --stream-clock wall: 20 Hz wall, 250 ms of sim between samples.
    let (_h, mut c) = start_speed(Speed::Factor(5.0), true);
    let (wall, sim) = attitudes(&mut c, Duration::from_millis(1500));
    assert_period(
        &wall,
        Duration::from_millis(50),
        "wall-clock ATTITUDE at 5x",
    );
    let p = sim_period_ms(&sim);
    assert!((p - 250.0).abs() < 25.0, "sim period {p} ms");
}

#[test]
fn max_runs_at_real_time_on_the_ground_and_keeps_wall_rates() {
    let (h, mut c) = start_speed(Speed::Max, false);
    // Disarmed on the ground: paced at 1x, streams at their wall rates.
    let s0 = h.status().sim_time;
    let (wall, sim) = attitudes(&mut c, Duration::from_millis(1500));
    assert_period(&wall, Duration::from_millis(50), "ATTITUDE at max");
    let p = sim_period_ms(&sim);
    assert!((p - 50.0).abs() < 10.0, "sim period {p} ms on the ground");
    let ground = h.status().sim_time - s0;
    assert!(
        (1.3..2.5).contains(&ground),
        "{ground} s of sim in ~1.6 s wall"
    );
    // Armed on the ground: COM_DISARM_PRFLT (10 s) runs in real seconds, so
    // the vehicle is still armed 3 s of wall time later (free-running, it
    // was disarmed within milliseconds).
    let a = c.arm();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(wait_status(&h, &mut c, Duration::from_secs(2), |s| s.armed));
    c.pump(Duration::from_secs(3));
    let st = h.status();
    assert!(
        st.armed && !st.in_air,
        "armed {} in air {}",
        st.armed,
        st.in_air
    );
    // Takeoff: in the air the loop free-runs, many times real time.
    let rtf = take_off_and_measure_speed(&h, &mut c);
    assert!(rtf > 20.0, "free run in the air: {rtf:.1}x real time");
    assert!(h.status().in_air);
}

#[test]
fn at_a_fixed_speed_an_armed_vehicle_waits_for_its_takeoff_in_real_time() {
    // At 20x, COM_DISARM_PRFLT's 10 s would pass in 0.5 s of wall time: a
    // loaded client would see "Disarmed: no takeoff" before its takeoff.
    // Held at 1x between arm and takeoff, it is still armed 2 s later.
    let (h, mut c) = start_speed(Speed::Factor(20.0), false);
    let a = c.arm();
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(wait_status(&h, &mut c, Duration::from_secs(2), |s| s.armed));
    let s0 = h.status().sim_time;
    c.pump(Duration::from_secs(2));
    let st = h.status();
    assert!(
        st.armed && !st.in_air,
        "armed {} in air {}",
        st.armed,
        st.in_air
    );
    let held = st.sim_time - s0;
    assert!(held < 3.0, "{held} s of sim in 2 s of wall while waiting");
    let rtf = take_off_and_measure_speed(&h, &mut c);
    assert!(rtf > 15.0, "after takeoff: {rtf:.1}x real time");
}
