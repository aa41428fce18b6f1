"""Algorithm 1 as a receding-horizon loop, and the plan it returns.

Each iteration of :func:`plan_mission` optimises one segment from the current
fleet state (ACO_R or PSO over :class:`~planner.problem.SegmentProblem`),
simulates the winner over its whole length, applies its coverage to the belief
(line 24) and continues from where the formation ends, until ``stop.segments``
segments are planned (``mode = "segments"``), or the hidden target falls inside
a sensor disk, or ``stop.time_cap_s`` is reached.

When a segment has no feasible candidate at all (a dead end the myopic planner
steered into), :func:`plan_mission` backtracks once: the previous segment is
replaced by another feasible candidate of its own optimiser run (best J first,
unlike the one taken; those whose end passes :func:`has_continuation` first)
from whose end the next segment can be optimised.  :func:`plan_segment` alone
(the closed-loop runner's step) does not backtrack.  ``on_segment`` reports a
segment once the next one is found (or the plan ends), so every reported
segment is final.

The plan types live in :mod:`planner.mission_plan`, the fan and the recorder of
feasible candidates in :mod:`planner.candidates`, the rule of the sweep
hand-over (when to arm, its memory) in :mod:`planner.handover_rule`; this
module re-exports the names its callers used to import from here.

Examples
--------
>>> import numpy as np
>>> from planner.scenario import Scenario, minimal_scenario_dict
>>> d = minimal_scenario_dict()
>>> d["stop"] = {"mode": "segments", "segments": 1}
>>> d["acor"] = {"archive_size": 10, "new_solutions": 5, "iterations": 2}
>>> plan = plan_mission(Scenario.model_validate(d), "acor", np.random.default_rng(1))
>>> len(plan.segments), plan.trajectories["leader"].shape[1]
(1, 5)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from planner.belief import BeliefGrid
from planner.candidates import CandidateRecorder, fallback_candidate, has_continuation, start_grid
from planner.formation import initial_follower_state
from planner.handover import SweepHandover
from planner.handover_rule import ARM_FRACTION, HandoverRule, armed
from planner.mission_plan import (
    VEHICLES,
    Detection,
    MissionPlan,
    SegmentPlan,
    SegmentStep,
    assemble_plan,
    concat_trajectories,
    first_detection,
    mission_expected_time_s,
    mission_positions,
)
from planner.optim import MaxIterations, build_algorithm, minimize
from planner.optim.base import Algorithm, NoFeasibleSolution, OptimizeResult
from planner.problem import FleetState, MissionContext, SegmentProblem
from planner.scenario import Scenario
from planner.stall import stall_recovery_for

__all__ = ["ARM_FRACTION", "EXHAUSTED_FRACTION", "MAX_ALTERNATIVES", "MAX_REPLANS", "VEHICLES", "Detection",
           "MissionPlan", "NoFeasibleStart", "SegmentPlan", "SegmentStep", "armed", "assemble_plan",
           "concat_trajectories", "first_detection", "has_continuation", "initial_fleet_state", "make_algorithm",
           "mission_expected_time_s", "mission_positions", "plan_mission", "plan_segment", "segment_tolerances"]

FloatArray = NDArray[np.float64]
MAX_ALTERNATIVES = 8  # other feasible candidates of a segment considered by a backtrack
MAX_REPLANS = 3  # next-segment optimisations a backtrack may spend
EXHAUSTED_FRACTION = 1e-6  # the plan ends when at most this share of the prior is left (no practical chance)


class NoFeasibleStart(ValueError):
    """The start admits no feasible first segment (optimiser, relaxed re-plan and fan all failed).

    A ``ValueError`` because it is a property of the scenario (e.g. a start at
    the area's edge heading out, or a corridor too narrow for the initial
    formation): the caller reports it as bad input, there is no plan to write.
    """


def make_algorithm(name: str, scenario: Scenario, rng: np.random.Generator) -> tuple[Algorithm, int]:
    """The optimiser named ``name`` with the scenario's settings, and its iteration count.

    Budgeted runs (``acor.counting: budget``, ``max_evaluations``, ``acor+``) stop by themselves
    once the budget is spent (:mod:`planner.optim.factory`), so their iteration count never binds.
    """
    return build_algorithm(name, scenario.acor, scenario.pso, rng)


def _rows(t0: float, dt: float, states: FloatArray, speed: FloatArray | float) -> FloatArray:
    n = states.shape[0]
    out = np.empty((n, 5))
    out[:, 0] = t0 + np.arange(n) * dt
    out[:, 1:4] = states[:, :3]
    out[:, 4] = speed
    return out


def plan_mission(
    scenario: Scenario,
    optimizer: str,
    rng: np.random.Generator,
    seed: int | None = None,
    on_segment: Callable[[SegmentPlan], None] | None = None,
) -> MissionPlan:
    """Plan a whole mission with Algorithm 1 (see module docstring)."""
    ctx = MissionContext.from_scenario(scenario)
    belief0 = BeliefGrid.from_scenario(scenario)
    belief = belief0
    state = initial_fleet_state(ctx, scenario)
    target = (scenario.target.x_m, scenario.target.y_m) if scenario.target else None
    stop = scenario.stop
    max_segments = stop.segments if stop.mode == "segments" else 100000
    segments: list[SegmentPlan] = []
    detection: Detection | None = None
    stop_reason = ""
    last: _Choice | None = None  # how the latest segment was chosen (for one backtrack)
    backtracked: set[int] = set()
    emitted = 0
    stall = stall_recovery_for(scenario, ctx.waypoint_max_m)
    if stall is not None:
        stall.segment_done(belief0.mass)
    rule = HandoverRule.for_context(ctx, belief0.mass)  # planner.handover_rule: when to sweep instead
    handover: SweepHandover | None = None  # built once armed
    while len(segments) < max_segments and state.t_s < stop.time_cap_s:
        if belief.mass <= EXHAUSTED_FRACTION * belief0.mass:
            stop_reason = "belief exhausted (less than 1e-6 of the prior left unsearched)"
            break
        index = len(segments)
        goal = None
        if stall is not None:
            goal = stall.goal_for_next_segment(belief, (float(state.leader[0]), float(state.leader[1])))
        opt = _optimise(ctx, state, belief, optimizer, rng, goal, first=index == 0)
        if rule is not None:
            handover = rule.arm(state.t_s, belief, opt is None)
        if handover is not None:
            blind = None if opt is None else _make_step(ctx, state, belief, opt, opt.best, index, None,
                                                        stop.time_cap_s)
            sweep = handover.hand_over(state, belief, blind)
            if sweep is not None:  # planner.handover: sweep the remaining belief instead
                flown, belief, detection, state = handover.fly(sweep, state, belief, index, target, max_segments)
                if flown:
                    segments.extend(flown)
                    handover.restart(state.t_s, belief.mass)
                    if stall is not None:
                        stall.segment_done(belief.mass)
                    last = None
                    while on_segment is not None and emitted < len(segments) - 1:
                        on_segment(segments[emitted])
                        emitted += 1
                    if detection is not None:
                        break
                    continue
        if opt is None and last is not None and index not in backtracked:
            # dead end: re-choose the previous segment among its optimiser's other feasible candidates
            backtracked.add(index)
            redo = _backtrack(ctx, last, optimizer, rng, target, stop.time_cap_s)
            if redo is not None:
                alt, opt, last = redo
                segments[-1] = replace(alt.segment, backtrack=True)
                belief, detection, state = alt.belief, alt.detection, alt.next_state
                if stall is not None and stall.detector.history:
                    stall.detector.history[-1] = belief.mass
                if handover is not None and len(handover.history) > 1:
                    handover.history[-1] = (state.t_s, belief.mass)
                if detection is not None:
                    break
        if opt is None:
            if not segments:
                raise NoFeasibleStart(_no_start_message(scenario))
            stop_reason = f"no feasible segment from t={state.t_s:.0f} s"
            break
        step = _make_step(ctx, state, belief, opt, opt.best, index, target, stop.time_cap_s)
        last = _Choice(state, belief, opt, opt.best, index)
        seg, belief, detection, state = step.segment, step.belief, step.detection, step.next_state
        segments.append(seg)
        if handover is not None:
            handover.segment_accepted(state.t_s, belief.mass)
        if stall is not None:
            stall.segment_done(belief.mass)
        # a segment is reported once the next one is found (a backtrack may still replace it)
        while on_segment is not None and emitted < len(segments) - 1:
            on_segment(segments[emitted])
            emitted += 1
        if detection is not None or len(seg.trajectories["leader"]) <= 1:
            break
    while on_segment is not None and emitted < len(segments):
        on_segment(segments[emitted])
        emitted += 1
    if not stop_reason:
        if detection is not None:
            stop_reason = "target detected"
        elif len(segments) >= max_segments:
            stop_reason = f"{max_segments} segments planned"
        else:
            stop_reason = "time cap reached"
    return assemble_plan(scenario, optimizer, seed, ctx, belief0, belief, segments, detection, stop_reason)


def _no_start_message(scenario: Scenario) -> str:
    """One line naming why no plan exists (what :class:`NoFeasibleStart` carries)."""
    st, a = scenario.start, scenario.area
    edge = min(st.x_m, a.width_m - st.x_m, st.y_m, a.height_m - st.y_m)
    return (
        f"start: no feasible first segment from ({st.x_m:g}, {st.y_m:g}) m heading {st.heading_deg:g} deg "
        f"at azimuth {scenario.formation.initial_azimuth_deg:g} deg ({edge:.0f} m from the area's edge): "
        "every candidate, the relaxed re-plan and the fan leave the area, hit an obstacle or break the "
        "formation; move the start inwards or turn its heading"
    )


@dataclass(frozen=True)
class _Choice:
    """A planned segment's start, its optimiser run and the candidate taken (kept for a backtrack)."""

    state: FleetState
    belief: BeliefGrid
    opt: _Optimised
    x: FloatArray
    index: int


