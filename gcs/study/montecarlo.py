"""Monte Carlo comparison of the optimisers (the paper's Figs. 9 and 10).

:func:`run_montecarlo` plans the same scenario ``runs`` times per optimiser,
run ``r`` with seed ``base_seed + r`` (``numpy.random.default_rng(seed)``),
so ACO_R and PSO see the same seeds.  Per run it records the mean segment
cost ``J`` (Fig. 9), the best ``J`` per iteration of every segment (Fig. 10),
the mission's expected detection time, the detection time and the wall time.

Same start states (Fig. 10, reach iterations)
---------------------------------------------
Missions planned with different optimisers part after segment 0, so Fig. 10 and the reach
table are computed on shared problems (:mod:`gcs.study.montecarlo_same_start`): per seed the
first optimiser's plan is the reference, and every optimiser solves each of its segment
problems (its start state, belief and goal) once more.  For every pair ``(a, b)``, seed and
segment, :class:`ReachIteration` gives the first iteration at which ``a``'s best ``J`` is
``<=`` ``b``'s *final* best ``J`` on that same problem (``None`` if it never gets there).
The reference's mission task does this too: still one Dask task per optimiser x seed, so the
result is the same on any number of workers.  Segments are numbered from 0 everywhere.

A run for which the planner finds no feasible first segment (an empty plan)
or raises ``RuntimeError`` is kept with ``error`` set and NaN numbers, does
not stop the study, and is marked in both figures.

:func:`write_montecarlo_outputs` writes ``montecarlo.json``, the tidy table ``montecarlo.csv`` and
``montecarlo.parquet`` (one row per optimiser x seed),
``montecarlo_meanJ.png`` and ``montecarlo_convergence.png`` atomically.

Examples
--------
>>> from planner.scenario import Scenario, minimal_scenario_dict
>>> d = minimal_scenario_dict()
>>> d["stop"] = {"mode": "segments", "segments": 1}
>>> d["acor"] = {"archive_size": 6, "new_solutions": 3, "iterations": 2}
>>> d["pso"] = {"swarm_size": 30, "iterations": 2}
>>> res = run_montecarlo(Scenario.model_validate(d), 1, ["acor", "pso"], progress=False)
>>> [(r.optimizer, r.seed) for r in res.runs]
[('acor', 0), ('pso', 0)]
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from gcs.files.atomic import atomic_write_text
from gcs.study.figures import save_figure  # also selects the Agg backend
from gcs.study.montecarlo_same_start import SameStartSegment, same_start_convergence_figure, solve_same_start
from gcs.study.runner import StudyOutcome, StudySettings, StudyTask, run_study
from gcs.study.tidy import write_tidy
from gcs.study.warm import warm_planner_kernels
from planner.optim import NAMES
from planner.scenario import Scenario
from planner.search import MissionPlan, plan_mission

__all__ = [
    "CSV_COLUMNS",
    "OPTIMIZERS",
    "MonteCarloResult",
    "MonteCarloRun",
    "ReachIteration",
    "convergence_figure",
    "meanj_figure",
    "montecarlo_json",
    "montecarlo_rows",
    "reach_iteration",
    "run_montecarlo",
    "write_montecarlo_outputs",
]

FloatArray = NDArray[np.float64]

OPTIMIZERS = NAMES  # planner.optim's one list of optimiser names
CSV_COLUMNS = ("scenario", "optimizer", "seed", "mean_J", "mission_et_s", "detection_t_s", "segments",
               "n_evaluations", "wall_s", "stop_reason", "error")
_REACH_REL_TOL = 1e-9
_MAX_CONVERGENCE_PANELS = 6
_COLOURS = {"acor": "tab:red", "pso": "tab:blue", "acor+": "tab:green"}


@dataclass(frozen=True)
class MonteCarloRun:
    """One planned mission of the study.

    ``best_J_per_iteration[k]`` is segment ``k``'s best ``J`` after each
    iteration (iteration 0 = initial archive or swarm).  ``stop_reason`` is
    the planner's (``MissionPlan.stop_reason``).  Numbers are NaN and
    ``error`` holds the message when planning failed or no segment at all was
    feasible.
    """

    optimizer: str
    seed: int
    mean_J: float
    segment_J: tuple[float, ...]
    best_J_per_iteration: tuple[tuple[float, ...], ...]
    converged_iteration: tuple[int, ...]
    n_evaluations: int
    mission_et_s: float
    detection_t_s: float | None
    duration_s: float
    wall_s: float
    stop_reason: str = ""
    error: str | None = None

    @property
    def segments(self) -> int:
        """Number of planned segments."""
        return len(self.segment_J)

    @property
    def ok(self) -> bool:
        """True when the mission was planned."""
        return self.error is None


@dataclass(frozen=True)
class ReachIteration:
    """First iteration at which ``optimizer`` reaches ``reference``'s final best ``J``."""

    seed: int
    segment: int
    optimizer: str
    reference: str
    reference_final_J: float
    final_J: float
    iteration: int | None
    same_start_state: bool


