"""When a mission hands the remaining belief over to a sweep: the rule both planners follow (issue 10).

:class:`planner.handover.SweepHandover` plans and scores sweeps of the
remaining belief and says, for one planned MTS segment, whether to fly the
sweep instead.  Around it there is a rule over the whole mission, which
:func:`planner.search.plan_mission` and the closed loop
(:mod:`gcs.search.worker`, :mod:`gcs.search.handover`) must follow alike,
or what the benchmark measures is not what flies:

* **arming** - the hand-over is considered once more than ``ARM_FRACTION``
  (2 %) of the prior's mass has been searched (:func:`armed`), or at once when
  no feasible segment exists (a dead end); before that the formation is still
  on its way to the mass and a sweep would be planned for nothing;
* **memory** - once armed, the (time, remaining mass) at the end of each MTS
  segment flown since arming or since the last sweep (the rate test's window,
  :meth:`SweepHandover.hand_over`); a sweep restarts it from its own end.

:class:`HandoverRule` holds that rule.  ``plan_mission`` keeps its state in
it (:meth:`HandoverRule.arm`); the closed loop plans each segment in a worker
process that keeps nothing between segments, so there the memory is plain
data (:class:`HandoverMemory`) the loop sends with each request and gets back
updated with the answer (:meth:`HandoverRule.decide`, :class:`Planned`).
Pure: no I/O, deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from planner.belief import BeliefGrid
from planner.handover import SweepHandover
from planner.mission_plan import SegmentStep
from planner.problem import FleetState, MissionContext

ARM_FRACTION = 0.02
"""The sweep hand-over is considered once this share of the prior's mass is searched."""


def armed(belief0: BeliefGrid, belief: BeliefGrid) -> bool:
    """Whether the sweep hand-over is considered yet: the mass has dropped by more than 2 % of the prior.

    Before that the formation is still on its way to the mass (scenario II's
    first segments): no reason to sweep, and nothing to plan a sweep for
    (the hand-over's set-up and gate search cost more than the segments).
    """
    return belief0.mass - belief.mass > ARM_FRACTION * belief0.mass


@dataclass(frozen=True)
class HandoverMemory:
    """What the hand-over remembers between segments (plain, picklable data).

    ``history`` is the (time s, remaining mass) at the start of the rate
    window and at the end of each MTS segment since; empty while not armed.
    """

    history: tuple[tuple[float, float], ...] = ()

    @property
    def armed(self) -> bool:
        return bool(self.history)


@dataclass(frozen=True)
class Planned:
    """The answer for one requested segment: what to fly from there and the memory after it.

    ``steps`` is one MTS segment, or the sweep's segments (``origin = "sweep"``,
    one per leg, each with the belief and fleet state at its end), or empty
    when no feasible segment and no sweep exist.
    """

    steps: tuple[SegmentStep, ...]
    memory: HandoverMemory

    @property
    def swept(self) -> bool:
        """Whether the answer is a sweep (its segments' origin is not the optimiser's)."""
        return bool(self.steps) and self.steps[0].segment.origin in SWEEP_ORIGINS


SWEEP_ORIGINS = frozenset({"sweep", "expanding-square"})
"""``origin`` of a hand-over's segments: the lanes, or the expanding square (``SweepHandover.square``)."""


@dataclass
class HandoverRule:
    """The hand-over rule of one mission (module docstring); ``None`` from :meth:`for_context` when off."""

    ctx: MissionContext
    prior_mass: float
    sweep: SweepHandover | None = None  # plan_mission's, once armed
    _built: list[SweepHandover | None] = field(default_factory=list)  # built once: its gate search is slow

    @classmethod
    def for_context(cls, ctx: MissionContext, prior_mass: float) -> HandoverRule | None:
        """The rule for ``ctx``'s mission; ``None`` when its scenario switches the hand-over off."""
        return cls(ctx, float(prior_mass)) if ctx.scenario.planning.sweep_handover else None

    def _handover(self) -> SweepHandover | None:
        if not self._built:
            h = SweepHandover.for_context(self.ctx)
            if h is not None:
                h.prior_mass = self.prior_mass
            self._built.append(h)
        return self._built[0]

    def _arms(self, belief: BeliefGrid, dead_end: bool) -> bool:
        return dead_end or self.prior_mass - belief.mass > ARM_FRACTION * self.prior_mass

    def arm(self, t_s: float, belief: BeliefGrid, dead_end: bool) -> SweepHandover | None:
        """``plan_mission``'s hand-over: armed once (the rate window starting at ``t_s``), ``None`` before.

        ``None`` too when no lane layout fits the area (never armed then).
        """
        if self.sweep is None and self._arms(belief, dead_end):
            self.sweep = self._handover()
            if self.sweep is not None:
                self.sweep.restart(t_s, belief.mass)
        return self.sweep

    def decide(self, memory: HandoverMemory, state: FleetState, belief: BeliefGrid, step: SegmentStep | None,
               index: int, max_segments: int) -> Planned:
        """The closed loop's step: fly the MTS segment ``step`` (planned blind from ``state``) or a sweep.

        The same rule as ``plan_mission``: arm on the mass searched (or at a
        dead end, ``step`` None), then :meth:`SweepHandover.hand_over` with the
        memory's rate window; a sweep is flown blind (cut at the time cap or
        after ``max_segments`` segments in all, counting from ``index``) and
        restarts the memory at its end, an MTS segment is added to it.  The
        sweep option cached by the previous call is not reused: the loop plans
        from the belief of the reports, not the one the previous call predicted.
        """
        history = memory.history
        h = self._handover()
        if h is not None and not history and self._arms(belief, step is None):
            history = ((float(state.t_s), float(belief.mass)),)
        if h is not None and history:
            h.resume(history)
            option = h.hand_over(state, belief, step)
            if option is not None:
                steps = h.fly_steps(option, state, belief, index, max_segments)
                if steps:
                    end = steps[-1]
                    return Planned(tuple(steps), HandoverMemory(((end.next_state.t_s, end.belief.mass),)))
            if step is not None:
                history = (*history, (float(step.next_state.t_s), float(step.belief.mass)))
        return Planned(() if step is None else (step,), HandoverMemory(history))
