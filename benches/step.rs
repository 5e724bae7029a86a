//! Criterion benchmarks of the hot path, stage by stage and whole: one plant
//! RK4 step, one noisy measurement (the paper's twelve Gaussian draws), one
//! tick of each controller on the circle's measured states, one mixer
//! allocation, and one full loop step (sensors with noise, controller, mixer,
//! plant) on the circle. Instruction counts per stage (callgrind) are in
//! docs/performance.md.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

use quadsitl::control::mixer::Mixer;
use quadsitl::control::{self, ControlInput, ControllerKind};
use quadsitl::fly::{scenario_params, FlyOptions};
use quadsitl::model::VehicleParams;
use quadsitl::msg::{QuadState, Wrench};
use quadsitl::params::Params;
use quadsitl::plant::Plant;
use quadsitl::scenario::Scenario;
use quadsitl::sensors::Sensors;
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

/// The circle's states after the transient, one per step, and the
/// references flown: the inputs of the stage benches.
fn circle_inputs() -> (Params, Vec<(QuadState, quadsitl::msg::Reference)>) {
    let sc = Scenario::load("circle").unwrap();
    let params = scenario_params(&sc, &FlyOptions::default()).unwrap();
    let mut sim = Sim::new(params.clone(), ControllerKind::DEFAULT, sc.initial.state()).unwrap();
    let mut out = Vec::with_capacity(1000);
    for k in 0..11_000 {
        let r = sc.reference.at(sim.time());
        sim.step(Some(&r)).unwrap();
        if k >= 10_000 {
            out.push((sim.meas, r));
        }
    }
    (params, out)
}

fn sensors_measure(c: &mut Criterion) {
    let (params, inputs) = circle_inputs();
    let mut sensors = Sensors::new(&params);
    let mut k = 0;
    c.bench_function("sensors_measure_noise", |b| {
        b.iter(|| {
            k = (k + 1) % inputs.len();
            black_box(sensors.measure(black_box(&inputs[k].0)))
        })
    });
}

fn controller_update(c: &mut Criterion) {
    let (params, inputs) = circle_inputs();
    for kind in ControllerKind::ALL {
        let mut ctl = control::build(*kind, &params).unwrap();
        ctl.reset(&inputs[0].0, &inputs[0].1);
        let dt = 1.0 / params.get("CTL_RATE_HZ");
        let mut k = 0;
        c.bench_function(&format!("controller_update_{kind}"), |b| {
            b.iter(|| {
                k = (k + 1) % inputs.len();
                let (m, r) = &inputs[k];
                black_box(ctl.update(&ControlInput {
                    t: k as f64 * dt,
                    dt,
                    meas: black_box(m),
                    reference: r,
                }))
            })
        });
    }
}

fn mixer_allocate(c: &mut Criterion) {
    let v = VehicleParams::nominal(&Params::default());
    let m = Mixer::new(&v);
    let hover = v.mass * 9.81;
    let mut k = 0u32;
    c.bench_function("mixer_allocate", |b| {
        b.iter(|| {
            k = k.wrapping_add(1);
            let x = (k % 64) as f64 / 64.0 - 0.5;
            black_box(m.allocate(black_box(&Wrench {
                thrust: hover * (1.0 + 0.2 * x),
                torque_flu: nalgebra::Vector3::new(0.02 * x, -0.01 * x, 0.005 * x),
            })))
        })
    });
}

criterion_group!(
    benches,
    plant_step,
    sensors_measure,
    controller_update,
    mixer_allocate,
    loop_step
);
criterion_main!(benches);
