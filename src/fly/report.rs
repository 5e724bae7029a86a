//! The report of a headless flight (`quadsitl fly`, SPEC §3 and §10) and
//! the running metrics behind it, measured against the reference on the
//! *true* state once per physics step (1 kHz).
//!
//! Metrics (after the scenario's transient window unless stated):
//! - `pos_rms_m`, `pos_max_m`: 3-D position error RMS and maximum;
//! - `yaw_rms_rad`: wrapped yaw error RMS;
//! - `settle_s` (set-point scenarios only): the latest time any stepped
//!   position axis is outside 2 % of its step, from t = 0; `yaw_settle_s`
//!   likewise for yaw; `overshoot_m`: largest excursion past the set point;
//! - `shock_peak_m`, `recovery_s` (scenarios with a shock): peak 3-D error
//!   after the shock, and the time from the shock until the error stays
//!   within 5 cm (null if it never does);
//! - `rotor_max_rad_s`, `saturated_frac` (fraction of control ticks in
//!   which the allocator cut something), `tilt_max_deg` (true tilt), all
//!   over the whole flight;
//! - control effort after the transient (SPEC §10): `rotor_hf_rms_rad_s`,
//!   the RMS over the window and the four rotors of the rotor command minus
//!   its centred 0.1 s moving average (chatter), and `rotor_tv_rad_s2`, the
//!   total variation Σ|Δω| of the rotor commands per second of window,
//!   averaged over the four rotors (rad/s per s);
//! - `airborne`: the vehicle was off the ground and at least
//!   [`AIRBORNE_M`] up at some time.
//!
//! `ok` means it flew (SPEC §10): false when the loop failed (crash,
//! divergence, plant fault), when the vehicle flipped (true tilt beyond
//! 90°), when it never left the ground although the reference asked it to
//! climb above [`AIRBORNE_M`], or when it ended farther than `--max-error`
//! (default [`DEFAULT_MAX_ERROR_M`]) from the reference.

use nalgebra::Vector3;
use serde::Serialize;

use crate::math::bounds::{at_least, at_most};
use crate::math::wrap_pi;
use crate::msg::Reference;
use crate::scenario::Scenario;
use crate::sim::Sim;

/// Error band that counts as "recovered" after a shock, m.
pub const RECOVERY_BAND_M: f64 = 0.05;
/// Settling band as a fraction of the step.
pub const SETTLE_FRAC: f64 = 0.02;
/// Height above the ground that counts as flying, m.
pub const AIRBORNE_M: f64 = 0.1;
/// Default of `--max-error`: the largest final distance from the reference
/// that still counts as `ok`, m.
pub const DEFAULT_MAX_ERROR_M: f64 = 2.0;
/// Length of the centred moving average that `rotor_hf_rms_rad_s` removes, s.
pub const HF_WINDOW_S: f64 = 0.1;

/// The JSON summary of SPEC §3 (fields that do not apply are null).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FlightReport {
    pub scenario: String,
    pub controller: String,
    pub sim_s: f64,
    pub wall_s: f64,
    pub rtf: f64,
    pub pos_rms_m: Option<f64>,
    pub pos_max_m: Option<f64>,
    pub yaw_rms_rad: Option<f64>,
    pub settle_s: Option<f64>,
    pub yaw_settle_s: Option<f64>,
    pub overshoot_m: Option<f64>,
    pub shock_peak_m: Option<f64>,
    pub recovery_s: Option<f64>,
    pub rotor_max_rad_s: f64,
    pub saturated_frac: f64,
    pub tilt_max_deg: f64,
    /// With the estimator (`SIM_SENSORS=1`): RMS of the estimate's error
    /// against the truth after the transient: position (m), velocity (m/s)
    /// and attitude (the angle of the rotation between estimated and true
    /// attitude, deg). Null with the paper's measurement.
    pub est_pos_rms_m: Option<f64>,
    pub est_vel_rms_mps: Option<f64>,
    pub est_att_rms_deg: Option<f64>,
    /// Chatter: rotor command minus its centred 0.1 s moving average, RMS
    /// over the window and the four rotors, rad/s (null if the window is
    /// shorter than 0.1 s).
    pub rotor_hf_rms_rad_s: Option<f64>,
    /// Total variation of the rotor commands per second of window, mean
    /// over the four rotors, rad/s².
    pub rotor_tv_rad_s2: Option<f64>,
    /// The vehicle left the ground (at least [`AIRBORNE_M`] up).
    pub airborne: bool,
    /// Distance from the reference at the end of the flight, m.
    pub final_error_m: f64,
    pub ok: bool,
    /// Why the flight failed (null when ok).
    pub failure: Option<String>,
    /// Sim time of the failure, s.
    pub failure_t: Option<f64>,
    /// Missions only: RMS and maximum distance of the true position from
    /// the circle being flown (NAV_LOITER_TURNS), from its entry point on,
    /// m. Absent for scenarios and for missions without a circle.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub circle_rms_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub circle_max_m: Option<f64>,
}

