//! The paper's hierarchical controller (`--controller smdo-hinf`, the
//! default): SMDO translation control ([`super::smdo`]) → thrust/attitude
//! inversion ([`super::inversion`], measured ψ, tilt and thrust limits) →
//! command filter + nonlinear H∞ attitude control ([`super::hinf`]) →
//! shared PX4-style mixer ([`super::mixer`]); then the observer is fed the
//! acceleration the *allocated* thrust gives along the *measured* attitude
//! (CONTROL.md §3 rule 1). Everything runs at the control rate
//! (`CTL_RATE_HZ`, 1 kHz by default).

use nalgebra::Vector3;

use super::hinf::HinfAttitude;
use super::inversion::Inversion;
use super::mixer::Mixer;
use super::smdo::Smdo;
use super::{ControlError, ControlInput, Controller};
use crate::math::EulerTrig;
use crate::msg::{ControlOutput, QuadState, Reference, Wrench};
use crate::params::Params;
use crate::plant::{VehicleParams, G};

/// SMDO + nonlinear H∞.
#[derive(Debug, Clone)]
pub struct SmdoHinf {
    smdo: Smdo,
    att: HinfAttitude,
    inv: Inversion,
    mixer: Mixer,
    mass: f64,
}

impl SmdoHinf {
    pub fn new(p: &Params, dt: f64) -> Result<Self, ControlError> {
        let v = VehicleParams::nominal(p);
        let mixer = Mixer::new(&v);
        Ok(Self {
            smdo: Smdo::new(p, &v, dt),
            att: HinfAttitude::new(p, &v, dt)?,
            inv: Inversion::new(p, v.mass, mixer.thrust_max()),
            mixer,
            mass: v.mass,
        })
    }
}

impl Controller for SmdoHinf {
    fn name(&self) -> &'static str {
        "smdo-hinf"
    }

    fn reset(&mut self, meas: &QuadState, reference: &Reference) {
        self.smdo.reset(meas, reference);
        self.att.reset(&meas.euler);
    }

    fn update(&mut self, input: &ControlInput) -> ControlOutput {
        let (m, r) = (input.meas, input.reference);
        // One sin/cos per measured angle serves the inversion, the Euler
        // rates and the thrust axis.
        let trig = EulerTrig::new(&m.euler);
        let u = self.smdo.control(m, r);
        let ta = self.inv.invert_sc(&u, trig.sp, trig.cp);
        let cmd = Vector3::new(ta.roll, ta.pitch, r.yaw);
        let rates = trig.euler_rates(&m.omega_flu);
        let torque = self.att.update(&cmd, &m.euler, &rates);
        let wrench = Wrench {
            thrust: ta.thrust,
            torque_flu: torque,
        };
        let alloc = self.mixer.allocate(&wrench);
        let u_applied = trig.thrust_axis() * (alloc.thrust / self.mass) - Vector3::new(0.0, 0.0, G);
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
