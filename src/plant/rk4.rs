//! One RK4 step of the rigid body (CONTROL.md §2, paper eq. 1–5) on a plain
//! `[f64; 12]` state (x y z, vx vy vz, φ θ ψ, p q r; ENU / FLU, SI units),
//! the rotor speeds held over the step (zero-order hold at the 1 kHz
//! physics rate).
//!
//! Why a separate, array-based form of [`super::Plant`]'s equations: the
//! whole step is one function with the four stages inlined, every term that
//! does not change within the step (thrust per mass, the external force,
//! gyroscopic and drag coefficients divided by the inertia) is computed once
//! in [`Rates::new`] instead of in each of the four stages, and the stages'
//! sin/cos come from rotating the step's cached (sin, cos) by the stage's
//! small angle increment. Same equations as before; the results differ from
//! the `Vector3` version only by rounding (tests/closed_loop_paper.rs golden
//! hover, 1e-4 m / rad tolerance).

use super::StepInput;
use crate::math::{sin_cos_shifted, sin_cos_shifted_small, SHIFT_SMALL};
use crate::model::{VehicleParams, G};

/// The terms of the state derivative that are constant over one step.
pub(super) struct Rates {
    /// Thrust per mass U1/m, m/s².
    thrust_acc: f64,
    /// (F_d + K_t v_wind)/m − g e3, world ENU, m/s².
    ext_acc: [f64; 3],
    /// K_t/m per world axis, 1/s.
    drag_acc: [f64; 3],
    /// (I_y − I_z)/I_x, (I_z − I_x)/I_y, (I_x − I_y)/I_z.
    euler_coupling: [f64; 3],
    /// J_r Ω_r / I_x and J_r Ω_r / I_y, 1/s.
    gyro: [f64; 2],
    /// K_r / I per axis, 1/s.
    drag_rot: [f64; 3],
    /// (τ + τ_d)/I per axis, rad/s².
    torque_acc: [f64; 3],
}

/// What the state derivative needs from the mass and inertia alone,
/// computed when the parameters change ([`super::Plant::apply_params`])
/// rather than every step: the division 1/m sat at the head of every
/// stage's dependency chain, and the inertia ratios are six more operations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Inertial {
    /// 1/m, 1/kg.
    inv_mass: f64,
    /// 1/I per axis, 1/(kg·m²).
    inv_inertia: [f64; 3],
    /// (I_y − I_z)/I_x, (I_z − I_x)/I_y, (I_x − I_y)/I_z.
    euler_coupling: [f64; 3],
}

impl Inertial {
    pub(super) fn new(vp: &VehicleParams) -> Self {
        let j = vp.inertia;
        let ji = j.map(|i| 1.0 / i);
        Self {
            inv_mass: 1.0 / vp.mass,
            inv_inertia: [ji.x, ji.y, ji.z],
            euler_coupling: [(j.y - j.z) * ji.x, (j.z - j.x) * ji.y, (j.x - j.y) * ji.z],
        }
    }
}

impl Rates {
    /// `vp`'s drag, rotor inertia and drag-torque coefficients are read
    /// here, each step (tests zero them on a live plant); mass and inertia
    /// come from `inert`.
    pub(super) fn new(vp: &VehicleParams, inert: &Inertial, u: &StepInput) -> Self {
        let inv_m = inert.inv_mass;
        let [jx, jy, jz] = inert.inv_inertia;
        let drag_acc = [vp.drag.x * inv_m, vp.drag.y * inv_m, vp.drag.z * inv_m];
        let jr_w = vp.jr * u.omega_r;
        Self {
            thrust_acc: u.u1 * inv_m,
            ext_acc: [
                u.force.x * inv_m + drag_acc[0] * u.wind.x,
                u.force.y * inv_m + drag_acc[1] * u.wind.y,
                u.force.z * inv_m + drag_acc[2] * u.wind.z - G,
            ],
            drag_acc,
            euler_coupling: inert.euler_coupling,
            gyro: [jr_w * jx, jr_w * jy],
            drag_rot: [vp.drag_rot * jx, vp.drag_rot * jy, vp.drag_rot * jz],
            torque_acc: [
                (u.tau.x + u.torque.x) * jx,
                (u.tau.y + u.torque.y) * jy,
                (u.tau.z + u.torque.z) * jz,
            ],
        }
    }