/// Running metrics of a flight.
pub(super) struct Metrics {
    /// Start of the measured window: the transient less 1e-9 s (a sample
    /// at the transient's own time counts despite rounding), s.
    window_t0: f64,
    step: Option<(Vector3<f64>, f64)>,
    shock_t: Option<f64>,
    sum_e2: f64,
    sum_yaw2: f64,
    n: u64,
    /// Largest squared error after the transient, m².
    e2_max: f64,
    last_out: [f64; 3],
    yaw_last_out: f64,
    overshoot: f64,
    /// Largest squared error after the shock, m².
    shock_peak2: f64,
    shock_last_out: Option<f64>,
    rotor_max: f64,
    /// Smallest cos(tilt) seen; acos only once at the end.
    tilt_cos_min: f64,
    /// Squared estimate errors summed after the transient (position m²,
    /// velocity m²/s², attitude rad²) and their count.
    est_sum: [f64; 3],
    est_n: u64,
    ticks: u64,
    sat_ticks: u64,
    /// First time the true tilt passed 90°, s.
    flip_t: Option<f64>,
    airborne: bool,
    /// The reference asked for more than [`AIRBORNE_M`] of height.
    asked_to_fly: bool,
    /// Squared distance from the reference at the last sample, m².
    last_e2: f64,
    hf: RotorEffort,
}

/// Running control-effort metrics of the rotor commands, sampled once per
/// physics step: the high-pass residual about a centred moving average
/// (a ring of 2h + 1 samples, the centre one compared with the ring's mean)
/// and the total variation.
struct RotorEffort {
    /// As [`Metrics`]' `window_t0`, s.
    window_t0: f64,
    half: usize,
    /// The last 2h + 1 samples (time, rotor commands); once full, the
    /// oldest is at `head` and is overwritten by the next sample (a plain
    /// ring: a `VecDeque` push and pop per step cost twice as much).
    ring: Vec<(f64, [f64; 4])>,
    head: usize,
    sum: [f64; 4],
    hf_sum2: f64,
    hf_n: u64,
    tv: f64,
    tv_t0: Option<f64>,
    tv_t1: f64,
    last: Option<[f64; 4]>,
}

impl RotorEffort {
    fn new(transient: f64, dt: f64) -> Self {
        let half = ((HF_WINDOW_S / 2.0) / dt).round().max(1.0) as usize;
        Self {
            window_t0: transient - 1e-9,
            half,
            ring: Vec::with_capacity(2 * half + 1),
            head: 0,
            sum: [0.0; 4],
            hf_sum2: 0.0,
            hf_n: 0,
            tv: 0.0,
            tv_t0: None,
            tv_t1: 0.0,
            last: None,
        }
    }

    fn sample(&mut self, t: f64, w: &[f64; 4]) {
        let in_window = t >= self.window_t0;
        if in_window {
            if let Some(last) = self.last {
                self.tv += w.iter().zip(&last).map(|(a, b)| (a - b).abs()).sum::<f64>() / 4.0;
                self.tv_t1 = t;
            } else {
                self.tv_t0 = Some(t);
            }
            self.last = Some(*w);
        }
        let len = 2 * self.half + 1;
        for (s, x) in self.sum.iter_mut().zip(w) {
            *s += x;
        }
        if self.ring.len() < len {
            self.ring.push((t, *w));
            if self.ring.len() < len {
                return;
            }
        } else {
            let (_, old) = std::mem::replace(&mut self.ring[self.head], (t, *w));
            for (s, x) in self.sum.iter_mut().zip(&old) {
                *s -= x;
            }
            self.head = if self.head + 1 == len {
                0
            } else {
                self.head + 1
            };
        }
        let centre = self.head + self.half;
        let (tc, c) = self.ring[if centre >= len { centre - len } else { centre }];
        if tc >= self.window_t0 {
            let n = len as f64;
            self.hf_sum2 += c
                .iter()
                .zip(&self.sum)
                .map(|(x, s)| (x - s / n).powi(2))
                .sum::<f64>();
            self.hf_n += 4;
        }
    }

