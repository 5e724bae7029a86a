//! The paper's hierarchical controller (`--controller smdo-hinf`, the
//! default): SMDO translation control ([`super::smdo`]) → thrust/attitude
//! inversion ([`super::inversion`], measured ψ, tilt and thrust limits) →
//! command filter + nonlinear H∞ attitude control ([`super::hinf`]) →
//! shared PX4-style mixer ([`super::mixer`]); then the observer is fed the
//! acceleration the *allocated* thrust gives along the *measured* attitude
//! (CONTROL.md §3 rule 1), and the attitude integrators are clamped on the
//! axes whose torque was cut (`HINF_AW`). Two options keep the observer's
//! vertical equal to the command on average, which is what the law's steady
//! z error depends on (e_z = mean(u − u_applied)/(c K0); docs/results.md
//! issue 11 note B): `CTL_Z_CARRY` (default on) hands what the vertical
//! floor added to the next tick, `CTL_ANGLE_BOOST` (default on since it
//! won the measured 20-seed table; 0 is the paper's U1 = m‖a‖) sets U1
//! along the measured attitude ([`Inversion::boost`]). Everything runs at the control
//! rate (`CTL_RATE_HZ`, 1 kHz by default; the SMDO refuses fewer than five
//! ticks per `SMC_TAU`).
//!
//! Measurement conditioning (not in the paper; [`super::complementary`]):
//! the attitude law sees complementary-filtered Euler angles (measured
//! rates integrated, corrected by the measured angles at `HINF_MEAS_KC`) and
//! low-passed Euler rates (`HINF_MEAS_TAU`); the SMDO sees a
//! complementary-filtered position (velocity integrated, corrected at
//! `SMC_MEAS_KC`) and a low-passed vertical velocity (`SMC_VZ_TAU`, 5 ms:
//! the z loop has ζ ≈ 1 to spare; the horizontal velocity stays raw because
//! the x/y translation–attitude mode is the one near `analyze`'s bound).
//! The complementary filters add no lag for consistent signals, so the
//! cascade's damping is unchanged (slightly better, without the old angle
//! low pass); the observer's thrust axis and the inversion's ψ keep the raw
//! angles (filtering them measured no different).

use nalgebra::Vector3;

use super::complementary::Complementary;
use super::hinf::HinfAttitude;
use super::inversion::Inversion;
use super::mixer::Mixer;
use super::smdo::Smdo;
use super::{ControlError, ControlInput, Controller};
use crate::math::filters::LowPass1;
use crate::math::trig::{sin_cos, sin_cos2};
use crate::math::{euler_rates_from_trig, wrap_pi, EulerTrig};
use crate::model::{VehicleParams, G};
use crate::msg::{ControlOutput, QuadState, Reference, Wrench};
use crate::params::Params;

/// Bound on the vertical acceleration carried from one tick to the next
/// (`CTL_Z_CARRY`), m/s²: one g, so leaving a lasting floor costs at most
/// g·Δt (1 cm/s at 1 kHz) of vertical speed.
const Z_CARRY_MAX: f64 = G;

/// SMDO + nonlinear H∞.
#[derive(Debug, Clone)]
pub struct SmdoHinf {
    smdo: Smdo,
    att: HinfAttitude,
    inv: Inversion,
    mixer: Mixer,
    /// Nominal vehicle (mass; mixer matrix to see what torque was delivered).
    vp: VehicleParams,
    /// `HINF_AW`: clamp the attitude integrators under saturation.
    anti_windup: bool,
    /// Low pass on the measured angles and Euler rates the attitude law
    /// sees (`HINF_MEAS_TAU`; 0 = none).
    meas_lp: [LowPass1; 6],
    /// `CTL_ANGLE_BOOST`: collective along the measured attitude.
    angle_boost: bool,
    /// `CTL_Z_CARRY`: take what the vertical floor added this tick off the
    /// next tick's demand, bounded by `Z_CARRY_MAX`.
    z_carry: bool,
    /// The carried amount, m/s² (world z).
    carry_z: f64,
    /// Complementary attitude filter (`HINF_MEAS_KC` > 0), replacing the
    /// angle low pass: the attitude every part of this controller uses.
    att_est: Option<Complementary>,
    /// Tracking error the SMDO sees, filtered (`SMC_MEAS_KC`; the raw error when 0).
    pos_est: Complementary,
    /// Low pass on the vertical velocity the SMDO sees (`SMC_VZ_TAU`).
    vz_lp: LowPass1,
}

