//! Nonlinear H∞ attitude controller (paper §3.3–3.4; CONTROL.md §5.3).
//!
//! Input each tick (control rate, 1 kHz by default): the attitude command
//! (φ_c, θ_c, ψ_c) from the inversion, the measured Euler angles η and Euler
//! rates η̇ = W(η)⁻¹ω. Output: body torques (τ_φ, τ_θ, τ_ψ), FLU, N·m.
//!
//! 1. The commands pass through the second-order command filter (CONTROL.md
//!    §4; ω = `CTL_CF_W_RP` for roll/pitch, `CTL_CF_W_Y` for yaw, ζ = 1),
//!    giving η_f, η̇_f, η̈_f. The feed-forward uses η̈_f through a first-order
//!    low pass (`CTL_CF_FF_TAU`; 0 = unfiltered, the paper's): η̈_f =
//!    ω²(η_c − η_f) − 2ωη̇_f has the command itself in it with gain ω², so
//!    any ripple of η_c (observer chatter, noise) reached the torque with
//!    gain J ω² ≈ 3 N·m/rad undamped; through the low pass that path rolls
//!    off above 1/τ_ff instead of staying flat.
//! 2. The error state (9) x = [∫e_φ, e_φ, ė_φ, ∫e_θ, e_θ, ė_θ, ∫e_ψ, e_ψ, ė_ψ],
//!    e = η − η_f (e_ψ wrapped), ė = η̇ − η̇_f; the ∫e states realise the
//!    paper's dynamic weight z1 = (1/s)(k1 e + k2 ė) = k1∫e + k2 e.
//! 3. Design model (Bouabdallah's simplified model, Coriolis kept):
//!    ë_φ = a1 ė_θ ė_ψ + (u_φ + w_φ)/I_xx (and cyclically), a1 = (I_yy − I_zz)/I_xx,
//!    a2 = (I_zz − I_xx)/I_yy, a3 = (I_xx − I_yy)/I_zz; the disturbance enters
//!    like the control (g1 = g2), so γ must exceed W (γ* = W).
//! 4. τ = J(η̈_f − a·(η̇_f Coriolis products)) + u_H∞(x), with u_H∞ either the
//!    Taylor-series HJI law of [`taylor`] (`HINF_METHOD` = 0, `HINF_ORDER`
//!    2/3/4) or the closed-form Lagrangian law of [`raffo`] (`HINF_METHOD` = 1,
//!    which includes its own J η̈_f term).
//!
//! 5. Anti-windup (`HINF_AW`, not in the paper): [`HinfAttitude::anti_windup`]
//!    undoes an ∫e increment that winds further on an axis whose torque the
//!    allocator cut (the design assumes an unsaturated actuator).
//!
//! The design (Riccati, series, law) is computed at construction from the
//! nominal vehicle and the `HINF_*` parameters (≈ 12 ms for order 4); the
//! tick allocates nothing. Angles rad, rates rad/s, torques N·m.

pub mod raffo;
pub mod riccati;
pub mod taylor;

use nalgebra::{DMatrix, Vector3};

use crate::control::ControlError;
use crate::math::filters::{CommandFilter, LowPassLanes};
use crate::math::wrap_pi;
use crate::model::VehicleParams;
use crate::params::Params;

use raffo::RaffoAxis;
use riccati::AreSolution;
use taylor::{Poly, PolyLaw, TaylorSeries, NX};

/// The matrices of the rotational H∞ problem (CONTROL.md §5.1, §5.3).
#[derive(Debug, Clone)]
pub struct HinfProblem {
    /// Drift, linear part (three chains ∫e → e → ė).
    pub a: DMatrix<f64>,
    /// Control (and disturbance) input g1 = g2 (NX × 3), 1/(kg·m²).
    pub g2: DMatrix<f64>,
    /// Output map of z1 (3 × NX).
    pub c1: DMatrix<f64>,
    /// R = W².
    pub r: f64,
    pub gamma: f64,
    /// G0 = g1g1ᵀ/γ² − g2R⁻¹g2ᵀ.
    pub g0: DMatrix<f64>,
    /// The quadratic drift f⁽²⁾ (Coriolis products of the rate errors).
    pub f2: Vec<Poly>,
    /// (a1, a2, a3).
    pub coriolis: [f64; 3],
}

