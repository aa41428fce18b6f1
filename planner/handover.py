"""Sweep hand-over: MTS segments must beat sweeping the remaining belief (issue 10).

The receding-horizon planner is greedy over one segment (plus the cost-to-go
tail).  While the belief is concentrated that wins by far; once what is left
is diffuse (the tails of a ring prior, a uniform prior, the scraps between
earlier segments) it wanders, and a parallel sweep covers the rest faster -
and with the time cap set to a sweep's full-coverage time, only a sweep can
still cover it all.  The choice is made explicit:

* :meth:`SweepHandover.option` plans a parallel sweep of the *remaining*
  belief from a fleet state: the lawnmower's machinery
  (:mod:`planner.lawnmower`: same formation, swath, Dubins turns, guard
  checks, gates), but the outer lanes at the guard limits so their swaths
  reach the area edges (``MIN_SIDE_LAP``), each lane clipped to where the
  samples holding all but ``LEFT_OUT_FRACTION`` of the remaining mass lie
  (split at searched gaps longer than ``SPLIT_GAP_M``).  Four candidates:
  east-west or north-south lanes, taken nearest first (the boustrophedon) or
  by mass per metre flown (:class:`_RatePlanner`).  Coverage first: of those
  with which ``COVER_GOAL`` (99 %) of the prior's mass is searched by the cap
  the one with the least truncated expected time
  ``C = dt * sum_{t0 <= t < cap} m(t)`` (``m`` = remaining mass, held after
  the sweep; followers assumed in their slots), else the one covering most.
* :meth:`SweepHandover.hand_over` decides, for each planned MTS segment
  (planned and judged without the hidden target) once more than 2 % of the
  prior has been searched (``planner.handover_rule.armed``: a transit to the mass is
  no reason to sweep), whether to fly the sweep instead:

  - **deadline**: no sweep planned from the segment's end (with the
    belief it leaves) would reach ``COVER_GOAL`` before the cap - hand over
    now (a one-step look-ahead; when even the sweep from here cannot reach
    it: once its whole flight would no longer fit).  Judged on the goal and
    not on finishing the sweep, since the last lanes of a ring prior hold
    almost nothing, and after the segment, which searches too: MTS keeps
    the formation longer on wide priors;
  - otherwise only if both hold: **rate** - MTS's detection rate over its
    last ``RATE_WINDOW_SEGMENTS`` segments (the planned one included) is
    below the sweep's mean rate (Smith's ratio rule: the higher-rate
    activity first; a transit of one or two segments is no reason), and
    **rollout** - ``C(segment) + C(sweep after it) >= C(sweep now)`` (a
    one-step rollout with the sweep as base policy, Bertsekas).

  Optionally (``SweepHandover.square``, off by default) the candidates also
  include the IAMSAR expanding square about the datum, alone or before lanes
  (:mod:`planner.handover_square`), under the same rule.  Off because on the
  benchmark's wide rings, where it is the faster pattern, it never reaches
  ``COVER_GOAL`` by the cap (ring8-0 at 406 s: 96-98 % of what the lanes
  cover, 95 % of the remaining mass against 99.7 %), so it was never
  chosen and only doubled the planning time.

  The candidates also include core-first sweeps (``SweepHandover.nested``,
  on; :mod:`planner.handover_nested`): lanes over the densest 80 % of the
  remaining mass first, then a full sweep of what they leave - IAMSAR's
  successive search areas, under the same rule.  On the benchmark's ring4
  instance 0 three of five targets were found 2.9-4.7 x sooner, one 3.7 x later.

  With no feasible segment at all the sweep is flown instead of ending the
  plan with "no feasible segment".  After a sweep MTS resumes if time and
  mass remain.

Segments of a sweep have ``origin = "sweep"`` in ``plan.json``.  Pure: no I/O;
deterministic (no random numbers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from planner.belief import BeliefGrid
from planner.cost import remaining_mass_curve
from planner.dubins import DubinsPaths, pose_at, shortest_paths
from planner.formation import simulate_followers
from planner.lawnmower import Gate, Lane, LaneLayout, _layout, _Leg, _Option, _Planner, _Setup, leg_segment
from planner.mission_plan import Detection, SegmentPlan, SegmentStep, first_detection
from planner.problem import FleetState, MissionContext

FloatArray = NDArray[np.float64]
LEFT_OUT_FRACTION = 0.003
"""Share of the remaining mass (the lightest samples) the sweep's lanes need not cover."""
SPLIT_GAP_M = 4000.0
"""A lane is split where the remaining belief along it has a gap longer than this (searched ground)."""
MIN_SIDE_LAP = 0.03
"""Side-lap of the hand-over's lanes (the baseline keeps 10 % and leaves the edge strips; here the
outer lanes sit at the guard limits and the fewest lanes with at least 3 % = 45 m side-lap fill the
gap, wider than the followers' lateral tracking error on straight lanes, ~10 m p95)."""
ORIGIN = "sweep"
COVER_GOAL = 0.99
"""Share of the prior's mass the mission should have searched by the time cap (the deadline test)."""
SQUARE_PREFIXES = (0.2, 0.5)
"""Shares of the expanding square's legs after which a lane sweep of the rest is tried (planner.handover_square)."""
RATE_WINDOW_SEGMENTS = 3
"""MTS's detection rate is judged over this many segments (a transit of one or two segments is no reason)."""


