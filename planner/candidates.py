"""Candidates beyond the optimiser's winner: the fan of last resort, the recorder of feasible ones.

:func:`planner.search.plan_segment` needs, besides the optimiser's answer, a
deterministic last resort when random and heuristic ants all miss the narrow
feasible set (:func:`fan`, :func:`fallback_candidate`), a test whether a state
admits any next segment (:func:`has_continuation`), and the other feasible
candidates an optimiser run met, for a backtrack or a winner without
continuation (:class:`CandidateRecorder`), and for the mission's first segment
a deterministic grid over the whole decision box weighed by the same J
(:func:`start_grid`).  Pure: no I/O, deterministic.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planner.belief import BeliefGrid
from planner.problem import N_VAR, EvalResult, FleetState, MissionContext, SegmentProblem

FloatArray = NDArray[np.float64]

def fan(problem: SegmentProblem) -> FloatArray:
    """A deterministic fan of 252 short candidates around straight ahead (repaired).

    Bearing within +-0.4 rad of the current heading, small final turns,
    1.5-6 Rmin, azimuth at its bounds or kept; the straight-ahead ones first.
    """
    ctx, st = problem.ctx, problem.state
    h = float(st.leader[2])
    grid = np.array(np.meshgrid(
        np.array([0.0, -0.3, 0.3]),
        h + np.array([0.0, -0.1, 0.1, -0.2, 0.2, -0.4, 0.4]),
        np.array([1.5, 2.5, 4.0, 6.0]) * ctx.rmin_m,
        np.array([ctx.azimuth_min_deg, st.azimuth_deg, ctx.azimuth_max_deg]),
        indexing="ij",
    )).reshape(4, -1).T
    return problem.repair(grid[:, [2, 1, 0, 3]])


GRID_SHAPE = (3, 36, 24, 3)
"""First-segment grid: distances (min, mid, max), bearings every 10 deg, final turns every 15 deg, azimuths."""


def start_grid(problem: SegmentProblem) -> FloatArray:
    """A deterministic grid over the whole decision box for the first segment (7776 candidates, repaired).

    From the scenario's start the followers sit in their initial slots and
    the formation must keep its tolerances through the first turn: on the
    search-effectiveness ring priors only 58-89 of these 7776 candidates are
    feasible (about 1 % of the box), ACO_R's ~650 evaluations meet few of
    them, and its winner's J was 4-8 % above the grid's best on ring1-0,
    ring1-3, ring2-1 and ring2-3 (ring1-0: 61 % of the prior searched in the
    first segment against the grid's 72 %).  Most candidates leave the
    formation envelope early and cost an early exit only.  Bearings are
    absolute (every 10 deg from +x), turns from -180 deg, azimuths at the
    bounds and the current one.
    """
    ctx, st = problem.ctx, problem.state
    nd, nb, nt, _ = GRID_SHAPE
    grid = np.array(np.meshgrid(
        np.linspace(ctx.waypoint_min_m, ctx.waypoint_max_m, nd),
        np.radians(np.arange(nb) * 360.0 / nb),
        np.radians(np.arange(nt) * 360.0 / nt - 180.0),
        np.array([ctx.azimuth_min_deg, st.azimuth_deg, ctx.azimuth_max_deg]),
        indexing="ij",
    )).reshape(N_VAR, -1).T
    return problem.repair(grid)


def fallback_candidate(problem: SegmentProblem) -> tuple[FloatArray, float, int] | None:
    """Last resort: the best feasible member of :func:`fan` on the (relaxed) problem.

    Random and heuristic ants can all miss the narrow feasible set right after
    a follower transient (e.g. in front of a corridor).
    """
    x = fan(problem)
    f = problem.evaluate(x).F
    if not np.isfinite(f).any():
        return None
    i = int(np.argmin(f))
    return x[i], float(f[i]), int(x.shape[0])


class CandidateRecorder:
    """Wraps a problem and keeps every feasible candidate it evaluates (for alternatives)."""

    def __init__(self, problem: SegmentProblem) -> None:
        self.problem = problem
        self.n_var = problem.n_var
        self.lower = problem.lower
        self.upper = problem.upper
        self.periodic = problem.periodic
        self.x: list[FloatArray] = []
        self.f: list[FloatArray] = []

    def evaluate(self, x: FloatArray) -> EvalResult:
        ev = self.problem.evaluate(x)
        ok = ev.feasible
        if ok.any():
            self.x.append(self.problem.repair(x)[ok])
            self.f.append(ev.J[ok])
        return ev

    def random(self, n: int, rng: np.random.Generator) -> FloatArray:
        return self.problem.random(n, rng)

    def heuristic(self, n: int, rng: np.random.Generator) -> FloatArray:
        return self.problem.heuristic(n, rng)

    def repair(self, x: FloatArray) -> FloatArray:
        return self.problem.repair(x)

    def alternatives(self, first: FloatArray, limit: int) -> FloatArray:
        """Up to ``limit`` feasible candidates by increasing J, each unlike ``first`` and the others.

        "Unlike": waypoints more than Rmin apart, or final headings more than
        0.3 rad, or azimuths more than 5 deg apart.
        """
        if not self.x:
            return np.empty((0, N_VAR))
        x = np.concatenate(self.x)
        f = np.concatenate(self.f)
        x = x[np.argsort(f, kind="stable")]
        ctx = self.problem.ctx
        wp = x[:, 0:1] * np.stack([np.cos(x[:, 1]), np.sin(x[:, 1])], axis=1)
        head = x[:, 1] + x[:, 2]
        ref_wp = first[0] * np.array([math.cos(first[1]), math.sin(first[1])])
        refs = [(ref_wp, float(first[1] + first[2]), float(first[3]))]
        out: list[int] = []
        for i in range(x.shape[0]):
            if len(out) >= limit:
                break
            unlike = all(
                float(np.hypot(*(wp[i] - rw))) > ctx.rmin_m
                or abs(math.remainder(float(head[i]) - rh, 2 * math.pi)) > 0.3
                or abs(float(x[i, 3]) - ra) > 5.0
                for rw, rh, ra in refs
            )
            if unlike:
                out.append(i)
                refs.append((wp[i], float(head[i]), float(x[i, 3])))
        return np.asarray(x[out], dtype=np.float64)


def has_continuation(ctx: MissionContext, state: FleetState, belief: BeliefGrid) -> bool:
    """Whether a segment can follow ``state``: some member of the fan is feasible on the relaxed problem.

    That is exactly the last resort of :func:`planner.search.plan_segment`, so a state that
    passes never ends the plan with "no feasible segment".  The straight-ahead
    third of the fan is tried first.
    """
    problem = SegmentProblem(ctx, state, belief, relaxed=True)
    fan_x = fan(problem)
    third = fan_x.shape[0] // 3
    return bool(problem.feasible(fan_x[:third]).any() or problem.feasible(fan_x[third:]).any())

