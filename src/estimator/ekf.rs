//! Error-state extended Kalman filter core: nominal navigation state,
//! 15-state error covariance, IMU-driven prediction on accumulated delta
//! angle / delta velocity, and scalar measurement updates with innovation
//! gating.
//!
//! Nominal state x = (p, v, q, b_g, b_a): position and velocity in world
//! ENU (m, m/s), attitude q body FLU → world ENU, gyro bias (rad/s) and
//! accelerometer bias (m/s²). Error state δx = (δp, δv, δθ, δb_g, δb_a) with
//! the attitude error in the **world** frame, `R_true = exp([δθ]×) R̂`, so δθ_z is
//! the heading error.
//!
//! Prediction over one EKF interval Δt with body-frame increments Δθ, Δv
//! (Δv expressed in the body frame at the start of the interval):
//!
//! ```text
//! Δθ' = Δθ − b_g Δt,   Δv' = Δv − b_a Δt,   Δv_w = R̂ Δv'
//! v⁺ = v + Δv_w + g Δt,  p⁺ = p + v Δt + ½ (Δv_w + g Δt) Δt,  q⁺ = q ⊗ exp(Δθ')
//! F = I + [δp: I Δt (δv), −½Δt[Δv_w]× (δθ), −½Δt² R̂ (δb_a);
//!          δv: −[Δv_w]× (δθ), −R̂ Δt (δb_a);  δθ: −R̂⁺ J_r(Δθ') Δt (δb_g)]
//! P⁺ = F P Fᵀ + Q,  Q = diag(σ_p² Δt, σ_a² Δt, σ_g² Δt, σ_bg² Δt, σ_ba² Δt)
//! ```
//!
//! F is sparse (identity plus five 3×3 blocks and the GPS error's 2×2
//! lag), so F P Fᵀ is computed in place: F on each column of P, then on
//! rows 0..9 of the result (the only rows whose upper-triangle entries F
//! still changes) and the GPS error's two column pairs; the lower triangle
//! is mirrored from the upper one. About a tenth of the work of two dense
//! 19×19 products.

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector2, Vector3};

/// Number of error states: the 15 navigation states and the 4 of the GPS's
/// horizontal slow error (the error and the Gauss–Markov process that
/// drives it, east and north).
pub const N: usize = 19;
/// Number of navigation error states (those of [`NavState`]).
pub const NAV: usize = 15;
/// Error covariance.
pub type Cov = SMatrix<f64, N, N>;
/// Error-state vector.
pub type ErrVec = SVector<f64, N>;

/// Offsets of the error-state blocks.
pub const IP: usize = 0;
pub const IV: usize = 3;
pub const ITH: usize = 6;
pub const IBG: usize = 9;
pub const IBA: usize = 12;
/// GPS horizontal slow position error, east and north, m: a first-order
/// lag (time constant τ_s) of `IGG`.
pub const IGB: usize = 15;
/// The Gauss–Markov process (correlation time τ) behind it, m.
pub const IGG: usize = 17;

/// Gravity in world ENU, m/s² (same magnitude as the plant's).
pub fn gravity_enu() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -crate::model::G)
}

/// Nominal navigation state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavState {
    /// Position, world ENU, m.
    pub pos: Vector3<f64>,
    /// Velocity, world ENU, m/s.
    pub vel: Vector3<f64>,
    /// Attitude, body FLU → world ENU.
    pub q: UnitQuaternion<f64>,
    /// Gyro bias, body FLU, rad/s.
    pub bg: Vector3<f64>,
    /// Accelerometer bias, body FLU, m/s².
    pub ba: Vector3<f64>,
}

/// The non-identity blocks of F for one prediction.
#[derive(Debug, Clone, Copy)]
struct Blocks {
    dt: f64,
    /// Δv_w: ∂δv/∂δθ = −[Δv_w]×, applied as a cross product.
    dvw: Vector3<f64>,
    /// ∂δv/∂δb_a = −R̂ Δt.
    v_ba: Matrix3<f64>,
    /// ∂δθ/∂δb_g = −R̂⁺ J_r Δt.
    th_bg: Matrix3<f64>,
    /// The GPS slow error's step: b ← a_s b + (1 − a_s) g, g ← a g.
    a_s: f64,
    a: f64,
}

