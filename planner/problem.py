"""One receding-horizon segment as a vectorised optimisation problem.

Decision vector (one row of ``X``, 4 variables)::

    [distance_m, bearing_rad, turn_rad, azimuth_deg]

The leader's next waypoint lies ``distance_m`` away from its current position
along ``bearing_rad`` (absolute, from +x counter-clockwise); the leader
arrives there with heading ``bearing_rad + turn_rad``; the followers take the
azimuth ``azimuth_deg`` (psi, Eq. 5).  ``distance_m`` is bounded to
``[4, 6] Rmin`` (Algorithm 1, line 3), ``azimuth_deg`` to the formation's
bounds; both angles are periodic and wrap.

For every candidate :meth:`SegmentProblem.evaluate` plans the leader's Dubins
path with the Eq. 16 radius (taking the larger of the previous and the new
azimuth, since the followers reconfigure along the segment at
``azimuth_rate_deg_s``), simulates the followers (``planner.formation``),
checks the constraints (Eqs. 17, 18, the search area) and computes
``J = ET + CB + w * tail``.

``tail`` is a cost-to-go that the paper does not have: the mass left after the
segment times a distance from the segment's end to that mass, divided by
``V``.  Without it a fixed-horizon ET is flat whenever no belief is within
reach of one segment, and the formation wanders.  Set
``planning.cost_to_go_weight = 0`` for the paper's Eq. 9 exactly.

* Without obstacles the distance is the belief-weighted mean straight distance
  from the leader's end point to the mass (as before).
  (With the default ``cost_to_go_length_m`` it is the soft-min distance of
  :mod:`planner.potential`; with ``planning.cost_to_go_route_clusters > 0`` the
  mean arrival distance of the best route over the belief's clusters,
  :mod:`planner.route`, an option off by default.)
* With obstacles a straight distance ignores them and the formation's width:
  in front of scenario II's corridor it cannot tell an end on the centre line
  from one 300 m off it, nor an end heading into the corridor from one heading
  into the wall, and the receding-horizon planner arrives at the mouth unable
  to enter.  So the distance is measured from the look-ahead point
  ``q = end + l u(heading_end)`` (``l = lookahead_rmin x Rmin``, 1 Rmin),
  plus ``l``, as the straight mean distance from ``q`` plus the mass-weighted
  *detour* at ``q`` (:mod:`planner.geodesic`: geodesic minus straight distance
  through the free space of the narrowest formation, i.e. the grown obstacles
  and the area's border eroded by the followers' half width
  ``d sin(psi_min)``; 100 m raster, Dijkstra from at most
  ``geodesic_sources = 4`` belief-weighted k-means points, once per segment),
  plus ``outside_weight`` (1) times how far ``q`` lies outside that free space.

The heuristic ants (:meth:`SegmentProblem.heuristic`) draw cells by belief over
geodesic distance and, when the straight way to a cell's representative point
is blocked, follow the taut shortest path: waypoint that far along it, arriving
with the path's heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from planner.belief import BeliefGrid
from planner.constraints import ConstraintLimits, check_candidates
from planner.cost import expected_detection_time
from planner.dubins import DubinsPaths, pose_at
from planner.dubins_numba import shortest_paths_unchecked
from planner.formation import (
    FollowerModel,
    azimuth_schedule_rad,
    leader_turn_radius_m,
    simulate_followers,
)
from planner.geodesic import FreeSpace, GeodesicField, point_along, weighted_kmeans
from planner.obstacles import ObstacleField
from planner.potential import softmin_distance_m
from planner.rollout import Rollout, rollout
from planner.route import ROUTE_CLUSTERS_MAX, RouteTable
from planner.scenario import Scenario
from planner.wind import design_wind_m_s, ground_speed_range_m_s, ground_turn_radius_m

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

N_VAR = 4
SOFTMIN_SPREAD = 0.5  # the tail's L is at most this x the leader's mean distance to the mass


@dataclass(frozen=True, eq=False)
class MissionContext:
    """Everything about a mission that does not change between segments (built once)."""

    scenario: Scenario
    speed_m_s: float
    rmin_m: float
    sensor_radius_m: float
    distance_m: float
    azimuth_min_deg: float
    azimuth_max_deg: float
    azimuth_rate_deg_s: float
    azimuth_tolerance_deg: float
    distance_tolerance_m: float
    dt_s: float
    horizon_steps: int
    waypoint_min_m: float
    waypoint_max_m: float
    cost_to_go_weight: float
    follower: FollowerModel
    obstacles: ObstacleField
    escape_m: float
    free_space: FreeSpace | None = None  # None: no obstacle, geodesic distance == straight distance
    geodesic_sources: int = 4  # k of the belief's weighted k-means (Dijkstra sources per segment)
    lookahead_rmin: float = 1.0  # with obstacles the tail is measured from end + this x Rmin ahead
    outside_weight: float = 1.0  # metres of tail per metre that look-ahead point lies outside free space
    cost_to_go_length_m: float = math.inf  # L of the soft-min distance (planner.potential); inf: mean distance
    cost_to_go_route_clusters: int = 0  # open areas: tail over a route of this many clusters (planner.route); 0: off

    @classmethod
    def from_scenario(cls, scenario: Scenario, azimuth_tolerance_deg: float = 2.0) -> MissionContext:
        uav, f, pl = scenario.uav, scenario.formation, scenario.planning
        v, rmin, rs = uav.speed_m_s, uav.min_turn_radius_m, uav.sensor_radius_m
        d = scenario.formation_distance_m
        vmin, vmax = uav.speed_range_m_s
        if scenario.wind is not None and (w := design_wind_m_s(scenario.wind.speed_m_s, scenario.wind.gust_m_s)) > 0:
            # ground-frame limits the aircraft can fly in that wind (planner/wind.py); calm: unchanged
            rmin = ground_turn_radius_m(rmin, v, w)
            vmin, vmax = ground_speed_range_m_s(vmin, vmax, w, v)
        follower = FollowerModel(
            distance_m=d, rmin_m=rmin, speed_min_m_s=vmin, speed_max_m_s=vmax,
            accel_max_m_s2=uav.follower_accel_max_m_s2,
        )
        rl_max = float(leader_turn_radius_m(rmin, d, f.azimuth_max_deg if f.azimuth_max_deg < 90 else 90.0))
        wmax = pl.waypoint_distance_max_rmin * rmin
        horizon = int(math.ceil((wmax + 2.0 * math.pi * rl_max) / (v * pl.dt_s))) + 1
        obstacles = ObstacleField.build(
            [ob.polygon_m for ob in scenario.obstacles], rs, scenario.area.width_m, scenario.area.height_m,
            area_polygon_m=scenario.area.polygon_m,
        )
        # where the leader of the narrowest formation (followers d sin(psi_min) to either side) fits
        free_space = (
            FreeSpace.build(obstacles, d * math.sin(math.radians(f.azimuth_min_deg)))
            if scenario.obstacles or scenario.area.polygon_m is not None else None
        )
        return cls(
            scenario=scenario, speed_m_s=v, rmin_m=rmin, sensor_radius_m=rs, distance_m=d,
            azimuth_min_deg=f.azimuth_min_deg, azimuth_max_deg=f.azimuth_max_deg,
            azimuth_rate_deg_s=f.azimuth_rate_deg_s, azimuth_tolerance_deg=azimuth_tolerance_deg,
            distance_tolerance_m=0.1 * d, dt_s=pl.dt_s, horizon_steps=horizon,
            waypoint_min_m=pl.waypoint_distance_min_rmin * rmin, waypoint_max_m=wmax,
            cost_to_go_weight=pl.cost_to_go_weight, follower=follower, obstacles=obstacles,
            escape_m=2.0 * rmin, free_space=free_space,
            cost_to_go_length_m=pl.cost_to_go_length_m if pl.cost_to_go_length_m is not None else math.inf,
            cost_to_go_route_clusters=pl.cost_to_go_route_clusters,
        )

    @property
    def lower(self) -> FloatArray:
        return np.array([self.waypoint_min_m, -math.pi, -math.pi, self.azimuth_min_deg])

    @property
    def upper(self) -> FloatArray:
        return np.array([self.waypoint_max_m, math.pi, math.pi, self.azimuth_max_deg])

    @property
    def periodic(self) -> BoolArray:
        return np.array([False, True, True, False])


@dataclass(frozen=True)
class FleetState:
    """Where the formation is when a segment starts."""

    t_s: float
    leader: FloatArray  # (3,) x_m, y_m, heading_rad
    followers: FloatArray  # (2, 4) x_m, y_m, heading_rad, speed_m_s
    azimuth_deg: float


@dataclass(frozen=True)
class EvalResult:
    """Evaluation of ``n`` candidates (all arrays ``(n,)``)."""

    J: FloatArray
    ET: FloatArray
    CB: FloatArray
    tail: FloatArray
    feasible: BoolArray
    observed_mass: FloatArray

    @property
    def F(self) -> FloatArray:
        """Objective with infeasible candidates at ``+inf``."""
        return np.where(self.feasible, self.J, np.inf)


@dataclass(frozen=True)
class SegmentTrajectories:
    """Planned states of one or more candidates, ``T`` steps of ``dt``."""

    paths: DubinsPaths
    leader: FloatArray  # (n, T, 3)
    followers: FloatArray  # (n, 2, T, 4)
    azimuth_rad: FloatArray  # (n, T) commanded azimuth
    count: NDArray[np.int64]  # (n,) valid steps (the last valid one is the segment's end)
    escape_steps: int = 0  # straight continuation simulated after the end (checked, not costed)

    @property
    def valid(self) -> BoolArray:
        return np.arange(self.leader.shape[1])[None, :] < self.count[:, None]

    @property
    def valid_checked(self) -> BoolArray:
        """Steps whose constraints are checked: the segment plus its escape continuation."""
        return np.arange(self.leader.shape[1])[None, :] < (self.count + self.escape_steps)[:, None]

    def positions_m(self) -> FloatArray:
        """All three vehicles' positions, ``(n, 3, T, 2)`` (leader first)."""
        return np.concatenate([self.leader[:, None, :, :2], self.followers[..., :2]], axis=1)


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _mean_distance_kernel(points: Any, cell_xy: Any, cell_b: Any) -> Any:
    n, m = points.shape[0], cell_xy.shape[0]
    out = np.empty(n)
    total = 0.0
    for i in range(m):
        total += cell_b[i]
    for k in range(n):
        acc = 0.0
        for i in range(m):
            dx = points[k, 0] - cell_xy[i, 0]
            dy = points[k, 1] - cell_xy[i, 1]
            acc += cell_b[i] * math.sqrt(dx * dx + dy * dy)
        out[k] = acc / total
    return out


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _repair_kernel(x: Any, lower: Any, upper: Any) -> None:
    """In place: columns 1, 2 wrapped to ``[-pi, pi)``, columns 0, 3 reflected into ``[lower, upper]``."""
    two_pi = 2.0 * math.pi
    for i in range(x.shape[0]):
        for j in (1, 2):
            x[i, j] = (x[i, j] + math.pi) % two_pi - math.pi
        for j in (0, 3):
            lo = lower[j]
            span = upper[j] - lo
            if span <= 0:
                x[i, j] = lo
                continue
            u = (x[i, j] - lo) % (2.0 * span)
            x[i, j] = lo + (2.0 * span - u if u > span else u)


