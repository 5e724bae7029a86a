//! Failsafe priority: one place that decides what happens when one or
//! several failsafes fire, as PX4's failsafe state machine does
//! (`src/modules/commander/failsafe/`): every failsafe asks for an
//! [`Action`], the most severe request wins, and a failsafe that is already
//! in control is only overridden by a more severe one.
//!
//! Severity, lowest first: warn < hold < return < land < disarm <
//! terminate (the order of [`Action`]). The mode the vehicle is already in
//! counts too: a vehicle landing (Land, or RTL's final descent) is not sent
//! back up by a battery RTL.
//!
//! Adding a failsafe means one [`Trigger`] variant with its name and its
//! flight-record code, and a request built from its parameter's action
//! (`Action::from_*`) where its condition is judged (the commander, each
//! physics step at 1 kHz on sim time). A request may carry where to go
//! (the geofence's Hold and Land go to the last point inside). Pure: no
//! clock, no I/O.

use nalgebra::Vector3;

/// What fired.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Trigger {
    /// No GCS heartbeat for `COM_DL_LOSS_T` (`NAV_DLL_ACT`).
    GcsLink,
    /// Offboard setpoints stopped for `COM_OF_LOSS_T` (`COM_OBL_RC_ACT`).
    Offboard,
    /// The estimator lost GPS in a mode that needs a position (land).
    Gps,
    /// Battery below a threshold (`BAT_*_THR`, `COM_LOW_BAT_ACT`).
    Battery,
    /// MANUAL_CONTROL silent for `COM_RC_LOSS_T` while flying on sticks
    /// (`NAV_RCL_ACT`).
    Rc,
    /// The geofence is (about to be) breached (`GF_ACTION`).
    Geofence,
}

impl Trigger {
    /// How a STATUSTEXT names the cause.
    pub fn name(self) -> &'static str {
        match self {
            Trigger::GcsLink => "GCS link lost",
            Trigger::Offboard => "offboard setpoints lost",
            Trigger::Gps => "GPS lost",
            Trigger::Battery => "battery",
            Trigger::Rc => "manual control lost",
            Trigger::Geofence => "fence breach",
        }
    }

    /// The flight record's `failsafe` column (0: none in control).
    pub fn code(self) -> u8 {
        match self {
            Trigger::GcsLink => 1,
            Trigger::Offboard => 2,
            Trigger::Gps => 3,
            Trigger::Battery => 4,
            Trigger::Rc => 5,
            Trigger::Geofence => 6,
        }
    }
}

/// What a failsafe makes the vehicle do, in increasing severity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Action {
    /// Tell the ground station, keep flying.
    Warn,
    /// Hold position (AUTO.LOITER).
    Hold,
    /// Return to launch and land there.
    Rtl,
    /// Land where it is.
    Land,
    /// Motors off at once (PX4's disarm action).
    Disarm,
    /// Flight termination: motors off at once (the simulated vehicle has no
    /// parachute, so this equals [`Action::Disarm`] apart from its name).
    Terminate,
}

impl Action {
    /// How a STATUSTEXT names the action (PX4's mode names).
    pub fn name(self) -> &'static str {
        match self {
            Action::Warn => "warning",
            Action::Hold => "Hold",
            Action::Rtl => "Return",
            Action::Land => "Land",
            Action::Disarm => "Disarm",
            Action::Terminate => "Terminate",
        }
    }

    /// `NAV_DLL_ACT` (this project's values: 0 none, 1 hold, 2 RTL, 3 land).
    pub fn from_nav_dll_act(v: u8) -> Option<Self> {
        match v {
            1 => Some(Action::Hold),
            2 => Some(Action::Rtl),
            3 => Some(Action::Land),
            _ => None,
        }
    }

    /// `COM_OBL_RC_ACT`, PX4's values: 0 Position, 1 Altitude, 2 Manual,
    /// 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm. The three stick modes
    /// need a pilot; with no RC (this vehicle has none, `COM_RC_IN_MODE` 4)
    /// PX4 falls back to Hold, and so does this.
    pub fn from_obl_rc_act(v: u8) -> Self {
        match v {
            3 => Action::Rtl,
            4 => Action::Land,
            6 => Action::Terminate,
            7 => Action::Disarm,
            _ => Action::Hold,
        }
    }
}

/// One failsafe asking for an action this step; `detail`, when not empty,
/// names the cause in the STATUSTEXT instead of the trigger's name
/// ("Critical battery (6% left)").
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    pub trigger: Trigger,
    pub action: Action,
    pub detail: String,
    /// Where a Hold holds, or a Land lands (ENU, m; `None`: where the
    /// vehicle is).
    pub target: Option<Vector3<f64>>,
}

impl Request {
    pub fn new(trigger: Trigger, action: Action, detail: impl Into<String>) -> Self {
        Self {
            trigger,
            action,
            detail: detail.into(),
            target: None,
        }
    }

