"""Tracking-error metrics, computed the way `quadsitl fly` reports them
(3-D position error against the reference after the transient window), but
from what a ground station sees: timestamped telemetry samples.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

import numpy as np


@dataclass
class Tracking:
    """What every fly_*.py script prints and writes with --json."""

    script: str
    metric: str  # what the error is measured against (see each script)
    samples: int  # telemetry samples used after the transient
    window_s: list  # [start, end] trajectory time of the samples used
    pos_rms_m: float
    pos_max_m: float
    final_err_m: float | None = None  # error of the last samples (hover)
    yaw_rms_rad: float | None = None
    shock_peak_m: float | None = None
    recovery_s: float | None = None  # shock -> error back under 5 cm for good
    speed: float | None = None  # sim/wall ratio the flight ran at
    extra: dict | None = None

    def summary(self) -> str:
        extra = self.extra or {}
        s = (
            f"{self.script}: tracking error from telemetry ({self.metric}), "
            f"{self.samples} samples over t = {self.window_s[0]:.1f}..{self.window_s[1]:.1f} s: "
            f"RMS {self.pos_rms_m * 100:.2f} cm, max {self.pos_max_m * 100:.2f} cm"
        )
        if self.final_err_m is not None:
            s += f", final {self.final_err_m * 100:.2f} cm"
        if self.yaw_rms_rad is not None:
            s += f", yaw RMS {math.degrees(self.yaw_rms_rad):.2f} deg"
        if extra.get("noise_floor_rms_m"):
            s += (f" (measurement noise alone: {extra['noise_floor_rms_m'] * 100:.2f} cm RMS; "
                  f"1 s average of the error: {extra['smoothed_rms_m'] * 100:.2f} cm RMS)")
        if self.shock_peak_m is not None:
            rec = "never" if self.recovery_s is None else f"{self.recovery_s:.2f} s"
            s += f"; shock peak {self.shock_peak_m * 100:.1f} cm, back within 5 cm after {rec}"
        return s

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)

    def write(self, path) -> None:
        with open(path, "w") as f:
            f.write(self.to_json() + "\n")


def error_norm(pos, ref):
    """Per-sample 3-D Euclidean error between (N, 3) arrays."""
    return np.linalg.norm(np.asarray(pos) - np.asarray(ref), axis=-1)


def circle_error(pos, centre_xy, radius, z):
    """Distance from each (N, 3) position to a horizontal circle: the metric
    for flights whose phase along the circle is the vehicle's own (orbit and
    LOITER_TURNS), where a time-indexed reference would measure the phase."""
    pos = np.asarray(pos)
    d = pos[:, :2] - np.asarray(centre_xy)
    radial = np.linalg.norm(d, axis=1) - radius
    return np.hypot(radial, pos[:, 2] - z)


def window(t, err, t_from, t_to=math.inf):
    """The errors with t_from <= t <= t_to."""
    t = np.asarray(t)
    m = (t >= t_from) & (t <= t_to)
    return t[m], np.asarray(err)[m]


def rms(x) -> float:
    x = np.asarray(x)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def recovery(t, err, t_shock, tol=0.05):
    """Peak error after the shock, and how long after it the error fell below
    `tol` for the rest of the flight (None if it never did)."""
    t = np.asarray(t)
    err = np.asarray(err)
    after = t >= t_shock
    if not after.any():
        return None, None
    ta, ea = t[after], err[after]
    peak = float(ea.max())
    out = np.nonzero(ea >= tol)[0]
    if out.size == 0:
        return peak, 0.0
    last_out = out[-1]
    if last_out == ea.size - 1:
        return peak, None
    return peak, float(ta[last_out + 1] - t_shock)


def smoothed_error(t, pos, ref, window_s: float = 1.0):
    """(t, |moving average of p - r|) over `window_s` of vehicle time.

    With SIM_NOISE_VAR > 0 the daemon's telemetry reports the *measured*
    state (SPEC §4: what the controller sees), so the raw error carries the
    injected noise (sigma = sqrt(var) per axis). Averaging the error vector
    over 1 s (~12 samples at 50 Hz wall, --speed 4) divides the noise by ~3.5
    and leaves the slow tracking error of a 0.1 rad/s trajectory."""
    t = np.asarray(t)
    e = np.asarray(pos) - np.asarray(ref)
    out = np.empty(len(t))
    j = 0
    csum = np.vstack([np.zeros(3), np.cumsum(e, axis=0)])
    for i in range(len(t)):
        while t[i] - t[j] > window_s:
            j += 1
        out[i] = np.linalg.norm((csum[i + 1] - csum[j]) / (i + 1 - j))
    return t, out