@dataclass(frozen=True)
class SweepOption:
    """A planned sweep of the remaining belief from ``t0_s`` and its truncated expected time."""

    t0_s: float
    legs: tuple[_Leg, ...]
    cost_s: float  # dt * sum of the remaining mass from t0 to the cap (held after the sweep)
    covered_mass: float  # mass the sweep observes before the cap
    duration_s: float  # flight time of the sweep before the cap
    full_duration_s: float  # flight time of the whole sweep (may exceed the time left)
    goal_s: float  # time after t0 at which COVER_GOAL of the prior's mass is found (inf: not by the cap)
    layout_index: int = 0  # which of SweepHandover.layouts (lane direction)
    origin: str = "sweep"  # plan.json origin of its segments: "sweep" (lanes) or "expanding-square"

    @property
    def rate(self) -> float:
        """Mean detection rate of the sweep (mass per second)."""
        return self.covered_mass / self.duration_s if self.duration_s > 0 else 0.0


def _clip_lanes(st: _Setup, layout: LaneLayout, belief: BeliefGrid, left_out: float = LEFT_OUT_FRACTION
                ) -> tuple[tuple[Lane, ...], FloatArray]:
    """The layout's lanes clipped to the remaining belief in each lane's share of the area, and their masses.

    The lightest samples holding ``left_out`` of the remaining mass are left out.
    """
    v = belief.values
    flat = np.sort(v.ravel())
    total = float(flat.sum())
    if not total > 0:
        return (), np.empty(0)
    cut = flat[min(int(np.searchsorted(np.cumsum(flat), left_out * total, side="right")), flat.size - 1)
               if left_out > 0 else 0]
    keep = v >= max(float(cut), 1e-300)
    gx, gy = belief.sample_xy()
    along, across = (gx[keep], gy[keep]) if st.axis == "x" else (gy[keep], gx[keep])
    val = v[keep]
    offsets = np.array(layout.line_offsets_m)
    if offsets.size == 0:
        return (), np.empty(0)
    line = np.abs(across[:, None] - offsets[None, :]).argmin(axis=1)  # nearest lane line owns a sample
    pad = st.ctx.sensor_radius_m
    min_len = 2.0 * st.ctx.rmin_m
    out: list[Lane] = []
    masses: list[float] = []
    for ln in layout.lanes:
        own = line == ln.line
        order = np.argsort(along[own], kind="stable")
        sel, w = along[own][order], val[own][order]
        inside = ((sel >= ln.along_start_m - pad - st.radius_m - st.distance_m)
                  & (sel <= ln.along_end_m + pad + st.radius_m + st.distance_m))
        sel, w = sel[inside], w[inside]
        if sel.size == 0:
            continue
        breaks = np.flatnonzero(np.diff(sel) > SPLIT_GAP_M)
        starts = np.concatenate([[sel[0]], sel[breaks + 1]])
        ends = np.concatenate([sel[breaks], [sel[-1]]])
        for a, b in zip(starts - pad, ends + pad, strict=True):
            a, b = max(float(a), ln.along_start_m), min(float(b), ln.along_end_m)
            if b - a < min_len:  # a short patch: a lane of the shortest length around it
                mid = 0.5 * (a + b)
                a = max(ln.along_start_m, min(mid - 0.5 * min_len, ln.along_end_m - min_len))
                b = min(ln.along_end_m, a + min_len)
            if b - a < min_len - 1e-6:
                continue
            out.append(Lane(len(out), ln.line, ln.across_m, a, b, ln.component))
            masses.append(float(w[(sel >= a - pad) & (sel <= b + pad)].sum()))
    return tuple(out), np.array(masses)