    fn hf_rms(&self) -> Option<f64> {
        (self.hf_n > 0).then(|| (self.hf_sum2 / self.hf_n as f64).sqrt())
    }

    fn tv_per_s(&self) -> Option<f64> {
        self.tv_t0
            .filter(|t0| self.tv_t1 > *t0)
            .map(|t0| self.tv / (self.tv_t1 - t0))
    }
}

impl Metrics {
    pub(super) fn for_scenario(sc: &Scenario, sim: &Sim) -> Self {
        let p0 = sim.plant.state;
        let step = sc.is_step_scenario().then(|| {
            let r = sc.reference.at(0.0);
            (r.pos_enu - p0.pos_enu, wrap_pi(r.yaw - p0.euler.z))
        });
        Self::new(sc.transient_s, step, sc.duration_s, sim)
    }

    /// `step`: the set-point step (position, yaw) for settling metrics;
    /// `duration`: the flight length (a shock after it is not reported).
    pub(super) fn new(
        transient: f64,
        step: Option<(Vector3<f64>, f64)>,
        duration: f64,
        sim: &Sim,
    ) -> Self {
        let d = &sim.plant.disturbance;
        let has_shock = d.shove_force.norm() > 0.0 || d.shove_torque.norm() > 0.0;
        Self {
            window_t0: transient - 1e-9,
            step,
            shock_t: (d.shove_t >= 0.0 && has_shock && d.shove_t < duration).then_some(d.shove_t),
            sum_e2: 0.0,
            sum_yaw2: 0.0,
            n: 0,
            e2_max: 0.0,
            last_out: [0.0; 3],
            yaw_last_out: 0.0,
            overshoot: 0.0,
            shock_peak2: 0.0,
            shock_last_out: None,
            rotor_max: 0.0,
            tilt_cos_min: 1.0,
            est_sum: [0.0; 3],
            est_n: 0,
            ticks: 0,
            sat_ticks: 0,
            flip_t: None,
            airborne: false,
            asked_to_fly: false,
            last_e2: 0.0,
            hf: RotorEffort::new(transient, sim.dt),
        }
    }

    pub(super) fn control_tick(&mut self, saturated: bool) {
        self.ticks += 1;
        self.sat_ticks += saturated as u64;
    }

    pub(super) fn sample(&mut self, sim: &Sim, r: &Reference) {
        let t = sim.time();
        let s = &sim.plant.state;
        let e = r.pos_enu - s.pos_enu;
        // Squared norms throughout: the square root is taken once, at the end.
        let en2 = e.norm_squared();
        let eyaw = wrap_pi(r.yaw - s.euler.z);
        // The running extremes start finite and stay so, so the plain
        // compare-and-selects of `math::bounds` give what `f64::max`/`min`
        // give (a NaN sample leaves them as they are) for about a fifth of
        // the instructions (six extremes per step).
        self.rotor_max = sim
            .out
            .rotor_cmd
            .iter()
            .fold(self.rotor_max, |a, b| at_least(*b, a));
        let cos_tilt = sim.plant.cos_tilt();
        self.tilt_cos_min = at_most(cos_tilt, self.tilt_cos_min);
        if cos_tilt < 0.0 && self.flip_t.is_none() {
            self.flip_t = Some(t);
        }
        self.airborne |= !sim.plant.on_ground && s.pos_enu.z >= AIRBORNE_M;
        self.asked_to_fly |= r.pos_enu.z >= AIRBORNE_M;
        self.last_e2 = en2;
        self.hf.sample(t, &sim.out.rotor_cmd);
        if t >= self.window_t0 {
            if let Some(e) = sim.nav.as_ref().and_then(|n| n.estimate()) {
                // The three fields by value: a reference into `e` handed to
                // the (not inlined) error function made the whole estimate
                // be built on the stack (33 fields, about 40 instructions).
                let (q, pos, vel) = (e.q_enu_flu, e.pos_enu, e.vel_enu);
                let att = crate::sim::nav::attitude_error_rad(&q, sim.plant.euler_trig());
                self.est_sum[0] += (pos - s.pos_enu).norm_squared();
                self.est_sum[1] += (vel - s.vel_enu).norm_squared();
                self.est_sum[2] += att * att;
                self.est_n += 1;
            }
            self.sum_e2 += en2;
            self.sum_yaw2 += eyaw * eyaw;
            self.n += 1;
            self.e2_max = at_least(en2, self.e2_max);
        }
        if let Some((step, yaw_step)) = self.step {
            for i in 0..3 {
                if step[i].abs() > 1e-9 {
                    if e[i].abs() > SETTLE_FRAC * step[i].abs() {
                        self.last_out[i] = t;
                    }
                    // Past the set point means the error has the other sign.
                    self.overshoot = self.overshoot.max(-e[i] * step[i].signum());
                }
            }
            if yaw_step.abs() > 1e-9 && eyaw.abs() > SETTLE_FRAC * yaw_step.abs() {
                self.yaw_last_out = t;
            }
        }
        if let Some(ts) = self.shock_t {
            if t >= ts {
                self.shock_peak2 = self.shock_peak2.max(en2);
                if en2 > RECOVERY_BAND_M * RECOVERY_BAND_M {
                    self.shock_last_out = Some(t);
                }
            }
        }
    }

