"""Same-start comparison of the optimisers for the Monte Carlo study (the paper's Fig. 10).

Why: two missions planned with different optimisers part after segment 0: from segment 1 on
each optimiser starts where its own previous segment ended, with its own belief, so comparing
their convergence there compares different problems.  Here, per seed, the *reference* (the
first optimiser) plans the mission; the fleet state, belief and stall goal of every segment it
planned with its optimiser are recorded, and every optimiser (the reference too, with a fresh
generator) solves that same :class:`~planner.problem.SegmentProblem` once more
(``planner.search._optimise``: optimiser, relaxed retry, fan).  Every curve of one panel of
Fig. 10 is then a solution of the same problem (``benchmarks/optimizer_capture.py`` rebuilds
problems the same way).

Segments are numbered from 0 (as in ``plan.json``, the logs and the run directory's files).
A problem an optimiser solved only relaxed or by the fan (no feasible candidate in its own
run) keeps its curve out of the mean and is counted as ``infeasible`` in the panel; a seed
whose reference plan failed has no problems and is counted as failed.

One generator per (seed, segment, optimiser): ``numpy.random.default_rng([seed, k, j])``
(``j`` the optimiser's position), so the result is the same on any number of Dask workers.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

import planner.search as search
from planner.scenario import Scenario
from planner.search import MissionPlan

__all__ = [
    "SameStartSegment", "convergence_panels", "recording_optimise", "same_start_convergence_figure", "solve_same_start",
]

FloatArray = NDArray[np.float64]
COLOURS = {"acor": "tab:red", "pso": "tab:blue"}
MAX_PANELS = 6


@dataclass(frozen=True)
class SameStartSegment:
    """Segment ``segment`` of seed ``seed``'s reference plan, solved again by every optimiser.

    ``best_J_per_iteration[i]`` and ``origin[i]`` belong to ``optimizers[i]``; ``origin`` is
    ``"optimizer"`` when that optimiser found a feasible candidate itself (``"relaxed"``,
    ``"fan"`` or ``"none"`` otherwise: no comparable curve).
    """

    seed: int
    segment: int
    t_start_s: float
    start_leader_m: tuple[float, float]  # the leader's position at the start: the shared state's witness
    reference: str
    optimizers: tuple[str, ...]
    best_J_per_iteration: tuple[tuple[float, ...], ...]
    final_J: tuple[float, ...]
    origin: tuple[str, ...]

    def curve(self, optimizer: str) -> tuple[float, ...] | None:
        """The optimiser's best ``J`` per iteration on this problem, or ``None`` when not comparable."""
        i = self.optimizers.index(optimizer)
        return self.best_J_per_iteration[i] if self.origin[i] == "optimizer" else None


@contextlib.contextmanager
def recording_optimise(calls: list[tuple[Any, ...]]) -> Iterator[None]:
    """Record every ``planner.search._optimise`` call as ``(ctx, state, belief, goal_m, result)``.

    One plan at a time per process (a study worker runs one task at a time; the benchmarks are
    sequential): the recorder replaces the module attribute while the ``with`` block runs.
    """
    real = search._optimise

    def recording(ctx: Any, state: Any, belief: Any, optimizer: str, rng: Any, goal_m: Any = None,
                  first: bool = False) -> Any:
        out = real(ctx, state, belief, optimizer, rng, goal_m, first=first)
        calls.append((ctx, state, belief, goal_m, out))
        return out

    search._optimise = recording  # type: ignore[assignment]
    try:
        yield
    finally:
        search._optimise = real  # type: ignore[assignment]


def solve_same_start(scenario: Scenario, optimizers: Sequence[str], seed: int
                     ) -> tuple[MissionPlan, tuple[SameStartSegment, ...]]:
    """Plan with ``optimizers[0]`` (seed ``seed``), then solve each of its segment problems with every optimiser.

    Raises what :func:`planner.search.plan_mission` raises (the caller records a failed run).
    """
    ref = optimizers[0]
    calls: list[tuple[Any, ...]] = []
    with recording_optimise(calls):
        plan = search.plan_mission(scenario, ref, np.random.default_rng(seed), seed=seed)
    out: list[SameStartSegment] = []
    for seg in plan.segments:
        # a sweep, relaxed or fan segment: no optimiser problem to share ("grid": the first segment's
        # start grid beat the optimiser, whose problem is the same; each optimiser solves it alone here)
        if seg.origin not in ("optimizer", "grid"):
            continue
        match = [c for c in calls if c[4] is not None and c[1].t_s == seg.t_start_s
                 and c[4].origin in ("optimizer", "grid")]
        if not match:
            continue
        ctx, state, belief, goal, _ = match[-1]
        curves, finals, origins = [], [], []
        for j, opt in enumerate(optimizers):
            res = search._optimise(ctx, state, belief, opt, np.random.default_rng([seed, seg.index, j]), goal)
            if res is None:
                curves.append(())
                finals.append(math.nan)
                origins.append("none")
                continue
            curves.append(tuple(float(v) for v in res.result.best_f_per_iteration))
            finals.append(float(res.result.f))
            origins.append(res.origin)
        lead = (float(state.leader[0]), float(state.leader[1]))
        out.append(SameStartSegment(seed, int(seg.index), float(seg.t_start_s), lead, ref, tuple(optimizers),
                                    tuple(curves), tuple(finals), tuple(origins)))
    return plan, tuple(out)