/// Right Jacobian of SO(3), J_r(φ) = I − (1−cos θ)/θ² [φ]× + (θ−sin θ)/θ³ [φ]×².
fn right_jacobian(phi: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = phi.norm_squared();
    let k = phi.cross_matrix();
    let (a, b) = if th2 < 1e-2 {
        // Series (the closed form loses all digits for tiny angles): below
        // 0.1 rad, every normal EKF step, the next terms θ⁴/720 and θ⁴/5040
        // are below 2e-7 of the leading ones, and no sin/cos is spent.
        (0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0)
    } else {
        let th = th2.sqrt();
        ((1.0 - th.cos()) / th2, (th - th.sin()) / (th2 * th))
    };
    Matrix3::identity() - k * a + k * k * b
}

impl NavState {
    /// Nominal prediction over `dt` with increments `dtheta` (rad) and
    /// `dvel` (m/s, body frame at the start of the interval).
    pub fn predict(&self, dtheta: &Vector3<f64>, dvel: &Vector3<f64>, dt: f64) -> NavState {
        self.predict_with_blocks(dtheta, dvel, dt).0
    }

    fn predict_with_blocks(
        &self,
        dtheta: &Vector3<f64>,
        dvel: &Vector3<f64>,
        dt: f64,
    ) -> (NavState, Blocks) {
        let dth = dtheta - self.bg * dt;
        let dv = dvel - self.ba * dt;
        let r0 = self.q.to_rotation_matrix().into_inner();
        let dvw = r0 * dv;
        let gdt = gravity_enu() * dt;
        let q1 = self.q * UnitQuaternion::from_scaled_axis(dth);
        let next = NavState {
            pos: self.pos + self.vel * dt + (dvw + gdt) * (0.5 * dt),
            vel: self.vel + dvw + gdt,
            q: q1,
            bg: self.bg,
            ba: self.ba,
        };
        let r1 = q1.to_rotation_matrix().into_inner();
        let blocks = Blocks {
            dt,
            dvw,
            v_ba: -r0 * dt,
            th_bg: -(r1 * right_jacobian(&dth)) * dt,
            a_s: 1.0,
            a: 1.0,
        };
        (next, blocks)
    }

    /// x ⊕ δx.
    pub fn inject(&self, dx: &ErrVec) -> NavState {
        let dth: Vector3<f64> = dx.fixed_rows::<3>(ITH).into();
        NavState {
            pos: self.pos + dx.fixed_rows::<3>(IP),
            vel: self.vel + dx.fixed_rows::<3>(IV),
            q: UnitQuaternion::from_scaled_axis(dth) * self.q,
            bg: self.bg + dx.fixed_rows::<3>(IBG),
            ba: self.ba + dx.fixed_rows::<3>(IBA),
        }
    }

    /// self ⊖ other: the error state that takes `other` to `self`.
    pub fn minus(&self, other: &NavState) -> ErrVec {
        let mut d = ErrVec::zeros();
        d.fixed_rows_mut::<3>(IP).copy_from(&(self.pos - other.pos));
        d.fixed_rows_mut::<3>(IV).copy_from(&(self.vel - other.vel));
        d.fixed_rows_mut::<3>(ITH)
            .copy_from(&(self.q * other.q.inverse()).scaled_axis());
        d.fixed_rows_mut::<3>(IBG).copy_from(&(self.bg - other.bg));
        d.fixed_rows_mut::<3>(IBA).copy_from(&(self.ba - other.ba));
        d
    }
}

