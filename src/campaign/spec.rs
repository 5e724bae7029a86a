//! The campaign file (SPEC §10) and its expansion into flights.
//!
//! A campaign is a scenario (or mission file) × controllers × grid cells ×
//! seeds. Flights come controller-major, then grid cells (the grid parameter
//! first by name varies slowest), then seeds, so the same position inside each
//! controller's block is the same seed and parameter values: the pairing
//! behind the paired differences of `summary.json`.
//!
//! Uniform and normal draws depend only on the flight's seed and the
//! parameter's name (a SplitMix64 stream, stable across platforms and crate
//! versions), not on the controller or the grid cell: every controller
//! flies the same draws (common random numbers).

use std::path::{Path, PathBuf};

use crate::control::ControllerKind;
use crate::mission::{FileFormat, Mission, MissionFile};
use crate::params::{ParamType, Params};
use crate::scenario::Scenario;

/// What every flight of a campaign flies.
#[derive(Debug, Clone)]
pub enum Target {
    Scenario(Box<Scenario>),
    /// A mission file: its name (as `fly` reports it), the mission and the
    /// sim-time limit, s.
    Mission {
        name: String,
        mission: Box<Mission>,
        time_limit_s: f64,
    },
}

/// How one parameter varies from flight to flight.
#[derive(Debug, Clone, PartialEq)]
pub enum Draw {
    Uniform(f64, f64),
    /// Mean and standard deviation.
    Normal(f64, f64),
    Grid(Vec<f64>),
}

/// A parsed, validated campaign file.
#[derive(Debug, Clone)]
pub struct Campaign {
    pub target: Target,
    pub controllers: Vec<ControllerKind>,
    pub seeds: Vec<u64>,
    /// Fixed overrides of every flight.
    pub params: Vec<(String, f64)>,
    /// Varied parameters, in name order (a TOML table has no order); their
    /// CSV columns and the grid's nesting (first name slowest) follow it.
    pub vary: Vec<(String, Draw)>,
    /// Identifies the campaign (file contents and the scenario it names):
    /// resuming and merging refuse output of another campaign.
    pub fingerprint: String,
}

/// One flight of a campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct Flight {
    pub controller: ControllerKind,
    pub seed: u64,
    /// The varied parameters' values, in [`Campaign::vary`] order.
    pub values: Vec<(String, f64)>,
}

fn field_err(field: &str, msg: impl std::fmt::Display) -> String {
    format!("field {field}: {msg}")
}

fn number(v: &toml::Value, field: &str) -> Result<f64, String> {
    match v {
        toml::Value::Float(f) => Ok(*f),
        toml::Value::Integer(i) => Ok(*i as f64),
        other => Err(field_err(
            field,
            format!("expected a number, found {}", other.type_str()),
        )),
    }
}

fn numbers(v: &toml::Value, field: &str) -> Result<Vec<f64>, String> {
    let arr = v.as_array().ok_or_else(|| {
        field_err(
            field,
            format!("expected an array of numbers, found {}", v.type_str()),
        )
    })?;
    arr.iter()
        .enumerate()
        .map(|(i, x)| number(x, &format!("{field}[{i}]")))
        .collect()
}

fn check_param(name: &str, value: f64, field: &str) -> Result<(), String> {
    let def = Params::def(name).ok_or_else(|| field_err(field, "unknown parameter"))?;
    Params::check(def, value).map_err(|e| field_err(field, e))
}

/// FNV-1a, 64 bit: a stable fingerprint (std's hasher may change).
pub(crate) fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ *b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