def _backtrack(
    ctx: MissionContext,
    last: _Choice,
    optimizer: str,
    rng: np.random.Generator,
    target: tuple[float, float] | None,
    time_cap_s: float,
) -> tuple[SegmentStep, _Optimised | None, _Choice] | None:
    """Replace the latest segment by another feasible candidate of its optimiser run.

    The alternatives (:meth:`CandidateRecorder.alternatives`, by increasing J) are
    flown; those whose end state passes :func:`has_continuation` are tried
    first, and one is accepted when the next segment can be optimised from its
    end (or it detects the target).  At most ``MAX_REPLANS`` next-segment
    optimisations are spent.  Returns the new step, the next segment's
    optimiser run (``None`` after a detection) and the new choice.
    """
    alts = last.opt.recorder.alternatives(last.x, MAX_ALTERNATIVES)
    steps = [_make_step(ctx, last.state, last.belief, last.opt, a, last.index, target, time_cap_s) for a in alts]
    for k, st in enumerate(steps):
        if st.detection is not None:
            return st, None, replace(last, x=alts[k])
    ok = [has_continuation(ctx, st.next_state, st.belief) for st in steps]
    order = [k for k in range(len(steps)) if ok[k]] + [k for k in range(len(steps)) if not ok[k]]
    for k in order[:MAX_REPLANS]:
        st = steps[k]
        opt = _optimise(ctx, st.next_state, st.belief, optimizer, rng)
        if opt is not None:
            return st, opt, replace(last, x=alts[k])
    return None


