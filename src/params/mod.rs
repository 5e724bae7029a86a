//! Parameter store over the single table of [`table::PARAMS`].
//!
//! [`Params`] holds one value per table row (index = MAVLink `param_index`).
//! Every write goes through [`Params::set`], which refuses unknown names,
//! non-finite values, non-integers for integer parameters and out-of-range
//! values with a reason; nothing is ever clamped silently. Cores read typed
//! configuration structs built from a `Params` (e.g. `model::VehicleParams`),
//! so the hot path never looks names up.

pub mod table;

use std::fmt::Write as _;
use std::path::Path;

pub use table::{Apply, ParamDef, ParamType, PARAMS};

/// Why a parameter write was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("unknown parameter {0}")]
    Unknown(String),
    #[error("{name}: {value} is out of range [{min}, {max}]")]
    OutOfRange {
        name: &'static str,
        value: f64,
        min: f64,
        max: f64,
    },
    #[error("{name}: {value} is not an integer")]
    NotInteger { name: &'static str, value: f64 },
    #[error("{name}: value is not a finite number")]
    NotFinite { name: &'static str },
    #[error("{0}")]
    Syntax(String),
}

/// Current values of every parameter, in table order.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    values: Vec<f64>,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            values: PARAMS.iter().map(|p| p.default).collect(),
        }
    }
}

impl Params {
    /// Number of parameters (MAVLink `param_count`).
    pub fn count(&self) -> usize {
        self.values.len()
    }

    /// Table index of `name`, if it exists.
    pub fn index_of(name: &str) -> Option<usize> {
        PARAMS.iter().position(|p| p.name == name)
    }

    /// Declaration of `name`.
    pub fn def(name: &str) -> Option<&'static ParamDef> {
        PARAMS.iter().find(|p| p.name == name)
    }

    /// Value by name. Panics on an unknown name: callers inside the crate use
    /// names from the table, so an unknown one is a programming error caught
    /// by every test that builds a configuration.
    pub fn get(&self, name: &str) -> f64 {
        match Self::index_of(name) {
            Some(i) => self.values[i],
            None => panic!("parameter {name} is not declared in params::table"),
        }
    }

    /// Value by table index.
    pub fn get_index(&self, index: usize) -> Option<f64> {
        self.values.get(index).copied()
    }

    /// Validates `value` against `def` without storing it.
    pub fn check(def: &'static ParamDef, value: f64) -> Result<(), ParamError> {
        if !value.is_finite() {
            return Err(ParamError::NotFinite { name: def.name });
        }
        if def.kind == ParamType::Int && value.fract() != 0.0 {
            return Err(ParamError::NotInteger {
                name: def.name,
                value,
            });
        }
        if value < def.min || value > def.max {
            return Err(ParamError::OutOfRange {
                name: def.name,
                value,
                min: def.min,
                max: def.max,
            });
        }
        Ok(())
    }

    /// Sets `name` to `value` after validation; on error the old value stays.
    pub fn set(&mut self, name: &str, value: f64) -> Result<usize, ParamError> {
        let idx = Self::index_of(name).ok_or_else(|| ParamError::Unknown(name.to_string()))?;
        let def = &PARAMS[idx];
        // Floats travel as f32 over MAVLink; storing the f32-rounded value
        // keeps the echo bit-identical to what a client sent.
        let value = match def.kind {
            ParamType::Float => value as f32 as f64,
            ParamType::Int => value,
        };
        Self::check(def, value)?;
        self.values[idx] = value;
        Ok(idx)
    }

    /// Applies `NAME=VALUE` (the `--param` syntax).
    pub fn set_assignment(&mut self, text: &str) -> Result<usize, ParamError> {
        let (name, value) = text
            .split_once('=')
            .ok_or_else(|| ParamError::Syntax(format!("'{text}': expected NAME=VALUE")))?;
        let name = name.trim();
        let value: f64 = value.trim().parse().map_err(|_| {
            ParamError::Syntax(format!("{name}: '{}' is not a number", value.trim()))
        })?;
        self.set(name, value)
    }

    /// Loads a QGC `.params` file (tab-separated `sysid compid name value type`,
    /// `#` comments). Errors name the file and line.
    pub fn load_qgc_file(&mut self, path: &Path) -> Result<usize, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        let mut staged = self.clone();
        let mut n = 0;
        for (lineno, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cols: Vec<&str> = line.split_whitespace().collect();
            let (name, value) = match cols.len() {
                // QGC: sysid compid name value type
                5 => (cols[2], cols[3]),
                // MAVProxy / ArduPilot style: name value
                2 => (cols[0], cols[1]),
                _ => {
                    return Err(format!(
                        "{}:{}: expected 'sysid compid NAME VALUE TYPE' or 'NAME VALUE'",
                        path.display(),
                        lineno + 1
                    ))
                }
            };
            let value: f64 = value.parse().map_err(|_| {
                format!(
                    "{}:{}: {name}: '{value}' is not a number",
                    path.display(),
                    lineno + 1
                )
            })?;
            staged
                .set(name, value)
                .map_err(|e| format!("{}:{}: {e}", path.display(), lineno + 1))?;
            n += 1;
        }
        *self = staged;
        Ok(n)
    }

    /// The parameter table as plain text (for `quadsitl params`).
    pub fn table_text() -> String {
        let mut s = String::new();
        for p in PARAMS {
            let _ = writeln!(
                s,
                "{:<16} {:>12} [{} .. {}] {:<9} {} (live: {})",
                p.name,
                fmt_value(p, p.default),
                fmt_value(p, p.min),
                fmt_value(p, p.max),
                p.unit,
                p.desc,
                p.apply.as_str()
            );
        }
        s
    }

    /// The README's parameter section (for `quadsitl params --markdown`).
    pub fn table_markdown() -> String {
        let mut s = String::from(
            "| name | type | default | min | max | unit | a live change reaches | description |\n|---|---|---|---|---|---|---|---|\n",
        );
        for p in PARAMS {
            let kind = match p.kind {
                ParamType::Float => "float",
                ParamType::Int => "int",
            };
            let _ = writeln!(
                s,
                "| `{}` | {} | {} | {} | {} | {} | {} | {} |",
                p.name,
                kind,
                fmt_value(p, p.default),
                fmt_value(p, p.min),
                fmt_value(p, p.max),
                p.unit,
                p.apply.as_str(),
                p.desc.replace('|', "\\|")
            );
        }
        s
    }
}

