//! Physical invariants of the OS4 plant (CONTROL.md §2), stepped directly
//! with no controller: free fall, hover balance, torque response, energy
//! conservation, ground contact and the RK4 order of convergence.

use nalgebra::Vector3;
use quadsitl::model::{VehicleParams, G};
use quadsitl::msg::QuadState;
use quadsitl::params::Params;
use quadsitl::plant::Plant;

/// The default vehicle without translational drag (the paper's model).
fn no_drag() -> Params {
    let mut p = Params::default();
    for n in ["SIM_DRAG_X", "SIM_DRAG_Y", "SIM_DRAG_Z"] {
        p.set(n, 0.0).unwrap();
    }
    p
}

fn at_altitude(z: f64) -> QuadState {
    QuadState {
        pos_enu: Vector3::new(0.0, 0.0, z),
        ..Default::default()
    }
}

fn run(plant: &mut Plant, seconds: f64, dt: f64, rotors: [f64; 4]) {
    let n = (seconds / dt).round() as u64;
    for k in 0..n {
        plant.step(k as f64 * dt, dt, &rotors).unwrap();
    }
}

#[test]
fn free_fall_accelerates_at_g() {
    // Given an airborne vehicle with its motors off and no drag,
    let mut plant = Plant::new(&no_drag(), at_altitude(100.0));
    // when it falls for 2 s,
    run(&mut plant, 2.0, 0.001, [0.0; 4]);
    // then v = −g t and z = z0 − g t²/2 (RK4 is exact for constant acceleration).
    let s = plant.state;
    assert!((s.vel_enu.z + G * 2.0).abs() < 1e-9, "{}", s.vel_enu.z);
    assert!(
        (s.pos_enu.z - (100.0 - 0.5 * G * 4.0)).abs() < 1e-9,
        "{}",
        s.pos_enu.z
    );
    assert!(s.vel_enu.xy().norm() < 1e-12);
}

#[test]
fn hover_rotor_speed_holds_position() {
    // Given the hover speed √(mg/4b) on all rotors,
    let p = Params::default();
    let h = VehicleParams::nominal(&p).hover_rotor_speed();
    assert!(
        (h - 225.7).abs() < 0.1,
        "CONTROL.md §1 gives 225.7 rad/s, got {h}"
    );
    let mut plant = Plant::new(&p, at_altitude(2.0));
    // when held for 10 s with zero control change,
    run(&mut plant, 10.0, 0.001, [h; 4]);
    // then the vehicle stays within 1 mm.
    let d = (plant.state.pos_enu - Vector3::new(0.0, 0.0, 2.0)).norm();
    assert!(d < 1e-3, "drifted {d} m");
}

#[test]
fn pure_roll_torque_gives_expected_angular_acceleration() {
    // Given rotor 2 (+y) faster and rotor 4 slower with the same collective,
    let p = Params::default();
    let v = VehicleParams::nominal(&p);
    let h = v.hover_rotor_speed();
    let d2 = 2000.0; // Ω² offset, rad²/s²
    let rotors = [h, (h * h + d2).sqrt(), h, (h * h - d2).sqrt()];
    let (u1, tau) = v.wrench(&rotors);
    assert!((u1 - v.mass * G).abs() < 1e-9 && tau.y.abs() < 1e-15 && tau.z.abs() < 1e-12);
    let expected = v.arm * v.kt * 2.0 * d2 / v.inertia.x;
    // when stepped once from rest,
    let mut plant = Plant::new(&p, at_altitude(5.0));
    let dt = 1e-4;
    plant.step(0.0, dt, &rotors).unwrap();
    // then ṗ = l b (Ω2² − Ω4²)/I_xx; the other axes move only through the
    // rotor gyroscopic coupling: q̇ = −J_r p Ω_r / I_yy (the +J_r ω×Ω_r e3
    // term, CONTROL.md §2), second order in dt.
    let w = plant.state.omega_flu;
    assert!(
        (w.x / dt - expected).abs() < 1e-6 * expected,
        "{} vs {}",
        w.x / dt,
        expected
    );
    let omega_r = -rotors[0] + rotors[1] - rotors[2] + rotors[3];
    let gyro_y = v.jr * (w.x / 2.0) * omega_r / v.inertia.y * dt;
    assert!(
        (w.y + gyro_y).abs() < 1e-3 * gyro_y.abs() + 1e-15,
        "{} vs {}",
        w.y,
        gyro_y
    );
    assert!(w.z.abs() < 1e-9 * w.x.abs(), "{}", w.z);
}

