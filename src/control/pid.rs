//! PX4-style cascaded PID baseline (CONTROL.md §7), the comparison for the
//! paper's controller. Structure after PX4's `mc_pos_control` and
//! `mc_att_control` (read, not copied):
//!
//! ```text
//! position P → velocity PID (→ acceleration, + ẍ_ref feed-forward)
//!   → thrust vector → [shared inversion] → attitude setpoint (φ_c, θ_c, ψ_ref)
//!   → quaternion attitude P → body-rate setpoint (+ yaw-rate feed-forward)
//!   → rate PID (normalised torque × OS4 torque authority) → [shared mixer]
//! ```
//!
//! Gains are the `MPC_*`/`MC_*` parameters: PX4's defaults, then tuned once
//! by the coordinate search of `sitl/tune_pid.py` (issue 11; training
//! flights disjoint from the evaluation seeds, chatter capped at 1.25× the
//! start): MPC_XY_P 0.95 → 1.425, MPC_XY_VEL_I_ACC 0.4 → 0.6,
//! MPC_XY_VEL_D_ACC 0.2 → 0.0889, MPC_Z_P 1 → 1.5, MPC_Z_VEL_P_ACC 4 →
//! 2.6667, MPC_Z_VEL_I_ACC 2 → 3, MC_ROLL_P = MC_PITCH_P 6.5 → 9.75. PX4's rate
//! loop outputs torque normalised to the airframe's authority, so it is
//! scaled by l·b·Ω_max² (roll/pitch) and 2·d·Ω_max² (yaw) of OS4. Both loops
//! run at the control rate (1 kHz default). Derivative terms act on filtered
//! measured derivatives (PX4's D-term low-pass), not on setpoint steps.

use nalgebra::{UnitQuaternion, Vector3};

use super::inversion::Inversion;
use super::mixer::Mixer;
use super::{ControlInput, Controller};
use crate::math::filters::LowPass1;
use crate::math::rotation::quat_zyx;
use crate::math::trig::sin_cos;
use crate::model::VehicleParams;
use crate::msg::{ControlOutput, QuadState, Reference, Wrench};
use crate::params::Params;

/// Velocity-derivative low pass (PX4 MPC_VELD_LP default 5 Hz), s.
const VEL_D_TAU: f64 = 1.0 / (2.0 * std::f64::consts::PI * 5.0);
/// Rate D-term low pass (PX4 MC_DTERM_CUTOFF 30 Hz), s.
const RATE_D_TAU: f64 = 1.0 / (2.0 * std::f64::consts::PI * 30.0);
/// Horizontal acceleration integrator limit, m/s² (bounds wind-up).
const VEL_INT_LIM: f64 = 5.0;

#[derive(Debug, Clone, Copy)]
struct Gains {
    pos_p: Vector3<f64>,
    vel_p: Vector3<f64>,
    vel_i: Vector3<f64>,
    vel_d: Vector3<f64>,
    att_p: Vector3<f64>,
    rate_p: Vector3<f64>,
    rate_i: Vector3<f64>,
    rate_d: Vector3<f64>,
    rate_int_lim: f64,
    rate_max: Vector3<f64>,
    vel_xy_max: f64,
    vel_up_max: f64,
    vel_dn_max: f64,
}

