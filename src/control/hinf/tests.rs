use super::*;
use rand::{Rng, SeedableRng};

fn design(order: f64) -> TaylorDesign {
    let mut p = Params::default();
    p.set("HINF_ORDER", order).unwrap();
    TaylorDesign::new(&p, &VehicleParams::nominal(&p)).unwrap()
}

fn random_x(rng: &mut rand::rngs::SmallRng, scale: f64) -> [f64; NX] {
    let mut x = [0.0; NX];
    for v in x.iter_mut() {
        *v = scale * rng.random_range(-1.0..1.0);
    }
    x
}

#[test]
fn riccati_solution_satisfies_the_are() {
    // Given the OS4 rotational problem, the sign-method P satisfies the H∞
    // ARE to 1e-9 relative residual and is the stabilising solution.
    let d = design(4.0);
    let r = riccati::are_residual(&d.problem.a, &d.problem.g0, &d.problem.q(), &d.are.p);
    assert!(r <= 1e-9, "relative residual {r:e}");
    assert!(d.are.max_real_eig < 0.0);
    assert!((&d.are.p - d.are.p.transpose()).norm() < 1e-12 * d.are.p.norm());
}

#[test]
fn linear_gains_match_the_control_md_table() {
    // CONTROL.md §5.3: roll/pitch −23.094/−6.1235/−0.3500, yaw −2.3094/−1.1910/−0.2032.
    let k = design(2.0).linear_gain();
    let rp = [-23.094, -6.1235, -0.3500];
    let yaw = [-2.3094, -1.1910, -0.2032];
    for axis in 0..3 {
        let want = if axis == 2 { &yaw } else { &rp };
        for j in 0..3 {
            let got = k[(axis, 3 * axis + j)];
            assert!(
                (got - want[j]).abs() < 5e-4 * want[j].abs().max(1.0),
                "axis {axis} state {j}: {got} vs {}",
                want[j]
            );
        }
        // Decoupled: no gain from the other axes' states in the linear part.
        for j in 0..NX {
            if j / 3 != axis {
                assert!(k[(axis, j)].abs() < 1e-9);
            }
        }
    }
}

#[test]
fn closed_loop_linearisation_is_hurwitz() {
    // Both A + G0 P (worst-case disturbance) and A + g2 K (disturbance-free
    // closed loop of the implemented law) have all eigenvalues in Re < 0.
    let d = design(4.0);
    let a_u = &d.problem.a + &d.problem.g2 * d.linear_gain();
    let m = riccati::max_real_eigenvalue(&a_u);
    assert!(m < 0.0, "A + g2 K max Re eig {m}");
    let eig = d.are.a_cl.complex_eigenvalues();
    let mut re: Vec<f64> = eig.iter().map(|z| z.re).collect();
    re.sort_by(|a, b| a.partial_cmp(b).unwrap());
    // CONTROL.md §5.3: {−15 (×4), −4.99 (×2), −4.25 (×2), −3.23}.
    assert!(
        (re[0] + 15.0).abs() < 0.05 && (re[3] + 15.0).abs() < 0.05,
        "{re:?}"
    );
    assert!((re[8] + 3.23).abs() < 0.02, "{re:?}");
}

#[test]
fn taylor_terms_satisfy_the_homological_equations() {
    // ∇V⁽ᵐ⁾ · A_cl x = RHS_m at random points, for m = 3 and 4.
    let d = design(4.0);
    let a_cl = &d.are.a_cl;
    let mut rng = rand::rngs::SmallRng::seed_from_u64(7);
    for (v, rhs) in [
        (&d.series.v3, &d.series.rhs3),
        (&d.series.v4, &d.series.rhs4),
    ] {
        let grad = v.grad();
        let scale = rhs.terms.values().fold(0.0f64, |a, c| a.max(c.abs()));
        assert!(scale > 0.0, "the series has non-zero terms");
        for _ in 0..20 {
            let x = random_x(&mut rng, 1.0);
            let mut lhs = 0.0;
            for j in 0..NX {
                let axj: f64 = (0..NX).map(|k| a_cl[(j, k)] * x[k]).sum();
                lhs += grad[j].eval(&x) * axj;
            }
            let r = rhs.eval(&x);
            assert!((lhs - r).abs() < 1e-8 * scale, "{lhs} vs {r}");
        }
    }
    // CONTROL.md §5.3 found 18 and 93 monomials.
    assert_eq!(d.series.v3.terms.len(), 18);
    assert_eq!(d.series.v4.terms.len(), 93);
}

#[test]
fn cubic_roll_terms_match_the_prototype() {
    // CONTROL.md §5.3: the largest quadratic roll-torque terms from V⁽³⁾ are
    // 1.695·∫e_θ∫e_ψ, 0.948·∫e_θ e_ψ, 0.424·e_θ∫e_ψ (N·m per unit state²).
    let d = design(3.0);
    let coef = |i: u8, j: u8| {
        d.law
            .terms
            .iter()
            .filter(|t| t.out == 0 && t.idx == [i, j, NX as u8])
            .map(|t| t.coef)
            .sum::<f64>()
    };
    assert!((coef(3, 6) - 1.695).abs() < 2e-3, "{}", coef(3, 6));
    assert!((coef(3, 7) - 0.948).abs() < 2e-3, "{}", coef(3, 7));
    assert!((coef(4, 6) - 0.424).abs() < 2e-3, "{}", coef(4, 6));
}

