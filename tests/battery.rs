//! The battery model and PX4's battery failsafe on the real plant: a hover
//! drains the pack at the rate the energy balance predicts, and with
//! `COM_LOW_BAT_ACT=3` the critical level returns the vehicle home, where it
//! lands with charge left.

use crate::common;

use common::vehicle::{self, texts};
use nalgebra::Vector3;
use quadsitl::control::ControllerKind;
use quadsitl::flight::{BatteryLevel, Command, FlightMode, Vehicle};
use quadsitl::model::{VehicleParams, G};
use quadsitl::params::Params;
use quadsitl::plant::battery::cell_ocv;

#[test]
fn hover_to_critical_takes_what_the_energy_balance_predicts_then_rtl_lands() {
    let mut p = Params::default();
    p.set("COM_LOW_BAT_ACT", 3.0).unwrap();
    // The paper's measurement: the 0.1 m position checks are about the
    // flight stack, not the GPS's metre-level error.
    p.set("SIM_SENSORS", 0.0).unwrap();
    let mut v = Vehicle::new(p.clone(), ControllerKind::DEFAULT).unwrap();
    let fly = |v: &mut Vehicle, secs: f64| vehicle::fly(v, secs, |_, _| {});
    v.command(Command::Arm { force: false }, true).unwrap();
    v.command(Command::Takeoff { alt_rel: Some(5.0) }, true)
        .unwrap();
    fly(&mut v, 10.0);
    v.command(
        Command::Goto {
            pos: Some(Vector3::new(20.0, 0.0, 5.0)),
            yaw: None,
            speed: None,
        },
        true,
    )
    .unwrap();
    fly(&mut v, 20.0);
    assert!((v.truth().pos_enu - Vector3::new(20.0, 0.0, 5.0)).norm() < 0.1);

    // Energy balance of the hover: rotor drag power d Ω³ per rotor at the
    // hover speed, through the drive efficiency, plus the avionics; the pack
    // holds cells × ∫ OCV dQ between the present charge and BAT_CRIT_THR.
    let vp = VehicleParams::nominal(&p);
    let w_hover = (vp.mass * G / (4.0 * vp.kt)).sqrt();
    let power = 4.0 * vp.kd * w_hover.powi(3) / p.get("SIM_BAT_EFF") + p.get("SIM_BAT_AVION_W");
    let q_c = p.get("SIM_BAT_CAP_MAH") * 3.6;
    let soc0 = v.status().battery.remaining;
    let crit = p.get("BAT_CRIT_THR");
    let n = 10_000;
    let energy: f64 = (0..n)
        .map(|k| {
            let s = crit + (soc0 - crit) * (k as f64 + 0.5) / n as f64;
            cell_ocv(s) * (soc0 - crit) / n as f64
        })
        .sum::<f64>()
        * p.get("SIM_BAT_CELLS")
        * q_c;
    let predicted = energy / power;

    let t0 = v.status().t;
    let mut t_crit = None;
    for _ in 0..(2.0 * predicted) as usize {
        fly(&mut v, 1.0);
        if v.status().battery.level >= BatteryLevel::Critical {
            t_crit = Some(v.status().t - t0);
            break;
        }
    }
    let t_crit = t_crit.expect("the battery never reached critical");
    let err = (t_crit - predicted) / predicted;
    println!(
        "hover to critical: {t_crit:.0} s, energy balance {predicted:.0} s ({:+.2} %)",
        100.0 * err
    );
    assert!(err.abs() <= 0.05, "{t_crit:.0} s vs {predicted:.0} s");
    // The failsafe returns (COM_LOW_BAT_ACT=3) and lands at home.
    assert_eq!(v.status().mode, FlightMode::Rtl);
    let texts = texts(&mut v);
    assert!(
        texts.iter().any(|t| t.contains("Critical battery")),
        "{texts:?}"
    );
    for _ in 0..120 {
        if !v.status().armed {
            break;
        }
        fly(&mut v, 1.0);
    }
    assert!(!v.status().armed, "not landed and disarmed");
    assert!(
        v.truth().pos_enu.xy().norm() < 0.5,
        "{:?}",
        v.truth().pos_enu
    );
    let left = v.status().battery.remaining;
    assert!(left > 0.0, "landed on an empty battery");
    println!("landed at home with {:.1} % left", 100.0 * left);
}
