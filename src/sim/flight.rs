//! Headless flight of a scenario or a mission (`quadsitl fly`): lockstep,
//! no sockets, as fast as the CPU allows, with the metrics of SPEC §3
//! measured against the reference on the *true* state. A scenario's
//! reference is analytic ([`fly`]); a mission's comes from the mission
//! executor stepped on the measured state ([`fly_mission`]).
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
//!   over the whole flight.

use std::io::Write;

use nalgebra::Vector3;
use serde::Serialize;

use super::{SetupError, Sim};
use crate::control::ControllerKind;
use crate::math::wrap_pi;
use crate::mission::executor::{Executor, MissionEvent};
use crate::mission::Mission;
use crate::msg::{QuadState, Reference};
use crate::params::Params;
use crate::scenario::Scenario;

/// Error band that counts as "recovered" after a shock, m.
pub const RECOVERY_BAND_M: f64 = 0.05;
/// Settling band as a fraction of the step.
pub const SETTLE_FRAC: f64 = 0.02;
/// Position error beyond which the flight counts as diverged, m.
pub const DIVERGED_M: f64 = 100.0;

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

/// Options of one headless flight.
#[derive(Debug, Clone)]
pub struct FlyOptions {
    pub controller: ControllerKind,
    /// `NAME=VALUE` overrides applied after the scenario's own.
    pub overrides: Vec<(String, f64)>,
    pub seed: Option<u64>,
    /// Write every n-th physics step to the CSV (1 = every step).
    pub csv_every: u64,
}

impl Default for FlyOptions {
    fn default() -> Self {
        Self {
            controller: ControllerKind::DEFAULT,
            overrides: Vec::new(),
            seed: None,
            csv_every: 10,
        }
    }
}

/// Builds the parameter set of a scenario flight.
pub fn scenario_params(sc: &Scenario, opt: &FlyOptions) -> Result<Params, String> {
    let mut p = Params::default();
    sc.apply_params(&mut p)?;
    apply_options(&mut p, opt)?;
    Ok(p)
}

/// Applies `--seed` and then every `--param` of `opt` over `p`.
fn apply_options(p: &mut Params, opt: &FlyOptions) -> Result<(), String> {
    if let Some(seed) = opt.seed {
        p.set("SIM_SEED", seed as f64)
            .map_err(|e| format!("--seed: {e}"))?;
    }
    for (n, v) in &opt.overrides {
        p.set(n, *v).map_err(|e| format!("--param {n}: {e}"))?;
    }
    Ok(())
}

/// CSV header of the time series.
pub const CSV_HEADER: &str = "t,x,y,z,vx,vy,vz,roll,pitch,yaw,p,q,r,\
m_x,m_y,m_z,m_vx,m_vy,m_vz,m_roll,m_pitch,m_yaw,m_p,m_q,m_r,\
ref_x,ref_y,ref_z,ref_vx,ref_vy,ref_vz,ref_ax,ref_ay,ref_az,ref_yaw,\
att_ref_roll,att_ref_pitch,att_ref_yaw,w1,w2,w3,w4,thrust_sp,tau_x_sp,tau_y_sp,tau_z_sp,\
dist_x,dist_y,dist_z,inj_ax,inj_ay,inj_az,inj_mx,inj_my,inj_mz,saturated";

/// Number of columns of [`CSV_HEADER`] and of a [`loop_row`].
pub const CSV_COLUMNS: usize = 56;

/// One sample of the loop, in [`CSV_HEADER`] order.
pub type Row = [f64; CSV_COLUMNS];

/// The current loop state as one row of the time series.
pub fn loop_row(sim: &Sim, r: &Reference) -> Row {
    let s = &sim.plant.state;
    let m = &sim.meas;
    let o = &sim.out;
    let mut row: Row = [0.0; CSV_COLUMNS];
    let mut k = 0;
    let mut put = |v: f64| {
        row[k] = v;
        k += 1;
    };
    put(sim.time());
    for st in [s, m] {
        for v in [st.pos_enu, st.vel_enu, st.euler, st.omega_flu] {
            v.iter().for_each(|x| put(*x));
        }
    }
    for v in [r.pos_enu, r.vel_enu, r.acc_enu] {
        v.iter().for_each(|x| put(*x));
    }
    put(r.yaw);
    o.att_ref.iter().for_each(|x| put(*x));
    o.rotor_cmd.iter().for_each(|x| put(*x));
    put(o.wrench_sp.thrust);
    o.wrench_sp.torque_flu.iter().for_each(|x| put(*x));
    o.dist_est.iter().for_each(|x| put(*x));
    // The injected disturbance as an acceleration on the true mass: what the
    // observer's estimate should mirror (with opposite sign convention e = r − p).
    let d = &sim.plant.disturbance;
    (d.last_force / sim.plant.params.mass)
        .iter()
        .for_each(|x| put(*x));
    d.last_torque.iter().for_each(|x| put(*x));
    put(o.saturated as u8 as f64);
    debug_assert_eq!(k, CSV_COLUMNS);
    row
}

