//! The OS4 quadrotor plant: 6-DOF Newton–Euler rigid body, integrated with
//! fixed-step RK4 and zero-order-hold rotor speeds (default 1 kHz).
//!
//! Equations (CONTROL.md §2; paper eq. 1–5 with the full nonlinear terms):
//!
//! ```text
//! ṗ = v
//! m v̇ = R(η) e3 U1 − m g e3 − K_t (v − v_wind) + F_d
//! η̇ = W(η)⁻¹ ω
//! J ω̇ = −ω×Jω − J_r ω×(0,0,Ω_r) − K_r ω + τ + τ_d,   Ω_r = −Ω1+Ω2−Ω3+Ω4
//! [U1, τx, τy, τz] = M [Ω1² … Ω4²]  ("+" frame, rotor 1 at +x, rotor 2 at +y)
//! ```
//!
//! World ENU, body FLU, SI units. Ground contact at z = 0 keeps a vehicle
//! whose thrust does not lift it at rest (no falling through, no bounce).
//! The plant knows its *true* parameters (nominal scaled by the uncertainty
//! of `SIM_UNC_PCT`, [`true_params`]); controllers only get the nominal
//! model of [`crate::model`].

pub mod battery;
pub mod disturbance;
mod rk4;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};

use crate::math::trig::sin_cos;
use crate::model::{VehicleParams, G};
use crate::msg::QuadState;
use crate::params::Params;

pub use disturbance::Disturbance;

/// The plant's true parameters: mass, inertia, rotor inertia and the aero
/// (drag) coefficients scaled by `SIM_UNC_PCT` (mode 0: one factor; mode 1:
/// a seeded factor per parameter within ±|pct|). Thrust and drag-torque
/// factors stay nominal, so +30 % is a heavier vehicle on the same rotors
/// (CONTROL.md §3: −30 % mass gives a 0.43 g hover disturbance).
pub fn true_params(p: &Params) -> VehicleParams {
    let nominal = VehicleParams::nominal(p);
    let pct = p.get("SIM_UNC_PCT") / 100.0;
    if pct == 0.0 {
        return nominal;
    }
    let mode = p.get("SIM_UNC_MODE") as i64;
    let mut rng = rand::rngs::SmallRng::seed_from_u64(p.get("SIM_SEED") as u64 ^ 0x5eed_0c4a);
    let mut factor = || {
        if mode == 1 {
            1.0 + rng.random_range(-pct.abs()..=pct.abs())
        } else {
            1.0 + pct
        }
    };
    VehicleParams {
        mass: nominal.mass * factor(),
        inertia: Vector3::new(
            nominal.inertia.x * factor(),
            nominal.inertia.y * factor(),
            nominal.inertia.z * factor(),
        ),
        jr: nominal.jr * factor(),
        drag: nominal.drag * factor(),
        drag_rot: nominal.drag_rot * factor(),
        // Mode 2 also scales the rotor coefficients b and d.
        kt: if mode == 2 {
            nominal.kt * factor()
        } else {
            nominal.kt
        },
        kd: if mode == 2 {
            nominal.kd * factor()
        } else {
            nominal.kd
        },
        ..nominal
    }
}

/// √(efficiency) of each motor (`SIM_MOT_EFF1..4`).
fn mot_speed_scale(p: &Params) -> [f64; 4] {
    [
        "SIM_MOT_EFF1",
        "SIM_MOT_EFF2",
        "SIM_MOT_EFF3",
        "SIM_MOT_EFF4",
    ]
    .map(|n| p.get(n).sqrt())
}

/// Why the plant stopped being a flyable vehicle.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantFault {
    #[error("state is not finite (NaN/inf)")]
    NotFinite,
    #[error("diverged: {0}")]
    Diverged(&'static str),
    #[error("crashed into the ground at {speed:.1} m/s, tilt {tilt_deg:.0} deg")]
    Crashed { speed: f64, tilt_deg: f64 },
}

/// Inputs held constant over one step.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StepInput {
    u1: f64,
    tau: Vector3<f64>,
    omega_r: f64,
    force: Vector3<f64>,
    torque: Vector3<f64>,
    wind: Vector3<f64>,
}

/// Steps between direct evaluations of the plant's cached Euler (sin, cos).
const TRIG_ANCHOR: u32 = 64;

/// Touch-down faster than this (or tilted more than [`CRASH_TILT`]) is a crash.
pub const CRASH_SPEED: f64 = 3.0;
/// Tilt at ground contact that counts as a crash, rad (60°).
pub const CRASH_TILT: f64 = 1.047;