/// With no external torque the total angular momentum (body plus spinning
/// rotors) is constant in the world frame: L = R (J ω − J_r Ω_r e3), where
/// rotors 1 and 3 spin about +z and 2 and 4 about −z (the yaw row of the
/// mixer). A wrong sign of the gyroscopic term breaks this at once.
#[test]
fn total_angular_momentum_is_conserved_with_spinning_rotors() {
    let p = Params::default();
    let mut plant = Plant::new(&p, at_altitude(1000.0));
    // Rotors spin but make no thrust or torque, and nothing damps the body:
    // only the rigid-body and gyroscopic terms act.
    plant.params.kt = 0.0;
    plant.params.kd = 0.0;
    plant.params.drag_rot = 0.0;
    plant.state.omega_flu = nalgebra::Vector3::new(1.0, -0.6, 0.4);
    let rotors = [250.0, 300.0, 260.0, 320.0];
    let omega_r = -rotors[0] + rotors[1] - rotors[2] + rotors[3];
    let l_world = |pl: &Plant| {
        let s = &pl.state;
        let v = &pl.params;
        let h_body = v.inertia.component_mul(&s.omega_flu)
            - nalgebra::Vector3::new(0.0, 0.0, v.jr * omega_r);
        quadsitl::math::rot_zyx(&s.euler) * h_body
    };
    let l0 = l_world(&plant);
    let dt = 1e-3;
    let mut worst: f64 = 0.0;
    for k in 0..2000 {
        plant.step(k as f64 * dt, dt, &rotors).unwrap();
        worst = worst.max((l_world(&plant) - l0).norm());
    }
    // RK4 at 1 kHz over 2 s: conserved to far better than the gyroscopic
    // term itself (J_r Ω_r |ω| ≈ 9e-3 N m s here), which a sign error would
    // show within one step.
    assert!(worst < 1e-8, "drift {worst:e} of |L0| = {:e}", l0.norm());
    assert!(l0.norm() > 1e-3);
}

fn energy(plant: &Plant) -> f64 {
    let s = &plant.state;
    let v = &plant.params;
    0.5 * v.mass * s.vel_enu.norm_squared()
        + v.mass * G * s.pos_enu.z
        + 0.5 * s.omega_flu.dot(&v.inertia.component_mul(&s.omega_flu))
}

#[test]
fn energy_is_conserved_without_drag_and_input() {
    // Given a tumbling, translating vehicle with no drag and no rotor input,
    let mut plant = Plant::new(&no_drag(), at_altitude(500.0));
    plant.state.vel_enu = Vector3::new(3.0, -2.0, 5.0);
    plant.state.omega_flu = Vector3::new(0.3, -0.2, 2.0);
    let e0 = energy(&plant);
    // when it flies ballistically for 10 s,
    run(&mut plant, 10.0, 0.001, [0.0; 4]);
    // then kinetic + potential + rotational energy is conserved to RK4 accuracy.
    let rel = ((energy(&plant) - e0) / e0).abs();
    assert!(rel < 1e-9, "relative energy drift {rel}");
}

#[test]
fn ground_holds_a_disarmed_vehicle() {
    let mut plant = Plant::new(&Params::default(), QuadState::default());
    run(&mut plant, 5.0, 0.001, [0.0; 4]);
    assert_eq!(plant.state.pos_enu.z, 0.0);
    assert_eq!(plant.state.vel_enu, Vector3::zeros());
    assert!(plant.on_ground);
    // Spinning just below hover speed still does not lift it.
    let h = plant.params.hover_rotor_speed();
    run(&mut plant, 1.0, 0.001, [0.99 * h; 4]);
    assert_eq!(plant.state.pos_enu.z, 0.0);
    // Above hover speed it takes off.
    run(&mut plant, 1.0, 0.001, [1.05 * h; 4]);
    assert!(plant.state.pos_enu.z > 0.05);
}

#[test]
fn landing_gently_rests_without_bounce_or_nan() {
    let mut plant = Plant::new(&Params::default(), at_altitude(0.2));
    run(&mut plant, 2.0, 0.001, [150.0; 4]);
    let s = plant.state;
    assert_eq!(s.pos_enu.z, 0.0);
    assert!(s.vel_enu.iter().all(|x| x.is_finite() && *x == 0.0));
}

#[test]
fn hard_impact_is_a_crash() {
    let mut plant = Plant::new(&Params::default(), at_altitude(20.0));
    let n = 5000;
    let mut err = None;
    for k in 0..n {
        if let Err(e) = plant.step(k as f64 * 0.001, 0.001, &[0.0; 4]) {
            err = Some(e);
            break;
        }
    }
    assert!(
        matches!(err, Some(quadsitl::plant::PlantFault::Crashed { .. })),
        "{err:?}"
    );
}

