//! Design-time check of the paper's cascade (issue 11): the whole closed
//! loop — SMDO, inversion, command filter, H∞ attitude law, measurement low
//! pass, mixer and the nominal RK4 plant — linearised numerically about
//! hover, per axis, before anything flies (`quadsitl analyze`, and
//! [`check`] from [`super::Sim::new`] and live parameter changes).
//!
//! Method: the loop is flown noise-free on the nominal plant (the design
//! model: `SIM_UNC_PCT` and every disturbance off) holding (0, 0, 2) m,
//! ψ = 0, for [`SETTLE_S`]; the state it settles in is the operating point.
//! The one-control-period map x⁺ = F(x) of the plant state (12) and the
//! controller state (27, [`SmdoHinf::state`]) is differentiated by central
//! differences, and the eigenvalues z of its Jacobian are the closed-loop
//! poles, reported as s = ln z / T (rad/s). At hover with ψ = 0 the loop
//! splits into four blocks — x with pitch, y with roll, z, yaw — whose
//! poles are listed per axis (the coupling left between the blocks is
//! reported; it is at the level of the differencing error).
//!
//! A design is refused when the loop is unstable (a pole with Re s ≥ 0) or
//! when a mode below [`SLOW_BAND_RAD_S`] — the band where the translational
//! and attitude loops must stay separated — is damped below [`ZETA_MIN`].
//! The uncertainty margin is the range of `SIM_UNC_PCT` (mass, inertia,
//! rotor inertia and drag scaled together, as the paper's tests) over which
//! the linearised loop stays stable, found by bisection.

use nalgebra::{Complex, DMatrix};

use crate::control::smdo_hinf::SmdoHinf;
use crate::control::{ControlInput, Controller};
use crate::msg::{QuadState, Reference};
use crate::params::Params;
use crate::plant::Plant;

/// Time the loop is flown to reach its operating point, s.
pub const SETTLE_S: f64 = 6.0;
/// Least damping ratio accepted for a mode below [`SLOW_BAND_RAD_S`].
/// Calibrated on the grid SMC_K0 ∈ {7.5, 15, 30} × CTL_CF_W_RP ∈ {10, 20,
/// 40} of issue 11 (docs/results.md): every design that flies hover and
/// circle-quiet within 2 mm has its least damped slow mode at ζ ≥ 0.14 (the
/// default: 0.142 at 15 rad/s, the translation/attitude interaction mode);
/// K0 = 15 with W_RP = 10 sits at ζ = 0.007 and flies 22–53 mm; K0 = 30 is
/// unstable for every W_RP. 0.1 refuses those and keeps the rest.
pub const ZETA_MIN: f64 = 0.1;
/// Modes slower than this (|s|, rad/s) must meet [`ZETA_MIN`]: they are the
/// translational loop and the attitude loop's slow part; faster modes (the
/// rate loop, filters) are only required to be stable.
pub const SLOW_BAND_RAD_S: f64 = 60.0;
/// Names of the four blocks.
pub const AXES: [&str; 4] = ["x (with pitch)", "y (with roll)", "z", "yaw"];
/// Plant state entries per block: position, velocity, Euler angles, rates.
const PLANT_AXES: [usize; 12] = [0, 1, 2, 0, 1, 2, 1, 0, 3, 1, 0, 3];
const HOVER: [f64; 3] = [0.0, 0.0, 2.0];

/// Poles and margins of one block.
#[derive(Debug, Clone)]
pub struct AxisPoles {
    pub name: &'static str,
    /// Continuous-equivalent poles s = ln z / T, rad/s, slowest first.
    pub poles: Vec<Complex<f64>>,
}

impl AxisPoles {
    /// The lightest damping ratio among the modes slower than
    /// [`SLOW_BAND_RAD_S`], with that mode.
    pub fn worst_slow(&self) -> Option<(f64, Complex<f64>)> {
        self.poles
            .iter()
            .filter(|s| s.norm() < SLOW_BAND_RAD_S && s.norm() > 1e-9)
            .map(|s| (damping(s), *s))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }
}