/// The simulated vehicle: true state, true parameters, disturbances.
#[derive(Debug, Clone)]
pub struct Plant {
    /// True parameters; change them through [`Plant::apply_params`], which keeps
    /// the derived 1/m, 1/I and inertia ratios in step.
    pub params: VehicleParams,
    pub state: QuadState,
    pub disturbance: Disturbance,
    /// Motor failure mask (bit i: rotor i+1 gives no thrust).
    pub motor_fail: u32,
    /// Motor efficiency per rotor (`SIM_MOT_EFF1..4`): a motor at efficiency
    /// e reaches √e of its commanded speed, so it gives e of the thrust and
    /// drag torque; 1 = healthy.
    mot_speed_scale: [f64; 4],
    /// Rotor speeds actually applied in the last step (after limits,
    /// failures and the motor lag), rad/s.
    pub rotor_applied: [f64; 4],
    /// Motor time constant `SIM_MOT_TAU`, s (0: rotors reach their command
    /// in one step, as in the paper).
    mot_tau: f64,
    /// Thrust, disturbance force and wind of the last step: what the
    /// accelerometer measures besides gravity.
    last_force: (f64, Vector3<f64>, Vector3<f64>),
    /// True while the ground holds the vehicle.
    pub on_ground: bool,
    /// Deceleration by the ground in the step that touched down, world
    /// ENU, m/s² (the accelerometer feels the impact; without it an
    /// estimator keeps the descent speed it had).
    impact_enu: Vector3<f64>,
    /// Body rate that levelled the vehicle in the step that touched down,
    /// FLU, rad/s (the gyro feels the skids' rotation; without it an
    /// estimator keeps the touchdown tilt and reads gravity as horizontal
    /// acceleration, then rejects GPS and drifts on the ground).
    level_rate_flu: Vector3<f64>,
    /// The flight battery, drained by the rotors.
    pub battery: battery::Battery,
    /// (sin, cos) of the current Euler angles, kept with the state so each
    /// step (and anyone reading the attitude) pays for the trigonometry once.
    trig: [(f64, f64); 3],
    /// Steps since `trig` was last evaluated directly rather than rotated
    /// forward ([`Plant::next_trig`]).
    trig_age: u32,
    /// 1/m, 1/I and the inertia ratios of `params` (a division per axis per
    /// RK4 stage costs more than the rest of the rotational dynamics).
    inertial: rk4::Inertial,
}

impl Plant {
    pub fn new(p: &Params, initial: QuadState) -> Self {
        let params = true_params(p);
        let mut plant = Self {
            inertial: rk4::Inertial::new(&params),
            params,
            state: initial,
            disturbance: Disturbance::new(p),
            motor_fail: p.get("SIM_MOT_FAIL") as u32,
            mot_speed_scale: mot_speed_scale(p),
            rotor_applied: [0.0; 4],
            mot_tau: p.get("SIM_MOT_TAU"),
            last_force: (0.0, Vector3::zeros(), Vector3::zeros()),
            on_ground: false,
            impact_enu: Vector3::zeros(),
            level_rate_flu: Vector3::zeros(),
            battery: battery::Battery::new(p),
            trig: euler_trig(&initial.euler),
            trig_age: 0,
        };
        plant.on_ground = plant.state.pos_enu.z <= 0.0;
        plant
    }

    /// Re-reads every `SIM_*` parameter that may change in flight.
    pub fn apply_params(&mut self, p: &Params) {
        self.params = true_params(p);
        self.inertial = rk4::Inertial::new(&self.params);
        self.disturbance.apply_params(p);
        self.motor_fail = p.get("SIM_MOT_FAIL") as u32;
        self.mot_tau = p.get("SIM_MOT_TAU");
        self.mot_speed_scale = mot_speed_scale(p);
        self.battery.apply_params(p);
    }