@dataclass(frozen=True)
class MonteCarloResult:
    """All runs of a Monte Carlo study and the reach-iteration comparison."""

    scenario_name: str
    optimizers: tuple[str, ...]
    base_seed: int
    n_runs: int
    runs: tuple[MonteCarloRun, ...]
    reach: tuple[ReachIteration, ...]
    same_start: tuple[SameStartSegment, ...] = ()

    def runs_for(self, optimizer: str) -> tuple[MonteCarloRun, ...]:
        """The runs of one optimiser, in seed order."""
        return tuple(r for r in self.runs if r.optimizer == optimizer)

    def mean_convergence(self, optimizer: str) -> list[tuple[FloatArray, FloatArray, int]]:
        """Per segment index: mean and std of best ``J`` per iteration over the runs, and the run count.

        Runs that did not plan that segment are left out; a shorter history is
        padded with its last value (the best so far does not change).  An
        iteration where a run had no feasible candidate yet (best ``J`` is
        ``inf``, possible for PSO) is left out of that iteration's mean; an
        iteration where no run had one is NaN.
        """
        runs = [r for r in self.runs_for(optimizer) if r.ok]
        n_seg = max((len(r.best_J_per_iteration) for r in runs), default=0)
        out: list[tuple[FloatArray, FloatArray, int]] = []
        for k in range(n_seg):
            curves = [np.asarray(r.best_J_per_iteration[k], dtype=np.float64)
                      for r in runs if k < len(r.best_J_per_iteration) and r.best_J_per_iteration[k]]
            if not curves:
                out.append((np.empty(0), np.empty(0), 0))
                continue
            n_it = max(c.size for c in curves)
            stack = np.stack([np.pad(c, (0, n_it - c.size), mode="edge") for c in curves])
            stack[~np.isfinite(stack)] = np.nan
            finite = np.isfinite(stack)
            n_ok = finite.sum(axis=0)
            total = np.where(finite, stack, 0.0).sum(axis=0)
            mean = np.where(n_ok > 0, total / np.maximum(n_ok, 1), np.nan)
            dev = np.where(finite, stack - mean[None, :], 0.0)
            std = np.where(n_ok > 0, np.sqrt((dev * dev).sum(axis=0) / np.maximum(n_ok, 1)), np.nan)
            out.append((mean, std, len(curves)))
        return out

    def summary(self) -> dict[str, Any]:
        """Per-optimiser statistics and reach-iteration statistics (plain JSON-able data)."""
        per: dict[str, Any] = {}
        for opt in self.optimizers:
            runs = self.runs_for(opt)
            ok = [r for r in runs if r.ok]
            mj = np.array([r.mean_J for r in ok])
            et = np.array([r.mission_et_s for r in ok])
            det = np.array([r.detection_t_s for r in ok if r.detection_t_s is not None])
            wall = np.array([r.wall_s for r in runs])
            per[opt] = {
                "runs": len(runs),
                "failed": len(runs) - len(ok),
                "mean_J": _stats(mj),
                "mission_et_s": _stats(et),
                "detections": int(det.size),
                "detection_t_s": _stats(det),
                "wall_s": _stats(wall),
            }
        reach: dict[str, Any] = {}
        for a in self.optimizers:
            for b in self.optimizers:
                if a == b:
                    continue
                for scope, rows in (
                    ("segment_0", [x for x in self.reach if x.optimizer == a and x.reference == b
                                   and x.segment == 0]),
                    ("all_segments", [x for x in self.reach if x.optimizer == a and x.reference == b]),
                ):
                    its = np.array([x.iteration for x in rows if x.iteration is not None], dtype=np.float64)
                    reach[f"{a}_reaches_{b}/{scope}"] = {
                        "comparisons": len(rows),
                        "reached": int(its.size),
                        "iteration": _stats(its),
                    }
        return {"optimizers": per, "reach": reach}


