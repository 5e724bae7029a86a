//! Pacing of the simulation clock against the wall clock.
//!
//! The sim clock is the physics step counter. With `--speed X` the daemon
//! wakes every [`BATCH`] of wall time and runs every step whose sim time is
//! due: `steps_due = base_steps + X·(now − base_wall)/dt − steps_done`. The
//! target is computed from a fixed base, so rounding never accumulates
//! (drift compensation). When the loop falls more than [`MAX_LAG`] behind
//! (the CPU cannot keep up with X, or the process was stopped) the lag is
//! counted as an overrun and the base is moved: the simulation slows down
//! instead of trying to catch up in a burst. `--speed max` runs fixed
//! batches of [`MAX_BATCH_STEPS`] and yields in between so that clients are
//! served between batches (lockstep-ish: commands apply at batch borders).
//!
//! Held at 1×: while the daemon waits for a client, the pacer runs at
//! min(speed, 1×) — at `--speed max` whenever the vehicle is on the ground
//! (disarmed, or armed before a takeoff; an idle daemon then does not spin
//! a core), at a fixed factor while it is armed and has not taken off yet.
//! So a client always has the real seconds of `COM_DISARM_PRFLT` between
//! its arm and its takeoff (at `max` they would pass in under a
//! millisecond, at 20× in half a second of a loaded machine).
//!
//! Batching keeps the idle daemon cheap: 200 wake-ups per second, not 1000.

use std::time::{Duration, Instant};

/// Wall time between batches in paced mode.
pub const BATCH: Duration = Duration::from_millis(5);
/// Wall time the loop may spend on physics per wake-up before it serves
/// the sockets again.
pub const STEP_BUDGET: Duration = Duration::from_millis(4);
/// Lag beyond which the pacer gives up catching up (an overrun).
pub const MAX_LAG: Duration = Duration::from_millis(100);
/// Steps per batch with `--speed max` (0.2 s of sim time at 1 kHz).
pub const MAX_BATCH_STEPS: u64 = 200;

/// Sim-time / wall-time ratio.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    Factor(f64),
    Max,
}

impl std::str::FromStr for Speed {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "max" {
            return Ok(Speed::Max);
        }
        match s.parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 && x <= 10_000.0 => Ok(Speed::Factor(x)),
            _ => Err(format!("'{s}': expected a factor in (0, 10000] or 'max'")),
        }
    }
}

/// Decides how many physics steps to run at each wake-up.
#[derive(Debug, Clone)]
pub struct Pacer {
    speed: Speed,
    dt: f64,
    base_wall: Instant,
    base_steps: u64,
    /// Waiting for a client: paced at min(speed, 1×).
    held: bool,
    /// Times the loop fell more than [`MAX_LAG`] behind.
    pub overruns: u64,
    /// Physics steps given up at those overruns (sim time not simulated).
    pub lost_steps: u64,
}

impl Pacer {
    pub fn new(speed: Speed, dt: f64, now: Instant, steps_done: u64) -> Self {
        Self {
            speed,
            dt,
            base_wall: now,
            base_steps: steps_done,
            held: speed == Speed::Max,
            overruns: 0,
            lost_steps: 0,
        }
    }

    pub fn speed(&self) -> Speed {
        self.speed
    }

    /// True when the loop runs physics batches back to back (`--speed max`
    /// not held), with no wall-clock pacing.
    pub fn free_running(&self) -> bool {
        self.speed == Speed::Max && !self.held
    }

    /// Holds the pacer at min(speed, 1×) while the daemon waits for a client
    /// (module docs), or releases it; a change re-bases the pacing, so no
    /// lost or burst steps follow.
    pub fn hold(&mut self, held: bool, now: Instant, steps_done: u64) {
        if held == self.held {
            return;
        }
        self.held = held;
        self.base_wall = now;
        self.base_steps = steps_done;
    }

    /// Steps to run now, given how many were run so far.
    pub fn due(&mut self, now: Instant, steps_done: u64) -> u64 {
        let f = match self.speed {
            Speed::Max if !self.held => return MAX_BATCH_STEPS,
            Speed::Max => 1.0,
            Speed::Factor(f) if self.held => f.min(1.0),
            Speed::Factor(f) => f,
        };
        let wall = now.saturating_duration_since(self.base_wall).as_secs_f64();
        let target = self.base_steps + (wall * f / self.dt).floor() as u64;
        let due = target.saturating_sub(steps_done);
        let max_due = (MAX_LAG.as_secs_f64() * f / self.dt).ceil() as u64;
        if due > max_due {
            self.overruns += 1;
            // Run one batch's worth now and treat the rest as lost time.
            let batch = (BATCH.as_secs_f64() * f / self.dt).ceil() as u64;
            self.lost_steps += due.saturating_sub(batch);
            self.base_wall = now;
            self.base_steps = steps_done + batch;
            return batch;
        }
        due
    }

