"""What every `sitl/fly_*.py` script shares: its command line, and either
connecting to a daemon that is already running or starting one for the
flight (and always stopping the one it started).

Command line:
    --connect URL    the flight link of a running daemon (pymavlink URL for
                     pymavlink scripts, MAVSDK URL for MAVSDK scripts);
                     without it the script starts `quadsitl run` itself
    --telemetry URL  the pymavlink link the tracking error is measured on
                     (MAVSDK scripts; default: the daemon's GCS link)
    --speed X        sim/wall speed of the daemon the script starts (and the
                     first guess of the sim clock's rate when connecting)
    --json FILE      write the tracking result as JSON
    --log-dir DIR    where a started daemon writes its records (default logs/)
    --tlog FILE      write the measuring link's telemetry as a .tlog
    --qgc            a started daemon also sends to 127.0.0.1:14550, so
                     QGroundControl shows the flight
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from .daemon import Daemon, install_sigterm_handler
from .link import Vehicle

# Default links of a daemon started without flags (SPEC §3). pymavlink talks
# to the GCS link through its local port 18570, so it never needs to bind
# 14550 and QGroundControl can keep it.
DEFAULT_PYMAVLINK = "udpout:127.0.0.1:18570"
DEFAULT_MAVSDK = "udpin://0.0.0.0:14540"


# Message id -> wall-clock Hz requested on the measuring link.
TELEMETRY_RATES = {
    32: 50.0,   # LOCAL_POSITION_NED: the samples the error is computed from
    30: 50.0,   # ATTITUDE
    85: 25.0,   # POSITION_TARGET_LOCAL_NED: the daemon's reference
}


def parser(description: str, *, mavsdk: bool) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--connect", metavar="URL",
                    help=("MAVSDK URL of a running daemon, e.g. " + DEFAULT_MAVSDK) if mavsdk else
                    ("pymavlink URL of a running daemon, e.g. " + DEFAULT_PYMAVLINK + " or udpin:0.0.0.0:14550"))
    if mavsdk:
        ap.add_argument("--telemetry", metavar="URL",
                        help=f"pymavlink URL the error is measured on (default with --connect: {DEFAULT_PYMAVLINK})")
    ap.add_argument("--speed", type=float, default=1.0, help="sim/wall speed factor (default 1)")
    ap.add_argument("--json", metavar="FILE", help="write the tracking result as JSON")
    ap.add_argument("--log-dir", metavar="DIR", default="logs",
                    help="records directory of a started daemon (default: logs/, as the daemon's)")
    ap.add_argument("--controller", help="controller of a started daemon (smdo-hinf|pid)")
    ap.add_argument("--tlog", metavar="FILE", help="write the received telemetry as a .tlog (ground side)")
    ap.add_argument("--qgc", action="store_true", help="a started daemon also streams to QGC on 127.0.0.1:14550")
    ap.add_argument("--timeout", type=float, default=300.0, help="give up after this many wall seconds")
    ap.add_argument("--sensors", type=int, choices=(0, 1),
                    help=("SIM_SENSORS of a started daemon: 0 the paper's measurement (truth plus noise), "
                          "1 the sensor suite and the EKF (default: what the scenario file sets; 0 for missions)"))
    return ap


def startup_params(args, scenario_params: dict, default_sensors: float = 1.0) -> dict:
    """Start-up parameters of a started daemon: the measurement the script
    means (`--sensors`, else the scenario's SIM_SENSORS) said explicitly,
    since the daemon's own default is the sensor suite."""
    sensors = args.sensors if args.sensors is not None else scenario_params.get("SIM_SENSORS", default_sensors)
    return {"SIM_SENSORS": float(sensors)}


@contextlib.contextmanager
def session(args, *, mavsdk: bool, params: dict | None = None):
    """Yields (daemon or None, flight URL, telemetry Vehicle).

    For pymavlink scripts the telemetry Vehicle is the flight link itself;
    for MAVSDK scripts it is a second, pymavlink, link on the GCS side that
    records timestamped LOCAL_POSITION_NED (MAVSDK's telemetry carries no
    vehicle timestamps)."""
    install_sigterm_handler()
    daemon = None
    vehicle = None
    try:
        if args.connect:
            url = args.connect
            tel_url = (getattr(args, "telemetry", None) or DEFAULT_PYMAVLINK) if mavsdk else url
        else:
            extra = ["--link", "udpout:127.0.0.1:14550"] if args.qgc else []
            daemon = Daemon(args.speed, params=params, log_dir=Path(args.log_dir).resolve(),
                            controller=args.controller, extra_args=extra)
            print(f"starting: {' '.join(daemon.command())}", file=sys.stderr)
            daemon.start()
            url = daemon.api_mavsdk if mavsdk else daemon.gcs_pymavlink
            tel_url = daemon.gcs_pymavlink
        vehicle = Vehicle(tel_url, speed_hint=args.speed, daemon=daemon, tlog=args.tlog)
        vehicle.wait_heartbeat(20)
        # The daemon streams position at 10 Hz wall by default; at --speed 4
        # that is one sample per 0.4 s of flight. Ask for what the error
        # measurement and the figures need (SET_MESSAGE_INTERVAL, wall Hz).
        for msg_id in TELEMETRY_RATES:
            vehicle.set_rate(msg_id, TELEMETRY_RATES[msg_id])
        yield daemon, url, vehicle
    finally:
        if vehicle is not None:
            vehicle.close()
        if daemon is not None:
            daemon.stop()
            if daemon.log_dir.is_dir():
                print(f"records: {daemon.log_dir}", file=sys.stderr)


def finish(result, args) -> int:
    print(result.summary())
    if args.json:
        result.write(args.json)
    return 0


def run(main, argv=None) -> int:
    """Run a script's main(); a refused command, a timeout or a dead daemon
    ends it with one line saying what failed (exit 1), not a traceback."""
    from mavsdk.exceptions import MavsdkError

    from .daemon import DaemonDied
    from .link import CommandError

    name = Path(sys.argv[0]).name
    try:
        return main(argv)
    except (MavsdkError, CommandError, TimeoutError, DaemonDied, RuntimeError) as e:
        print(f"{name}: flight failed: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
