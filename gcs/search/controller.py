"""The closed-loop search as a state machine with no I/O: events and ``now`` in, commands and a deadline out.

In the style of :mod:`gcs.protocol` (h11 / aioquic): no sockets, no clock, no asyncio, no
processes.  :class:`gcs.search.runner.SearchRun` (the asyncio driver) feeds it what the links
report and what its commands gave, and executes the commands it returns; a test feeds it events
and a fake clock (``tests/test_search_controller*.py``).

Events: :meth:`~SearchController.start`, :meth:`~SearchController.on_position`,
:meth:`~SearchController.on_gps_fix`, :meth:`~SearchController.on_system_time`,
:meth:`~SearchController.on_mission_current`, :meth:`~SearchController.on_air`,
:meth:`~SearchController.on_detection`, :meth:`~SearchController.on_link`,
:meth:`~SearchController.on_plan_ready`, :meth:`~SearchController.on_upload_result`,
:meth:`~SearchController.on_set_current_result`, :meth:`~SearchController.on_started`,
:meth:`~SearchController.on_timer` and the operator's ``on_pause`` / ``on_resume`` / ``on_abort``.
Commands: :mod:`gcs.search.commands`.

Rules
-----
1. ``start``: plan segment 0 from the scenario start on the prior.  Before the vehicles start,
   keep planning while fewer than ``lookahead_segments + 1`` segments or less than
   ``lookahead_s`` of plan exist, the first upload still fits in half of ``max_mission_items``,
   and the scenario's stop (time cap, segment count) is not reached.  No feasible segment 0: the
   run ends (``no feasible first segment``).
2. Upload every vehicle's mission (with the fence, if asked); a vehicle that got nothing: the run
   fails.  Then arm and AUTO all at once (``Start``); the search clock starts with the leader's
   time then.
3. Flying, on every timer: while the look-ahead is short (fewer than ``lookahead_segments``
   segments after the one flown, or less plan time left than :class:`gcs.search.lookahead.
   LookaheadSizer` asks) and the time cap has not passed, plan the next segment from the last
   one's end state on the belief from reports plus the not yet flown rest of what is uploaded,
   append it to every mission (:mod:`gcs.search.appending`) and upload it.  One plan + upload at
   a time; a failed upload is reported and the next segment's upload carries it again.
4. The leader is past segment ``k`` when within 1 s of its end in plan time or at the first item
   of ``k + 1``.  On the last segment it ends the run (time cap, segment count, no feasible
   segment, pattern complete).  The time cap in vehicle time ends the run whatever the plan says
   (a leader that held lags its plan).
5. A vehicle that held at its final loiter rejoins its plan after the next upload at the waypoint
   after its nearest one (``SetCurrent``); the plan + upload cycle ends with that switch (a late
   one would send it back).  Reaching the final loiter counts as a hold (``loiter`` event, the
   verdict reads it) only while more segments were to come.  A vehicle whose link came back gets
   its whole mission again with the next upload.
6. The first detection, or the operator's abort, ends the run at once when flying (when it
   comes earlier: as soon as the vehicles fly); a plan or upload under way is dropped; everyone
   to ``LOITER`` (abort: ``RTL``).  Pause: everyone to ``LOITER`` and nothing new is planned;
   resume: ``AUTO``.
7. Formation keeping while flying or paused (:mod:`gcs.search.formation_loop`): ``ChangeSpeed``
   commands; the ``slot`` law on every follower report (at 10 Hz positions a timer step of 0.1 s is
   2 vehicle seconds at speed-up 20), the ``lag`` law every ``formation_period_s``.
8. The deadline is the next formation step or ``poll_s`` away, whichever comes first; a timer
   within ``DUE_EARLY_S`` of it counts as on time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from gcs.geo.local_frame import LocalFrame
from gcs.mission.fence import build_fence
from gcs.protocol.detection import DetectionReport
from gcs.search.commands import (
    ChangeSpeed,
    Command,
    Done,
    Emit,
    Fail,
    RequestRates,
    SetCurrent,
    SetMode,
    Start,
    Upload,
)
from gcs.search.flight import FlightMixin
from gcs.search.formation_loop import FormationLoop, LagLaw
from gcs.search.handover import LoopHandover
from gcs.search.intake import PositionMsg, ReportIntake
from gcs.search.lookahead import LookaheadSizer
from gcs.search.records import RunError, RunEvent, RunOptions, RunRecord, VehicleState
from gcs.search.stall import PATTERNS, LoopStall
from planner.belief import BeliefGrid
from planner.handover_rule import Planned
from planner.problem import MissionContext
from planner.scenario import Scenario
from planner.search import SegmentStep, initial_fleet_state

__all__ = ["DUE_EARLY_S", "SearchController"]

#: A deadline this close ahead counts as reached.  An event loop fires a timer up to its clock
#: resolution early; on a simulated clock (which only moves when nothing is ready) a deadline one
#: ulp ahead that is never taken as reached would make the driver wake at once, for ever.
DUE_EARLY_S = 1e-6


class SearchController(FlightMixin):
    """One closed-loop search, without I/O (rules in the module docstring).

    Parameters
    ----------
    scenario, ctx, belief0 : the problem, its planning context and prior.
    frame : LocalFrame
        Local metres <-> WGS84 (pure arithmetic).
    opts : RunOptions
    record : RunRecord
        Filled in as the run goes (segments, missions, events, detection, end).
    vehicles : sequence of VehicleState
        Leader first; their fields are the run's per-vehicle state (the driver's windowed uploads
        keep ``onboard``, ``seqmap``, ``uploaded_len`` and the capacity fields up to date).
    t0_s : float
        The GCS time the run started (events are stamped ``now - t0_s``).
    """

    def __init__(self, scenario: Scenario, ctx: MissionContext, belief0: BeliefGrid, frame: LocalFrame,
                 opts: RunOptions, record: RunRecord, vehicles: Sequence[VehicleState], t0_s: float) -> None:
        self.scenario, self.ctx, self.belief0, self.frame = scenario, ctx, belief0, frame
        self.opts, self.record = opts, record
        self.vehicles = list(vehicles)
        self.by_name = {v.name: v for v in self.vehicles}
        self.t0_s = t0_s
        self.now_s = t0_s
        self.phase = "idle"
        self.sizer = LookaheadSizer(opts.lookahead_s, opts.lookahead_cycles)
        self.intake = ReportIntake(self.vehicles, frame, record, belief0, ctx.sensor_radius_m, opts.densify_m,
                                   self.sizer, self._emit)
        self._out: list[Command] = []
        self.planned: list[SegmentStep] = []
        self.k = 0  # segment the leader is flying
        self.no_more = False
        self.no_more_reason = ""
        self.final_segment = False
        self.detected = False
        self.aborted = False
        self.plan_busy: int | None = None  # index of the segment being planned
        self.uploads_busy: set[str] = set()
        self.upload_index = -1
        self._holding: dict[str, int | None] = {}  # per vehicle in the upload: plan index of the loiter it holds at
        self._cycle_t0_s = 0.0
        self._segment_end_heading: dict[int, float] = {}
        self._next_formation_s = math.inf
        self._stall = LoopStall.for_run(scenario, opts.optimizer, ctx.waypoint_max_m)
        if self._stall is not None:
            self._stall.start(belief0.mass)
        self._handover = LoopHandover.for_run(scenario, opts.optimizer)
        lo, hi = scenario.uav.speed_range_m_s
        self.formation: LagLaw | FormationLoop = (
            FormationLoop(self.vehicles, (lo, hi), self.sizer.vehicle_time_rate, self._emit,
                          speed_time_constant_s=opts.speed_time_constant_s)
            if opts.formation_law == "slot" else LagLaw((lo, hi), opts.formation_gain_1_s))

    # ------------------------------------------------------------------ plumbing
    def _emit(self, kind: str, message: str, vehicle: str | None = None, **data: Any) -> None:
        ev = RunEvent(self.now_s - self.t0_s, kind, message, vehicle, data)
        self.record.events.append(ev)
        self._out.append(Emit(ev))

    def take_commands(self) -> list[Command]:
        out, self._out = self._out, []
        return out

    def _tick(self, now_s: float) -> None:
        self.now_s = max(self.now_s, now_s)

    def next_deadline(self) -> float:
        """GCS time of the next :meth:`on_timer` the controller needs."""
        return min(self._next_formation_s, self.now_s + self.opts.poll_s)

    # ------------------------------------------------------------------ reports
    def on_position(self, vehicle: str, msg: PositionMsg, now_s: float) -> list[Command]:
        self._tick(now_s)
        v = self.by_name[vehicle]
        if self.intake.position(v, msg):
            self._out.append(RequestRates(vehicle, "reboot"))
        keeping = isinstance(self.formation, FormationLoop) and v is not self.vehicles[0]
        if keeping and self.phase in ("flying", "paused"):
            for name, cmd in self.formation.step(self.vehicles[0], [v]):  # per report (rule 7)
                self._out.append(ChangeSpeed(name, cmd))
        return self.take_commands()

    def on_gps_fix(self, vehicle: str, fix_type: int) -> list[Command]:
        ReportIntake.telemetry(self.by_name[vehicle]).filter.gps_raw(fix_type)
        return []

    def on_system_time(self, vehicle: str, time_unix_usec: int, time_boot_ms: int) -> list[Command]:
        ReportIntake.telemetry(self.by_name[vehicle]).filter.system_time(time_unix_usec, time_boot_ms)
        return []

    def on_mission_current(self, vehicle: str, seq: int, now_s: float) -> list[Command]:
        self._tick(now_s)
        self.intake.holds_count = self.phase == "flying" and not self.final_segment
        self.intake.mission_current(self.by_name[vehicle], seq, now_s - self.t0_s)
        return self.take_commands()

    def on_air(self, vehicle: str, msg: Any) -> list[Command]:
        """A ``WIND`` or ``VFR_HUD`` (used by the ``slot`` law)."""
        if isinstance(self.formation, FormationLoop):
            self.formation.on_air(self.by_name[vehicle], msg)
        return []

    def on_detection(self, vehicle: str, report: DetectionReport, rx_s: float, now_s: float) -> list[Command]:
        self._tick(now_s)
        if self.intake.detection(self.by_name[vehicle], report, rx_s, now_s - self.t0_s):
            self.detected = True
            if self.phase in ("flying", "paused"):
                self._advance()  # at once: a plan or upload under way is dropped
        return self.take_commands()

    def on_link(self, vehicle: str, up: bool, now_s: float, lost_after_s: float = 0.0) -> list[Command]:
        """The link to ``vehicle`` was lost (``up=False``) or came back."""
        self._tick(now_s)
        v = self.by_name[vehicle]
        if not up and v.link_up:
            v.link_up = False
            v.link_lost_since = now_s
            self._emit("link_lost", f"{v.name}: link lost (no heartbeat for {lost_after_s:g} s)", v.name)
        elif up and not v.link_up:
            v.link_up = True
            self.close_link_loss(v)
            v.needs_resync = True
            self._emit("link_regained", f"{v.name}: link regained", v.name)
            self._out.append(RequestRates(vehicle, "link regained"))  # a rebooted autopilot forgot them
        return self.take_commands()

    def close_link_loss(self, v: VehicleState) -> None:
        if v.link_lost_since is not None:
            v.link_lost_max_s = max(v.link_lost_max_s, self.now_s - v.link_lost_since)
            v.link_lost_since = None

    # ------------------------------------------------------------------ what the loop reads
    def plan_time_s(self) -> float:
        """The leader's progress along the plan (plan time of its nearest planned point)."""
        return self.vehicles[0].progress.tau_s

    def sim_time_s(self) -> float:
        """The leader's time at its last accepted report (its boot clock, continued across a reboot)."""
        tr = self.vehicles[0].track
        return tr.t_s[-1] if tr.t_s else 0.0

    def time_cap_passed(self) -> bool:
        """Whether the leader has flown the scenario's time cap (vehicle time since AUTO), whatever the plan says."""
        return self.sim_time_s() - self.record.search_start_s >= self.scenario.stop.time_cap_s

    def belief_from_reports(self) -> BeliefGrid:
        return self.intake.belief_from_reports()

    def predicted_belief(self, steps: Sequence[SegmentStep]) -> BeliefGrid:
        """Belief from reports plus the not yet flown rest of the uploaded segments (planned)."""
        b = self.belief_from_reports()
        now = self.plan_time_s()
        rest = [s.segment.trajectories[n][s.segment.trajectories[n][:, 0] > now, 1:3]
                for s in steps for n in self.by_name]
        pts = np.concatenate(rest)
        return b.observe(pts, self.ctx.sensor_radius_m) if len(pts) else b

    # ------------------------------------------------------------------ start-up
    def start(self, now_s: float) -> list[Command]:
        """The vehicles answered and are what we fly: plan segment 0 (rule 1)."""
        self._tick(now_s)
        self.phase = "planning"
        state = initial_fleet_state(self.ctx, self.scenario)
        self._out.append(self.request_plan(0, state, self.belief0))
        return self.take_commands()

    def _startup_wants_more(self) -> bool:
        last = self.planned[-1]
        k = len(self.planned)
        if k > self.opts.lookahead_segments and last.segment.t_end_s >= self.opts.lookahead_s:
            return False
        if k >= 100 or max(len(v.mission) for v in self.vehicles) > self.opts.max_mission_items // 2:
            return False  # the first upload must fit (and leave room) under max_mission_items
        stop = self.scenario.stop
        return not (last.segment.t_end_s >= stop.time_cap_s or (stop.mode == "segments" and k >= stop.segments))

    def _startup_plan_ready(self, index: int, step: SegmentStep | None) -> None:
        if step is None and index == 0:
            self.record.end_reason = "no feasible first segment"
            self.phase = "ending"
            self._out.append(Done())
            return
        if step is not None:
            self.append(step)
            if self._startup_wants_more():
                self.next_plan(len(self.planned), self.planned[-1].next_state, self.planned)
                return
        if self.opts.fence:
            fence = build_fence(self.scenario.area.width_m, self.scenario.area.height_m,
                                self.ctx.obstacles.grown_rings_m(), self.frame, self.scenario.area.polygon_m)
            for v in self.vehicles:
                self.record.fences[v.name] = fence  # sent with the first mission upload
        self.phase = "uploading"
        self._upload_all(len(self.planned) - 1)

    def _startup_uploads_done(self) -> None:
        if any(v.uploaded_len == 0 for v in self.vehicles):
            self.phase = "ending"
            self._out.append(Fail(RunError("the first segment could not be uploaded to every vehicle")))
            return
        self._out.append(Start())  # the phase stays "uploading" until every vehicle is in AUTO (as the panel knows it)

    def on_started(self, leader_rx_s: float, now_s: float) -> list[Command]:
        """Every vehicle armed and in AUTO (``leader_rx_s``: the leader link's clock then)."""
        self._tick(now_s)
        self.record.search_start_s = self.sim_time_s()
        self.record.search_start_rx_s = leader_rx_s
        self._emit("state", "all vehicles armed and in AUTO")
        self.phase = "flying"
        self._next_formation_s = now_s + self.opts.formation_period_s
        self.record.formation_keeping = self.formation.summary()
        return self.take_commands()

    # ------------------------------------------------------------------ uploads
    def _upload_all(self, index: int) -> None:
        self.upload_index = index
        self.uploads_busy = {v.name for v in self.vehicles}
        for v in self.vehicles:
            fence = v.uploaded_len == 0 and v.name in self.record.fences
            holding = v.uploaded_len > 0 and v.current_seq >= v.uploaded_len - 1  # at its old final loiter
            self._holding[v.name] = v.seqmap.absolute(v.uploaded_len - 1) if holding else None
            label = f"mission to segment {index}" + (" and fence" if fence else "")
            self._out.append(Upload(v.name, index, label, fence))

    def on_upload_result(self, vehicle: str, index: int, ok: bool, now_s: float) -> list[Command]:
        """The driver put ``v.mission`` (or a window of it) on ``vehicle``, or could not (reported already)."""
        self._tick(now_s)
        v = self.by_name[vehicle]
        hold_at = self._holding.pop(vehicle, None)
        rejoining = False
        if ok:
            if hold_at is not None and self.phase in ("flying", "paused"):
                seq = self.rejoin(v, v.seqmap.to_seq(hold_at))
                if seq is not None:
                    self._out.append(SetCurrent(vehicle, seq))
                    rejoining = True  # the cycle ends with the rejoin (a late one would send it back)
            if v.needs_resync:
                self._emit("state", f"{v.name}: mission re-sent after the link came back (item {v.current_seq})",
                           v.name)
                v.needs_resync = False
        if not rejoining and index == self.upload_index:
            self._settled(vehicle)
        return self.take_commands()

    def on_set_current_result(self, vehicle: str, seq: int, result: str, now_s: float) -> list[Command]:
        self._tick(now_s)
        self._emit("state", f"{vehicle}: held at its final loiter; rejoins its plan at item {seq} "
                   f"({result.lower()})", vehicle, seq=seq)
        self._settled(vehicle)
        return self.take_commands()

    def _settled(self, vehicle: str) -> None:
        """``vehicle`` is done with this cycle's upload (and rejoin); the last one ends the cycle."""
        if vehicle not in self.uploads_busy:
            return
        self.uploads_busy.discard(vehicle)
        if self.uploads_busy:
            return
        if self.phase == "uploading":
            self._startup_uploads_done()
        else:
            self.sizer.cycle_done(self.now_s - self._cycle_t0_s)
            self._advance()

    # ------------------------------------------------------------------ planning
    def on_plan_ready(self, index: int, step: SegmentStep | Planned | None, planning_s: float,
                      now_s: float) -> list[Command]:
        """The worker planned segment ``index`` (``None``: no feasible segment) in ``planning_s``.

        A :class:`~planner.handover_rule.Planned` (runs with the sweep hand-over) is one segment or
        a sweep's segments: the first is flown now, the rest queued (:mod:`gcs.search.handover`).
        """
        self._tick(now_s)
        if self.plan_busy != index:
            return self.take_commands()  # dropped (the run is ending)
        self.plan_ready(index, step, planning_s)
        return self.take_commands()

    def plan_ready(self, index: int, step: SegmentStep | Planned | None, planning_s: float) -> None:
        """Segment ``index`` is planned (by the worker, or taken from the sweep being flown)."""
        self.plan_busy = None
        if isinstance(step, Planned):
            planned = step
            step = self._handover.accept(planned) if self._handover is not None else \
                (planned.steps[0] if planned.steps else None)
            if planned.swept and step is not None:
                last = planned.steps[-1].segment
                self._emit("handover", f"segment {index}: the remaining belief (mass {step.belief.mass:.3f} after "
                           f"it) is handed over to a {last.origin} of {len(planned.steps)} segments, "
                           f"{last.t_end_s - step.segment.t_start_s:.0f} s to t={last.t_end_s:.0f} s",
                           segment=index, segments=len(planned.steps), origin=last.origin)
        self.record_plan(index, step, planning_s)
        if self.phase == "planning":
            self._startup_plan_ready(index, step)
        elif step is None:
            self.no_more = True
            pattern = self.opts.optimizer in PATTERNS
            self.no_more_reason = (f"{self.opts.optimizer} pattern complete" if pattern
                                   else f"no feasible segment after segment {len(self.planned) - 1}")
            self._advance()
        else:
            self.append(step)
            self._upload_all(step.segment.index)

    # ------------------------------------------------------------------ flying
    def on_timer(self, now_s: float) -> list[Command]:
        self._tick(now_s)
        if self.phase in ("flying", "paused") and now_s + DUE_EARLY_S >= self._next_formation_s:
            self._next_formation_s = now_s + self.opts.formation_period_s
            for name, cmd in self.formation.step(self.vehicles[0], self.vehicles[1:]):
                self._out.append(ChangeSpeed(name, cmd))
        if self.phase == "flying":
            self._advance()
        return self.take_commands()

    def _finish(self) -> None:
        self.phase = "ending"
        self.plan_busy = None
        self.uploads_busy = set()
        self.record.search_end_s = self.sim_time_s()
        self.record.formation_keeping = self.formation.summary()
        if self.detected:
            self.record.found = True
            self.record.end_reason = "target detected"
        if self.aborted:
            self.record.end_reason = "aborted by the operator"
            self._out.append(SetMode("RTL", self.record.end_reason))
        else:
            self._out.append(SetMode("LOITER", self.record.end_reason))
        self._out.append(Done())

    # ------------------------------------------------------------------ operator
    def on_pause(self, now_s: float) -> list[Command]:
        self._tick(now_s)
        if self.phase != "flying":
            raise RunError(f"pause: the run is {self.phase}, not flying")
        self.phase = "paused"
        return [*self.take_commands(), SetMode("LOITER", "paused by the operator")]

    def on_resume(self, now_s: float) -> list[Command]:
        self._tick(now_s)
        if self.phase != "paused":
            raise RunError(f"resume: the run is {self.phase}, not paused")
        self.phase = "flying"
        return [*self.take_commands(), SetMode("AUTO", "resumed by the operator")]

    def on_abort(self, now_s: float) -> list[Command]:
        self._tick(now_s)
        if self.phase == "idle":
            raise RunError("abort: the run has not started")
        self.aborted = True
        if self.phase in ("paused", "flying"):
            self._advance()
        return self.take_commands()