/// Writes one CSV row of the current loop state.
pub fn write_csv_row(w: &mut dyn Write, sim: &Sim, r: &Reference) -> std::io::Result<()> {
    write_row(w, &loop_row(sim, r))
}

/// Writes one CSV row.
pub fn write_row(w: &mut dyn Write, row: &Row) -> std::io::Result<()> {
    for (i, v) in row.iter().enumerate() {
        if i > 0 {
            w.write_all(b",")?;
        }
        write!(w, "{v}")?;
    }
    w.write_all(b"\n")
}

/// Flies `sc` headless. `csv` receives the time series when given. Returns
/// the report; a failed flight has `ok = false` with the reason and time.
pub fn fly(
    sc: &Scenario,
    opt: &FlyOptions,
    csv: Option<&mut dyn Write>,
) -> Result<FlightReport, FlyError> {
    fly_recorded(sc, opt, csv, None)
}

/// [`fly`], also keeping about 2,000 samples of the loop (at most 100 Hz) in `samples`, for plots.
pub fn fly_recorded(
    sc: &Scenario,
    opt: &FlyOptions,
    mut csv: Option<&mut dyn Write>,
    mut samples: Option<&mut Vec<Row>>,
) -> Result<FlightReport, FlyError> {
    let params = scenario_params(sc, opt).map_err(FlyError::Input)?;
    let mut sim = Sim::new(params, opt.controller, sc.initial.state()).map_err(FlyError::Setup)?;
    if let Some(w) = csv.as_deref_mut() {
        writeln!(w, "{CSV_HEADER}").map_err(|e| FlyError::Io(e.to_string()))?;
    }

    let steps = (sc.duration_s / sim.dt).round() as u64;
    let mut m = Metrics::for_scenario(sc, &sim);
    let wall = std::time::Instant::now();
    let mut failure = None;
    // About 2,000 samples per flight keep the SVG small and still show a
    // 10 ms shock response (which lasts about a second).
    let plot_every = (steps / 2000).max(((0.01 / sim.dt).round() as u64).max(1));
    let mut r = sc.reference.at(sim.time());
    for _ in 0..steps {
        let t = sim.time();
        let control_tick = sim.is_control_tick();
        if let Err(e) = sim.step(Some(&r)) {
            failure = Some((e.to_string(), sim.time()));
            break;
        }
        if !sim.out.rotor_cmd.iter().all(|w| w.is_finite()) {
            failure = Some(("controller output is not finite".to_string(), t));
            break;
        }
        if control_tick {
            m.control_tick(sim.out.saturated);
        }
        // Metrics compare the state after the step with the reference at
        // that time, which is also the next step's input.
        let r_after = sc.reference.at(sim.time());
        if let Err(reason) = m.sample(&sim, &r_after) {
            failure = Some((reason, sim.time()));
            break;
        }
        if let Some(v) = samples.as_deref_mut() {
            if sim.steps.is_multiple_of(plot_every) {
                v.push(loop_row(&sim, &r_after));
            }
        }
        if let Some(w) = csv.as_deref_mut() {
            if sim.steps.is_multiple_of(opt.csv_every.max(1)) {
                write_csv_row(w, &sim, &r_after).map_err(|e| FlyError::Io(e.to_string()))?;
            }
        }
        r = r_after;
    }
    let wall_s = wall.elapsed().as_secs_f64();
    Ok(m.report(&sc.name, &sim, wall_s, failure))
}

/// Default sim-time limit of a headless mission flight, s.
pub const MISSION_TIME_LIMIT_S: f64 = 900.0;

/// Builds the parameter set of a mission flight: defaults, then `--seed`
/// and `--param`.
pub fn mission_params(opt: &FlyOptions) -> Result<Params, String> {
    let mut p = Params::default();
    apply_options(&mut p, opt)?;
    Ok(p)
}

/// Called after every physics step of a mission flight with the loop, the
/// executor and the reference that was flown during the step.
pub type MissionObserver<'a> = &'a mut dyn FnMut(&Sim, &Executor, &Reference);

