"""The paper's reference trajectories, read from the same `missions/*.toml`
scenario files that `quadsitl fly` flies, so the ground scripts and the daemon
can never disagree on what "the sinusoid" is.

Every axis of a scenario reference is ``offset + amp * cos(omega * t + phase)``
(see `src/scenario/mod.rs`). Positions are in the daemon's frame, ENU (x east,
y north, z up), metres; yaw is ENU yaw (from east, counter-clockwise), rad.
MAVLink is NED outside: `enu_to_ned` / `ned_to_enu` are the only conversions
the scripts use (N = y, E = x, D = -z, yaw_ned = pi/2 - yaw_enu).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .paths import MISSIONS_DIR


@dataclass(frozen=True)
class Axis:
    """One reference axis: ``offset + amp cos(omega t + phase)``."""

    offset: float = 0.0
    amp: float = 0.0
    omega: float = 0.0
    phase: float = 0.0

    def pos(self, t):
        return self.offset + self.amp * np.cos(self.omega * np.asarray(t) + self.phase)

    def vel(self, t):
        return -self.amp * self.omega * np.sin(self.omega * np.asarray(t) + self.phase)

    def acc(self, t):
        return -self.amp * self.omega**2 * np.cos(self.omega * np.asarray(t) + self.phase)


@dataclass(frozen=True)
class Scenario:
    """A paper scenario as the daemon reads it from `missions/<name>.toml`."""

    name: str
    description: str
    duration_s: float
    transient_s: float
    x: Axis
    y: Axis
    z: Axis
    yaw: Axis
    initial_pos: tuple = (0.0, 0.0, 0.0)
    initial_euler: tuple = (0.0, 0.0, 0.0)
    params: dict = field(default_factory=dict)

    # --- reference in ENU -------------------------------------------------
    def pos_enu(self, t):
        """Reference position (x, y, z) ENU in m; arrays broadcast over t."""
        return np.stack(np.broadcast_arrays(self.x.pos(t), self.y.pos(t), self.z.pos(t)), axis=-1)

    def vel_enu(self, t):
        return np.stack(np.broadcast_arrays(self.x.vel(t), self.y.vel(t), self.z.vel(t)), axis=-1)

    def acc_enu(self, t):
        return np.stack(np.broadcast_arrays(self.x.acc(t), self.y.acc(t), self.z.acc(t)), axis=-1)

    def yaw_enu(self, t):
        return self.yaw.pos(t)

    # --- the same in NED, as MAVLink setpoints want it --------------------
    def setpoint_ned(self, t: float):
        """(pos_ned, vel_ned, acc_ned, yaw_ned) at trajectory time t (scalar)."""
        p = enu_to_ned(self.pos_enu(t))
        v = enu_to_ned(self.vel_enu(t))
        a = enu_to_ned(self.acc_enu(t))
        return p, v, a, yaw_enu_to_ned(float(self.yaw_enu(t)))

    @property
    def is_setpoint(self) -> bool:
        """True for the hover scenario: no axis moves."""
        return all(a.amp == 0.0 or a.omega == 0.0 for a in (self.x, self.y, self.z, self.yaw))

    @property
    def shock(self) -> dict | None:
        """The SIM_SHOVE_* parameters of the scenario, or None without a shock."""
        shove = {k: v for k, v in self.params.items() if k.startswith("SIM_SHOVE_")}
        if shove.get("SIM_SHOVE_T", -1.0) < 0:
            return None
        return shove


def _axis(d: dict | None) -> Axis:
    d = d or {}
    return Axis(
        offset=float(d.get("offset", 0.0)),
        amp=float(d.get("amp", 0.0)),
        omega=float(d.get("omega", 0.0)),
        phase=float(d.get("phase", 0.0)),
    )


def load(name_or_path: str | Path) -> Scenario:
    """Load a scenario by name (`hover`, `sinusoid`, `circle`, …) or path."""
    p = Path(name_or_path)
    if not p.suffix:
        p = MISSIONS_DIR / f"{name_or_path}.toml"
    with open(p, "rb") as f:
        d = tomllib.load(f)
    ref = d.get("reference", {})
    ini = d.get("initial", {})
    return Scenario(
        name=d.get("name", p.stem),
        description=d.get("description", ""),
        duration_s=float(d["duration_s"]),
        transient_s=float(d.get("transient_s", 10.0)),
        x=_axis(ref.get("x")),
        y=_axis(ref.get("y")),
        z=_axis(ref.get("z")),
        yaw=_axis(ref.get("yaw")),
        initial_pos=tuple(ini.get("pos", (0.0, 0.0, 0.0))),
        initial_euler=tuple(ini.get("euler", (0.0, 0.0, 0.0))),
        params={k: float(v) for k, v in d.get("params", {}).items()},
    )


# --- frames -----------------------------------------------------------------

def enu_to_ned(v):
    """(x east, y north, z up) -> (north, east, down); works on (..., 3) arrays."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v):
    """(north, east, down) -> (x east, y north, z up)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def wrap_pi(a):
    """Wrap an angle (or array) to (-pi, pi]."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def yaw_enu_to_ned(yaw_enu):
    """ENU yaw (from east, CCW) -> NED yaw (from north, CW): pi/2 - yaw."""
    return wrap_pi(math.pi / 2 - np.asarray(yaw_enu))


def yaw_ned_to_enu(yaw_ned):
    return wrap_pi(math.pi / 2 - np.asarray(yaw_ned))


# --- the local tangent plane around home -------------------------------------
# A flat-earth (local tangent plane) conversion on the WGS-84 ellipsoid: the
# paper's trajectories span a few metres, where its error is micrometres, far
# below the 1e-7 deg (~1 cm) quantisation of MAVLink's integer lat/lon.

_A = 6378137.0  # WGS-84 semi-major axis, m
_F = 1 / 298.257223563
_E2 = _F * (2 - _F)


def _radii(lat_deg: float):
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1 - _E2 * s * s)
    r_n = _A * (1 - _E2) / w**3  # meridian radius of curvature
    r_e = _A / w  # prime-vertical radius of curvature
    return r_n, r_e


def ned_to_global(north: float, east: float, down: float, home):
    """Local NED offset from home (lat, lon, alt_amsl) -> (lat, lon, alt_amsl)."""
    lat0, lon0, alt0 = home
    r_n, r_e = _radii(lat0)
    lat = lat0 + math.degrees(north / r_n)
    lon = lon0 + math.degrees(east / (r_e * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - down


def global_to_ned(lat: float, lon: float, alt: float, home):
    lat0, lon0, alt0 = home
    r_n, r_e = _radii(lat0)
    north = math.radians(lat - lat0) * r_n
    east = math.radians(lon - lon0) * r_e * math.cos(math.radians(lat0))
    return north, east, alt0 - alt
