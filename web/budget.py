"""The resource budget of a scenario that arrives over HTTP, checked before any work starts.

Every number a remote party can send ends up as memory or CPU somewhere: grid
cells times sensor samples per cell is the belief array (the server builds it
for a run, the planner for each segment), archive or swarm size times
iterations is the optimiser's work per segment, prior components times cells
the cost of the prior (``GET /scenarios/{id}/map`` computes it in the server),
``time_cap_s / dt_s`` the length of the trajectories.  Without bounds one small
JSON body took the server from 190 MB to 1.9 GB, or blocked the planning worker
for ever.  :func:`check_raw` looks at the raw JSON (list lengths, before
pydantic and shapely spend time on them), :func:`check` at the validated
scenario; both raise :class:`web.errors.Invalid` naming the field and the limit
(422).  The limits are the named constants below, generous for the shipped
scenarios (the largest, ``arduplane-long``, uses under 10 % of each).

Examples
--------
>>> from planner.scenario import Scenario, minimal_scenario_dict
>>> d = minimal_scenario_dict() | {"acor": {"archive_size": 10_000_000}}
>>> check(Scenario.model_validate(d))
Traceback (most recent call last):
...
web.errors.Invalid: body.acor.archive_size: 10000000 exceeds the limit 1000 (MAX_ACOR_ARCHIVE)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from planner.belief import default_subsamples
from planner.scenario import GaussianMixturePrior, Scenario, prior_terms
from web.errors import Invalid

MAX_CELLS = 250_000
"""``area.nx * area.ny``."""
MAX_SIDE_M = 100_000.0
"""``area.width_m`` and ``area.height_m``."""
MAX_BELIEF_SAMPLES = 2_000_000
"""Cells x sensor samples per cell (``nx * ny * sub**2``): one float64 belief array is at most 16 MB."""
MAX_ACOR_ARCHIVE = 1000
MAX_ACOR_NEW = 1000
MAX_ITERATIONS = 2000
"""``acor.iterations`` and ``pso.iterations``."""
MAX_PSO_SWARM = 2000
MAX_OPTIMISER_WORK = 200_000
"""Per segment: ``acor.archive_size`` or ``acor.new_solutions`` or ``pso.swarm_size`` x ``iterations``."""
MAX_PLAN_EVALUATIONS = 5_000_000
"""``stop.segments`` x candidate evaluations per segment of the optimiser."""
MAX_TIME_CAP_S = 86_400.0
"""``stop.time_cap_s``: one day of flight."""
MAX_MISSION_SAMPLES = 200_000
"""``stop.time_cap_s / planning.dt_s``: trajectory rows per vehicle."""
MIN_DT_S = 0.05
MAX_LEG_SAMPLES = 20_000
"""``waypoint_distance_max_rmin * min_turn_radius_m / (speed_m_s * dt_s)``: trajectory rows of one leg."""
MAX_COST_TO_GO_LENGTH_M = 200_000.0
MAX_FORMATION_DISTANCE_M = 100_000.0
MAX_PRIOR_COMPONENTS = 1000
"""Gaussian components over all terms of the prior."""
MAX_PRIOR_COMPONENT_CELLS = 5_000_000
"""Prior components (a non-Gaussian term counts 1) x cells: the cost of computing the prior."""
MAX_OBSTACLES = 100
MAX_OBSTACLE_VERTICES = 1000
"""Vertices of one obstacle polygon."""
MAX_TOTAL_VERTICES = 5000
"""Vertices of all obstacle polygons."""


def _refuse(loc: Sequence[str | int], value: float, limit: float, name: str, what: str = "") -> Invalid:
    def fmt(x: float) -> str:
        return f"{x:g}" if isinstance(x, float) else str(x)

    prefix = f"{what} = " if what else ""
    return Invalid([(("body", *loc), f"{prefix}{fmt(value)} exceeds the limit {fmt(limit)} ({name})")])


def _list_len(data: Any, *path: str) -> int:
    for key in path:
        if not isinstance(data, dict):
            return 0
        data = data.get(key)
    return len(data) if isinstance(data, list) else 0


def check_raw(data: dict[str, Any]) -> None:
    """Lengths in the raw JSON that validation itself would spend time on (obstacles, vertices, components)."""
    obstacles = data.get("obstacles")
    if isinstance(obstacles, list):
        if len(obstacles) > MAX_OBSTACLES:
            raise _refuse(("obstacles",), len(obstacles), MAX_OBSTACLES, "MAX_OBSTACLES", "count")
        total = 0
        for i, ob in enumerate(obstacles):
            n = _list_len(ob, "polygon_m")
            if n > MAX_OBSTACLE_VERTICES:
                raise _refuse(("obstacles", i, "polygon_m"), n, MAX_OBSTACLE_VERTICES, "MAX_OBSTACLE_VERTICES",
                              "vertices")
            total += n
        if total > MAX_TOTAL_VERTICES:
            raise _refuse(("obstacles",), total, MAX_TOTAL_VERTICES, "MAX_TOTAL_VERTICES", "vertices in all")
    prior = data.get("prior")
    n = _list_len(prior, "components")
    if isinstance(prior, dict) and isinstance(prior.get("terms"), list):
        n += sum(_list_len(t, "prior", "components") for t in prior["terms"] if isinstance(t, dict))
    if n > MAX_PRIOR_COMPONENTS:
        raise _refuse(("prior", "components"), n, MAX_PRIOR_COMPONENTS, "MAX_PRIOR_COMPONENTS", "count")


def belief_samples(sc: Scenario) -> tuple[int, int]:
    """``(sub, nx * ny * sub**2)``: sensor samples per cell side and belief samples (as the planner picks ``sub``)."""
    a = sc.area
    sub = sc.planning.sensor_samples_per_cell or default_subsamples(max(a.width_m / a.nx, a.height_m / a.ny),
                                                                    sc.uav.sensor_radius_m)
    return sub, a.nx * a.ny * sub * sub


def check(sc: Scenario) -> None:
    """Every budget of a validated scenario; :class:`Invalid` names the first field over its limit."""
    a = sc.area
    cells = a.nx * a.ny
    if cells > MAX_CELLS:
        raise _refuse(("area", "nx"), cells, MAX_CELLS, "MAX_CELLS", "nx * ny")
    for name, v in (("width_m", a.width_m), ("height_m", a.height_m)):
        if not v <= MAX_SIDE_M:
            raise _refuse(("area", name), v, MAX_SIDE_M, "MAX_SIDE_M")
    sub, samples = belief_samples(sc)
    if samples > MAX_BELIEF_SAMPLES:
        raise _refuse(("uav", "sensor_radius_m"), samples, MAX_BELIEF_SAMPLES, "MAX_BELIEF_SAMPLES",
                      f"cells {cells} x sensor samples per cell {sub}x{sub} (Rs {sc.uav.sensor_radius_m:g} m)")
    ac, ps = sc.acor, sc.pso
    for loc, v, lim, name in ((("acor", "archive_size"), ac.archive_size, MAX_ACOR_ARCHIVE, "MAX_ACOR_ARCHIVE"),
                              (("acor", "new_solutions"), ac.new_solutions, MAX_ACOR_NEW, "MAX_ACOR_NEW"),
                              (("acor", "iterations"), ac.iterations, MAX_ITERATIONS, "MAX_ITERATIONS"),
                              (("pso", "swarm_size"), ps.swarm_size, MAX_PSO_SWARM, "MAX_PSO_SWARM"),
                              (("pso", "iterations"), ps.iterations, MAX_ITERATIONS, "MAX_ITERATIONS")):
        if v > lim:
            raise _refuse(loc, v, lim, name)
    for loc, v, what in ((("acor", "iterations"), ac.archive_size * ac.iterations, "archive_size x iterations"),
                         (("acor", "iterations"), ac.new_solutions * ac.iterations, "new_solutions x iterations"),
                         (("pso", "iterations"), ps.swarm_size * ps.iterations, "swarm_size x iterations")):
        if v > MAX_OPTIMISER_WORK:
            raise _refuse(loc, v, MAX_OPTIMISER_WORK, "MAX_OPTIMISER_WORK", what)
    for loc, budget in ((("acor", "max_evaluations"), ac.max_evaluations),
                        (("pso", "max_evaluations"), ps.max_evaluations)):
        if budget is not None and budget > MAX_OPTIMISER_WORK:
            raise _refuse(loc, budget, MAX_OPTIMISER_WORK, "MAX_OPTIMISER_WORK", "evaluations per segment")
    # paper counting may draw up to planner.optim.acor's max_rounds batches per iteration; the plan job's CPU
    # limit (Settings.plan_cpu_limit_s) bounds that, this budget the stated work
    per_segment = max(ac.max_evaluations or ac.archive_size + ac.new_solutions * ac.iterations,
                      ps.max_evaluations or ps.swarm_size * ps.iterations)
    if sc.stop.segments * per_segment > MAX_PLAN_EVALUATIONS:
        raise _refuse(("stop", "segments"), sc.stop.segments * per_segment, MAX_PLAN_EVALUATIONS,
                      "MAX_PLAN_EVALUATIONS", "segments x evaluations per segment")
    _check_time(sc)
    _check_prior(sc, cells)


def _check_time(sc: Scenario) -> None:
    pl, u = sc.planning, sc.uav
    if sc.stop.time_cap_s > MAX_TIME_CAP_S:
        raise _refuse(("stop", "time_cap_s"), sc.stop.time_cap_s, MAX_TIME_CAP_S, "MAX_TIME_CAP_S")
    if pl.dt_s < MIN_DT_S:
        raise Invalid([(("body", "planning", "dt_s"), f"{pl.dt_s:g} is below the limit {MIN_DT_S:g} (MIN_DT_S)")])
    rows = sc.stop.time_cap_s / pl.dt_s
    if rows > MAX_MISSION_SAMPLES:
        raise _refuse(("stop", "time_cap_s"), round(rows), MAX_MISSION_SAMPLES, "MAX_MISSION_SAMPLES",
                      "time_cap_s / dt_s")
    leg = pl.waypoint_distance_max_rmin * u.min_turn_radius_m / (u.speed_m_s * pl.dt_s)
    if not (math.isfinite(leg) and leg <= MAX_LEG_SAMPLES):
        raise _refuse(("planning", "waypoint_distance_max_rmin"), round(leg) if math.isfinite(leg) else leg,
                      MAX_LEG_SAMPLES, "MAX_LEG_SAMPLES", "leg rows (waypoint distance / (speed x dt_s))")
    if pl.cost_to_go_length_m is not None and pl.cost_to_go_length_m > MAX_COST_TO_GO_LENGTH_M:
        raise _refuse(("planning", "cost_to_go_length_m"), pl.cost_to_go_length_m, MAX_COST_TO_GO_LENGTH_M,
                      "MAX_COST_TO_GO_LENGTH_M")
    if sc.formation_distance_m > MAX_FORMATION_DISTANCE_M:
        raise _refuse(("formation", "distance_m"), sc.formation_distance_m, MAX_FORMATION_DISTANCE_M,
                      "MAX_FORMATION_DISTANCE_M")


def _check_prior(sc: Scenario, cells: int) -> None:
    terms = prior_terms(sc.prior)
    comps = sum(len(p.components) if isinstance(p, GaussianMixturePrior) else 1 for _, p in terms)
    if comps > MAX_PRIOR_COMPONENTS:
        raise _refuse(("prior", "components"), comps, MAX_PRIOR_COMPONENTS, "MAX_PRIOR_COMPONENTS", "count")
    if comps * cells > MAX_PRIOR_COMPONENT_CELLS:
        raise _refuse(("prior", "components"), comps * cells, MAX_PRIOR_COMPONENT_CELLS,
                      "MAX_PRIOR_COMPONENT_CELLS", f"components {comps} x cells {cells}")
    if len(sc.obstacles) > MAX_OBSTACLES:
        raise _refuse(("obstacles",), len(sc.obstacles), MAX_OBSTACLES, "MAX_OBSTACLES", "count")