impl HinfProblem {
    pub fn new(p: &Params, v: &VehicleParams) -> Result<Self, ControlError> {
        let w = p.get("HINF_W");
        let gamma = p.get("HINF_GAMMA");
        if gamma <= w {
            return Err(ControlError::Design(format!(
                "H-infinity: no stabilising solution for HINF_GAMMA = {gamma} <= HINF_W = {w}: \
                 the disturbance enters like the control, so the attenuation bound is \
                 gamma* = W; choose HINF_GAMMA > {w}"
            )));
        }
        let i = v.inertia;
        let k1 = [p.get("HINF_K1_RP"), p.get("HINF_K1_RP"), p.get("HINF_K1_Y")];
        let k2 = [p.get("HINF_K2_RP"), p.get("HINF_K2_RP"), p.get("HINF_K2_Y")];
        if k1.contains(&0.0) {
            return Err(ControlError::Design(
                "H-infinity: HINF_K1_* must be non-zero, else (C1, A) is not detectable \
                 (the integral state is unobserved in z1)"
                    .into(),
            ));
        }
        let mut a = DMatrix::zeros(NX, NX);
        let mut g2 = DMatrix::zeros(NX, 3);
        let mut c1 = DMatrix::zeros(3, NX);
        for k in 0..3 {
            a[(3 * k, 3 * k + 1)] = 1.0;
            a[(3 * k + 1, 3 * k + 2)] = 1.0;
            g2[(3 * k + 2, k)] = 1.0 / i[k];
            c1[(k, 3 * k)] = k1[k];
            c1[(k, 3 * k + 1)] = k2[k];
        }
        let r = w * w;
        let g0 = &g2 * g2.transpose() * (1.0 / (gamma * gamma) - 1.0 / r);
        let coriolis = [(i.y - i.z) / i.x, (i.z - i.x) / i.y, (i.x - i.y) / i.z];
        // Rate-error indices 2, 5, 8.
        let mut f2 = vec![Poly::default(); NX];
        f2[2] = Poly::bilinear(coriolis[0], 5, 8);
        f2[5] = Poly::bilinear(coriolis[1], 2, 8);
        f2[8] = Poly::bilinear(coriolis[2], 2, 5);
        Ok(Self {
            a,
            g2,
            c1,
            r,
            gamma,
            g0,
            f2,
            coriolis,
        })
    }

    /// Q = C1ᵀC1.
    pub fn q(&self) -> DMatrix<f64> {
        self.c1.transpose() * &self.c1
    }

    /// The HJI left-hand side at x for the storage function `v` (zero for the
    /// exact solution; the Taylor truncation leaves a higher-degree remainder).
    pub fn hji(&self, v: &Poly, x: &[f64; NX]) -> f64 {
        let grad: Vec<f64> = v.grad().iter().map(|g| g.eval(x)).collect();
        let gv = nalgebra::DVector::from_column_slice(&grad);
        let xv = nalgebra::DVector::from_column_slice(x);
        let mut f = &self.a * &xv;
        for k in 0..NX {
            f[k] += self.f2[k].eval(x);
        }
        let h = &self.c1 * &xv;
        gv.dot(&f) + 0.5 * h.dot(&h) + 0.5 * gv.dot(&(&self.g0 * &gv))
    }
}

/// The Taylor-series design: Riccati solution, higher terms and the law.
#[derive(Debug, Clone)]
pub struct TaylorDesign {
    pub problem: HinfProblem,
    pub are: AreSolution,
    pub series: TaylorSeries,
    pub order: u8,
    pub law: PolyLaw,
}

impl TaylorDesign {
    pub fn new(p: &Params, v: &VehicleParams) -> Result<Self, ControlError> {
        let problem = HinfProblem::new(p, v)?;
        let are = riccati::solve_are(&problem.a, &problem.g0, &problem.q())
            .map_err(|e| ControlError::Design(format!("H-infinity: {e}")))?;
        let series = TaylorSeries::solve(&are.p, &are.a_cl, &problem.g0, &problem.f2)
            .map_err(|e| ControlError::Design(format!("H-infinity: {e}")))?;
        let order = p.get("HINF_ORDER") as u8;
        let law = PolyLaw::new(&series.value(order), &problem.g2, problem.r)
            .map_err(|e| ControlError::Design(format!("H-infinity: {e}")))?;
        Ok(Self {
            problem,
            are,
            series,
            order,
            law,
        })
    }

