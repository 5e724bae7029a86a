//! Discrete filters, exact for a zero-order-hold input at a fixed step.
//!
//! They run in the controllers' 1 kHz tick (13 first-order stages and three
//! command filters per tick in smdo-hinf), so every coefficient that does
//! not change between ticks (1 − a, ω², 2ω) is computed once at
//! construction. Each is the same IEEE operation on the same operands as
//! the per-tick expression it replaces, so the outputs are the same bits.
//! Filters that share their coefficients (roll and pitch's command filters,
//! the three feed-forward low passes) are stored side by side as lanes of
//! one struct, which saves moving each one's fields in and out per tick.

/// First-order low pass 1/(τs + 1), discretised exactly: y ← a y + (1 − a) x,
/// a = e^(−Δt/τ) (CONTROL.md §3, rule 2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass1 {
    a: f64,
    /// 1 − a.
    b: f64,
    pub y: f64,
}

impl LowPass1 {
    pub fn new(tau: f64, dt: f64) -> Self {
        let a = (-dt / tau).exp();
        Self {
            a,
            b: 1.0 - a,
            y: 0.0,
        }
    }
    #[inline]
    pub fn update(&mut self, x: f64) -> f64 {
        self.y = self.a * self.y + self.b * x;
        self.y
    }
}

/// Two cascaded [`LowPass1`]: the SMDO's 1/(τs + 1)².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass2 {
    s1: LowPass1,
    s2: LowPass1,
}

impl LowPass2 {
    pub fn new(tau: f64, dt: f64) -> Self {
        Self {
            s1: LowPass1::new(tau, dt),
            s2: LowPass1::new(tau, dt),
        }
    }
    #[inline]
    pub fn update(&mut self, x: f64) -> f64 {
        let m = self.s1.update(x);
        self.s2.update(m)
    }
    pub fn value(&self) -> f64 {
        self.s2.y
    }
    pub fn reset(&mut self, y: f64) {
        self.s1.y = y;
        self.s2.y = y;
    }
    /// The two stage outputs (the filter's state).
    pub fn state(&self) -> [f64; 2] {
        [self.s1.y, self.s2.y]
    }
    pub fn set_state(&mut self, s: [f64; 2]) {
        self.s1.y = s[0];
        self.s2.y = s[1];
    }
}

/// [`LowPass1`] on `N` signals with the same time constant, stored side by
/// side so that one tick updates them together (the same operations per
/// lane, so the same bits as `N` separate [`LowPass1`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPassLanes<const N: usize> {
    a: f64,
    /// 1 − a.
    b: f64,
    pub y: [f64; N],
}

impl<const N: usize> LowPassLanes<N> {
    pub fn new(tau: f64, dt: f64) -> Self {
        let LowPass1 { a, b, .. } = LowPass1::new(tau, dt);
        Self { a, b, y: [0.0; N] }
    }
    #[inline]
    pub fn update(&mut self, x: [f64; N]) -> [f64; N] {
        for (y, x) in self.y.iter_mut().zip(x) {
            *y = self.a * *y + self.b * x;
        }
        self.y
    }
}

/// Second-order command filter ω²/(s² + 2ζωs + ω²) giving the filtered
/// command and its first two derivatives (CONTROL.md §4), integrated with
/// the exact discretisation of the critically damped case (ζ = 1) so it is
/// stable at any step. `N` commands with the same ω are filtered side by
/// side (roll and pitch share `CTL_CF_W_RP`), each lane with the same
/// operations, so the same bits, as a filter of its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandFilter<const N: usize> {
    /// ω², rad²/s².
    w2: f64,
    /// 2ζω with ζ = 1, rad/s.
    two_w: f64,
    /// Filtered value.
    pub x: [f64; N],
    /// First derivative.
    pub xd: [f64; N],
    /// Second derivative (from the last update).
    pub xdd: [f64; N],
    // Exact ZOH state transition of [x, xd] for ζ = 1.
    phi: [[f64; 2]; 2],
    gam: [f64; 2],
}

impl<const N: usize> CommandFilter<N> {
    pub fn new(w: f64, dt: f64) -> Self {
        let e = (-w * dt).exp();
        let phi = [
            [e * (1.0 + w * dt), e * dt],
            [-w * w * dt * e, e * (1.0 - w * dt)],
        ];
        let gam = [1.0 - e * (1.0 + w * dt), w * w * dt * e];
        Self {
            w2: w * w,
            two_w: 2.0 * w,
            x: [0.0; N],
            xd: [0.0; N],
            xdd: [0.0; N],
            phi,
            gam,
        }
    }

    /// Resets lane `k` to rest at `x`.
    pub fn reset(&mut self, k: usize, x: f64) {
        self.x[k] = x;
        self.xd[k] = 0.0;
        self.xdd[k] = 0.0;
    }

    /// Advances one step with inputs `u`.
    #[inline]
    pub fn update(&mut self, u: [f64; N]) {
        for (k, u) in u.into_iter().enumerate() {
            let x = self.phi[0][0] * self.x[k] + self.phi[0][1] * self.xd[k] + self.gam[0] * u;
            let xd = self.phi[1][0] * self.x[k] + self.phi[1][1] * self.xd[k] + self.gam[1] * u;
            self.x[k] = x;
            self.xd[k] = xd;
            self.xdd[k] = self.w2 * (u - x) - self.two_w * xd;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lowpass2_steps_to_input() {
        let mut f = LowPass2::new(0.01, 0.001);
        for _ in 0..200 {
            f.update(3.0);
        }
        assert!((f.value() - 3.0).abs() < 1e-6);
    }

    #[test]
    fn command_filter_matches_continuous_step_response() {
        // Critically damped: x(t) = 1 − (1 + ωt) e^(−ωt).
        let (w, dt) = (20.0, 0.001);
        let mut f = CommandFilter::<1>::new(w, dt);
        for _ in 0..100 {
            f.update([1.0]);
        }
        let t: f64 = 0.1;
        let exact = 1.0 - (1.0 + w * t) * (-w * t).exp();
        let exact_d = w * w * t * (-w * t).exp();
        assert!((f.x[0] - exact).abs() < 1e-12, "{} vs {}", f.x[0], exact);
        assert!((f.xd[0] - exact_d).abs() < 1e-9);
    }
}
