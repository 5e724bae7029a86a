//! The single declaration of every parameter.
//!
//! One row per parameter: MAVLink name (≤ 16 characters), type, default, range,
//! unit, description, group and what a live change reaches ([`Apply`]). The
//! same table serves the MAVLink parameter protocol, `--param`, `--params FILE`,
//! `quadsitl params`, validation, the live dispatch of `Sim::set_param` and
//! `Vehicle::set_param`, and the README's parameter section (a test keeps
//! README's copy fresh).
//!
//! Rows are append-only in spirit: the MAVLink `param_index` of a parameter is
//! its position in this table, so a parameter is retired by leaving a comment,
//! never by re-using its place for something else.

/// MAVLink parameter type of a row (what PARAM_VALUE carries, bytewise).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamType {
    /// IEEE-754 single precision (`MAV_PARAM_TYPE_REAL32`).
    Float,
    /// Signed 32-bit integer (`MAV_PARAM_TYPE_INT32`).
    Int,
}

/// What a live change of a parameter (PARAM_SET while the daemon runs)
/// reaches. At start-up every part is built from the whole table, so this
/// only matters for changes while running. Each row names who reads the
/// parameter (checked against the code that reads it when the row is written).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Apply {
    /// The plant: disturbances, uncertainty factors, motor faults.
    Plant,
    /// The sensor model.
    Sensors,
    /// Plant and sensors (the seed of their random streams).
    World,
    /// The plant and the controller's nominal model, so the controller is
    /// redesigned (and the change refused if the design fails).
    Airframe,
    /// The controller, redesigned (the change refused if the design fails).
    Controller,
    /// The flight stack: commander, setpoint generator, mission executor.
    FlightStack,
    /// The flight stack and the controller (the PID baseline's velocity
    /// limits are the trajectory limits too).
    FlightStackAndController,
    /// The daemon's link supervision, which reads the value at every loop.
    Link,
    /// Kept and reported; read once at start-up, so a change takes effect at
    /// the next start (as PX4's reboot-required parameters).
    NextStart,
    /// Kept and reported for ground stations; nothing in quadsitl reads it.
    Reported,
    /// Refused while running: the loop rates fix the step and its divider.
    StartUp,
}

impl Apply {
    /// The plant re-reads its parameters.
    pub const fn plant(self) -> bool {
        matches!(self, Apply::Plant | Apply::World | Apply::Airframe)
    }

    /// The sensor model re-reads its parameters.
    pub const fn sensors(self) -> bool {
        matches!(self, Apply::Sensors | Apply::World)
    }

    /// The controller is rebuilt from the parameters.
    pub const fn controller(self) -> bool {
        matches!(
            self,
            Apply::Airframe | Apply::Controller | Apply::FlightStackAndController
        )
    }

    /// The commander re-reads its parameters.
    pub const fn flight_stack(self) -> bool {
        matches!(self, Apply::FlightStack | Apply::FlightStackAndController)
    }

    /// The README's and `quadsitl params`' short name.
    pub const fn as_str(self) -> &'static str {
        match self {
            Apply::Plant => "plant",
            Apply::Sensors => "sensors",
            Apply::World => "plant, sensors",
            Apply::Airframe => "plant, controller",
            Apply::Controller => "controller",
            Apply::FlightStack => "flight stack",
            Apply::FlightStackAndController => "flight stack, controller",
            Apply::Link => "link",
            Apply::NextStart => "next start",
            Apply::Reported => "reported only",
            Apply::StartUp => "start-up only",
        }
    }
}

/// One parameter's declaration.
#[derive(Debug, Clone, Copy)]
pub struct ParamDef {
    /// MAVLink name, at most 16 characters, uppercase, group prefix first.
    pub name: &'static str,
    pub kind: ParamType,
    pub default: f64,
    pub min: f64,
    pub max: f64,
    /// SI unit or `""` for dimensionless values.
    pub unit: &'static str,
    /// One line of documentation.
    pub desc: &'static str,
    /// Group prefix, e.g. `SIM`.
    pub group: &'static str,
    /// What a live change reaches.
    pub apply: Apply,
}

// One argument per column, so that every row states all of them.
#[allow(clippy::too_many_arguments)]
const fn f(
    name: &'static str,
    default: f64,
    min: f64,
    max: f64,
    unit: &'static str,
    group: &'static str,
    apply: Apply,
    desc: &'static str,
) -> ParamDef {
    ParamDef {
        name,
        kind: ParamType::Float,
        default,
        min,
        max,
        unit,
        desc,
        group,
        apply,
    }
}