impl Gains {
    fn new(p: &Params) -> Self {
        let xy = |n: &str| p.get(n);
        Self {
            pos_p: Vector3::new(xy("MPC_XY_P"), xy("MPC_XY_P"), p.get("MPC_Z_P")),
            vel_p: Vector3::new(
                xy("MPC_XY_VEL_P_ACC"),
                xy("MPC_XY_VEL_P_ACC"),
                p.get("MPC_Z_VEL_P_ACC"),
            ),
            vel_i: Vector3::new(
                xy("MPC_XY_VEL_I_ACC"),
                xy("MPC_XY_VEL_I_ACC"),
                p.get("MPC_Z_VEL_I_ACC"),
            ),
            vel_d: Vector3::new(
                xy("MPC_XY_VEL_D_ACC"),
                xy("MPC_XY_VEL_D_ACC"),
                p.get("MPC_Z_VEL_D_ACC"),
            ),
            att_p: Vector3::new(p.get("MC_ROLL_P"), p.get("MC_PITCH_P"), p.get("MC_YAW_P")),
            rate_p: Vector3::new(
                p.get("MC_ROLLRATE_P"),
                p.get("MC_PITCHRATE_P"),
                p.get("MC_YAWRATE_P"),
            ),
            rate_i: Vector3::new(
                p.get("MC_ROLLRATE_I"),
                p.get("MC_PITCHRATE_I"),
                p.get("MC_YAWRATE_I"),
            ),
            rate_d: Vector3::new(p.get("MC_ROLLRATE_D"), p.get("MC_PITCHRATE_D"), 0.0),
            rate_int_lim: p.get("MC_RR_INT_LIM"),
            rate_max: Vector3::new(
                p.get("MC_ROLLRATE_MAX").to_radians(),
                p.get("MC_PITCHRATE_MAX").to_radians(),
                p.get("MC_YAWRATE_MAX").to_radians(),
            ),
            vel_xy_max: p.get("MPC_XY_VEL_MAX"),
            vel_up_max: p.get("MPC_Z_VEL_MAX_UP"),
            vel_dn_max: p.get("MPC_Z_VEL_MAX_DN"),
        }
    }
}

/// Attitude whose body z is along `acc` and whose ZYX yaw is `yaw` (PX4's
/// "body z to attitude"): the same rotation as Euler (φ_c, θ_c, ψ) from the
/// inversion, built from the vector directly so it costs no sin/cos beyond
/// the yaw's (sin ψ, cos ψ), which the inversion shares.
fn attitude_from_thrust_axis(acc: &Vector3<f64>, (sp, cp): (f64, f64)) -> UnitQuaternion<f64> {
    let z = acc.normalize();
    // Body x of a ZYX rotation is perpendicular to the yawed y axis (−sψ, cψ, 0).
    let x = Vector3::new(-sp, cp, 0.0).cross(&z).normalize();
    let y = z.cross(&x);
    let m = nalgebra::Matrix3::from_columns(&[x, y, z]);
    UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(m))
}

/// The cascaded PID controller.
#[derive(Debug, Clone)]
pub struct PidController {
    g: Gains,
    inv: Inversion,
    mixer: Mixer,
    /// Full-scale torque of the normalised rate-loop output, N·m.
    torque_scale: Vector3<f64>,
    vel_int: Vector3<f64>,
    vel_prev: Option<Vector3<f64>>,
    vel_dot: [LowPass1; 3],
    rate_int: Vector3<f64>,
    rate_prev: Option<Vector3<f64>>,
    rate_dot: [LowPass1; 3],
}

impl PidController {
    pub fn new(p: &Params, dt: f64) -> Self {
        let v = VehicleParams::nominal(p);
        let mixer = Mixer::new(&v);
        let w2 = v.rotor_max * v.rotor_max;
        Self {
            g: Gains::new(p),
            inv: Inversion::new(p, v.mass, mixer.thrust_max()),
            mixer,
            torque_scale: Vector3::new(v.arm * v.kt * w2, v.arm * v.kt * w2, 2.0 * v.kd * w2),
            vel_int: Vector3::zeros(),
            vel_prev: None,
            vel_dot: [LowPass1::new(VEL_D_TAU, dt); 3],
            rate_int: Vector3::zeros(),
            rate_prev: None,
            rate_dot: [LowPass1::new(RATE_D_TAU, dt); 3],
        }
    }
}

