//! quadsitl: a software-in-the-loop autopilot for the OS4 quadrotor, flying
//! the hierarchical controller of Alizadeh & Ghasemi (SMDO translation
//! control + nonlinear H∞ attitude control) beside a PX4-style PID
//! baseline, headless or behind a MAVLink v2 UDP endpoint.
//!
//! Data flow (pure cores; only the daemon touches sockets and the clock):
//!
//! ```text
//!  scenario / flight stack ──Reference──┐
//!                                        ▼
//!  plant ──truth──▶ sensors ──meas──▶ control (position → inversion → attitude)
//!    ▲                                   │ Wrench
//!    └────────────── rotor speeds ◀── control::mixer
//! ```
//!
//! Frames: world ENU, body FLU, ZYX Euler angles, SI units (see [`msg`]);
//! every conversion to NED/FRD is in [`frames`].

pub mod campaign;
pub mod control;
pub mod daemon;
pub mod estimator;
pub mod flight;
pub mod fly;
pub mod frames;
pub mod link;
pub mod math;
pub mod mission;
pub mod model;
pub mod msg;
pub mod params;
pub mod plant;
pub mod scenario;
pub mod sensors;
pub mod sim;
pub mod trajectory;
