"""Capture segment problems from real plans, for ``benchmarks/optimizer_peers.py``.

Why: optimisers must be compared on the problems the planner actually solves, at the fleet states
the plan reached (formation transients, the corridor of scenario II, a belief already searched).
:func:`capture` plans a mission with the project's ACO_R, records every ``_optimise`` call of
``planner.search`` (context, fleet state, belief, goal), keeps those whose chosen candidate became a
plan segment, and checks that a freshly built :class:`~planner.problem.SegmentProblem` re-evaluates
that candidate to the plan's exact J (so the rebuilt problem *is* the planned one).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import planner.search as search
from gcs.study.montecarlo_same_start import recording_optimise
from planner.problem import SegmentProblem
from planner.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class CapturedProblem:
    """One planned segment's optimisation problem, rebuildable at will."""

    name: str  # e.g. "II-seg2"
    scenario: Scenario
    ctx: Any
    state: Any
    belief: Any
    goal_m: tuple[float, float] | None
    plan_x: np.ndarray  # the candidate the plan chose
    plan_J: float
    plan_n_evaluations: int

    def build(self) -> SegmentProblem:
        """A fresh problem (its own caches and evaluation counter)."""
        return SegmentProblem(self.ctx, self.state, self.belief, goal_m=self.goal_m)


def load(name: str, **acor: Any) -> Scenario:
    d = json.loads((ROOT / "scenarios" / f"{name}.json").read_text())
    d["acor"].update(acor)
    return Scenario.model_validate(d)


def capture(
    scenario: Scenario, label: str, segments: list[int], seed: int = 1, optimizer: str = "acor"
) -> list[CapturedProblem]:
    """Plan ``scenario`` (``optimizer``, ``seed``) and return the problems of the listed segment indices."""
    calls: list[tuple[Any, ...]] = []
    with recording_optimise(calls):
        plan = search.plan_mission(scenario, optimizer, np.random.default_rng(seed), seed=seed)
    out: list[CapturedProblem] = []
    for i in segments:
        seg = plan.segments[i]
        if seg.origin != "optimizer":
            raise RuntimeError(f"{label} segment {i}: origin {seg.origin}, not the optimiser's")
        match = [c for c in calls if c[4] is not None and c[1].t_s == seg.t_start_s and c[4].origin == "optimizer"]
        if not match:
            raise RuntimeError(f"{label} segment {i}: no recorded optimiser call at t={seg.t_start_s}")
        ctx, state, belief, goal, opt = match[-1]
        x = np.asarray(opt.best, dtype=np.float64)
        cp = CapturedProblem(f"{label}-seg{i}", scenario, ctx, state, belief, goal, x, float(seg.J),
                             int(seg.n_evaluations))
        j = float(cp.build().evaluate(x[None, :]).J[0])
        if j != seg.J:
            raise RuntimeError(f"{cp.name}: rebuilt problem gives J={j!r}, the plan has {seg.J!r}")
        out.append(cp)
    return out


def standard_problems() -> list[CapturedProblem]:
    """Scenario II segments 0-4 and scenario I segments 0-1 (seed 1), as in issue 18."""
    return capture(load("scenario-2"), "II", [0, 1, 2, 3, 4]) + capture(load("scenario-1"), "I", [0, 1])


def ring_problems() -> list[CapturedProblem]:
    """Segments 0-2 of instance 0 of ``search_effectiveness.py``'s ring2 family (distance-rings prior,
    r50 ~ 2 km, 30 km area, default ``acor`` settings: K 50, H 20, 30 iterations), seed 1."""
    from search_effectiveness import build_instance

    d = build_instance("ring2", 0)
    d["stop"] = {"mode": "segments", "segments": 3}
    return capture(Scenario.model_validate(d), "ring2", [0, 1, 2])