/// The result of the analysis.
#[derive(Debug, Clone)]
pub struct Analysis {
    pub axes: Vec<AxisPoles>,
    /// Largest |J_ij| between different blocks relative to max |J|.
    pub coupling: f64,
    /// Largest |z| of the whole loop (< 1: stable).
    pub spectral_radius: f64,
    /// Range of SIM_UNC_PCT (%) over which the loop stays stable, searched
    /// within the table's range ((0, 0) when not computed).
    pub unc_margin_pct: (f64, f64),
    /// Control period, s.
    pub period_s: f64,
}

/// ζ = −Re s / |s|.
pub fn damping(s: &Complex<f64>) -> f64 {
    -s.re / s.norm()
}

/// The parameters the design is judged on: the nominal plant, no noise,
/// no disturbance. The paper's sign() observer (`SMC_SW = 0`) has no
/// derivative at s = 0; it is judged by the boundary layer of width
/// `SMC_PHI` standing in for its equivalent control.
fn design_params(p: &Params) -> Params {
    let mut q = p.clone();
    for (n, v) in [
        ("SMC_SW", 1.0),
        ("SIM_UNC_PCT", 0.0),
        ("SIM_NOISE_VAR", 0.0),
        ("SIM_SHOVE_T", -1.0),
        ("SIM_WIND_N", 0.0),
        ("SIM_WIND_E", 0.0),
        ("SIM_WIND_D", 0.0),
        ("SIM_WIND_GUST", 0.0),
        ("SIM_MOT_FAIL", 0.0),
    ] {
        // Every name is a row with these values in range.
        let _ = q.set(n, v);
    }
    q
}

struct Loop {
    plant: Plant,
    ctrl: SmdoHinf,
    r: Reference,
    dt_ctl: f64,
    dt_sim: f64,
    div: u64,
}

fn pack(s: &QuadState, c: &SmdoHinf) -> Vec<f64> {
    let mut x = Vec::with_capacity(43);
    for v in [s.pos_enu, s.vel_enu, s.euler, s.omega_flu] {
        x.extend(v.iter());
    }
    x.extend(c.state());
    x
}

impl Loop {
    fn new(p: &Params) -> Result<Self, String> {
        let sim_hz = p.get("SIM_RATE_HZ");
        let ctl_hz = p.get("CTL_RATE_HZ");
        let dt_ctl = 1.0 / ctl_hz;
        let ctrl = SmdoHinf::new(p, dt_ctl).map_err(|e| e.to_string())?;
        let r = Reference::hold(nalgebra::Vector3::from(HOVER), 0.0);
        let s0 = QuadState {
            pos_enu: r.pos_enu,
            ..Default::default()
        };
        Ok(Self {
            plant: Plant::new(p, s0),
            ctrl,
            r,
            dt_ctl,
            dt_sim: 1.0 / sim_hz,
            div: (sim_hz / ctl_hz).round().max(1.0) as u64,
        })
    }

    /// One control period from the current state; false on a plant fault.
    fn tick(&mut self) -> bool {
        let meas = self.plant.state;
        let out = self.ctrl.update(&ControlInput {
            t: 0.0,
            dt: self.dt_ctl,
            meas: &meas,
            reference: &self.r,
        });
        (0..self.div).all(|_| self.plant.step(0.0, self.dt_sim, &out.rotor_cmd).is_ok())
    }

    /// Flies to the operating point; None if the loop does not get there.
    fn settle(&mut self) -> Option<Vec<f64>> {
        let s0 = self.plant.state;
        self.ctrl.reset(&s0, &self.r);
        for _ in 0..(SETTLE_S / self.dt_ctl).round() as u64 {
            if !self.tick() {
                return None;
            }
        }
        let e = (self.plant.state.pos_enu - self.r.pos_enu).norm();
        (e < 0.5).then(|| pack(&self.plant.state, &self.ctrl))
    }