    /// Specific force (non-gravitational acceleration) of the current state,
    /// body FLU, m/s²: what a perfect accelerometer reads, (0, 0, +g) at rest
    /// on level ground.
    pub fn specific_force_flu(&self) -> Vector3<f64> {
        if self.on_ground {
            // The ground carries the weight of a level vehicle (and, in the
            // step of touchdown, stopped it).
            let (sy, cy) = self.trig[2];
            let a = self.impact_enu;
            let fwd = cy * a.x + sy * a.y;
            let left = -sy * a.x + cy * a.y;
            return Vector3::new(fwd, left, G + a.z);
        }
        let (u1, force, wind) = self.last_force;
        let vp = &self.params;
        let other = (force - vp.drag.component_mul(&(self.state.vel_enu - wind))) / vp.mass;
        // Rᵀ · other with R = rot_zyx(euler) built from the cached (sin, cos):
        // three libm sin_cos calls were most of this function's cost, and the
        // IMU truth is wanted every physics step.
        let [(sf, cf), (st, ct), (sp, cp)] = self.trig;
        let col0 = Vector3::new(cp * ct, sp * ct, -st);
        let col1 = Vector3::new(cp * st * sf - sp * cf, sp * st * sf + cp * cf, ct * sf);
        let col2 = Vector3::new(cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf);
        Vector3::new(
            col0.dot(&other),
            col1.dot(&other),
            u1 / vp.mass + col2.dot(&other),
        )
    }

    /// Body rate, FLU, rad/s: what a perfect gyro reads (in the step of
    /// touchdown, the rotation by which the ground levelled the vehicle).
    pub fn angular_rate_flu(&self) -> Vector3<f64> {
        self.state.omega_flu + self.level_rate_flu
    }

    /// Advances the plant by `dt` seconds from sim time `t` with rotor speed
    /// commands `rotor_cmd` (clipped to [0, Ω_max], failed rotors at 0).
    pub fn step(&mut self, t: f64, dt: f64, rotor_cmd: &[f64; 4]) -> Result<(), PlantFault> {
        self.impact_enu = Vector3::zeros();
        self.level_rate_flu = Vector3::zeros();
        let mut omega = [0.0; 4];
        for (k, w) in omega.iter_mut().enumerate() {
            let cmd = if rotor_cmd[k].is_finite() {
                rotor_cmd[k]
            } else {
                0.0
            };
            *w = if self.motor_fail & (1 << k) != 0 {
                0.0
            } else {
                cmd.clamp(0.0, self.params.rotor_max) * self.mot_speed_scale[k]
            };
        }
        // Tested once per step, not per rotor: the paper's motors have no lag.
        if self.mot_tau > 0.0 {
            // Exact discretisation of the first-order motor lag over one step.
            let a = 1.0 - (-dt / self.mot_tau).exp();
            for (w, prev) in omega.iter_mut().zip(self.rotor_applied) {
                *w = prev + (*w - prev) * a;
            }
        }
        self.rotor_applied = omega;
        // The infinite battery of the paper's scenarios costs nothing.
        if self.battery.finite() {
            let power = self.battery.power(self.params.kd, &omega);
            self.battery.step(power, dt);
        }
        let (u1, tau) = self.params.wrench(&omega);
        let (force, torque) = self.disturbance.at(t, dt);
        self.last_force = (u1, force, self.disturbance.wind);
        let input = StepInput {
            u1,
            tau,
            omega_r: -omega[0] + omega[1] - omega[2] + omega[3],
            force,
            torque,
            wind: self.disturbance.wind,
        };

        // Resting on the ground: stays there until thrust and disturbance lift it.
        if self.on_ground {
            let lift = u1 * self.cos_tilt() + force.z - self.params.mass * G;
            if lift <= 0.0 {
                self.rest_on_ground();
                return Ok(());
            }
        }
        self.on_ground = false;

        // Trigonometry dominates an RK4 stage: the stages rotate the cached
        // sin/cos of the step's Euler angles by their small increments.
        let rates = rk4::Rates::new(&self.params, &self.inertial, &input);
        let s0 = to_array(&self.state);
        let x = rk4::step(&rates, &s0, &self.trig, dt);
        let mut s = from_array(&x);
        // Yaw is an angle: keep it bounded so long flights do not lose precision.
        s.euler.z = crate::math::wrap_pi(s.euler.z);
        self.state = s;
        self.trig = self.next_trig(&s0, &x);
        self.check()?;

        if self.state.pos_enu.z < 0.0 {
            let speed = self.state.vel_enu.norm();
            let tilt = crate::math::tilt(&self.state.euler);
            if speed > CRASH_SPEED || tilt > CRASH_TILT {
                return Err(PlantFault::Crashed {
                    speed,
                    tilt_deg: tilt.to_degrees(),
                });
            }
            self.impact_enu = -self.state.vel_enu / dt;
            let before = crate::math::rot_zyx(&self.state.euler);
            self.rest_on_ground();
            let after = crate::math::rot_zyx(&self.state.euler);
            let turn = nalgebra::Rotation3::from_matrix(&(before.transpose() * after));
            self.level_rate_flu = turn.scaled_axis() / dt;
        }
        Ok(())
    }