/// Flies a validated mission headless (`quadsitl fly FILE.plan`): armed at
/// t = 0 on the ground at home (the local origin), the executor stepped at
/// the physics rate on the *measured* state (what an autopilot sees), until
/// the mission is complete (and the vehicle disarmed if it landed) or
/// `time_limit_s` passes, which counts as a failure. Errors are measured
/// against the executor's reference on the true state after 10 s, with the
/// reference's altitude floored at the ground (a landing aims below it).
pub fn fly_mission(
    name: &str,
    mission: &Mission,
    opt: &FlyOptions,
    time_limit_s: f64,
    mut csv: Option<&mut dyn Write>,
    mut observer: Option<MissionObserver>,
) -> Result<FlightReport, FlyError> {
    let params = mission_params(opt).map_err(FlyError::Input)?;
    let mut ex = Executor::new(mission.clone(), &params);
    let mut sim =
        Sim::new(params, opt.controller, QuadState::default()).map_err(FlyError::Setup)?;
    if let Some(w) = csv.as_deref_mut() {
        writeln!(w, "{CSV_HEADER}").map_err(|e| FlyError::Io(e.to_string()))?;
    }
    let mut m = Metrics::new(MISSION_TRANSIENT_S, None, time_limit_s, &sim);
    let (mut c_sum2, mut c_n, mut c_max) = (0.0, 0u64, 0.0f64);
    let steps = (time_limit_s / sim.dt).round() as u64;
    let wall = std::time::Instant::now();
    let mut failure = None;
    let mut done = false;
    for _ in 0..steps {
        let t = sim.time();
        let out = ex.step(t, sim.dt, &sim.meas);
        let disarm = out.events.contains(&MissionEvent::DisarmRequested);
        // Complete: stop (disarmed if it landed, else where it holds). A
        // landing mid-mission re-arms at once for the next item, as a GCS
        // would.
        done = ex.is_complete();
        let r = out.reference;
        let control_tick = sim.is_control_tick();
        let armed = !(done && disarm);
        if let Err(e) = sim.step(armed.then_some(&r)) {
            failure = Some((e.to_string(), sim.time()));
            break;
        }
        if !sim.out.rotor_cmd.iter().all(|w| w.is_finite()) {
            failure = Some(("controller output is not finite".to_string(), t));
            break;
        }
        if control_tick {
            m.control_tick(sim.out.saturated);
        }
        let mut r_metric = r;
        r_metric.pos_enu.z = r_metric.pos_enu.z.max(0.0);
        if let Err(reason) = m.sample(&sim, &r_metric) {
            failure = Some((reason, sim.time()));
            break;
        }
        if let Some((_, c)) = ex.circle() {
            let p = sim.plant.state.pos_enu;
            let radial = (p.xy() - c.centre.xy()).norm() - c.radius;
            let e = (radial * radial + (p.z - c.centre.z).powi(2)).sqrt();
            c_sum2 += e * e;
            c_n += 1;
            c_max = c_max.max(e);
        }
        if let Some(obs) = observer.as_deref_mut() {
            obs(&sim, &ex, &r);
        }
        if let Some(w) = csv.as_deref_mut() {
            if sim.steps.is_multiple_of(opt.csv_every.max(1)) {
                write_csv_row(w, &sim, &r).map_err(|e| FlyError::Io(e.to_string()))?;
            }
        }
        if done {
            break;
        }
    }
    if failure.is_none() && !done {
        failure = Some((
            format!(
                "mission not complete after {time_limit_s} s (item {} of {})",
                ex.current_seq(),
                ex.total()
            ),
            sim.time(),
        ));
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let mut report = m.report(name, &sim, wall_s, failure);
    if c_n > 0 {
        report.circle_rms_m = Some((c_sum2 / c_n as f64).sqrt());
        report.circle_max_m = Some(c_max);
    }
    Ok(report)
}

/// Errors of a mission flight count after this time (the takeoff), s.
pub const MISSION_TRANSIENT_S: f64 = 10.0;

/// Why a flight could not even start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlyError {
    #[error("{0}")]
    Input(String),
    #[error("{0}")]
    Setup(SetupError),
    #[error("writing the time series: {0}")]
    Io(String),
}

