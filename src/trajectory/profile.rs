//! One-dimensional motion profiles with continuous acceleration: the
//! building blocks of every reference the mission executor produces.
//!
//! - [`SCurve`]: rest-to-rest move over a distance with velocity,
//!   acceleration and jerk limits (the seven-phase jerk-limited profile:
//!   jerk up, constant acceleration, jerk down, cruise, and the mirror
//!   image), so position, velocity and acceleration are continuous and the
//!   SMDO's ẍ_c feed-forward never steps.
//! - [`smootherstep`]: the quintic 6x⁵ − 15x⁴ + 10x³ with zero first and
//!   second derivatives at both ends, used for rate ramps (circle entry,
//!   pause and resume).
//!
//! Units are whatever the caller uses (m or rad); time in seconds.

/// Quintic ramp 0 → 1 on x ∈ [0, 1] (clamped outside): value, first and
/// second derivative with respect to x.
pub fn smootherstep(x: f64) -> (f64, f64, f64) {
    if x <= 0.0 {
        return (0.0, 0.0, 0.0);
    }
    if x >= 1.0 {
        return (1.0, 0.0, 0.0);
    }
    let x2 = x * x;
    let x3 = x2 * x;
    (
        x3 * (10.0 + x * (-15.0 + 6.0 * x)),
        30.0 * x2 * (1.0 - x) * (1.0 - x),
        60.0 * x * (1.0 - x) * (1.0 - 2.0 * x),
    )
}

/// ∫₀ˣ smootherstep = x⁶ − 3x⁵ + 2.5x⁴ (0.5 at x = 1), clamped so that the
/// integral keeps growing linearly past 1.
pub fn smootherstep_integral(x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 0.5 + (x - 1.0);
    }
    let x4 = x * x * x * x;
    x4 * (2.5 + x * (-3.0 + x))
}

/// Largest |d smootherstep / dx| (at x = 1/2): 15/8.
pub const SMOOTHERSTEP_MAX_SLOPE: f64 = 15.0 / 8.0;

/// A rest-to-rest jerk-limited move of length `dist` ≥ 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SCurve {
    dist: f64,
    /// Cruise speed actually reached (≤ the limit for short moves).
    v: f64,
    /// Jerk.
    j: f64,
    /// Jerk-phase duration.
    tj: f64,
    /// Constant-acceleration duration.
    ta: f64,
    /// Cruise duration.
    tv: f64,
}

