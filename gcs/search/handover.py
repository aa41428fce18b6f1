"""The sweep hand-over of issue 10 in the closed loop: the loop flies what ``plan_mission`` would.

:func:`planner.search.plan_mission` hands the remaining belief over to a
parallel sweep once MTS segments stop paying (:mod:`planner.handover_rule`,
:mod:`planner.handover`); the benchmark measures that.  The closed loop plans
segment by segment in a worker process that keeps nothing between segments,
so the rule's memory (the rate window since it armed) lives here, next to the
controller, as :class:`~planner.handover_rule.HandoverMemory`: it travels with
each ``Plan`` command and comes back updated in the worker's
:class:`~planner.handover_rule.Planned` answer.

When the answer is a sweep (one segment per leg, ``origin = "sweep"``) the
loop flies it as it flies a fixed pattern (:func:`gcs.search.stall.plan_pattern`):
one segment per plan + upload cycle, in order.  The segments after the first
wait in :attr:`LoopHandover.queue` and are taken without asking the worker
again; a segment never taken (the run ended) never counts.  The memory is
only kept once the controller accepts an answer (a plan dropped at the end of
the run leaves it as it was).  Patterns and scenarios with
``planning.sweep_handover = false`` have no :class:`LoopHandover`.

Examples
--------
>>> from planner.scenario import Scenario, minimal_scenario_dict
>>> sc = Scenario.model_validate(minimal_scenario_dict())
>>> LoopHandover.for_run(sc, "sector") is None
True
>>> h = LoopHandover.for_run(sc, "acor")
>>> h is not None and not h.memory.armed and h.take(0) is None
True
"""

from __future__ import annotations

from dataclasses import dataclass, field

from gcs.search.stall import PATTERNS
from planner.handover_rule import HandoverMemory, Planned
from planner.mission_plan import SegmentStep
from planner.scenario import Scenario

__all__ = ["LoopHandover"]


@dataclass
class LoopHandover:
    """The closed loop's side of the hand-over rule (module docstring)."""

    memory: HandoverMemory = field(default_factory=HandoverMemory)
    queue: list[SegmentStep] = field(default_factory=list)  # the sweep's segments not yet taken, in order

    @classmethod
    def for_run(cls, scenario: Scenario, optimizer: str) -> LoopHandover | None:
        """``None`` for a pattern or when the scenario switches the hand-over off."""
        if optimizer in PATTERNS or not scenario.planning.sweep_handover:
            return None
        return cls()

    def accept(self, planned: Planned) -> SegmentStep | None:
        """Keep the answer's memory; the first segment to fly now (``None``: none), the rest queued."""
        self.memory = planned.memory
        self.queue = list(planned.steps[1:])
        return planned.steps[0] if planned.steps else None

    def take(self, index: int) -> SegmentStep | None:
        """The queued sweep segment ``index`` if it is the next one (``None``: ask the worker)."""
        if self.queue and self.queue[0].segment.index == index:
            return self.queue.pop(0)
        return None

    @property
    def sweeping(self) -> bool:
        """Whether segments of a sweep are still waiting to be flown."""
        return bool(self.queue)