    /// (sin, cos) of the new Euler angles `x[6..9]` after a step from `s0`:
    /// the old pairs rotated by the step's increments while these are small
    /// ([`crate::math::sin_cos_shifted_small`], exact to rounding), about 85
    /// instructions per step less than three direct evaluations. A direct
    /// evaluation every [`TRIG_ANCHOR`] steps (and after any larger step)
    /// keeps the rounding of successive rotations from accumulating: at most
    /// that many rotations, each within about an ulp, stand between the
    /// cache and the angles' own sin/cos.
    fn next_trig(&mut self, s0: &[f64; 12], x: &[f64; 12]) -> [(f64, f64); 3] {
        use crate::math::{sin_cos_shifted_small, SHIFT_SMALL};
        // x − s0 is the increment the step added (the yaw before wrapping).
        let d = [x[6] - s0[6], x[7] - s0[7], x[8] - s0[8]];
        if self.trig_age < TRIG_ANCHOR && d[0].abs() + d[1].abs() + d[2].abs() <= SHIFT_SMALL {
            self.trig_age += 1;
            let t = &self.trig;
            return [
                sin_cos_shifted_small(t[0], d[0]),
                sin_cos_shifted_small(t[1], d[1]),
                sin_cos_shifted_small(t[2], d[2]),
            ];
        }
        self.trig_age = 0;
        euler_trig(&self.state.euler)
    }

    fn rest_on_ground(&mut self) {
        // A level floor: the skids level the vehicle and friction stops it.
        let yaw = self.state.euler.z;
        self.state.pos_enu.z = 0.0;
        self.state.vel_enu = Vector3::zeros();
        self.state.euler = Vector3::new(0.0, 0.0, yaw);
        self.state.omega_flu = Vector3::zeros();
        self.on_ground = true;
        self.trig = euler_trig(&self.state.euler);
        self.trig_age = 0;
    }

    /// Replaces the state (teleport, tests); keeps the cached trigonometry true.
    pub fn set_state(&mut self, s: QuadState) {
        self.state = s;
        self.trig = euler_trig(&s.euler);
        self.trig_age = 0;
        self.on_ground = s.pos_enu.z <= 0.0;
    }

    /// cos(tilt) = cos φ cos θ of the current attitude (no trigonometry).
    pub fn cos_tilt(&self) -> f64 {
        self.trig[0].1 * self.trig[1].1
    }

    /// (sin, cos) of the current roll, pitch and yaw (cached, no trigonometry).
    pub fn euler_trig(&self) -> &[(f64, f64); 3] {
        &self.trig
    }

    fn check(&self) -> Result<(), PlantFault> {
        let s = &self.state;
        // The common case in one pass: a component within its bound is
        // finite (a NaN compares false), so only the Euler angles need the
        // finiteness test; any failure goes through the full check below,
        // which names the fault.
        let within = |v: &Vector3<f64>, lim: f64| {
            (v.x.abs() <= lim) & (v.y.abs() <= lim) & (v.z.abs() <= lim)
        };
        let e = &s.euler;
        if within(&s.pos_enu, 1e5)
            & within(&s.vel_enu, 500.0)
            & within(&s.omega_flu, 200.0)
            & crate::math::all_finite([e.x, e.y, e.z])
            & (self.trig[1].1.abs() >= 1e-3)
        {
            return Ok(());
        }
        self.full_check()
    }

    fn full_check(&self) -> Result<(), PlantFault> {
        let s = &self.state;
        // x·0 is 0 for every finite x and NaN for NaN and ±inf: one sum
        // instead of twelve tests and branches.
        let zero = s.pos_enu * 0.0 + s.vel_enu * 0.0 + s.euler * 0.0 + s.omega_flu * 0.0;
        if zero.sum() != 0.0 {
            return Err(PlantFault::NotFinite);
        }
        // `|` rather than `||`: six compares and one branch.
        let beyond =
            |v: &Vector3<f64>, lim: f64| (v.x.abs() > lim) | (v.y.abs() > lim) | (v.z.abs() > lim);
        if beyond(&s.pos_enu, 1e5) | beyond(&s.vel_enu, 500.0) {
            return Err(PlantFault::Diverged("position or velocity out of bounds"));
        }
        if beyond(&s.omega_flu, 200.0) {
            return Err(PlantFault::Diverged("body rate above 200 rad/s"));
        }
        // The Euler model is singular at θ = ±90° (CONTROL.md §9 risk 4).
        if self.trig[1].1.abs() < 1e-3 {
            return Err(PlantFault::Diverged(
                "tumbled through pitch ±90° (Euler singularity)",
            ));
        }
        Ok(())
    }
}

