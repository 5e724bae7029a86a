"""Mission files as MISSION_ITEM_INT rows: QGC `.plan` (JSON) and
`QGC WPL 110` (`.waypoints`), for pymavlink's item-by-item upload and for
MAVSDK `mission_raw` (whose own `.waypoints` importer keeps the home row 0 for
PX4 autopilots, which the daemon would fly as a real item; MAVLINK.md §7).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from pymavlink import mavutil

mavlink = mavutil.mavlink

# Frames whose x/y are latitude/longitude (sent as degE7 integers).
GLOBAL_FRAMES = {0, 3, 5, 6, 10, 11}


@dataclass
class Item:
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    p1: float
    p2: float
    p3: float
    p4: float
    x: float  # lat deg (global frames) or local x
    y: float
    z: float

    def wire_xy(self) -> tuple[int, int]:
        """x, y of MISSION_ITEM_INT: degE7 in global frames, 1e4 m in local."""
        if self.frame in GLOBAL_FRAMES:
            return int(round(self.x * 1e7)), int(round(self.y * 1e7))
        return int(round(self.x * 1e4)), int(round(self.y * 1e4))

    def mavsdk_raw(self):
        from mavsdk.asyncio.plugins.mission_raw import MissionItem

        x, y = self.wire_xy()
        return MissionItem(self.seq, self.frame, self.command, self.current, self.autocontinue,
                           _f(self.p1), _f(self.p2), _f(self.p3), _f(self.p4), x, y, _f(self.z), 0)


def _f(v) -> float:
    return math.nan if v is None else float(v)


def read_waypoints(path: Path) -> tuple[list[Item], tuple | None]:
    """`QGC WPL 110` -> (items without the home row, home (lat, lon, alt))."""
    lines = [ln for ln in Path(path).read_text().splitlines() if ln.strip()]
    if not lines or not lines[0].startswith("QGC WPL"):
        raise ValueError(f"{path}: line 1: expected 'QGC WPL 110'")
    rows = []
    for n, ln in enumerate(lines[1:], start=2):
        f = ln.split("\t") if "\t" in ln else ln.split()
        if len(f) < 12:
            raise ValueError(f"{path}: line {n}: expected 12 fields, got {len(f)}")
        rows.append(Item(int(f[0]), int(f[2]), int(f[3]), int(f[1]), int(f[11]),
                         *(float(v) for v in f[4:11])))
    home = None
    if rows and rows[0].seq == 0:
        h = rows.pop(0)  # row 0 is home (QGC's MissionController), not an item
        home = (h.x, h.y, h.z)
    for i, it in enumerate(rows):
        it.seq = i
        it.current = 1 if i == 0 else 0
    return rows, home


def read_plan(path: Path) -> tuple[list[Item], tuple | None]:
    """QGC `.plan` -> (items, plannedHomePosition). SimpleItems only, plus the
    expanded items a ComplexItem stores under TransectStyleComplexItem.Items."""
    d = json.loads(Path(path).read_text())
    mission = d["mission"]
    raw = []
    for it in mission["items"]:
        if it.get("type") == "SimpleItem":
            raw.append(it)
        elif it.get("type") == "ComplexItem":
            raw.extend(it.get("TransectStyleComplexItem", {}).get("Items", []))
    items = []
    for i, it in enumerate(raw):
        p = [None if v is None else float(v) for v in it["params"]]
        items.append(Item(i, int(it["frame"]), int(it["command"]), 1 if i == 0 else 0,
                          1 if it.get("autoContinue", True) else 0, *p))
    home = mission.get("plannedHomePosition")
    return items, tuple(home) if home else None


def read(path: Path) -> tuple[list[Item], tuple | None]:
    path = Path(path)
    if path.suffix == ".plan":
        return read_plan(path)
    return read_waypoints(path)


def upload_pymavlink(v, items: list[Item], timeout: float = 10.0) -> None:
    """The mission upload protocol with pymavlink, item by item: MISSION_COUNT,
    then answer each MISSION_REQUEST_INT (or the float MISSION_REQUEST) with
    MISSION_ITEM_INT, until MISSION_ACK. `v` is a `link.Vehicle`."""
    import queue
    import time

    q = v._mission
    v._drain(q)
    v.send("mission_count_send", v.target_system, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError("mission upload: no MISSION_ACK")
        try:
            m = q.get(timeout=left)
        except queue.Empty:
            continue
        t = m.get_type()
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            it = items[m.seq]
            x, y = it.wire_xy()
            v.send("mission_item_int_send", v.target_system, 1, it.seq, it.frame, it.command,
                   it.current, it.autocontinue, _f(it.p1), _f(it.p2), _f(it.p3), _f(it.p4),
                   x, y, _f(it.z), mavlink.MAV_MISSION_TYPE_MISSION)
            deadline = time.monotonic() + timeout
        elif t == "MISSION_ACK":
            if m.type != mavlink.MAV_MISSION_ACCEPTED:
                name = mavlink.enums["MAV_MISSION_RESULT"][m.type].name
                raise RuntimeError(f"mission upload refused: {name}; {v.last_text()}")
            return
