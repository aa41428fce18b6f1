"""Records of the run service (scenario entries, vehicle monitors, run/upload jobs, live cursors) and JSON helpers.

Plain data shared by the service's parts (:mod:`web.service`); no I/O here.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.geo.local_frame import LocalFrame
from gcs.link.connection import MavLink
from gcs.protocol.items import MissionItemInt
from planner.optim import NAMES
from planner.scenario import Scenario
from web.errors import Invalid
from web.planning import finite_or_none

RUN_OPTIMIZERS = (*NAMES, "lawnmower", "expanding-square", "sector")
"""What ``POST /run`` flies: every optimiser (planner.optim's one list) and the three baselines (planned once,
flown closed-loop)."""
ACTIVE_PHASES = ("starting", "connecting", "planning", "uploading", "flying", "paused", "writing")
TRACK_SPACING_M = 15.0
TRACK_MAX_POINTS = 50_000
_UNION_TAGS = ("gaussian_mixture", "grid")



# ---------------------------------------------------------------------- helpers


def json_safe(value: Any) -> Any:
    """Plain JSON data: numpy scalars/arrays converted, NaN/inf -> ``None``.

    Examples
    --------
    >>> json_safe({"a": np.float64(1.5), "b": [float("nan"), np.int64(2)], "c": (1, 2)})
    {'a': 1.5, 'b': [None, 2], 'c': [1, 2]}
    """
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return finite_or_none(float(value))
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return str(value)


def slug(text: str) -> str:
    """A URL-safe id from a scenario name.

    Examples
    --------
    >>> slug("Scenario II (my copy)")
    'scenario-ii-my-copy'
    >>> slug("***")
    'scenario'
    """
    s = re.sub(r"[^a-z0-9_-]+", "-", text.lower()).strip("-")[:64]
    return s or "scenario"


def validation_errors(err: ValidationError, prefix: Sequence[str | int] = ("body",)) -> Invalid:
    """A pydantic error as :class:`Invalid` with field paths (union tags dropped)."""
    out = []
    for e in err.errors():
        loc = [p for p in e["loc"] if not (isinstance(p, str) and p in _UNION_TAGS)]
        msg = str(e["msg"]).removeprefix("Value error, ")
        out.append(((*prefix, *loc), msg))
    return Invalid(out)


def item_dict(item: MissionItemInt) -> dict[str, Any]:
    """A mission item as JSON (command name, lat/lon in degrees for global frames)."""
    entry = mavlink2.enums["MAV_CMD"].get(item.command)
    name = entry.name.removeprefix("MAV_CMD_") if entry is not None else str(item.command)
    d = {
        "seq": item.seq, "frame": item.frame, "command": item.command, "command_name": name,
        "current": item.current, "autocontinue": item.autocontinue,
        "param1": item.param1, "param2": item.param2, "param3": item.param3, "param4": item.param4,
        "x": item.x, "y": item.y, "z": item.z,
        "lat_deg": item.x / 1e7 if item.frame in (0, 3, 5, 6, 10, 11) else None,
        "lon_deg": item.y / 1e7 if item.frame in (0, 3, 5, 6, 10, 11) else None,
    }
    out: dict[str, Any] = json_safe(d)
    return out


# ---------------------------------------------------------------------- records


@dataclass(frozen=True)
class ScenarioEntry:
    id: str
    scenario: Scenario
    source: str  # "shipped" or "uploaded"


@dataclass
class VehicleMonitor:
    """Latest telemetry of one vehicle and its decimated flown track."""

    name: str
    link: MavLink
    frame: LocalFrame | None  # None: real vehicles before any origin is known (no local position yet)
    x_m: float | None = None
    y_m: float | None = None
    alt_m: float | None = None
    heading_rad: float | None = None
    speed_m_s: float | None = None
    mission_seq: int | None = None
    mission_total: int | None = None
    positions: int = 0
    track: list[list[float]] = field(default_factory=list)

    def on_msg(self, msg: Any) -> None:
        t = msg.get_type()
        if t == "GLOBAL_POSITION_INT":
            self.alt_m = msg.relative_alt / 1000.0
            if self.frame is None:
                return
            x, y = self.frame.to_local(msg.lat / 1e7, msg.lon / 1e7)
            self.x_m, self.y_m = float(x), float(y)
            # vx north, vy east (cm/s); heading from east, counter-clockwise
            self.heading_rad = (math.atan2(msg.vx, msg.vy) if (msg.vx or msg.vy)
                                else math.radians(90.0 - msg.hdg / 100.0))
            self.speed_m_s = math.hypot(msg.vx, msg.vy) / 100.0
            self.positions += 1
            tr = self.track
            if not tr or math.hypot(tr[-1][0] - self.x_m, tr[-1][1] - self.y_m) >= TRACK_SPACING_M:
                if len(tr) >= TRACK_MAX_POINTS:
                    del tr[: len(tr) // 2 : 2]  # thin the oldest half
                tr.append([round(self.x_m, 1), round(self.y_m, 1)])
        elif t == "MISSION_CURRENT":
            self.mission_seq = int(msg.seq)
            total = getattr(msg, "total", 0)
            if total and total != 0xFFFF:
                self.mission_total = int(total)


@dataclass
class RunInfo:
    """The run the service started last (mutable; the engine updates it)."""

    id: str
    scenario_id: str
    scenario: Scenario
    optimizer: str
    seed: int
    run_dir: Path
    phase: str = "starting"  # starting, running (-> the SearchRun's phase), writing, done, failed
    started_s: float = field(default_factory=time.time)
    finished_s: float | None = None
    error: str | None = None
    summary: dict[str, Any] | None = None
    cancel_requested: bool = False
    auto_unix_s: float | None = None  # wall clock when every vehicle was in AUTO (mission time 0)


@dataclass
class VehicleUpload:
    vehicle: str
    status: str = "pending"  # pending, uploading, done, failed
    progress: float = 0.0
    items: int = 0
    fence_items: int = 0
    detail: str = ""


@dataclass
class UploadJob:
    id: str
    plan_id: str
    fence: bool
    status: str = "running"  # running, done, failed
    vehicles: dict[str, VehicleUpload] = field(default_factory=dict)
    created_s: float = field(default_factory=time.time)
    finished_s: float | None = None
    error: str | None = None


@dataclass
class LiveCursor:
    """What one WebSocket client has already been sent."""

    seq: int = 0
    event_id: int = 0
    link_epoch: int = -1
    track_len: dict[str, int] = field(default_factory=dict)
    planned_version: int = -1
    belief_version: int = -1
    mass_len: int = 0
    plans_version: int = -1


