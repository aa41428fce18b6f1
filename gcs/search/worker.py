"""The planning worker: plans one segment in a separate process so the event loop keeps the links alive.

Stateless between segments except for what :func:`_worker_init` builds from the scenario (and a
fixed pattern, planned once; the sweep hand-over's lane layouts and gates, which depend on the
area only): the stall detector's state lives in the controller (:mod:`gcs.search.stall`) and only
the goal of a recovery segment travels here; the sweep hand-over's memory
(:mod:`gcs.search.handover`) travels here with each request and back with the answer, which is
then a :class:`~planner.handover_rule.Planned` (one MTS segment, or the sweep's segments).  The time it
returns is the worker's own planning time, for reporting; no decision of the loop is taken on it.
"""

from __future__ import annotations

import signal
import time
from dataclasses import replace
from typing import Any, overload

import numpy as np
from numpy.typing import NDArray

from gcs.search.stall import PATTERNS, plan_pattern
from planner.belief import BeliefGrid
from planner.handover_rule import HandoverMemory, HandoverRule, Planned
from planner.problem import FleetState, MissionContext
from planner.scenario import Scenario
from planner.search import SegmentStep, initial_fleet_state, plan_segment

FloatArray = NDArray[np.float64]

_WORKER: dict[str, Any] = {}


def _worker_init(scenario_json: str) -> None:
    # Ctrl-C reaches the whole process group: the parent ends the run (and terminates this worker);
    # the worker itself must not die mid-kernel printing a KeyboardInterrupt traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    scenario = Scenario.model_validate_json(scenario_json)
    _WORKER.clear()  # a fresh run (or a test planning in process) never sees the previous run's pattern
    _WORKER["ctx"] = MissionContext.from_scenario(scenario)
    _WORKER["belief0"] = BeliefGrid.from_scenario(scenario)
    _WORKER["handover"] = HandoverRule.for_context(_WORKER["ctx"], _WORKER["belief0"].mass)


def _pattern_step(optimizer: str, index: int, seed: int) -> SegmentStep | None:
    """Segment ``index`` of the fixed pattern ``optimizer`` (planned once, blind: without the hidden target).

    ``None`` past its last segment, or when the pattern cannot even start.
    """
    ctx: MissionContext = _WORKER["ctx"]
    key = f"pattern:{optimizer}"
    if key not in _WORKER:
        try:
            _WORKER[key] = plan_pattern(ctx.scenario, optimizer, seed)
        except ValueError:  # cannot even start: the run ends with "no feasible first segment"
            _WORKER[key] = None  # (the CLI refuses such a run before connecting, naming why)
    plan = _WORKER[key]
    if plan is None or index >= len(plan.segments):
        return None
    seg = plan.segments[index]
    end = seg.trajectories
    nxt = FleetState(seg.t_end_s, end["leader"][-1, 1:4].copy(),
                     np.stack([end["follower_1"][-1, 1:5], end["follower_2"][-1, 1:5]]), seg.azimuth_deg)
    return SegmentStep(seg, _WORKER["belief0"], None, nxt)


@overload
def _worker_plan(
    state: FleetState, belief_values: FloatArray, optimizer: str, seed: int, index: int, time_cap_s: float,
    goal_m: tuple[float, float] | None = None, handover: None = None,
) -> tuple[SegmentStep | None, float]: ...


@overload
def _worker_plan(
    state: FleetState, belief_values: FloatArray, optimizer: str, seed: int, index: int, time_cap_s: float,
    goal_m: tuple[float, float] | None, handover: HandoverMemory | None,
) -> tuple[SegmentStep | Planned | None, float]: ...


def _worker_plan(
    state: FleetState, belief_values: FloatArray, optimizer: str, seed: int, index: int, time_cap_s: float,
    goal_m: tuple[float, float] | None = None, handover: HandoverMemory | None = None,
) -> tuple[SegmentStep | Planned | None, float]:
    """Plan segment ``index`` in the worker; ``goal_m`` (stall recovery, :mod:`gcs.search.stall`) is passed on.

    With ``handover`` (the loop's hand-over memory) the MTS segment planned is judged by the
    hand-over rule (:meth:`planner.handover_rule.HandoverRule.decide`) and the answer is a
    :class:`~planner.handover_rule.Planned`: that segment, or the sweep to fly instead.
    """
    ctx: MissionContext = _WORKER["ctx"]
    b0: BeliefGrid = _WORKER["belief0"]
    belief = replace(b0, values=belief_values)
    t0 = time.perf_counter()
    if optimizer in PATTERNS:
        return _pattern_step(optimizer, index, seed), time.perf_counter() - t0
    step = None
    for attempt in range(3):  # a stochastic optimiser may miss a narrow feasible set: retry with other draws
        step = plan_segment(ctx, state, belief, optimizer, np.random.default_rng([seed, index, attempt]), index,
                            None, time_cap_s, require_continuation=True, goal_m=goal_m)
        if step is not None:
            break
    rule: HandoverRule | None = _WORKER.get("handover")
    if handover is None or rule is None:
        return step, time.perf_counter() - t0
    stop = ctx.scenario.stop
    max_segments = stop.segments if stop.mode == "segments" else 10**6
    planned = rule.decide(handover, state, belief, step, index, max_segments)
    return planned, time.perf_counter() - t0


def _worker_warmup() -> bool:
    ctx: MissionContext = _WORKER["ctx"]
    state = initial_fleet_state(ctx, ctx.scenario)
    from planner.problem import SegmentProblem

    p = SegmentProblem(ctx, state, _WORKER["belief0"])
    p.evaluate(p.random(4, np.random.default_rng(0)))
    return True

