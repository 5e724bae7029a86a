"""quadsitl for Python test suites: the daemon binary this wheel installed,
and a launcher for it (`Vehicle`) that the `quadsitl_vehicle` pytest
fixture (quadsitl.pytest_plugin) is built on.

    with Vehicle(speed=10, workdir=tmp_path) as v:
        drone = mavsdk.System(); await drone.connect(v.mavsdk_url)

Ports. The daemon gets `--link udpout:127.0.0.1:<port>` for a GCS and an API
link on ports the OS reported free, so parallel test runs never collide;
clients bind them (`udpin`), as QGC binds 14550 and MAVSDK 14540 on PX4 SITL.
`start()` returns once the daemon's first HEARTBEAT arrived on the API port.
State (`--state-dir`) and flight records (`--log-dir`) go under `workdir`.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

__all__ = ["Vehicle", "VehicleDied", "binary"]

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
    """The daemon exited or never came up; the message ends with its stderr."""


def _free_udp_port(taken: set[int]) -> int:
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


class Vehicle:
    """One `quadsitl run` process, its ports and its files."""

    def __init__(
        self,
        speed: float | str = 1,
        *,
        workdir: str | Path,
        params: dict | None = None,
        extra_args: list | tuple = (),
        startup_timeout: float = 20.0,
    ):
        self.speed = speed
        self.workdir = Path(workdir)
        self.state_dir = self.workdir / "state"
        self.log_dir = self.workdir / "logs"
        self.params = dict(params or {})
        self.extra_args = [str(a) for a in extra_args]
        self.startup_timeout = startup_timeout
        self.gcs_port = _free_udp_port(set())
        self.api_port = _free_udp_port({self.gcs_port})
        self.proc: subprocess.Popen | None = None
        self._stderr_path = self.workdir / "quadsitl.stderr"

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

    def command(self) -> list[str]:
        cmd = [str(binary()), "run", "--speed", str(self.speed),
               "--state-dir", str(self.state_dir), "--log-dir", str(self.log_dir),
               "--link", f"udpout:127.0.0.1:{self.gcs_port}",
               "--link", f"udpout:127.0.0.1:{self.api_port}"]
        for k, v in self.params.items():
            cmd += ["--param", f"{k}={v}"]
        return cmd + self.extra_args

    def start(self) -> Vehicle:
        self.workdir.mkdir(parents=True, exist_ok=True)
        # Hold the API port until the first HEARTBEAT: proof the daemon is up
        # and its links are bound, before the test's client takes the port.
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind(("127.0.0.1", self.api_port))
            sock.settimeout(0.2)
            with open(self._stderr_path, "wb") as err:
                self.proc = subprocess.Popen(
                    self.command(), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                    stderr=err, cwd=self.workdir, start_new_session=True)
            deadline = time.monotonic() + self.startup_timeout
            while time.monotonic() < deadline:
                self.check()
                try:
                    if _has_heartbeat(sock.recv(4096)):
                        return self
                except TimeoutError:
                    continue
        self.stop()
        raise VehicleDied(f"no HEARTBEAT within {self.startup_timeout:.0f} s\n{self.stderr()}")

    def check(self) -> None:
        """Raise VehicleDied (with the daemon's stderr) when it has exited."""
        if self.proc is None:
            raise VehicleDied("quadsitl was never started")
        rc = self.proc.poll()
        if rc is not None:
            raise VehicleDied(f"quadsitl exited with code {rc}: {' '.join(self.command())}\n"
                              f"{self.stderr()}")

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stderr(self, tail: int = 4000) -> str:
        try:
            return self._stderr_path.read_text(errors="replace")[-tail:]
        except OSError:
            return ""

    def stop(self, grace_s: float = 5.0) -> int | None:
        """SIGTERM (the daemon closes its flight records), SIGKILL after grace_s."""
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(grace_s)
            except ProcessLookupError:
                pass
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
        return p.returncode

    def records(self, pattern: str = "*") -> list[Path]:
        """Flight records written so far (`.tlog` MAVLink, `.csv` states)."""
        return sorted(p for p in self.log_dir.glob(pattern) if p.is_file())

    def __enter__(self) -> Vehicle:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def __repr__(self) -> str:
        return (f"<quadsitl.Vehicle pid={getattr(self.proc, 'pid', None)} speed={self.speed} "
                f"mavsdk={self.mavsdk_url} pymavlink={self.pymavlink_url}>")
