//! Criterion benchmarks of the hot path: one plant RK4 step, and one full
//! loop step (sensors with noise, controller, mixer, plant) on the circle.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

use quadsitl::control::ControllerKind;
use quadsitl::fly::{scenario_params, FlyOptions};
use quadsitl::msg::QuadState;
use quadsitl::params::Params;
use quadsitl::plant::Plant;
use quadsitl::scenario::Scenario;
use quadsitl::sim::Sim;

fn plant_step(c: &mut Criterion) {
    let p = Params::default();
    let start = QuadState {
        pos_enu: nalgebra::Vector3::new(0.0, 0.0, 1e4),
        omega_flu: nalgebra::Vector3::new(0.1, -0.2, 0.3),
        ..Default::default()
    };
    let mut plant = Plant::new(&p, start);
    let h = plant.params.hover_rotor_speed();
    let rotors = [h * 1.01, h, h * 0.99, h];
    let mut k = 0u64;
    c.bench_function("plant_rk4_step", |b| {
        b.iter(|| {
            // Unbalanced rotors spin the vehicle up: restart every simulated second.
            if k.is_multiple_of(1000) {
                plant.set_state(start);
            }
            plant
                .step(k as f64 * 1e-3, 1e-3, black_box(&rotors))
                .unwrap();
            k += 1;
        })
    });
}

fn loop_step(c: &mut Criterion) {
    let sc = Scenario::load("circle").unwrap();
    for kind in ControllerKind::ALL {
        let opt = FlyOptions {
            controller: *kind,
            ..Default::default()
        };
        let params = scenario_params(&sc, &opt).unwrap();
        let mut sim = Sim::new(params, *kind, sc.initial.state()).unwrap();
        // Fly past the transient so the benchmark measures tracking, not take-off.
        for _ in 0..10_000 {
            let r = sc.reference.at(sim.time());
            sim.step(Some(&r)).unwrap();
        }
        c.bench_function(&format!("full_loop_step_{kind}"), |b| {
            b.iter(|| {
                let r = sc.reference.at(sim.time());
                sim.step(Some(black_box(&r))).unwrap();
            })
        });
    }
}

criterion_group!(benches, plant_step, loop_step);
criterion_main!(benches);