def _mean_distance(points_m: FloatArray, cell_xy_m: FloatArray, cell_b: FloatArray) -> FloatArray:
    """Belief-weighted mean straight distance from each point ``(n, 2)`` to the cells ``(m, 2)``."""
    return np.asarray(_mean_distance_kernel(points_m, cell_xy_m, cell_b), dtype=np.float64)


class SegmentProblem:
    """Vectorised evaluation of candidate segments from one fleet state."""

    n_var = N_VAR

    def __init__(
        self, ctx: MissionContext, state: FleetState, belief: BeliefGrid, relaxed: bool = False,
        geodesic: GeodesicField | None = None, goal_m: tuple[float, float] | None = None,
    ) -> None:
        if relaxed:
            # Fallback when no feasible segment exists (typically the followers'
            # transient after a reversal of the leader's turn): shorter segments
            # and twice the formation tolerances are allowed for this segment.
            ctx = replace(
                ctx,
                waypoint_min_m=1.5 * ctx.rmin_m,
                distance_tolerance_m=2.0 * ctx.distance_tolerance_m,
                azimuth_tolerance_deg=2.5 * ctx.azimuth_tolerance_deg,
            )
        self.ctx = ctx
        self.relaxed = relaxed
        self.state = state
        self.belief = belief
        self.goal_m = goal_m  # stall recovery: the tail is the distance to this point (planner.stall)
        self._goal_field: GeodesicField | None = None
        self._mass = belief.mass
        self.lower = ctx.lower
        self.upper = ctx.upper
        self.periodic = ctx.periodic
        cells = belief.cells()
        ny, nx = cells.shape
        xs = (np.arange(nx) + 0.5) * belief.width_m / nx
        ys = (np.arange(ny) + 0.5) * belief.height_m / ny
        gx, gy = np.meshgrid(xs, ys)
        keep = cells > cells.max() * 1e-9 if cells.max() > 0 else np.zeros_like(cells, dtype=bool)
        self._cell_xy = np.stack([gx[keep], gy[keep]], axis=1)
        self._cell_b = cells[keep]
        self.n_evaluations = 0
        self._geodesic: GeodesicField | None = geodesic
        self._geodesic_points: tuple[FloatArray, FloatArray] | None = None
        self._detours: FloatArray | None = None
        self._geodesic_all: GeodesicField | None = None
        self._paths: dict[int, FloatArray] = {}
        self._length_m: float | None = None
        self._route: RouteTable | None = None
        self._cell_label = np.zeros(self._cell_b.size, dtype=np.int64)
        if geodesic is None and ctx.free_space is not None and self._cell_b.size:
            centres, mass, labels = weighted_kmeans(self._cell_xy, self._cell_b, ctx.geodesic_sources)
            self._geodesic_points = (centres, mass)
            self._cell_label = labels
        elif geodesic is not None:
            src_xy = geodesic.space.node_xy(geodesic.sources)
            d2 = ((self._cell_xy[:, None, :] - src_xy[None]) ** 2).sum(axis=2)
            self._cell_label = np.argmin(d2, axis=1).astype(np.int64)

    @property
    def reach_m(self) -> float:
        """Radius around the leader that holds every point of every candidate's path within the horizon.

        A Dubins path to a waypoint at most ``waypoint_max`` away strays at most
        two turn diameters beyond it; the leader's radius is below ``Rmin + d``.
        """
        ctx = self.ctx
        return (ctx.waypoint_max_m + 2.0 * (ctx.rmin_m + ctx.distance_m) + ctx.speed_m_s * ctx.dt_s
                + ctx.lookahead_rmin * ctx.rmin_m)

    @property
    def geodesic(self) -> GeodesicField | None:
        """Detours around the obstacles to the belief's representative points (built on first use).

        Valid for points within :attr:`reach_m` of the leader (sources with a
        free straight view of that disk are skipped); see :meth:`geodesic_everywhere`.
        """
        if self._geodesic is None and self.ctx.free_space is not None and self._geodesic_points is not None:
            centres, mass = self._geodesic_points
            reach = (self.state.leader[:2], self.reach_m)
            self._geodesic = GeodesicField.build(self.ctx.free_space, centres, mass, reach)
        return self._geodesic

    def geodesic_everywhere(self) -> GeodesicField | None:
        """Like :attr:`geodesic` but valid in the whole area (no source skipped)."""
        if self._geodesic_all is None and self.ctx.free_space is not None and self._geodesic_points is not None:
            centres, mass = self._geodesic_points
            self._geodesic_all = GeodesicField.build(self.ctx.free_space, centres, mass)
        return self._geodesic_all

    # -- candidate generation -------------------------------------------------
    def random(self, n: int, rng: np.random.Generator) -> FloatArray:
        """Uniform random candidates (Algorithm 1, line 5)."""
        return rng.uniform(self.lower, self.upper, size=(n, N_VAR))

    def heuristic(self, n: int, rng: np.random.Generator) -> FloatArray:
        """Heuristic candidates (Algorithm 1, lines 3-4 and 13).

        A random distance in ``[4, 6] Rmin``, aimed at a cell drawn with
        probability proportional to ``belief / max(distance, Rmin)`` (close,
        likely cells first; the distance is the geodesic one when there are
        obstacles), arriving straight (turn 0); half of them in Form B (azimuth
        at its lower bound, 30 deg, as the paper), half keeping the current
        azimuth.  When the straight way to the drawn cell's representative
        point is blocked (a detour of more than half a raster node), the ant
        follows the geodesic instead: its waypoint is the point that far along
        the taut shortest path and it arrives with the path's heading there.
        """
        ctx, st = self.ctx, self.state
        dist = rng.uniform(ctx.waypoint_min_m, ctx.waypoint_max_m, size=n)
        turn = np.zeros(n)
        if self._cell_b.size == 0:
            bearing = rng.uniform(-math.pi, math.pi, size=n)
        else:
            rel = self._cell_xy - st.leader[:2]
            r = np.hypot(rel[:, 0], rel[:, 1])
            geo = self.geodesic
            detour = np.zeros(0)
            if geo is not None:
                detour = self._leader_detours(geo)
                r = r + detour[self._cell_label]
            w = self._cell_b / np.maximum(r, ctx.rmin_m)
            idx = rng.choice(w.size, size=n, p=w / w.sum())
            bearing = np.arctan2(rel[idx, 1], rel[idx, 0])
            if geo is not None:
                lab = self._cell_label[idx]
                for j in np.unique(lab[detour[lab] > 0.5 * geo.space.resolution_m]):
                    sel = np.flatnonzero(lab == j)
                    pts, head = point_along(self._geodesic_path(geo, int(j)), dist[sel])
                    d = pts - st.leader[:2]
                    dist[sel] = np.hypot(d[:, 0], d[:, 1])
                    bearing[sel] = np.arctan2(d[:, 1], d[:, 0])
                    turn[sel] = head - bearing[sel]
        x = np.empty((n, N_VAR))
        x[:, 0] = dist
        x[:, 1] = bearing
        x[:, 2] = turn
        # half of the heuristic ants in Form B (30 deg, as the paper), half keep the current formation
        x[:, 3] = np.where(np.arange(n) % 2 == 0, ctx.azimuth_min_deg, st.azimuth_deg)
        return self.repair(x)

    def _leader_detours(self, geo: GeodesicField) -> FloatArray:
        """Detour from the leader's position to each representative point, ``(k,)`` (cached)."""
        if self._detours is None:
            self._detours = np.array([float(geo.detour_to_m(j, self.state.leader[:2]))
                                      for j in range(geo.sources.size)])
        return self._detours

    def _geodesic_path(self, geo: GeodesicField, j: int) -> FloatArray:
        """Taut shortest path from the leader towards representative point ``j`` (cached)."""
        if j not in self._paths:
            self._paths[j] = geo.path_m(j, self.state.leader[:2], self.ctx.waypoint_max_m)
        return self._paths[j]

    def repair(self, x: FloatArray) -> FloatArray:
        """Wrap the angles, reflect the bounded variables into their bounds (a new array)."""
        out = np.array(x, dtype=np.float64, copy=True, order="C")
        if out.ndim != 2 or out.shape[1] != N_VAR:
            raise ValueError(f"x: expected shape (n, {N_VAR}) [distance_m, bearing_rad, turn_rad, azimuth_deg], "
                             f"got {out.shape}")
        _repair_kernel(out, self.lower, self.upper)
        return out

    # -- simulation ------------------------------------------------------------
    def _dubins(self, x: FloatArray) -> tuple[DubinsPaths, NDArray[np.int64]]:
        """The leader's Dubins paths of candidates ``x`` and their whole steps (uncut)."""
        ctx, st = self.ctx, self.state
        n = x.shape[0]
        lead = st.leader
        goal = np.empty((n, 3))
        goal[:, 0] = lead[0] + x[:, 0] * np.cos(x[:, 1])
        goal[:, 1] = lead[1] + x[:, 0] * np.sin(x[:, 1])
        goal[:, 2] = x[:, 1] + x[:, 2]
        psi_for_radius = np.maximum(x[:, 3], st.azimuth_deg)
        radius = np.ascontiguousarray(leader_turn_radius_m(ctx.rmin_m, ctx.distance_m, psi_for_radius))
        start = np.empty((n, 3))
        start[:] = lead
        paths = shortest_paths_unchecked(start, goal, radius)
        step = ctx.speed_m_s * ctx.dt_s
        count = (np.floor(paths.total_length_m / step + 1e-9).astype(np.int64) + 1)
        return paths, count

    @property
    def escape_steps(self) -> int:
        """Steps of the straight continuation simulated and checked after each segment's end."""
        return int(math.ceil(self.ctx.escape_m / (self.ctx.speed_m_s * self.ctx.dt_s)))

    def _rollout(
        self, x: FloatArray, nt: int, paths: DubinsPaths, count: NDArray[np.int64], *, cost: bool,
        early_exit: bool, store: bool,
    ) -> Rollout:
        ctx, st = self.ctx, self.state
        return rollout(
            paths, np.minimum(count, nt), nt + self.escape_steps, self.escape_steps, ctx.speed_m_s * ctx.dt_s,
            st.azimuth_deg, x[:, 3], ctx.azimuth_rate_deg_s, ctx.dt_s, st.followers, ctx.follower,
            ctx.obstacles, self.limits, self.belief.values if cost else None, self.belief.spacing_m,
            ctx.horizon_steps, early_exit=early_exit, store=store,
        )

    def simulate(self, x: FloatArray, full_length: bool = False) -> SegmentTrajectories:
        """Leader Dubins paths and follower simulation for candidates ``x``.

        With ``full_length`` the whole path is simulated (the plan), otherwise
        only the horizon (evaluation).  Paths are cut at the last whole step.

        Escape check: the receding-horizon planner is myopic and could end a
        segment with the formation (followers' momentum included) heading into
        an obstacle.  The leader's path is continued straight for ``escape_m``
        and the followers simulated along it; constraints are checked there too.
        """
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        paths, count = self._dubins(x)
        nt = int(count.max()) if full_length else self.ctx.horizon_steps
        ro = self._rollout(x, nt, paths, count, cost=False, early_exit=False, store=True)
        assert ro.leader is not None and ro.followers is not None and ro.azimuth_rad is not None
        return SegmentTrajectories(paths, ro.leader, ro.followers, ro.azimuth_rad, np.minimum(count, nt),
                                   self.escape_steps)

    def simulate_reference(self, x: FloatArray, full_length: bool = False) -> SegmentTrajectories:
        """:meth:`simulate` from the separate numpy/numba pieces (``pose_at``, ``simulate_followers``), for tests."""
        ctx, st = self.ctx, self.state
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        paths, count = self._dubins(x)
        step = ctx.speed_m_s * ctx.dt_s
        nt = int(count.max()) if full_length else ctx.horizon_steps
        count = np.minimum(count, nt)
        n_esc = self.escape_steps
        total = nt + n_esc
        k = np.arange(total, dtype=np.float64)[None, :]
        s = np.minimum(k, (count - 1)[:, None]) * step
        leader = pose_at(paths, s)
        beyond = np.maximum(k - (count - 1)[:, None], 0.0) * step
        leader[..., 0] += beyond * np.cos(leader[..., 2])
        leader[..., 1] += beyond * np.sin(leader[..., 2])
        az = azimuth_schedule_rad(st.azimuth_deg, x[:, 3], total, ctx.dt_s, ctx.azimuth_rate_deg_s)
        followers = simulate_followers(ctx.follower, leader, az, st.followers, ctx.dt_s, count + n_esc)
        return SegmentTrajectories(paths, leader, followers, az, count, n_esc)

    @property
    def limits(self) -> ConstraintLimits:
        ctx = self.ctx
        return ConstraintLimits(
            distance_m=ctx.distance_m,
            distance_tolerance_m=ctx.distance_tolerance_m,
            azimuth_min_deg=ctx.azimuth_min_deg - ctx.azimuth_tolerance_deg,
            azimuth_max_deg=ctx.azimuth_max_deg + ctx.azimuth_tolerance_deg,
            min_separation_m=2.0 * ctx.sensor_radius_m * 0.95,
            sensor_radius_m=ctx.sensor_radius_m,
        )

    def constraint_violation(self, tr: SegmentTrajectories) -> BoolArray:
        """True where a candidate breaks Eq. 17, Eq. 18 or leaves the area (fused numba check)."""
        bad, _ = check_candidates(
            tr.leader, tr.followers, tr.count + tr.escape_steps, tr.count, self.ctx.obstacles, self.limits
        )
        return bad

    def feasible(self, x: FloatArray) -> BoolArray:
        """Feasibility only (no cost) of candidates ``x`` (``(n, 4)``): what :meth:`evaluate` calls feasible."""
        x = self.repair(np.atleast_2d(np.asarray(x, dtype=np.float64)))
        paths, count = self._dubins(x)
        ro = self._rollout(x, self.ctx.horizon_steps, paths, count, cost=False, early_exit=True, store=False)
        return np.asarray(~ro.infeasible & (ro.bw_m > 0), dtype=bool)

    def constraint_violation_reference(self, tr: SegmentTrajectories) -> BoolArray:
        """Plain numpy version of :meth:`constraint_violation` (for tests)."""
        ctx = self.ctx
        valid = tr.valid_checked
        pos = tr.positions_m()
        blocked = ctx.obstacles.blocked(pos).any(axis=1) & valid
        rel = tr.followers[..., :2] - tr.leader[:, None, :, :2]
        dist = np.hypot(rel[..., 0], rel[..., 1])
        derr = np.abs(dist - ctx.distance_m)
        c = np.cos(tr.leader[:, None, :, 2])
        s = np.sin(tr.leader[:, None, :, 2])
        xl = rel[..., 0] * c + rel[..., 1] * s
        yl = -rel[..., 0] * s + rel[..., 1] * c
        az = np.degrees(np.arctan2(np.abs(yl), -xl))
        tol = ctx.azimuth_tolerance_deg
        bad_form = (
            (derr > ctx.distance_tolerance_m)
            | (az < ctx.azimuth_min_deg - tol)
            | (az > ctx.azimuth_max_deg + tol)
            | (np.sign(yl[:, 0]) <= 0)[:, None, :]  # follower 1 must stay on the left
            | (np.sign(yl[:, 1]) >= 0)[:, None, :]
        ).any(axis=1) & valid
        sep = np.hypot(*(tr.followers[:, 0, :, :2] - tr.followers[:, 1, :, :2]).transpose(2, 0, 1))
        bad_sep = (sep < 2.0 * ctx.sensor_radius_m * 0.95) & valid
        return np.asarray((blocked | bad_form | bad_sep).any(axis=1), dtype=bool)

    def evaluate(self, x: FloatArray, complete: bool = False) -> EvalResult:
        """Cost and feasibility of candidates ``x`` (``(n, 4)``), one fused pass (:mod:`planner.rollout`).

        A candidate stops at its first violated step, so ``J``, ``ET``, ``CB``,
        ``tail`` and ``observed_mass`` are NaN for infeasible candidates unless
        ``complete`` (then every candidate is rolled out to its end, as
        :meth:`evaluate_reference` does).
        """
        ctx = self.ctx
        x = self.repair(np.atleast_2d(np.asarray(x, dtype=np.float64)))
        self.n_evaluations += x.shape[0]
        paths, count = self._dubins(x)
        h = ctx.horizon_steps
        ro = self._rollout(x, h, paths, count, cost=True, early_exit=not complete, store=False)
        cost_count = np.minimum(count, h)
        et = ctx.dt_s * (h * self._mass - ro.gain)
        cb = self._coverage_bandwidth(cost_count, ro.bw_m)
        rows = np.flatnonzero(~ro.infeasible) if not complete else np.arange(x.shape[0])
        tail = np.full(x.shape[0], np.nan)
        tail[rows] = self.cost_to_go_from(ro.end_pose[rows], ro.observed[rows])
        j = et + cb + ctx.cost_to_go_weight * tail
        feasible = ~ro.infeasible & np.isfinite(j)
        if not complete:
            stopped = ro.infeasible
            et, cb, j, observed = (np.where(stopped, np.nan, a) for a in (et, cb, j, ro.observed))
        else:
            observed = ro.observed
        return EvalResult(J=j, ET=et, CB=cb, tail=tail, feasible=feasible, observed_mass=observed)

    def _coverage_bandwidth(self, cost_count: NDArray[np.int64], bw_m: FloatArray) -> FloatArray:
        """Eq. 8 from the swath sum ``bw_m`` over ``cost_count`` steps (``inf`` without any swath)."""
        with np.errstate(divide="ignore"):
            cb = np.where(bw_m > 0, 4.0 * cost_count * self.ctx.sensor_radius_m / np.maximum(bw_m, 1e-12), np.inf)
        return np.asarray(cb, dtype=np.float64)

    def evaluate_reference(self, x: FloatArray) -> EvalResult:
        """:meth:`evaluate` from the separate kernels (simulate, check, ET), for tests."""
        ctx = self.ctx
        x = self.repair(np.atleast_2d(np.asarray(x, dtype=np.float64)))
        tr = self.simulate_reference(x)
        h = ctx.horizon_steps
        cost_count = np.minimum(tr.count, h)
        infeasible, bw = check_candidates(
            tr.leader, tr.followers, tr.count + tr.escape_steps, cost_count, ctx.obstacles, self.limits
        )
        et, observed = expected_detection_time(
            self.belief.values, self.belief.spacing_m, tr.positions_m(), tr.count,
            h, ctx.sensor_radius_m, ctx.dt_s,
        )
        cb = self._coverage_bandwidth(cost_count, bw)
        tail = self.cost_to_go(tr, observed)
        j = et + cb + ctx.cost_to_go_weight * tail
        return EvalResult(J=j, ET=et, CB=cb, tail=tail, feasible=~infeasible & np.isfinite(j),
                          observed_mass=observed)

    def cost_to_go(self, tr: SegmentTrajectories, observed: FloatArray) -> FloatArray:
        """Remaining mass times the mean distance to it, over ``V`` (seconds).

        Without obstacles the distance is the belief-weighted mean straight
        distance from the leader's end point to the mass.  With obstacles it
        is measured from the look-ahead point ``q = end + l u(heading)``,
        ``l = lookahead_rmin x Rmin`` (plus ``l``), through the free space of
        the narrowest formation: the straight mean distance from ``q``, plus
        the mass-weighted detour around the obstacles at ``q``
        (:class:`planner.geodesic.GeodesicField`), plus ``outside_weight``
        times how far ``q`` lies outside that free space.  So an end pose
        pointing into a wall, or past a corridor's mouth, costs more than one
        lined up with the way on.
        """
        rows = np.arange(tr.count.size)
        return self.cost_to_go_from(tr.leader[rows, tr.count - 1, :3], observed)

    @property
    def potential_length_m(self) -> float:
        """This segment's L: ``min(cost_to_go_length_m, SOFTMIN_SPREAD x mean distance from the leader)``.

        On a ring of radius R the centre stops being a minimum of ``D_L`` only
        for L below about R / 2 (``planner.potential``); the leader's mean
        distance to the remaining mass is R there, and the cap keeps a far,
        heavy mode preferred over a near, light one (scenario II).  At least
        Rmin; ``inf`` (the mean-distance tail) when the cap is ``inf`` or when
        there are obstacles: with per-source geodesic detours inside the
        soft-min, 2 of scenario II's seeds 1-10 wandered or the closed-loop
        seed 4 stalled before the corridor, with the mass-weighted detour added
        outside it seeds 3 and 8 did; so the soft-min is used in open areas only
        (with obstacles the stall detector is what remains).
        """
        cap = self.ctx.cost_to_go_length_m
        if self.ctx.free_space is not None:
            return math.inf  # with obstacles: the former tail (the soft-min lost scenario II's corridor)
        if not math.isfinite(cap) or self._cell_b.size == 0:
            return cap
        if self._length_m is None:
            mean = float(_mean_distance(self.state.leader[None, :2].copy(), self._cell_xy, self._cell_b)[0])
            self._length_m = max(min(cap, SOFTMIN_SPREAD * mean), self.ctx.rmin_m)
        return self._length_m

    @property
    def route_table(self) -> RouteTable:
        """The route over the belief's clusters for the tail (:mod:`planner.route`), built once per segment."""
        if self._route is None:
            b = self.belief
            self._route = RouteTable.build(
                self._cell_xy, self._cell_b, min(self.ctx.cost_to_go_route_clusters, ROUTE_CLUSTERS_MAX),
                b.width_m * b.height_m / b.cells().size, 6.0 * self.ctx.sensor_radius_m)
        return self._route

    def _goal_distance_m(self, end: FloatArray) -> FloatArray:
        """Distance from the points ``end`` ``(n, 2)`` to :attr:`goal_m`, around the obstacles if any."""
        assert self.goal_m is not None
        goal = np.asarray(self.goal_m, dtype=np.float64)
        d = np.hypot(end[:, 0] - goal[0], end[:, 1] - goal[1])
        if self.ctx.free_space is None:
            return np.asarray(d, dtype=np.float64)
        if self._goal_field is None:
            self._goal_field = GeodesicField.build(self.ctx.free_space, goal[None, :], np.ones(1))
        return np.asarray(d + self._goal_field.detour_to_m(0, end), dtype=np.float64)

    def _potential_cells(self) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
        """Cells, masses and geodesic source labels for the soft-min.

        The cells are not binned: centroids of ``L / 4`` blocks lost finds on
        ring priors and three of scenario II's seeds 1-10.
        """
        return self._cell_xy, self._cell_b, self._cell_label

    def cost_to_go_from(self, end_pose: FloatArray, observed: FloatArray) -> FloatArray:
        """:meth:`cost_to_go` from the leader's end poses ``(n, 3)`` and the observed mass ``(n,)``."""
        if self._cell_b.size == 0:
            return np.zeros(end_pose.shape[0])
        end = end_pose[:, :2]
        geo = self.geodesic
        ell = self.ctx.lookahead_rmin * self.ctx.rmin_m if geo is not None else 0.0
        if ell > 0:
            heading = end_pose[:, 2]
            end = end + ell * np.stack([np.cos(heading), np.sin(heading)], axis=1)
        if geo is not None:
            far = np.hypot(*(end - self.state.leader[:2]).T).max(initial=0.0) > self.reach_m
            if far:  # e.g. a lawnmower lane: the skipped sources would be wrong out there
                geo = self.geodesic_everywhere()
            assert geo is not None
        length = self.potential_length_m
        if self.goal_m is not None:
            mean_d = self._goal_distance_m(end) + ell
            if geo is not None:
                mean_d = mean_d + self.ctx.outside_weight * geo.space.outside_m(end)
        elif math.isfinite(length) and self.ctx.cost_to_go_route_clusters > 0:
            # mean arrival distance of the best route over the belief's clusters (planner.route), open areas
            mean_d = self.route_table.distance_m(np.ascontiguousarray(end)) + ell
        elif math.isfinite(length):
            # soft-min distance (planner.potential), open areas only (see potential_length_m)
            pxy, pb, _ = self._potential_cells()
            extra = np.zeros((end.shape[0], 1))
            mean_d = softmin_distance_m(end, pxy, pb, np.zeros(pb.size, dtype=np.int64), extra, length) + ell
        else:
            mean_d = _mean_distance(np.ascontiguousarray(end), self._cell_xy, self._cell_b) + ell
            if geo is not None:
                mean_d = mean_d + geo.detour_m(end) + self.ctx.outside_weight * geo.space.outside_m(end)
        remaining = np.maximum(self._mass - observed, 0.0)
        return np.asarray(remaining * mean_d / self.ctx.speed_m_s, dtype=np.float64)
