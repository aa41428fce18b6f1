"""Lawnmower (boustrophedon) baseline for the leader + 2 followers formation.

:func:`plan_lawnmower` builds the search pattern operators fly today and
returns the same :class:`~planner.search.MissionPlan` as
:func:`~planner.search.plan_mission` (``optimizer = "lawnmower"``), so
``plan.json``, the figures and the mission upload work unchanged.

Lanes
-----
The formation flies at ``psi0 = formation.initial_azimuth_deg``; its swath is
``2 Rs + 2 min(d sin psi0, 2 Rs)`` (``6 Rs = 1500 m`` for the paper values).
Lanes run parallel to ``lane_axis`` (``"x"``: east-west lanes stacked in
``y``; ``"y"``: north-south lanes stacked in ``x``).  Lane centres are spaced
by ``(1 - LANE_OVERLAP)`` swaths (10 % side-lap, as survey operators fly, so
a target on the seam between two adjacent lanes is inside a disk; 1350 m for
the paper values) and the pattern is centred across the area.  It has as many
lanes as are needed to cover the area (``(n - 1) spacing + swath >= width``),
but never a lane whose followers (``d sin psi0`` to the side) would come closer
than ``GUARD_MARGIN_M`` to the area edge, so narrow strips may stay uncovered at
the two outer edges (none on the paper's 20 km area: 15 lanes, the outer swaths
reach 200 m beyond the edges).  Along the lanes, the ``R + d + GUARD_MARGIN_M``
at each end are only swept by the turns.

The side-lap does not remove the seams *inside* the formation: at ``psi0 =
90 deg`` and ``d = 2 Rs`` the leader's and followers' disks only touch, so a
target 250 m from the leader track and 250 m from a follower track of the same
lane (scenario II's target on the east-west lane ``y = 10 km``) is missed
between two 1-s samples.

Each lane line is clipped to the parts where the leader and both follower
slots (either flying direction) stay ``GUARD_MARGIN_M`` clear of the grown
obstacles (``Rs``, Eq. 18) and of the area edge, then shortened at both ends
by ``R + d`` (``R`` = Eq. 16 leader radius ``leader_turn_radius_m(Rmin, d,
psi0)``) so that the U-turn beyond the lane end stays inside as well.  Parts
shorter than ``2 Rmin`` are dropped.

Order ("skip lanes when the swath is narrower than a U-turn")
------------------------------------------------------------
* First lane: the lane nearest the start position; it is entered at the end
  whose Dubins approach from the start pose is shorter.
* Next lane (greedy): among the unvisited lanes of the same connected free
  region, the nearest one whose centre line is at least ``2 R`` from the
  current one (a plain U-turn fits), else the nearest unvisited lane; ties go
  to the smaller along-lane distance, then to the lower lane.  Directions
  alternate.  With spacing ``>= 2 R`` this is the ordinary boustrophedon; with
  the paper values (1350 m < 2 R = 2020 m) every other lane is flown first.
* A turn narrower than ``2 R`` (a Dubins "bulb") reaches further beyond the
  lane end the narrower it is (its footprint overhang ``e``: 2502 m for a
  1500 m spacing, 2625 m for 1350 m, with ``R = 1010 m``, ``d = 500 m``); the
  lane ends leave ``R + d`` for it.  If the bulb does not fit, the current lane
  is ended and the next lane entered ``max(R, e - R - d)`` early (both lanes
  lose that much at that end).
* Every connection (leader and both follower slots, with the azimuth ramp) is
  checked against the obstacles and the area edge; a blocked candidate is
  skipped and the next one in the order above is tried; only when no lane can
  be entered in the alternating direction is the other direction accepted.
* When the region is exhausted the formation transits to the nearest
  unvisited lane of another region, directly if a valid Dubins path exists,
  else through a *gate*: a straight, axis-aligned passage where the formation
  shrunk to ``azimuth_min_deg`` fits (e.g. scenario II's corridor).  The
  azimuth is commanded to ``azimuth_min_deg`` at the gate entry, which lies
  ``V (psi0 - psi_min) / rate + 2 Rmin`` before the narrow part, and back to
  ``psi0`` ``2 Rmin`` after it.  Only one gate per transit is searched;
  diagonal passages are not found, and lanes that no valid connection reaches
  are left out.

All legs (approach, lanes, turns, gate legs) are Dubins paths of radius ``R``
(the formation never exceeds ``psi0``, so Eq. 16 holds on every leg); each leg
is one :class:`~planner.search.SegmentPlan`.

Stopping
--------
The plan ends when the hidden target falls inside a sensor disk
(:func:`planner.search.first_detection`), at ``stop.time_cap_s``, or when all
reachable lanes are flown.  ``stop.mode = "segments"`` does *not* stop after
``stop.segments`` segments: a lawnmower is flown to completion (or the cap).

Per-segment costs are computed like :class:`~planner.problem.SegmentProblem`
does: ``ET`` (Eq. 6) from the belief at the segment start over
``max(planning horizon, segment steps)``, ``CB`` (Eq. 8), the cost-to-go
``tail`` and ``J = ET + CB + w tail``.  There is no optimiser history
(``best_J_per_iteration = ()``, ``iterations_used = 0``).  The pattern is
deterministic; ``rng`` is accepted for symmetry with ``plan_mission`` only.

Examples
--------
>>> import numpy as np
>>> from planner.scenario import Scenario, minimal_scenario_dict
>>> s = Scenario.model_validate(minimal_scenario_dict())
>>> lay = lane_layout(s)
>>> lay.swath_m, lay.spacing_m, len(lay.line_offsets_m)
(1500.0, 1350.0, 15)
>>> plan = plan_lawnmower(s, np.random.default_rng(0))
>>> plan.optimizer, plan.trajectories["leader"].shape[1]
('lawnmower', 5)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from planner.belief import BeliefGrid
from planner.cost import coverage_bandwidth, expected_detection_time
from planner.dubins import DubinsPaths, pose_at, shortest_paths, wrap_angle_rad
from planner.formation import (
    initial_follower_state,
    leader_turn_radius_m,
    simulate_followers,
    slot_positions_m,
)
from planner.mission_plan import Detection, MissionPlan, SegmentPlan, assemble_plan, first_detection
from planner.obstacles import ObstacleField
from planner.problem import FleetState, MissionContext, SegmentProblem, SegmentTrajectories
from planner.scenario import Scenario

__all__ = [
    "GUARD_MARGIN_M",
    "LANE_OVERLAP",
    "Gate",
    "Lane",
    "LaneAxis",
    "LaneLayout",
    "LawnmowerLeg",
    "lane_layout",
    "lawnmower_legs",
    "plan_lawnmower",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
LaneAxis = Literal["x", "y"]

GUARD_MARGIN_M = 50.0
"""Clearance kept between follower slots and grown obstacles / area edge (tracking errors)."""
LANE_OVERLAP = 0.10
"""Side-lap between adjacent lanes, a fraction of the swath (spacing = ``(1 - LANE_OVERLAP)`` swaths)."""
_CHECK_STEP_M = 25.0
"""Sample spacing of the geometric checks (the obstacle raster resolution)."""
_TURN_TOL_M = 5.0
"""Extra shortening of the lanes so the U-turn's extreme point is not exactly on the guard."""
_CHUNK = 8
"""Candidates validated per batch, in preference order."""