class _RatePlanner(_Planner):
    """The lawnmower's planner with lanes taken in decreasing order of remaining mass per metre flown.

    Each candidate lane (either direction) is scored by its mass over the
    connection (Dubins, from the current pose) plus the lane's length: the
    greedy rate rule at the lane level, so the sweep starts where the belief
    is and not merely at the nearest lane.  Connections are validated as the
    lawnmower does (first valid in that order); transits between free regions
    are the lawnmower's.
    """

    def __init__(self, st: _Setup, layout: LaneLayout, start: FloatArray, lane_mass: FloatArray) -> None:
        super().__init__(st, layout, start)
        self.lane_mass = lane_mass

    def _by_rate(self, options: list[_Option]) -> list[_Option]:
        out = []
        for o in self.with_lengths(options):
            metres = o.key[-1] + self.lanes[o.lane].length_m
            out.append(replace(o, key=(-float(self.lane_mass[o.lane]) / max(metres, 1.0), o.key[-1], o.lane)))
        return out

    def _choose(self, kind: str, same_component: bool) -> bool:
        st = self.st
        comp = self.lanes[self.cur].component if self.cur >= 0 else -1
        options: list[_Option] = []
        for ln in self.lanes:
            if self.visited[ln.index] or (same_component and ln.component != comp):
                continue
            for direction in (1, -1):
                lane = self.lane_leg(ln.index, direction)
                options.append(_Option((0.0,), (_Leg(self.pose, lane.start, st.psi0_deg, kind), lane),
                                       ln.index, direction))
        choice = self.first_valid(self._by_rate(options), self.psi) if options else None
        if choice is None:
            return False
        self.apply(choice)
        return True

    def first_lane(self) -> bool:
        return self._choose("approach", same_component=False)

    def next_in_region(self) -> bool:
        return self._choose("turn", same_component=True)


def _sample(st: _Setup, legs: tuple[_Leg, ...], pose0: FloatArray, psi0_deg: float, n_max: int
            ) -> tuple[FloatArray, FloatArray, NDArray[np.int64], DubinsPaths]:
    """Leader poses ``(T, 3)`` and azimuth ``(T,)`` at ``dt`` along ``legs``, the leg of each step, the paths."""
    dt, v = st.ctx.dt_s, st.speed_m_s
    paths = shortest_paths(np.array([lg.start for lg in legs]), np.array([lg.goal for lg in legs]), st.radius_m)
    cum = np.concatenate([[0.0], np.cumsum(paths.total_length_m)])
    n = max(1, min(int(math.floor(cum[-1] / (v * dt) + 1e-9)) + 1, n_max))
    s = np.arange(n) * v * dt
    leg_of = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(legs) - 1)
    sub = DubinsPaths(paths.start[leg_of], paths.goal[leg_of], paths.radius_m[leg_of], paths.word[leg_of],
                      paths.lengths_m[leg_of])
    leader = pose_at(sub, (s - cum[leg_of])[:, None])[:, 0]
    leader[0] = pose0
    bounds = np.searchsorted(leg_of, np.arange(len(legs) + 1))
    psi = np.empty(n)
    cur = psi0_deg
    for j, lg in enumerate(legs):
        a, b = int(bounds[j]), int(bounds[j + 1])
        if a < b:
            psi[a:b] = st.ramp_deg(cur, lg.psi_cmd_deg, np.arange(b - a) * dt)
            cur = float(st.ramp_deg(cur, lg.psi_cmd_deg, (b - a) * dt))
    return leader, psi, np.asarray(leg_of, dtype=np.int64), paths


