"""pytest plugin of the quadsitl wheel (entry point `pytest11`): the
`quadsitl_vehicle` fixture.

    def test_mission(quadsitl_vehicle):
        drone = mavsdk.System()
        await drone.connect(system_address=quadsitl_vehicle.mavsdk_url)

Each test gets its own daemon on free UDP ports, with its state and flight
records in the test's temporary directory. The speed is, by precedence,
`@pytest.mark.quadsitl(speed=..., params={...}, args=[...])`, the
`--quadsitl-speed` option, the `quadsitl_speed` ini value, or 10 (MAVSDK's
and pymavlink's wall-clock timeouts allow it; telemetry rates follow sim
time, so a client sees the same samples per simulated second at any speed).

When the test body fails, the daemon is stopped at once (closing its flight
records) and the report gets a "quadsitl flight record" section (record
paths, the end of the state CSV, the daemon's stderr); the paths also go to
`item.user_properties` (JUnit XML properties) as `quadsitl_record`.
"""

from __future__ import annotations

import pytest

from . import Vehicle

DEFAULT_SPEED = "10"
_KEY = pytest.StashKey["Vehicle"]()


def pytest_addoption(parser):
    group = parser.getgroup("quadsitl")
    group.addoption("--quadsitl-speed", default=None, metavar="X|max",
                    help=f"sim/wall factor of quadsitl_vehicle daemons (default {DEFAULT_SPEED})")
    parser.addini("quadsitl_speed", f"sim/wall factor of quadsitl_vehicle daemons (default {DEFAULT_SPEED})",
                  default=DEFAULT_SPEED)


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "quadsitl(speed=None, params=None, args=None): how quadsitl_vehicle starts the daemon")


@pytest.fixture
def quadsitl_vehicle(request, tmp_path):
    """A running `quadsitl run`; yields a `quadsitl.Vehicle` (its
    `mavsdk_url`, `pymavlink_url`, `log_dir`, `records()`)."""
    mark = request.node.get_closest_marker("quadsitl")
    kw = dict(mark.kwargs) if mark else {}
    speed = (kw.get("speed") or request.config.getoption("--quadsitl-speed")
             or request.config.getini("quadsitl_speed"))
    v = Vehicle(speed, workdir=tmp_path / "quadsitl", params=kw.get("params"),
                extra_args=kw.get("args") or ())
    v.start()
    request.node.stash[_KEY] = v
    try:
        yield v
    finally:
        v.stop()
        for p in v.records():
            request.node.user_properties.append(("quadsitl_record", str(p)))


def _tail(path, lines: int) -> str:
    try:
        with open(path, errors="replace") as f:
            text = f.readlines()
    except OSError as e:
        return f"({e})"
    head = text[:1]
    return "".join(head + (["...\n"] if len(text) > lines + 1 else []) + text[1:][-lines:])


def flight_record_report(v: Vehicle) -> str:
    """What a failed test's report shows of its vehicle."""
    out = [f"daemon: {' '.join(v.command())}", f"records in {v.log_dir}:"]
    records = v.records()
    out += [f"  {p.name} ({p.stat().st_size} bytes)" for p in records] or ["  (none: never armed)"]
    for p in records:
        if p.suffix == ".csv":
            out += [f"--- end of {p.name} ---", _tail(p, 10).rstrip()]
    out += ["--- daemon stderr (end) ---", v.stderr(3000).rstrip()]
    return "\n".join(out)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    v = item.stash.get(_KEY, None)
    if v is None or rep.when != "call" or not rep.failed:
        return
    # Stop now, not at teardown: the daemon closes its records on SIGTERM,
    # so the report shows the whole flight.
    v.stop()
    rep.sections.append(("quadsitl flight record", flight_record_report(v)))