def _stats(x: FloatArray) -> dict[str, float | None]:
    if x.size == 0:
        return {"mean": None, "std": None, "median": None, "min": None, "max": None}
    return {
        "mean": float(np.mean(x)), "std": float(np.std(x)), "median": float(np.median(x)),
        "min": float(np.min(x)), "max": float(np.max(x)),
    }


def reach_iteration(best_J_per_iteration: Sequence[float], target_J: float) -> int | None:
    """First iteration whose best ``J`` is ``<= target_J`` (relative tolerance 1e-9), else ``None``.

    Examples
    --------
    >>> reach_iteration([5.0, 4.0, 3.0, 3.0], 4.0), reach_iteration([5.0, 4.5], 4.0)
    (1, None)
    """
    h = np.asarray(best_J_per_iteration, dtype=np.float64)
    if h.size == 0 or not math.isfinite(target_J):
        return None
    hit = np.flatnonzero(h <= target_J + _REACH_REL_TOL * max(abs(target_J), 1e-12))
    return int(hit[0]) if hit.size else None


def _run_from_plan(plan: MissionPlan, optimizer: str, seed: int, wall_s: float) -> MonteCarloRun:
    seg_j = tuple(float(s.J) for s in plan.segments)
    return MonteCarloRun(
        optimizer=optimizer,
        seed=seed,
        mean_J=float(np.mean(seg_j)) if seg_j else math.nan,
        segment_J=seg_j,
        best_J_per_iteration=tuple(tuple(float(v) for v in s.best_J_per_iteration) for s in plan.segments),
        converged_iteration=tuple(int(s.converged_iteration) for s in plan.segments),
        n_evaluations=int(sum(s.n_evaluations for s in plan.segments)),
        mission_et_s=float(plan.mission_et_s) if plan.segments else math.nan,
        detection_t_s=None if plan.detection is None else float(plan.detection.t_s),
        duration_s=float(plan.duration_s) if plan.segments else math.nan,
        wall_s=wall_s,
        stop_reason=plan.stop_reason,
        error=None if plan.segments else (plan.stop_reason or "no segment planned"),
    )


def _plan_reference(scenario: Scenario, optimizers: tuple[str, ...], seed: int
                    ) -> tuple[MonteCarloRun, tuple[SameStartSegment, ...]]:
    """The reference optimiser's study task: its mission, then every optimiser on its segment problems."""
    t0 = time.perf_counter()
    try:
        plan, same = solve_same_start(scenario, optimizers, seed)
    except RuntimeError as exc:
        return _failed_run(optimizers[0], seed, time.perf_counter() - t0, str(exc)), ()
    return _run_from_plan(plan, optimizers[0], seed, time.perf_counter() - t0), same


def _plan_run(scenario: Scenario, optimizer: str, seed: int) -> MonteCarloRun:
    """One study task: plan ``scenario`` with ``optimizer`` and ``seed`` (a worker runs this)."""
    t0 = time.perf_counter()
    try:
        plan = plan_mission(scenario, optimizer, np.random.default_rng(seed), seed=seed)
    except RuntimeError as exc:  # no feasible candidate for some segment
        return _failed_run(optimizer, seed, time.perf_counter() - t0, str(exc))
    return _run_from_plan(plan, optimizer, seed, time.perf_counter() - t0)


def _failed_run(optimizer: str, seed: int, wall_s: float, error: str) -> MonteCarloRun:
    return MonteCarloRun(
        optimizer=optimizer, seed=seed, mean_J=math.nan, segment_J=(), best_J_per_iteration=(),
        converged_iteration=(), n_evaluations=0, mission_et_s=math.nan, detection_t_s=None,
        duration_s=math.nan, wall_s=wall_s, stop_reason="error", error=error,
    )


def _reach_table(same: Sequence[SameStartSegment], optimizers: Sequence[str]) -> tuple[ReachIteration, ...]:
    """Reach iterations on the shared problems (seed, segment order): every pair of optimisers."""
    out: list[ReachIteration] = []
    for p in same:
        for a in optimizers:
            for b in optimizers:
                ha, hb = p.curve(a), p.curve(b)
                if a == b or not ha or not hb:
                    continue
                out.append(ReachIteration(seed=p.seed, segment=p.segment, optimizer=a, reference=b,
                                          reference_final_J=hb[-1], final_J=ha[-1],
                                          iteration=reach_iteration(ha, hb[-1]), same_start_state=True))
    return tuple(out)