    /// The flight's report. `failure` is the loop's own (crash, divergence,
    /// fault); the checks of `ok` that look at the whole flight (flip, never
    /// airborne, final error beyond `max_error_m`) are added here.
    pub(super) fn report(
        &self,
        name: &str,
        sim: &Sim,
        wall_s: f64,
        failure: Option<(String, f64)>,
        max_error_m: f64,
    ) -> FlightReport {
        let sim_s = sim.time();
        let final_error = self.last_e2.sqrt();
        let failure = failure.or_else(|| self.flight_failure(sim_s, final_error, max_error_m));
        let measured = self.n > 0;
        let settle = self.step.map(|(step, _)| {
            (0..3)
                .filter(|i| step[*i].abs() > 1e-9)
                .map(|i| self.last_out[i])
                .fold(0.0, f64::max)
        });
        let ok = failure.is_none();
        let shock_seen = self.shock_t.filter(|ts| sim_s > *ts);
        let est = |i: usize, scale: f64| {
            (self.est_n > 0).then(|| (self.est_sum[i] / self.est_n as f64).sqrt() * scale)
        };
        FlightReport {
            scenario: name.to_string(),
            controller: sim.kind.to_string(),
            sim_s,
            wall_s,
            rtf: if wall_s > 0.0 {
                sim_s / wall_s
            } else {
                f64::INFINITY
            },
            pos_rms_m: measured.then(|| (self.sum_e2 / self.n as f64).sqrt()),
            pos_max_m: measured.then(|| self.e2_max.sqrt()),
            yaw_rms_rad: measured.then(|| (self.sum_yaw2 / self.n as f64).sqrt()),
            settle_s: settle.filter(|_| ok),
            yaw_settle_s: self
                .step
                .filter(|(_, y)| y.abs() > 1e-9 && ok)
                .map(|_| self.yaw_last_out),
            overshoot_m: self.step.filter(|_| ok).map(|_| self.overshoot),
            shock_peak_m: shock_seen.map(|_| self.shock_peak2.sqrt()),
            recovery_s: shock_seen.and_then(|ts| match self.shock_last_out {
                None => Some(0.0),
                // Still outside the band at the end: never recovered.
                Some(last) if last >= sim_s - sim.dt * 1.5 => None,
                Some(last) => Some(last - ts),
            }),
            rotor_max_rad_s: self.rotor_max,
            saturated_frac: if self.ticks > 0 {
                self.sat_ticks as f64 / self.ticks as f64
            } else {
                0.0
            },
            tilt_max_deg: self.tilt_cos_min.clamp(-1.0, 1.0).acos().to_degrees(),
            est_pos_rms_m: est(0, 1.0),
            est_vel_rms_mps: est(1, 1.0),
            est_att_rms_deg: est(2, 180.0 / std::f64::consts::PI),
            rotor_hf_rms_rad_s: self.hf.hf_rms(),
            rotor_tv_rad_s2: self.hf.tv_per_s(),
            airborne: self.airborne,
            final_error_m: final_error,
            ok,
            failure_t: failure.as_ref().map(|f| f.1),
            failure: failure.map(|f| f.0),
            circle_rms_m: None,
            circle_max_m: None,
        }
    }
}