impl SCurve {
    /// Plans a move of `dist` with limits `v_max`, `a_max`, `j_max` (all
    /// positive; non-positive or non-finite limits fall back to tiny safe
    /// values rather than panicking).
    pub fn new(dist: f64, v_max: f64, a_max: f64, j_max: f64) -> Self {
        let dist = if dist.is_finite() { dist.max(0.0) } else { 0.0 };
        let pos = |x: f64| if x.is_finite() && x > 0.0 { x } else { 1e-3 };
        let (v_max, a_max, j) = (pos(v_max), pos(a_max), pos(j_max));
        // Acceleration phase from rest to speed v: (tj, ta, duration).
        let phase = |v: f64| {
            let tj = (a_max / j).min((v / j).sqrt());
            let ta = (v / (j * tj) - tj).max(0.0);
            (tj, ta, 2.0 * tj + ta)
        };
        let (tj, ta, t1) = phase(v_max);
        // The velocity profile of a phase is point-symmetric about its middle,
        // so it covers v·t1/2; two of them must fit in the distance.
        if v_max * t1 <= dist {
            return Self {
                dist,
                v: v_max,
                j,
                tj,
                ta,
                tv: (dist - v_max * t1) / v_max,
            };
        }
        // Too short to reach v_max: find the peak speed whose two phases
        // cover exactly the distance (monotonic in v, so bisect).
        let (mut lo, mut hi) = (0.0, v_max);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if mid * phase(mid).2 > dist {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let v = lo;
        let (tj, ta, _) = phase(v);
        Self {
            dist,
            v,
            j,
            tj,
            ta,
            tv: 0.0,
        }
    }

    /// Total duration, s.
    pub fn duration(&self) -> f64 {
        2.0 * (2.0 * self.tj + self.ta) + self.tv
    }

    pub fn distance(&self) -> f64 {
        self.dist
    }

    /// Peak speed of the move.
    pub fn peak_speed(&self) -> f64 {
        self.v
    }

    /// (s, v, a) of the acceleration phase at time τ ∈ [0, t1].
    fn accel_phase(&self, tau: f64) -> (f64, f64, f64) {
        let (j, tj, ta, v) = (self.j, self.tj, self.ta, self.v);
        let t1 = 2.0 * tj + ta;
        let tau = tau.clamp(0.0, t1);
        if tau <= tj {
            (j * tau.powi(3) / 6.0, j * tau * tau / 2.0, j * tau)
        } else if tau <= tj + ta {
            let ap = j * tj;
            let (s1, v1) = (j * tj.powi(3) / 6.0, j * tj * tj / 2.0);
            let d = tau - tj;
            (s1 + v1 * d + ap * d * d / 2.0, v1 + ap * d, ap)
        } else {
            let u = t1 - tau;
            (
                v * t1 / 2.0 - (v * u - j * u.powi(3) / 6.0),
                v - j * u * u / 2.0,
                j * u,
            )
        }
    }

    /// (position, velocity, acceleration) at time `t` from the start;
    /// before 0 at rest at 0, after the end at rest at `dist`.
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        let t1 = 2.0 * self.tj + self.ta;
        let total = self.duration();
        if self.dist <= 0.0 || t <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        if t >= total {
            return (self.dist, 0.0, 0.0);
        }
        if t <= t1 {
            self.accel_phase(t)
        } else if t <= t1 + self.tv {
            (self.v * t1 / 2.0 + self.v * (t - t1), self.v, 0.0)
        } else {
            let (s, v, a) = self.accel_phase(total - t);
            (self.dist - s, v, -a)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_profile(p: &SCurve, v: f64, a: f64, j: f64) {
        let dt = 1e-3;
        let n = (p.duration() / dt).ceil() as usize + 10;
        let mut prev = p.eval(0.0);
        for k in 1..=n {
            let cur = p.eval(k as f64 * dt);
            assert!(
                cur.1 <= v * (1.0 + 1e-9) + 1e-12 && cur.1 >= -1e-12,
                "v {cur:?}"
            );
            assert!(cur.2.abs() <= a * (1.0 + 1e-9) + 1e-12, "a {cur:?}");
            // Continuity: steps bounded by the limits times dt.
            assert!((cur.0 - prev.0).abs() <= v * dt * 1.0001 + 1e-12);
            assert!((cur.1 - prev.1).abs() <= a * dt * 1.0001 + 1e-12);
            assert!((cur.2 - prev.2).abs() <= j * dt * 1.0001 + 1e-12);
            prev = cur;
        }
        assert!((prev.0 - p.distance()).abs() < 1e-9);
        assert_eq!((prev.1, prev.2), (0.0, 0.0));
    }

    #[test]
    fn long_move_reaches_cruise_and_respects_limits() {
        let p = SCurve::new(20.0, 2.0, 1.5, 4.0);
        assert!((p.peak_speed() - 2.0).abs() < 1e-12);
        check_profile(&p, 2.0, 1.5, 4.0);
        // Half-way by symmetry.
        assert!((p.eval(p.duration() / 2.0).0 - 10.0).abs() < 1e-9);
    }

    #[test]
    fn short_moves_lower_the_peak_speed() {
        for d in [1e-4, 0.01, 0.3, 1.0, 2.5] {
            let p = SCurve::new(d, 2.0, 1.5, 4.0);
            assert!(p.peak_speed() < 2.0);
            check_profile(&p, 2.0, 1.5, 4.0);
        }
    }

    #[test]
    fn zero_and_bad_inputs_stay_at_rest() {
        for p in [
            SCurve::new(0.0, 1.0, 1.0, 1.0),
            SCurve::new(f64::NAN, 1.0, 1.0, 1.0),
        ] {
            assert_eq!(p.eval(1.0), (0.0, 0.0, 0.0));
        }
        let p = SCurve::new(1.0, 0.0, f64::NAN, -1.0);
        assert!(p.duration().is_finite());
    }

    #[test]
    fn smootherstep_integral_matches_numeric() {
        let n = 10_000;
        let mut acc = 0.0;
        for k in 0..n {
            acc += smootherstep((k as f64 + 0.5) / n as f64).0 / n as f64;
        }
        assert!((acc - smootherstep_integral(1.0)).abs() < 1e-8);
        assert!((smootherstep(0.5).1 - SMOOTHERSTEP_MAX_SLOPE).abs() < 1e-12);
    }
}