    /// F(x) from the operating point's controller (for its non-state
    /// bookkeeping), with the state replaced by `x`.
    fn map(&self, x: &[f64]) -> Vec<f64> {
        let mut l = Loop {
            plant: self.plant.clone(),
            ctrl: self.ctrl.clone(),
            r: self.r,
            ..*self
        };
        let v = |k: usize| nalgebra::Vector3::new(x[k], x[k + 1], x[k + 2]);
        l.plant.set_state(QuadState {
            pos_enu: v(0),
            vel_enu: v(3),
            euler: v(6),
            omega_flu: v(9),
        });
        l.ctrl.set_state(&x[12..]);
        l.tick();
        pack(&l.plant.state, &l.ctrl)
    }

    fn jacobian(&self, x0: &[f64]) -> DMatrix<f64> {
        let n = x0.len();
        let mut j = DMatrix::zeros(n, n);
        for c in 0..n {
            let h = 1e-6 * x0[c].abs().max(1.0);
            let mut xp = x0.to_vec();
            let mut xm = x0.to_vec();
            xp[c] += h;
            xm[c] -= h;
            let (fp, fm) = (self.map(&xp), self.map(&xm));
            for r in 0..n {
                j[(r, c)] = (fp[r] - fm[r]) / (2.0 * h);
            }
        }
        j
    }
}

/// The block of each entry of the loop state.
fn state_axes() -> Vec<usize> {
    PLANT_AXES
        .iter()
        .chain(SmdoHinf::STATE_AXES.iter())
        .copied()
        .collect()
}

/// Jacobian of the loop about hover for the design parameters `p` (the
/// plant as `p` gives it), or why it has none.
fn linearise(p: &Params) -> Result<DMatrix<f64>, String> {
    let mut l = Loop::new(p)?;
    let x0 = l
        .settle()
        .ok_or_else(|| "the loop does not reach hover in the design model".to_string())?;
    Ok(l.jacobian(&x0))
}

/// Eigenvalues through a bounded Schur iteration (nalgebra's unbounded
/// one can spin forever on a defective matrix); an iteration that does not
/// converge counts as not stable.
fn eigenvalues(j: &DMatrix<f64>) -> Option<Vec<Complex<f64>>> {
    j.clone()
        .try_schur(1e-12, 20_000)
        .map(|s| s.complex_eigenvalues().iter().copied().collect())
}

fn radius(j: &DMatrix<f64>) -> f64 {
    eigenvalues(j).map_or(f64::INFINITY, |e| {
        e.iter().map(|z| z.norm()).fold(0.0, f64::max)
    })
}

fn stable_at(p: &Params, pct: f64) -> bool {
    let mut q = p.clone();
    q.set("SIM_UNC_PCT", pct).is_ok() && linearise(&q).is_ok_and(|j| radius(&j) < 1.0)
}

/// Bisection for the edge of stability between `inside` (stable) and
/// `outside`; `outside` itself when it is still stable.
fn edge(p: &Params, inside: f64, outside: f64) -> f64 {
    if stable_at(p, outside) {
        return outside;
    }
    let (mut a, mut b) = (inside, outside);
    for _ in 0..10 {
        let m = 0.5 * (a + b);
        if stable_at(p, m) {
            a = m;
        } else {
            b = m;
        }
    }
    a
}

/// Linearises the cascade about hover and computes its poles per axis and,
/// with `margin`, its uncertainty margin (about twenty more
/// linearisations). `Err` when the loop cannot even reach hover.
pub fn analyze(p: &Params, margin: bool) -> Result<Analysis, String> {
    let q = design_params(p);
    let j = linearise(&q)?;
    let t = 1.0 / q.get("CTL_RATE_HZ");
    let axes = state_axes();
    let jmax = j.amax().max(1e-12);
    let mut coupling = 0.0f64;
    for r in 0..j.nrows() {
        for c in 0..j.ncols() {
            if axes[r] != axes[c] {
                coupling = coupling.max(j[(r, c)].abs() / jmax);
            }
        }
    }
    let blocks = (0..4)
        .map(|a| {
            let idx: Vec<usize> = (0..axes.len()).filter(|i| axes[*i] == a).collect();
            let sub = DMatrix::from_fn(idx.len(), idx.len(), |r, c| j[(idx[r], idx[c])]);
            let mut poles: Vec<Complex<f64>> = eigenvalues(&sub)
                .unwrap_or_default()
                .iter()
                .map(|z| {
                    // z = 0 (a pure delay state) maps to −∞; keep it finite.
                    let z = if z.norm() < 1e-12 {
                        Complex::new(1e-12, 0.0)
                    } else {
                        *z
                    };
                    z.ln() / t
                })
                .collect();
            poles.sort_by(|a, b| a.norm().total_cmp(&b.norm()));
            AxisPoles {
                name: AXES[a],
                poles,
            }
        })
        .collect();
    let spectral_radius = radius(&j);
    let unc_margin_pct = if margin && spectral_radius < 1.0 {
        (edge(&q, 0.0, -60.0), edge(&q, 0.0, 100.0))
    } else {
        (0.0, 0.0)
    };
    Ok(Analysis {
        axes: blocks,
        coupling,
        spectral_radius,
        unc_margin_pct,
        period_s: t,
    })
}