def initial_fleet_state(ctx: MissionContext, scenario: Scenario) -> FleetState:
    """The formation at the scenario's start: followers in their slots at the initial azimuth."""
    st = scenario.start
    lead0 = np.array([st.x_m, st.y_m, math.radians(st.heading_deg)])
    psi0 = scenario.formation.initial_azimuth_deg
    return FleetState(
        0.0, lead0, initial_follower_state(lead0, ctx.follower, math.radians(psi0), ctx.speed_m_s), psi0
    )


@dataclass(frozen=True)
class _Optimised:
    """The optimiser's answer for one segment and every feasible candidate it met."""

    problem: SegmentProblem
    result: OptimizeResult
    recorder: CandidateRecorder
    origin: str = "optimizer"  # or "relaxed" / "fan" / "grid": which stage of _optimise found it
    grid_x: FloatArray | None = None  # the start grid's best, when it beat the optimiser's (origin "grid")
    extra_evaluations: int = 0  # candidates evaluated besides the optimiser's (the start grid)

    @property
    def best(self) -> FloatArray:
        if self.grid_x is not None:
            return self.grid_x
        return np.asarray(self.problem.repair(self.result.x[None, :])[0], dtype=np.float64)


def _optimise(
    ctx: MissionContext, state: FleetState, belief: BeliefGrid, optimizer: str, rng: np.random.Generator,
    goal_m: tuple[float, float] | None = None, first: bool = False,
) -> _Optimised | None:
    """Lines 2-23 of Algorithm 1: the optimiser, then the relaxed problem, then the fan; or ``None``.

    With ``goal_m`` (stall recovery) the tail is the distance to that point.
    With ``first`` (the mission's first segment) the deterministic start grid
    (:func:`planner.candidates.start_grid`) is evaluated with the same J after
    the optimiser, and its best is taken when its J is lower (origin "grid");
    its evaluations are counted in the segment's.  Not with relaxed tolerances,
    and not when the optimiser runs on an evaluation budget (``acor+``,
    ``acor.counting = "budget"``, ``max_evaluations``): a budget bounds the
    segment's whole work.
    """
    scenario = ctx.scenario
    problem = SegmentProblem(ctx, state, belief, goal_m=goal_m)
    rec = CandidateRecorder(problem)
    algo, iters = make_algorithm(optimizer, scenario, rng)
    origin = "optimizer"
    try:
        res = minimize(rec, algo, MaxIterations(iters))
    except NoFeasibleSolution:
        problem = SegmentProblem(ctx, state, belief, relaxed=True, geodesic=problem.geodesic, goal_m=goal_m)
        rec = CandidateRecorder(problem)
        algo, iters = make_algorithm(optimizer, scenario, rng)
        origin = "relaxed"
        try:
            res = minimize(rec, algo, MaxIterations(iters))
        except NoFeasibleSolution:
            best = fallback_candidate(problem)
            if best is None:
                return None
            res = OptimizeResult(best[0], best[1], (best[1],), (np.array([best[1]]),), 0, best[2])
            origin = "fan"
    if first and origin == "optimizer" and scenario.planning.start_grid and not _budgeted(optimizer, scenario):
        xg = start_grid(problem)
        fg = rec.evaluate(xg).F
        i = int(np.argmin(fg))
        if np.isfinite(fg[i]) and fg[i] < res.f:
            return _Optimised(problem, res, rec, "grid", xg[i].copy(), int(xg.shape[0]))
        return _Optimised(problem, res, rec, origin, None, int(xg.shape[0]))
    return _Optimised(problem, res, rec, origin)