impl Blocks {
    /// x ← F x for one error-state vector (a column of P, or a row of F P
    /// read as a column): F is the identity but for the blocks, so this is
    /// three 3-vector updates and the GPS error's mix, all of fixed size and
    /// inlined (the block products on 3×19 views of P went through
    /// nalgebra's generic, out-of-line gemm: two thirds of the predict).
    #[inline(always)]
    fn apply(&self, x: &mut [f64]) {
        let dt = self.dt;
        let at = |i: usize| Vector3::new(x[i], x[i + 1], x[i + 2]);
        let (p, v, th) = (at(IP), at(IV), at(ITH));
        // −[Δv_w]× δθ = δθ × Δv_w.
        let w = th.cross(&self.dvw) + self.v_ba * at(IBA);
        let th = th + self.th_bg * at(IBG);
        let p = p + v * dt + w * (0.5 * dt);
        let v = v + w;
        for k in 0..3 {
            x[IP + k] = p[k];
            x[IV + k] = v[k];
            x[ITH + k] = th[k];
        }
        if x.len() > IGG + 1 {
            for k in 0..2 {
                x[IGB + k] = self.a_s * x[IGB + k] + (1.0 - self.a_s) * x[IGG + k];
                x[IGG + k] *= self.a;
            }
        }
    }

    /// P ← F P Fᵀ (upper triangle and the block rows it mirrors from; the
    /// caller mirrors the lower triangle from the upper one).
    ///
    /// F P is F on every column of P. Then row i of (F P) Fᵀ is F on row i of
    /// F P, and F changes only the entries of δp, δv, δθ (0..9) and of the
    /// GPS error (15..19): rows 0..9 need the navigation part in full (their
    /// entries 0..9 form the only block of the upper triangle that F P
    /// does not already hold), and the GPS part is a mix of two columns of
    /// F P, contiguous in memory, over all rows.
    fn propagate(&self, m: &mut Cov) {
        let s = m.as_mut_slice();
        for col in s.chunks_exact_mut(N) {
            self.apply(col);
        }
        for i in 0..IBG {
            // Row i of F P, navigation entries (the GPS ones are mixed below).
            let mut row = [0.0; NAV];
            for (j, r) in row.iter_mut().enumerate() {
                *r = s[i + j * N];
            }
            self.apply(&mut row);
            for (j, r) in row.iter().enumerate().take(IBG) {
                s[i + j * N] = *r;
            }
        }
        let (a_s, a) = (self.a_s, self.a);
        let (head, gg) = s.split_at_mut(IGG * N);
        let gb = &mut head[IGB * N..];
        for (b, g) in gb.iter_mut().zip(gg.iter_mut()) {
            *b = a_s * *b + (1.0 - a_s) * *g;
            *g *= a;
        }
    }

    /// The dense F (for tests and diagnostics).
    fn dense(&self) -> Cov {
        let mut f = Cov::identity();
        for col in f.as_mut_slice().chunks_exact_mut(N) {
            self.apply(col);
        }
        f
    }
}

/// Dense state-transition matrix of one prediction (the Jacobian of
/// x⁺ ⊖ x̂⁺ with respect to x ⊖ x̂).
pub fn transition(x: &NavState, dtheta: &Vector3<f64>, dvel: &Vector3<f64>, dt: f64) -> Cov {
    x.predict_with_blocks(dtheta, dvel, dt).1.dense()
}

/// Continuous-time noise densities of the filter's process model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessNoise {
    /// Gyro white noise, rad/s/√Hz.
    pub gyro: f64,
    /// Accelerometer white noise, m/s²/√Hz.
    pub accel: f64,
    /// Gyro bias random walk, rad/s/√s.
    pub gyro_bias: f64,
    /// Accelerometer bias random walk, m/s²/√s.
    pub accel_bias: f64,
    /// Position random walk, horizontal and vertical, m/√s: not motion, but
    /// the slow wander of a position reference that is not a state of its
    /// own (the baro drift) and that the filter's position follows.
    pub pos_h: f64,
    pub pos_v: f64,
    /// The GPS's slow horizontal error b, per axis a Gauss–Markov process
    /// g (correlation time τ) behind a first-order lag (τ_s), as the
    /// receiver model makes it: stationary 1σ of b (m), τ and τ_s (s).
    /// Over one step, with a = exp(−Δt/τ) and a_s = exp(−Δt/τ_s):
    /// b⁺ = a_s b + (1 − a_s) g, g⁺ = a g + w, Var w = (1 − a²) σ_g²,
    /// σ_g² = σ_b² (τ + τ_s)/τ (the lag's variance loss, undone).
    pub gps_bias_sigma: f64,
    pub gps_bias_tau_s: f64,
    pub gps_bias_smooth_s: f64,
}