def run_montecarlo(
    scenario: Scenario,
    runs: int,
    optimizers: list[str],
    base_seed: int = 0,
    progress: bool = True,
    settings: StudySettings | None = None,
) -> MonteCarloResult:
    """Plan ``scenario`` ``runs`` times with each optimiser (seeds ``base_seed + r``).

    Parameters
    ----------
    scenario : Scenario
        The scenario; its optimiser settings and stop condition are used as they are.
    runs : int
        Runs per optimiser, ``>= 1``.
    optimizers : list of str
        Distinct names out of :data:`planner.optim.NAMES` (``"acor"``, ``"pso"``, ``"acor+"``).
    base_seed : int
        Seed of run 0, ``>= 0``.
    progress : bool
        Show a tqdm progress bar on stderr.
    settings : StudySettings, optional
        Where the plans run (:mod:`gcs.study.runner`): local Dask workers or a
        scheduler's cluster; ``None`` plans them one after another in this
        process.  The runs are the same whichever is used (only ``wall_s``
        differs); a plan that raises is kept as a failed run naming its seed.

    Returns
    -------
    MonteCarloResult
        Runs ordered by optimiser (as given), then seed.

    Raises
    ------
    ValueError
        If ``runs``, ``optimizers`` or ``base_seed`` is invalid.
    """
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs: expected an integer >= 1, got {runs!r}")
    if isinstance(base_seed, bool) or not isinstance(base_seed, int) or base_seed < 0:
        raise ValueError(f"base_seed: expected an integer >= 0, got {base_seed!r}")
    opts = list(optimizers)
    if not opts or any(o not in OPTIMIZERS for o in opts) or len(set(opts)) != len(opts):
        raise ValueError(f"optimizers: expected distinct names out of {list(OPTIMIZERS)}, got {optimizers!r}")
    tasks = montecarlo_tasks(scenario, runs, opts, base_seed)
    study = settings if settings is not None else StudySettings(workers=0)
    study = replace(study, progress=progress, desc=f"monte carlo {scenario.name}")
    outcome = run_study(tasks, study, warmup=warm_planner_kernels)
    return montecarlo_result(scenario, runs, opts, base_seed, tasks, outcome)


def montecarlo_tasks(scenario: Scenario, runs: int, optimizers: Sequence[str], base_seed: int) -> list[StudyTask]:
    """The study's tasks: one plan per optimiser x seed (key ``"{optimizer}-{seed}"``).

    The first optimiser's task also solves its segment problems with every optimiser (same starts).
    """
    opts = tuple(optimizers)
    return [StudyTask(f"{opt}-{base_seed + r}", _plan_reference if i == 0 else _plan_run,
                      (scenario, opts, base_seed + r) if i == 0 else (scenario, opt, base_seed + r),
                      case={"scenario": scenario.name, "optimizer": opt}, seed=base_seed + r)
            for i, opt in enumerate(opts) for r in range(runs)]


def montecarlo_result(scenario: Scenario, runs: int, optimizers: Sequence[str], base_seed: int,
                      tasks: Sequence[StudyTask], outcome: StudyOutcome) -> MonteCarloResult:
    """Assemble the result of :func:`montecarlo_tasks` run by :func:`~gcs.study.runner.run_study`."""
    opts = list(optimizers)
    failed = {f.key: f for f in outcome.failures}
    results: list[MonteCarloRun] = []
    same: list[SameStartSegment] = []
    for t in tasks:
        if t.key in failed:
            results.append(_failed_run(str(t.case["optimizer"]), int(t.seed or 0), math.nan, failed[t.key].line()))
            continue
        got = outcome.results[t.key]
        if isinstance(got, tuple):  # the reference's task: (its run, the shared problems)
            results.append(got[0])
            same.extend(got[1])
        else:
            results.append(got)
    same.sort(key=lambda p: (p.seed, p.segment))
    return MonteCarloResult(scenario_name=scenario.name, optimizers=tuple(opts), base_seed=base_seed, n_runs=runs,
                            runs=tuple(results), reach=_reach_table(same, opts), same_start=tuple(same))


# -- outputs -------------------------------------------------------------------------