impl Controller for PidController {
    fn name(&self) -> &'static str {
        "pid"
    }

    fn reset(&mut self, _meas: &QuadState, _reference: &Reference) {
        self.vel_int = Vector3::zeros();
        self.vel_prev = None;
        self.rate_int = Vector3::zeros();
        self.rate_prev = None;
        for f in self.vel_dot.iter_mut().chain(self.rate_dot.iter_mut()) {
            f.y = 0.0;
        }
    }

    fn update(&mut self, input: &ControlInput) -> ControlOutput {
        let (m, r, dt) = (input.meas, input.reference, input.dt);
        let g = &self.g;

        // Position P with velocity feed-forward, limited like PX4.
        let mut vel_sp = g.pos_p.component_mul(&(r.pos_enu - m.pos_enu)) + r.vel_enu;
        crate::math::limit_xy(&mut vel_sp, g.vel_xy_max);
        vel_sp.z = vel_sp.z.clamp(-g.vel_dn_max, g.vel_up_max);

        // Velocity PID → acceleration, D on the filtered measured acceleration.
        let vel_err = vel_sp - m.vel_enu;
        let acc_meas = match self.vel_prev {
            Some(prev) => (m.vel_enu - prev) / dt,
            None => Vector3::zeros(),
        };
        self.vel_prev = Some(m.vel_enu);
        let mut acc_d = Vector3::zeros();
        for i in 0..3 {
            acc_d[i] = self.vel_dot[i].update(acc_meas[i]);
        }
        let acc_sp = g.vel_p.component_mul(&vel_err) + self.vel_int - g.vel_d.component_mul(&acc_d)
            + r.acc_enu;

        // The crate's sin/cos (and quaternion from them): libm's cost about
        // 100 instructions per call, five calls per tick.
        let yaw_sc = sin_cos(r.yaw);
        let ta = match &r.attitude {
            Some(a) => self.inv.from_attitude(a),
            None => self.inv.invert_sc(&acc_sp, yaw_sc.0, yaw_sc.1),
        };
        // Conditional integration (PX4's anti-windup): freeze while limited.
        if !ta.limited {
            self.vel_int += g.vel_i.component_mul(&vel_err) * dt;
            self.vel_int = self.vel_int.map(|x| x.clamp(-VEL_INT_LIM, VEL_INT_LIM));
        }

        // Quaternion attitude P (PX4 AttitudeControl, without yaw weighting).
        let q = quat_zyx(&m.euler);
        let q_sp = match &r.attitude {
            Some(a) => UnitQuaternion::from_euler_angles(a.euler.x, a.euler.y, a.euler.z),
            None => attitude_from_thrust_axis(&ta.acc, yaw_sc),
        };
        let qe = q.inverse() * q_sp;
        let sign = if qe.w >= 0.0 { 2.0 } else { -2.0 };
        let e = Vector3::new(qe.i, qe.j, qe.k) * sign;
        let yaw_ff = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, r.yaw_rate));
        let mut rate_sp = g.att_p.component_mul(&e) + yaw_ff;
        for i in 0..3 {
            rate_sp[i] = rate_sp[i].clamp(-g.rate_max[i], g.rate_max[i]);
        }

        // Rate PID → normalised torque → N·m.
        let w = m.omega_flu;
        let rate_err = rate_sp - w;
        let w_dot = match self.rate_prev {
            Some(prev) => (w - prev) / dt,
            None => Vector3::zeros(),
        };
        self.rate_prev = Some(w);
        let mut w_dot_f = Vector3::zeros();
        for i in 0..3 {
            w_dot_f[i] = self.rate_dot[i].update(w_dot[i]);
        }
        let torque_norm =
            g.rate_p.component_mul(&rate_err) + self.rate_int - g.rate_d.component_mul(&w_dot_f);
        let wrench = Wrench {
            thrust: ta.thrust,
            torque_flu: torque_norm.component_mul(&self.torque_scale),
        };
        let alloc = self.mixer.allocate(&wrench);
        if !alloc.saturated {
            self.rate_int += g.rate_i.component_mul(&rate_err) * dt;
            let lim = g.rate_int_lim;
            self.rate_int = self.rate_int.map(|x| x.clamp(-lim, lim));
        }

        ControlOutput {
            rotor_cmd: alloc.rotors,
            wrench_sp: wrench,
            att_ref: Vector3::new(ta.roll, ta.pitch, r.yaw),
            dist_est: Vector3::zeros(),
            saturated: alloc.saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::inversion::Inversion;

    #[test]
    fn thrust_axis_attitude_equals_the_euler_setpoint() {
        let p = Params::default();
        let inv = Inversion::new(&p, 0.65, 13.0);
        for (u, yaw) in [
            (Vector3::new(1.5, -2.0, 0.7), 0.3),
            (Vector3::new(-3.0, 1.0, -1.0), 2.9),
            (Vector3::new(0.0, 0.0, 0.0), -1.2),
        ] {
            let ta = inv.invert(&u, yaw);
            let a = attitude_from_thrust_axis(&ta.acc, yaw.sin_cos());
            let b = UnitQuaternion::from_euler_angles(ta.roll, ta.pitch, yaw);
            assert!(a.angle_to(&b) < 1e-9, "{u} {yaw}: {}", a.angle_to(&b));
        }
    }
}
