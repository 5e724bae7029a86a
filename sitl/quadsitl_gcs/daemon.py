"""Start and stop `quadsitl run` for scripts and tests.

    with Daemon(speed=4) as d:
        m = mavutil.mavlink_connection(d.gcs_pymavlink)   # udpin:0.0.0.0:<gcs>
        async with Mavsdk(...) as sdk: await sdk.add_any_connection(d.api_mavsdk)

Ports. By default the daemon gets two `--link udpout:127.0.0.1:<port>` on
ports the OS just reported free, so several daemons (parallel test runs, a
colleague's daemon on the PX4 defaults) never collide; clients bind those
ports (`udpin`), exactly as QGC binds 14550 and MAVSDK 14540. With
`instance=N` it uses the SPEC §3 defaults instead (GCS 14550+N, API 14540+N),
which is what a user without flags gets, and what issue 4 tests.

Lifetime. The daemon runs in its own process group; `stop()` (or leaving the
`with`, or interpreter exit through `atexit`, or SIGTERM to the script) sends
SIGTERM, then SIGKILL after a grace period. `check()` raises `DaemonDied` with
the daemon's stderr when it has exited, and `start()` raises it when the
daemon dies or stays silent instead of sending its first HEARTBEAT.
"""

from __future__ import annotations

import atexit
import shutil
import signal
import sys
import tempfile
import weakref
from pathlib import Path

from .paths import REPO_DIR, quadsitl_bin

# The launcher is the wheel's (python/quadsitl): one implementation for the
# pytest fixture users get and for this suite, taken from the checkout.
sys.path.insert(0, str(REPO_DIR / "python"))
from quadsitl import Vehicle, VehicleDied, _bind_if_free, free_udp_port  # noqa: E402

__all__ = ["Daemon", "DaemonDied", "free_udp_port", "free_instance", "install_sigterm_handler",
           "running_daemon_pids", "RUN_TAG"]

# Every Daemon still running, so atexit can stop the ones a crashing script
# or test forgot; weak, so a stopped and dropped Daemon is not kept alive.
_RUNNING: "weakref.WeakSet[Daemon]" = weakref.WeakSet()

# The daemon exited (or never came up): `.returncode`, `.stderr`.
DaemonDied = VehicleDied


def _udp_free(port: int) -> bool:
    s = _bind_if_free(port)
    if s is None:
        return False
    s.close()
    return True


def free_instance(lo: int = 1, hi: int = 9) -> int:
    """An instance N whose own default ports (14540/14580/18570 + N) are all
    free. PX4 caps the API port at 14549, so N <= 9."""
    for n in range(lo, hi + 1):
        if all(_udp_free(p + n) for p in (14540, 14580, 18570)):
            return n
    raise RuntimeError("no free quadsitl instance in 1..9 (ports 145x0+N busy)")


class Daemon(Vehicle):
    """One `quadsitl run` of this checkout's release build, and the ports its
    clients use; `quadsitl.Vehicle` with the suite's extras (SPEC §3
    instance ports, --mission, --controller, records in a temporary dir)."""

    def __init__(
        self,
        speed: float | str = 1.0,
        *,
        instance: int | None = None,
        params: dict | None = None,
        log_dir: str | Path | None = None,
        mission: str | Path | None = None,
        controller: str | None = None,
        extra_args: list | tuple = (),
        binary: str | Path | None = None,
        startup_timeout: float = 20.0,
        keep_logs: bool = False,
        state_dir: str | Path | None = None,
    ):
        # Without log_dir the records go to a temporary directory, removed at
        # stop() unless keep_logs (tests that read records pass their own dir).
        self._own_log_dir = log_dir is None
        self.keep_logs = keep_logs
        extra = [str(a) for a in extra_args]
        if mission:
            extra = ["--mission", str(mission)] + extra
        if controller:
            extra = ["--controller", controller] + extra
        # Without state_dir the daemon keeps nothing (--no-state): test runs
        # never share state nor write state/ in the repository.
        super().__init__(
            speed, params=params, extra_args=extra, startup_timeout=startup_timeout,
            binary=binary or quadsitl_bin(), state_dir=state_dir, cwd=REPO_DIR,
            log_dir=log_dir or tempfile.mkdtemp(prefix="quadsitl-logs-"))
        self.instance = instance
        self.mission = mission
        self.controller = controller
        if instance is not None:
            # As PX4 SITL: the GCS link always sends to 14550 (from 18570+N),
            # the API link to 14540+N (from 14580+N).
            self.gcs_port = 14550
            self.api_port = 14540 + instance

    # --- client URLs ---------------------------------------------------------
    @property
    def gcs_pymavlink(self) -> str:
        """pymavlink URL for the GCS link (what QGC binds: 14550 by default)."""
        return f"udpin:0.0.0.0:{self.gcs_port}"

    @property
    def api_pymavlink(self) -> str:
        return f"udpin:0.0.0.0:{self.api_port}"

    @property
    def api_mavsdk(self) -> str:
        """MAVSDK URL for the API/offboard link (14540 by default)."""
        return self.mavsdk_url

    @property
    def gcs_mavsdk(self) -> str:
        return self.gcs_mavsdk_url

    @property
    def sysid(self) -> int:
        return 1 + (self.instance or 0)

    # --- process -------------------------------------------------------------
    def link_args(self) -> list[str]:
        if self.instance is None:
            return super().link_args()
        return ["--instance", str(self.instance)]

    def start(self) -> "Daemon":
        if not self.binary.exists():
            raise FileNotFoundError(f"{self.binary}: not built (run `cargo build --release`)")
        super().start()
        return self

    def _started(self) -> None:
        _RUNNING.add(self)

    def _stopped(self) -> None:
        _RUNNING.discard(self)
        if self._own_log_dir and not self.keep_logs:
            shutil.rmtree(self.log_dir, ignore_errors=True)  # our temporary records dir


def _stop_all() -> None:
    for d in list(_RUNNING):
        d.stop(grace_s=2.0)


atexit.register(_stop_all)


def install_sigterm_handler() -> None:
    """Make SIGTERM to a script run atexit (Python's default SIGTERM kills the
    interpreter without it), so a killed script takes its daemon along."""
    def handler(signum, frame):
        raise SystemExit(128 + signum)
    signal.signal(signal.SIGTERM, handler)


# Environment variable a test process sets to tag the daemons it starts
# (inherited by them and by the scripts it runs): with several pytest-xdist
# workers, each one's "no daemon left behind" sees its own daemons only.
RUN_TAG = "QUADSITL_TEST_RUN"


def _tagged(pid: str, tag: str) -> bool:
    try:
        env = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    except OSError:
        return False
    return f"{RUN_TAG}={tag}".encode() in env


def running_daemon_pids(tag: str | None = None) -> list[int]:
    """PIDs of `quadsitl run` processes started from this repository's binary
    by this user (for the suite's "no daemon left behind" check); with `tag`,
    only those whose environment has RUN_TAG=tag."""
    binary = str(quadsitl_bin().resolve())
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            argv = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if len(argv) > 1 and argv[0].decode(errors="ignore") == binary and argv[1] == b"run":
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            # Zombies are reaped already-dead processes.
            if ") Z" not in stat and (tag is None or _tagged(d.name, tag)):
                pids.append(int(d.name))
    return pids