/// Parameters whose change moves the cascade's poles, named in a refusal.
pub const GAIN_PARAMS: &[&str] = &[
    "SMC_K0",
    "SMC_C",
    "SMC_TAU",
    "SMC_PHI",
    "CTL_CF_W_RP",
    "CTL_CF_W_Y",
    "CTL_CF_FF_TAU",
    "HINF_MEAS_TAU",
    "HINF_MEAS_KC",
    "SMC_MEAS_KC",
    "SMC_VZ_TAU",
];

impl Analysis {
    /// Why this design must not fly, or None.
    pub fn refusal(&self, p: &Params) -> Option<String> {
        let named = GAIN_PARAMS
            .iter()
            .map(|n| format!("{n} = {}", p.get(n)))
            .collect::<Vec<_>>()
            .join(", ");
        if self.spectral_radius >= 1.0 {
            let worst = self
                .axes
                .iter()
                .flat_map(|a| a.poles.iter().map(move |s| (a.name, *s)))
                .max_by(|a, b| a.1.re.total_cmp(&b.1.re));
            let (axis, s) = worst.unwrap_or(("?", Complex::new(0.0, 0.0)));
            return Some(format!(
                "the closed loop linearised about hover is unstable (axis {axis}: pole {:.2}{:+.2}i rad/s) with {named}",
                s.re, s.im
            ));
        }
        for a in &self.axes {
            if let Some((z, s)) = a.worst_slow() {
                if z < ZETA_MIN {
                    return Some(format!(
                        "the closed loop linearised about hover has a mode on axis {} at {:.1} rad/s damped {z:.2} < {ZETA_MIN} (the loops are not separated) with {named}",
                        a.name,
                        s.norm()
                    ));
                }
            }
        }
        None
    }

    /// The terminal report of `quadsitl analyze`.
    pub fn summary(&self) -> String {
        let mut s = format!(
            "closed loop about hover (nominal plant, T = {} s): spectral radius {:.6} ({}), block coupling {:.1e}\n",
            self.period_s,
            self.spectral_radius,
            if self.spectral_radius < 1.0 { "stable" } else { "UNSTABLE" },
            self.coupling
        );
        for a in &self.axes {
            s += &format!("  axis {}:\n", a.name);
            for p in &a.poles {
                s += &format!(
                    "    s = {:>10.3} {:+10.3}i rad/s   |s| {:>9.3}   zeta {:>6.3}\n",
                    p.re,
                    p.im,
                    p.norm(),
                    damping(p)
                );
            }
            if let Some((z, p)) = a.worst_slow() {
                s += &format!(
                    "    least damped below {SLOW_BAND_RAD_S} rad/s: zeta {z:.3} at {:.2} rad/s (bound {ZETA_MIN})\n",
                    p.norm()
                );
            }
        }
        s += &format!(
            "  uncertainty margin (SIM_UNC_PCT, stable linearised loop): {:+.1} % .. {:+.1} %",
            self.unc_margin_pct.0, self.unc_margin_pct.1
        );
        s
    }
}

/// The start-up check: Ok for a design that may fly, Err with the reason.
pub fn check(p: &Params) -> Result<(), String> {
    let a = analyze(p, false)?;
    match a.refusal(p) {
        Some(why) => Err(why),
        None => Ok(()),
    }
}