fn final_state(dt: f64) -> QuadState {
    let mut plant = Plant::new(&Params::default(), at_altitude(50.0));
    plant.state.omega_flu = Vector3::new(1.5, -1.0, 2.0);
    plant.state.vel_enu = Vector3::new(1.0, 0.5, 0.0);
    let h = plant.params.hover_rotor_speed();
    let rotors = [h * 1.02, h * 0.97, h, h * 1.01];
    run(&mut plant, 1.0, dt, rotors);
    plant.state
}

fn distance(a: &QuadState, b: &QuadState) -> f64 {
    (a.pos_enu - b.pos_enu).norm()
        + (a.vel_enu - b.vel_enu).norm()
        + (a.euler - b.euler).norm()
        + (a.omega_flu - b.omega_flu).norm()
}

#[test]
fn rk4_converges_at_fourth_order() {
    // Halving dt must cut the global error about 2⁴ = 16 times.
    let reference = final_state(0.01 / 64.0);
    let e1 = distance(&final_state(0.01), &reference);
    let e2 = distance(&final_state(0.005), &reference);
    let ratio = e1 / e2;
    assert!(
        (12.0..20.0).contains(&ratio),
        "error ratio {ratio} ({e1:e} / {e2:e})"
    );
}

#[test]
fn motors_lag_their_command_and_a_weak_motor_spins_slower() {
    // Given a 30 ms motor time constant and motor 1 at 64 % efficiency,
    let mut p = no_drag();
    p.set("SIM_MOT_TAU", 0.03).unwrap();
    p.set("SIM_MOT_EFF1", 0.64).unwrap();
    let mut plant = Plant::new(&p, at_altitude(50.0));
    // when the rotors are commanded from rest to 300 rad/s for one τ,
    run(&mut plant, 0.03, 0.001, [300.0; 4]);
    // then they have covered 1 − 1/e of the way (the exact first-order step
    // response), and motor 1 reaches √0.64 = 0.8 of it (64 % of the thrust).
    let expect = 300.0 * (1.0 - (-1.0f64).exp());
    let w = plant.rotor_applied;
    // (Parameters are stored as MAVLink REAL32: τ = 0.03 becomes
    // 0.029999999, which moves the result by 2.4e-6 rad/s.)
    assert!((w[1] - expect).abs() < 1e-4, "{w:?} vs {expect}");
    assert!((w[0] - 0.8 * expect).abs() < 1e-4, "{w:?}");
    // Without a time constant the rotors follow at once (the paper).
    let mut instant = Plant::new(&no_drag(), at_altitude(50.0));
    instant.step(0.0, 0.001, &[300.0; 4]).unwrap();
    assert_eq!(instant.rotor_applied, [300.0; 4]);
}

#[test]
fn uncertainty_mode_2_also_scales_the_rotor_coefficients() {
    let mut p = Params::default();
    p.set("SIM_UNC_PCT", 20.0).unwrap();
    let nominal = VehicleParams::nominal(&p);
    p.set("SIM_UNC_MODE", 1.0).unwrap();
    let one = quadsitl::plant::true_params(&p);
    assert_eq!((one.kt, one.kd), (nominal.kt, nominal.kd));
    p.set("SIM_UNC_MODE", 2.0).unwrap();
    let two = quadsitl::plant::true_params(&p);
    for (t, n) in [(two.kt, nominal.kt), (two.kd, nominal.kd)] {
        assert!(t != n && (t / n - 1.0).abs() <= 0.2 + 1e-12, "{t} vs {n}");
    }
}

#[test]
fn the_gyro_feels_the_ground_levelling_a_tilted_touchdown() {
    let mut plant = Plant::new(&Params::default(), at_altitude(0.01));
    plant.set_state(QuadState {
        pos_enu: Vector3::new(0.0, 0.0, 0.01),
        vel_enu: Vector3::new(0.1, 0.0, -0.5),
        euler: Vector3::new(0.04, -0.03, 1.0),
        ..Default::default()
    });
    let dt = 0.001;
    let h = plant.params.hover_rotor_speed();
    let mut before = plant.state.euler;
    for k in 0..100 {
        before = plant.state.euler;
        plant.step(k as f64 * dt, dt, &[0.9 * h; 4]).unwrap();
        if plant.on_ground {
            break;
        }
    }
    assert!(plant.on_ground);
    // Old attitude turned by the measured rate over the step = level.
    let turn = nalgebra::Rotation3::new(plant.angular_rate_flu() * dt);
    let r = quadsitl::math::rot_zyx(&before) * turn.matrix();
    let level = quadsitl::math::rot_zyx(&plant.state.euler);
    assert!((r - level).amax() < 1e-12, "{r} vs {level}");
    assert!(plant.state.euler.xy().norm() == 0.0);
    // At rest afterwards the gyro reads nothing.
    plant.step(1.0, dt, &[0.9 * h; 4]).unwrap();
    assert_eq!(plant.angular_rate_flu(), Vector3::zeros());
}