impl Campaign {
    /// Loads a campaign file; scenario and mission paths in it are relative
    /// to the file's directory. Errors name the file and the field.
    pub fn load(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::parse(&text, base).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Parses campaign text; `base` resolves relative scenario paths.
    pub fn parse(text: &str, base: &Path) -> Result<Self, String> {
        let table: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        for key in table.keys() {
            if ![
                "scenario",
                "controllers",
                "seeds",
                "params",
                "vary",
                "time_limit_s",
            ]
            .contains(&key.as_str())
            {
                return Err(field_err(key, "unknown field (expected scenario, controllers, seeds, params, vary, time_limit_s)"));
            }
        }
        let scenario = match table.get("scenario") {
            Some(toml::Value::String(s)) => s.clone(),
            Some(other) => {
                return Err(field_err(
                    "scenario",
                    format!("expected a string, found {}", other.type_str()),
                ))
            }
            None => return Err(field_err("scenario", "missing")),
        };
        let time_limit_s = match table.get("time_limit_s") {
            Some(v) => {
                let t = number(v, "time_limit_s")?;
                if !(t.is_finite() && t > 0.0) {
                    return Err(field_err("time_limit_s", "expected a positive number"));
                }
                t
            }
            None => crate::fly::MISSION_TIME_LIMIT_S,
        };
        let (target, scenario_bytes) = load_target(&scenario, base, time_limit_s)?;

        let controllers = match table.get("controllers") {
            None => vec![ControllerKind::DEFAULT],
            Some(v) => {
                let arr = v
                    .as_array()
                    .filter(|a| !a.is_empty())
                    .ok_or_else(|| field_err("controllers", "expected a non-empty array"))?;
                let mut out = Vec::new();
                for (i, c) in arr.iter().enumerate() {
                    let f = format!("controllers[{i}]");
                    let s = c
                        .as_str()
                        .ok_or_else(|| field_err(&f, "expected a controller name"))?;
                    let k: ControllerKind = s.parse().map_err(|e| field_err(&f, e))?;
                    if out.contains(&k) {
                        return Err(field_err(&f, format!("{s} is listed twice")));
                    }
                    out.push(k);
                }
                out
            }
        };

        let seeds = match table.get("seeds") {
            None => vec![1],
            Some(toml::Value::Integer(n)) if *n >= 1 => (1..=*n as u64).collect(),
            Some(toml::Value::Integer(_)) => {
                return Err(field_err("seeds", "expected a count >= 1 or a list"))
            }
            Some(toml::Value::Array(a)) if !a.is_empty() => {
                let mut out = Vec::new();
                for (i, s) in a.iter().enumerate() {
                    let f = format!("seeds[{i}]");
                    let n = s
                        .as_integer()
                        .filter(|n| *n >= 0)
                        .ok_or_else(|| field_err(&f, "expected a non-negative integer"))?;
                    check_param("SIM_SEED", n as f64, &f)?;
                    if out.contains(&(n as u64)) {
                        return Err(field_err(&f, format!("seed {n} is listed twice")));
                    }
                    out.push(n as u64);
                }
                out
            }
            Some(other) => {
                return Err(field_err(
                    "seeds",
                    format!(
                        "expected a count >= 1 or a non-empty list, found {}",
                        other.type_str()
                    ),
                ))
            }
        };
        if let Some(last) = seeds.iter().max() {
            check_param("SIM_SEED", *last as f64, "seeds")?;
        }

        let mut params = Vec::new();
        if let Some(v) = table.get("params") {
            let t = v
                .as_table()
                .ok_or_else(|| field_err("params", "expected a table NAME = value"))?;
            for (name, value) in t {
                let f = format!("params.{name}");
                let x = number(value, &f)?;
                check_param(name, x, &f)?;
                params.push((name.clone(), x));
            }
        }

        let mut vary = Vec::new();
        if let Some(v) = table.get("vary") {
            let t = v
                .as_table()
                .ok_or_else(|| field_err("vary", "expected a table NAME = { ... }"))?;
            for (name, spec) in t {
                let f = format!("vary.{name}");
                vary.push((name.clone(), parse_draw(name, spec, &f)?));
                if params.iter().any(|(n, _)| n == name) {
                    return Err(field_err(&f, "also set in [params]"));
                }
                if name == "SIM_SEED" {
                    return Err(field_err(&f, "the seed is the `seeds` field"));
                }
            }
        }

        let fingerprint = format!(
            "{:016x}",
            fnv1a(&[text.as_bytes(), b"\0", &scenario_bytes].concat())
        );
        Ok(Self {
            target,
            controllers,
            seeds,
            params,
            vary,
            fingerprint,
        })
    }

    /// Every flight, in the campaign's fixed order.
    pub fn flights(&self) -> Vec<Flight> {
        // The grid cells: the cartesian product, first grid parameter slowest.
        let mut cells: Vec<Vec<(usize, f64)>> = vec![Vec::new()];
        for (i, (_, d)) in self.vary.iter().enumerate() {
            if let Draw::Grid(values) = d {
                cells = cells
                    .iter()
                    .flat_map(|c| {
                        values.iter().map(move |v| {
                            let mut c = c.clone();
                            c.push((i, *v));
                            c
                        })
                    })
                    .collect();
            }
        }
        let mut out = Vec::new();
        for &controller in &self.controllers {
            for cell in &cells {
                for &seed in &self.seeds {
                    let values = self
                        .vary
                        .iter()
                        .enumerate()
                        .map(|(i, (name, d))| {
                            let v = match d {
                                Draw::Grid(_) => {
                                    cell.iter().find(|(j, _)| *j == i).map_or(f64::NAN, |c| c.1)
                                }
                                Draw::Uniform(lo, hi) => {
                                    let mut r = SplitMix::for_draw(seed, name);
                                    lo + (hi - lo) * r.unit()
                                }
                                Draw::Normal(mu, sd) => {
                                    let mut r = SplitMix::for_draw(seed, name);
                                    mu + sd * r.normal()
                                }
                            };
                            (name.clone(), v)
                        })
                        .collect();
                    out.push(Flight {
                        controller,
                        seed,
                        values,
                    });
                }
            }
        }
        out
    }
}

fn load_target(
    scenario: &str,
    base: &Path,
    time_limit_s: f64,
) -> Result<(Target, Vec<u8>), String> {
    let builtin = crate::scenario::BUILTIN
        .iter()
        .find(|(n, _)| *n == scenario)
        .map(|(_, t)| t.as_bytes().to_vec());
    if let Some(bytes) = builtin {
        let sc = Scenario::load(scenario).map_err(|e| field_err("scenario", e))?;
        return Ok((Target::Scenario(Box::new(sc)), bytes));
    }
    let path: PathBuf = base.join(scenario);
    let bytes = std::fs::read(&path).map_err(|e| {
        field_err(
            "scenario",
            format!(
                "{}: not a built-in scenario nor a readable file: {e}",
                path.display()
            ),
        )
    })?;
    let shown = path.display().to_string();
    let target = match FileFormat::of(&path) {
        Some(_) => {
            let mission = MissionFile::load(&path)
                .and_then(|f| f.validate(&shown))
                .map_err(|e| field_err("scenario", e))?;
            let name = path
                .file_name()
                .map_or(scenario.to_string(), |n| n.to_string_lossy().into_owned());
            Target::Mission {
                name,
                mission: Box::new(mission),
                time_limit_s,
            }
        }
        None => Target::Scenario(Box::new(
            Scenario::load(&shown).map_err(|e| field_err("scenario", e))?,
        )),
    };
    Ok((target, bytes))
}

fn parse_draw(name: &str, spec: &toml::Value, f: &str) -> Result<Draw, String> {
    let def = Params::def(name).ok_or_else(|| field_err(f, "unknown parameter"))?;
    let t = spec.as_table().filter(|t| t.len() == 1).ok_or_else(|| {
        field_err(
            f,
            "expected one of { uniform = [lo, hi] }, { normal = [mean, sd] }, { grid = [v, ...] }",
        )
    })?;
    let (kind, v) = t.iter().next().expect("one entry");
    let f = format!("{f}.{kind}");
    let xs = numbers(v, &f)?;
    let random = matches!(kind.as_str(), "uniform" | "normal");
    if random && def.kind == ParamType::Int {
        return Err(field_err(
            &f,
            format!("{name} is an integer parameter: use a grid"),
        ));
    }
    if random && xs.len() != 2 {
        return Err(field_err(&f, "expected two numbers"));
    }
    match kind.as_str() {
        "uniform" => {
            if xs[0] >= xs[1] || xs.iter().any(|x| x.is_nan()) {
                return Err(field_err(&f, "expected lo < hi"));
            }
            check_param(name, xs[0], &format!("{f}[0]"))?;
            check_param(name, xs[1], &format!("{f}[1]"))?;
            Ok(Draw::Uniform(xs[0], xs[1]))
        }
        "normal" => {
            if !(xs[1] > 0.0 && xs[1].is_finite()) {
                return Err(field_err(&format!("{f}[1]"), "expected a positive sd"));
            }
            check_param(name, xs[0], &format!("{f}[0]"))?;
            Ok(Draw::Normal(xs[0], xs[1]))
        }
        "grid" => {
            if xs.is_empty() {
                return Err(field_err(&f, "expected at least one value"));
            }
            for (i, x) in xs.iter().enumerate() {
                check_param(name, *x, &format!("{f}[{i}]"))?;
            }
            Ok(Draw::Grid(xs))
        }
        other => Err(field_err(
            &f,
            format!("unknown draw '{other}' (expected uniform, normal or grid)"),
        )),
    }
}

/// SplitMix64 (Steele, Lea & Flood 2014): a tiny generator whose stream is
/// fixed by its definition, for draws and bootstrap resampling that must
/// reproduce anywhere.
pub(crate) struct SplitMix(u64);

impl SplitMix {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed)
    }

    fn for_draw(seed: u64, name: &str) -> Self {
        Self(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ fnv1a(name.as_bytes()))
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1) with 53 bits.
    pub(crate) fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller, one of the pair).
    fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.unit(); // (0, 1]: ln is finite
        let u2 = self.unit();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Uniform index in 0..n (n > 0); the modulo bias is below 2^-40 for
    /// the sample sizes of a campaign.
    pub(crate) fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Campaign, String> {
        Campaign::parse(text, Path::new("."))
    }

    #[test]
    fn expands_controllers_grid_and_seeds_in_order() {
        let c = parse(
            r#"scenario = "hover"
controllers = ["smdo-hinf", "pid"]
seeds = 3
[params]
SIM_NOISE_VAR = 0.001
[vary]
SIM_UNC_PCT = { uniform = [-20, 20] }
MPC_XY_CRUISE = { grid = [1, 2] }
"#,
        )
        .unwrap();
        let f = c.flights();
        assert_eq!(f.len(), 2 * 2 * 3);
        assert_eq!(f[0].controller, ControllerKind::SmdoHinf);
        assert_eq!(f[6].controller, ControllerKind::Pid);
        assert_eq!(
            f.iter().map(|x| x.seed).take(4).collect::<Vec<_>>(),
            [1, 2, 3, 1]
        );
        // Varied parameters in name order: MPC_XY_CRUISE, then SIM_UNC_PCT.
        assert_eq!(f[2].values[0], ("MPC_XY_CRUISE".to_string(), 1.0));
        assert_eq!(f[3].values[0].1, 2.0);
        // The draw depends on the seed only: same for both controllers and cells.
        assert_eq!(f[0].values[1], f[3].values[1]);
        assert_eq!(f[0].values[1], f[6].values[1]);
        assert_ne!(f[0].values[1], f[1].values[1]);
        for x in &f {
            assert!((-20.0..20.0).contains(&x.values[1].1));
        }
    }

    #[test]
    fn normal_draws_have_the_asked_moments() {
        let c = parse(
            "scenario = \"hover\"\nseeds = 4000\n[vary]\nSIM_MASS = { normal = [0.52, 0.02] }\n",
        )
        .unwrap();
        let xs: Vec<f64> = c.flights().iter().map(|f| f.values[0].1).collect();
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!((mean - 0.52).abs() < 0.002, "{mean}");
        assert!((sd - 0.02).abs() < 0.002, "{sd}");
    }

    #[test]
    fn bad_fields_are_named() {
        for (text, field) in [
            ("controllers = [\"pid\"]", "field scenario: missing"),
            ("scenario = \"nope\"", "field scenario"),
            ("scenario = \"hover\"\nseeds = 0", "field seeds"),
            (
                "scenario = \"hover\"\ncontrollers = [\"lqr\"]",
                "field controllers[0]",
            ),
            (
                "scenario = \"hover\"\n[params]\nSIM_FOO = 1",
                "field params.SIM_FOO",
            ),
            (
                "scenario = \"hover\"\n[params]\nSIM_UNC_PCT = 900",
                "field params.SIM_UNC_PCT",
            ),
            (
                "scenario = \"hover\"\n[vary]\nSIM_UNC_PCT = { uniform = [5, 1] }",
                "field vary.SIM_UNC_PCT.uniform",
            ),
            (
                "scenario = \"hover\"\n[vary]\nSIM_UNC_PCT = { beta = [5, 1] }",
                "field vary.SIM_UNC_PCT.beta",
            ),
            ("scenario = \"hover\"\nseed = 3", "field seed"),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(field), "{text}: {e}");
        }
    }
}