// One argument per column, so that every row states all of them.
#[allow(clippy::too_many_arguments)]
const fn i(
    name: &'static str,
    default: f64,
    min: f64,
    max: f64,
    unit: &'static str,
    group: &'static str,
    apply: Apply,
    desc: &'static str,
) -> ParamDef {
    ParamDef {
        name,
        kind: ParamType::Int,
        default,
        min,
        max,
        unit,
        desc,
        group,
        apply,
    }
}

use Apply::{
    Airframe, Controller, FlightStack, FlightStackAndController, Link, NextStart, Plant, Reported,
    Sensors, StartUp, World,
};

/// Every parameter of quadsitl, in MAVLink index order.
#[rustfmt::skip]
pub static PARAMS: &[ParamDef] = &[
    // ---- SIM: the OS4 plant (Bouabdallah & Siegwart 2005/2007; CONTROL.md §1) ----
    f("SIM_MASS", 0.65, 0.05, 20.0, "kg", "SIM", Airframe, "Nominal vehicle mass (OS4); the controllers assume it, the plant scales it by SIM_UNC_PCT"),
    f("SIM_ARM_LEN", 0.23, 0.02, 2.0, "m", "SIM", Airframe, "Centre to rotor axis distance, + frame"),
    f("SIM_IXX", 7.5e-3, 1e-5, 10.0, "kg m^2", "SIM", Airframe, "Roll moment of inertia"),
    f("SIM_IYY", 7.5e-3, 1e-5, 10.0, "kg m^2", "SIM", Airframe, "Pitch moment of inertia"),
    f("SIM_IZZ", 1.3e-2, 1e-5, 10.0, "kg m^2", "SIM", Airframe, "Yaw moment of inertia"),
    f("SIM_JR", 6.0e-5, 0.0, 1.0, "kg m^2", "SIM", Plant, "Rotor + propeller inertia (gyroscopic torque)"),
    f("SIM_KT", 3.13e-5, 1e-8, 1e-2, "N s^2", "SIM", Airframe, "Thrust factor b: rotor thrust = b Omega^2"),
    f("SIM_KD", 7.5e-7, 1e-10, 1e-3, "N m s^2", "SIM", Airframe, "Drag factor d: rotor drag torque = d Omega^2"),
    f("SIM_ROTOR_MAX", 330.0, 50.0, 5000.0, "rad/s", "SIM", Airframe, "Rotor speed limit Omega_max (assumed: thrust/weight 2.2)"),
    f("SIM_DRAG_X", 0.0975, 0.0, 10.0, "N s/m", "SIM", Airframe, "Linear translational drag, world x (ENU east); default: PX4 EKF2_MCOEF 0.15 1/s (rotor momentum drag) x SIM_MASS; the paper scenarios set 0"),
    f("SIM_DRAG_Y", 0.0975, 0.0, 10.0, "N s/m", "SIM", Airframe, "Linear translational drag, world y (ENU north); default: PX4 EKF2_MCOEF 0.15 1/s (rotor momentum drag) x SIM_MASS; the paper scenarios set 0"),
    f("SIM_DRAG_Z", 0.0975, 0.0, 10.0, "N s/m", "SIM", Airframe, "Linear translational drag, world z (up); default: PX4 EKF2_MCOEF 0.15 1/s (rotor momentum drag) x SIM_MASS; the paper scenarios set 0"),
    f("SIM_DRAG_ROT", 0.0, 0.0, 1.0, "N m s/rad", "SIM", Plant, "Linear rotational drag on body rates"),
    i("SIM_RATE_HZ", 1000.0, 100.0, 10000.0, "Hz", "SIM", StartUp, "Physics (RK4) rate; every loop rate must divide it"),
    // ---- SIM: uncertainty, noise and disturbances (the paper's tests; SPEC §5) ----
    f("SIM_UNC_PCT", 0.0, -60.0, 100.0, "%", "SIM", Plant, "Parametric uncertainty: plant m, I, Jr, drag are (1+pct/100) x nominal"),
    i("SIM_UNC_MODE", 0.0, 0.0, 2.0, "", "SIM", Plant, "0: one factor for all; 1: seeded random factor per parameter within +-|pct|; 2: as 1, and rotor b and d scaled too"),
    f("SIM_NOISE_VAR", 0.0, 0.0, 1.0, "", "SIM", Sensors, "Variance of white Gaussian noise on each of the 12 measured states, per sample"),
    i("SIM_SEED", 1.0, 0.0, 2147483647.0, "", "SIM", World, "Seed of every random stream (noise, random uncertainty)"),
    f("SIM_SHOVE_FX", 0.0, -1000.0, 1000.0, "N", "SIM", Plant, "Shock force, world x (ENU east)"),
    f("SIM_SHOVE_FY", 0.0, -1000.0, 1000.0, "N", "SIM", Plant, "Shock force, world y (ENU north)"),
    f("SIM_SHOVE_FZ", 0.0, -1000.0, 1000.0, "N", "SIM", Plant, "Shock force, world z (up)"),
    f("SIM_SHOVE_MX", 0.0, -100.0, 100.0, "N m", "SIM", Plant, "Shock torque, body x (forward)"),
    f("SIM_SHOVE_MY", 0.0, -100.0, 100.0, "N m", "SIM", Plant, "Shock torque, body y (left)"),
    f("SIM_SHOVE_MZ", 0.0, -100.0, 100.0, "N m", "SIM", Plant, "Shock torque, body z (up)"),
    f("SIM_SHOVE_DUR", 0.01, 0.0, 10.0, "s", "SIM", Plant, "Shock duration (rectangular pulse)"),
    f("SIM_SHOVE_T", -1.0, -1.0, 1e7, "s", "SIM", Plant, "Simulation time of the shock; -1: none. Setting it schedules a shock"),
    f("SIM_WIND_N", 0.0, -50.0, 50.0, "m/s", "SIM", Plant, "Steady wind towards north, through the drag model"),
    f("SIM_WIND_E", 0.0, -50.0, 50.0, "m/s", "SIM", Plant, "Steady wind towards east, through the drag model"),
    f("SIM_WIND_D", 0.0, -50.0, 50.0, "m/s", "SIM", Plant, "Steady wind downwards, through the drag model"),
    f("SIM_WIND_GUST", 0.0, 0.0, 50.0, "m/s", "SIM", Plant, "Standard deviation of seeded gusts (first-order, 1 s) per axis"),
    i("SIM_MOT_FAIL", 0.0, 0.0, 15.0, "", "SIM", Plant, "Motor failure bitmask: bit i-1 set = rotor i gives no thrust"),
    // ---- CTL: shared by every controller (inversion, limits, rates) ----
    i("CTL_RATE_HZ", 1000.0, 50.0, 10000.0, "Hz", "CTL", StartUp, "Controller rate (position and attitude loops); divides SIM_RATE_HZ"),
    f("CTL_TILT_MAX", 35.0, 5.0, 80.0, "deg", "CTL", Controller, "Maximum commanded tilt of the thrust vector"),
    f("CTL_AZ_MIN", 0.5, 0.05, 1.0, "g", "CTL", Controller, "Minimum commanded vertical acceleration incl. gravity (U1 >= m g CTL_AZ_MIN)"),
    f("CTL_THR_MAX", 0.95, 0.3, 1.0, "", "CTL", Controller, "Maximum collective thrust as a fraction of 4 b Omega_max^2"),
    f("CTL_CF_W_RP", 20.0, 1.0, 200.0, "rad/s", "CTL", Controller, "Roll/pitch command filter natural frequency (zeta = 1)"),
    f("CTL_CF_W_Y", 3.0, 0.5, 100.0, "rad/s", "CTL", Controller, "Yaw command filter natural frequency (zeta = 1)"),
    // ---- SMC: SMDO translational controller (paper §3.1-3.2; CONTROL.md §3) ----
    f("SMC_C", 1.25, 0.01, 20.0, "1/s", "SMC", Controller, "Sliding surface slope c: sigma = de + c e"),
    f("SMC_K0", 15.0, 0.1, 200.0, "1/s", "SMC", Controller, "Reaching gain K0 on sigma"),
    f("SMC_RHO", 1.0, 0.0, 50.0, "m/s^2", "SMC", Controller, "Reaching margin rho of the switching term"),
    f("SMC_L_XY", 4.0, 0.0, 100.0, "m/s^2", "SMC", Controller, "Disturbance bound L, horizontal axes"),
    f("SMC_L_Z", 8.0, 0.0, 100.0, "m/s^2", "SMC", Controller, "Disturbance bound L, vertical axis"),
    f("SMC_TAU", 0.01, 0.0005, 1.0, "s", "SMC", Controller, "Time constant of the equivalent-control filter 1/(tau s + 1)^2"),
    // ---- HINF: nonlinear H-infinity attitude controller (paper §3.3-3.4; CONTROL.md §5) ----
    i("HINF_METHOD", 1.0, 0.0, 1.0, "", "HINF", Controller, "0: Taylor series of the HJI solution; 1: closed-form Lagrangian law (Raffo; default: less rotor chatter, docs/results.md)"),
    i("HINF_ORDER", 4.0, 2.0, 4.0, "", "HINF", Controller, "Taylor series order of V(x): 2 (Riccati only), 3 or 4"),
    f("HINF_GAMMA", 0.2, 0.001, 100.0, "", "HINF", Controller, "Attenuation level gamma (must exceed HINF_W)"),
    f("HINF_W", 0.1, 0.001, 100.0, "", "HINF", Controller, "Control weight W (z2 = W u, R = W^2)"),
    f("HINF_K1_RP", 2.0, 0.0, 100.0, "", "HINF", Controller, "Roll/pitch weight k1 on e in z1 = (1/s)(k1 e + k2 de)"),
    f("HINF_K2_RP", 0.4, 0.0, 100.0, "", "HINF", Controller, "Roll/pitch weight k2 on de"),
    f("HINF_K1_Y", 0.2, 0.0, 100.0, "", "HINF", Controller, "Yaw weight k1"),
    f("HINF_K2_Y", 0.06, 0.0, 100.0, "", "HINF", Controller, "Yaw weight k2"),
    i("HINF_AW", 1.0, 0.0, 1.0, "", "HINF", Controller, "Anti-windup of the attitude integrators: 1 clamp when the allocator cuts the torque; 0 off (as in the paper)"),
    f("HINF_CF_W1_RP", 1.0, 0.001, 1000.0, "", "HINF", Controller, "Closed-form law, roll/pitch: weight w1 on the rate error"),
    f("HINF_CF_W2_RP", 9.8, 0.0, 1000.0, "", "HINF", Controller, "Closed-form law, roll/pitch: weight w2 on the angle error"),
    f("HINF_CF_W3_RP", 50.0, 0.001, 1000.0, "", "HINF", Controller, "Closed-form law, roll/pitch: weight w3 on the integral error"),
    f("HINF_CF_WU_RP", 5.13, 0.001, 1000.0, "", "HINF", Controller, "Closed-form law, roll/pitch: control weight wu (z = wu u)"),
    f("HINF_CF_GAM_RP", 10.26, 0.001, 1000.0, "", "HINF", Controller, "Closed-form law, roll/pitch: attenuation gamma (must exceed wu)"),
    f("HINF_CF_W1_Y", 1.0, 0.001, 1000.0, "", "HINF", Controller, "Closed-form law, yaw: weight w1 on the rate error"),
    f("HINF_CF_W2_Y", 2.828, 0.0, 1000.0, "", "HINF", Controller, "Closed-form law, yaw: weight w2 on the angle error"),
    f("HINF_CF_W3_Y", 4.0, 0.001, 1000.0, "", "HINF", Controller, "Closed-form law, yaw: weight w3 on the integral error"),
    f("HINF_CF_WU_Y", 8.88, 0.001, 1000.0, "", "HINF", Controller, "Closed-form law, yaw: control weight wu"),
    f("HINF_CF_GAM_Y", 17.76, 0.001, 1000.0, "", "HINF", Controller, "Closed-form law, yaw: attenuation gamma (must exceed wu)"),
    // ---- MPC / MC: PX4-style cascaded PID baseline (CONTROL.md §7), PX4 names ----
    f("MPC_XY_P", 1.425, 0.0, 10.0, "1/s", "MPC", Controller, "PID baseline: horizontal position P gain"),
    f("MPC_Z_P", 1.5, 0.0, 10.0, "1/s", "MPC", Controller, "PID baseline: vertical position P gain"),
    f("MPC_XY_VEL_P_ACC", 1.8, 0.0, 20.0, "1/s", "MPC", Controller, "PID baseline: horizontal velocity P gain (to acceleration)"),
    f("MPC_XY_VEL_I_ACC", 0.6, 0.0, 20.0, "1/s^2", "MPC", Controller, "PID baseline: horizontal velocity I gain"),
    f("MPC_XY_VEL_D_ACC", 0.0889, 0.0, 5.0, "", "MPC", Controller, "PID baseline: horizontal velocity D gain"),
    f("MPC_Z_VEL_P_ACC", 2.6667, 0.0, 20.0, "1/s", "MPC", Controller, "PID baseline: vertical velocity P gain"),
    f("MPC_Z_VEL_I_ACC", 3.0, 0.0, 20.0, "1/s^2", "MPC", Controller, "PID baseline: vertical velocity I gain"),
    f("MPC_Z_VEL_D_ACC", 0.0, 0.0, 5.0, "", "MPC", Controller, "PID baseline: vertical velocity D gain"),
    f("MC_ROLL_P", 9.75, 0.0, 20.0, "1/s", "MC", Controller, "PID baseline: roll attitude P gain"),
    f("MC_PITCH_P", 9.75, 0.0, 20.0, "1/s", "MC", Controller, "PID baseline: pitch attitude P gain"),
    f("MC_YAW_P", 2.8, 0.0, 20.0, "1/s", "MC", Controller, "PID baseline: yaw attitude P gain"),
    f("MC_ROLLRATE_P", 0.15, 0.0, 5.0, "", "MC", Controller, "PID baseline: roll rate P (normalised torque per rad/s)"),
    f("MC_ROLLRATE_I", 0.2, 0.0, 5.0, "", "MC", Controller, "PID baseline: roll rate I"),
    f("MC_ROLLRATE_D", 0.003, 0.0, 1.0, "", "MC", Controller, "PID baseline: roll rate D"),
    f("MC_PITCHRATE_P", 0.15, 0.0, 5.0, "", "MC", Controller, "PID baseline: pitch rate P"),
    f("MC_PITCHRATE_I", 0.2, 0.0, 5.0, "", "MC", Controller, "PID baseline: pitch rate I"),
    f("MC_PITCHRATE_D", 0.003, 0.0, 1.0, "", "MC", Controller, "PID baseline: pitch rate D"),
    f("MC_YAWRATE_P", 0.2, 0.0, 5.0, "", "MC", Controller, "PID baseline: yaw rate P"),
    f("MC_YAWRATE_I", 0.1, 0.0, 5.0, "", "MC", Controller, "PID baseline: yaw rate I"),
    f("MC_RR_INT_LIM", 0.3, 0.0, 1.0, "", "MC", Controller, "PID baseline: rate integrator limit (normalised torque)"),
    f("MC_ROLLRATE_MAX", 220.0, 10.0, 1800.0, "deg/s", "MC", Controller, "PID baseline: roll rate limit"),
    f("MC_PITCHRATE_MAX", 220.0, 10.0, 1800.0, "deg/s", "MC", Controller, "PID baseline: pitch rate limit"),
    f("MC_YAWRATE_MAX", 200.0, 10.0, 1800.0, "deg/s", "MC", Controller, "PID baseline: yaw rate limit"),
    // ---- Flight stack (PX4 names where PX4 has one: MAVSDK and QGC read them) ----
    f("MIS_TAKEOFF_ALT", 2.5, 0.5, 100.0, "m", "MIS", FlightStack, "Takeoff altitude above home when the command gives none"),
    f("MPC_XY_CRUISE", 5.0, 0.1, 20.0, "m/s", "MPC", FlightStack, "Default horizontal speed in missions and goto"),
    f("MPC_XY_VEL_MAX", 12.0, 0.1, 20.0, "m/s", "MPC", FlightStackAndController, "Maximum horizontal speed of generated trajectories"),
    f("MPC_Z_VEL_MAX_UP", 1.5, 0.1, 8.0, "m/s", "MPC", FlightStackAndController, "Maximum climb rate of generated trajectories"),
    f("MPC_Z_VEL_MAX_DN", 1.5, 0.1, 4.0, "m/s", "MPC", FlightStackAndController, "Maximum descent rate of generated trajectories"),
    f("MPC_ACC_HOR", 3.0, 0.1, 15.0, "m/s^2", "MPC", FlightStack, "Horizontal acceleration limit of generated trajectories"),
    f("MPC_ACC_VERT", 2.0, 0.1, 15.0, "m/s^2", "MPC", FlightStack, "Vertical acceleration limit of generated trajectories"),
    f("MPC_LAND_SPEED", 0.7, 0.1, 3.0, "m/s", "MPC", FlightStack, "Descent speed in Land"),
    f("MPC_JERK_AUTO", 4.0, 0.5, 80.0, "m/s^3", "MPC", FlightStack, "Jerk limit of generated trajectories (missions, goto, orbit entry)"),
    f("MPC_YAWRAUTO_MAX", 45.0, 5.0, 360.0, "deg/s", "MPC", FlightStack, "Maximum yaw rate of generated trajectories"),
    f("RTL_RETURN_ALT", 10.0, 0.5, 200.0, "m", "RTL", FlightStack, "RTL climbs to this altitude above home before returning"),
    f("NAV_ACC_RAD", 0.3, 0.05, 50.0, "m", "NAV", FlightStack, "Default waypoint acceptance radius"),
    i("NAV_DLL_ACT", 0.0, 0.0, 3.0, "", "NAV", FlightStack, "GCS link loss action: 0 none, 1 hold, 2 RTL, 3 land"),
    f("COM_DL_LOSS_T", 10.0, 1.0, 300.0, "s", "COM", Link, "GCS heartbeat silence that counts as link loss"),
    f("COM_DISARM_LAND", 2.0, 0.0, 20.0, "s", "COM", FlightStack, "Auto-disarm after landing; 0 disables"),
    i("COM_RC_IN_MODE", 4.0, 0.0, 4.0, "", "COM", Reported, "RC input mode (4: no RC, as in SITL; read by QGC)"),
    i("SYS_AUTOSTART", 4001.0, 0.0, 9999999.0, "", "SYS", Reported, "Airframe id (4001: generic quadcopter; read by QGC)"),
    i("MAV_SYS_ID", 1.0, 1.0, 250.0, "", "MAV", NextStart, "MAVLink system id (1 + --instance unless set)"),
    // ---- Flight stack, added with the daemon (issue 4) ----
    f("COM_DISARM_PRFLT", 10.0, 0.0, 60.0, "s", "COM", FlightStack, "Auto-disarm when armed on the ground without taking off; 0 disables"),
    // ---- Sensors, estimator and motors (SPEC §10) ----
    i("SIM_SENSORS", 1.0, 0.0, 1.0, "", "SIM", StartUp, "Measurement: 0 = true state plus SIM_NOISE_VAR white noise (the paper; its scenarios set it), 1 = IMU, GPS, baro and mag models fused by the EKF (the daemon default)"),
    f("SIM_MOT_TAU", 0.0, 0.0, 0.5, "s", "SIM", Plant, "Motor time constant: rotor speed follows its command through a first-order lag (0 = instant, as the paper)"),
    i("SIM_GPS_OFF", 0.0, 0.0, 1.0, "", "SIM", Sensors, "GPS fault: 1 = the receiver delivers no fix"),
    f("EKF2_GPS_P_GATE", 5.0, 1.0, 100.0, "SD", "EKF2", StartUp, "GPS position innovation gate (normalised innovation above it is rejected)"),
    f("EKF2_GPS_V_GATE", 5.0, 1.0, 100.0, "SD", "EKF2", StartUp, "GPS velocity innovation gate"),
    f("EKF2_BARO_GATE", 5.0, 1.0, 100.0, "SD", "EKF2", StartUp, "Barometer height innovation gate"),
    f("EKF2_MAG_GATE", 3.0, 1.0, 100.0, "SD", "EKF2", StartUp, "Magnetometer heading innovation gate"),
    f("SIM_MOT_EFF1", 1.0, 0.0, 1.0, "", "SIM", Plant, "Motor 1 efficiency: share of thrust and drag torque it delivers (partial failure; 0 = off)"),
    f("SIM_MOT_EFF2", 1.0, 0.0, 1.0, "", "SIM", Plant, "Motor 2 efficiency (see SIM_MOT_EFF1)"),
    f("SIM_MOT_EFF3", 1.0, 0.0, 1.0, "", "SIM", Plant, "Motor 3 efficiency (see SIM_MOT_EFF1)"),
    f("SIM_MOT_EFF4", 1.0, 0.0, 1.0, "", "SIM", Plant, "Motor 4 efficiency (see SIM_MOT_EFF1)"),
    // ---- Battery (SPEC §10; PX4 names for the flight stack's thresholds) ----
    f("SIM_BAT_CAP_MAH", 2200.0, 0.0, 100000.0, "mAh", "SIM", Plant, "Battery capacity; 0 = infinite (the paper's scenarios)"),
    i("SIM_BAT_CELLS", 3.0, 1.0, 14.0, "", "SIM", Plant, "LiPo cells in series (4.2 V full, 3.3 V empty each)"),
    f("SIM_BAT_R_OHM", 0.03, 0.0, 1.0, "Ohm", "SIM", Plant, "Pack internal resistance (voltage sag under load)"),
    f("SIM_BAT_EFF", 0.7, 0.1, 1.0, "", "SIM", Plant, "Motor and ESC efficiency: electrical power = rotor drag power / efficiency"),
    f("SIM_BAT_AVION_W", 3.0, 0.0, 100.0, "W", "SIM", Plant, "Power of the avionics, drawn whenever the vehicle is on"),
    f("BAT_LOW_THR", 0.15, 0.12, 0.5, "", "BAT", FlightStack, "Low battery: remaining charge below it warns"),
    f("BAT_CRIT_THR", 0.07, 0.05, 0.5, "", "BAT", FlightStack, "Critical battery: remaining charge below it triggers COM_LOW_BAT_ACT"),
    f("BAT_EMERGEN_THR", 0.05, 0.03, 0.5, "", "BAT", FlightStack, "Emergency battery: remaining charge below it lands"),
    i("COM_LOW_BAT_ACT", 0.0, 0.0, 3.0, "", "COM", FlightStack, "Battery failsafe: 0 warning, 2 land at critical, 3 return at critical and land at emergency (PX4; 1 is unused)"),
    // ---- Controller, added with the chatter fix (issue 11) ----
    i("SMC_SW", 1.0, 0.0, 1.0, "", "SMC", Controller, "SMDO switching law: 0 sign(s) (the paper's); 1 boundary layer sat(s/SMC_PHI) (default: no limit cycle)"),
    f("SMC_PHI", 0.5, 0.0001, 10.0, "m/s", "SMC", Controller, "SMDO boundary-layer width phi on s (SMC_SW = 1)"),
    f("CTL_CF_FF_TAU", 0.05, 0.0, 1.0, "s", "CTL", Controller, "Time constant of the low pass on the command filter's second derivative before the torque feed-forward; 0: unfiltered (the paper's)"),
    f("HINF_MEAS_TAU", 0.003, 0.0, 0.1, "s", "HINF", Controller, "Time constant of a first-order low pass on the measured angles and rates the attitude law sees; 0: none (the paper's); default about PX4's gyro low pass"),
    f("SE3_KI_XY", 3.0, 0.0, 25.0, "1/s^3", "SE3", Controller, "SE(3) baseline: integral gain on the horizontal position error (0: Lee 2010 as published)"),
    f("SE3_KI_Z", 10.0, 0.0, 130.0, "1/s^3", "SE3", Controller, "SE(3) baseline: integral gain on the vertical position error"),
    f("SE3_INT_LIM", 5.0, 0.0, 20.0, "m/s^2", "SE3", Controller, "SE(3) baseline: limit of the integral term per axis"),
    // ---- Manual control and follow-me (issue 14; PX4 names and defaults) ----
    f("MPC_VEL_MANUAL", 10.0, 1.0, 20.0, "m/s", "MPC", FlightStack, "Position mode: horizontal speed at full stick (capped at MPC_XY_VEL_MAX)"),
    f("MPC_MAN_Y_MAX", 150.0, 0.0, 400.0, "deg/s", "MPC", FlightStack, "Position and Altitude mode: yaw rate at full stick"),
    f("MPC_HOLD_DZ", 0.1, 0.0, 1.0, "", "MPC", FlightStack, "Stick deadzone (share of full stick) of the manual modes"),
    f("MPC_XY_MAN_EXPO", 0.6, 0.0, 1.0, "", "MPC", FlightStack, "Expo of the roll and pitch sticks (0 linear, 1 cubic)"),
    f("MPC_Z_MAN_EXPO", 0.6, 0.0, 1.0, "", "MPC", FlightStack, "Expo of the throttle stick (climb rate)"),
    f("MPC_YAW_EXPO", 0.6, 0.0, 1.0, "", "MPC", FlightStack, "Expo of the yaw stick"),
    f("MPC_MAN_TILT_MAX", 35.0, 0.0, 60.0, "deg", "MPC", FlightStack, "Altitude mode: tilt at full roll or pitch stick"),
    f("COM_RC_LOSS_T", 0.5, 0.0, 35.0, "s", "COM", FlightStack, "Manual control (MANUAL_CONTROL) silence that counts as RC loss when flying on sticks"),
    i("NAV_RCL_ACT", 2.0, 0.0, 3.0, "", "NAV", FlightStack, "RC loss action in Position or Altitude mode: 0 none, 1 hold, 2 return, 3 land"),
    f("FLW_TGT_HT", 8.0, 8.0, 100.0, "m", "FLW", FlightStack, "Follow me: height above home (FLW_TGT_ALT_M 0, 1) or above the target (2)"),
    f("FLW_TGT_DST", 8.0, 1.0, 100.0, "m", "FLW", FlightStack, "Follow me: horizontal distance to the target"),
    f("FLW_TGT_FA", 180.0, -180.0, 180.0, "deg", "FLW", FlightStack, "Follow me: angle from the target's course, clockwise (0 front, 90 right, 180 behind)"),
    f("FLW_TGT_RS", 0.1, 0.0, 1.0, "", "FLW", FlightStack, "Follow me: responsiveness; the target filter's time constant is 10 s times this (lower follows faster)"),
    i("FLW_TGT_ALT_M", 0.0, 0.0, 2.0, "", "FLW", FlightStack, "Follow me altitude: 0 constant above home, 1 above terrain (flat: as 0), 2 follow the target's altitude"),
    f("FLW_TGT_MAX_VEL", 5.0, 0.0, 20.0, "m/s", "FLW", FlightStack, "Follow me: speed limit towards the station point (capped at MPC_XY_VEL_MAX)"),
    // ---- Link, added with message signing (issue 12) ----
    i("MAV_SIGN_CFG", 1.0, 0.0, 2.0, "", "MAV", Link, "MAVLink 2 signing with a key: 0 nothing refused, 1 unsigned refused except HEARTBEAT and RADIO_STATUS, 2 every unsigned message refused"),
    // ---- Geofence (issue 13; PX4 names and values) ----
    i("GF_ACTION", 2.0, 0.0, 5.0, "", "GF", FlightStack, "Geofence breach action: 0 none, 1 warning, 2 Hold, 3 RTL, 4 terminate, 5 Land"),
    f("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, "m", "GF", FlightStack, "Largest horizontal distance from home (0: no limit)"),
    f("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, "m", "GF", FlightStack, "Largest height above home (0: no limit)"),
    i("GF_PREDICT", 1.0, 0.0, 1.0, "", "GF", FlightStack, "Geofence: 1 act on the predicted stopping point (before the breach), 0 on the position"),
    // ---- Failsafes and failure injection (issue 13) ----
    i("COM_OBL_RC_ACT", 0.0, 0.0, 7.0, "", "COM", FlightStack, "Offboard loss action (PX4): 0 Position, 1 Altitude, 2 Manual (0-2 hold without RC), 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    f("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "COM", FlightStack, "Offboard setpoint silence (sim time) that triggers COM_OBL_RC_ACT (the link also drops the stream after 0.5 s of wall time)"),
    i("SYS_FAILURE_EN", 0.0, 0.0, 1.0, "", "SYS", Link, "Failure injection over MAVLink (MAV_CMD_INJECT_FAILURE): 0 refused, 1 enabled"),
    i("SIM_GYRO_FAIL", 0.0, 0.0, 2.0, "", "SIM", Sensors, "Gyroscope fault (SIM_SENSORS 1): 0 ok, 1 off (no IMU samples), 2 stuck (last reading repeated)"),
    i("SIM_ACC_FAIL", 0.0, 0.0, 2.0, "", "SIM", Sensors, "Accelerometer fault (SIM_SENSORS 1): 0 ok, 1 off (no IMU samples), 2 stuck"),
    i("SIM_BARO_FAIL", 0.0, 0.0, 2.0, "", "SIM", Sensors, "Barometer fault (SIM_SENSORS 1): 0 ok, 1 off, 2 stuck"),
    i("SIM_MAG_FAIL", 0.0, 0.0, 2.0, "", "SIM", Sensors, "Magnetometer fault (SIM_SENSORS 1): 0 ok, 1 off, 2 stuck"),
    // ---- Estimator output predictor (issue 10) ----
    f("EKF2_TAU_VEL", 0.25, 0.01, 10.0, "s", "EKF2", StartUp, "Output predictor: time constant of the velocity correction towards the delayed filter (PX4 default 0.25)"),
    f("EKF2_TAU_POS", 0.25, 0.01, 10.0, "s", "EKF2", StartUp, "Output predictor: time constant of the position correction towards the delayed filter (PX4 default 0.25; a filter reset moves the output at once)"),
    // ---- Failure injection: battery and RC signal (issue 13) ----
    i("SIM_BAT_FAIL", 0.0, 0.0, 2.0, "", "SIM", Plant, "Power module fault: 0 ok, 1 off (reads empty: 0 % and the empty voltage), 2 wrong (reads half the remaining charge)"),
    i("SIM_RC_FAIL", 0.0, 0.0, 1.0, "", "SIM", Link, "RC signal fault: 1 = the radio delivers no MANUAL_CONTROL (the RC-loss failsafe fires COM_RC_LOSS_T later)"),
    // ---- smdo-hinf vertical consistency (issue 11, z bias at 10x noise; docs/results.md note B) ----
    i("CTL_ANGLE_BOOST", 1.0, 0.0, 1.0, "", "CTL", Controller, "smdo-hinf collective: 1 (default) U1 = m a_z / (cos roll cos pitch) of the measured attitude (ArduPilot's ATC_ANGLE_BOOST), which removes the steady z bias under attitude noise; 0 U1 = m |a| (the paper's, along the commanded attitude)"),
    i("CTL_Z_CARRY", 1.0, 0.0, 1.0, "", "CTL", Controller, "smdo-hinf: 1 takes what the CTL_AZ_MIN floor added this tick off the next tick's demand (bounded by 1 g), so noise dipping under the floor does not bias z; 0 off (the paper's plain clamp)"),
    // ---- Controller: complementary attitude filter (issue 11, effort) ----
    f("HINF_MEAS_KC", 3.0, 0.0, 1000.0, "rad/s", "HINF", Controller, "Cross-over of the complementary filter (integrated measured rates, corrected by the measured angles) on the attitude the paper's controller sees, instead of the HINF_MEAS_TAU low pass on the angles; 0: off"),
    f("SMC_MEAS_KC", 10.0, 0.0, 1000.0, "rad/s", "SMC", Controller, "Cross-over of the complementary filter (integrated measured velocity, corrected by the measured position) on the position the SMDO sees; 0: off (the measurement)"),
    f("SMC_VZ_TAU", 0.005, 0.0, 0.1, "s", "SMC", Controller, "Time constant of a first-order low pass on the measured vertical velocity the SMDO sees (the collective's noise path); 0: none (the paper's)"),
    // ---- Estimator: velocity consistent with the position (issue 10, excess over the estimate error) ----
    f("EKF2_TAU_DERIV", 1.0, 0.0, 10.0, "s", "EKF2", StartUp, "Output predictor: time constant of the low pass on the rate of its position corrections, added to the velocity the controllers see so it is the derivative of the position they track (a steady GPS pull otherwise leaves an offset of rate x damping / stiffness); 0: off (the inertial velocity)"),
];
