//! `summary.json` (SPEC §10): per controller the flight counts and, per
//! metric, mean, p50, p95, max and a 95 % bootstrap confidence interval of
//! the mean; under `diff`, the same for each pairwise difference
//! (this controller minus a later one in the file) over paired flights;
//! with grid parameters, under `cells`, the same per grid cell (a mean
//! over +30 % and −30 % uncertainty together says little).
//!
//! Metrics are the numeric report fields of the *ok* flights (a failed
//! flight's numbers describe a partial flight; failures are counted
//! instead), except the wall-clock fields `wall_s` and `rtf`, which differ
//! from run to run and would make the summary depend on `--jobs`.
//! Percentiles interpolate linearly between order statistics. The bootstrap
//! is the percentile bootstrap with [`BOOTSTRAP_RESAMPLES`] resamples from a
//! SplitMix64 stream seeded by the controller and metric names, so the
//! summary of a campaign is the same on every run and machine.

use serde_json::{json, Map, Value};

use super::spec::{fnv1a, SplitMix};
use super::table::{Cell, Row};

/// Resamples of the bootstrap.
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// Columns that are never metrics.
const NOT_METRICS: &[&str] = &["seed", "wall_s", "rtf"];

/// Linear-interpolation percentile of sorted `xs` (q in [0, 1]).
fn percentile(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// mean, p50, p95, max and the bootstrap CI of the mean of `xs` (non-empty).
pub fn describe(xs: &[f64], seed: u64) -> Value {
    let n = xs.len();
    let mean = xs.iter().sum::<f64>() / n as f64;
    let mut sorted = xs.to_vec();
    sorted.sort_by(f64::total_cmp);
    let mut rng = SplitMix::new(seed);
    let mut means: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| (0..n).map(|_| xs[rng.below(n)]).sum::<f64>() / n as f64)
        .collect();
    means.sort_by(f64::total_cmp);
    json!({
        "mean": mean,
        "p50": percentile(&sorted, 0.5),
        "p95": percentile(&sorted, 0.95),
        "max": sorted[n - 1],
        "ci95": [percentile(&means, 0.025), percentile(&means, 0.975)],
    })
}

fn is_ok(row: &Row) -> bool {
    row.iter().any(|(k, c)| k == "ok" && *c == Cell::Bool(true))
}

fn value(row: &Row, col: &str) -> Option<f64> {
    row.iter()
        .find(|(k, _)| k == col)
        .and_then(|(_, c)| c.num())
}

/// `flights`, `ok`, `failed` and the statistics of every metric over the
/// ok flights of `rows`; bootstrap seeds derive from `key` and the metric.
fn block(rows: &[&Row], metrics: &[&String], key: &str) -> Map<String, Value> {
    let ok = rows.iter().filter(|r| is_ok(r)).count();
    let mut o = Map::new();
    o.insert("flights".into(), json!(rows.len()));
    o.insert("ok".into(), json!(ok));
    o.insert("failed".into(), json!(rows.len() - ok));
    for m in metrics {
        let xs: Vec<f64> = rows
            .iter()
            .filter(|r| is_ok(r))
            .filter_map(|r| value(r, m))
            .collect();
        if !xs.is_empty() {
            let seed = fnv1a(format!("{key}\0{m}").as_bytes());
            o.insert(m.to_string(), describe(&xs, seed));
        }
    }
    o
}

