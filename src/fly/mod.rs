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
//!   over the whole flight;
//! - control effort and `ok`: see [`report`].

pub mod plot;
pub mod report;
pub mod svg;

use std::io::Write;

pub use plot::plot_svg;
pub use report::{FlightReport, AIRBORNE_M, DEFAULT_MAX_ERROR_M, RECOVERY_BAND_M, SETTLE_FRAC};

use crate::control::ControllerKind;
use crate::flight::{Command, FlightMode, Vehicle};
use crate::mission::Mission;
use crate::msg::{QuadState, Reference};
use crate::params::Params;
use crate::scenario::Scenario;
use crate::sim::record::{write_row, Row, CSV_HEADER};
use crate::sim::SetupError;
use report::Metrics;

/// Options of one headless flight.
#[derive(Debug, Clone)]
pub struct FlyOptions {
    pub controller: ControllerKind,
    /// `NAME=VALUE` overrides applied after the scenario's own.
    pub overrides: Vec<(String, f64)>,
    pub seed: Option<u64>,
    /// Write every n-th physics step to the CSV (1 = every step).
    pub csv_every: u64,
    /// `--max-error`: a flight that ends farther than this from the
    /// reference is not `ok`, m.
    pub max_error_m: f64,
}

impl Default for FlyOptions {
    fn default() -> Self {
        Self {
            controller: ControllerKind::DEFAULT,
            overrides: Vec::new(),
            seed: None,
            csv_every: 10,
            max_error_m: DEFAULT_MAX_ERROR_M,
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

/// Flies `sc` headless. `csv` receives the time series when given. Returns
/// the report; a failed flight has `ok = false` with the reason and time.
pub fn fly(
    sc: &Scenario,
    opt: &FlyOptions,
    csv: Option<&mut dyn Write>,
) -> Result<FlightReport, FlyError> {
    fly_recorded(sc, opt, csv, None)
}

/// Arms `v` as a ground station would (mode first, then arm). A scenario
/// may start in the air or tilted, so its arming skips the pre-arm checks.
fn arm(v: &mut Vehicle, force: bool) -> Result<(), FlyError> {
    v.command(Command::Arm { force }, true)
        .map_err(|e| FlyError::Input(e.to_string()))
}

/// [`fly`], also keeping about 2,000 samples of the loop (at most 100 Hz) in
/// `samples`, for plots. The scenario's reference is the source of the
/// commander's Scenario mode: the vehicle is the daemon's, stepped in
/// lockstep.
pub fn fly_recorded(
    sc: &Scenario,
    opt: &FlyOptions,
    mut csv: Option<&mut dyn Write>,
    mut samples: Option<&mut Vec<Row>>,
) -> Result<FlightReport, FlyError> {
    let params = scenario_params(sc, opt).map_err(FlyError::Input)?;
    let mut v =
        Vehicle::with_state(params, opt.controller, sc.initial.state()).map_err(FlyError::Setup)?;
    v.load_scenario(sc.reference)
        .map_err(|e| FlyError::Input(e.to_string()))?;
    // With the estimator the vehicle waits on the ground until it has
    // converged, as a ground station waits for the pre-arm checks.
    let mut armed = false;
    if let Some(w) = csv.as_deref_mut() {
        writeln!(w, "{CSV_HEADER}").map_err(|e| FlyError::Io(e.to_string()))?;
    }

    let dt = v.sim().dt;
    let steps = (sc.duration_s / dt).round() as u64;
    let mut m = Metrics::for_scenario(sc, v.sim());
    let wall = std::time::Instant::now();
    let mut failure = None;
    // About 2,000 samples per flight keep the SVG small and still show a
    // 10 ms shock response (which lasts about a second).
    let plot_every = (steps / 2000).max(((0.01 / dt).round() as u64).max(1));
    for _ in 0..steps {
        if !armed && v.nav_ok() {
            arm(&mut v, true)?;
            armed = true;
        }
        let control_tick = v.sim().is_control_tick();
        if let Err(f) = v.advance(true) {
            failure = Some((f.reason, f.t));
            break;
        }
        if control_tick {
            m.control_tick(v.sim().out.saturated);
        }
        // Metrics compare the state after the step with the reference at
        // that time, which is also the next step's input. Through the
        // plugged-in source, lent in place: the next step flies this very
        // reference, and the source evaluates it once for both.
        let (sim, commander) = v.sim_and_commander();
        let t_after = sim.time();
        let fallback;
        let r_after = match commander.scenario_mut() {
            Some(s) => s.reference(t_after),
            None => {
                fallback = sc.reference.at(t_after);
                &fallback
            }
        };
        m.sample(sim, r_after);
        if samples.is_none() && csv.is_none() {
            continue;
        }
        // A row reads the whole vehicle: the reference is copied out first.
        let r_after = *r_after;
        if let Some(s) = samples.as_deref_mut() {
            if v.sim().steps.is_multiple_of(plot_every) {
                s.push(v.row_with(&r_after));
            }
        }
        if let Some(w) = csv.as_deref_mut() {
            if v.sim().steps.is_multiple_of(opt.csv_every.max(1)) {
                write_row(w, &v.row_with(&r_after)).map_err(|e| FlyError::Io(e.to_string()))?;
            }
        }
    }
    let wall_s = wall.elapsed().as_secs_f64();
    Ok(m.report(&sc.name, v.sim(), wall_s, failure, opt.max_error_m))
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

/// Called after every physics step of a mission flight with the vehicle
/// and the reference flown during the step (the last one while the motors
/// are off).
pub type MissionObserver<'a> = &'a mut dyn FnMut(&Vehicle, &Reference);

/// Flies a validated mission headless (`quadsitl fly FILE.plan`) exactly as
/// the daemon does: the mission is loaded as the daemon's mission server
/// loads an upload, Mission mode selected and the vehicle armed at t = 0 on
/// the ground at home (the local origin), then the vehicle is stepped until
/// the mission is complete (and the vehicle on the ground if it landed) or
/// `time_limit_s` passes, which counts as a failure. Errors are measured
/// against the flown reference on the true state after 10 s, with the
/// reference's altitude floored at the ground (a landing aims below it).
pub fn fly_mission(
    name: &str,
    mission: &Mission,
    opt: &FlyOptions,
    time_limit_s: f64,
    csv: Option<&mut dyn Write>,
    observer: Option<MissionObserver>,
) -> Result<FlightReport, FlyError> {
    let area = MissionArea::default();
    fly_mission_in(name, mission, &area, opt, time_limit_s, csv, observer)
}

/// The geofence zones and rally points a mission file carries (a `.plan`'s
/// `geoFence` and `rallyPoints`), local ENU around the mission's home, m.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MissionArea {
    pub zones: Vec<crate::mission::fence::Zone>,
    pub rally: Vec<nalgebra::Vector3<f64>>,
}

impl MissionArea {
    /// The fence and rally items of `file`, validated as an upload of them
    /// is; and `mission` checked against the fence as a mission upload is
    /// (refused naming the item whose path leaves the allowed area).
    pub fn of(
        file: &crate::mission::MissionFile,
        mission: &Mission,
        opt: &FlyOptions,
    ) -> Result<Self, String> {
        use crate::mission::fence;
        let zones =
            fence::parse_fence(&file.fence, file.home).map_err(|e| format!("fence: {e}"))?;
        let rally =
            fence::parse_rally(&file.rally, file.home).map_err(|e| format!("rally: {e}"))?;
        let p = mission_params(opt)?;
        let mut f = crate::flight::geofence::Geofence::new(&p);
        f.set_zones(zones.clone());
        let home = nalgebra::Vector3::zeros();
        let (takeoff, rtl) = (p.get("MIS_TAKEOFF_ALT"), p.get("RTL_RETURN_ALT"));
        if let Some((seq, why)) = fence::mission_violation(mission, &f.fence, home, takeoff, rtl) {
            return Err(format!("mission item {seq} leaves the geofence: {why}"));
        }
        Ok(Self { zones, rally })
    }
}

/// [`fly_mission`] inside `area`: its fence enforced (`GF_ACTION`) and its
/// rally points used by RTL, as the daemon does after the uploads.
pub fn fly_mission_in(
    name: &str,
    mission: &Mission,
    area: &MissionArea,
    opt: &FlyOptions,
    time_limit_s: f64,
    mut csv: Option<&mut dyn Write>,
    mut observer: Option<MissionObserver>,
) -> Result<FlightReport, FlyError> {
    let params = mission_params(opt).map_err(FlyError::Input)?;
    let mut v = Vehicle::with_state(params, opt.controller, QuadState::default())
        .map_err(FlyError::Setup)?;
    v.load_mission(mission.clone());
    v.set_fence(area.zones.clone());
    v.set_rally(area.rally.clone());
    v.command(Command::SetMode(FlightMode::Mission), true)
        .map_err(|e| FlyError::Input(e.to_string()))?;
    let mut armed = false;
    if let Some(w) = csv.as_deref_mut() {
        writeln!(w, "{CSV_HEADER}").map_err(|e| FlyError::Io(e.to_string()))?;
    }
    let mut m = Metrics::new(MISSION_TRANSIENT_S, None, time_limit_s, v.sim());
    let (mut c_sum2, mut c_n, mut c_max) = (0.0, 0u64, 0.0f64);
    let steps = (time_limit_s / v.sim().dt).round() as u64;
    let wall = std::time::Instant::now();
    let mut failure = None;
    let mut done = false;
    let mut r = Reference::hold(v.truth().pos_enu, v.truth().euler.z);
    for _ in 0..steps {
        if !armed && v.nav_ok() {
            arm(&mut v, false)?;
            armed = true;
        }
        let control_tick = v.sim().is_control_tick();
        match v.step(true) {
            Ok(flown) => r = flown.unwrap_or(r),
            Err(f) => {
                failure = Some((f.reason, f.t));
                break;
            }
        }
        let exec = v.commander.mission().map(|s| &s.exec);
        done = exec.is_none_or(|e| e.is_complete());
        if control_tick {
            m.control_tick(v.sim().out.saturated);
        }
        let mut r_metric = r;
        r_metric.pos_enu.z = r_metric.pos_enu.z.max(0.0);
        m.sample(v.sim(), &r_metric);
        if let Some((_, c)) = exec.and_then(|e| e.circle()) {
            let p = v.truth().pos_enu;
            let radial = (p.xy() - c.centre.xy()).norm() - c.radius;
            let e = (radial * radial + (p.z - c.centre.z).powi(2)).sqrt();
            c_sum2 += e * e;
            c_n += 1;
            c_max = c_max.max(e);
        }
        if let Some(obs) = observer.as_deref_mut() {
            obs(&v, &r);
        }
        if let Some(w) = csv.as_deref_mut() {
            if v.sim().steps.is_multiple_of(opt.csv_every.max(1)) {
                write_row(w, &v.row_with(&r)).map_err(|e| FlyError::Io(e.to_string()))?;
            }
        }
        if done {
            break;
        }
    }
    if failure.is_none() && !done {
        let (seq, total) = v
            .commander
            .mission()
            .map_or((0, 0), |s| (s.exec.current_seq(), s.exec.total()));
        failure = Some((
            format!("mission not complete after {time_limit_s} s (item {seq} of {total})"),
            v.sim().time(),
        ));
    }
    let wall_s = wall.elapsed().as_secs_f64();
    let mut report = m.report(name, v.sim(), wall_s, failure, opt.max_error_m);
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
