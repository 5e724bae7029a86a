//! The paper's test scenarios as data (`missions/*.toml`): initial state,
//! reference trajectory with its derivatives, parameter overrides
//! (uncertainty, noise, shock), duration and transient window.
//!
//! A reference axis is `offset + amp·cos(omega·t + phase)`, which covers the
//! paper's hover step (constants), sinusoid (x = 2 cos 0.1t) and circle
//! (x = 4 cos 0.1t, y = 4 sin 0.1t = 4 cos(0.1t − π/2)); velocity and
//! acceleration are its exact derivatives. The built-in scenarios are
//! compiled into the binary, so `quadsitl fly hover` works from any folder.

use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;

use crate::msg::{QuadState, Reference};
use crate::params::Params;

/// One axis of a reference: `offset + amp·cos(omega·t + phase)`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisRef {
    pub offset: f64,
    #[serde(default)]
    pub amp: f64,
    /// rad/s
    #[serde(default)]
    pub omega: f64,
    /// rad
    #[serde(default)]
    pub phase: f64,
    /// What evaluation needs, filled by [`TrajectorySpec::prepare`] so that
    /// axes sharing `omega` share one sin/cos per evaluation and nothing
    /// constant is recomputed at every step.
    #[serde(skip)]
    prepared: Option<Prepared>,
}

/// An axis reduced to the numbers its evaluation needs (the same IEEE
/// operations as [`AxisRef::eval`], the constant ones done once).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Prepared {
    /// `offset + amp·cos(phase)`, at rest.
    Constant(f64),
    /// cos(ωt + φ) from (sin ωt, cos ωt) and the cached (sin φ, cos φ);
    /// velocity −amp·ω·sin, acceleration −amp·ω²·cos.
    Moving {
        sin_phase: f64,
        cos_phase: f64,
        /// −amp·ω, m/s (or rad/s)
        vel: f64,
        /// −amp·ω², m/s² (or rad/s²)
        acc: f64,
    },
}

impl AxisRef {
    /// [`AxisRef::eval`] of a prepared axis, reusing `shared` (ω and the
    /// sin/cos of ωt) when an earlier axis turns at the same ω, and leaving
    /// its own there. Always inlined: as a closure in
    /// [`TrajectorySpec::at`] it was inlined or not by the build's
    /// partitioning, 137 instructions per step apart.
    #[inline(always)]
    fn eval_shared(&self, t: f64, shared: &mut Option<(f64, (f64, f64))>) -> (f64, f64, f64) {
        match self.prepared {
            Some(Prepared::Constant(v)) => (v, 0.0, 0.0),
            Some(Prepared::Moving {
                sin_phase: sp,
                cos_phase: cp,
                vel,
                acc,
            }) => {
                let (sw, cw) = match *shared {
                    Some((w, sc)) if w == self.omega => sc,
                    _ => {
                        let sc = crate::math::trig::sin_cos(self.omega * t);
                        *shared = Some((self.omega, sc));
                        sc
                    }
                };
                // sin and cos of ωt + φ by the angle-sum identities.
                let (s, c) = (sw * cp + cw * sp, cw * cp - sw * sp);
                (self.offset + self.amp * c, vel * s, acc * c)
            }
            None => self.eval(t),
        }
    }

    /// Value and its first two time derivatives at `t`.
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        if let Some(Prepared::Constant(v)) = self.prepared {
            // libm's cos cost about 100 instructions per step for the
            // circle's constant z and yaw.
            return (v, 0.0, 0.0);
        }
        if self.is_constant() {
            return (self.offset + self.amp * self.phase.cos(), 0.0, 0.0);
        }
        let arg = self.omega * t + self.phase;
        let (s, c) = crate::math::trig::sin_cos(arg);
        (
            self.offset + self.amp * c,
            -self.amp * self.omega * s,
            -self.amp * self.omega * self.omega * c,
        )
    }

    pub fn is_constant(&self) -> bool {
        self.amp == 0.0 || self.omega == 0.0
    }
}

/// Reference trajectory in world ENU; yaw in ENU convention.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySpec {
    pub x: AxisRef,
    pub y: AxisRef,
    pub z: AxisRef,
    pub yaw: AxisRef,
}

impl AxisRef {
    fn prepare(&mut self) {
        let (sin_phase, cos_phase) = self.phase.sin_cos();
        self.prepared = Some(if self.is_constant() {
            Prepared::Constant(self.offset + self.amp * cos_phase)
        } else {
            let vel = -self.amp * self.omega;
            Prepared::Moving {
                sin_phase,
                cos_phase,
                vel,
                acc: vel * self.omega,
            }
        });
    }
}

impl TrajectorySpec {
    /// Caches what evaluation can share or compute once (the phases'
    /// sin/cos, the constant axes' values, the derivatives' factors).
    pub fn prepare(&mut self) {
        for a in [&mut self.x, &mut self.y, &mut self.z, &mut self.yaw] {
            a.prepare();
        }
    }

    pub fn at(&self, t: f64) -> Reference {
        // The circle's x and y turn at one rate: one sin/cos serves both.
        let mut shared = None;
        let (x, vx, ax) = self.x.eval_shared(t, &mut shared);
        let (y, vy, ay) = self.y.eval_shared(t, &mut shared);
        let (z, vz, az) = self.z.eval_shared(t, &mut shared);
        let (yaw, yaw_rate, _) = self.yaw.eval_shared(t, &mut shared);
        Reference {
            pos_enu: Vector3::new(x, y, z),
            vel_enu: Vector3::new(vx, vy, vz),
            acc_enu: Vector3::new(ax, ay, az),
            yaw,
            yaw_rate,
            attitude: None,
            follow_xy: false,
        }
    }

