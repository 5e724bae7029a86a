//! Control allocation for the "+" frame: wrench (U1, τ_φ, τ_θ, τ_ψ) → rotor
//! speeds, inverting the mixer matrix M of CONTROL.md §2, with saturation
//! handled the PX4 way (not "airmode"):
//!
//! 1. roll/pitch torque first, scaled down if it does not fit;
//! 2. the collective is never raised above the command to make room for
//!    torque (it may be lowered); raising it let noise pump the collective
//!    and the prototype climbed away;
//! 3. yaw last, scaled to what is left.
//!
//! Shared by every controller, so comparisons use one allocator.

use crate::math::bounds::{at_least, at_most};
use crate::model::VehicleParams;
use crate::msg::Wrench;

/// Allocator built from the nominal vehicle.
#[derive(Debug, Clone, Copy)]
pub struct Mixer {
    /// Per-rotor thrust limit b Ω_max², N.
    t_max: f64,
    /// 1/(2l), 1/m: per-rotor thrust increment per N·m of roll/pitch torque.
    inv_2arm: f64,
    /// b/(4d): per-rotor thrust increment per N·m of yaw torque.
    yaw_gain: f64,
    /// 1/b, s²/N.
    inv_kt: f64,
}

/// Result of one allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// Rotor speeds Ω1..Ω4, rad/s.
    pub rotors: [f64; 4],
    /// Collective thrust actually allocated, N.
    pub thrust: f64,
    /// True when anything had to be cut.
    pub saturated: bool,
}

impl Mixer {
    pub fn new(v: &VehicleParams) -> Self {
        Self {
            t_max: v.kt * v.rotor_max * v.rotor_max,
            inv_2arm: 1.0 / (2.0 * v.arm),
            yaw_gain: v.kt / (4.0 * v.kd),
            inv_kt: 1.0 / v.kt,
        }
    }

    /// Largest collective thrust the rotors can give, N.
    pub fn thrust_max(&self) -> f64 {
        4.0 * self.t_max
    }

    // Once per control tick in every controller: inlined, it spares the
    // call, its frame and the result's trip through memory.
    #[inline(always)]
    pub fn allocate(&self, w: &Wrench) -> Allocation {
        let mut saturated = false;
        let tq = &w.torque_flu;
        // A non-finite entry counts as zero; one test for the usual
        // all-finite wrench.
        let (wanted, tx, ty, tz) = if crate::math::all_finite([w.thrust, tq.x, tq.y, tq.z]) {
            (w.thrust, tq.x, tq.y, tq.z)
        } else {
            let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
            (finite(w.thrust), finite(tq.x), finite(tq.y), finite(tq.z))
        };
        let c_cmd = (wanted / 4.0).clamp(0.0, self.t_max);
        saturated |= c_cmd * 4.0 != wanted;

        // Per-rotor thrust increments (N): rotor 1 +x, 2 +y, 3 −x, 4 −y.
        let rx = tx * self.inv_2arm;
        let ry = ty * self.inv_2arm;
        let rp = [-ry, rx, ry, -rx];
        let a = at_least(rx.abs(), ry.abs());

        // Largest k ≤ 1 and c ≤ c_cmd with 0 ≤ c + k·rp_i ≤ t_max. The
        // divisions only run when the demand does not fit as it is (rare):
        // they are the allocator's cost.
        let mut k: f64 = 1.0;
        if a > c_cmd || 2.0 * a > self.t_max {
            k = k.min(c_cmd / a).min(self.t_max / (2.0 * a));
        }
        if k < 1.0 {
            saturated = true;
        }
        // c_cmd is the bound: t_max − k·a is NaN for an infinite demand.
        let c = at_most(self.t_max - k * a, c_cmd);
        if c < c_cmd {
            saturated = true;
        }
        let t = [c + k * rp[0], c + k * rp[1], c + k * rp[2], c + k * rp[3]];

        // Yaw: rotors 2, 4 add drag torque +d Ω², rotors 1, 3 subtract.
        let yz = tz * self.yaw_gain;
        let y = [-yz, yz, -yz, yz];
        // The per-rotor thrusts with all of the yaw: what the rotors get
        // when it fits (the usual case). The eight bounds are tested with
        // `&` rather than `&&` (no branch per test, and no f64::min/max,
        // whose NaN rules cost several instructions each); a NaN fails them,
        // as before. The general scaling below only runs when yaw is cut.
        let full = [t[0] + y[0], t[1] + y[1], t[2] + y[2], t[3] + y[3]];
        let t_max = self.t_max;
        let inside = |v: f64| (v >= 0.0) & (v <= t_max);
        let fits = inside(full[0]) & inside(full[1]) & inside(full[2]) & inside(full[3]);
        let per_rotor = if fits {
            full
        } else {
            let (cut, yaw_cut) = self.scale_yaw(t, y);
            saturated |= yaw_cut;
            cut
        };
        let mut rotors = [0.0; 4];
        let mut thrust = 0.0;
        for i in 0..4 {
            thrust += per_rotor[i];
            rotors[i] = (per_rotor[i] * self.inv_kt).sqrt();
        }
        Allocation {
            rotors,
            thrust,
            saturated,
        }
    }