impl Metrics {
    /// Why a flight that the loop completed still did not fly.
    fn flight_failure(
        &self,
        sim_s: f64,
        final_error: f64,
        max_error_m: f64,
    ) -> Option<(String, f64)> {
        if let Some(t) = self.flip_t {
            let deg = self.tilt_cos_min.clamp(-1.0, 1.0).acos().to_degrees();
            return Some((format!("flipped: tilt beyond 90 deg (max {deg:.0} deg)"), t));
        }
        if self.asked_to_fly && !self.airborne {
            return Some(("never left the ground".to_string(), sim_s));
        }
        if final_error > max_error_m {
            return Some((
                format!(
                    "ended {final_error:.2} m from the reference (--max-error {max_error_m} m)"
                ),
                sim_s,
            ));
        }
        None
    }
}

impl Scenario {
    /// True for a set-point scenario (settling time and overshoot apply).
    pub fn is_step_scenario(&self) -> bool {
        self.reference.is_step()
    }
}

impl FlightReport {
    /// Human summary for the terminal.
    pub fn summary(&self) -> String {
        let f = |v: Option<f64>, unit: &str, scale: f64| match v {
            Some(x) => format!("{:.4} {unit}", x * scale),
            None => "n/a".to_string(),
        };
        let mut s = format!(
            "{} with {}: {} after {:.2} s sim in {:.3} s wall ({:.0}x real time)\n",
            self.scenario,
            self.controller,
            if self.ok { "ok" } else { "FAILED" },
            self.sim_s,
            self.wall_s,
            self.rtf
        );
        if let (Some(why), Some(t)) = (&self.failure, self.failure_t) {
            s += &format!("  failure at t = {t:.3} s: {why}\n");
        }
        s += &format!(
            "  position error after transient: rms {}, max {}\n  yaw rms {}\n",
            f(self.pos_rms_m, "mm", 1e3),
            f(self.pos_max_m, "mm", 1e3),
            f(self.yaw_rms_rad, "rad", 1.0)
        );
        if self.settle_s.is_some() {
            s += &format!(
                "  settling (2 %): position {}, yaw {}; overshoot {}\n",
                f(self.settle_s, "s", 1.0),
                f(self.yaw_settle_s, "s", 1.0),
                f(self.overshoot_m, "mm", 1e3)
            );
        }
        if self.shock_peak_m.is_some() {
            s += &format!(
                "  shock: peak {}, back within 5 cm after {}\n",
                f(self.shock_peak_m, "m", 1.0),
                f(self.recovery_s, "s", 1.0)
            );
        }
        if self.circle_max_m.is_some() {
            s += &format!(
                "  circle (from entry): distance from the circle rms {}, max {}\n",
                f(self.circle_rms_m, "mm", 1e3),
                f(self.circle_max_m, "mm", 1e3)
            );
        }
        s += &format!(
            "  rotors: max {:.1} rad/s, saturated {:.2} % of ticks; max tilt {:.1} deg\n",
            self.rotor_max_rad_s,
            self.saturated_frac * 100.0,
            self.tilt_max_deg
        );
        s += &format!(
            "  effort after transient: chatter (hf rms) {}, total variation {}\n",
            f(self.rotor_hf_rms_rad_s, "rad/s", 1.0),
            f(self.rotor_tv_rad_s2, "rad/s^2", 1.0)
        );
        s += &format!(
            "  airborne: {}; final error {:.4} m",
            if self.airborne { "yes" } else { "no" },
            self.final_error_m
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn effort_of_a_known_signal() {
        // Given rotors at 300 rad/s plus a 50 Hz square wave of ±2 rad/s
        // (period 20 ms, inside the 0.1 s average), sampled at 1 kHz after
        // the transient: the residual RMS is the wave's, 2 rad/s, and the
        // total variation is 4 rad/s per half period, 400 rad/s².
        let dt = 0.001;
        let mut e = RotorEffort::new(1.0, dt);
        for k in 0..5000 {
            let t = k as f64 * dt;
            let a = if (k / 10) % 2 == 0 { 2.0 } else { -2.0 };
            e.sample(t, &[300.0 + a; 4]);
        }
        let hf = e.hf_rms().unwrap();
        assert!((hf - 2.0).abs() < 0.05, "hf {hf}");
        let tv = e.tv_per_s().unwrap();
        assert!((tv - 400.0).abs() < 5.0, "tv {tv}");
        // A constant command has neither.
        let mut c = RotorEffort::new(0.0, dt);
        for k in 0..500 {
            c.sample(k as f64 * dt, &[250.0; 4]);
        }
        assert!(c.hf_rms().unwrap() < 1e-9 && c.tv_per_s().unwrap() < 1e-9);
    }
}