@dataclass(frozen=True)
class Lane:
    """One straight lane (a free part of a lane line), in along/across coordinates.

    ``along`` runs parallel to the lane axis, ``across`` perpendicular to it
    (``x``/``y`` for ``lane_axis = "x"``, ``y``/``x`` for ``"y"``).
    """

    index: int
    line: int
    across_m: float
    along_start_m: float
    along_end_m: float
    component: int

    @property
    def length_m(self) -> float:
        return self.along_end_m - self.along_start_m


@dataclass(frozen=True)
class Gate:
    """A straight passage between two free regions, flown at ``azimuth_min_deg``."""

    entry_pose: tuple[float, float, float]
    exit_pose: tuple[float, float, float]
    from_component: int
    to_component: int


@dataclass(frozen=True)
class LaneLayout:
    """Lane geometry of a scenario (see the module docstring)."""

    lane_axis: LaneAxis
    azimuth_deg: float
    swath_m: float
    spacing_m: float
    leader_radius_m: float
    skip_lanes: bool
    line_offsets_m: tuple[float, ...]
    lanes: tuple[Lane, ...]

    def lane_xy_m(self, lane: Lane) -> FloatArray:
        """End points ``[[x0, y0], [x1, y1]]`` of ``lane`` (low along end first)."""
        pts = np.array([[lane.along_start_m, lane.across_m], [lane.along_end_m, lane.across_m]])
        return pts if self.lane_axis == "x" else pts[:, ::-1].copy()


