"""The flying part of :class:`gcs.search.controller.SearchController`: segments planned, appended, switched.

A mixin only to keep each module short; its rules are the controller's (rules 3-6 in
:mod:`gcs.search.controller`).  No I/O: it reads the vehicles' state and queues commands.
"""

from __future__ import annotations

from typing import Any

from gcs.geo.local_frame import LocalFrame
from gcs.mission.options import follower_mission_options
from gcs.search.appending import append_segment, hold_point, rejoin_seq
from gcs.search.commands import Command, Plan
from gcs.search.handover import LoopHandover
from gcs.search.lookahead import LookaheadSizer
from gcs.search.records import RunOptions, RunRecord, VehicleState
from gcs.search.stall import LoopStall
from planner.belief import BeliefGrid
from planner.handover_rule import Planned
from planner.problem import FleetState, MissionContext
from planner.scenario import Scenario
from planner.search import SegmentPlan, SegmentStep

__all__ = ["FlightMixin"]


class FlightMixin:
    """Planning requests, mission appending, holding, rejoin and the segment switch."""

    scenario: Scenario
    ctx: MissionContext
    frame: LocalFrame
    opts: RunOptions
    record: RunRecord
    vehicles: list[VehicleState]
    sizer: LookaheadSizer
    planned: list[SegmentStep]
    k: int
    no_more: bool
    no_more_reason: str
    final_segment: bool
    detected: bool
    aborted: bool
    phase: str
    now_s: float
    plan_busy: int | None
    uploads_busy: set[str]
    _out: list[Command]
    _stall: LoopStall | None
    _handover: LoopHandover | None
    _segment_end_heading: dict[int, float]
    _cycle_t0_s: float

    def _emit(self, kind: str, message: str, vehicle: str | None = None, **data: Any) -> None:
        raise NotImplementedError

    def _finish(self) -> None:
        raise NotImplementedError

    def plan_time_s(self) -> float:
        raise NotImplementedError

    def time_cap_passed(self) -> bool:
        raise NotImplementedError

    def predicted_belief(self, steps: list[SegmentStep]) -> BeliefGrid:
        raise NotImplementedError

    def plan_ready(self, index: int, step: SegmentStep | Planned | None, planning_s: float) -> None:
        raise NotImplementedError

    # ------------------------------------------------------------------ planning
    def request_plan(self, index: int, state: FleetState, belief: BeliefGrid) -> Plan:
        """The ``Plan`` command for segment ``index``; the stall detector is asked for a goal first.

        When it fires a ``stall`` event says why and where the recovery heads.
        """
        goal: tuple[float, float] | None = None
        if self._stall is not None:
            goal, fired = self._stall.next_goal(belief, (float(state.leader[0]), float(state.leader[1])))
            if fired and goal is not None:
                self._emit("stall", f"segment {index}: stall detected (remaining mass {belief.mass:.3f}, down by "
                           f"at most {100 * self._stall.min_drop_fraction:.0f} % over "
                           f"{self._stall.window_segments} segments); heading for the heaviest unsearched "
                           f"cluster at ({goal[0]:.0f}, {goal[1]:.0f}) m", segment=index, goal_m=list(goal),
                           remaining_mass=belief.mass)
        self.plan_busy = index
        return Plan(index, state, belief, goal, None if self._handover is None else self._handover.memory)

    def next_plan(self, index: int, state: FleetState, uploaded: list[SegmentStep]) -> None:
        """Ask the worker for segment ``index``, or take it from the sweep being flown (:mod:`gcs.search.handover`).

        A worker's plan starts from ``state`` on the belief from reports plus the not yet flown
        rest of ``uploaded``; a queued sweep segment was planned with the sweep.
        """
        queued = self._handover.take(index) if self._handover is not None else None
        if queued is None:
            self._out.append(self.request_plan(index, state, self.predicted_belief(uploaded)))
            return
        self.plan_busy = index
        self.plan_ready(index, queued, 0.0)

    def record_plan(self, index: int, step: SegmentStep | None, planning_s: float) -> None:
        """Record a planned segment, feed the stall detector its predicted remaining mass, emit ``planned``."""
        if step is None:
            return
        self.record.segments.append(step.segment)
        self.record.planning_time_s.append(planning_s)
        if self._stall is not None:
            self._stall.segment_done(step.belief.mass)
        s = step.segment
        why = "" if s.origin == "optimizer" else f", origin {s.origin}"
        why += "" if s.stall_recovery_goal_m is None else ", stall recovery"
        self._emit("planned", f"segment {index}: planned in {planning_s:.2f} s, J={s.J:.1f} ET={s.ET:.1f} "
                   f"CB={s.CB:.2f}, azimuth {s.azimuth_deg:.0f} deg, {s.t_end_s - s.t_start_s:.0f} s long{why}",
                   segment=index, planning_s=planning_s)

    # ------------------------------------------------------------------ missions
    def append(self, step: SegmentStep) -> None:
        """Append ``step``'s segment to every vehicle's mission (:func:`gcs.search.appending.append_segment`).

        Every vehicle, followers included, keeps its planned speed changes as DO_CHANGE_SPEED items
        (feed-forward that survives a lost link); followers carry a sparser profile, the formation
        keeper corrects on top of them.
        """
        self.planned.append(step)
        self.append_segment_plan(step.segment)

    def append_segment_plan(self, seg: SegmentPlan) -> None:
        """Append the planned segment ``seg`` to every vehicle's mission and progress."""
        self._segment_end_heading[seg.index] = float(seg.trajectories["leader"][-1, 3])
        for v in self.vehicles:
            opts = self.opts.mission if v is self.vehicles[0] else follower_mission_options(self.opts.mission)
            samples = seg.trajectories[v.name]
            v.progress.extend(samples)
            append_segment(v, samples, seg.index, self.frame, opts, self.hold_xy(v, samples[-1], seg.index))
            self.record.missions[v.name].append(list(v.mission))

    def hold_xy(self, v: VehicleState, end: Any, index: int) -> tuple[float, float]:
        """Where ``v`` holds after the end ``end`` (a sample row) of segment ``index`` (a warning if at the end)."""
        radius = float(self.opts.mission.loiter_radius_m or self.scenario.uav.min_turn_radius_m)
        lead_heading = float(self._segment_end_heading.get(index, end[3]))
        centre = hold_point(self.ctx.obstacles, end, lead_heading, radius, 8.0 * self.ctx.rmin_m)
        if centre is None:
            self._emit("state", f"{v.name}: no clear holding circle ahead of the end of segment {index}; "
                       "it would hold at the end", v.name)
            return float(end[1]), float(end[2])
        return centre

    def rejoin(self, v: VehicleState, from_seq: int) -> int | None:
        """The item a vehicle that held at its final loiter flies to next (``None``: keep going)."""
        if not v.track.t_s:
            return None
        return rejoin_seq(v.mission, (v.track.x_m[-1], v.track.y_m[-1]), self.frame, from_seq)

    # ------------------------------------------------------------------ the segment switch
    def _lookahead_short(self) -> bool:
        last = self.planned[-1]
        return (len(self.planned) < self.k + 1 + self.opts.lookahead_segments
                or last.segment.t_end_s - self.plan_time_s() < self.sizer.lookahead_s())

    def _leader_done(self, t_end_s: float, seq: int | None) -> bool:
        lead = self.vehicles[0]
        return (self.plan_time_s() >= t_end_s - 1.0 or (seq is not None and lead.plan_seq >= seq)
                or self.time_cap_passed())

    def _advance(self) -> None:
        """Rules 3, 4 and 6: end, refill the look-ahead, or move the leader's segment on."""
        while True:
            if self.detected or self.aborted:
                self._finish()
                return
            if self.phase != "flying" or self.plan_busy is not None or self.uploads_busy:
                return
            stop = self.scenario.stop
            if not self.no_more and not self.time_cap_passed() and self._lookahead_short():
                last = self.planned[-1]
                max_segments = stop.segments if stop.mode == "segments" else 10**6
                if last.segment.t_end_s >= stop.time_cap_s or len(self.planned) >= max_segments:
                    self.no_more = True
                    # the missions on board are complete: a follower ahead of its plan that reaches
                    # its final loiter now has reached the end, not run out of segments
                    self.final_segment = True
                else:
                    self._cycle_t0_s = self.now_s
                    self.next_plan(len(self.planned), last.next_state, self.planned[self.k:])
                    return
            seg = self.planned[self.k].segment
            lead = self.vehicles[0]
            if self.k + 1 >= len(self.planned):  # flying the last segment
                self.final_segment = True
                if not self._leader_done(seg.t_end_s, lead.seqmap.base + len(lead.mission) - 1):
                    return
                if self.no_more_reason:
                    self.record.end_reason = self.no_more_reason
                elif self.time_cap_passed() and self.plan_time_s() < seg.t_end_s - 1.0:
                    self.record.end_reason = "time cap reached (vehicle time; the leader was behind its plan)"
                else:
                    self.record.end_reason = ("time cap reached" if seg.t_end_s >= stop.time_cap_s
                                              else f"{self.k + 1} segments flown")
                self._finish()
                return
            if not self._leader_done(seg.t_end_s, lead.segment_first_seq[self.k + 1]):
                return
            if self.time_cap_passed():
                self.record.end_reason = "time cap reached (vehicle time; the leader was behind its plan)"
                self._emit("error", f"time cap of {stop.time_cap_s:.0f} s of flight reached while the "
                           f"leader was still on segment {self.k}")
                self._finish()
                return
            self.k += 1