impl ProcessNoise {
    /// Stationary variance of the slow error's driving process g, m².
    fn gps_drive_var(&self) -> f64 {
        let (t, ts) = (self.gps_bias_tau_s, self.gps_bias_smooth_s.max(0.0));
        self.gps_bias_sigma.powi(2) * (t + ts) / t
    }

    /// (a_s, a) of one step of `dt`.
    fn gps_decay(&self, dt: f64) -> (f64, f64) {
        let ts = self.gps_bias_smooth_s;
        let a_s = if ts > 0.0 { (-dt / ts).exp() } else { 0.0 };
        (a_s, (-dt / self.gps_bias_tau_s).exp())
    }
}

/// Result of one gated measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gated {
    /// Innovation test ratio y² / (gate² S): above 1 means rejected.
    pub test_ratio: f64,
    pub accepted: bool,
}

/// Filter state and covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf {
    pub x: NavState,
    /// Estimate of the GPS's slow horizontal error (east, north), m: a fix
    /// measures pos.xy + gps_bias + white noise.
    pub gps_bias: Vector2<f64>,
    /// Estimate of the Gauss–Markov process behind it, m.
    pub gps_drive: Vector2<f64>,
    pub p: Cov,
    pub noise: ProcessNoise,
    /// The last step's GPS decay factors with what they were computed from
    /// (Δt, τ_s, τ): the interval is the same 10 ms in nearly every
    /// predict, and the two `exp` calls cost about a tenth of one.
    decay: Option<([f64; 3], (f64, f64))>,
}

impl Ekf {
    pub fn new(x: NavState, p: Cov, noise: ProcessNoise) -> Self {
        Self {
            x,
            gps_bias: Vector2::zeros(),
            gps_drive: Vector2::zeros(),
            p,
            noise,
            decay: None,
        }
    }

    /// [`ProcessNoise::gps_decay`], recomputed only when its inputs change
    /// (the same bits either way).
    fn gps_decay(&mut self, dt: f64) -> (f64, f64) {
        let n = &self.noise;
        let key = [dt, n.gps_bias_smooth_s, n.gps_bias_tau_s];
        match self.decay {
            Some((k, d)) if k == key => d,
            _ => {
                let d = n.gps_decay(dt);
                self.decay = Some((key, d));
                d
            }
        }
    }

    /// x ⊕ δx over all the error states.
    fn correct(&mut self, dx: &ErrVec) {
        self.x = self.x.inject(dx);
        self.gps_bias += dx.fixed_rows::<2>(IGB);
        self.gps_drive += dx.fixed_rows::<2>(IGG);
    }

    /// Propagates state and covariance over one EKF interval.
    pub fn predict(&mut self, dtheta: &Vector3<f64>, dvel: &Vector3<f64>, dt: f64) {
        let (next, mut f) = self.x.predict_with_blocks(dtheta, dvel, dt);
        self.x = next;
        // The GPS error's lag and decay are rows of F of their own.
        let (a_s, a) = self.gps_decay(dt);
        let n = &self.noise;
        (f.a_s, f.a) = (a_s, a);
        self.gps_bias = self.gps_bias * a_s + self.gps_drive * (1.0 - a_s);
        self.gps_drive *= a;
        // F P Fᵀ without forming F: F is the identity but for a few blocks.
        let p = &mut self.p;
        f.propagate(p);
        // Rounding (and the fusions since the last step) leave P slightly
        // asymmetric; mirroring once per step keeps that from growing.
        p.fill_lower_triangle_with_upper_triangle();
        let qg = (1.0 - a * a) * n.gps_drive_var();
        p[(IGG, IGG)] += qg;
        p[(IGG + 1, IGG + 1)] += qg;
        p[(IP, IP)] += n.pos_h * n.pos_h * dt;
        p[(IP + 1, IP + 1)] += n.pos_h * n.pos_h * dt;
        p[(IP + 2, IP + 2)] += n.pos_v * n.pos_v * dt;
        for (i0, q) in [
            (IV, n.accel * n.accel * dt),
            (ITH, n.gyro * n.gyro * dt),
            (IBG, n.gyro_bias * n.gyro_bias * dt),
            (IBA, n.accel_bias * n.accel_bias * dt),
        ] {
            for i in i0..i0 + 3 {
                p[(i, i)] += q;
            }
        }
    }