# ----------------------------------------------------------------------------------
# geometry shared by layout and planner
# ----------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Setup:
    ctx: MissionContext
    axis: LaneAxis
    guard: ObstacleField
    psi0_deg: float
    psi_min_deg: float
    rate_deg_s: float
    radius_m: float
    distance_m: float
    speed_m_s: float
    along_len_m: float
    across_len_m: float
    labels: NDArray[np.int64]  # (ny, nx) free-region label per guard raster cell, 0 = none

    @classmethod
    def build(cls, scenario: Scenario, axis: LaneAxis) -> _Setup:
        if axis not in ("x", "y"):
            raise ValueError(f"lane_axis: expected 'x' or 'y', got {axis!r}")
        ctx = MissionContext.from_scenario(scenario)
        a, f = scenario.area, scenario.formation
        guard = ObstacleField.build(
            [ob.polygon_m for ob in scenario.obstacles], ctx.sensor_radius_m + GUARD_MARGIN_M,
            a.width_m, a.height_m, resolution_m=_CHECK_STEP_M, area_polygon_m=a.polygon_m, area_margin_m=GUARD_MARGIN_M,
        )
        psi0 = f.initial_azimuth_deg
        radius = float(leader_turn_radius_m(ctx.rmin_m, ctx.distance_m, psi0))
        along, across = (a.width_m, a.height_m) if axis == "x" else (a.height_m, a.width_m)
        labels = _region_labels(guard, ctx.distance_m)
        return cls(
            ctx=ctx, axis=axis, guard=guard, psi0_deg=psi0, psi_min_deg=min(f.azimuth_min_deg, psi0),
            rate_deg_s=f.azimuth_rate_deg_s, radius_m=radius, distance_m=ctx.distance_m,
            speed_m_s=ctx.speed_m_s, along_len_m=along, across_len_m=across, labels=labels,
        )

    # -- coordinates ------------------------------------------------------------
    def to_xy(self, along: ArrayLike, across: ArrayLike) -> FloatArray:
        """``(..., 2)`` map coordinates of along/across coordinates."""
        along, across = np.broadcast_arrays(np.asarray(along, float), np.asarray(across, float))
        pair = (along, across) if self.axis == "x" else (across, along)
        return np.stack(pair, axis=-1)

    def heading_rad(self, direction: int) -> float:
        """Heading of travel along the lane axis, ``direction`` +1 or -1."""
        base = 0.0 if self.axis == "x" else 0.5 * math.pi
        return base if direction > 0 else float(wrap_angle_rad(base + math.pi))

    def pose(self, along: float, across: float, direction: int) -> FloatArray:
        xy = self.to_xy(np.array(along), np.array(across))
        return np.array([float(xy[0]), float(xy[1]), self.heading_rad(direction)])

    # -- checks -----------------------------------------------------------------
    def blocked(self, xy_m: FloatArray) -> BoolArray:
        """True within ``GUARD_MARGIN_M`` of a grown obstacle or of the area edge (conservative)."""
        m, g = GUARD_MARGIN_M, self.guard
        x, y = xy_m[..., 0], xy_m[..., 1]
        edge = (x < m) | (x > g.width_m - m) | (y < m) | (y > g.height_m - m)
        return np.asarray(edge | g.blocked(xy_m), dtype=bool)

    def label_at(self, xy_m: FloatArray) -> NDArray[np.int64]:
        ny, nx = self.labels.shape
        res = self.guard.resolution_m
        col = np.clip((xy_m[..., 0] / res).astype(np.int64), 0, nx - 1)
        row = np.clip((xy_m[..., 1] / res).astype(np.int64), 0, ny - 1)
        return np.asarray(self.labels[row, col], dtype=np.int64)

    def footprint_m(self, pose: FloatArray, psi_deg: FloatArray | float) -> FloatArray:
        """Leader and both follower slots, ``(..., 3, 2)``."""
        slots = slot_positions_m(pose[..., :2], pose[..., 2], self.distance_m, np.radians(psi_deg))
        return np.concatenate([pose[..., None, :2], slots], axis=-2)

    def ramp_deg(self, psi_from: ArrayLike, psi_to: ArrayLike, t_s: ArrayLike) -> FloatArray:
        """Azimuth after ``t_s`` of ramping from ``psi_from`` towards ``psi_to`` (as the planner does)."""
        lim = self.rate_deg_s * np.asarray(t_s, dtype=np.float64)
        p0 = np.asarray(psi_from, dtype=np.float64)
        delta = np.asarray(psi_to, dtype=np.float64) - p0
        return np.asarray(p0 + np.clip(delta, -lim, lim), dtype=np.float64)

    def paths_blocked(self, paths: DubinsPaths, psi_from: FloatArray, psi_cmd: FloatArray) -> BoolArray:
        """True for each path whose leader or follower slots (azimuth ramp included) hit the guard."""
        total = paths.total_length_m
        k = int(math.ceil(float(total.max()) / _CHECK_STEP_M)) + 1
        s = np.minimum(np.arange(k) * _CHECK_STEP_M, total[:, None])
        pose = pose_at(paths, s)
        psi = self.ramp_deg(psi_from[:, None], psi_cmd[:, None], s / self.speed_m_s)
        return np.asarray(self.blocked(self.footprint_m(pose, psi)).any(axis=(1, 2)), dtype=bool)


def _region_labels(guard: ObstacleField, distance_m: float) -> NDArray[np.int64]:
    """Connected regions where the formation fits with any heading (all points ``>= d`` from the guard)."""
    res, m = guard.resolution_m, GUARD_MARGIN_M
    ny, nx = guard.raster.shape
    xs = (np.arange(nx) + 0.5) * res
    ys = (np.arange(ny) + 0.5) * res
    in_x = (xs >= m) & (xs <= guard.width_m - m)
    in_y = (ys >= m) & (ys <= guard.height_m - m)
    inside = in_x[None, :] & in_y[:, None]
    free = np.pad(~guard.raster & inside, 1, constant_values=False)
    dist = ndimage.distance_transform_edt(free, sampling=res)[1:-1, 1:-1]
    labels, _ = ndimage.label(dist >= distance_m)
    return np.asarray(labels, dtype=np.int64)


