"""The stall detector of issue 10 in the closed loop, and the patterns the loop can fly.

The runner plans in a worker process, but the detector's state must live in
the runner: the worker is stateless between segments (it may be restarted,
and a segment planned but never uploaded must not count).  So
:class:`LoopStall` sits next to :class:`gcs.search.runner.SearchRun`; before each
segment it is asked for a goal (``None`` for an ordinary segment) and tells
whether the detector has just fired (the run then emits a ``stall`` event);
the goal alone travels to the worker, which passes it on as
``plan_segment(..., goal_m=goal)``.  After each planned segment it is fed
the segment's predicted remaining mass (what :func:`planner.search.plan_mission`
feeds its own detector).

Patterns (``lawnmower``, ``expanding-square``, ``sector``) are planned once,
blind (without the hidden target), and flown segment by segment; the stall
detector does not apply to them (their route does not depend on the belief).

Examples
--------
>>> from planner.scenario import Scenario, minimal_scenario_dict
>>> sc = Scenario.model_validate(minimal_scenario_dict())
>>> LoopStall.for_run(sc, "lawnmower", 1000.0) is None
True
>>> LoopStall.for_run(sc, "acor", 1000.0) is not None
True
"""

from __future__ import annotations

from dataclasses import dataclass

from planner.baselines import BASELINES
from planner.belief import BeliefGrid
from planner.scenario import Scenario
from planner.search import MissionPlan
from planner.stall import StallRecovery, stall_recovery_for

PATTERNS: tuple[str, ...] = ("lawnmower", *BASELINES)
"""Optimizer names that are fixed patterns, not receding-horizon optimisers."""


@dataclass
class LoopStall:
    """The closed loop's :class:`planner.stall.StallRecovery` (see the module docstring)."""

    recovery: StallRecovery

    @classmethod
    def for_run(cls, scenario: Scenario, optimizer: str, arrive_m: float) -> LoopStall | None:
        """``None`` for a pattern or when the scenario switches the detector off (``stall_window_segments = 0``)."""
        if optimizer in PATTERNS:
            return None
        rec = stall_recovery_for(scenario, arrive_m)
        return None if rec is None else cls(rec)

    def start(self, prior_mass: float) -> None:
        """Record the prior's mass, once, before the first segment."""
        self.recovery.segment_done(prior_mass)

    def next_goal(
        self, belief: BeliefGrid, leader_xy_m: tuple[float, float]
    ) -> tuple[tuple[float, float] | None, bool]:
        """The goal of the next segment (``None``: ordinary) and whether the detector fired just now.

        ``fired`` is true only for the first segment of a recovery, not for
        the following ones that keep the same goal until it is reached.
        """
        before = self.recovery.goal_m
        goal = self.recovery.goal_for_next_segment(belief, leader_xy_m)
        return goal, goal is not None and before is None

    def segment_done(self, remaining_mass: float) -> None:
        """Record the predicted remaining mass after a planned segment."""
        self.recovery.segment_done(remaining_mass)

    @property
    def window_segments(self) -> int:
        return self.recovery.detector.window_segments

    @property
    def min_drop_fraction(self) -> float:
        return self.recovery.detector.min_drop_fraction


def plan_pattern(scenario: Scenario, optimizer: str, seed: int | None = None) -> MissionPlan:
    """Plan the fixed pattern ``optimizer`` blind (no target, no segment limit) for the closed loop.

    Raises
    ------
    ValueError
        When ``optimizer`` is no pattern, or the pattern cannot even start (see
        :func:`planner.baselines.plan_baseline`).
    """
    blind = scenario.model_copy(update={"target": None, "stop": scenario.stop.model_copy(update={"mode": "segments"})})
    if optimizer == "lawnmower":
        from planner.lawnmower import plan_lawnmower

        return plan_lawnmower(blind)
    if optimizer in BASELINES:
        from planner.baselines import plan_baseline

        return plan_baseline(blind, optimizer, seed=seed)
    raise ValueError(f"optimizer: expected one of {', '.join(PATTERNS)}, got {optimizer!r}")
