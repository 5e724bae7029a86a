//! Geofence enforcement and rally points in the flight stack (PX4's
//! `Geofence` + navigator breach handling, kept simple). Pure: stepped by
//! the commander at the physics rate (1 kHz) with the measured state; world
//! ENU, m. The geometry is [`crate::mission::fence`].
//!
//! - Predictive (`GF_PREDICT` = 1, PX4's default): each step the point the
//!   reference would stop at if it braked now (the trajectory generator's
//!   stop point, which in the modes that follow a source is kept on the
//!   source's reference) is checked, together with the measured position.
//!   A breach is acted on before the vehicle crosses; Hold and Land go to
//!   the last stop point that was inside, so the vehicle comes to rest
//!   inside the allowed area (within its tracking error).
//! - `GF_ACTION` (PX4): 0 none, 1 warning, 2 Hold, 3 RTL, 4 terminate
//!   (motors off), 5 Land. A breach is a [`Trigger::Geofence`] request in
//!   the failsafe priority pass with the other failsafes (it yields to a
//!   more severe one in control). Each breach gives one STATUSTEXT; the
//!   action is taken once per breach: again only after the vehicle was
//!   back inside, or after the mode was changed by someone else. Not
//!   checked on the ground, in RTL and in Land (the failsafe's own way
//!   out, as PX4).
//! - A goto (DO_REPOSITION, SET_POSITION_TARGET_GLOBAL_INT via Hold) whose
//!   target is outside is refused, as PX4's navigator refuses one.
//! - RTL goes to the nearest of home and the rally points
//!   ([`crate::mission::fence::rtl_destination`]) and lands there.

use nalgebra::Vector3;

use super::commander::{Commander, Inputs};
use super::failsafe::{Action, Request, Trigger};
use super::modes::FlightMode;
use crate::mission::fence::{self, Breach, Fence};
use crate::params::Params;

/// GF_ACTION values (PX4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GfAction {
    None,
    Warn,
    Hold,
    Rtl,
    Terminate,
    Land,
}

impl GfAction {
    pub fn from_param(v: f64) -> Self {
        match v as u8 {
            1 => Self::Warn,
            2 => Self::Hold,
            3 => Self::Rtl,
            4 => Self::Terminate,
            5 => Self::Land,
            _ => Self::None,
        }
    }
}

/// The fence, the rally points and the breach state of one vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Geofence {
    pub fence: Fence,
    /// Rally points, ENU m.
    pub rally: Vec<Vector3<f64>>,
    action: GfAction,
    predict: bool,
    /// The mode and generator target the last breach action left the
    /// vehicle with (`None`: no breach being handled).
    latched: Option<(FlightMode, Vector3<f64>)>,
    /// The last predicted point that was inside.
    last_ok: Option<Vector3<f64>>,
    /// Where the current RTL lands (home or a rally point).
    pub rtl_dest: Option<Vector3<f64>>,
    /// Breaches so far (flight record, tests).
    pub breaches: u32,
}

impl Geofence {
    pub fn new(p: &Params) -> Self {
        let mut g = Self {
            fence: Fence::default(),
            rally: Vec::new(),
            action: GfAction::None,
            predict: true,
            latched: None,
            last_ok: None,
            rtl_dest: None,
            breaches: 0,
        };
        g.apply_params(p);
        g
    }

    /// Re-reads GF_ACTION, GF_PREDICT, GF_MAX_HOR_DIST, GF_MAX_VER_DIST.
    pub fn apply_params(&mut self, p: &Params) {
        self.action = GfAction::from_param(p.get("GF_ACTION"));
        self.predict = p.get("GF_PREDICT") != 0.0;
        self.fence.max_hor_m = p.get("GF_MAX_HOR_DIST");
        self.fence.max_ver_m = p.get("GF_MAX_VER_DIST");
    }

    /// Replaces the zones (a fence upload); the limits stay the parameters'.
    pub fn set_zones(&mut self, zones: Vec<fence::Zone>) {
        self.fence.zones = zones;
        self.latched = None;
        self.last_ok = None;
    }

    /// Why a goto to `target` is refused, if it is.
    pub fn check_target(&self, target: Vector3<f64>, home: Vector3<f64>) -> Option<Breach> {
        self.fence.violation(target, home)
    }
}

impl Commander {
    /// The geofence failsafe (module doc), judged each step with the other
    /// failsafes: a request for `GF_ACTION`, its Hold or Land at the last
    /// point inside, decided in the one priority pass
    /// ([`super::failsafe`]).
    pub(super) fn geofence_failsafe(&mut self, inp: &Inputs) -> Option<Request> {
        let flying = self.armed() && self.in_air;
        let g = &mut self.geofence;
        if !flying || g.fence.is_empty() || g.action == GfAction::None {
            g.latched = None;
            g.last_ok = None;
            return None;
        }
        if matches!(self.mode, FlightMode::Rtl | FlightMode::Land) {
            return None;
        }
        let home = self.home;
        let predicted = if g.predict {
            self.gen.stop_point()
        } else {
            inp.state.pos_enu
        };
        let why = g
            .fence
            .violation(predicted, home)
            .or_else(|| g.fence.violation(inp.state.pos_enu, home));
        // The breach being handled: the vehicle still does what the action
        // made it do (a warning: until it is back inside).
        let handled = g.latched.is_some_and(|(m, t)| {
            m == self.mode && (g.action == GfAction::Warn || (t - self.gen.target()).norm() < 1e-6)
        });
        let Some(why) = why else {
            if !handled || g.action == GfAction::Warn {
                g.latched = None;
            }
            g.last_ok = Some(predicted);
            return None;
        };
        if handled {
            return None;
        }
        g.breaches += 1;
        let (action, detail) = match g.action {
            GfAction::None => return None,
            GfAction::Warn => (Action::Warn, format!("Geofence breach: {why}")),
            GfAction::Hold => (Action::Hold, format!("fence breach: {why}")),
            GfAction::Rtl => (Action::Rtl, format!("fence breach: {why}")),
            GfAction::Land => (Action::Land, format!("fence breach: {why}")),
            GfAction::Terminate => (Action::Terminate, format!("fence breach: {why}")),
        };
        Some(Request::new(Trigger::Geofence, action, detail).at(g.last_ok))
    }

    /// After the priority pass decided a breach: it stays handled while the
    /// vehicle does what the pass left it doing.
    pub(super) fn geofence_handled(&mut self) {
        self.geofence.latched = Some((self.mode, self.gen.target()));
    }

    /// Fence breaches so far (the flight record's `fence_breaches`).
    pub fn fence_breaches(&self) -> u32 {
        self.geofence.breaches
    }
}