fn euler_trig(e: &Vector3<f64>) -> [(f64, f64); 3] {
    [sin_cos(e.x), sin_cos(e.y), sin_cos(e.z)]
}

fn to_array(s: &QuadState) -> [f64; 12] {
    let (p, v, e, w) = (s.pos_enu, s.vel_enu, s.euler, s.omega_flu);
    [p.x, p.y, p.z, v.x, v.y, v.z, e.x, e.y, e.z, w.x, w.y, w.z]
}

fn from_array(x: &[f64; 12]) -> QuadState {
    QuadState {
        pos_enu: Vector3::new(x[0], x[1], x[2]),
        vel_enu: Vector3::new(x[3], x[4], x[5]),
        euler: Vector3::new(x[6], x[7], x[8]),
        omega_flu: Vector3::new(x[9], x[10], x[11]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn airborne() -> QuadState {
        QuadState {
            pos_enu: Vector3::new(0.0, 0.0, 100.0),
            ..Default::default()
        }
    }

    #[test]
    fn uncertainty_scales_mass_not_rotors() {
        let mut p = Params::default();
        p.set("SIM_UNC_PCT", 30.0).unwrap();
        let vp = true_params(&p);
        assert!((vp.mass - 0.65 * 1.3).abs() < 1e-12);
        assert!((vp.inertia.z - 1.3e-2 * 1.3).abs() < 1e-12);
        assert_eq!(vp.kt, 3.13e-5);
        p.set("SIM_UNC_MODE", 1.0).unwrap();
        let r = true_params(&p);
        assert!(r.mass >= 0.65 * 0.7 && r.mass <= 0.65 * 1.3);
        assert_ne!(
            r.inertia.x, r.inertia.y,
            "independent factors per parameter"
        );
    }

    #[test]
    fn failed_motor_gives_no_thrust() {
        let mut p = Params::default();
        p.set("SIM_MOT_FAIL", 1.0).unwrap();
        let mut plant = Plant::new(&p, airborne());
        plant.step(0.0, 0.001, &[300.0; 4]).unwrap();
        assert_eq!(plant.rotor_applied, [0.0, 300.0, 300.0, 300.0]);
    }

    #[test]
    fn rotated_trigonometry_stays_that_of_the_angles() {
        // Given a plant turning slowly about all three axes (increments well
        // below a milliradian per step, so the cache is rotated, not
        // re-evaluated, between anchors).
        let p = Params::default();
        let s = QuadState {
            euler: Vector3::new(0.2, -0.1, 3.1),
            omega_flu: Vector3::new(0.3, -0.2, 0.4),
            ..airborne()
        };
        let mut plant = Plant::new(&p, s);
        let hover = plant.params.hover_rotor_speed();
        let mut worst: f64 = 0.0;
        for k in 0..2000 {
            plant.step(k as f64 * 0.001, 0.001, &[hover; 4]).unwrap();
            let direct = euler_trig(&plant.state.euler);
            for (a, b) in plant.trig.iter().zip(&direct) {
                worst = worst.max((a.0 - b.0).abs()).max((a.1 - b.1).abs());
            }
        }
        // Then the cache is the angles' sin/cos to rounding (yaw wrapped
        // through ±π on the way), whichever way it was last computed.
        assert!(plant.state.euler.z < 0.0, "yaw wrapped");
        assert!(worst < 2e-15, "worst {worst:e}");
    }

    #[test]
    fn specific_force_is_the_force_sum_in_the_body_frame() {
        // Given a tilted, yawed plant after one step with uneven rotors.
        let p = Params::default();
        let s = QuadState {
            euler: Vector3::new(0.3, -0.2, 2.5),
            vel_enu: Vector3::new(1.0, -2.0, 0.5),
            ..airborne()
        };
        let mut plant = Plant::new(&p, s);
        plant
            .step(0.0, 0.001, &[300.0, 320.0, 310.0, 290.0])
            .unwrap();
        // Then it is Rᵀ (thrust + other forces) / m with R from libm's trigonometry.
        let (u1, force, wind) = plant.last_force;
        let vp = &plant.params;
        let other = (force - vp.drag.component_mul(&(plant.state.vel_enu - wind))) / vp.mass;
        let r = crate::math::rot_zyx(&plant.state.euler);
        let want = Vector3::new(0.0, 0.0, u1 / vp.mass) + r.transpose() * other;
        assert!((plant.specific_force_flu() - want).amax() < 1e-12);
        assert!(want.z > 5.0);
    }
}