def convergence_panels(segments: Sequence[SameStartSegment], optimizers: Sequence[str]
                       ) -> list[tuple[int, dict[str, tuple[FloatArray, FloatArray, int, int]]]]:
    """Per segment index: per optimiser mean and std of best ``J`` per iteration, ``n`` and infeasible count.

    Only problems of the same (seed, segment) enter one panel; a shorter curve is padded with its
    last value; ``inf`` entries (no feasible candidate yet) are left out of that iteration's mean.
    """
    panels = []
    for k in sorted({s.segment for s in segments}):
        here = [s for s in segments if s.segment == k]
        per: dict[str, tuple[FloatArray, FloatArray, int, int]] = {}
        for opt in optimizers:
            curves = [np.asarray(c, dtype=np.float64) for s in here if (c := s.curve(opt))]
            bad = sum(1 for s in here if not s.curve(opt))
            if not curves:
                per[opt] = (np.empty(0), np.empty(0), 0, bad)
                continue
            n_it = max(c.size for c in curves)
            stack = np.stack([np.pad(c, (0, n_it - c.size), mode="edge") for c in curves])
            stack[~np.isfinite(stack)] = np.nan
            with warnings.catch_warnings():  # an iteration where no run had a feasible candidate: NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                mean, std = np.nanmean(stack, axis=0), np.nanstd(stack, axis=0)
            per[opt] = (mean, std, len(curves), bad)
        panels.append((k, per))
    return panels


def same_start_convergence_figure(scenario_name: str, segments: Sequence[SameStartSegment],
                                  optimizers: Sequence[str], n_seeds: int, failed_seeds: Sequence[int]) -> Figure:
    """Fig. 10 from shared problems: one panel per segment index (at most six), ``n`` in every panel.

    Shaded: +- one standard deviation over the seeds.  Failed reference plans are named in the
    title; a problem an optimiser solved only relaxed / by the fan is counted in its legend entry.
    """
    panels = convergence_panels(segments, optimizers)[:MAX_PANELS]
    n = max(len(panels), 1)
    ncols = min(n, 3)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.0 * ncols, 4.0 * nrows), squeeze=False, layout="constrained")
    for i in range(nrows * ncols):
        ax = axes[i // ncols][i % ncols]
        if i >= len(panels):
            if panels:
                ax.set_visible(False)
            else:
                ax.text(0.5, 0.5, "no segment problem (every reference plan failed)", ha="center", va="center",
                        transform=ax.transAxes)
            continue
        k, per = panels[i]
        seeds_here = sum(1 for s in segments if s.segment == k)
        for opt in optimizers:
            mean, std, m, bad = per[opt]
            colour = COLOURS.get(opt)
            label = f"{opt.upper()} (n={m}" + (f", {bad} infeasible" if bad else "") + ")"
            if m == 0:
                ax.plot([], [], color=colour, label=label)
                continue
            it = np.arange(mean.size)
            ax.plot(it, mean, color=colour, label=label)
            ax.fill_between(it, mean - std, mean + std, color=colour, alpha=0.15)
        ax.set_title(f"segment {k}: same start state, n={seeds_here} seeds")
        ax.set_xlabel("iteration")
        ax.set_ylabel("mean best J [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, title="+- 1 std shaded", title_fontsize=7)
    fails = f"; reference plan failed for seed{'s' if len(failed_seeds) > 1 else ''} " \
        + ", ".join(str(s) for s in failed_seeds) if failed_seeds else ""
    fig.suptitle(f"{scenario_name}: convergence on the {optimizers[0].upper()} plan's segment problems, "
                 f"{n_seeds} seeds{fails} (segments from 0)")
    return fig