    /// dx/dt at `s`, whose Euler angles have the (sin, cos) `trig`.
    #[inline(always)]
    fn deriv(&self, s: &[f64; 12], trig: &[(f64, f64); 3]) -> [f64; 12] {
        let [(sf, cf), (st, ct), (sp, cp)] = *trig;
        // Third column of R(η): the thrust axis in the world.
        let ax = cf * st * cp + sf * sp;
        let ay = cf * st * sp - sf * cp;
        let az = cf * ct;
        let (wx, wy, wz) = (s[9], s[10], s[11]);
        // η̇ = W(η)⁻¹ ω with one reciprocal instead of two divisions.
        let inv_ct = 1.0 / ct;
        let q = sf * wy + cf * wz;
        let [a1, a2, a3] = self.euler_coupling;
        let [g1, g2] = self.gyro;
        let [k1, k2, k3] = self.drag_rot;
        let [t1, t2, t3] = self.torque_acc;
        // Rotors 1 and 3 spin about +z, 2 and 4 about −z, so the rotors carry
        // h_r = −J_r Ω_r e3 and d(Jω + h_r)/dt = τ − ω×(Jω + h_r) gives
        // +J_r ω×(0, 0, Ω_r) = J_r Ω_r (q, −p, 0) (tests/plant_invariants.rs).
        [
            s[3],
            s[4],
            s[5],
            ax * self.thrust_acc + self.ext_acc[0] - self.drag_acc[0] * s[3],
            ay * self.thrust_acc + self.ext_acc[1] - self.drag_acc[1] * s[4],
            az * self.thrust_acc + self.ext_acc[2] - self.drag_acc[2] * s[5],
            wx + q * (st * inv_ct),
            cf * wy - sf * wz,
            q * inv_ct,
            a1 * wy * wz + g1 * wy - k1 * wx + t1,
            a2 * wx * wz - g2 * wx - k2 * wy + t2,
            a3 * wx * wy - k3 * wz + t3,
        ]
    }
}

/// The state `s0 + h·k` and the (sin, cos) of its Euler angles.
#[inline(always)]
fn stage(
    s0: &[f64; 12],
    trig0: &[(f64, f64); 3],
    k: &[f64; 12],
    h: f64,
) -> ([f64; 12], [(f64, f64); 3]) {
    let mut s = *s0;
    for i in 0..12 {
        s[i] += h * k[i];
    }
    let d = [h * k[6], h * k[7], h * k[8]];
    // One test for the three angles: a stage's increments are nearly always
    // below a milliradian, where the short series is exact to rounding.
    let trig = if d[0].abs() + d[1].abs() + d[2].abs() <= SHIFT_SMALL {
        [
            sin_cos_shifted_small(trig0[0], d[0]),
            sin_cos_shifted_small(trig0[1], d[1]),
            sin_cos_shifted_small(trig0[2], d[2]),
        ]
    } else {
        [
            sin_cos_shifted(trig0[0], s0[6], d[0]),
            sin_cos_shifted(trig0[1], s0[7], d[1]),
            sin_cos_shifted(trig0[2], s0[8], d[2]),
        ]
    };
    (s, trig)
}

/// The classical RK4 step of length `dt` from `s0` (Euler angles with the
/// (sin, cos) `trig0`).
pub(super) fn step(r: &Rates, s0: &[f64; 12], trig0: &[(f64, f64); 3], dt: f64) -> [f64; 12] {
    let h = dt * 0.5;
    let k1 = r.deriv(s0, trig0);
    let (s, t) = stage(s0, trig0, &k1, h);
    let k2 = r.deriv(&s, &t);
    let (s, t) = stage(s0, trig0, &k2, h);
    let k3 = r.deriv(&s, &t);
    let (s, t) = stage(s0, trig0, &k3, dt);
    let k4 = r.deriv(&s, &t);
    let w = dt / 6.0;
    let mut out = *s0;
    for i in 0..12 {
        out[i] += (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) * w;
    }
    out
}
