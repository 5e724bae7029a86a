"""quadsitl for Python test suites: the daemon binary this wheel installed,
and a launcher for it (`Vehicle`) that the `quadsitl_vehicle` pytest
fixture (quadsitl.pytest_plugin) is built on. The repository's own
ground-station suite (sitl/quadsitl_gcs/daemon.py) builds on it too.

    with Vehicle(speed=10, workdir=tmp_path) as v:
        drone = mavsdk.System(); await drone.connect(v.mavsdk_url)

Ports. The daemon gets `--link udpout:127.0.0.1:<port>` for a GCS and an API
link on free ports below the kernel's ephemeral range (`free_udp_port`), so
parallel test runs never collide;
clients bind them (`udpin`), as QGC binds 14550 and MAVSDK 14540 on PX4 SITL.
`start()` returns once the daemon's first HEARTBEAT arrived on the API port.
State (`--state-dir`) and flight records (`--log-dir`) go under `workdir`
(or where `state_dir` / `log_dir` say; no state dir at all: `--no-state`).

Needs nothing but the standard library: a fresh venv with only the wheel and
pytest runs the fixture.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

__all__ = ["Vehicle", "VehicleDied", "binary", "free_udp_port"]

EXE = "quadsitl.exe" if sys.platform == "win32" else "quadsitl"


def binary() -> Path:
    """The daemon: $QUADSITL_BIN, else the one this wheel put beside the
    interpreter's scripts, else `quadsitl` on PATH."""
    env = os.environ.get("QUADSITL_BIN")
    if env:
        return Path(env)
    beside = Path(sysconfig.get_path("scripts")) / EXE
    if beside.exists():
        return beside
    found = shutil.which(EXE)
    if found:
        return Path(found)
    raise FileNotFoundError("quadsitl binary not found: pip install quadsitl, or set QUADSITL_BIN")


class VehicleDied(RuntimeError):
    """The daemon exited or never came up. `.returncode` is its exit code
    (None: still running or never started), `.stderr` what it said; the
    message ends with the tail of it."""

    def __init__(self, msg: str, returncode=None, stderr: str = ""):
        self.returncode = returncode
        self.stderr = stderr
        tail = stderr.strip()[-4000:]
        super().__init__(f"{msg} (exit code {returncode})\n--- quadsitl stderr ---\n{tail}")


# Where free_udp_port looks: the ports just below the kernel's ephemeral
# range. A port the OS picked for a bind to port 0 is ephemeral, so any
# other process's client socket (a daemon's udpout, mavsdk_server, another
# test's pymavlink) could be handed it before our client binds it; in the
# six-worker suite a MAVSDK client that binds its port several seconds
# after the daemon started lost it that way (BIND_ERROR).
_BELOW_EPHEMERAL = 12_000


def _ephemeral_start() -> int:
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default


def free_udp_port(taken: set[int] | frozenset[int] = frozenset()) -> int:
    """A UDP port nobody is bound to right now, not in `taken`, and outside
    the kernel's ephemeral range (see `_BELOW_EPHEMERAL`), so that no other
    process's bind to port 0 takes it before the client binds it. Falls
    back to a port the OS picks when that range is too low to leave room."""
    hi = _ephemeral_start()
    lo = max(hi - _BELOW_EPHEMERAL, 20_000)
    rng = random.SystemRandom()
    for _ in range(200 if hi > lo else 0):
        port = rng.randrange(lo, hi)
        if port in taken:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("0.0.0.0", port))
            except OSError:
                continue
        return port
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in taken:
            return port


def _has_heartbeat(data: bytes) -> bool:
    """A MAVLink 2 HEARTBEAT (message id 0) from the autopilot component in
    `data`. Liveness only: a wrong guess costs one more datagram."""
    i = data.find(b"\xfd")
    while 0 <= i and i + 10 <= len(data):
        compid = data[i + 6]
        msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        if msgid == 0 and compid == 1:
            return True
        i = data.find(b"\xfd", i + 1)
    return False


def _bind_if_free(port: int) -> socket.socket | None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("0.0.0.0", port))
    except OSError:
        s.close()
        return None
    return s