def _runs(mask: BoolArray) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Row, first and one-past-last column of every run of True in a 2-D mask."""
    pad = np.pad(mask.astype(np.int8), ((0, 0), (1, 1)))
    diff = np.diff(pad, axis=1)
    rs, cs = np.nonzero(diff == 1)
    _, ce = np.nonzero(diff == -1)
    return rs.astype(np.int64), cs.astype(np.int64), ce.astype(np.int64)


def _swath_m(sensor_radius_m: float, distance_m: float, psi_deg: float) -> float:
    w = distance_m * math.sin(math.radians(psi_deg))
    return 2.0 * sensor_radius_m + 2.0 * min(w, 2.0 * sensor_radius_m)


def _layout(st: _Setup, edge_to_edge_overlap: float | None = None) -> LaneLayout:
    """The lane layout; with ``edge_to_edge_overlap`` the outer lanes sit at the guard limits instead
    (their swaths reach the area edges) and the fewest lanes with at least that side-lap fill the gap
    evenly (the sweep hand-over of :mod:`planner.handover`)."""
    ctx = st.ctx
    d, psi0, m = st.distance_m, st.psi0_deg, GUARD_MARGIN_M
    w0 = d * math.sin(math.radians(psi0))
    swath = _swath_m(ctx.sensor_radius_m, d, psi0)
    spacing = swath * (1.0 - LANE_OVERLAP)
    lo, hi = w0 + m, st.across_len_m - w0 - m
    if hi < lo:
        raise ValueError(
            f"area: {st.across_len_m:g} m across the lanes is too narrow for the formation "
            f"(followers {w0:g} m to each side plus {m:g} m margin)"
        )
    if edge_to_edge_overlap is not None:
        n_lines = max(1, int(math.ceil((hi - lo) / (swath * (1.0 - edge_to_edge_overlap)) - 1e-9)) + 1)
        spacing = (hi - lo) / (n_lines - 1) if n_lines > 1 else swath
        offsets = lo + spacing * np.arange(n_lines) if n_lines > 1 else np.array([0.5 * (lo + hi)])
    else:
        n_fit = int(math.floor((hi - lo) / spacing + 1e-9)) + 1
        n_need = max(1, int(math.ceil((st.across_len_m - swath) / spacing - 1e-9)) + 1)
        n_lines = min(n_fit, n_need)
        first = 0.5 * (st.across_len_m - (n_lines - 1) * spacing)
        offsets = first + spacing * np.arange(n_lines)

    n_a = int(math.ceil(st.along_len_m / _CHECK_STEP_M)) + 1
    along = np.linspace(0.0, st.along_len_m, n_a)
    pose = np.empty((n_lines, n_a, 3))
    pose[..., :2] = st.to_xy(along[None, :], offsets[:, None])
    free = np.ones((n_lines, n_a), dtype=bool)
    for direction in (1, -1):
        pose[..., 2] = st.heading_rad(direction)
        free &= ~st.blocked(st.footprint_m(pose, psi0)).any(axis=-1)
    room = st.radius_m + d + _TURN_TOL_M
    rows, c0, c1 = _runs(free)
    a0 = along[c0] + room
    a1 = along[c1 - 1] - room
    keep = a1 - a0 >= 2.0 * ctx.rmin_m
    lanes: list[Lane] = []
    for r, s, e in zip(rows[keep], a0[keep], a1[keep], strict=True):
        samples = np.linspace(s, e, 9)
        lab = st.label_at(st.to_xy(samples, np.full(9, offsets[r])))
        mid = int(lab[4])
        if mid == 0 and (lab > 0).any():
            mid = int(np.bincount(lab[lab > 0]).argmax())
        lanes.append(Lane(len(lanes), int(r), float(offsets[r]), float(s), float(e), mid))
    return LaneLayout(
        lane_axis=st.axis, azimuth_deg=psi0, swath_m=swath, spacing_m=spacing, leader_radius_m=st.radius_m,
        skip_lanes=spacing < 2.0 * st.radius_m, line_offsets_m=tuple(float(o) for o in offsets),
        lanes=tuple(lanes),
    )


def lane_layout(scenario: Scenario, lane_axis: LaneAxis = "x") -> LaneLayout:
    """Lanes of the lawnmower pattern for ``scenario`` (see the module docstring).

    Examples
    --------
    >>> from planner.scenario import Scenario, minimal_scenario_dict
    >>> lay = lane_layout(Scenario.model_validate(minimal_scenario_dict()), "y")
    >>> lay.line_offsets_m[:3], round(lay.leader_radius_m, 1), lay.skip_lanes
    ((550.0, 1900.0, 3250.0), 1010.2, True)
    """
    return _layout(_Setup.build(scenario, lane_axis))


def _find_gates(st: _Setup) -> list[Gate]:
    """Straight axis-aligned passages where the narrow formation links two free regions."""
    res = _CHECK_STEP_M
    g = st.guard
    run_up = st.speed_m_s * (st.psi0_deg - st.psi_min_deg) / st.rate_deg_s + 2.0 * st.ctx.rmin_m
    run_out = 2.0 * st.ctx.rmin_m
    n_up, n_out = int(math.ceil(run_up / res)), int(math.ceil(run_out / res))
    gates: list[Gate] = []
    for axis in ("x", "y"):
        length, width = (g.width_m, g.height_m) if axis == "x" else (g.height_m, g.width_m)
        along = np.linspace(0.0, length, int(math.ceil(length / res)) + 1)
        offsets = res * np.arange(1, int(math.ceil(width / res)))
        xy = np.stack(np.broadcast_arrays(along[None, :], offsets[:, None])[:: 1 if axis == "x" else -1], -1)
        lab = st.label_at(xy)
        nz = np.where(lab > 0, lab, np.iinfo(np.int64).max)
        lines = np.flatnonzero(nz.min(axis=1) < lab.max(axis=1))
        if lines.size == 0:
            continue
        for direction in (1, -1):
            heading = (0.0 if axis == "x" else 0.5 * math.pi) + (0.0 if direction > 0 else math.pi)
            pose = np.empty((lines.size, along.size, 3))
            pose[..., :2] = xy[lines]
            pose[..., 2] = heading
            narrow: BoolArray = np.asarray(~st.blocked(st.footprint_m(pose, st.psi_min_deg)).any(axis=-1),
                                           dtype=np.bool_)
            order = np.arange(along.size) if direction > 0 else np.arange(along.size)[::-1]
            found: dict[tuple[int, int], list[tuple[int, int, int]]] = {}
            for li, line in enumerate(lines):
                ok = narrow[li, order]
                lb = lab[line, order]
                _, r0s, r1s = _runs(ok[None, :])
                for r0, r1 in zip(r0s, r1s, strict=True):
                    idx = r0 + np.flatnonzero(lb[r0:r1] > 0)
                    change = np.flatnonzero(lb[idx[1:]] != lb[idx[:-1]])
                    for c in change:
                        p, q = int(idx[c]), int(idx[c + 1])
                        i_in, i_out = p - n_up, q + n_out
                        if i_in < r0 or i_out >= r1 or lb[i_in] != lb[p] or lb[i_out] != lb[q]:
                            continue
                        found.setdefault((int(lb[p]), int(lb[q])), []).append(
                            (int(line), int(order[i_in]), int(order[i_out])))
            for (a_lab, b_lab), group in found.items():
                # middle line of each band of adjacent lines (the one with most clearance)
                group.sort()
                arr = np.array([gl for gl, _, _ in group])
                bands = np.split(np.arange(arr.size), np.flatnonzero(np.diff(arr) > 1) + 1)
                for band in bands:
                    g_line, j_in, j_out = group[int(band[len(band) // 2])]
                    p_in, p_out = xy[g_line, j_in], xy[g_line, j_out]
                    gates.append(Gate((float(p_in[0]), float(p_in[1]), heading),
                                      (float(p_out[0]), float(p_out[1]), heading), a_lab, b_lab))
    return gates


# ----------------------------------------------------------------------------------
# planning the legs
# ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Leg:
    start: FloatArray  # (3,)
    goal: FloatArray  # (3,)
    psi_cmd_deg: float
    kind: str  # "approach" | "lane" | "turn" | "gate" | "transit"
    lane: int = -1


@dataclass(frozen=True)
class _Option:
    key: tuple[float, ...]
    legs: tuple[_Leg, ...]  # connection legs, then the lane
    lane: int
    direction: int
    pullback_m: float = 0.0  # the current lane is shortened by this much first


class _Planner:
    def __init__(self, st: _Setup, layout: LaneLayout, start: FloatArray) -> None:
        self.st = st
        self.lanes = layout.lanes
        self.visited = np.zeros(len(self.lanes), dtype=bool)
        self.legs: list[_Leg] = []
        self.lengths: list[float] = []
        self.pose = start
        self.psi = st.psi0_deg
        self.total_m = 0.0
        self.cur = -1
        self.cur_dir = 0
        self._gates: list[Gate] | None = None
        self._overhang_m: dict[float, float] = {}
        self.max_length_m = st.ctx.scenario.stop.time_cap_s * st.speed_m_s

    # -- helpers ------------------------------------------------------------------
    def lane_leg(self, j: int, direction: int, inset_m: float = 0.0) -> _Leg:
        ln = self.lanes[j]
        a0, a1 = (ln.along_start_m, ln.along_end_m) if direction > 0 else (ln.along_end_m, ln.along_start_m)
        a0 += direction * inset_m
        st = self.st
        return _Leg(st.pose(a0, ln.across_m, direction), st.pose(a1, ln.across_m, direction),
                    st.psi0_deg, "lane", j)

    def bulb_overhang_m(self, spacing_m: float) -> float:
        """How far the footprint of the U-turn to a lane ``spacing_m`` aside reaches beyond the lane end.

        The shortest Dubins path (radius ``R``) from the lane end to the reversed pose
        ``spacing_m`` to the side, leader and both follower slots at ``psi0``; mirror
        symmetric, so the side does not matter.
        """
        key = round(spacing_m, 6)
        if key not in self._overhang_m:
            st = self.st
            path = shortest_paths(np.zeros((1, 3)), np.array([[0.0, spacing_m, math.pi]]), st.radius_m)
            total = float(path.total_length_m[0])
            s = np.linspace(0.0, total, int(math.ceil(total / 5.0)) + 1)
            pose = pose_at(path, s[None, :])[0]
            self._overhang_m[key] = float(st.footprint_m(pose, st.psi0_deg)[..., 0].max())
        return self._overhang_m[key]

    def gates(self) -> list[Gate]:
        if self._gates is None:
            self._gates = _find_gates(self.st)
        return self._gates

    def first_valid(self, options: list[_Option], psi_from: float) -> tuple[_Option, list[float]] | None:
        """The best option (lowest key) whose legs are all clear, with its leg lengths."""
        st = self.st
        options = sorted(options, key=lambda o: o.key)
        for lo in range(0, len(options), _CHUNK):
            chunk = options[lo:lo + _CHUNK]
            legs = [leg for o in chunk for leg in o.legs]
            paths = shortest_paths(np.array([lg.start for lg in legs]), np.array([lg.goal for lg in legs]),
                                   st.radius_m)
            length = paths.total_length_m
            psi_start = np.empty(len(legs))
            i = 0
            for o in chunk:
                psi = psi_from
                for lg in o.legs:
                    psi_start[i] = psi
                    psi = float(st.ramp_deg(psi, lg.psi_cmd_deg, length[i] / st.speed_m_s))
                    i += 1
            cmd = np.array([lg.psi_cmd_deg for lg in legs])
            # lanes flown at psi0 throughout were cleared when the layout was built
            check = ~((np.array([lg.kind == "lane" for lg in legs]))
                      & (np.abs(psi_start - st.psi0_deg) < 1e-9) & (np.abs(cmd - st.psi0_deg) < 1e-9))
            bad = np.zeros(len(legs), dtype=bool)
            if check.any():
                sel = np.flatnonzero(check)
                sub = DubinsPaths(paths.start[sel], paths.goal[sel], paths.radius_m[sel], paths.word[sel],
                                  paths.lengths_m[sel])
                bad[sel] = st.paths_blocked(sub, psi_start[sel], cmd[sel])
            i = 0
            for o in chunk:
                n = len(o.legs)
                if not bad[i:i + n].any():
                    return o, [float(v) for v in length[i:i + n]]
                i += n
        return None

    def apply(self, choice: tuple[_Option, list[float]]) -> None:
        opt, lengths = choice
        if opt.pullback_m > 0:
            last = self.legs[-1]
            h = float(last.goal[2])
            goal = last.goal - opt.pullback_m * np.array([math.cos(h), math.sin(h), 0.0])
            self.legs[-1] = replace(last, goal=goal)
            self.lengths[-1] -= opt.pullback_m
            self.total_m -= opt.pullback_m
        for leg, length in zip(opt.legs, lengths, strict=True):
            self.legs.append(leg)
            self.lengths.append(length)
            self.total_m += length
            self.psi = float(self.st.ramp_deg(self.psi, leg.psi_cmd_deg, length / self.st.speed_m_s))
        self.pose = opt.legs[-1].goal
        self.visited[opt.lane] = True
        self.cur, self.cur_dir = opt.lane, opt.direction

    # -- steps ----------------------------------------------------------------------
    def first_lane(self) -> bool:
        st = self.st
        a, c = (self.pose[0], self.pose[1]) if st.axis == "x" else (self.pose[1], self.pose[0])
        options: list[_Option] = []
        for ln in self.lanes:
            gap = max(ln.along_start_m - a, 0.0, a - ln.along_end_m)
            dist = math.hypot(gap, c - ln.across_m)
            for direction in (1, -1):
                lane = self.lane_leg(ln.index, direction)
                approach = _Leg(self.pose, lane.start, st.psi0_deg, "approach")
                options.append(_Option((dist, 0.0), (approach, lane), ln.index, direction))
        options = self.with_lengths(options)
        choice = self.first_valid(options, self.psi)
        if choice is None:
            return False
        self.apply(choice)
        return True

    def with_lengths(self, options: list[_Option]) -> list[_Option]:
        """Replace the second key entry by the total connection length (Dubins, batched)."""
        if not options:
            return options
        conn = [(o_i, lg) for o_i, o in enumerate(options) for lg in o.legs[:-1]]
        p = shortest_paths(np.array([lg.start for _, lg in conn]), np.array([lg.goal for _, lg in conn]),
                           self.st.radius_m)
        total = np.zeros(len(options))
        np.add.at(total, np.array([i for i, _ in conn]), p.total_length_m)
        return [replace(o, key=(*o.key[:-1], float(t))) for o, t in zip(options, total, strict=True)]

    def next_in_region(self) -> bool:
        st, cur = self.st, self.lanes[self.cur]
        last = self.legs[-1]
        exit_a = float(last.goal[0] if st.axis == "x" else last.goal[1])
        two_r = 2.0 * st.radius_m - 1e-6
        options: list[_Option] = []
        for ln in self.lanes:
            if self.visited[ln.index] or ln.component != cur.component:
                continue
            spacing = abs(ln.across_m - cur.across_m)
            narrow = spacing < two_r
            for direction in (-self.cur_dir, self.cur_dir):
                lane = self.lane_leg(ln.index, direction)
                entry_a = float(lane.start[0] if st.axis == "x" else lane.start[1])
                base = (0.0 if direction == -self.cur_dir else 1.0, float(narrow), spacing,
                        abs(entry_a - exit_a))
                options.append(_Option((*base, 0.0, ln.index), (_Leg(self.pose, lane.start, st.psi0_deg,
                                                                      "turn"), lane), ln.index, direction))
                # the lane ends leave R + d for the turn; a bulb reaching further needs a pull-back
                pull = max(st.radius_m, self.bulb_overhang_m(spacing) - st.radius_m - st.distance_m)
                if (narrow and last.kind == "lane" and self.lengths[-1] - pull >= 2.0 * st.ctx.rmin_m
                        and ln.length_m - pull >= 2.0 * st.ctx.rmin_m):
                    h = float(last.goal[2])
                    start = last.goal - pull * np.array([math.cos(h), math.sin(h), 0.0])
                    lane_in = self.lane_leg(ln.index, direction, inset_m=pull)
                    options.append(_Option((*base, 1.0, ln.index),
                                           (_Leg(start, lane_in.start, st.psi0_deg, "turn"), lane_in),
                                           ln.index, direction, pullback_m=pull))
        choice = self.first_valid(options, self.psi)
        if choice is None:
            return False
        self.apply(choice)
        return True

    def transit(self) -> bool:
        """Go to the nearest unvisited lane of another region: direct Dubins or through a gate."""
        st = self.st
        comp = self.lanes[self.cur].component if self.cur >= 0 else 0
        todo = [ln for ln in self.lanes if not self.visited[ln.index] and ln.component != comp]
        if not todo:
            return False
        options: list[_Option] = []
        for ln in todo:
            for direction in (1, -1):
                lane = self.lane_leg(ln.index, direction)
                options.append(_Option((0.0,), (_Leg(self.pose, lane.start, st.psi0_deg, "transit"), lane),
                                       ln.index, direction))
        for g in self.gates():
            if g.from_component != comp:
                continue
            entry, exit_ = np.array(g.entry_pose), np.array(g.exit_pose)
            head = (_Leg(self.pose, entry, st.psi0_deg, "transit"),
                    _Leg(entry, exit_, st.psi_min_deg, "gate"))
            for ln in todo:
                if ln.component != g.to_component:
                    continue
                for direction in (1, -1):
                    lane = self.lane_leg(ln.index, direction)
                    out = _Leg(exit_, lane.start, st.psi0_deg, "transit")
                    options.append(_Option((0.0,), (*head, out, lane), ln.index, direction))
        choice = self.first_valid(self.with_lengths(options), self.psi)
        if choice is None:
            return False
        self.apply(choice)
        return True

    def run(self) -> list[_Leg]:
        if not self.lanes or not self.first_lane():
            raise ValueError(
                "no lane of the lawnmower pattern can be reached from the start pose "
                f"(lanes: {len(self.lanes)}); check the start, the obstacles and the area size"
            )
        while self.total_m < self.max_length_m and not self.visited.all():
            if not (self.next_in_region() or self.transit()):
                break
        return self.legs


# ----------------------------------------------------------------------------------
# flying the legs
# ----------------------------------------------------------------------------------


def _rows(t_s: NDArray[np.floating[Any]], states: FloatArray, speed: FloatArray | float) -> FloatArray:
    out = np.empty((t_s.size, 5))
    out[:, 0] = t_s
    out[:, 1:4] = states[:, :3]
    out[:, 4] = speed
    return out


def _fly(st: _Setup, legs: list[_Leg], seed: int | None, unreached: int, name: str = "lawnmower",
         done_reason: str = "all lanes flown") -> MissionPlan:
    """Fly ``legs`` (contiguous Dubins legs of radius ``st.radius_m``) as plan ``name`` (also used by
    :mod:`planner.baselines`); ``done_reason`` is the stop reason when every leg is flown."""
    ctx = st.ctx
    scenario = ctx.scenario
    dt, v = ctx.dt_s, st.speed_m_s
    paths = shortest_paths(np.array([lg.start for lg in legs]), np.array([lg.goal for lg in legs]),
                           st.radius_m)
    cum = np.concatenate([[0.0], np.cumsum(paths.total_length_m)])
    step = v * dt
    n_total = int(math.floor(cum[-1] / step + 1e-9)) + 1
    n_cap = int(math.floor(scenario.stop.time_cap_s / dt + 1e-9)) + 1
    n_steps = max(1, min(n_total, n_cap))
    s = np.arange(n_steps) * step
    leg_of = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(legs) - 1)
    sub = DubinsPaths(paths.start[leg_of], paths.goal[leg_of], paths.radius_m[leg_of], paths.word[leg_of],
                      paths.lengths_m[leg_of])
    leader = pose_at(sub, (s - cum[leg_of])[:, None])[:, 0]
    bounds = np.searchsorted(leg_of, np.arange(len(legs) + 1))  # first sample of each leg
    psi = np.empty(n_steps)
    cur = st.psi0_deg
    for j, lg in enumerate(legs):
        a, b = int(bounds[j]), int(bounds[j + 1])
        if a < b:
            psi[a:b] = st.ramp_deg(cur, lg.psi_cmd_deg, (np.arange(b - a)) * dt)
            cur = float(st.ramp_deg(cur, lg.psi_cmd_deg, (b - a) * dt))
    init = initial_follower_state(leader[0], ctx.follower, math.radians(st.psi0_deg), v)
    fol = simulate_followers(ctx.follower, leader[None], np.radians(psi)[None], init, dt)[0]
    t = np.arange(n_steps) * dt
    full = {
        "leader": _rows(t, leader, v),
        "follower_1": _rows(t, fol[0], fol[0, :, 3]),
        "follower_2": _rows(t, fol[1], fol[1, :, 3]),
    }
    detection: Detection | None = None
    if scenario.target is not None:
        hit = first_detection(full, (scenario.target.x_m, scenario.target.y_m), ctx.sensor_radius_m)
        if hit is not None:
            n_steps = hit[0] + 1
            row = full[hit[1]][hit[0]]
            detection = Detection(float(row[0]), hit[1], (float(row[1]), float(row[2])))
    belief0 = BeliefGrid.from_scenario(scenario)
    belief = belief0
    segments: list[SegmentPlan] = []
    prev = 0
    for j, lg in enumerate(legs):
        if int(bounds[j]) >= n_steps and segments:
            break
        end = min(int(bounds[j + 1]) - 1, n_steps - 1)
        if end <= prev and not (j == len(legs) - 1 and not segments):
            continue
        seg, belief = leg_segment(ctx, belief, full, paths, psi, j, lg, slice(prev, end + 1), len(segments), name)
        segments.append(seg)
        prev = end
    if detection is not None:
        reason = "target detected"
    elif n_total > n_cap:
        reason = "time cap reached"
    elif unreached:
        reason = f"all reachable lanes flown ({unreached} lanes unreachable)"
    else:
        reason = done_reason
    return assemble_plan(scenario, name, seed, ctx, belief0, belief, segments, detection, reason)


def leg_segment(
    ctx: MissionContext, belief: BeliefGrid, full: dict[str, FloatArray], paths: DubinsPaths, psi_deg: FloatArray,
    j: int, leg: _Leg, rows: slice, index: int, origin: str,
) -> tuple[SegmentPlan, BeliefGrid]:
    """Leg ``j`` of a flown pattern as segment ``index``: the ``rows`` of ``full``, costed on ``belief``.

    Returns the segment and the belief after it (its sensor footprint observed).  Used by the
    lawnmower and by the sweep hand-over (:mod:`planner.handover`).
    """
    trajs = {k: arr[rows] for k, arr in full.items()}
    seg_paths = DubinsPaths(paths.start[j:j + 1], paths.goal[j:j + 1], paths.radius_m[j:j + 1],
                            paths.word[j:j + 1], paths.lengths_m[j:j + 1])
    j_, et, cb, tail = _segment_costs(ctx, belief, trajs, seg_paths, psi_deg[rows])
    belief = belief.observe(np.concatenate([a[:, 1:3] for a in trajs.values()]), ctx.sensor_radius_m)
    seg = SegmentPlan(
        index=index, t_start_s=float(trajs["leader"][0, 0]), t_end_s=float(trajs["leader"][-1, 0]),
        waypoint_m=(float(leg.goal[0]), float(leg.goal[1])),
        final_heading_rad=float(wrap_angle_rad(leg.goal[2])), azimuth_deg=float(leg.psi_cmd_deg),
        J=j_, ET=et, CB=cb, tail=tail, best_J_per_iteration=(), J_per_iteration=(), iterations_used=0,
        converged_iteration=0, n_evaluations=0, trajectories=trajs, remaining_mass_end=belief.mass,
        origin=origin,
    )
    return seg, belief


def _segment_costs(
    ctx: MissionContext, belief: BeliefGrid, trajs: dict[str, FloatArray], paths: DubinsPaths,
    psi_deg: FloatArray,
) -> tuple[float, float, float, float]:
    """``J, ET, CB, tail`` of one flown segment, computed as ``SegmentProblem.evaluate`` does."""
    lead = trajs["leader"][None, :, 1:4]
    fol = np.stack([trajs["follower_1"][:, 1:5], trajs["follower_2"][:, 1:5]])[None]
    n = lead.shape[1]
    count = np.array([n], dtype=np.int64)
    pos = np.concatenate([lead[:, None, :, :2], fol[..., :2]], axis=1)
    et, observed = expected_detection_time(belief.values, belief.spacing_m, pos, count,
                                           max(ctx.horizon_steps, n), ctx.sensor_radius_m, ctx.dt_s)
    cb = coverage_bandwidth(lead, fol, np.ones((1, n), dtype=bool), ctx.sensor_radius_m)
    t0 = float(trajs["leader"][0, 0])
    state = FleetState(t0, lead[0, 0].copy(), fol[0, :, 0].copy(), float(psi_deg[0]))
    tr = SegmentTrajectories(paths, lead, fol, np.radians(psi_deg)[None], count)
    tail = SegmentProblem(ctx, state, belief).cost_to_go(tr, observed)
    j = et + cb + ctx.cost_to_go_weight * tail
    return float(j[0]), float(et[0]), float(cb[0]), float(tail[0])


@dataclass(frozen=True)
class LawnmowerLeg:
    """One planned leg of the pattern (before the time cap or a detection cuts the flight).

    ``kind`` is ``"approach"`` (start to the first lane), ``"lane"``, ``"turn"``
    (lane to lane in one region), ``"transit"`` (to or from a gate, or between
    regions) or ``"gate"`` (straight through a passage at ``azimuth_min_deg``);
    ``lane`` is the :class:`Lane` index for lanes, else ``-1``.
    """

    kind: str
    lane: int
    start_pose: tuple[float, float, float]
    goal_pose: tuple[float, float, float]
    azimuth_deg: float
    length_m: float


def _plan(scenario: Scenario, lane_axis: LaneAxis) -> tuple[_Setup, _Planner]:
    st = _Setup.build(scenario, lane_axis)
    start = np.array([scenario.start.x_m, scenario.start.y_m, math.radians(scenario.start.heading_deg)])
    planner = _Planner(st, _layout(st), start)
    planner.run()
    return st, planner


def lawnmower_legs(scenario: Scenario, lane_axis: LaneAxis = "x") -> tuple[LawnmowerLeg, ...]:
    """The legs :func:`plan_lawnmower` flies, in order (see the module docstring).

    Examples
    --------
    >>> from planner.scenario import Scenario, minimal_scenario_dict
    >>> legs = lawnmower_legs(Scenario.model_validate(minimal_scenario_dict()))
    >>> [leg.kind for leg in legs[:4]], sum(leg.kind == "lane" for leg in legs)
    (['approach', 'lane', 'turn', 'lane'], 15)
    """
    _, planner = _plan(scenario, lane_axis)
    legs, lengths = planner.legs, planner.lengths

    def pose(p: FloatArray) -> tuple[float, float, float]:
        return float(p[0]), float(p[1]), float(wrap_angle_rad(p[2]))

    return tuple(LawnmowerLeg(lg.kind, lg.lane, pose(lg.start), pose(lg.goal), lg.psi_cmd_deg, length)
                 for lg, length in zip(legs, lengths, strict=True))


def plan_lawnmower(
    scenario: Scenario,
    rng: np.random.Generator | None = None,
    seed: int | None = None,
    lane_axis: LaneAxis = "x",
) -> MissionPlan:
    """Plan the boustrophedon baseline for ``scenario`` (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        The mission; ``formation.initial_azimuth_deg`` sets the swath.
    rng : numpy.random.Generator, optional
        Unused: the pattern is deterministic (kept for symmetry with ``plan_mission``).
    seed : int, optional
        Stored in the plan.
    lane_axis : {"x", "y"}
        ``"x"``: lanes parallel to the x axis (east-west), ``"y"``: north-south.

    Returns
    -------
    MissionPlan
        ``optimizer = "lawnmower"``; one segment per approach, lane, turn or transit leg;
        ``stop_reason`` is ``"target detected"``, ``"time cap reached"``, ``"all lanes flown"``
        or ``"all reachable lanes flown (k lanes unreachable)"``.

    Raises
    ------
    ValueError
        When ``lane_axis`` is not ``"x"``/``"y"``, the formation does not fit across the area,
        or no lane can be reached from the start.
    """
    del rng  # deterministic pattern
    st, planner = _plan(scenario, lane_axis)
    # lanes the planner gave up on (no valid connection); lanes skipped by the time cap do not count
    unreached = 0 if planner.total_m >= planner.max_length_m else int((~planner.visited).sum())
    return _fly(st, planner.legs, seed, unreached)
