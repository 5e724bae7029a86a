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
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import weakref
from pathlib import Path

from .paths import REPO_DIR, quadsitl_bin

# Every Daemon still running, so atexit can stop the ones a crashing script
# or test forgot; weak, so a stopped and dropped Daemon is not kept alive.
_RUNNING: "weakref.WeakSet[Daemon]" = weakref.WeakSet()


class DaemonDied(RuntimeError):
    """The daemon exited (or never came up). `.stderr` holds what it said."""

    def __init__(self, msg: str, returncode=None, stderr: str = ""):
        self.returncode = returncode
        self.stderr = stderr
        tail = stderr.strip()[-4000:]
        super().__init__(f"{msg} (exit code {returncode})\n--- quadsitl stderr ---\n{tail}")


def free_udp_port() -> int:
    """A UDP port nobody is bound to right now (the OS picks it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("0.0.0.0", port))
            return True
        except OSError:
            return False


def free_instance(lo: int = 1, hi: int = 9) -> int:
    """An instance N whose own default ports (14540/14580/18570 + N) are all
    free. PX4 caps the API port at 14549, so N <= 9."""
    for n in range(lo, hi + 1):
        if all(_udp_free(p + n) for p in (14540, 14580, 18570)):
            return n
    raise RuntimeError("no free quadsitl instance in 1..9 (ports 145x0+N busy)")


class Daemon:
    """One `quadsitl run` process and the ports its clients use."""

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
        self.speed = speed
        self.instance = instance
        self.params = dict(params or {})
        self.mission = mission
        # Without state_dir the daemon keeps nothing (--no-state): test runs
        # never share state nor write state/ in the repository.
        self.state_dir = Path(state_dir) if state_dir else None
        self.controller = controller
        self.extra_args = list(extra_args)
        self.binary = Path(binary) if binary else quadsitl_bin()
        self.startup_timeout = startup_timeout
        # Without log_dir the records go to a temporary directory, removed at
        # stop() unless keep_logs (tests that read records pass their own dir).
        self._own_log_dir = log_dir is None
        self.keep_logs = keep_logs
        self.log_dir = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix="quadsitl-logs-"))
        self.proc: subprocess.Popen | None = None
        self._stderr_file = None
        self._stdout_file = None
        if instance is None:
            self.gcs_port = free_udp_port()
            self.api_port = free_udp_port()
            while self.api_port == self.gcs_port:
                self.api_port = free_udp_port()
        else:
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
        return f"udpin://0.0.0.0:{self.api_port}"

    @property
    def gcs_mavsdk(self) -> str:
        return f"udpin://0.0.0.0:{self.gcs_port}"

    @property
    def sysid(self) -> int:
        return 1 + (self.instance or 0)

    # --- process -------------------------------------------------------------
    def command(self) -> list[str]:
        cmd = [str(self.binary), "run", "--speed", str(self.speed), "--log-dir", str(self.log_dir)]
        if self.instance is not None:
            cmd += ["--instance", str(self.instance)]
        else:
            cmd += ["--link", f"udpout:127.0.0.1:{self.gcs_port}",
                    "--link", f"udpout:127.0.0.1:{self.api_port}"]
        for k, v in self.params.items():
            cmd += ["--param", f"{k}={v}"]
        if self.state_dir is not None:
            cmd += ["--state-dir", str(self.state_dir)]
        else:
            cmd += ["--no-state"]
        if self.mission:
            cmd += ["--mission", str(self.mission)]
        if self.controller:
            cmd += ["--controller", self.controller]
        return cmd + [str(a) for a in self.extra_args]

    def start(self) -> "Daemon":
        if not self.binary.exists():
            raise FileNotFoundError(f"{self.binary}: not built (run `cargo build --release`)")
        self._stderr_file = tempfile.TemporaryFile(mode="w+b")
        self._stdout_file = tempfile.TemporaryFile(mode="w+b")
        # Bind a port the daemon sends to before it starts, so its very
        # first HEARTBEAT (sent at once, to an address nobody may be listening
        # on yet) is not lost. The API port: with --instance it is the one
        # that is this daemon's own (14550 is shared by every instance).
        listener = None
        if _udp_free(self.api_port):
            listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            listener.bind(("0.0.0.0", self.api_port))
            listener.settimeout(0.2)
        self.proc = subprocess.Popen(
            self.command(),
            cwd=REPO_DIR,
            stdin=subprocess.DEVNULL,
            stdout=self._stdout_file,
            stderr=self._stderr_file,
            start_new_session=True,  # own process group: killpg reaches children too
        )
        _RUNNING.add(self)
        try:
            self._wait_first_heartbeat(listener)
        except BaseException:
            self.stop()
            raise
        finally:
            if listener is not None:
                listener.close()
        return self

    def _wait_first_heartbeat(self, sock) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        deadline = time.monotonic() + self.startup_timeout
        while time.monotonic() < deadline:
            self.check()
            if sock is None:
                # Port held by someone else (a client already waiting):
                # give the daemon a moment and trust the process being up.
                time.sleep(1.0)
                self.check()
                return
            try:
                data = sock.recv(4096)
            except socket.timeout:
                continue
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    return
        self.check()
        raise DaemonDied(
            f"quadsitl sent no HEARTBEAT to 127.0.0.1:{self.api_port} within {self.startup_timeout:.0f} s",
            None, self.stderr())

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def check(self) -> None:
        """Raise DaemonDied (with its stderr) if the daemon has exited."""
        if self.proc is None:
            raise DaemonDied("quadsitl was never started", None, "")
        rc = self.proc.poll()
        if rc is not None:
            raise DaemonDied(f"quadsitl exited: {' '.join(self.command())}", rc, self.stderr())

    def _read(self, f) -> str:
        if f is None:
            return ""
        try:
            f.flush()
            pos = f.tell()
            f.seek(0)
            data = f.read()
            f.seek(pos)
            return data.decode(errors="replace")
        except (ValueError, OSError):
            return ""

    def stderr(self) -> str:
        return self._read(self._stderr_file)

    def stdout(self) -> str:
        return self._read(self._stdout_file)

    def stop(self, grace_s: float = 5.0) -> int | None:
        """SIGTERM (the daemon flushes its logs), SIGKILL after grace_s."""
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
        _RUNNING.discard(self)
        if self._own_log_dir and not self.keep_logs:
            shutil.rmtree(self.log_dir, ignore_errors=True)  # our temporary records dir
        return p.returncode

    def records(self, pattern: str = "*") -> list[Path]:
        """Files the daemon wrote under its --log-dir (recursively)."""
        return sorted(p for p in self.log_dir.rglob(pattern) if p.is_file())

    def __enter__(self) -> "Daemon":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def __repr__(self) -> str:
        state = "running" if self.alive() else "stopped"
        return f"<Daemon pid={getattr(self.proc, 'pid', None)} {state} gcs={self.gcs_port} api={self.api_port}>"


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