    /// Linear state-feedback gain of u (3 × NX): −R⁻¹g2ᵀP.
    pub fn linear_gain(&self) -> DMatrix<f64> {
        -(self.problem.g2.transpose() * &self.are.p) / self.problem.r
    }
}

#[derive(Debug, Clone)]
enum Law {
    Taylor(Box<PolyLaw>),
    ClosedForm([RaffoAxis; 3]),
}

/// wrap_pi for angles already within a few turns: two compares instead of
/// an fmod in the 1 kHz path.
#[inline]
fn wrap_near(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    // The usual case first, in one compare (±π take the tests below).
    if a.abs() < PI {
        return a;
    }
    if a > PI && a <= 3.0 * PI {
        a - TAU
    } else if a <= -PI && a > -3.0 * PI {
        a + TAU
    } else if a.abs() <= PI {
        a
    } else {
        wrap_pi(a)
    }
}

/// The attitude controller (state of one flight).
#[derive(Debug, Clone)]
pub struct HinfAttitude {
    law: Law,
    inertia: Vector3<f64>,
    coriolis: [f64; 3],
    /// Command filters of roll and pitch (one ω, side by side) and of yaw.
    cf_rp: CommandFilter<2>,
    cf_y: CommandFilter<1>,
    /// Low pass on η̈_f before the feed-forward (`CTL_CF_FF_TAU`), per axis.
    ff: LowPassLanes<3>,
    e_int: Vector3<f64>,
    /// ∫e before the last update (restored per axis by anti-windup).
    e_int_prev: Vector3<f64>,
    dt: f64,
}

impl HinfAttitude {
    pub fn new(p: &Params, v: &VehicleParams, dt: f64) -> Result<Self, ControlError> {
        let law = match p.get("HINF_METHOD") as i64 {
            0 => Law::Taylor(Box::new(TaylorDesign::new(p, v)?.law)),
            _ => {
                let axis = |s: &str| {
                    RaffoAxis::new(
                        p.get(&format!("HINF_CF_W1_{s}")),
                        p.get(&format!("HINF_CF_W2_{s}")),
                        p.get(&format!("HINF_CF_W3_{s}")),
                        p.get(&format!("HINF_CF_WU_{s}")),
                        p.get(&format!("HINF_CF_GAM_{s}")),
                    )
                    .map_err(ControlError::Design)
                };
                let rp = axis("RP")?;
                Law::ClosedForm([rp, rp, axis("Y")?])
            }
        };
        let w_rp = p.get("CTL_CF_W_RP");
        let w_y = p.get("CTL_CF_W_Y");
        let i = v.inertia;
        Ok(Self {
            law,
            inertia: i,
            coriolis: [(i.y - i.z) / i.x, (i.z - i.x) / i.y, (i.x - i.y) / i.z],
            cf_rp: CommandFilter::new(w_rp, dt),
            cf_y: CommandFilter::new(w_y, dt),
            ff: LowPassLanes::new(p.get("CTL_CF_FF_TAU"), dt),
            e_int: Vector3::zeros(),
            e_int_prev: Vector3::zeros(),
            dt,
        })
    }

    /// Starts at rest at the measured attitude.
    pub fn reset(&mut self, euler: &Vector3<f64>) {
        self.cf_rp.reset(0, euler.x);
        self.cf_rp.reset(1, euler.y);
        self.cf_y.reset(0, euler.z);
        self.ff.y = [0.0; 3];
        self.e_int = Vector3::zeros();
        self.e_int_prev = Vector3::zeros();
    }

    /// Filtered attitude reference η_f, rad.
    pub fn filtered(&self) -> Vector3<f64> {
        Vector3::new(self.cf_rp.x[0], self.cf_rp.x[1], wrap_pi(self.cf_y.x[0]))
    }