/// The paper's figures from the samples of [`fly_recorded`] as one SVG.
pub fn plot_svg(title: &str, rows: &[Row]) -> String {
    use crate::plot::{render, Panel, Series};
    let col = |name: &str| {
        CSV_HEADER
            .split(',')
            .position(|c| c == name)
            .expect("column exists in CSV_HEADER")
    };
    let line = |name: &str, label: &str, color: &'static str, dashed: bool, scale: f64| {
        let (t, c) = (col("t"), col(name));
        Series {
            label: label.to_string(),
            color,
            dashed,
            points: rows.iter().map(|r| (r[t], r[c] * scale)).collect(),
        }
    };
    let deg = 180.0 / std::f64::consts::PI;
    let mut panels = Vec::new();
    for (axis, euler, eref) in [
        ("x", "roll", "att_ref_roll"),
        ("y", "pitch", "att_ref_pitch"),
        ("z", "yaw", "att_ref_yaw"),
    ] {
        panels.push(Panel {
            title: format!("position {axis} (ENU) vs reference"),
            ylabel: format!("{axis} (m)"),
            series: vec![
                line(axis, axis, "#1f77b4", false, 1.0),
                line(&format!("ref_{axis}"), "reference", "#d62728", true, 1.0),
            ],
        });
        panels.push(Panel {
            title: format!("{euler} vs reference"),
            ylabel: format!("{euler} (deg)"),
            series: vec![
                line(euler, euler, "#1f77b4", false, deg),
                line(eref, "reference", "#d62728", true, deg),
            ],
        });
    }
    panels.push(Panel {
        title: "rotor speeds".into(),
        ylabel: "rotor speed (rad/s)".into(),
        series: vec![
            line("w1", "rotor 1", "#1f77b4", false, 1.0),
            line("w2", "rotor 2", "#ff7f0e", false, 1.0),
            line("w3", "rotor 3", "#2ca02c", false, 1.0),
            line("w4", "rotor 4", "#9467bd", false, 1.0),
        ],
    });
    panels.push(Panel {
        title: "disturbance estimate (SMDO) vs injected".into(),
        ylabel: "acceleration (m/s²)".into(),
        series: vec![
            line("dist_x", "est x", "#1f77b4", false, 1.0),
            line("dist_y", "est y", "#ff7f0e", false, 1.0),
            line("dist_z", "est z", "#2ca02c", false, 1.0),
            line("inj_az", "injected z", "#d62728", true, 1.0),
        ],
    });
    render(title, &panels, 2)
}

/// Running metrics of a flight.
struct Metrics {
    transient: f64,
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
    ticks: u64,
    sat_ticks: u64,
}

impl Metrics {
    fn for_scenario(sc: &Scenario, sim: &Sim) -> Self {
        let p0 = sim.plant.state;
        let step = sc.is_step_scenario().then(|| {
            let r = sc.reference.at(0.0);
            (r.pos_enu - p0.pos_enu, wrap_pi(r.yaw - p0.euler.z))
        });
        Self::new(sc.transient_s, step, sc.duration_s, sim)
    }

    /// `step`: the set-point step (position, yaw) for settling metrics;
    /// `duration`: the flight length (a shock after it is not reported).
    fn new(transient: f64, step: Option<(Vector3<f64>, f64)>, duration: f64, sim: &Sim) -> Self {
        let d = &sim.plant.disturbance;
        let has_shock = d.shove_force.norm() > 0.0 || d.shove_torque.norm() > 0.0;
        Self {
            transient,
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
            ticks: 0,
            sat_ticks: 0,
        }
    }

    fn control_tick(&mut self, saturated: bool) {
        self.ticks += 1;
        self.sat_ticks += saturated as u64;
    }

    fn sample(&mut self, sim: &Sim, r: &Reference) -> Result<(), String> {
        let t = sim.time();
        let s = &sim.plant.state;
        let e = r.pos_enu - s.pos_enu;
        // Squared norms throughout: the square root is taken once, at the end.
        let en2 = e.norm_squared();
        if en2 > DIVERGED_M * DIVERGED_M {
            return Err(format!("diverged: position error {:.0} m", en2.sqrt()));
        }
        let eyaw = wrap_pi(r.yaw - s.euler.z);
        self.rotor_max = sim
            .out
            .rotor_cmd
            .iter()
            .fold(self.rotor_max, |a, b| a.max(*b));
        self.tilt_cos_min = self.tilt_cos_min.min(sim.plant.cos_tilt());
        if t >= self.transient - 1e-9 {
            self.sum_e2 += en2;
            self.sum_yaw2 += eyaw * eyaw;
            self.n += 1;
            self.e2_max = self.e2_max.max(en2);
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
        Ok(())
    }

    fn report(
        &self,
        name: &str,
        sim: &Sim,
        wall_s: f64,
        failure: Option<(String, f64)>,
    ) -> FlightReport {
        let sim_s = sim.time();
        let measured = self.n > 0;
        let settle = self.step.map(|(step, _)| {
            (0..3)
                .filter(|i| step[*i].abs() > 1e-9)
                .map(|i| self.last_out[i])
                .fold(0.0, f64::max)
        });
        let ok = failure.is_none();
        let shock_seen = self.shock_t.filter(|ts| sim_s > *ts);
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
            ok,
            failure_t: failure.as_ref().map(|f| f.1),
            failure: failure.map(|f| f.0),
            circle_rms_m: None,
            circle_max_m: None,
        }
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
            "  rotors: max {:.1} rad/s, saturated {:.2} % of ticks; max tilt {:.1} deg",
            self.rotor_max_rad_s,
            self.saturated_frac * 100.0,
            self.tilt_max_deg
        );
        s
    }
}
