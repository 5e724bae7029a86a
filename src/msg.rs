//! Messages passed between the stages of the loop.
//!
//! Frames: world ENU (x east, y north, z up), body FLU (x forward, y left,
//! z up), Euler angles ZYX (roll φ, pitch θ, yaw ψ) as in the paper. SI units,
//! radians. NED/FRD (MAVLink, mission items, wind parameters) exists only at the
//! edges, converted by [`crate::frames`].

use nalgebra::Vector3;

/// The 12-state rigid-body state of the paper (eq. 1–6): truth in the plant,
/// truth plus noise when it comes out of `sensors`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadState {
    /// Position, world ENU, m.
    pub pos_enu: Vector3<f64>,
    /// Velocity, world ENU, m/s.
    pub vel_enu: Vector3<f64>,
    /// Euler angles (φ, θ, ψ), ZYX, rad.
    pub euler: Vector3<f64>,
    /// Body angular rates (p, q, r), FLU, rad/s.
    pub omega_flu: Vector3<f64>,
}

impl Default for QuadState {
    fn default() -> Self {
        Self {
            pos_enu: Vector3::zeros(),
            vel_enu: Vector3::zeros(),
            euler: Vector3::zeros(),
            omega_flu: Vector3::zeros(),
        }
    }
}

/// What the controller is asked to track: a smooth reference with the
/// derivatives the SMDO needs (ẍ_c) and the yaw command with its rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// Position, world ENU, m.
    pub pos_enu: Vector3<f64>,
    /// Velocity, world ENU, m/s.
    pub vel_enu: Vector3<f64>,
    /// Acceleration, world ENU, m/s².
    pub acc_enu: Vector3<f64>,
    /// Yaw ψ_c (ENU: 0 = facing east, counter-clockwise positive), rad.
    pub yaw: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Attitude and thrust to fly instead of what the translational law
    /// would ask for (offboard SET_ATTITUDE_TARGET): the controller skips
    /// its position loop and hands these straight to its attitude law.
    /// `pos_enu`/`vel_enu` then carry the measured state (nothing to track).
    pub attitude: Option<AttitudeTarget>,
    /// Horizontal `pos_enu`/`vel_enu` carry the measured state, not a path
    /// (Altitude mode: the sticks fly `acc_enu` there, as PX4's ALTCTL flies
    /// a tilt). An observer-based law must not estimate a horizontal
    /// disturbance from them: with the reference snapped to the vehicle the
    /// estimate is unobservable and drifts.
    pub follow_xy: bool,
}

/// A direct attitude and thrust setpoint (SET_ATTITUDE_TARGET, ENU/FLU).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTarget {
    /// ZYX Euler angles (φ, θ, ψ) of body FLU in ENU, rad.
    pub euler: Vector3<f64>,
    /// Collective thrust as a share of the rotors' maximum, 0..1 (PX4's
    /// normalised thrust).
    pub thrust: f64,
}

impl Reference {
    /// Where the vehicle is, moving as it moves (measured position,
    /// velocity and heading; no acceleration): a source taking over starts
    /// from here.
    pub fn at_state(s: &QuadState) -> Self {
        Self {
            vel_enu: s.vel_enu,
            ..Self::hold(s.pos_enu, s.euler.z)
        }
    }

    /// Holding still at `pos` with heading `yaw`.
    pub fn hold(pos: Vector3<f64>, yaw: f64) -> Self {
        Self {
            pos_enu: pos,
            vel_enu: Vector3::zeros(),
            acc_enu: Vector3::zeros(),
            yaw,
            yaw_rate: 0.0,
            attitude: None,
            follow_xy: false,
        }
    }
}

/// Total thrust and body torques: the paper's U = (U1, U2, U3, U4).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wrench {
    /// Collective thrust U1 along body z, N.
    pub thrust: f64,
    /// Body torques (τ_φ, τ_θ, τ_ψ), FLU, N·m.
    pub torque_flu: Vector3<f64>,
}

/// What a controller produces each control tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Rotor speed commands Ω1..Ω4 after allocation and saturation, rad/s.
    pub rotor_cmd: [f64; 4],
    /// Wrench the controller asked for (before allocation).
    pub wrench_sp: Wrench,
    /// Attitude reference (φ_c, θ_c, ψ_c) from the inversion, rad.
    pub att_ref: Vector3<f64>,
    /// Disturbance estimate, world ENU, m/s² (SMDO's v̂_eq; zero for
    /// controllers without an observer).
    pub dist_est: Vector3<f64>,
    /// True when the allocator had to cut roll/pitch, yaw or collective.
    pub saturated: bool,
}

impl Default for ControlOutput {
    fn default() -> Self {
        Self {
            rotor_cmd: [0.0; 4],
            wrench_sp: Wrench::default(),
            att_ref: Vector3::zeros(),
            dist_est: Vector3::zeros(),
            saturated: false,
        }
    }
}
