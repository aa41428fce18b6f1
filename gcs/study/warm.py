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
    """Plan a one-segment toy mission with each optimiser; return the seconds it took."""
    from planner.scenario import Scenario, minimal_scenario_dict
    from planner.search import plan_mission

    t0 = time.perf_counter()
    d = minimal_scenario_dict()
    d["stop"] = {"mode": "segments", "segments": 1}
    d["acor"] = {"archive_size": 6, "new_solutions": 3, "iterations": 1}
    d["pso"] = {"swarm_size": 6, "iterations": 1}
    sc = Scenario.model_validate(d)
    for opt in ("acor", "pso"):
        plan_mission(sc, opt, np.random.default_rng(0), seed=0)
    return time.perf_counter() - t0