def _jsonable(obj: Any) -> Any:
    """NaN and inf become ``None`` (strict JSON), tuples become lists."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    return obj


def montecarlo_json(result: MonteCarloResult) -> str:
    """The whole result as JSON text (NaN written as ``null``)."""
    runs = []
    for r in result.runs:
        d = asdict(r)
        d["segments"] = r.segments
        runs.append(d)
    doc = {
        "scenario": result.scenario_name,
        "optimizers": list(result.optimizers),
        "base_seed": result.base_seed,
        "runs_per_optimizer": result.n_runs,
        "summary": result.summary(),
        "runs": runs,
        "reach": [asdict(x) for x in result.reach],
        "same_start": [asdict(x) for x in result.same_start],
    }
    return json.dumps(_jsonable(doc), indent=1, allow_nan=False) + "\n"


def montecarlo_rows(result: MonteCarloResult) -> list[dict[str, Any]]:
    """The tidy table: one row per optimiser x seed with :data:`CSV_COLUMNS` (NaN/none = ``None``)."""
    def num(x: float | None) -> float | None:
        return None if x is None or not math.isfinite(x) else float(x)

    return [{"scenario": result.scenario_name, "optimizer": r.optimizer, "seed": r.seed, "mean_J": num(r.mean_J),
             "mission_et_s": num(r.mission_et_s), "detection_t_s": num(r.detection_t_s), "segments": r.segments,
             "n_evaluations": r.n_evaluations, "wall_s": num(r.wall_s), "stop_reason": r.stop_reason,
             "error": r.error or ""} for r in result.runs]


def meanj_figure(result: MonteCarloResult) -> Figure:
    """Box plot of the mean segment ``J`` per run, one box per optimiser (Fig. 9)."""
    fig, ax = plt.subplots(figsize=(6.5, 5), layout="constrained")
    data = [np.array([r.mean_J for r in result.runs_for(o) if r.ok]) for o in result.optimizers]
    bad = [sum(not r.ok for r in result.runs_for(o)) for o in result.optimizers]
    ax.boxplot([d if d.size else [np.nan] for d in data])
    ax.set_xticks(range(1, len(data) + 1), [f"{o.upper()}\nn={d.size}" + (f", {f} failed" if f else "")
                                            for o, d, f in zip(result.optimizers, data, bad, strict=True)])
    rng = np.random.default_rng(0)  # fixed jitter: the figure is reproducible
    for i, d in enumerate(data, start=1):
        ax.plot(i + rng.uniform(-0.08, 0.08, d.size), d, marker="o", linestyle="none", alpha=0.5,
                markersize=4, color=_COLOURS.get(result.optimizers[i - 1], "black"),
                label="one run" if i == 1 else None)
    for i, f in enumerate(bad, start=1):  # failed runs: no J, drawn as crosses on the bottom edge
        if f:
            ax.plot([i] * f, [0.0] * f, marker="x", linestyle="none", color="black", markersize=8,
                    transform=ax.get_xaxis_transform(), clip_on=False,
                    label="failed run (no plan)" if i == next(j for j, g in enumerate(bad, 1) if g) else None)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_ylabel("mean J over segments [s]")
    fails = sum(not r.ok for r in result.runs)
    ax.set_title(f"{result.scenario_name}: mean J per run ({result.n_runs} runs per optimiser"
                 + (f", {fails} failed)" if fails else ")"))
    ax.grid(True, axis="y", alpha=0.3)
    return fig


def convergence_figure(result: MonteCarloResult) -> Figure:
    """Fig. 10 on shared problems (:func:`~gcs.study.montecarlo_same_start.same_start_convergence_figure`)."""
    ref = result.runs_for(result.optimizers[0])
    return same_start_convergence_figure(result.scenario_name, result.same_start, result.optimizers, result.n_runs,
                                         [r.seed for r in ref if not r.ok])


def write_montecarlo_outputs(result: MonteCarloResult, out_dir: Path) -> list[Path]:
    """Write ``montecarlo.json``, the tidy table ``montecarlo.csv`` + ``montecarlo.parquet`` and the two PNGs.

    Returns
    -------
    list of pathlib.Path
        The five files, in that order (JSON, CSV, Parquet, Fig. 9, Fig. 10).

    Raises
    ------
    ValueError
        If ``out_dir`` is an existing file.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out_dir: expected a folder, got the existing file {out_dir}")
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "montecarlo.json"]
    atomic_write_text(paths[0], montecarlo_json(result))
    parquet, csv_path = write_tidy(montecarlo_rows(result), CSV_COLUMNS, out_dir / "montecarlo")
    paths += [csv_path, parquet]
    paths.append(save_figure(meanj_figure(result), out_dir / "montecarlo_meanJ.png"))
    paths.append(save_figure(convergence_figure(result), out_dir / "montecarlo_convergence.png"))
    return paths
