//! Issue 11: the design-time check of the paper's cascade (the loop
//! linearised about hover) on the gain grid SMC_K0 × CTL_CF_W_RP: every
//! accepted combination meets the no-noise RMS ≤ 2 mm target on hover and
//! circle-quiet (±20 %); every refused one is refused before flight, with
//! a message naming the parameters.

use std::process::Command;

use quadsitl::control::ControllerKind;
use quadsitl::fly::{fly, FlyError, FlyOptions};
use quadsitl::params::Params;
use quadsitl::scenario::Scenario;
use quadsitl::sim::analyze;

#[test]
fn every_accepted_grid_design_meets_the_no_noise_targets() {
    let (mut accepted, mut refused) = (0, 0);
    for k0 in [7.5, 15.0, 30.0] {
        for w in [10.0, 20.0, 40.0] {
            let gains = [("SMC_K0", k0), ("CTL_CF_W_RP", w)];
            for (sc, pct) in [
                ("hover", 0.0),
                ("circle-quiet", 20.0),
                ("circle-quiet", -20.0),
            ] {
                let mut ov: Vec<(String, f64)> =
                    gains.iter().map(|(n, v)| (n.to_string(), *v)).collect();
                ov.push(("SIM_UNC_PCT".into(), pct));
                let opt = FlyOptions {
                    controller: ControllerKind::SmdoHinf,
                    overrides: ov,
                    ..Default::default()
                };
                match fly(&Scenario::load(sc).unwrap(), &opt, None) {
                    Ok(r) => {
                        accepted += 1;
                        assert!(r.ok, "K0 {k0}, W {w}, {sc} {pct:+}: {:?}", r.failure);
                        let rms = r.pos_rms_m.unwrap();
                        assert!(
                            rms <= 0.002,
                            "K0 {k0}, W {w}, {sc} {pct:+}: accepted, RMS {rms} m"
                        );
                    }
                    Err(FlyError::Setup(e)) => {
                        refused += 1;
                        let m = e.to_string();
                        assert!(m.contains("SMC_K0") && m.contains("CTL_CF_W_RP"), "{m}");
                    }
                    Err(e) => panic!("K0 {k0}, W {w}: {e}"),
                }
            }
        }
    }
    // The grid has both kinds: the check is not vacuous either way.
    assert!(
        accepted >= 3 && refused >= 3,
        "{accepted} accepted, {refused} refused"
    );
}

#[test]
fn the_default_is_accepted_and_its_poles_are_stable_on_every_axis() {
    let a = analyze::analyze(&Params::default(), true).unwrap();
    assert!(a.refusal(&Params::default()).is_none());
    assert!(a.spectral_radius < 1.0);
    assert_eq!(a.axes.len(), 4);
    for ax in &a.axes {
        assert!(
            ax.poles.iter().all(|s| s.re < 0.0),
            "{}: {:?}",
            ax.name,
            ax.poles
        );
    }
    // The blocks are decoupled at hover, up to the differencing error.
    assert!(a.coupling < 1e-6, "coupling {}", a.coupling);
    // x and y see the same loop.
    let (x, y) = (&a.axes[0].poles, &a.axes[1].poles);
    for (px, py) in x.iter().zip(y) {
        assert!((px - py).norm() < 1e-3 * px.norm().max(1.0), "{px} vs {py}");
    }
    let (lo, hi) = a.unc_margin_pct;
    assert!(lo < -30.0 && hi > 30.0, "margin {lo} .. {hi} %");
}

#[test]
fn analyze_prints_poles_and_refuses_with_exit_1() {
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_quadsitl"))
            .arg("analyze")
            .args(args)
            .output()
            .unwrap()
    };
    let ok = run(&[]);
    assert!(ok.status.success());
    let text = String::from_utf8_lossy(&ok.stdout);
    for w in [
        "axis x",
        "axis y",
        "axis z",
        "axis yaw",
        "zeta",
        "uncertainty margin",
        "accepted",
    ] {
        assert!(text.contains(w), "missing {w} in {text}");
    }
    let bad = run(&["--param", "SMC_K0=30"]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("SMC_K0 = 30"));
    assert_eq!(run(&["--param", "NOPE=1"]).status.code(), Some(2));
}
