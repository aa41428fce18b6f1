"""Warm the planner's numba kernels in a study worker before its first task.

The kernels are compiled once per machine into numba's on-disk cache; a fresh
worker process still has to load (or, on a first run, compile) them, which
would otherwise land on - and be timed with - the worker's first plan.

Examples
--------
>>> warm_planner_kernels() >= 0.0
True
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["warm_planner_kernels"]


def warm_planner_kernels() -> float:
    """Plan toy missions that reach every planner kernel; return the seconds it took.

    One segment with each optimiser (two iterations: ACO_R's sampling too) around an obstacle (the
    geodesic raster's kernels) and two lawnmower legs (the follower simulation of a fixed pattern):
    on a first run that is every kernel ``mts-gcs demo`` compiles (checked with ``NUMBA_DEBUG_CACHE``).
    """
    from planner.lawnmower import plan_lawnmower
    from planner.scenario import Scenario, minimal_scenario_dict
    from planner.search import plan_mission

    t0 = time.perf_counter()
    d = minimal_scenario_dict()
    d["obstacles"] = [{"name": "warm-up", "polygon_m": [[9000, 6000], [11000, 6000], [11000, 8000], [9000, 8000]]}]
    d["stop"] = {"mode": "segments", "segments": 1}
    d["acor"] = {"archive_size": 6, "new_solutions": 3, "iterations": 2}
    d["pso"] = {"swarm_size": 6, "iterations": 2}
    sc = Scenario.model_validate(d)
    for opt in ("acor", "pso"):
        plan_mission(sc, opt, np.random.default_rng(0), seed=0)
    d["stop"] = {"mode": "segments", "segments": 2}
    plan_lawnmower(Scenario.model_validate(d))
    return time.perf_counter() - t0