class Vehicle:
    """One `quadsitl run` process, its ports and its files."""

    def __init__(
        self,
        speed: float | str = 1,
        *,
        workdir: str | Path | None = None,
        params: dict | None = None,
        extra_args: list | tuple = (),
        startup_timeout: float = 20.0,
        binary: str | Path | None = None,
        log_dir: str | Path | None = None,
        state_dir: str | Path | None = None,
        cwd: str | Path | None = None,
    ):
        self.speed = speed
        self.workdir = Path(workdir) if workdir is not None else None
        base = self.workdir
        self.log_dir = Path(log_dir) if log_dir else (base / "logs" if base else None)
        if self.log_dir is None:
            raise ValueError("Vehicle needs a workdir or a log_dir")
        # None: the daemon keeps no state (--no-state).
        self.state_dir = Path(state_dir) if state_dir else (base / "state" if base else None)
        self.params = dict(params or {})
        self.extra_args = [str(a) for a in extra_args]
        self.startup_timeout = startup_timeout
        self._binary = Path(binary) if binary else None
        self.cwd = Path(cwd) if cwd else base
        self.gcs_port = free_udp_port()
        self.api_port = free_udp_port({self.gcs_port})
        self.proc: subprocess.Popen | None = None
        self._stderr_file = None
        self._stdout_file = None

    @property
    def binary(self) -> Path:
        return self._binary if self._binary is not None else binary()

    # Client URLs: MAVSDK's and pymavlink's spellings of "bind this port".
    @property
    def mavsdk_url(self) -> str:
        """MAVSDK `System.connect()` address of the API link (PX4's 14540)."""
        return f"udpin://0.0.0.0:{self.api_port}"

    @property
    def pymavlink_url(self) -> str:
        """`mavutil.mavlink_connection()` address of the GCS link (QGC's 14550)."""
        return f"udpin:127.0.0.1:{self.gcs_port}"

    @property
    def gcs_mavsdk_url(self) -> str:
        return f"udpin://0.0.0.0:{self.gcs_port}"

    @property
    def api_pymavlink_url(self) -> str:
        return f"udpin:127.0.0.1:{self.api_port}"

    def link_args(self) -> list[str]:
        """The daemon's links: udpout to the two ports its clients bind."""
        return ["--link", f"udpout:127.0.0.1:{self.gcs_port}",
                "--link", f"udpout:127.0.0.1:{self.api_port}"]

    def command(self) -> list[str]:
        cmd = [str(self.binary), "run", "--speed", str(self.speed), "--log-dir", str(self.log_dir)]
        cmd += self.link_args()
        for k, v in self.params.items():
            cmd += ["--param", f"{k}={v}"]
        cmd += ["--state-dir", str(self.state_dir)] if self.state_dir is not None else ["--no-state"]
        return cmd + self.extra_args

    def start(self) -> Vehicle:
        exe = self.binary
        if not exe.exists():
            raise FileNotFoundError(f"{exe}: no such daemon binary")
        if self.workdir is not None:
            self.workdir.mkdir(parents=True, exist_ok=True)
        # In the workdir it outlives the test, for a person reading a failure.
        self._stderr_file = (open(self.workdir / "quadsitl.stderr", "w+b") if self.workdir is not None
                             else tempfile.TemporaryFile(mode="w+b"))
        self._stdout_file = tempfile.TemporaryFile(mode="w+b")
        # Hold the API port until the first HEARTBEAT: proof the daemon is up
        # and its links are bound, and its very first HEARTBEAT is not lost
        # to a port nobody listens on yet. Taken already (a client waiting on
        # a fixed --instance port): trust a process that stays up.
        listener = _bind_if_free(self.api_port)
        # Its own process group, so that killpg reaches its children too;
        # but not its own session: with the kernel's autogroup scheduling a
        # session is a scheduling group of its own, weighed against every
        # other whatever the niceness inside it, and a daemon in one waited
        # up to 128 ms for the CPU in the six-worker suite (a wake-up probe
        # in its starter's session, at the same nice, never over 25 ms).
        group = {"process_group": 0} if sys.version_info >= (3, 11) else {"preexec_fn": os.setpgrp}
        self.proc = subprocess.Popen(
            self.command(), stdin=subprocess.DEVNULL, stdout=self._stdout_file,
            stderr=self._stderr_file, cwd=self.cwd, **group)
        self._started()
        try:
            self._wait_first_heartbeat(listener)
        except BaseException:
            self.stop()
            raise
        finally:
            if listener is not None:
                listener.close()
        return self

    def _started(self) -> None:
        """Hook: the process exists (subclasses track it)."""

    def _wait_first_heartbeat(self, sock: socket.socket | None) -> None:
        if sock is None:
            time.sleep(1.0)
            self.check()
            return
        sock.settimeout(0.2)
        deadline = time.monotonic() + self.startup_timeout
        while time.monotonic() < deadline:
            self.check()
            try:
                if _has_heartbeat(sock.recv(4096)):
                    return
            except TimeoutError:
                continue
        self.check()
        raise VehicleDied(f"quadsitl sent no HEARTBEAT to 127.0.0.1:{self.api_port} "
                          f"within {self.startup_timeout:.0f} s", None, self.stderr())

    def check(self) -> None:
        """Raise VehicleDied (with the daemon's stderr) when it has exited."""
        if self.proc is None:
            raise VehicleDied("quadsitl was never started")
        rc = self.proc.poll()
        if rc is not None:
            raise VehicleDied(f"quadsitl exited: {' '.join(self.command())}", rc, self.stderr())

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    @staticmethod
    def _read(f, tail: int | None) -> str:
        if f is None:
            return ""
        try:
            f.flush()
            pos = f.tell()
            f.seek(0)
            data = f.read()
            f.seek(pos)
        except (ValueError, OSError):
            return ""
        text = data.decode(errors="replace")
        return text[-tail:] if tail else text

    def stderr(self, tail: int | None = None) -> str:
        return self._read(self._stderr_file, tail)

    def stdout(self, tail: int | None = None) -> str:
        return self._read(self._stdout_file, tail)

    def stop(self, grace_s: float = 5.0) -> int | None:
        """SIGTERM (the daemon closes its flight records), SIGKILL after grace_s."""
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
            try:
                p.wait(grace_s)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(5)
        self._stopped()
        return p.returncode

    def _stopped(self) -> None:
        """Hook: the process is gone (subclasses clean up after it)."""

    def records(self, pattern: str = "*") -> list[Path]:
        """Flight records written so far (`.tlog` MAVLink, `.csv` states, ULogs)."""
        return sorted(p for p in self.log_dir.rglob(pattern) if p.is_file())

    def __enter__(self) -> Vehicle:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def __repr__(self) -> str:
        state = "running" if self.alive() else "stopped"
        return (f"<{type(self).__name__} pid={getattr(self.proc, 'pid', None)} {state} speed={self.speed} "
                f"gcs={self.gcs_port} api={self.api_port}>")