    /// One tick: command (φ_c, θ_c, ψ_c), measured η and η̇ → body torque, N·m.
    #[inline]
    pub fn update(
        &mut self,
        cmd: &Vector3<f64>,
        euler: &Vector3<f64>,
        euler_rate: &Vector3<f64>,
    ) -> Vector3<f64> {
        // Yaw: feed the filter the command unwrapped next to its own state,
        // so a step across ±π turns the short way; keep the state bounded.
        let yf = self.cf_y.x[0];
        if yf.abs() > std::f64::consts::PI {
            self.cf_y.x[0] = wrap_near(yf);
        }
        let yaw_in = self.cf_y.x[0] + wrap_near(cmd.z - self.cf_y.x[0]);
        self.cf_rp.update([cmd.x, cmd.y]);
        self.cf_y.update([yaw_in]);

        let (rp, y) = (&self.cf_rp, &self.cf_y);
        let e = Vector3::new(
            euler.x - rp.x[0],
            euler.y - rp.x[1],
            wrap_near(euler.z - y.x[0]),
        );
        let rd = Vector3::new(rp.xd[0], rp.xd[1], y.xd[0]);
        let ed = euler_rate - rd;
        let rdd = Vector3::from(self.ff.update([rp.xdd[0], rp.xdd[1], y.xdd[0]]));
        let e_int = self.e_int + e * self.dt;
        let x = [e_int.x, e.x, ed.x, e_int.y, e.y, ed.y, e_int.z, e.z, ed.z];
        let tau = match &self.law {
            Law::Taylor(law) => {
                let u = law.eval(&x);
                let c = &self.coriolis;
                let i = &self.inertia;
                Vector3::new(
                    i.x * (rdd.x - c[0] * rd.y * rd.z) + u[0],
                    i.y * (rdd.y - c[1] * rd.x * rd.z) + u[1],
                    i.z * (rdd.z - c[2] * rd.x * rd.y) + u[2],
                )
            }
            Law::ClosedForm(ax) => Vector3::new(
                ax[0].torque(self.inertia.x, e_int.x, e.x, ed.x, rdd.x),
                ax[1].torque(self.inertia.y, e_int.y, e.y, ed.y, rdd.y),
                ax[2].torque(self.inertia.z, e_int.z, e.z, ed.z, rdd.z),
            ),
        };
        if crate::math::all_finite([tau.x, tau.y, tau.z]) {
            self.e_int_prev = self.e_int;
            self.e_int = e_int;
            tau
        } else {
            // Never hand NaN to the mixer; hold the integrators.
            Vector3::zeros()
        }
    }
}

impl HinfAttitude {
    /// The dynamic state for the linearisation ([`crate::sim::analyze`]):
    /// per Euler axis (roll, pitch, yaw) the command filter's η_f and η̇_f,
    /// the feed-forward low pass and ∫e.
    pub fn push_state(&self, out: &mut Vec<f64>) {
        let (rp, y) = (&self.cf_rp, &self.cf_y);
        out.extend([rp.x[0], rp.xd[0], self.ff.y[0], self.e_int.x]);
        out.extend([rp.x[1], rp.xd[1], self.ff.y[1], self.e_int.y]);
        out.extend([y.x[0], y.xd[0], self.ff.y[2], self.e_int.z]);
    }

    /// Inverse of [`HinfAttitude::push_state`]; returns the values used.
    pub fn set_state(&mut self, x: &[f64]) -> usize {
        let axis = |k: usize| &x[4 * k..4 * k + 4];
        let (r, p, y) = (axis(0), axis(1), axis(2));
        self.cf_rp.x = [r[0], p[0]];
        self.cf_rp.xd = [r[1], p[1]];
        self.cf_y.x = [y[0]];
        self.cf_y.xd = [y[1]];
        self.ff.y = [r[2], p[2], y[2]];
        self.e_int = Vector3::new(r[3], p[3], y[3]);
        self.e_int_prev = self.e_int;
        12
    }

    /// Conditional integration (clamping anti-windup): on an axis whose
    /// torque the allocator could not deliver, this tick's ∫e increment is
    /// undone when it pushes the demand further beyond what was delivered
    /// (both laws have a negative gain on ∫e, so the increment e·dt moves
    /// the torque by −sign(e)); an increment that unwinds is kept. The design
    /// assumes an unsaturated actuator; without this, ∫e winds up during the
    /// shock's tumble (seconds at the 0.16 N·m yaw limit) and the wrapped
    /// yaw error then drives a sustained spin.
    pub fn anti_windup(&mut self, requested: &Vector3<f64>, delivered: &Vector3<f64>) {
        for k in 0..3 {
            let excess = requested[k] - delivered[k];
            let tol = 1e-9 * requested[k].abs().max(1e-3);
            let increment = self.e_int[k] - self.e_int_prev[k];
            if excess.abs() > tol && excess * increment < 0.0 {
                self.e_int[k] = self.e_int_prev[k];
            }
        }
    }
}

#[cfg(test)]
mod tests;