    /// The same request, holding or landing at `target`.
    pub fn at(mut self, target: Option<Vector3<f64>>) -> Self {
        self.target = target;
        self
    }
}

/// The failsafe in control, if any: reset when the pilot or a script picks
/// a mode, or the vehicle disarms.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Failsafe {
    active: Option<(Trigger, Action)>,
}

/// What to do with one request.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Take this action (it outranks everything in control).
    Apply(Action),
    /// Only report it: something at least as severe is in control.
    Report { outranked_by: Action },
}

impl Failsafe {
    /// The failsafe in control.
    pub fn active(&self) -> Option<(Trigger, Action)> {
        self.active
    }

    /// Forgets the failsafe in control (a mode chosen by the user, disarm).
    pub fn clear(&mut self) {
        self.active = None;
    }

    /// Decides this step's requests. `mode_action` is what the current mode
    /// already amounts to (Land mode: [`Action::Land`]; otherwise
    /// [`Action::Warn`]); `flying` is false on the ground, where every
    /// request is only reported. Returns each request with its verdict, the
    /// winner first; at most one is [`Verdict::Apply`].
    pub fn decide(
        &mut self,
        mut requests: Vec<Request>,
        mode_action: Action,
        flying: bool,
    ) -> Vec<(Request, Verdict)> {
        // Most severe first; equal actions keep the order of `Trigger`.
        requests.sort_by(|a, b| b.action.cmp(&a.action).then(a.trigger.cmp(&b.trigger)));
        let mut floor = self.active.map_or(mode_action, |(_, a)| a.max(mode_action));
        let mut out = Vec::with_capacity(requests.len());
        for r in requests {
            let v = if flying && r.action > floor && r.action > Action::Warn {
                floor = r.action;
                self.active = Some((r.trigger, r.action));
                Verdict::Apply(r.action)
            } else {
                Verdict::Report {
                    outranked_by: floor,
                }
            };
            out.push((r, v));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(t: Trigger, a: Action) -> Request {
        Request::new(t, a, "")
    }

    #[test]
    fn the_most_severe_of_simultaneous_requests_wins() {
        let mut f = Failsafe::default();
        let out = f.decide(
            vec![
                req(Trigger::GcsLink, Action::Hold),
                req(Trigger::Battery, Action::Rtl),
                req(Trigger::Gps, Action::Land),
            ],
            Action::Warn,
            true,
        );
        assert_eq!(out[0].0.trigger, Trigger::Gps);
        assert_eq!(out[0].1, Verdict::Apply(Action::Land));
        for (_, v) in &out[1..] {
            assert_eq!(
                *v,
                Verdict::Report {
                    outranked_by: Action::Land
                }
            );
        }
        assert_eq!(f.active(), Some((Trigger::Gps, Action::Land)));
    }

    #[test]
    fn a_later_request_only_overrides_a_more_severe_one() {
        let mut f = Failsafe::default();
        f.decide(vec![req(Trigger::Battery, Action::Rtl)], Action::Warn, true);
        // A hold asked for later does not stop the return...
        let out = f.decide(
            vec![req(Trigger::GcsLink, Action::Hold)],
            Action::Warn,
            true,
        );
        assert!(matches!(out[0].1, Verdict::Report { .. }));
        // ...a terminate does.
        let out = f.decide(
            vec![req(Trigger::Offboard, Action::Terminate)],
            Action::Warn,
            true,
        );
        assert_eq!(out[0].1, Verdict::Apply(Action::Terminate));
        f.clear();
        assert_eq!(f.active(), None);
    }

    #[test]
    fn the_current_mode_counts_and_the_ground_only_reports() {
        let mut f = Failsafe::default();
        let out = f.decide(vec![req(Trigger::Battery, Action::Rtl)], Action::Land, true);
        assert!(
            matches!(out[0].1, Verdict::Report { .. }),
            "landing already"
        );
        let out = f.decide(vec![req(Trigger::Gps, Action::Land)], Action::Warn, false);
        assert!(matches!(out[0].1, Verdict::Report { .. }), "on the ground");
        let out = f.decide(
            vec![req(Trigger::Battery, Action::Warn)],
            Action::Warn,
            true,
        );
        assert!(
            matches!(out[0].1, Verdict::Report { .. }),
            "warnings never apply"
        );
        assert_eq!(f.active(), None);
    }

    #[test]
    fn px4_offboard_loss_actions() {
        assert_eq!(Action::from_obl_rc_act(0), Action::Hold);
        assert_eq!(Action::from_obl_rc_act(3), Action::Rtl);
        assert_eq!(Action::from_obl_rc_act(4), Action::Land);
        assert_eq!(Action::from_obl_rc_act(5), Action::Hold);
        assert_eq!(Action::from_obl_rc_act(6), Action::Terminate);
        assert_eq!(Action::from_obl_rc_act(7), Action::Disarm);
        assert!(Action::Terminate > Action::Land && Action::Land > Action::Rtl);
        assert!(Action::Rtl > Action::Hold && Action::Hold > Action::Warn);
    }
}
