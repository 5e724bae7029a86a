//! The paper's figures (Figs. 4-10: position vs reference, Euler angles vs
//! reference, rotor speeds, disturbance estimate vs injected) from samples of
//! the loop's time series ([`crate::sim::record`]) as one SVG, drawn by
//! [`super::svg`] without Python.

use crate::sim::record::{Row, CSV_HEADER};

/// The paper's figures from the samples of [`fly_recorded`] as one SVG.
pub fn plot_svg(title: &str, rows: &[Row]) -> String {
    use super::svg::{render, Panel, Series};
    let col = |name: &str| {
        CSV_HEADER
            .split(',')
            .position(|c| c == name)
            .expect("column exists in CSV_HEADER")
    };
    let line = |name: &str, label: &str, color: &'static str, dashed: bool, scale: f64| {
        let (t, c) = (col("t"), col(name));
        Series {
            label: label.to_string(),
            color,
            dashed,
            points: rows.iter().map(|r| (r[t], r[c] * scale)).collect(),
        }
    };
    let deg = 180.0 / std::f64::consts::PI;
    let mut panels = Vec::new();
    for (axis, euler, eref) in [
        ("x", "roll", "att_ref_roll"),
        ("y", "pitch", "att_ref_pitch"),
        ("z", "yaw", "att_ref_yaw"),
    ] {
        panels.push(Panel {
            title: format!("position {axis} (ENU) vs reference"),
            ylabel: format!("{axis} (m)"),
            series: vec![
                line(axis, axis, "#1f77b4", false, 1.0),
                line(&format!("ref_{axis}"), "reference", "#d62728", true, 1.0),
            ],
        });
        panels.push(Panel {
            title: format!("{euler} vs reference"),
            ylabel: format!("{euler} (deg)"),
            series: vec![
                line(euler, euler, "#1f77b4", false, deg),
                line(eref, "reference", "#d62728", true, deg),
            ],
        });
    }
    panels.push(Panel {
        title: "rotor speeds".into(),
        ylabel: "rotor speed (rad/s)".into(),
        series: vec![
            line("w1", "rotor 1", "#1f77b4", false, 1.0),
            line("w2", "rotor 2", "#ff7f0e", false, 1.0),
            line("w3", "rotor 3", "#2ca02c", false, 1.0),
            line("w4", "rotor 4", "#9467bd", false, 1.0),
        ],
    });
    panels.push(Panel {
        title: "disturbance estimate (SMDO) vs injected".into(),
        ylabel: "acceleration (m/s²)".into(),
        series: vec![
            line("dist_x", "est x", "#1f77b4", false, 1.0),
            line("dist_y", "est y", "#ff7f0e", false, 1.0),
            line("dist_z", "est z", "#2ca02c", false, 1.0),
            line("inj_az", "injected z", "#d62728", true, 1.0),
        ],
    });
    render(title, &panels, 2)
}
