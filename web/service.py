"""The run service behind the REST API: scenarios, planning jobs, missions, vehicles, the run, belief, events.

Threads
-------
* The HTTP server's event loop calls the public methods here.  Reads return
  state published by the engine; commands are handed to the engine loop.
* The engine loop (:class:`web.engine.Engine`, its own thread) owns the fleet
  provider, the three :class:`gcs.link.connection.MavLink` links, the closed-loop
  :class:`gcs.search.runner.SearchRun` and mission transfers.  A tick task publishes
  vehicle states ``live_hz`` times a second and the belief from the reported
  tracks every ``belief_period_s``.
* The planner's worker thread (:mod:`web.planning`) runs planning jobs, each in
  a worker process.

Errors are :mod:`web.errors` exceptions (404, 409, 422, 504), never bare
exceptions for bad input.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import copy
import json
import math
import multiprocessing
import re
import threading
import time
import uuid
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from pydantic import ValidationError
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from shapely.geometry import Polygon

from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.geo.origin import with_origin
from gcs.link.connection import LinkError, MavLink
from gcs.link.state import LinkState
from gcs.mission.build import build_vehicle_mission
from gcs.mission.fence import build_fence
from gcs.mission.options import MissionOptions
from gcs.mission.transfer import download, upload
from gcs.protocol import MissionType, Result
from gcs.protocol.items import MissionItemInt
from gcs.search.runner import RunError, RunEvent, RunOptions, SearchRun, densify
from planner.belief import BeliefGrid, prior_cells
from planner.scenario import Scenario
from planner.search import VEHICLES
from web.engine import Engine
from web.errors import Conflict, Invalid, NotFound, VehicleTimeout
from web.fleet import FleetProvider
from web.geo_view import display_fit
from web.planning import PlanJob, Planner, finite_or_none, segment_summary
from web.settings import Settings

RUN_OPTIMIZERS = ("acor", "pso")
ACTIVE_PHASES = ("starting", "connecting", "planning", "uploading", "flying", "paused", "writing")
MAX_UPLOAD_CELLS = 250_000
MAX_UPLOAD_SIDE_M = 100_000.0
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


# ---------------------------------------------------------------------- the service


class RunService:
    """See the module docstring; ``start()`` before use, ``stop()`` at the end."""

    def __init__(self, settings: Settings, fleet: FleetProvider) -> None:
        self.settings = settings
        self.fleet = fleet
        self.engine = Engine()
        self.planner = Planner(settings.max_plan_jobs, on_change=self._plan_changed)
        self.lock = threading.RLock()
        self.scenarios: dict[str, ScenarioEntry] = {}
        self._t0 = time.monotonic()
        self._events: deque[dict[str, Any]] = deque(maxlen=settings.events_max)
        self._event_id = 0
        self._events_lock = threading.Lock()
        # engine-owned
        self._urls: list[str] = []
        self._origin: GeoOrigin | None = None  # the connected vehicles' local frame (set per scenario)
        self._links: list[MavLink] = []
        self._monitors: list[VehicleMonitor] = []
        self._unsubs: list[Any] = []
        self.link_epoch = 0
        self._run: SearchRun | None = None
        self._run_task: asyncio.Task[None] | None = None
        self._info: RunInfo | None = None
        self._runs = 0
        self._upload: UploadJob | None = None
        self._uploads: dict[str, UploadJob] = {}
        self._tick_task: asyncio.Task[None] | None = None
        # published (replaced whole, read from any thread)
        self.vehicles_public: list[dict[str, Any]] = [self._empty_vehicle(n) for n in VEHICLES]
        self.tick_seq = 0
        self._belief: BeliefGrid | None = None
        self._belief_idx = [0, 0, 0]
        self._belief_last = 0.0
        self._belief_scale = 1.0
        self.belief_version = 0
        self.belief_public: dict[str, Any] | None = None
        self.mass_history: list[list[float]] = []
        self.planned_version = 0
        self.planned_public: dict[str, Any] = {"segments": [], "summaries": []}
        self._planned_count = 0
        self.plans_version = 0
        self._map_cache: dict[str, dict[str, Any]] = {}
        self._started = False

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Load the shipped scenarios, start the engine and the planner (idempotent)."""
        if self._started:
            return
        self._started = True
        self._load_shipped()
        self.engine.start()
        self.planner.start()
        self.engine.submit(self._startup()).result(timeout=30)
        self.emit("server", f"service started ({self.fleet.kind} fleet)")

    def stop(self) -> None:
        if not self._started:
            return
        self._started = False
        self.planner.stop()
        self.engine.stop(cleanup=self._shutdown())

    def _load_shipped(self) -> None:
        from gcs.files.scenario import ScenarioError, load_scenario

        d = self.settings.scenarios_dir
        for p in sorted(d.glob("*.json")) if d.is_dir() else []:
            try:
                sc = load_scenario(p)
            except ScenarioError as exc:
                self.emit("error", f"shipped scenario skipped: {exc}")
                continue
            sid = slug(p.stem)
            self.scenarios[sid] = ScenarioEntry(sid, sc, "shipped")

    async def _startup(self) -> None:
        if self.fleet.kind != "sitl":
            with contextlib.suppress(ValueError):  # serve --origin, if given: positions before any scenario
                self._origin = self.fleet.origin_for(None)
            try:
                urls = await self.fleet.prepare(None, fresh=False)
                await self._connect(urls, None)
            except (OSError, ValueError, LinkError) as exc:
                self.emit("error", f"cannot open the vehicle links: {exc}")
        self._tick_task = asyncio.ensure_future(self._tick_loop())

    async def _shutdown(self) -> None:
        task = self._run_task
        if task is not None and not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await asyncio.wait_for(task, 10.0)
        if self._tick_task is not None:
            self._tick_task.cancel()
        await self._disconnect()
        with contextlib.suppress(Exception):
            await self.fleet.close()

    def wall_s(self) -> float:
        return time.monotonic() - self._t0

    # ------------------------------------------------------------------ events
    def emit(self, kind: str, message: str, vehicle: str | None = None, data: Mapping[str, Any] | None = None,
             run_wall_s: float | None = None) -> None:
        """Append an event to the ring buffer (thread-safe)."""
        with self._events_lock:
            self._event_id += 1
            self._events.append({
                "id": self._event_id, "t_s": round(self.wall_s(), 3), "kind": kind, "message": message,
                "vehicle": vehicle, "run_wall_s": finite_or_none(run_wall_s) if run_wall_s is not None else None,
                "data": json_safe(dict(data or {})),
            })

    def events(self, since: int = 0, limit: int = 200, kind: str | None = None) -> tuple[list[dict[str, Any]], int]:
        """Events with id > ``since`` (oldest first, at most ``limit``) and the last id."""
        with self._events_lock:
            evs = [e for e in self._events if e["id"] > since and (kind is None or e["kind"] == kind)]
            last = self._event_id
        return evs[:limit], last

    def _fleet_event(self, kind: str, message: str, vehicle: str | None) -> None:
        self.emit(kind, message, vehicle)

    def _on_run_event(self, ev: RunEvent) -> None:
        self.emit(ev.kind, ev.message, ev.vehicle, ev.data, run_wall_s=ev.wall_s)

    def _plan_changed(self, job: PlanJob, status: str) -> None:
        self.plans_version += 1
        if status == "done":
            self.emit("plan_done", f"plan {job.id} ({job.scenario_id}, {job.optimizer}, seed {job.seed}): "
                      f"{len(job.segments)} segments, {job.stop_reason}", data={"plan_id": job.id})
        elif status in ("failed", "cancelled"):
            self.emit("plan_" + status, f"plan {job.id}: {status}" + (f": {job.error}" if job.error else ""),
                      data={"plan_id": job.id})
        elif status == "running":
            self.emit("plan_started", f"plan {job.id}: planning {job.scenario_id} with {job.optimizer}",
                      data={"plan_id": job.id})

    # ------------------------------------------------------------------ scenarios
    def scenario(self, scenario_id: str) -> ScenarioEntry:
        with self.lock:
            entry = self.scenarios.get(scenario_id)
        if entry is None:
            raise NotFound(f"scenario {scenario_id!r} not found (known: {', '.join(sorted(self.scenarios))})")
        return entry

    def list_scenarios(self) -> list[ScenarioEntry]:
        with self.lock:
            return list(self.scenarios.values())

    @staticmethod
    def validate_scenario(data: Any) -> Scenario:
        """Validate an uploaded scenario; :class:`Invalid` names the field."""
        if not isinstance(data, dict):
            raise Invalid([(("body",), "expected a JSON object (a scenario)")])
        prior = data.get("prior")
        if isinstance(prior, dict) and "path" in prior:
            raise Invalid([(("body", "prior", "path"),
                            "not allowed in an uploaded scenario; give the grid as 'values'")])
        try:
            sc = Scenario.model_validate(data)
        except ValidationError as err:
            raise validation_errors(err) from None
        except (ValueError, TypeError, ArithmeticError) as exc:  # e.g. a shapely error on odd polygons
            raise Invalid([(("body",), f"cannot be used: {exc}")]) from None
        a = sc.area
        if a.nx * a.ny > MAX_UPLOAD_CELLS:
            raise Invalid([(("body", "area", "nx"), f"nx * ny = {a.nx * a.ny}: expected at most {MAX_UPLOAD_CELLS} "
                            "cells in an uploaded scenario")])
        for name, v in (("width_m", a.width_m), ("height_m", a.height_m)):
            if not v <= MAX_UPLOAD_SIDE_M:
                raise Invalid([(("body", "area", name), f"expected at most {MAX_UPLOAD_SIDE_M:.0f} m, got {v}")])
        return sc

    def add_scenario(self, data: Any) -> ScenarioEntry:
        sc = self.validate_scenario(data)
        sid = slug(sc.name)
        with self.lock:
            if sid in self.scenarios:
                raise Conflict(f"scenario id {sid!r} exists; give the scenario another name")
            if sum(e.source == "uploaded" for e in self.scenarios.values()) >= self.settings.max_uploaded_scenarios:
                raise Conflict(f"already {self.settings.max_uploaded_scenarios} uploaded scenarios")
            entry = ScenarioEntry(sid, sc, "uploaded")
            self.scenarios[sid] = entry
        self.emit("scenario", f"scenario {sid!r} uploaded")
        return entry

    def register(self, scenario: Scenario, source: str = "shipped") -> ScenarioEntry:
        """Add an already validated scenario (``mts-gcs demo``'s); an existing id is replaced."""
        sid = slug(scenario.name)
        entry = ScenarioEntry(sid, scenario, source)
        with self.lock:
            self.scenarios[sid] = entry
            self._map_cache.pop(sid, None)
        return entry

    def scenario_map(self, scenario_id: str) -> dict[str, Any]:
        """Area, obstacles, grown confidence areas, start and prior of a scenario (cached)."""
        entry = self.scenario(scenario_id)
        cached = self._map_cache.get(scenario_id)
        if cached is not None:
            return cached
        sc = entry.scenario
        rs = sc.uav.sensor_radius_m
        grown = []
        for ob in sc.obstacles:
            g = Polygon(ob.polygon_m).buffer(rs, quad_segs=8)
            g = shapely.simplify(g, 5.0)
            if isinstance(g, Polygon):
                grown.append([[round(float(x), 1), round(float(y), 1)] for x, y in g.exterior.coords[:-1]])
        cells = prior_cells(sc)
        out = {
            "id": scenario_id, "name": sc.name, "width_m": sc.area.width_m, "height_m": sc.area.height_m,
            "nx": sc.area.nx, "ny": sc.area.ny, "sensor_radius_m": rs,
            "formation_distance_m": sc.formation_distance_m,
            "obstacles": [{"name": ob.name, "polygon_m": [list(p) for p in ob.polygon_m]} for ob in sc.obstacles],
            "grown_obstacles_m": grown,
            "geofence_m": [[0.0, 0.0], [sc.area.width_m, 0.0], [sc.area.width_m, sc.area.height_m],
                           [0.0, sc.area.height_m]],
            "start": sc.start.model_dump(),
            "prior": self._belief_dict(cells, sc, "prior", scenario_id, None, float(cells.max())),
            "geo": self._geo_view(sc),
        }
        safe: dict[str, Any] = json_safe(out)
        self._map_cache[scenario_id] = safe
        return safe

    def _geo_view(self, sc: Scenario) -> dict[str, Any] | None:
        """The map's local -> lat/lon transform, or ``None`` when the fleet cannot place the scenario."""
        try:
            origin = self.fleet.origin_for(sc)
        except ValueError:
            return None  # real vehicles and no origin: the panel shows metres, a run start is refused
        return display_fit(origin, sc.area.width_m, sc.area.height_m)

    @staticmethod
    def _belief_dict(cells: np.ndarray, sc: Scenario, source: str, scenario_id: str, run_id: str | None,
                     scale: float) -> dict[str, Any]:
        return {
            "source": source, "scenario_id": scenario_id, "run_id": run_id, "nx": sc.area.nx, "ny": sc.area.ny,
            "width_m": sc.area.width_m, "height_m": sc.area.height_m,
            "cells": np.round(cells, 7).tolist(), "mass": float(cells.sum()), "scale": scale,
        }

    # ------------------------------------------------------------------ plans
    def start_plan(self, scenario_id: str, optimizer: str, seed: int) -> PlanJob:
        entry = self.scenario(scenario_id)
        try:
            return self.planner.submit(scenario_id, entry.scenario, optimizer, seed)
        except OverflowError as exc:
            raise Conflict(str(exc)) from None
        except ValueError as exc:
            raise Invalid([(("body", "optimizer"), str(exc))]) from None

    def plan(self, plan_id: str) -> PlanJob:
        job = self.planner.get(plan_id)
        if job is None:
            raise NotFound(f"plan {plan_id!r} not found")
        return job

    def plan_result(self, plan_id: str) -> dict[str, Any]:
        job = self.plan(plan_id)
        if job.status != "done" or job.result is None:
            raise Conflict(f"plan {plan_id!r} is {job.status}, no result" + (f": {job.error}" if job.error else ""))
        return job.result

    def cancel_plan(self, plan_id: str) -> PlanJob:
        job = self.plan(plan_id)
        if job.finished:
            raise Conflict(f"plan {plan_id!r} is already {job.status}")
        self.planner.cancel(plan_id)
        return job

    # ------------------------------------------------------------------ links (engine loop)
    async def _disconnect(self) -> None:
        for u in self._unsubs:
            with contextlib.suppress(Exception):
                u()
        self._unsubs = []
        links, self._links = self._links, []
        self._monitors = []
        self._urls = []
        for link in links:
            with contextlib.suppress(Exception):
                await link.close()

    async def _connect(self, urls: Sequence[str], tlog_dir: Path | None) -> None:
        await self._disconnect()
        frame = LocalFrame(self._origin) if self._origin is not None else None
        links: list[MavLink] = []
        if tlog_dir is not None:
            tlog_dir.mkdir(parents=True, exist_ok=True)
        try:
            for u, n in zip(urls, VEHICLES, strict=True):
                link = MavLink(u, name=n, tlog=(tlog_dir / f"{n}.tlog") if tlog_dir is not None else None)
                await link.open()
                links.append(link)
        except BaseException:
            for link in links:
                with contextlib.suppress(Exception):
                    await link.close()
            raise
        monitors = [VehicleMonitor(n, link, frame) for n, link in zip(VEHICLES, links, strict=True)]
        for m in monitors:
            self._unsubs.append(m.link.add_listener(m.on_msg))
            self._unsubs.append(m.link.add_state_listener(self._link_listener(m.name)))
        self._links, self._monitors, self._urls = links, monitors, list(urls)
        self.link_epoch += 1
        self.emit("link", f"connected to {', '.join(urls)}", data={"urls": list(urls)})

    def _link_listener(self, name: str) -> Any:
        def on_state(old: LinkState, new: LinkState) -> None:
            if self._run is not None and self.run_phase() in ACTIVE_PHASES:
                return  # the run reports its own link events
            if new == LinkState.UP and old != LinkState.UP:
                self.emit("link_up" if old == LinkState.CONNECTING else "link_regained", f"{name}: link up", name)
            elif new == LinkState.LOST:
                self.emit("link_lost", f"{name}: link lost", name)

        return on_state

    def _check_origin(self, scenario: Scenario) -> None:
        """422 before anything starts when the fleet cannot place ``scenario`` on Earth (no/conflicting origin)."""
        try:
            self.fleet.origin_for(scenario)
        except ValueError as exc:
            raise Invalid([(("body", "scenario_id"), str(exc))]) from None

    def _connected_origin(self) -> GeoOrigin:
        assert self._origin is not None, "the origin is set by _ensure_vehicles before a run or upload"
        return self._origin

    async def _ensure_vehicles(self, scenario: Scenario, fresh: bool, tlog_dir: Path | None) -> None:
        origin = self.fleet.origin_for(scenario)  # before any vehicle is touched: no origin, no flight
        urls = await self.fleet.prepare(scenario, fresh=fresh)
        moved, self._origin = origin != self._origin, origin
        if fresh or moved or urls != self._urls or not self._links or tlog_dir is not None:
            await self._connect(urls, tlog_dir)

    # ------------------------------------------------------------------ vehicles
    @staticmethod
    def _empty_vehicle(name: str) -> dict[str, Any]:
        return {"name": name, "link": "none", "mode": None, "armed": None, "x_m": None, "y_m": None,
                "alt_m": None, "heading_rad": None, "heading_deg": None, "speed_m_s": None, "mission_seq": None,
                "mission_total": None, "heartbeat_age_s": None, "upload_progress": None, "positions": 0}

    def _vehicle_states(self) -> list[dict[str, Any]]:
        run = self._run
        active = run is not None and self.run_phase() in ACTIVE_PHASES
        up = self._upload
        out = []
        monitors = self._monitors
        for i, name in enumerate(VEHICLES):
            if i >= len(monitors):
                out.append(self._empty_vehicle(name))
                continue
            m = monitors[i]
            hb = m.link.heartbeat
            seq, total = m.mission_seq, m.mission_total
            progress: float | None = None
            if run is not None and active:
                rv = run.record.vehicles.get(name)
                if rv is not None:
                    seq, total = rv.current_seq, len(rv.mission) or total
                progress = run.upload_progress.get(name)
            if up is not None and up.status == "running":
                progress = up.vehicles[name].progress
            try:
                age = m.link.now() - hb.received_s if hb is not None else None
            except LinkError:
                age = None
            out.append({
                "name": name, "link": m.link.state.value,
                "mode": hb.mode_name if hb is not None else None,
                "armed": hb.armed if hb is not None else None,
                "x_m": m.x_m, "y_m": m.y_m, "alt_m": m.alt_m, "heading_rad": m.heading_rad,
                "heading_deg": math.degrees(m.heading_rad) if m.heading_rad is not None else None,
                "speed_m_s": m.speed_m_s, "mission_seq": seq, "mission_total": total,
                "heartbeat_age_s": age, "upload_progress": progress, "positions": m.positions,
            })
        safe: list[dict[str, Any]] = json_safe(out)
        return safe

    def vehicles(self) -> list[dict[str, Any]]:
        return self.vehicles_public

    def vehicle(self, name: str) -> dict[str, Any]:
        for v in self.vehicles_public:
            if v["name"] == name:
                return v
        raise NotFound(f"vehicle {name!r} not found (vehicles: {', '.join(VEHICLES)})")

    def tracks(self) -> dict[str, list[list[float]]]:
        return {m.name: m.track for m in self._monitors}

    # ------------------------------------------------------------------ tick (engine loop)
    async def _tick_loop(self) -> None:
        period = 1.0 / self.settings.live_hz
        loop = asyncio.get_running_loop()
        nxt = loop.time()
        while True:
            try:
                self._tick()
            except Exception as exc:  # noqa: BLE001 - the tick must go on
                self.emit("error", f"live state update failed: {type(exc).__name__}: {exc}")
            nxt += period
            delay = nxt - loop.time()
            if delay < -period:  # fell behind: do not burst
                nxt = loop.time()
                delay = 0.0
            await asyncio.sleep(max(delay, 0.0))

    def _tick(self) -> None:
        self.vehicles_public = self._vehicle_states()
        run = self._run
        if run is not None:
            n = len(run.record.segments)
            if n != self._planned_count:
                self._planned_count = n
                segs = list(run.record.segments)
                self.planned_public = {
                    "segments": [{"index": s.index, "t_start_s": s.t_start_s, "t_end_s": s.t_end_s,
                                  "paths": {v: np.round(s.trajectories[v][::2, 1:3], 1).tolist() for v in VEHICLES}}
                                 for s in segs],
                    "summaries": [segment_summary(s) for s in segs],
                }
                self.planned_version += 1
            now = time.monotonic()
            if now - self._belief_last >= self.settings.belief_period_s:
                self._belief_last = now
                self._update_belief(run)
        self.tick_seq += 1

    def _update_belief(self, run: SearchRun) -> None:
        b = self._belief
        if b is None:
            return
        pts = []
        for i, v in enumerate(run.vehicles):
            tr = v.track
            n = len(tr.t_s)
            start = self._belief_idx[i]
            if n > start:
                lo = max(start - 1, 0)
                rows = np.array([tr.t_s[lo:n], tr.x_m[lo:n], tr.y_m[lo:n], tr.heading_rad[lo:n],
                                 tr.speed_m_s[lo:n]]).T.reshape(-1, 5)
                pts.append(densify(rows, run.opts.densify_m))
                self._belief_idx[i] = n
        if not pts:
            return
        b = b.observe(np.concatenate(pts), run.ctx.sensor_radius_m)
        self._belief = b
        info = self._info
        assert info is not None
        self.belief_public = self._belief_dict(b.cells(), info.scenario, "run", info.scenario_id, info.id,
                                               self._belief_scale)
        self.mass_history.append([round(run.plan_time_s(), 2), round(b.mass, 6)])
        self.belief_version += 1

    # ------------------------------------------------------------------ run
    def run_phase(self) -> str:
        info = self._info
        if info is None:
            return "idle"
        if info.phase == "running":
            run = self._run
            return run.phase if run is not None and run.phase != "done" else "writing"
        return info.phase

    def run_state(self) -> dict[str, Any]:
        info = self._info
        if info is None:
            return {"id": None, "phase": "idle", "scenario_id": None, "optimizer": None, "seed": None,
                    "paused": False, "segment": None, "current_segment": None, "plan_time_s": None,
                    "found": False, "detection": None, "end_reason": "", "run_dir": None, "error": None,
                    "started_s": None, "finished_s": None, "summary": None, "speedup": self._speedup()}
        run = self._run
        seg = cur = None
        plan_t = None
        found, det, reason = False, None, ""
        if run is not None:
            segs = run.record.segments
            seg = segs[-1].index if segs else None
            lead = run.record.vehicles.get("leader")
            if lead is not None and lead.segment_first_seq:
                cur = 0
                for k, first in sorted(lead.segment_first_seq.items()):
                    if lead.current_seq >= first:
                        cur = k
            plan_t = run.plan_time_s()
            found, det, reason = run.record.found or run.record.detection is not None, run.record.detection, \
                run.record.end_reason
        phase = self.run_phase()
        out = {
            "id": info.id, "phase": phase, "scenario_id": info.scenario_id, "optimizer": info.optimizer,
            "seed": info.seed, "paused": phase == "paused", "segment": seg, "current_segment": cur,
            "plan_time_s": plan_t, "found": found, "detection": det, "end_reason": reason,
            "run_dir": str(info.run_dir), "error": info.error, "started_s": info.started_s,
            "finished_s": info.finished_s, "summary": info.summary, "speedup": self._speedup(),
        }
        safe: dict[str, Any] = json_safe(out)
        return safe

    def _speedup(self) -> float | None:
        return getattr(self.fleet, "speedup", None)

    def _check_idle(self, what: str) -> None:
        phase = self.run_phase()
        if phase in ACTIVE_PHASES:
            raise Conflict(f"{what}: a run is {phase}; pause or abort it first" if phase != "writing"
                           else f"{what}: the last run is writing its outputs; try again in a few seconds")
        up = self._upload
        if up is not None and up.status == "running":
            raise Conflict(f"{what}: mission upload {up.id} is running")

    def start_run(self, scenario_id: str, optimizer: str, seed: int, run_dir: Path | None = None) -> dict[str, Any]:
        entry = self.scenario(scenario_id)
        if optimizer not in RUN_OPTIMIZERS:
            raise Invalid([(("body", "optimizer"), f"expected one of {', '.join(RUN_OPTIMIZERS)}, got {optimizer!r}")])
        self._check_origin(entry.scenario)
        with self.lock:
            self._check_idle("start")
            self._runs += 1
            stamp = time.strftime("%Y%m%d-%H%M%S")
            run_dir = run_dir or self.settings.runs_dir / f"{entry.id}-{stamp}-{self._runs:03d}"
            info = RunInfo(f"run-{self._runs}-{uuid.uuid4().hex[:6]}", entry.id, entry.scenario, optimizer, seed,
                           run_dir)
            self._info = info
            self._run = None
        self.emit("run", f"run {info.id}: starting {entry.id} ({optimizer}, seed {seed})", data={"run_id": info.id})
        self.engine.submit(self._run_main(info))
        return self.run_state()

    async def _run_main(self, info: RunInfo) -> None:
        self._run_task = asyncio.current_task()
        sc = info.scenario
        run: SearchRun | None = None
        try:
            await self._ensure_vehicles(sc, fresh=True, tlog_dir=info.run_dir / "tlogs")
            if info.cancel_requested:
                raise asyncio.CancelledError
            opts = self.fleet.run_options(RunOptions(optimizer=info.optimizer, seed=info.seed))
            origin = self._connected_origin()
            run = SearchRun(with_origin(sc, origin), self._links, LocalFrame(origin), opts,
                            on_event=self._on_run_event)
            b0 = BeliefGrid.from_scenario(sc)
            self._belief, self._belief_idx, self._belief_last = b0, [0, 0, 0], 0.0
            self._belief_scale = float(b0.cells().max())
            self.mass_history = [[0.0, round(b0.mass, 6)]]
            self.belief_public = self._belief_dict(b0.cells(), sc, "run", info.scenario_id, info.id,
                                                   self._belief_scale)
            self.belief_version += 1
            self._planned_count = -1
            self._run = run
            info.phase = "running"
            beside = asyncio.ensure_future(self.fleet.during_run(run, self._fleet_event))
            try:
                await run.run()
            finally:
                beside.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await beside
                if beside.done() and not beside.cancelled() and beside.exception() is not None:
                    self.emit("error", f"run {info.id}: the fleet's task failed: {beside.exception()}")
        except asyncio.CancelledError:
            if run is not None and not run.record.end_reason:
                run.record.end_reason = "cancelled by the operator"
            self.emit("run", f"run {info.id}: cancelled")
        except (RunError, LinkError, OSError, ValueError) as exc:
            info.error = str(exc)
            self.emit("error", f"run {info.id}: {exc}")
        except Exception as exc:  # noqa: BLE001 - reported, the service keeps serving
            info.error = f"{type(exc).__name__}: {exc}"
            self.emit("error", f"run {info.id}: unexpected {info.error}")
        finally:
            await self._finish_run(info, run)

    async def _finish_run(self, info: RunInfo, run: SearchRun | None) -> None:
        info.phase = "writing"
        if run is not None:
            with contextlib.suppress(Exception):
                self._tick()
            for link in self._links:
                if link.tlog is not None:
                    with contextlib.suppress(Exception):
                        link.tlog.flush()
            try:
                # in a worker process: the summary and figures are seconds of GIL-holding work
                loop = asyncio.get_running_loop()
                rec = copy.copy(run.record)
                rec.vehicles = {n: replace(v, link=None) for n, v in run.record.vehicles.items()}  # type: ignore[arg-type]
                with concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
                    summary = await loop.run_in_executor(pool, _write_outputs, rec, info.run_dir,
                                                         self.settings.run_figures)
                info.summary = json_safe({k: summary.get(k) for k in (
                    "found", "end_reason", "segments", "flight_time_s", "wall_time_s", "detection")})
            except Exception as exc:  # noqa: BLE001
                self.emit("error", f"run {info.id}: writing the run directory failed: {exc}")
        info.finished_s = time.time()
        info.phase = "failed" if info.error else "done"
        reason = run.record.end_reason if run is not None else info.error
        self.emit("run_end", f"run {info.id}: {info.phase} ({reason})", data={"run_id": info.id,
                  "found": bool(run is not None and run.record.found), "run_dir": str(info.run_dir)})

    async def _command(self, what: str) -> dict[str, Any]:
        run = self._run
        phase = self.run_phase()
        if run is None or phase not in ACTIVE_PHASES or phase == "writing":
            raise Conflict(f"{what}: no active run (the run is {phase})")
        if what == "abort" and (phase in ("starting", "connecting", "planning", "uploading")):
            task = self._run_task
            if task is not None:
                self.engine.loop.call_soon_threadsafe(task.cancel)
            self.emit("run", "abort: run cancelled before flying (vehicles told to loiter)")
            return {"ok": True, "message": "run cancelled before flying"}
        coro = {"pause": run.pause, "resume": run.resume, "abort": run.abort}[what]()
        try:
            ok = await self.engine.run(coro, timeout_s=15.0)
        except RunError as exc:
            raise Conflict(str(exc)) from None
        except TimeoutError:
            raise VehicleTimeout(f"{what}: the vehicles did not answer within 15 s") from None
        if what == "abort":
            return {"ok": True, "message": "abort: every vehicle told to RTL"}
        return {"ok": bool(ok), "message": f"{what}: " + ("done" if ok else "not every vehicle acknowledged "
                                                         "(see the event log)")}

    async def pause(self) -> dict[str, Any]:
        if self.run_phase() != "flying":
            raise Conflict(f"pause: the run is {self.run_phase()}, not flying")
        return await self._command("pause")

    async def resume(self) -> dict[str, Any]:
        if self.run_phase() != "paused":
            raise Conflict(f"resume: the run is {self.run_phase()}, not paused")
        return await self._command("resume")

    async def abort(self) -> dict[str, Any]:
        if self._info is not None and self._info.phase == "starting":
            self._info.cancel_requested = True
            task = self._run_task
            if task is not None:
                self.engine.loop.call_soon_threadsafe(task.cancel)
            return {"ok": True, "message": "run cancelled while starting"}
        return await self._command("abort")

    # ------------------------------------------------------------------ belief
    def belief(self, scenario_id: str | None = None) -> dict[str, Any]:
        if scenario_id is not None:
            prior = dict(self.scenario_map(scenario_id)["prior"])
            prior["mass_history"] = []
            prior["version"] = 0
            return prior
        b = self.belief_public
        if b is None:
            raise NotFound("no run has been started; give ?scenario_id= for a scenario's prior")
        return {**b, "mass_history": list(self.mass_history), "version": self.belief_version}

    # ------------------------------------------------------------------ missions
    def start_upload(self, plan_id: str, fence: bool) -> UploadJob:
        job = self.plan(plan_id)
        if job.status != "done" or job.result is None:
            raise Conflict(f"plan {plan_id!r} is {job.status}; upload needs a finished plan")
        self._check_origin(job.scenario)
        with self.lock:
            self._check_idle("upload")
            up = UploadJob(uuid.uuid4().hex[:12], plan_id, fence, vehicles={n: VehicleUpload(n) for n in VEHICLES})
            self._upload = up
            self._uploads[up.id] = up
            if len(self._uploads) > 100:
                del self._uploads[next(iter(self._uploads))]
        self.emit("upload", f"mission upload {up.id}: plan {plan_id} to {', '.join(VEHICLES)}"
                  + (" with fence" if fence else ""), data={"upload_id": up.id})
        self.engine.submit(self._upload_main(up, job))
        return up

    def upload_job(self, upload_id: str) -> UploadJob:
        up = self._uploads.get(upload_id)
        if up is None:
            raise NotFound(f"mission upload {upload_id!r} not found")
        return up

    def upload_jobs(self) -> list[UploadJob]:
        return list(self._uploads.values())

    async def _upload_main(self, up: UploadJob, job: PlanJob) -> None:
        plan = job.result
        assert plan is not None
        try:
            await self._ensure_vehicles(job.scenario, fresh=False, tlog_dir=None)
            frame = LocalFrame(self._connected_origin())
            opts = MissionOptions(speed_tolerance_m_s=2.0)
            fence_items: list[MissionItemInt] = []
            if up.fence:
                sc = job.scenario
                fence_items = build_fence(sc.area.width_m, sc.area.height_m, plan["grown_obstacles_m"], frame)

            async def one(i: int, name: str) -> None:
                vu = up.vehicles[name]
                link = self._links[i]
                try:
                    await link.wait_heartbeat(timeout_s=10.0)
                except LinkError as exc:
                    vu.status, vu.detail = "failed", str(exc)
                    return
                rows = np.asarray(plan["trajectories"][name], dtype=np.float64)
                items = build_vehicle_mission(rows, frame, opts, include_takeoff=True, final_loiter=True)
                vu.items, vu.fence_items, vu.status = len(items), len(fence_items), "uploading"

                def progress(p: float) -> None:
                    vu.progress = p * (0.8 if fence_items else 1.0)

                out = await upload(link, items, mission_type=MissionType.MISSION, on_progress=progress,
                                   timeout_s=30.0)
                if out.result != Result.SUCCESS:
                    vu.status, vu.detail = "failed", f"mission: {out.result.name} {out.detail}".strip()
                    return
                if fence_items:
                    out = await upload(link, fence_items, mission_type=MissionType.FENCE,
                                       on_progress=lambda p: setattr(vu, "progress", 0.8 + 0.2 * p), timeout_s=30.0)
                    if out.result != Result.SUCCESS:
                        vu.status, vu.detail = "failed", f"fence: {out.result.name} {out.detail}".strip()
                        return
                vu.status, vu.progress = "done", 1.0

            await asyncio.gather(*(one(i, n) for i, n in enumerate(VEHICLES)))
            bad = [v for v in up.vehicles.values() if v.status != "done"]
            up.status = "failed" if bad else "done"
            for v in up.vehicles.values():
                if v.status == "done":
                    self.emit("uploaded", f"{v.vehicle}: plan {up.plan_id} uploaded ({v.items} items"
                              + (f", fence {v.fence_items}" if v.fence_items else "") + ")", v.vehicle)
                else:
                    self.emit("upload_failed", f"{v.vehicle}: upload of plan {up.plan_id} failed: {v.detail}",
                              v.vehicle)
        except Exception as exc:  # noqa: BLE001 - reported on the job
            up.status, up.error = "failed", f"{type(exc).__name__}: {exc}"
            self.emit("upload_failed", f"mission upload {up.id} failed: {up.error}")
        finally:
            up.finished_s = time.time()

    async def download(self, vehicle: str, kind: str) -> list[dict[str, Any]]:
        if vehicle not in VEHICLES:
            raise NotFound(f"vehicle {vehicle!r} not found (vehicles: {', '.join(VEHICLES)})")
        mtype = {"mission": MissionType.MISSION, "fence": MissionType.FENCE, "rally": MissionType.RALLY}.get(kind)
        if mtype is None:
            raise Invalid([(("query", "kind"), f"expected mission, fence or rally, got {kind!r}")])
        links = self._links
        if not links:
            raise Conflict("no vehicles connected yet (start a run or upload a plan first)")
        link = links[VEHICLES.index(vehicle)]
        if not link.is_up:
            raise Conflict(f"{vehicle}: link is {link.state.value}")

        async def go() -> Any:
            return await download(link, mission_type=mtype, timeout_s=15.0)

        try:
            out = await self.engine.run(go(), timeout_s=20.0)
        except (TimeoutError, LinkError) as exc:
            raise VehicleTimeout(f"{vehicle}: download failed: {exc or 'timeout'}") from None
        if out.result != Result.SUCCESS:
            if out.result == Result.TIMEOUT:
                raise VehicleTimeout(f"{vehicle}: download timed out {out.detail}".strip())
            raise Conflict(f"{vehicle}: download refused: {out.result.name} {out.detail}".strip())
        return [item_dict(it) for it in out.items]

    # ------------------------------------------------------------------ live
    def live_frame(self, cur: LiveCursor) -> dict[str, Any]:
        """The next WebSocket frame for a client (only what changed since its cursor)."""
        cur.seq += 1
        frame: dict[str, Any] = {"type": "frame", "seq": cur.seq, "t_s": round(self.wall_s(), 3),
                                 "run": self.run_state(), "vehicles": self.vehicles_public}
        reset = cur.link_epoch != self.link_epoch
        if reset:
            cur.link_epoch = self.link_epoch
            cur.track_len = {}
        tracks = {}
        for name, tr in self.tracks().items():
            n0 = cur.track_len.get(name, 0)
            pts = tr[n0:]
            cur.track_len[name] = n0 + len(pts)
            tracks[name] = pts
        frame["tracks"] = {"reset": reset, "points": tracks}
        if cur.planned_version != self.planned_version:
            cur.planned_version = self.planned_version
            frame["planned"] = self.planned_public
        if cur.belief_version != self.belief_version and self.belief_public is not None:
            cur.belief_version = self.belief_version
            frame["belief"] = self.belief_public
            mh = self.mass_history
            if cur.mass_len > len(mh):
                cur.mass_len = 0
            frame["mass_history"] = {"reset": cur.mass_len == 0, "points": mh[cur.mass_len:]}
            cur.mass_len = len(mh)
        evs, last = self.events(cur.event_id, limit=500)
        if evs:
            cur.event_id = evs[-1]["id"]
        frame["events"] = evs
        if cur.plans_version != self.plans_version or any(j.status == "running" for j in self.planner.list()):
            cur.plans_version = self.plans_version
            frame["plans"] = [self.plan_public(j, with_curves=False) for j in self.planner.list()[-5:]]
        up = self._upload
        frame["upload"] = self.upload_public(up) if up is not None else None
        return frame

    # ------------------------------------------------------------------ public views
    def plan_public(self, job: PlanJob, with_curves: bool = True) -> dict[str, Any]:
        with self.planner.lock:
            segs = list(job.segments)
            last = segs[-1] if segs else None
            d = {
                "id": job.id, "scenario_id": job.scenario_id, "optimizer": job.optimizer, "seed": job.seed,
                "status": job.status, "created_s": job.created_s, "started_s": job.started_s,
                "finished_s": job.finished_s, "error": job.error, "stop_reason": job.stop_reason,
                "progress": {
                    "segments_done": len(segs),
                    "segment": last["index"] if last else None,
                    "iteration": last["iterations_used"] if last else None,
                    "best_J": last["J"] if last else None,
                    "J": last["J"] if last else None, "ET": last["ET"] if last else None,
                    "CB": last["CB"] if last else None,
                    "remaining_mass": last["remaining_mass_end"] if last else None,
                },
                "segments": segs if with_curves else [
                    {k: v for k, v in s.items() if k != "best_J_per_iteration"} | {"best_J_per_iteration": []}
                    for s in segs],
                "result_url": f"/plans/{job.id}/result" if job.status == "done" else None,
            }
        return d

    @staticmethod
    def upload_public(up: UploadJob) -> dict[str, Any]:
        return {"id": up.id, "plan_id": up.plan_id, "fence": up.fence, "status": up.status,
                "created_s": up.created_s, "finished_s": up.finished_s, "error": up.error,
                "vehicles": [{"vehicle": v.vehicle, "status": v.status, "progress": round(v.progress, 4),
                              "items": v.items, "fence_items": v.fence_items, "detail": v.detail}
                             for v in up.vehicles.values()]}

    def config_public(self) -> dict[str, Any]:
        return {"auth_required": self.settings.token is not None, "fleet": json_safe(self.fleet.describe()),
                "live_hz": self.settings.live_hz, "vehicles": list(VEHICLES), "version": _version(),
                "tiles_url": self.settings.tiles_url}


def _write_outputs(record: Any, run_dir: Path, figures: bool) -> dict[str, Any]:
    """Worker-process body: write the run directory (:func:`gcs.study.run_outputs.write_run_outputs`)."""
    from gcs.study.run_outputs import write_run_outputs

    out: dict[str, Any] = write_run_outputs(record, run_dir, figures)
    return out


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("mts-gcs")
    except Exception:  # noqa: BLE001
        return "0"


def dumps(obj: Any) -> str:
    """Compact JSON (used for WebSocket frames)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)