#[test]
fn hji_remainder_has_the_degree_of_the_truncation() {
    // V truncated at order o leaves an HJI remainder starting at degree
    // o + 1: halving the state along a ray divides it by about 2^(o+1). A
    // wrong coefficient would leave a lower-degree remainder.
    let d = design(4.0);
    let mut rng = rand::rngs::SmallRng::seed_from_u64(11);
    for _ in 0..5 {
        let dir = random_x(&mut rng, 1.0);
        for order in 2..=4u8 {
            let v = d.series.value(order);
            let at = |eps: f64| {
                let x = dir.map(|c| c * eps);
                d.problem.hji(&v, &x)
            };
            let ratio = at(0.02) / at(0.01);
            let want = 2f64.powi(order as i32 + 1);
            assert!(
                (ratio / want - 1.0).abs() < 0.1,
                "order {order}: ratio {ratio} vs {want}"
            );
        }
    }
}

#[test]
fn law_matches_the_gradient_of_v() {
    // The flattened sparse law equals −R⁻¹ g2ᵀ ∇V at random states.
    let d = design(4.0);
    let v = d.series.value(4);
    let grad = v.grad();
    let mut rng = rand::rngs::SmallRng::seed_from_u64(3);
    for _ in 0..10 {
        let x = random_x(&mut rng, 2.0);
        let u = d.law.eval(&x);
        for (k, uk) in u.iter().enumerate() {
            let mut want = 0.0;
            for (i, g) in grad.iter().enumerate() {
                want -= d.problem.g2[(i, k)] * g.eval(&x) / d.problem.r;
            }
            assert!((uk - want).abs() < 1e-9 * want.abs().max(1.0));
        }
    }
}

#[test]
fn gamma_at_or_below_w_is_refused() {
    let mut p = Params::default();
    p.set("HINF_W", 0.1).unwrap();
    p.set("HINF_GAMMA", 0.1).unwrap();
    let e = TaylorDesign::new(&p, &VehicleParams::nominal(&p)).unwrap_err();
    assert!(e.to_string().contains("HINF_GAMMA"), "{e}");
    // Slightly above W a stabilising solution exists.
    p.set("HINF_GAMMA", 0.11).unwrap();
    assert!(TaylorDesign::new(&p, &VehicleParams::nominal(&p)).is_ok());
}

#[test]
fn attitude_loop_settles_on_the_design_model() {
    // Given the design model ë = u/I (with Coriolis), a roll/pitch/yaw step
    // command is tracked, for both laws.
    for method in [0.0, 1.0] {
        let mut p = Params::default();
        p.set("HINF_METHOD", method).unwrap();
        let v = VehicleParams::nominal(&p);
        let dt = 0.001;
        let mut c = HinfAttitude::new(&p, &v, dt).unwrap();
        let (mut eta, mut rate) = (Vector3::zeros(), Vector3::<f64>::zeros());
        c.reset(&eta);
        let cmd = Vector3::new(0.2, -0.1, 0.5);
        for _ in 0..6000 {
            let tau = c.update(&cmd, &eta, &rate);
            let acc = Vector3::new(
                c.coriolis[0] * rate.y * rate.z,
                c.coriolis[1] * rate.x * rate.z,
                c.coriolis[2] * rate.x * rate.y,
            ) + tau.component_div(&v.inertia);
            rate += acc * dt;
            eta += rate * dt;
        }
        assert!((eta - cmd).norm() < 1e-3, "method {method}: {eta:?}");
    }
}

#[test]
fn anti_windup_undoes_only_the_winding_increment() {
    // Given a positive roll error (∫e grows, torque demand falls), when the
    // allocator delivered more torque than asked (demand beyond the lower
    // limit), the increment is undone; when it delivered less than asked
    // (the increment unwinds), it is kept; unsaturated axes always integrate.
    let p = Params::default();
    let v = VehicleParams::nominal(&p);
    let mut c = HinfAttitude::new(&p, &v, 0.001).unwrap();
    c.reset(&Vector3::zeros());
    let eta = Vector3::new(0.1, 0.1, 0.0);
    let tau = c.update(&Vector3::zeros(), &eta, &Vector3::zeros());
    let before = c.e_int;
    assert!(before.x > 0.0 && before.y > 0.0);
    let delivered = Vector3::new(tau.x + 0.1, tau.y - 0.1, tau.z);
    c.anti_windup(&tau, &delivered);
    assert_eq!(c.e_int.x, 0.0, "winding increment undone");
    assert_eq!(c.e_int.y, before.y, "unwinding increment kept");
    assert_eq!(c.e_int.z, before.z);
}

#[test]
fn filtered_feed_forward_does_not_pass_command_ripple_to_the_torque() {
    // Given the vehicle held level and a roll command with a 50 Hz ±0.01 rad
    // square ripple (what observer chatter puts on φ_c), the torque ripple
    // with the default CTL_CF_FF_TAU is a small fraction of the unfiltered
    // feed-forward's (whose J ω² gain passes the ripple flat).
    let ripple = |ff_tau: f64| {
        let mut p = Params::default();
        p.set("CTL_CF_FF_TAU", ff_tau).unwrap();
        let v = VehicleParams::nominal(&p);
        let mut att = HinfAttitude::new(&p, &v, 1e-3).unwrap();
        att.reset(&Vector3::zeros());
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for k in 0..2000 {
            let c = if (k / 10) % 2 == 0 { 0.01 } else { -0.01 };
            let tau = att.update(
                &Vector3::new(c, 0.0, 0.0),
                &Vector3::zeros(),
                &Vector3::zeros(),
            );
            if k >= 1000 {
                lo = lo.min(tau.x);
                hi = hi.max(tau.x);
            }
        }
        hi - lo
    };
    let raw = ripple(0.0);
    let filtered = ripple(Params::default().get("CTL_CF_FF_TAU"));
    assert!(raw > 0.0);
    assert!(
        filtered < 0.5 * raw,
        "ripple {filtered} N·m vs unfiltered {raw} N·m"
    );
}