    /// Innovation variance of a measurement of error state `i` with noise variance `r`.
    pub fn innovation_var(&self, i: usize, r: f64) -> f64 {
        self.p[(i, i)] + r
    }

    /// Test ratio y² / (gate² S) of innovation `y` on state `i`.
    pub fn test_ratio(&self, i: usize, y: f64, r: f64, gate: f64) -> f64 {
        y * y / (gate * gate * self.innovation_var(i, r))
    }

    /// Fuses a direct measurement of error state `i` (H = e_iᵀ) with
    /// innovation `y` and noise variance `r` (no gating: callers gate whole
    /// vector measurements first).
    pub fn fuse(&mut self, i: usize, y: f64, r: f64) {
        let s = self.innovation_var(i, r);
        let pc: ErrVec = self.p.column(i).into();
        let k = pc / s;
        self.correct(&(k * y));
        // P − K H P, with H P = row i of P (= column i, P symmetric), as a
        // rank-one update in place.
        self.p.ger(-1.0, &k, &pc, 1.0);
    }

    /// Gated fusion of a scalar measurement with Jacobian row `h`
    /// (y ≈ h·δx + noise of variance `r`).
    pub fn fuse_row_gated(&mut self, h: &ErrVec, y: f64, r: f64, gate: f64) -> Gated {
        let ph = self.p_h(h);
        let s = h.dot(&ph) + r;
        let test_ratio = y * y / (gate * gate * s);
        let accepted = test_ratio <= 1.0;
        if accepted {
            let k = ph / s;
            self.correct(&(k * y));
            self.p.ger(-1.0, &k, &ph, 1.0);
        }
        Gated {
            test_ratio,
            accepted,
        }
    }

    /// Gated scalar fusion.
    pub fn fuse_gated(&mut self, i: usize, y: f64, r: f64, gate: f64) -> Gated {
        let test_ratio = self.test_ratio(i, y, r, gate);
        let accepted = test_ratio <= 1.0;
        if accepted {
            self.fuse(i, y, r);
        }
        Gated {
            test_ratio,
            accepted,
        }
    }

    /// Resets the 3 error states at `i0` to `value` variances, clearing their
    /// correlations (used when a state is re-initialised from a measurement).
    pub fn reset_block(&mut self, i0: usize, var: Vector3<f64>) {
        for i in i0..i0 + 3 {
            self.clear(i);
            self.p[(i, i)] = var[i - i0];
        }
    }

    fn clear(&mut self, i: usize) {
        self.p.row_mut(i).fill(0.0);
        self.p.column_mut(i).fill(0.0);
    }

    /// Fuses a scalar measurement with Jacobian row `h` without gating.
    pub fn fuse_row(&mut self, h: &ErrVec, y: f64, r: f64) {
        let ph = self.p_h(h);
        let k = ph / (h.dot(&ph) + r);
        self.correct(&(k * y));
        self.p.ger(-1.0, &k, &ph, 1.0);
    }

    /// Innovation variance of a measurement with Jacobian row `h`.
    pub fn innovation_var_row(&self, h: &ErrVec, r: f64) -> f64 {
        h.dot(&self.p_h(h)) + r
    }

    /// P h for a Jacobian row with a few non-zero entries (two or three in
    /// every measurement here): a sum of those columns of P instead of the
    /// full 19 × 19 product.
    fn p_h(&self, h: &ErrVec) -> ErrVec {
        let mut ph = ErrVec::zeros();
        for (i, &hi) in h.iter().enumerate() {
            if hi != 0.0 {
                ph.axpy(hi, &self.p.column(i), 1.0);
            }
        }
        ph
    }

