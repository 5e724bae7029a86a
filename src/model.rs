//! The nominal vehicle model the autopilot knows: [`VehicleParams`] built
//! from the `SIM_*` rows of the parameter table, and gravity [`G`].
//!
//! Controllers (and estimators) take their model from here, never from
//! [`crate::plant`]: an autopilot knows its model, not the simulator. The
//! plant starts from the same nominal values and applies the simulated
//! uncertainty (`SIM_UNC_*`, [`crate::plant::true_params`]) on top.
//!
//! SI units; rotor layout and mixer matrix M of CONTROL.md §2 (paper eq. 1–5).

use nalgebra::Vector3;

use crate::params::Params;

/// Gravity, m/s².
pub const G: f64 = 9.81;

/// Physical parameters of the vehicle (nominal: what controllers assume;
/// the plant holds its true ones in the same type).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleParams {
    /// Mass, kg.
    pub mass: f64,
    /// Arm length (centre to rotor axis), m.
    pub arm: f64,
    /// Principal inertia (I_xx, I_yy, I_zz), kg·m².
    pub inertia: Vector3<f64>,
    /// Rotor inertia J_r, kg·m².
    pub jr: f64,
    /// Thrust factor b, N·s².
    pub kt: f64,
    /// Drag-torque factor d, N·m·s².
    pub kd: f64,
    /// Rotor speed limit, rad/s.
    pub rotor_max: f64,
    /// Translational drag K_t (world axes), N·s/m.
    pub drag: Vector3<f64>,
    /// Rotational drag K_r, N·m·s/rad.
    pub drag_rot: f64,
}

impl VehicleParams {
    /// Nominal parameters from the `SIM_*` rows.
    pub fn nominal(p: &Params) -> Self {
        Self {
            mass: p.get("SIM_MASS"),
            arm: p.get("SIM_ARM_LEN"),
            inertia: Vector3::new(p.get("SIM_IXX"), p.get("SIM_IYY"), p.get("SIM_IZZ")),
            jr: p.get("SIM_JR"),
            kt: p.get("SIM_KT"),
            kd: p.get("SIM_KD"),
            rotor_max: p.get("SIM_ROTOR_MAX"),
            drag: Vector3::new(
                p.get("SIM_DRAG_X"),
                p.get("SIM_DRAG_Y"),
                p.get("SIM_DRAG_Z"),
            ),
            drag_rot: p.get("SIM_DRAG_ROT"),
        }
    }

    /// Rotor speed that hovers the vehicle, √(mg/4b), rad/s.
    pub fn hover_rotor_speed(&self) -> f64 {
        (self.mass * G / (4.0 * self.kt)).sqrt()
    }

    /// Collective thrust U1 and body torques from rotor speeds (the mixer
    /// matrix M of CONTROL.md §2).
    pub fn wrench(&self, omega: &[f64; 4]) -> (f64, Vector3<f64>) {
        let w2 = [
            omega[0] * omega[0],
            omega[1] * omega[1],
            omega[2] * omega[2],
            omega[3] * omega[3],
        ];
        let u1 = self.kt * (w2[0] + w2[1] + w2[2] + w2[3]);
        let lb = self.arm * self.kt;
        let tau = Vector3::new(
            lb * (w2[1] - w2[3]),
            lb * (w2[2] - w2[0]),
            self.kd * (-w2[0] + w2[1] - w2[2] + w2[3]),
        );
        (u1, tau)
    }
}