    /// The per-rotor thrusts `t` plus the largest share ky ∈ [0, 1] of the
    /// yaw increments `y` that keeps every rotor within [0, t_max] (each
    /// result clamped there as well), and whether the yaw was cut. Out of
    /// line: it only runs when the full yaw does not fit, and inlined it
    /// made the usual path keep its operands on the stack.
    #[cold]
    #[inline(never)]
    fn scale_yaw(&self, t: [f64; 4], y: [f64; 4]) -> ([f64; 4], bool) {
        let mut ky: f64 = 1.0;
        for i in 0..4 {
            if y[i] > 0.0 {
                ky = ky.min((self.t_max - t[i]) / y[i]);
            } else if y[i] < 0.0 {
                ky = ky.min(t[i] / -y[i]);
            }
        }
        let ky = ky.max(0.0);
        (
            [0, 1, 2, 3].map(|i| (t[i] + ky * y[i]).clamp(0.0, self.t_max)),
            ky < 1.0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Params;
    use nalgebra::Vector3;

    fn setup() -> (VehicleParams, Mixer) {
        let v = VehicleParams::nominal(&Params::default());
        (v, Mixer::new(&v))
    }

    #[test]
    fn unsaturated_allocation_inverts_the_plant_mixer() {
        // Given a moderate wrench, when allocated and fed to the plant's M,
        // then the same wrench comes back.
        let (v, m) = setup();
        let w = Wrench {
            thrust: 7.0,
            torque_flu: Vector3::new(0.1, -0.05, 0.02),
        };
        let a = m.allocate(&w);
        assert!(!a.saturated);
        let (u1, tau) = v.wrench(&a.rotors);
        assert!((u1 - 7.0).abs() < 1e-9);
        assert!((tau - w.torque_flu).norm() < 1e-9);
    }

    #[test]
    fn each_rotor_has_the_expected_effect() {
        // Speeding up one rotor from hover: + thrust for all; rotor 2 (+y) → +roll,
        // rotor 4 → −roll, rotor 1 (+x) → −pitch (nose down is +pitch in FLU),
        // rotor 3 → +pitch; rotors 2, 4 → +yaw, 1, 3 → −yaw.
        let (v, _) = setup();
        let h = v.hover_rotor_speed();
        let signs = [
            (0.0, -1.0, -1.0),
            (1.0, 0.0, 1.0),
            (0.0, 1.0, -1.0),
            (-1.0, 0.0, 1.0),
        ];
        for (i, s) in signs.iter().enumerate() {
            let mut w = [h; 4];
            w[i] += 10.0;
            let (u1, tau) = v.wrench(&w);
            assert!(u1 > v.wrench(&[h; 4]).0);
            assert_eq!(
                tau.x.signum() * (tau.x.abs() > 1e-12) as i32 as f64,
                s.0,
                "rotor {} roll",
                i + 1
            );
            assert_eq!(
                tau.y.signum() * (tau.y.abs() > 1e-12) as i32 as f64,
                s.1,
                "rotor {} pitch",
                i + 1
            );
            assert_eq!(tau.z.signum(), s.2, "rotor {} yaw", i + 1);
        }
    }

    #[test]
    fn collective_is_never_raised_for_torque() {
        // Low collective with a large roll demand: roll is scaled, thrust not raised.
        let (_, m) = setup();
        let w = Wrench {
            thrust: 1.0,
            torque_flu: Vector3::new(0.5, 0.0, 0.0),
        };
        let a = m.allocate(&w);
        assert!(a.saturated);
        assert!(a.thrust <= 1.0 + 1e-12, "{}", a.thrust);
        assert!(a.rotors.iter().all(|w| *w >= 0.0 && *w <= 330.0 + 1e-9));
    }

    #[test]
    fn yaw_is_cut_before_roll_pitch() {
        let (v, m) = setup();
        let w = Wrench {
            thrust: 6.0,
            torque_flu: Vector3::new(0.3, 0.0, 1.0),
        };
        let a = m.allocate(&w);
        let (_, tau) = v.wrench(&a.rotors);
        assert!(a.saturated);
        assert!((tau.x - 0.3).abs() < 1e-9, "roll kept: {}", tau.x);
        assert!(tau.z > 0.0 && tau.z < 1.0, "yaw scaled: {}", tau.z);
    }

    #[test]
    fn non_finite_input_gives_finite_rotors() {
        let (_, m) = setup();
        let a = m.allocate(&Wrench {
            thrust: f64::NAN,
            torque_flu: Vector3::new(f64::INFINITY, 0.0, f64::NAN),
        });
        assert!(a.rotors.iter().all(|w| w.is_finite()));
    }
}