@dataclass
class SweepHandover:
    """Plans and scores sweeps of the remaining belief for one mission (module docstring)."""

    ctx: MissionContext
    layouts: tuple[tuple[_Setup, LaneLayout], ...]  # east-west and north-south lanes
    time_cap_s: float
    window_segments: int = RATE_WINDOW_SEGMENTS
    history: list[tuple[float, float]] = field(default_factory=list)  # (t_s, mass) at MTS segment ends
    prior_mass: float = 1.0  # the prior's mass (COVER_GOAL is a share of it)
    square: bool = False  # offer the expanding square about the datum too (planner.handover_square)
    nested: bool = True  # offer the dense core's lanes first, then the rest's (planner.handover_nested)
    _now: SweepOption | None = None  # cached sweep from the latest state
    _gates: list[Gate] | None = None  # lawnmower._find_gates is slow; the same for both lane axes

    def restart(self, t_s: float, mass: float) -> None:
        """Start judging MTS's rate afresh from here (when armed, after a sweep or a backtrack)."""
        self.history = [(float(t_s), float(mass))]
        self._now = None

    def resume(self, history: tuple[tuple[float, float], ...]) -> None:
        """Continue from a rate window kept elsewhere (the closed loop's :class:`planner.handover_rule.HandoverMemory`).

        The cached sweep of the previous decision is dropped: it was planned on
        that decision's predicted belief, not on the one the caller has now.
        """
        self.history = [(float(t), float(m)) for t, m in history]
        self._now = None

    def segment_accepted(self, t_s: float, mass: float) -> None:
        """Record an MTS segment's end (time, remaining mass)."""
        self.history.append((float(t_s), float(mass)))

    def hand_over(self, state: FleetState, belief: BeliefGrid, step: SegmentStep | None) -> SweepOption | None:
        """The sweep to fly instead of the planned segment ``step`` (flown without a target), or ``None``.

        ``step`` None (no feasible segment): the sweep from ``state`` if any.
        Otherwise both tests of the module docstring must say so: the rate
        test (MTS's detection rate over its last ``window_segments`` segments,
        the planned one included, below the sweep's mean rate; not before that
        many segments) and the rollout test.
        """
        now = self._now if self._now is not None and self._now.t0_s == state.t_s else None
        now = now or self.option(state, belief)
        self._now = None
        if now is None:
            return None
        if step is None:
            return now
        seg = step.segment
        after: SweepOption | None = None
        if math.isfinite(now.goal_s):  # deadline: after this segment no sweep would reach COVER_GOAL by the cap
            after = self.option(step.next_state, step.belief)
            if after is None or not math.isfinite(after.goal_s):
                return now
        elif now.full_duration_s + (seg.t_end_s - seg.t_start_s) > self.time_cap_s - state.t_s:
            return now  # the goal is out of reach already: hand over once the whole sweep no longer fits
        pts = [*self.history, (seg.t_end_s, step.belief.mass)]
        w = self.window_segments
        if len(pts) <= w:
            self._now = after
            return None
        (t0, m0), (t1, m1) = pts[-1 - w], pts[-1]
        if t1 > t0 and (m0 - m1) / (t1 - t0) >= now.rate:
            self._now = after
            return None
        after = after or self.option(step.next_state, step.belief)
        left_s = max(0.0, self.time_cap_s - step.next_state.t_s)
        rest = after.cost_s if after is not None else step.belief.mass * left_s
        if self.segment_cost_s(belief, seg.trajectories) + rest >= now.cost_s:
            return now
        self._now = after
        return None

    @classmethod
    def for_context(cls, ctx: MissionContext) -> SweepHandover | None:
        """``None`` when the scenario switches the hand-over off or no lane layout fits the area."""
        sc = ctx.scenario
        if not sc.planning.sweep_handover:
            return None
        layouts = []
        for axis in ("x", "y"):
            try:
                st = _Setup.build(sc, axis)
                layouts.append((st, _layout(st, edge_to_edge_overlap=MIN_SIDE_LAP)))
            except ValueError:
                continue
        return cls(ctx, tuple(layouts), sc.stop.time_cap_s) if layouts else None

    def option(self, state: FleetState, belief: BeliefGrid) -> SweepOption | None:
        """The sweep of ``belief`` to fly from ``state``; ``None``: nothing to fly.

        Candidates: both lane directions, lanes by mass rate or nearest first
        (the boustrophedon, shorter in total).  Coverage first: of those with
        which ``COVER_GOAL`` of the prior's mass is searched by the cap the
        cheapest (truncated expected time); if none reaches it, the one that
        covers the most.
        """
        opts = [o for k in range(len(self.layouts)) for rate in (True, False)
                if (o := self._option(k, state, belief, rate)) is not None]
        if self.square:
            opts += self._square_options(state, belief)
        if self.nested:
            from planner.handover_nested import nested_options

            opts += nested_options(self, state, belief)
        if not opts:
            return None
        goal = [o for o in opts if math.isfinite(o.goal_s)]
        if goal:
            return min(goal, key=lambda o: o.cost_s)
        return max(opts, key=lambda o: o.covered_mass)

    def _option(self, k: int, state: FleetState, belief: BeliefGrid, by_rate: bool,
                left_out: float = LEFT_OUT_FRACTION) -> SweepOption | None:
        st, layout = self.layouts[k]
        left_s = self.time_cap_s - state.t_s
        if left_s <= 0:
            return None
        lanes, lane_mass = _clip_lanes(st, layout, belief, left_out)
        if not lanes:
            return None
        lay = LaneLayout(layout.lane_axis, layout.azimuth_deg, layout.swath_m, layout.spacing_m,
                         layout.leader_radius_m, layout.skip_lanes, layout.line_offsets_m, lanes)
        start = np.asarray(state.leader, dtype=np.float64).copy()
        pl = _RatePlanner(st, lay, start, lane_mass) if by_rate else _Planner(st, lay, start)
        if self._gates is None:  # the gates depend on the obstacles only (not the lane axis): once per mission
            self._gates = pl.gates()
        pl._gates = self._gates
        pl.psi = float(state.azimuth_deg)
        pl.max_length_m = math.inf  # the whole sweep: its length tells whether it still fits before the cap
        try:
            legs = tuple(pl.run())
        except ValueError:
            return None
        if not legs:
            return None
        return self._score(k, legs, state, belief, pl.total_m / st.speed_m_s, ORIGIN)

    def _square_options(self, state: FleetState, belief: BeliefGrid) -> list[SweepOption]:
        """The expanding square about the datum, trimmed to the remaining belief (:mod:`planner.handover_square`).

        Alone (it seldom covers ``COVER_GOAL`` by the cap: its clamped outer
        turns run along the edges), and cut where it first reaches the edge or
        after ``SQUARE_PREFIXES`` of its legs, followed by a lane sweep of what
        it leaves: the square first while it covers the dense middle, lanes for
        the diffuse rest.  Its track spacing has the lanes' side-lap
        (``MIN_SIDE_LAP``).
        """
        from planner.handover_square import KIND, square_legs

        st = self.layouts[0][0]
        left_s = self.time_cap_s - state.t_s
        if left_s <= 0:
            return []
        legs, clamp = square_legs(st, np.asarray(state.leader, dtype=np.float64), belief, left_s,
                                  LEFT_OUT_FRACTION, MIN_SIDE_LAP)
        if not legs:
            return []
        paths = shortest_paths(np.array([lg.start for lg in legs]), np.array([lg.goal for lg in legs]), st.radius_m)
        cum_s = np.cumsum(paths.total_length_m) / st.speed_m_s
        out = [self._score(0, legs, state, belief, float(cum_s[-1]), KIND)]
        n_max = int(math.floor(left_s / self.ctx.dt_s + 1e-9)) + 1
        for j in sorted({clamp, *(max(1, int(len(legs) * f)) for f in SQUARE_PREFIXES)} - {0, len(legs)}):
            if cum_s[j - 1] >= left_s:
                break
            # the square's first j legs, then the lanes of what they leave (nearest first: the cover-all order)
            leader, psi, _, _ = _sample(st, legs[:j], state.leader, state.azimuth_deg, n_max)
            rest = belief.observe(st.footprint_m(leader, psi).reshape(-1, 2), self.ctx.sensor_radius_m)
            mid = FleetState(state.t_s + float(cum_s[j - 1]), legs[j - 1].goal.copy(), state.followers,
                             float(psi[-1]))
            lanes = [o for k in range(len(self.layouts)) if (o := self._option(k, mid, rest, False)) is not None]
            for o in lanes:
                out.append(self._score(o.layout_index, legs[:j] + o.legs, state, belief,
                                       float(cum_s[j - 1]) + o.full_duration_s, KIND))
        return out

    def _score(self, k: int, legs: tuple[_Leg, ...], state: FleetState, belief: BeliefGrid, full_s: float,
               origin: str) -> SweepOption:
        """Truncated expected time, covered mass and goal time of flying ``legs`` from ``state``."""
        st = self.layouts[k][0]
        left_s = self.time_cap_s - state.t_s
        dt = self.ctx.dt_s
        n_max = int(math.floor(left_s / dt + 1e-9)) + 1
        leader, psi, _, _ = _sample(st, legs, state.leader, state.azimuth_deg, n_max)
        slots = st.footprint_m(leader, psi)  # (T, 3, 2): leader and both slots
        m = remaining_mass_curve(belief.values, belief.spacing_m, np.transpose(slots, (1, 0, 2)),
                                 self.ctx.sensor_radius_m)
        tail_steps = max(0.0, left_s / dt - m.size)
        cost = dt * (float(m.sum()) + float(m[-1]) * tail_steps)
        reach = np.flatnonzero(m <= (1.0 - COVER_GOAL) * self.prior_mass)
        goal_s = float(reach[0]) * dt if reach.size else math.inf
        return SweepOption(state.t_s, legs, cost, belief.mass - float(m[-1]), (m.size - 1) * dt,
                           full_s, goal_s, k, origin)

    def segment_cost_s(self, belief: BeliefGrid, trajectories: dict[str, FloatArray]) -> float:
        """``dt * sum`` of the remaining mass over a planned segment's steps (first row = its start)."""
        pos = np.stack([trajectories[k][:, 1:3] for k in ("leader", "follower_1", "follower_2")])
        m = remaining_mass_curve(belief.values, belief.spacing_m, pos, self.ctx.sensor_radius_m)
        return self.ctx.dt_s * (belief.mass + float(m[1:-1].sum())) if m.size > 1 else 0.0

    def fly(self, option: SweepOption, state: FleetState, belief: BeliefGrid, index0: int,
            target: tuple[float, float] | None, max_segments: int
            ) -> tuple[list[SegmentPlan], BeliefGrid, Detection | None, FleetState]:
        """Fly ``option`` from ``state`` (followers simulated): one segment per leg, cut at the cap or a detection."""
        steps, detection, nxt = self._fly(option, state, belief, index0, target, max_segments)
        return [st.segment for st in steps], steps[-1].belief if steps else belief, detection, nxt

    def fly_steps(self, option: SweepOption, state: FleetState, belief: BeliefGrid, index0: int,
                  max_segments: int) -> list[SegmentStep]:
        """:meth:`fly` without a target, each segment with the belief and fleet state at its end (the closed loop)."""
        return self._fly(option, state, belief, index0, None, max_segments)[0]

    def _fly(self, option: SweepOption, state: FleetState, belief: BeliefGrid, index0: int,
             target: tuple[float, float] | None, max_segments: int
             ) -> tuple[list[SegmentStep], Detection | None, FleetState]:
        ctx, st = self.ctx, self.layouts[option.layout_index][0]
        dt, v = ctx.dt_s, st.speed_m_s
        n_max = int(math.floor((self.time_cap_s - state.t_s) / dt + 1e-9)) + 1
        leader, psi, leg_of, paths = _sample(st, option.legs, state.leader, state.azimuth_deg, n_max)
        fol = simulate_followers(ctx.follower, leader[None], np.radians(psi)[None], state.followers, dt)[0]
        t = state.t_s + np.arange(leader.shape[0]) * dt

        def rows(states: FloatArray, speed: FloatArray | float) -> FloatArray:
            out = np.empty((t.size, 5))
            out[:, 0], out[:, 1:4], out[:, 4] = t, states[:, :3], speed
            return out

        def state_at(i: int) -> FleetState:
            return FleetState(float(t[i]), leader[i].copy(), fol[:, i].copy(), float(psi[i]))

        full = {"leader": rows(leader, v), "follower_1": rows(fol[0], fol[0, :, 3]),
                "follower_2": rows(fol[1], fol[1, :, 3])}
        n = t.size
        detection: Detection | None = None
        if target is not None:
            hit = first_detection(full, target, ctx.sensor_radius_m)
            if hit is not None:
                n = hit[0] + 1
                row = full[hit[1]][hit[0]]
                detection = Detection(float(row[0]), hit[1], (float(row[1]), float(row[2])))
        bounds = np.searchsorted(leg_of, np.arange(len(option.legs) + 1))
        steps: list[SegmentStep] = []
        prev = 0
        for j, lg in enumerate(option.legs):
            end = min(int(bounds[j + 1]), n - 1) if j < len(option.legs) - 1 else n - 1
            if end <= prev:
                if int(bounds[j]) >= n - 1:
                    break
                continue
            if index0 + len(steps) >= max_segments:
                break
            seg, belief = leg_segment(ctx, belief, full, paths, psi, j, lg, slice(prev, end + 1),
                                      index0 + len(steps), option.origin)
            steps.append(SegmentStep(seg, belief, None, state_at(end)))
            prev = end
        if detection is not None and (not steps or steps[-1].segment.t_end_s < detection.t_s):
            detection = None  # cut off by the segment limit before the detection
        return steps, detection, state_at(prev)