/// The summary of `rows` (flight order); `varied` are the varied parameter
/// columns (inputs, not metrics), `grid` those of them that are grids;
/// `controllers` in the file's order. With a grid, each controller also
/// has `cells`: one block per grid cell, in flight order, with the cell's
/// grid values.
pub fn summary(
    rows: &[Row],
    columns: &[String],
    varied: &[String],
    grid: &[String],
    controllers: &[String],
) -> Value {
    let metrics: Vec<&String> = columns
        .iter()
        .filter(|c| !NOT_METRICS.contains(&c.as_str()) && !varied.contains(c))
        .filter(|c| rows.iter().any(|r| is_ok(r) && value(r, c).is_some()))
        .collect();
    let of = |c: &str| -> Vec<&Row> {
        rows.iter()
            .filter(|r| r.first().is_some_and(|(_, v)| *v == Cell::Text(c.into())))
            .collect()
    };
    let mut out = Map::new();
    for (i, c) in controllers.iter().enumerate() {
        let mine = of(c);
        let mut o = block(&mine, &metrics, c);
        let mut diff = Map::new();
        for other in &controllers[i + 1..] {
            let theirs = of(other);
            let mut d = Map::new();
            for m in &metrics {
                // Flight j of each controller is the same seed and values.
                let xs: Vec<f64> = mine
                    .iter()
                    .zip(&theirs)
                    .filter(|(a, b)| is_ok(a) && is_ok(b))
                    .filter_map(|(a, b)| Some(value(a, m)? - value(b, m)?))
                    .collect();
                if !xs.is_empty() {
                    let seed = fnv1a(format!("{c}\0{other}\0{m}").as_bytes());
                    d.insert(m.to_string(), describe(&xs, seed));
                }
            }
            diff.insert(other.clone(), Value::Object(d));
        }
        if !diff.is_empty() {
            o.insert("diff".into(), Value::Object(diff));
        }
        if !grid.is_empty() {
            let cell_of =
                |r: &Row| -> Vec<Option<f64>> { grid.iter().map(|g| value(r, g)).collect() };
            let mut keys: Vec<Vec<Option<f64>>> = Vec::new();
            for r in &mine {
                let k = cell_of(r);
                if !keys.contains(&k) {
                    keys.push(k);
                }
            }
            let cells: Vec<Value> = keys
                .iter()
                .map(|k| {
                    let these: Vec<&Row> =
                        mine.iter().copied().filter(|r| cell_of(r) == *k).collect();
                    let label: Vec<String> = k.iter().map(|v| format!("{v:?}")).collect();
                    let mut b = block(&these, &metrics, &format!("{c}\0{}", label.join(",")));
                    for (g, v) in grid.iter().zip(k) {
                        b.insert(g.clone(), json!(v));
                    }
                    Value::Object(b)
                })
                .collect();
            o.insert("cells".into(), Value::Array(cells));
        }
        out.insert(c.clone(), Value::Object(o));
    }
    Value::Object(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_interpolate() {
        let xs: Vec<f64> = (1..=11).map(f64::from).collect();
        assert_eq!(percentile(&xs, 0.5), 6.0);
        assert!((percentile(&xs, 0.95) - 10.5).abs() < 1e-12);
    }

    #[test]
    fn bootstrap_ci_covers_the_mean_and_shrinks_with_n() {
        let mut r = SplitMix::new(5);
        let small: Vec<f64> = (0..20).map(|_| r.unit()).collect();
        let large: Vec<f64> = (0..2000).map(|_| r.unit()).collect();
        let width = |xs: &[f64]| {
            let d = describe(xs, 1);
            let (lo, hi) = (
                d["ci95"][0].as_f64().unwrap(),
                d["ci95"][1].as_f64().unwrap(),
            );
            let mean = d["mean"].as_f64().unwrap();
            assert!(lo < mean && mean < hi, "{d}");
            hi - lo
        };
        let (ws, wl) = (width(&small), width(&large));
        // sd of U(0,1) is 0.289: the CI of the mean is about 4 * 0.289 / sqrt(n) wide.
        assert!(
            (ws / (4.0 * 0.289 / 20f64.sqrt()) - 1.0).abs() < 0.3,
            "{ws}"
        );
        assert!(
            (wl / (4.0 * 0.289 / 2000f64.sqrt()) - 1.0).abs() < 0.15,
            "{wl}"
        );
        assert_eq!(describe(&small, 1), describe(&small, 1));
    }
}
