"""Streaming a paper trajectory through MAVSDK offboard, with velocity and
acceleration feed-forward (the SMDO's r' and r'' terms), on the vehicle's
simulation clock.

The trajectory clock is the vehicle's: t = sim_time - t0, where sim_time is
estimated from LOCAL_POSITION_NED.time_boot_ms (see `link.SimClock`). So at
`--speed 4` the script sends the reference of the *simulated* instant, and the
error measured afterwards from the same timestamps is the controller's, not
an artefact of the wall clock.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np

from . import metrics

# MAVSDK re-sends the last setpoint at 20 Hz by itself; we send a fresh one
# at 50 Hz wall so that, at --speed 4, the reference still advances every
# 80 ms of sim time (1.6 cm at the sinusoid's 0.2 m/s peak speed).
STREAM_HZ = 50.0
# Before t = 0 the vehicle is brought onto r(0) and held there: the paper's
# runs start 2-4 m off the reference, which saturates the tilt and makes the
# transient depend on the flight path of the approach, not on the controller.
APPROACH_TOL_M = 0.05
LEAD_S = 1.0  # sim time between scheduling t0 and reaching it (shock set-up)


def _sp(sc, t, hold=False):
    """MAVSDK setpoint of r(t); hold: r(0)'s position and yaw at rest."""
    from mavsdk.asyncio.plugins.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw

    p, v, a, yaw = sc.setpoint_ned(t)
    if hold:
        v, a = v * 0.0, a * 0.0
    yd = math.degrees(float(yaw))
    return (PositionNedYaw(float(p[0]), float(p[1]), float(p[2]), yd),
            VelocityNedYaw(float(v[0]), float(v[1]), float(v[2]), yd),
            AccelerationNed(float(a[0]), float(a[1]), float(a[2])))


class RestoredParams:
    """Sets parameters for a flight and puts the old values back at the end,
    so a script flown against a running daemon leaves its SIM_* as it found
    them (the uncertainty, noise and shock are this flight's, not the next)."""

    def __init__(self, param):
        self.param = param
        self.old = {}

    async def set(self, name: str, value: float) -> None:
        if name not in self.old:
            self.old[name] = await self.param.get_param_float(name)
        await set_param(self.param, name, value)

    async def __aenter__(self):
        return self

    async def __aexit__(self, *exc):
        for name, value in reversed(list(self.old.items())):
            try:
                await set_param(self.param, name, value)
            except Exception:  # the daemon may be gone; the flight's error matters more
                pass


async def set_param(param, name: str, value: float) -> None:
    """PARAM_SET through MAVSDK, as a float (every SIM_* is REAL32)."""
    await param.set_param_float(name, float(value))
    got = await param.get_param_float(name)
    if not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-9):
        raise RuntimeError(f"{name}: set {value}, daemon reports {got}")


async def stream(drone, v, sc, duration: float, *, shock: dict | None = None,
                 params: RestoredParams | None = None, approach_timeout: float = 30.0,
                 log=print) -> float:
    """Fly `sc` for `duration` s of trajectory time; returns t0 (sim s).

    `shock`: the scenario's SIM_SHOVE_* dict; SIM_SHOVE_T in it is trajectory
    time and is rescheduled to t0 + that on the vehicle's clock."""
    from mavsdk.asyncio.plugins.offboard import OffboardAsync

    off = OffboardAsync(drone)
    await off.set_position_velocity_acceleration_ned(*_sp(sc, 0.0, hold=True))
    await off.start()
    log("offboard started; approaching r(0)")

    start = v.sim_time()
    p0 = np.array(sc.pos_enu(0.0))
    settled_since = None
    while True:
        v._check_daemon()
        now = v.sim_time()
        err = float(np.linalg.norm(v.position_enu() - p0))
        if err < APPROACH_TOL_M:
            settled_since = settled_since if settled_since is not None else now
            if now - settled_since >= 1.0:
                break
        else:
            settled_since = None
        if now - start > approach_timeout:
            log(f"approach: still {err:.3f} m off r(0) after {approach_timeout:.0f} s, starting anyway")
            break
        await off.set_position_velocity_acceleration_ned(*_sp(sc, 0.0, hold=True))
        await asyncio.sleep(1 / STREAM_HZ)

    t0 = v.sim_time() + LEAD_S
    if shock:
        for k, val in shock.items():
            if k != "SIM_SHOVE_T":
                await params.set(k, val)
        await params.set("SIM_SHOVE_T", t0 + shock["SIM_SHOVE_T"])
        log(f"shock scheduled at trajectory t = {shock['SIM_SHOVE_T']:.1f} s (sim {t0 + shock['SIM_SHOVE_T']:.2f} s)")
    log(f"trajectory '{sc.name}' starts at sim t = {t0:.2f} s for {duration:.0f} s")
    last_print = -10.0
    while True:
        v._check_daemon()
        t = v.sim_time() - t0
        if t >= duration:
            break
        await off.set_position_velocity_acceleration_ned(*_sp(sc, max(t, 0.0), hold=t < 0))
        if t - last_print >= 10.0:
            last_print = t
            e = float(np.linalg.norm(v.position_enu() - sc.pos_enu(max(t, 0.0))))
            log(f"  t = {t:5.1f} s  error {e * 100:6.2f} cm")
        await asyncio.sleep(1 / STREAM_HZ)
    # Hold where the trajectory ended rather than leaving Offboard mid-motion.
    await off.stop()
    return t0


def tracking(v, sc, t0: float, duration: float, script: str, shock_t: float | None = None,
             transient: float | None = None) -> metrics.Tracking:
    """Error of LOCAL_POSITION_NED against r(t - t0), after the transient."""
    s = [x for x in v.samples if t0 <= x.t <= t0 + duration]
    t = np.array([x.t - t0 for x in s])
    pos = np.array([x.pos for x in s])
    err = metrics.error_norm(pos, sc.pos_enu(t))
    tr = sc.transient_s if transient is None else transient
    if shock_t is not None:
        # The tracking figure excludes the shock and its recovery: those are
        # reported separately as the peak and the recovery time.
        tw1, ew1 = metrics.window(t, err, tr, shock_t)
        peak, rec = metrics.recovery(t, err, shock_t)
        rec_end = shock_t + (rec if rec is not None else duration)
        tw2, ew2 = metrics.window(t, err, rec_end)
        tw, ew = np.concatenate([tw1, tw2]), np.concatenate([ew1, ew2])
    else:
        tw, ew = metrics.window(t, err, tr)
        peak = rec = None
    return metrics.Tracking(
        script=script, metric=f"3-D distance to r(t) of scenario '{sc.name}'"
        + (" (shock recovery excluded from RMS/max)" if shock_t is not None else ""),
        samples=int(tw.size), window_s=[float(tw[0]), float(tw[-1])] if tw.size else [0.0, 0.0],
        pos_rms_m=metrics.rms(ew), pos_max_m=float(ew.max()) if ew.size else math.nan,
        shock_peak_m=peak, recovery_s=rec, speed=v.clock.rate(),
        extra={"rms_all_after_transient_m": metrics.rms(metrics.window(t, err, tr)[1]),
               "t_of_max_s": float(tw[np.argmax(ew)]) if ew.size else None,
               "smoothed_rms_m": metrics.rms(metrics.window(*metrics.smoothed_error(t, pos, sc.pos_enu(t)), tr)[1]),
               "final_err_m": float(err[-1]) if err.size else None},
    )