impl SmdoHinf {
    pub fn new(p: &Params, dt: f64) -> Result<Self, ControlError> {
        // CONTROL.md §3 rule 3: the equivalent-control filter needs Δt ≪ τ
        // (at Δt/τ = 1 the prototype lost the −30 % sinusoid); about 5 Δt
        // is the least that still works.
        let tau = p.get("SMC_TAU");
        if tau < 5.0 * dt - 1e-12 {
            return Err(ControlError::Design(format!(
                "SMDO: SMC_TAU = {tau} s is too short for the control period {dt} s \
                 (CTL_RATE_HZ = {:.0}); it needs SMC_TAU >= 5/CTL_RATE_HZ = {:.4} s, \
                 or CTL_RATE_HZ >= {:.0}",
                1.0 / dt,
                5.0 * dt,
                5.0 / tau
            )));
        }
        let v = VehicleParams::nominal(p);
        let mixer = Mixer::new(&v);
        Ok(Self {
            smdo: Smdo::new(p, &v, dt),
            att: HinfAttitude::new(p, &v, dt)?,
            inv: Inversion::new(p, v.mass, mixer.thrust_max()),
            mixer,
            vp: v,
            anti_windup: p.get("HINF_AW") != 0.0,
            meas_lp: [LowPass1::new(p.get("HINF_MEAS_TAU"), dt); 6],
            angle_boost: p.get("CTL_ANGLE_BOOST") != 0.0,
            z_carry: p.get("CTL_Z_CARRY") != 0.0,
            carry_z: 0.0,
            att_est: (p.get("HINF_MEAS_KC") > 0.0)
                .then(|| Complementary::new(p.get("HINF_MEAS_KC"), dt)),
            pos_est: Complementary::linear(
                match p.get("SMC_MEAS_KC") {
                    k if k > 0.0 => k,
                    _ => f64::INFINITY,
                },
                dt,
            ),
            vz_lp: LowPass1::new(p.get("SMC_VZ_TAU"), dt),
        })
    }
}

impl SmdoHinf {
    /// The whole dynamic state (SMDO, attitude law, measurement low pass)
    /// as one vector, for the numerical linearisation of the closed loop
    /// ([`crate::sim::analyze`]).
    pub fn state(&self) -> Vec<f64> {
        let mut x = Vec::with_capacity(Self::STATE_AXES.len());
        self.smdo.push_state(&mut x);
        self.att.push_state(&mut x);
        // The angle slots hold whichever angle filter is in use.
        for (k, f) in self.meas_lp.iter().enumerate() {
            x.push(match &self.att_est {
                Some(c) if k < 3 => c.eta[k],
                _ => f.y,
            });
        }
        x.extend(self.pos_est.eta.iter());
        x.push(self.vz_lp.y);
        x
    }

    /// Inverse of [`SmdoHinf::state`].
    pub fn set_state(&mut self, x: &[f64]) {
        let n = self.smdo.set_state(x);
        let m = self.att.set_state(&x[n..]);
        for (f, v) in self.meas_lp.iter_mut().zip(&x[n + m..]) {
            f.y = *v;
        }
        let k = n + m;
        if let Some(c) = &mut self.att_est {
            c.eta = Vector3::new(x[k], x[k + 1], x[k + 2]);
        }
        self.pos_est.eta = Vector3::new(x[k + 6], x[k + 7], x[k + 8]);
        self.vz_lp.y = x[k + 9];
    }