    /// When to wake up next.
    pub fn next_wake(&self, now: Instant) -> Instant {
        if self.free_running() {
            now
        } else {
            now + BATCH
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paces_without_drift() {
        let t0 = Instant::now();
        let mut p = Pacer::new(Speed::Factor(1.0), 0.001, t0, 0);
        let mut done = 0;
        // 1000 wake-ups at irregular intervals adding up to 5 s.
        for k in 1..=1000u64 {
            let now = t0 + Duration::from_micros(5000 * k + (k * 7919) % 800);
            done += p.due(now, done);
        }
        let end = t0 + Duration::from_micros(5_000_000 + (1000 * 7919) % 800);
        let expect = (end - t0).as_secs_f64() / 0.001;
        assert!((done as f64 - expect).abs() <= 1.0, "{done} vs {expect}");
        assert_eq!(p.overruns, 0);
    }

    #[test]
    fn speed_scales_and_a_stall_is_an_overrun() {
        let t0 = Instant::now();
        let mut p = Pacer::new(Speed::Factor(10.0), 0.001, t0, 0);
        let n = p.due(t0 + Duration::from_millis(5), 0);
        assert_eq!(n, 50);
        // A 2 s stall: no burst of 20 000 steps, one overrun.
        let n2 = p.due(t0 + Duration::from_secs(2), n);
        assert!(n2 <= 50, "{n2}");
        assert_eq!(p.overruns, 1);
        assert!(p.lost_steps > 1000, "{}", p.lost_steps);
        assert_eq!("max".parse::<Speed>().unwrap(), Speed::Max);
        assert!("0".parse::<Speed>().is_err());
        assert!("fast".parse::<Speed>().is_err());
    }

    #[test]
    fn held_is_real_time_and_max_is_free_in_the_air() {
        let t0 = Instant::now();
        let mut p = Pacer::new(Speed::Max, 0.001, t0, 0);
        assert!(!p.free_running(), "a new vehicle stands on the ground");
        // 1 s of wall time on the ground: 1 s of sim time, not 5000 batches.
        let mut done = 0;
        for k in 1..=200u64 {
            done += p.due(t0 + Duration::from_millis(5 * k), done);
        }
        assert_eq!(done, 1000);
        assert_eq!(p.next_wake(t0), t0 + BATCH);
        // Take-off: free run, whatever the wall clock says.
        let t1 = t0 + Duration::from_secs(1);
        p.hold(false, t1, done);
        assert!(p.free_running());
        assert_eq!(p.due(t1, done), MAX_BATCH_STEPS);
        assert_eq!(p.next_wake(t1), t1);
        done += 50 * MAX_BATCH_STEPS;
        // Landed 10 s of sim time later, 0.1 s of wall time later: back to
        // 1× from there, with no catch-up burst for the wall time elapsed.
        let t2 = t1 + Duration::from_millis(100);
        p.hold(true, t2, done);
        assert_eq!(p.due(t2, done), 0);
        assert_eq!(p.due(t2 + Duration::from_millis(5), done), 5);
        assert_eq!(p.overruns, 0);
        // A fixed factor held runs at 1x, and at its own pace below 1x.
        let mut f = Pacer::new(Speed::Factor(10.0), 0.001, t0, 0);
        assert_eq!(f.due(t0 + Duration::from_millis(5), 0), 50);
        f.hold(true, t0 + Duration::from_millis(5), 50);
        assert_eq!(f.due(t0 + Duration::from_millis(10), 50), 5);
        f.hold(false, t0 + Duration::from_millis(10), 55);
        assert_eq!(f.due(t0 + Duration::from_millis(15), 55), 50);
        let mut slow = Pacer::new(Speed::Factor(0.5), 0.001, t0, 0);
        slow.hold(true, t0, 0);
        assert_eq!(slow.due(t0 + Duration::from_millis(10), 0), 5);
    }
}
