//! A small SVG line-chart writer for `quadsitl fly --plot FILE.svg`: the
//! paper's figures from a headless flight without Python — position vs
//! reference per axis (Figs. 4, 7, 10), Euler angles vs the attitude
//! references (Figs. 5, 8), rotor speeds (Figs. 6, 9) and the SMDO
//! disturbance estimate vs the injected disturbance. `sitl/plot.py` draws
//! the same figures as PNG from CSVs and tlogs.

use std::fmt::Write as _;

/// One line of a panel.
pub struct Series {
    pub label: String,
    pub color: &'static str,
    /// Dashed lines are references.
    pub dashed: bool,
    pub points: Vec<(f64, f64)>,
}

/// One chart: a title, a y-axis label with its unit, and its lines.
pub struct Panel {
    pub title: String,
    pub ylabel: String,
    pub series: Vec<Series>,
}

const PANEL_W: f64 = 560.0;
const PANEL_H: f64 = 230.0;
const MARGIN_L: f64 = 62.0;
const MARGIN_R: f64 = 14.0;
const MARGIN_T: f64 = 28.0;
const MARGIN_B: f64 = 38.0;

/// Rounded tick step giving about `n` ticks over `span`.
fn tick_step(span: f64, n: f64) -> f64 {
    let raw = span / n;
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    let nice = if f < 1.5 {
        1.0
    } else if f < 3.0 {
        2.0
    } else if f < 7.0 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

fn bounds(p: &Panel) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in &p.series {
        for &(x, y) in &s.points {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if x0 > x1 {
        return (0.0, 1.0, -1.0, 1.0);
    }
    if x1 - x0 < 1e-12 {
        x1 = x0 + 1.0;
    }
    // A flat line still gets a visible band around it.
    let pad = ((y1 - y0) * 0.08).max(1e-3 * y1.abs().max(y0.abs()).max(1e-3));
    (x0, x1, y0 - pad, y1 + pad)
}

fn render_panel(out: &mut String, p: &Panel, ox: f64, oy: f64) {
    let (x0, x1, y0, y1) = bounds(p);
    let pw = PANEL_W - MARGIN_L - MARGIN_R;
    let ph = PANEL_H - MARGIN_T - MARGIN_B;
    let sx = |x: f64| ox + MARGIN_L + (x - x0) / (x1 - x0) * pw;
    let sy = |y: f64| oy + MARGIN_T + (y1 - y) / (y1 - y0) * ph;
    let _ = writeln!(
        out,
        r##"<rect x="{:.1}" y="{:.1}" width="{pw:.1}" height="{ph:.1}" fill="#fff" stroke="#888"/>"##,
        ox + MARGIN_L,
        oy + MARGIN_T
    );
    let _ = writeln!(
        out,
        r#"<text x="{:.1}" y="{:.1}" font-size="13" font-weight="bold">{}</text>"#,
        ox + MARGIN_L,
        oy + 18.0,
        p.title
    );
    for (step, axis) in [
        (tick_step(x1 - x0, 8.0), 'x'),
        (tick_step(y1 - y0, 5.0), 'y'),
    ] {
        let (lo, hi) = if axis == 'x' { (x0, x1) } else { (y0, y1) };
        let mut v = (lo / step).ceil() * step;
        while v <= hi + 1e-12 {
            // Adding 0.0 turns a negative zero into "0".
            let label = format!("{}", (v / step).round() * step + 0.0);
            let label = if label.len() > 8 {
                format!("{v:.3e}")
            } else {
                label
            };
            if axis == 'x' {
                let _ = writeln!(
                    out,
                    r##"<line x1="{0:.1}" y1="{1:.1}" x2="{0:.1}" y2="{2:.1}" stroke="#eee"/><text x="{0:.1}" y="{3:.1}" font-size="10" text-anchor="middle">{label}</text>"##,
                    sx(v),
                    oy + MARGIN_T,
                    oy + MARGIN_T + ph,
                    oy + MARGIN_T + ph + 13.0
                );
            } else {
                let _ = writeln!(
                    out,
                    r##"<line x1="{0:.1}" y1="{2:.1}" x2="{1:.1}" y2="{2:.1}" stroke="#eee"/><text x="{3:.1}" y="{4:.1}" font-size="10" text-anchor="end">{label}</text>"##,
                    ox + MARGIN_L,
                    ox + MARGIN_L + pw,
                    sy(v),
                    ox + MARGIN_L - 4.0,
                    sy(v) + 3.5
                );
            }
            v += step;
        }
    }
    let _ = writeln!(
        out,
        r#"<text x="{:.1}" y="{:.1}" font-size="11" text-anchor="middle">time (s)</text>"#,
        ox + MARGIN_L + pw / 2.0,
        oy + PANEL_H - 6.0
    );
    let _ = writeln!(
        out,
        r#"<text transform="translate({:.1},{:.1}) rotate(-90)" font-size="11" text-anchor="middle">{}</text>"#,
        ox + 14.0,
        oy + MARGIN_T + ph / 2.0,
        p.ylabel
    );
    for (k, s) in p.series.iter().enumerate() {
        let mut d = String::new();
        for (i, &(x, y)) in s
            .points
            .iter()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .enumerate()
        {
            let _ = write!(
                d,
                "{}{:.1},{:.1}",
                if i == 0 { "M" } else { " L" },
                sx(x),
                sy(y)
            );
        }
        let dash = if s.dashed {
            r#" stroke-dasharray="6,4""#
        } else {
            ""
        };
        let _ = writeln!(
            out,
            r#"<path d="{d}" fill="none" stroke="{}" stroke-width="1.4"{dash}/>"#,
            s.color
        );
        let lx = ox + MARGIN_L + 8.0 + 110.0 * k as f64;
        let ly = oy + MARGIN_T + 12.0;
        let _ = writeln!(
            out,
            r#"<line x1="{lx:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" stroke="{}" stroke-width="2"{dash}/><text x="{:.1}" y="{:.1}" font-size="10">{}</text>"#,
            lx + 18.0,
            s.color,
            lx + 22.0,
            ly + 3.5,
            s.label
        );
    }
}

/// Renders panels on a grid of `cols` columns as one SVG document.
pub fn render(title: &str, panels: &[Panel], cols: usize) -> String {
    let cols = cols.max(1);
    let rows = panels.len().div_ceil(cols);
    let (w, h) = (PANEL_W * cols as f64, PANEL_H * rows as f64 + 30.0);
    let mut out = format!(
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif">
<rect width="100%" height="100%" fill="#fafafa"/>
<text x="12" y="20" font-size="15" font-weight="bold">{title}</text>
"##
    );
    for (i, p) in panels.iter().enumerate() {
        let ox = PANEL_W * (i % cols) as f64;
        let oy = 30.0 + PANEL_H * (i / cols) as f64;
        render_panel(&mut out, p, ox, oy);
    }
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_a_well_formed_document() {
        let p = Panel {
            title: "x".into(),
            ylabel: "x (m)".into(),
            series: vec![Series {
                label: "true".into(),
                color: "#1f77b4",
                dashed: false,
                points: (0..100)
                    .map(|i| (i as f64 * 0.1, (i as f64 * 0.1).sin()))
                    .collect(),
            }],
        };
        let svg = render("t", &[p], 1);
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("time (s)") && svg.contains("x (m)"));
        assert_eq!(svg.matches("<path").count(), 1);
    }

    #[test]
    fn ticks_are_round() {
        assert_eq!(tick_step(10.0, 5.0), 2.0);
        assert_eq!(tick_step(0.7, 5.0), 0.1);
        assert_eq!(tick_step(63.0, 8.0), 10.0);
    }
}