def _budgeted(optimizer: str, scenario: Scenario) -> bool:
    """Whether ``optimizer`` runs on an evaluation budget per segment (then nothing else is evaluated)."""
    a, p = scenario.acor, scenario.pso
    if optimizer == "acor":
        return a.counting == "budget" or a.max_evaluations is not None
    if optimizer == "pso":
        return p.max_evaluations is not None
    return optimizer == "acor+"


def plan_segment(
    ctx: MissionContext,
    state: FleetState,
    belief: BeliefGrid,
    optimizer: str,
    rng: np.random.Generator,
    index: int,
    target: tuple[float, float] | None = None,
    time_cap_s: float = math.inf,
    require_continuation: bool = False,
    goal_m: tuple[float, float] | None = None,
) -> SegmentStep | None:
    """Lines 2-24 of Algorithm 1 for one segment; ``None`` when no feasible segment exists.

    The optimiser runs on ``SegmentProblem(ctx, state, belief)``; without any
    feasible candidate it retries once on the relaxed problem, then takes the
    best feasible member of a deterministic fan.  The winner is simulated over
    its whole length, cut at ``time_cap_s`` or at the first detection of
    ``target``, and its coverage applied to ``belief``.

    With ``require_continuation`` (the closed-loop runner, which cannot
    backtrack over segments already uploaded) a winner whose end state has no
    feasible continuation (:func:`has_continuation`) is replaced by the best of
    the optimiser's other feasible candidates that has one (at most
    ``MAX_ALTERNATIVES`` are tried, by increasing J); if none has, the winner
    is kept.

    ``goal_m`` plans a stall recovery toward that point (see
    :class:`planner.stall.StallDetector` and :func:`planner.stall.heaviest_cluster`).
    """
    opt = _optimise(ctx, state, belief, optimizer, rng, goal_m, first=index == 0)
    if opt is None:
        return None
    step = _make_step(ctx, state, belief, opt, opt.best, index, target, time_cap_s)
    if not require_continuation or step.detection is not None or len(step.segment.trajectories["leader"]) <= 1 \
            or has_continuation(ctx, step.next_state, step.belief):
        return step
    for alt in opt.recorder.alternatives(opt.best, MAX_ALTERNATIVES):
        other = _make_step(ctx, state, belief, opt, alt, index, target, time_cap_s)
        if other.detection is not None or has_continuation(ctx, other.next_state, other.belief):
            return other
    return step


