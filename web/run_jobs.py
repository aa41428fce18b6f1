"""The closed-loop run of the service: start, phases, pause/resume/abort, writing the run directory.

A mixin of :class:`web.service.RunService`.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import copy
import datetime
import multiprocessing
import time
import uuid
from dataclasses import replace
from pathlib import Path
from typing import Any

from gcs.geo.local_frame import LocalFrame
from gcs.geo.origin import with_origin
from gcs.link.connection import LinkError
from gcs.search.runner import CANCELLED_REASON, RunError, RunOptions, SearchRun
from planner.belief import BeliefGrid
from web.errors import Conflict, Invalid, VehicleTimeout
from web.records import (
    ACTIVE_PHASES,
    RUN_OPTIMIZERS,
    RunInfo,
    json_safe,
)


class RunJobs:
    """The run the service started last and its commands."""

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
                    "mission_time_s": None, "auto_utc": None, "found": False, "detection": None, "end_reason": "",
                    "run_dir": None, "error": None,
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
            "plan_time_s": plan_t, "mission_time_s": self.mission_time_s(active_only=False),
            "auto_utc": _utc(info.auto_unix_s), "found": found, "detection": det, "end_reason": reason,
            "run_dir": str(info.run_dir), "error": info.error, "started_s": info.started_s,
            "finished_s": info.finished_s, "summary": info.summary, "speedup": self._speedup(),
        }
        safe: dict[str, Any] = json_safe(out)
        return safe

    def mission_time_s(self, active_only: bool = True) -> float | None:
        """The one time base the panel shows: the leader's seconds since every vehicle was in AUTO.

        ``None`` before AUTO (and, with ``active_only``, when no run is going: an offline plan's event
        has no mission time).  Vehicle time, so it reads the same as the run directory's figures at
        any speed-up.
        """
        info, run = self._info, self._run
        if info is None or run is None or run.record.search_start_rx_s is None:
            return None
        if active_only and info.phase not in ("running", "writing"):
            return None
        return max(0.0, run.sim_time_s() - run.record.search_start_s)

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
                run.record.end_reason = CANCELLED_REASON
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
                                                         self.settings.run_figures, self._provenance_args(info))
                info.summary = json_safe({k: summary.get(k) for k in (
                    "found", "end_reason", "segments", "flight_time_s", "wall_time_s", "detection")})
            except Exception as exc:  # noqa: BLE001
                self.emit("error", f"run {info.id}: writing the run directory failed: {exc}")
        info.finished_s = time.time()
        mission_s = self.mission_time_s()
        info.phase = "failed" if info.error else "done"
        reason = run.record.end_reason if run is not None else info.error
        self.emit("run_end", f"run {info.id}: {info.phase} ({reason})", data={"run_id": info.id,
                  "found": bool(run is not None and run.record.found), "run_dir": str(info.run_dir)},
                  mission_s=mission_s)

    def _provenance_args(self, info: RunInfo) -> dict[str, Any]:
        """What ``summary.json``'s ``provenance`` records about a panel run (as ``demo`` does)."""
        origin = self._origin
        return {"optimizer": info.optimizer, "seed": info.seed, "speedup": self._speedup(),
                "origin": None if origin is None else {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg,
                                                       "alt_m": origin.alt_m},
                "vehicles": [str(u) for u in (self._urls or [])], "started_utc": _utc(info.started_s),
                "ended_utc": _utc(time.time()), "started_by": "panel (POST /run)", "run_id": info.id,
                "scenario_id": info.scenario_id}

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



def _utc(unix_s: float | None) -> str | None:
    """``2026-12-16T21:03:04Z`` for a UNIX time (``None`` stays ``None``)."""
    if unix_s is None:
        return None
    return datetime.datetime.fromtimestamp(unix_s, datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _write_outputs(record: Any, run_dir: Path, figures: bool, prov: dict[str, Any]) -> dict[str, Any]:
    """Worker-process body: write the run directory (:func:`gcs.study.run_outputs.write_run_outputs`).

    ``summary.json`` gets ``provenance`` (version, git commit, the server's command line, seed,
    optimiser, origin, speed-up, start/end UTC) like a ``demo`` run's: a panel run is a record too.
    """
    from gcs.study.provenance import provenance
    from gcs.study.run_outputs import write_run_outputs

    out: dict[str, Any] = write_run_outputs(record, run_dir, figures, extra={"provenance": provenance(**prov)})
    return out


