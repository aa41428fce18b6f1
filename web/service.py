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

Parts
-----
:class:`RunService` holds the state (``__init__``), the lifecycle and the event
log; its methods come from one mixin per responsibility:
:class:`web.scenario_store.ScenarioStore` (scenarios, their budget and map),
:class:`web.plan_jobs.PlanJobs`, :class:`web.vehicle_state.VehicleState` (links,
tick, live frames), :class:`web.run_jobs.RunJobs` (the closed-loop run) and
:class:`web.uploads.MissionUploads`; plain records are in :mod:`web.records`.

Errors are :mod:`web.errors` exceptions (404, 409, 422, 504), never bare
exceptions for bad input.
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime
import json
import threading
import time
from collections import deque
from collections.abc import Mapping
from typing import Any

from gcs.geo.local_frame import GeoOrigin
from gcs.link.connection import LinkError, MavLink
from gcs.search.runner import RunEvent, SearchRun
from planner.belief import BeliefGrid
from planner.search import VEHICLES
from web.engine import Engine
from web.fleet import FleetProvider
from web.plan_jobs import PlanJobs
from web.planning import PlanJob, Planner, finite_or_none
from web.records import (
    RunInfo,
    ScenarioEntry,
    UploadJob,
    VehicleMonitor,
    json_safe,
    slug,
)
from web.run_jobs import RunJobs
from web.scenario_store import ScenarioStore
from web.settings import Settings
from web.uploads import MissionUploads
from web.vehicle_state import VehicleState

# ---------------------------------------------------------------------- the service


class RunService(ScenarioStore, PlanJobs, VehicleState, RunJobs, MissionUploads):
    """See the module docstring; ``start()`` before use, ``stop()`` at the end."""

    def __init__(self, settings: Settings, fleet: FleetProvider) -> None:
        self.settings = settings
        self.fleet = fleet
        self.engine = Engine()
        self.planner = Planner(settings.max_plan_jobs, on_change=self._plan_changed,
                               cpu_limit_s=settings.plan_cpu_limit_s)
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
             run_wall_s: float | None = None, mission_s: float | None = None) -> None:
        """Append an event to the ring buffer (thread-safe).

        Each event carries the times a person reads: ``mission_s`` (seconds since every vehicle was in
        AUTO, the panel's one time base; ``None`` outside a run or before AUTO) and ``utc``.  ``t_s``
        (server seconds) stays for ordering and the API.
        """
        if mission_s is None:
            with contextlib.suppress(Exception):  # a run half set up has no clock yet
                mission_s = self.mission_time_s()
        utc = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-4] + "Z"
        with self._events_lock:
            self._event_id += 1
            self._events.append({
                "id": self._event_id, "t_s": round(self.wall_s(), 3), "kind": kind, "message": message,
                "vehicle": vehicle, "run_wall_s": finite_or_none(run_wall_s) if run_wall_s is not None else None,
                "mission_s": None if mission_s is None else round(mission_s, 1), "utc": utc,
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
        info, run = self._info, self._run
        if info is not None and info.auto_unix_s is None and run is not None \
                and run.record.search_start_rx_s is not None:
            info.auto_unix_s = time.time()  # the "all vehicles armed and in AUTO" event: mission time 0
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

    def config_public(self) -> dict[str, Any]:
        return {"auth_required": self.settings.token is not None, "fleet": json_safe(self.fleet.describe()),
                "live_hz": self.settings.live_hz, "vehicles": list(VEHICLES), "version": _version(),
                "tiles_url": self.settings.tiles_url}



def _version() -> str:
    try:
        from importlib.metadata import version

        return version("mts-gcs")
    except Exception:  # noqa: BLE001
        return "0"


def dumps(obj: Any) -> str:
    """Compact JSON (used for WebSocket frames)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)