    /// True for a set-point step (every axis constant): settling time applies.
    pub fn is_step(&self) -> bool {
        self.x.is_constant()
            && self.y.is_constant()
            && self.z.is_constant()
            && self.yaw.is_constant()
    }
}

/// Initial state; omitted vectors are zero.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    /// m, ENU
    pub pos: [f64; 3],
    #[serde(default)]
    pub vel: [f64; 3],
    /// (roll, pitch, yaw), rad
    #[serde(default)]
    pub euler: [f64; 3],
    /// body rates, rad/s
    #[serde(default)]
    pub rates: [f64; 3],
}

impl InitialSpec {
    pub fn state(&self) -> QuadState {
        QuadState {
            pos_enu: self.pos.into(),
            vel_enu: self.vel.into(),
            euler: self.euler.into(),
            omega_flu: self.rates.into(),
        }
    }
}

/// A scenario file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Flight length, s.
    pub duration_s: f64,
    /// Errors are measured after this time, s.
    #[serde(default = "default_transient")]
    pub transient_s: f64,
    pub initial: InitialSpec,
    pub reference: TrajectorySpec,
    /// Parameter overrides, applied over the defaults before `--param`.
    #[serde(default)]
    pub params: toml::Table,
}

fn default_transient() -> f64 {
    10.0
}

/// Scenarios compiled into the binary: (name, file text).
pub const BUILTIN: &[(&str, &str)] = &[
    ("hover", include_str!("../../missions/hover.toml")),
    ("sinusoid", include_str!("../../missions/sinusoid.toml")),
    (
        "sinusoid-lscaled",
        include_str!("../../missions/sinusoid-lscaled.toml"),
    ),
    (
        "sinusoid-noshock",
        include_str!("../../missions/sinusoid-noshock.toml"),
    ),
    ("circle", include_str!("../../missions/circle.toml")),
    (
        "circle-quiet",
        include_str!("../../missions/circle-quiet.toml"),
    ),
    ("hover-ekf", include_str!("../../missions/hover-ekf.toml")),
    (
        "sinusoid-ekf",
        include_str!("../../missions/sinusoid-ekf.toml"),
    ),
    ("circle-ekf", include_str!("../../missions/circle-ekf.toml")),
];

impl Scenario {
    /// Parses scenario text; `origin` names the file in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, String> {
        let mut s: Scenario = toml::from_str(text).map_err(|e| format!("{origin}: {e}"))?;
        s.reference.prepare();
        if !(s.duration_s > 0.0 && s.duration_s.is_finite()) {
            return Err(format!(
                "{origin}: field duration_s: expected a positive number of seconds"
            ));
        }
        if !(s.transient_s >= 0.0 && s.transient_s < s.duration_s) {
            return Err(format!(
                "{origin}: field transient_s: expected 0 <= transient_s < duration_s"
            ));
        }
        // Check the overrides now, so a typo fails before any flight.
        s.apply_params(&mut Params::default())
            .map_err(|e| format!("{origin}: {e}"))?;
        Ok(s)
    }

    /// Loads a built-in scenario by name, or a `.toml` file by path.
    pub fn load(name_or_path: &str) -> Result<Self, String> {
        if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Self::parse(text, &format!("missions/{name_or_path}.toml"));
        }
        let path = Path::new(name_or_path);
        if !path.exists() {
            let names: Vec<_> = BUILTIN.iter().map(|(n, _)| *n).collect();
            return Err(format!(
                "{name_or_path}: no such scenario or file (built-in: {})",
                names.join(", ")
            ));
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Applies the scenario's `[params]` over `p`.
    pub fn apply_params(&self, p: &mut Params) -> Result<(), String> {
        for (name, value) in &self.params {
            let v = match value {
                toml::Value::Float(f) => *f,
                toml::Value::Integer(i) => *i as f64,
                other => {
                    return Err(format!(
                        "field params.{name}: expected a number, found {}",
                        other.type_str()
                    ))
                }
            };
            p.set(name, v)
                .map_err(|e| format!("field params.{name}: {e}"))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_parses() {
        for (name, _) in BUILTIN {
            let s = Scenario::load(name).unwrap();
            assert_eq!(&s.name, name);
        }
    }

    #[test]
    fn shared_evaluation_equals_the_direct_one() {
        let s = Scenario::load("circle").unwrap();
        let mut raw = s.reference;
        for a in [&mut raw.x, &mut raw.y, &mut raw.z, &mut raw.yaw] {
            a.prepared = None;
        }
        for k in 0..100 {
            let t = k as f64 * 0.77;
            let (a, b) = (s.reference.at(t), raw.at(t));
            assert!((a.pos_enu - b.pos_enu).norm() < 1e-12, "{t}");
            assert!((a.acc_enu - b.acc_enu).norm() < 1e-12, "{t}");
        }
    }

    #[test]
    fn circle_reference_derivatives_are_consistent() {
        let s = Scenario::load("circle").unwrap();
        let (t, h) = (7.3, 1e-5);
        let r = s.reference.at(t);
        let fd = (s.reference.at(t + h).pos_enu - s.reference.at(t - h).pos_enu) / (2.0 * h);
        assert!((fd - r.vel_enu).norm() < 1e-8);
        let fa = (s.reference.at(t + h).vel_enu - s.reference.at(t - h).vel_enu) / (2.0 * h);
        assert!((fa - r.acc_enu).norm() < 1e-8);
        assert!((r.pos_enu.xy().norm() - 4.0).abs() < 1e-12);
    }

    #[test]
    fn missing_field_names_file_and_field() {
        let text = "name = \"x\"\nduration_s = 5.0\n[initial]\npos = [0,0,0]\n";
        let e = Scenario::parse(text, "bad.toml").unwrap_err();
        assert!(e.contains("bad.toml") && e.contains("reference"), "{e}");
    }
}