    /// Re-initialises horizontal position from a fix `z` (white noise
    /// variance `r`): the fix is position plus the slow error, so the
    /// position takes the fix and the slow error its stationary prior
    /// (zero mean; Var b = Cov(b, g) = σ_b², Var g = σ_g²), and position is
    /// anti-correlated with both (δp = −δb − w).
    pub fn reset_horizontal_to_fix(&mut self, z: &Vector2<f64>, r: f64) {
        let sb2 = self.noise.gps_bias_sigma.powi(2);
        let sg2 = self.noise.gps_drive_var();
        self.x.pos.x = z.x;
        self.x.pos.y = z.y;
        self.gps_bias = Vector2::zeros();
        self.gps_drive = Vector2::zeros();
        for i in 0..2 {
            let (ip, ib, ig) = (IP + i, IGB + i, IGG + i);
            for k in [ip, ib, ig] {
                self.clear(k);
            }
            let m = [
                (ip, ip, sb2 + r),
                (ib, ib, sb2),
                (ig, ig, sg2),
                (ip, ib, -sb2),
                (ip, ig, -sb2),
                (ib, ig, sb2),
            ];
            for (j, k, v) in m {
                self.p[(j, k)] = v;
                self.p[(k, j)] = v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_state() -> NavState {
        NavState {
            pos: Vector3::new(1.0, -2.0, 5.0),
            vel: Vector3::new(0.4, 0.3, -0.2),
            q: UnitQuaternion::from_euler_angles(0.2, -0.15, 1.1),
            bg: Vector3::new(0.01, -0.02, 0.005),
            ba: Vector3::new(0.05, -0.03, 0.08),
        }
    }

    #[test]
    fn transition_matches_finite_differences() {
        // Given a tilted, moving state and one 10 ms interval of fast motion.
        let x = sample_state();
        let dt = 0.01;
        let dth = Vector3::new(0.8, -0.5, 1.2) * dt;
        let dv = Vector3::new(1.5, -0.7, 9.81) * dt;
        let f = transition(&x, &dth, &dv, dt);
        let x1 = x.predict(&dth, &dv, dt);
        // When each error state is perturbed by ±ε (central differences).
        let eps = 1e-6;
        let mut fd = Cov::zeros();
        for j in 0..NAV {
            let mut d = ErrVec::zeros();
            d[j] = eps;
            let plus = x.inject(&d).predict(&dth, &dv, dt).minus(&x1);
            let minus = x.inject(&(-d)).predict(&dth, &dv, dt).minus(&x1);
            fd.set_column(j, &((plus - minus) / (2.0 * eps)));
        }
        // Then the analytic F agrees to the differencing error (the GPS
        // error's rows are not the navigation state's: see the decay test).
        let err = (f - fd).fixed_view::<NAV, NAV>(0, 0).amax();
        assert!(err < 1e-7, "max |F − F_fd| = {err}\n{f}\n{fd}");
        // And it is not trivially the identity.
        assert!((f - Cov::identity()).amax() > 1e-3);
    }

    #[test]
    fn sparse_propagation_equals_dense() {
        let x = sample_state();
        let dt = 0.01;
        let dth = Vector3::new(0.3, 0.1, -0.2) * dt;
        let dv = Vector3::new(0.2, 0.1, 9.7) * dt;
        let noise = ProcessNoise {
            gyro: 1e-3,
            accel: 1e-2,
            gyro_bias: 1e-4,
            accel_bias: 1e-3,
            pos_h: 0.2,
            pos_v: 0.05,
            gps_bias_sigma: 1.2,
            gps_bias_tau_s: 60.0,
            gps_bias_smooth_s: 10.0,
        };
        // A full, symmetric, positive-definite P.
        let a = Cov::from_fn(|i, j| {
            ((i * 7 + j * 3) % 11) as f64 * 0.01 + if i == j { 1.0 } else { 0.0 }
        });
        let p0 = a * a.transpose();
        let mut ekf = Ekf::new(x, p0, noise);
        ekf.predict(&dth, &dv, dt);
        let mut f = transition(&x, &dth, &dv, dt);
        let (a_s, a) = noise.gps_decay(dt);
        for i in 0..2 {
            f[(IGB + i, IGB + i)] = a_s;
            f[(IGB + i, IGG + i)] = 1.0 - a_s;
            f[(IGG + i, IGG + i)] = a;
        }
        let mut dense = f * p0 * f.transpose();
        for i in 0..N {
            let q = match i {
                0 | 1 => noise.pos_h.powi(2),
                2 => noise.pos_v.powi(2),
                IV..=5 => noise.accel.powi(2),
                ITH..=8 => noise.gyro.powi(2),
                IBG..=11 => noise.gyro_bias.powi(2),
                IBA..=14 => noise.accel_bias.powi(2),
                IGB..=16 => 0.0,
                // (1 − a²) σ_g², per unit of the dt below.
                _ => (1.0 - a * a) * noise.gps_drive_var() / dt,
            };
            dense[(i, i)] += q * dt;
        }
        assert!((ekf.p - dense).amax() < 1e-12);
    }

    #[test]
    fn in_place_propagation_is_the_dense_product_with_the_gps_rows() {
        // Given a full symmetric P and one interval's F, GPS decay included.
        let x = sample_state();
        let dt = 0.01;
        let (_, mut f) = x.predict_with_blocks(
            &(Vector3::new(0.8, -0.5, 1.2) * dt),
            &(Vector3::new(1.5, -0.7, 9.81) * dt),
            dt,
        );
        (f.a_s, f.a) = (0.9, 0.99);
        let a = Cov::from_fn(|i, j| ((i * 5 + j * 11) % 13) as f64 * 0.01 + (i == j) as u8 as f64);
        let p = a * a.transpose();
        let fd = f.dense();
        // The dense F carries the GPS rows.
        assert_eq!(fd[(IGB, IGB)], 0.9);
        assert!((fd[(IGB, IGG)] - 0.1).abs() < 1e-15);
        assert_eq!(fd[(IGG + 1, IGG + 1)], 0.99);
        // When it is propagated in place and mirrored.
        let mut m = p;
        f.propagate(&mut m);
        m.fill_lower_triangle_with_upper_triangle();
        // Then it is F P Fᵀ to rounding.
        let want = fd * p * fd.transpose();
        assert!((m - want).amax() < 1e-13, "{}", (m - want).amax());
    }

    #[test]
    fn inject_and_minus_are_inverse() {
        let x = sample_state();
        let d = ErrVec::from_fn(|i, _| {
            if i < NAV {
                0.01 * (i as f64 - 7.0)
            } else {
                0.0
            }
        });
        let back = x.inject(&d).minus(&x);
        assert!((back - d).amax() < 1e-12);
    }

    #[test]
    fn gate_rejects_and_fusion_shrinks_variance() {
        let noise = ProcessNoise {
            gyro: 0.0,
            accel: 0.0,
            gyro_bias: 0.0,
            accel_bias: 0.0,
            pos_h: 0.0,
            pos_v: 0.0,
            gps_bias_sigma: 1.0,
            gps_bias_tau_s: 60.0,
            gps_bias_smooth_s: 10.0,
        };
        let mut ekf = Ekf::new(sample_state(), Cov::identity(), noise);
        // S = 1 + 1 = 2; a 5σ gate passes |y| ≤ 5 √2.
        let out = ekf.fuse_gated(IP, 7.5, 1.0, 5.0);
        assert!(!out.accepted && out.test_ratio > 1.0);
        assert_eq!(ekf.x, sample_state());
        let ok = ekf.fuse_gated(IP, 1.0, 1.0, 5.0);
        assert!(ok.accepted);
        assert!((ekf.p[(IP, IP)] - 0.5).abs() < 1e-12);
        assert!((ekf.x.pos.x - 1.5).abs() < 1e-12);
    }
}
