"""Vehicle links, their published state and the live frames (the engine loop's side of the service).

A mixin of :class:`web.service.RunService`: connecting the three links, the tick
that publishes vehicle states, planned segments and the live belief, and what
one WebSocket client is sent next.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.link.connection import LinkError, MavLink
from gcs.link.state import LinkState
from gcs.search.runner import SearchRun, densify
from planner.scenario import Scenario
from planner.search import VEHICLES
from web.errors import Invalid, NotFound
from web.planning import segment_summary
from web.records import (
    ACTIVE_PHASES,
    LiveCursor,
    VehicleMonitor,
    json_safe,
)


class VehicleState:
    """Links, vehicle states, the tick and the live frames."""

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
                link = MavLink(u, name=n, tlog=(tlog_dir / f"{n}.tlog") if tlog_dir is not None else None,
                               signing=self.fleet.signing)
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
            pct = 100.0 * seq / max(total - 1, 1) if seq is not None and total else None
            if run is not None and active:
                rv = run.record.vehicles.get(name)
                if rv is not None:
                    seq, total = rv.current_seq, len(rv.mission) or total
                progress = run.upload_progress.get(name)
                pct = _plan_progress_pct(run, i)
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
                "heartbeat_age_s": age, "upload_progress": progress, "mission_pct": pct,
                "positions": m.positions,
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
                    "run_id": self._info.id if self._info is not None else None,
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
        t = self.mission_time_s()  # the panel's one time base; before AUTO the curve keeps its t = 0 point
        if t is not None:
            self.mass_history.append([round(t, 2), round(b.mass, 6)])
        self.belief_version += 1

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


def _plan_progress_pct(run: SearchRun, i: int) -> float | None:
    """Vehicle ``i``'s progress along what is planned so far, in plan time, as a percentage.

    Item indices are not comparable (a follower's mission has 3-4 x the leader's items); plan time is
    shared by the three, so equal percentages mean level with the plan.  The base grows as segments
    are appended: it is "of what is planned", not of the whole search (whose end nobody knows).
    """
    if i >= len(run.vehicles):
        return None
    prog = run.vehicles[i].progress
    rows = prog.rows
    if rows.shape[0] < 2:
        return None
    t0, t1 = float(rows[0, 0]), float(rows[-1, 0])
    if not t1 > t0:
        return None
    return float(np.clip(100.0 * (prog.tau_s - t0) / (t1 - t0), 0.0, 100.0))