    /// The axis of each entry of [`SmdoHinf::state`] at hover with ψ = 0:
    /// 0 x (with pitch), 1 y (with roll), 2 z, 3 yaw.
    pub const STATE_AXES: [usize; 31] = [
        // SMDO: z, filters (world x, y, z).
        0, 1, 2, 0, 0, 1, 1, 2, 2,
        // Attitude law per Euler axis (roll → y, pitch → x, yaw), 4 each.
        1, 1, 1, 1, 0, 0, 0, 0, 3, 3, 3, 3,
        // Measurement filters: angles (low pass or complementary), then
        // the Euler rates' low pass.
        1, 0, 3, 1, 0, 3,
        // The SMDO's position filter (world x, y, z), its vertical velocity.
        0, 1, 2, 2,
    ];
}

impl Controller for SmdoHinf {
    fn name(&self) -> &'static str {
        "smdo-hinf"
    }

    fn reset(&mut self, meas: &QuadState, reference: &Reference) {
        self.pos_est.reset(&(meas.pos_enu - reference.pos_enu));
        self.vz_lp.y = meas.vel_enu.z;
        self.smdo.reset(meas, reference);
        self.att.reset(&meas.euler);
        self.carry_z = 0.0;
        for k in 0..3 {
            self.meas_lp[k].y = meas.euler[k];
            self.meas_lp[k + 3].y = 0.0;
        }
        if let Some(f) = &mut self.att_est {
            f.reset(&meas.euler);
        }
    }

    fn update(&mut self, input: &ControlInput) -> ControlOutput {
        let (m, r) = (input.meas, input.reference);
        // The Euler rates come from the complementary filter's previous
        // estimate (far less noisy than the raw angles) or the raw angles;
        // the raw angles' sin/cos also serve the inversion and the thrust
        // axis. Roll and pitch two at a time, kept in registers (each pair
        // read from adjacent fields, which is what lets them share
        // instructions).
        let (s, c) = sin_cos2([m.euler.x, m.euler.y]);
        let (sb, cb) = match &self.att_est {
            Some(f) => sin_cos2([f.eta.x, f.eta.y]),
            None => (s, c),
        };
        let trig = EulerTrig::from_sin_cos((s[0], c[0]), (s[1], c[1]), sin_cos(m.euler.z));
        let rates = euler_rates_from_trig((sb[0], cb[0]), (sb[1], cb[1]), &m.omega_flu);
        // The attitude this controller acts on: the complementary filter's
        // estimate, or the raw measurement.
        let att = match &mut self.att_est {
            Some(f) => f.update(&m.euler, &rates),
            None => m.euler,
        };
        // Filtered as the tracking error (its derivative the velocity
        // error): the same as filtering the position for a reference that is
        // a consistent position/velocity pair, and exact for one that follows
        // the measured state (Altitude mode's horizontal, a vehicle
        // re-targeted to where it is), which a filtered position would pull.
        let e = self
            .pos_est
            .update(&(m.pos_enu - r.pos_enu), &(m.vel_enu - r.vel_enu));
        let pos = r.pos_enu + e;
        let vel = Vector3::new(m.vel_enu.x, m.vel_enu.y, self.vz_lp.update(m.vel_enu.z));
        let mut u = self.smdo.control_pv(&pos, &vel, r);
        u.z += self.carry_z;
        let ta = match &r.attitude {
            // Offboard attitude: straight to the H∞ law (the SMDO still
            // runs, and observes what the allocated thrust gives).
            Some(a) => self.inv.from_attitude(a),
            None => {
                let mut ta = self.inv.invert_sc(&u, trig.sp, trig.cp);
                if self.angle_boost {
                    ta.thrust = self.inv.boost(&ta, trig.cf * trig.ct);
                }
                ta
            }
        };
        let cmd = Vector3::new(ta.roll, ta.pitch, r.yaw);
        let mut eta = att;
        let mut eta_d = rates;
        if self.att_est.is_none() {
            for k in 0..3 {
                // Yaw is filtered as the wrapped step from the filter's value.
                let prev = self.meas_lp[k].y;
                eta[k] = self.meas_lp[k].update(prev + wrap_pi(m.euler[k] - prev));
            }
        }
        for k in 0..3 {
            eta_d[k] = self.meas_lp[k + 3].update(rates[k]);
        }
        let torque = self.att.update(&cmd, &eta, &eta_d);
        let wrench = Wrench {
            thrust: ta.thrust,
            torque_flu: torque,
        };
        let alloc = self.mixer.allocate(&wrench);
        if alloc.saturated && self.anti_windup {
            let (_, delivered) = self.vp.wrench(&alloc.rotors);
            self.att.anti_windup(&torque, &delivered);
        }
        let u_applied =
            trig.thrust_axis() * (alloc.thrust / self.vp.mass) - Vector3::new(0.0, 0.0, G);
        // The SMDO settles where mean(u − u_applied) = K0 σ (a steady error
        // e_z = mean/(c K0)), so a limit that noise touches on one side only
        // biases z: the CTL_AZ_MIN floor, which the noisy u_z dips under at
        // −20 % mass (−17 mm at noise 0.01). What the floor added is taken
        // off the next tick's demand instead (error diffusion): each tick
        // stays within the limits, the mean equals the command, and a lasting
        // floor only holds the bounded carry. Only the floor: carrying the
        // thrust ceiling or the mixer's cut upwards would push the next
        // tick's a_z into the ceiling and starve the horizontal (it moved
        // the no-noise hover); their share is small (+3 mm at +20 %).
        self.carry_z = if self.z_carry && ta.limited && r.attitude.is_none() {
            (u.z + G - ta.acc.z).clamp(-Z_CARRY_MAX, 0.0)
        } else {
            0.0
        };
        self.smdo.observe(&u_applied);
        ControlOutput {
            rotor_cmd: alloc.rotors,
            wrench_sp: wrench,
            att_ref: cmd,
            dist_est: self.smdo.estimate(),
            saturated: alloc.saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slow_observer_sampling_is_refused() {
        // Given 100 Hz control with τ = 0.01 s (Δt/τ = 1, CONTROL.md §3 rule
        // 3), the design is refused with the fix in the message; τ = 0.05 s works.
        let mut p = Params::default();
        let e = SmdoHinf::new(&p, 0.01).unwrap_err().to_string();
        assert!(e.contains("SMC_TAU") && e.contains("CTL_RATE_HZ"), "{e}");
        p.set("SMC_TAU", 0.05).unwrap();
        assert!(SmdoHinf::new(&p, 0.01).is_ok());
    }

    #[test]
    fn output_is_finite_for_wild_measurements() {
        for method in [0.0, 1.0] {
            wild(method);
        }
    }

    fn wild(method: f64) {
        let mut p = Params::default();
        p.set("HINF_METHOD", method).unwrap();
        let mut c = SmdoHinf::new(&p, 0.001).unwrap();
        let r = Reference::hold(Vector3::new(0.0, 1.0, 2.0), 0.7);
        let mut m = QuadState::default();
        c.reset(&m, &r);
        for k in 0..2000 {
            let x = k as f64;
            m.pos_enu = Vector3::new(1e3 * x.sin(), -50.0, 1e4);
            m.vel_enu = Vector3::new(300.0, -1e3 * x.cos(), 80.0);
            m.euler = Vector3::new(3.0 * x.sin(), 1.55 * x.cos(), 10.0 * x);
            m.omega_flu = Vector3::new(150.0, -150.0, 90.0 * x.sin());
            let out = c.update(&ControlInput {
                t: x * 1e-3,
                dt: 1e-3,
                meas: &m,
                reference: &r,
            });
            assert!(out.rotor_cmd.iter().all(|w| w.is_finite() && *w >= 0.0));
            assert!(out.dist_est.iter().all(|d| d.is_finite()));
        }
    }
}