fn fmt_value(p: &ParamDef, v: f64) -> String {
    match p.kind {
        ParamType::Int => format!("{}", v as i64),
        ParamType::Float => format!("{v}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_well_formed() {
        for (k, p) in PARAMS.iter().enumerate() {
            assert!(p.name.len() <= 16, "{} longer than 16", p.name);
            assert!(
                p.name.starts_with(p.group),
                "{} not in group {}",
                p.name,
                p.group
            );
            assert!(
                p.min <= p.default && p.default <= p.max,
                "{} default out of range",
                p.name
            );
            assert!(Params::check(p, p.default).is_ok(), "{}", p.name);
            // The loop's parameters never reach the commander.
            assert!(
                p.group != "SIM" || !p.apply.flight_stack(),
                "{} routed to the flight stack",
                p.name
            );
            assert_eq!(
                Params::index_of(p.name),
                Some(k),
                "{} declared twice",
                p.name
            );
        }
    }

    #[test]
    fn refuses_with_reason_and_keeps_old_value() {
        let mut p = Params::default();
        let old = p.get("SIM_UNC_PCT");
        let e = p.set("SIM_UNC_PCT", 1000.0).unwrap_err();
        assert!(e.to_string().contains("out of range"), "{e}");
        assert_eq!(p.get("SIM_UNC_PCT"), old);
        assert!(matches!(p.set("NOPE", 1.0), Err(ParamError::Unknown(_))));
        assert!(matches!(
            p.set("SIM_SEED", 1.5),
            Err(ParamError::NotInteger { .. })
        ));
        assert!(matches!(
            p.set("SIM_MASS", f64::NAN),
            Err(ParamError::NotFinite { .. })
        ));
        p.set_assignment("SIM_UNC_PCT=30").unwrap();
        assert_eq!(p.get("SIM_UNC_PCT"), 30.0);
        assert!(p.set_assignment("SIM_UNC_PCT").is_err());
    }
}