def _make_step(
    ctx: MissionContext,
    state: FleetState,
    belief: BeliefGrid,
    opt: _Optimised,
    x_chosen: FloatArray,
    index: int,
    target: tuple[float, float] | None,
    time_cap_s: float,
) -> SegmentStep:
    """Line 24 of Algorithm 1 for candidate ``x_chosen``: fly it, cut it, update the belief."""
    problem, res = opt.problem, opt.result
    x = x_chosen[None, :]
    tr = problem.simulate(x, full_length=True)
    ev = problem.evaluate(x)
    n = int(tr.count[0])
    trajs = {
        "leader": _rows(state.t_s, ctx.dt_s, tr.leader[0, :n], ctx.speed_m_s),
        "follower_1": _rows(state.t_s, ctx.dt_s, tr.followers[0, 0, :n], tr.followers[0, 0, :n, 3]),
        "follower_2": _rows(state.t_s, ctx.dt_s, tr.followers[0, 1, :n], tr.followers[0, 1, :n, 3]),
    }
    over = np.flatnonzero(trajs["leader"][:, 0] > time_cap_s)
    if over.size:
        n = max(int(over[0]), 1)
        trajs = {k: v[:n] for k, v in trajs.items()}
    detection: Detection | None = None
    if target is not None:
        hit = first_detection(trajs, target, ctx.sensor_radius_m)
        if hit is not None:
            n = hit[0] + 1
            trajs = {k: v[:n] for k, v in trajs.items()}
            row = trajs[hit[1]][-1]
            detection = Detection(float(row[0]), hit[1], (float(row[1]), float(row[2])))
    positions = np.concatenate([v[:, 1:3] for v in trajs.values()])
    belief = belief.observe(positions, ctx.sensor_radius_m)
    seg = SegmentPlan(
        index=index,
        t_start_s=state.t_s,
        t_end_s=float(trajs["leader"][-1, 0]),
        waypoint_m=(float(tr.paths.goal[0, 0]), float(tr.paths.goal[0, 1])),
        final_heading_rad=float(math.remainder(float(tr.paths.goal[0, 2]), 2 * math.pi)),
        azimuth_deg=float(x[0, 3]),
        J=float(ev.J[0]),
        ET=float(ev.ET[0]),
        CB=float(ev.CB[0]),
        tail=float(ev.tail[0]),
        best_J_per_iteration=res.best_f_per_iteration,
        J_per_iteration=res.f_per_iteration,
        iterations_used=res.iterations,
        converged_iteration=res.converged_iteration(),
        n_evaluations=res.n_evaluations + opt.extra_evaluations,
        trajectories=trajs,
        remaining_mass_end=belief.mass,
        origin=opt.origin,
        stall_recovery_goal_m=problem.goal_m,
        tolerances=segment_tolerances(problem),
    )
    last = n - 1
    fol = np.stack([tr.followers[0, 0, last], tr.followers[0, 1, last]])
    nxt = FleetState(
        float(trajs["leader"][-1, 0]),
        tr.leader[0, last].copy(),
        fol,
        float(np.degrees(tr.azimuth_rad[0, last])),
    )
    return SegmentStep(seg, belief, detection, nxt)


def segment_tolerances(problem: SegmentProblem) -> dict[str, float]:
    """The formation tolerances and shortest waypoint a segment was planned with (wider when relaxed)."""
    c = problem.ctx
    return {"azimuth_deg": c.azimuth_tolerance_deg, "distance_m": c.distance_tolerance_m,
            "waypoint_min_m": c.waypoint_min_m}
