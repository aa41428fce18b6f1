"""Planner speed and memory on this machine (not a test: prints a table, writes JSON).

Measures

1. Dubins shortest paths per second, batched: the numpy solver (``planner.dubins.shortest_paths``)
   and its numba twin (``planner.dubins_numba``, what the planner uses for its small batches),
   n = 80, 1e5 and 1e6, realistic leader radii (Eq. 16 range) and waypoint distances; best of 3.
2. Candidate evaluations per second, ``SegmentProblem.evaluate`` on batches of 1, 10, 30 and 80
   from the scenario-2 start state (numba warmed up first): uniform random candidates (mostly
   infeasible, stopped at their first violated step), the same rolled out completely, and
   feasible candidates only.  The target is checked on the feasible ones (the slowest case).
3. Whole ACO_R plans of scenario-1 and scenario-2 (seed 0): wall time, warm (after one JIT
   warm-up plan), median and best of 5 (this virtual machine's speed varies by up to ~1.7x
   from one minute to the next); and, in a fresh child process each, the tracemalloc peak of one
   plan and the process's peak RSS: Linux ``VmHWM`` (also its value before planning, i.e.
   interpreter, numpy, numba, shapely, ...) and ``ru_maxrss`` (which a ``subprocess`` child
   inherits from its parent, so it is an upper bound here).
4. Plan time vs grid size: scenario-1 with ``nx = ny = N`` for N = 40, 100, 200, 400 (prior
   components rescaled so the prior is the same in metres), **1 segment and 10 ACO_R
   iterations** (instead of 5 segments x 30), median of 3.
5. Where the time of each whole plan goes: cProfile top functions by own time, and the wall
   time and candidate count of every segment attempt (including failed ones).

Run ``python benchmarks/plan_speed.py`` from the repository root; results also go to
``benchmarks/results/plan_speed.json``.  ``--quick`` uses fewer repeats.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
import tracemalloc
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from gcs.files.atomic import atomic_write_text  # noqa: E402
from planner.belief import BeliefGrid  # noqa: E402
from planner.dubins import shortest_paths  # noqa: E402
from planner.dubins_numba import shortest_paths_numba  # noqa: E402
from planner.formation import initial_follower_state  # noqa: E402
from planner.problem import FleetState, MissionContext, SegmentProblem  # noqa: E402
from planner.scenario import Scenario  # noqa: E402
from planner.search import MissionPlan, plan_mission  # noqa: E402

SCENARIOS = ROOT / "scenarios"
RESULTS = ROOT / "benchmarks" / "results" / "plan_speed.json"
TARGETS = {
    "scenario-2 plan wall time [s]": ("<", 1.0),
    "evaluations/s (batch 80, uniform random)": (">=", 20_000.0),
    "evaluations/s (batch 80, all feasible)": (">=", 20_000.0),
    "scenario-2 plan: evaluations per plan second": (">=", 20_000.0),
    "Dubins paths/s (n=1e6)": (">=", 1e6),
    "peak memory, scenario-2 plan [MB]": ("<", 300.0),
}


def load_scenario(name: str) -> Scenario:
    with (SCENARIOS / f"{name}.json").open() as f:
        return Scenario.model_validate(json.load(f))


def start_state(ctx: MissionContext, scenario: Scenario) -> FleetState:
    """The fleet state at t = 0, built exactly as :func:`planner.search.plan_mission` does."""
    st = scenario.start
    lead0 = np.array([st.x_m, st.y_m, math.radians(st.heading_deg)])
    psi0 = scenario.formation.initial_azimuth_deg
    fol = initial_follower_state(lead0, ctx.follower, math.radians(psi0), ctx.speed_m_s)
    return FleetState(0.0, lead0, fol, psi0)


def calibration_s() -> float:
    """Best of 5 of a fixed scalar workload (numba, sin/sqrt/division chain): how fast this VM is right now.

    The same code ran 1.7x slower or faster minutes apart during development; the figure lets a
    reader compare runs.
    """
    import numba

    @numba.njit(cache=False)  # type: ignore[misc]
    def work(n: int) -> float:
        acc = 0.0
        x = 0.1
        for _ in range(n):
            x = math.sin(x) + math.sqrt(x * x + 1.0) / (1.0 + x * x)
            acc += x
        return acc

    work(10)
    return min(timed(partial(work, 2_000_000)) for _ in range(5))


def timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


# -- 1. Dubins ------------------------------------------------------------------------


def bench_dubins(repeats: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(1)
    out = []
    for solver in (shortest_paths, shortest_paths_numba):
        for n in (80, 100_000, 1_000_000):
            start = np.column_stack([rng.uniform(0, 20000, n), rng.uniform(0, 20000, n),
                                     rng.uniform(-np.pi, np.pi, n)])
            dist = rng.uniform(2040.0, 3060.0, n)  # [4, 6] Rmin
            bearing = rng.uniform(-np.pi, np.pi, n)
            goal = np.column_stack([start[:, 0] + dist * np.cos(bearing), start[:, 1] + dist * np.sin(bearing),
                                    rng.uniform(-np.pi, np.pi, n)])
            radius = rng.uniform(760.0, 1010.0, n)  # Eq. 16 over psi in [30, 90] deg
            solver(start[:1000], goal[:1000], radius[:1000])
            inner = max(1, 100_000 // n)  # small batches: time many calls
            best = min(timed(partial(_repeat, solver, inner, start, goal, radius)) for _ in range(repeats)) / inner
            out.append({"solver": solver.__name__, "n": n, "best_s": best, "paths_per_s": n / best})
    return out


def _repeat(solver: Callable[..., object], times: int, *args: object) -> None:
    for _ in range(times):
        solver(*args)


# -- 2. candidate evaluations ---------------------------------------------------------------


def bench_evaluations(min_time_s: float) -> list[dict[str, Any]]:
    """Per-call timings of ``evaluate``; batches 1 and 10 expose the fixed per-call cost.

    Three candidate sets: ``random`` (uniform, what the benchmark always measured:
    about 99 % infeasible, most stopped early by the fused rollout), ``random,
    complete`` (the same rolled out to the end, ``evaluate(complete=True)``) and
    ``feasible`` (drawn from a pool of feasible random/heuristic candidates: every
    one is rolled out and costed in full, like the optimiser's later iterations).
    """
    scenario = load_scenario("scenario-2")
    ctx = MissionContext.from_scenario(scenario)
    belief = BeliefGrid.from_scenario(scenario)
    problem = SegmentProblem(ctx, start_state(ctx, scenario), belief)
    rng = np.random.default_rng(7)
    problem.evaluate(problem.random(8, rng))  # numba warm-up (compile or load the cache)
    pool = np.concatenate([problem.random(20_000, rng), problem.heuristic(4_000, rng)])
    pool = pool[problem.feasible(pool)]
    out = []
    for kind in ("random", "random, complete", "feasible"):
        complete = kind == "random, complete"
        for batch in (1, 10, 30, 80):
            if kind == "feasible":
                xs = [pool[rng.choice(pool.shape[0], batch)] for _ in range(20)]
            else:
                xs = [problem.random(batch, rng) for _ in range(20)]
            problem.evaluate(xs[0], complete=complete)
            calls: list[float] = []
            feasible = 0
            start = time.perf_counter()
            while len(calls) < 10 or time.perf_counter() - start < min_time_s:
                x = xs[len(calls) % len(xs)]
                t0 = time.perf_counter()
                ev = problem.evaluate(x, complete=complete)
                calls.append(time.perf_counter() - t0)
                feasible += int(ev.feasible.sum())
            med, best = statistics.median(calls), min(calls)
            out.append({"candidates": kind, "batch": batch, "calls": len(calls),
                        "median_ms_per_call": 1e3 * med, "best_ms_per_call": 1e3 * best,
                        "evaluations_per_s": batch / med, "evaluations_per_s_best": batch / best,
                        "feasible_fraction": feasible / (batch * len(calls)), "horizon_steps": ctx.horizon_steps})
    return out


# -- 3. whole plans -----------------------------------------------------------------------


def plan_once(scenario: Scenario, seed: int = 0) -> MissionPlan:
    return plan_mission(scenario, "acor", np.random.default_rng(seed), seed=seed)


def bench_plans(repeats: int) -> list[dict[str, Any]]:
    out = []
    for name in ("scenario-1", "scenario-2"):
        scenario = load_scenario(name)
        cold = timed(partial(plan_once, scenario))  # JIT warm-up
        times = []
        plan = None
        for _ in range(repeats):
            t0 = time.perf_counter()
            plan = plan_once(scenario)
            times.append(time.perf_counter() - t0)
        assert plan is not None
        mem = memory_in_child(name)
        out.append({
            "scenario": name, "first_run_s": cold, "warm_runs_s": times, "median_s": statistics.median(times),
            "best_s": min(times),
            "segments": len(plan.segments), "evaluations": int(sum(s.n_evaluations for s in plan.segments)),
            "stop_reason": plan.stop_reason, "mission_et_s": plan.mission_et_s, **mem,
        })
    return out


def memory_in_child(name: str) -> dict[str, Any]:
    """Run :func:`memory_child` in a fresh interpreter, so ``ru_maxrss`` is this plan's alone."""
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--memory-child", name],
        capture_output=True, text=True, check=True, cwd=ROOT,
    )
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def vm_hwm_mb() -> float | None:
    """Peak resident set of this address space (Linux ``VmHWM``), MB; ``None`` elsewhere.

    Unlike ``ru_maxrss`` it starts afresh at ``exec``: a child started with
    ``vfork``/``posix_spawn`` (as :mod:`subprocess` does) inherits the
    parent's ``ru_maxrss``.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def memory_child(name: str) -> None:
    scenario = load_scenario(name)
    hwm_imports = vm_hwm_mb()
    plan_once(scenario)  # warm-up (numba cache load / compile)
    hwm_warm = vm_hwm_mb()
    tracemalloc.start()
    plan_once(scenario)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"tracemalloc_peak_MB": peak / 2**20, "ru_maxrss_MB": rss, "vm_hwm_MB": vm_hwm_mb(),
                      "vm_hwm_after_imports_MB": hwm_imports, "vm_hwm_after_warmup_MB": hwm_warm}))


# -- 3b. where a plan's time goes -----------------------------------------------------------


def plan_breakdown(name: str, top: int = 14) -> dict[str, Any]:
    """One warm plan under cProfile, with every optimiser run (segment attempt) timed.

    ``planner.search.minimize`` is wrapped for the duration of this call only
    (restored afterwards) to record each segment attempt: its start time, whether
    it found a feasible segment, the candidates it evaluated and its wall time.
    """
    import cProfile
    import pstats

    import planner.search as search

    scenario = load_scenario(name)
    plan_once(scenario)
    attempts: list[dict[str, Any]] = []
    real = getattr(search, "minimize")  # noqa: B009  (not re-exported by planner.search)

    def recording(problem: Any, algorithm: Any, termination: Any) -> Any:
        t0 = time.perf_counter()
        ok = False
        try:
            res = real(problem, algorithm, termination)
            ok = True
            return res
        finally:
            inner = getattr(problem, "problem", problem)  # plan_mission wraps problems in a recorder
            attempts.append({"t_start_s": float(inner.state.t_s), "feasible": ok,
                             "evaluations": int(inner.n_evaluations), "wall_s": time.perf_counter() - t0})

    prof = cProfile.Profile()
    setattr(search, "minimize", recording)  # noqa: B010
    try:
        t0 = time.perf_counter()
        prof.enable()
        plan_once(scenario)
        prof.disable()
        wall = time.perf_counter() - t0
    finally:
        setattr(search, "minimize", real)  # noqa: B010
    stats = pstats.Stats(prof)
    rows = []
    for (file, line, func), (_cc, nc, tt, ct, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        rows.append({"function": f"{Path(file).name}:{line}({func})", "ncalls": nc, "tottime_s": tt,
                     "cumtime_s": ct})
    rows.sort(key=lambda r: -float(r["tottime_s"]))
    ev = next((r for r in rows if r["function"].startswith("problem.py") and "(evaluate)" in r["function"]),
              None)
    return {"scenario": name, "profiled_wall_s": wall, "attempts": attempts, "top_tottime": rows[:top],
            "evaluate_calls": None if ev is None else ev["ncalls"],
            "evaluate_cumtime_s": None if ev is None else ev["cumtime_s"]}


# -- 4. grid size ---------------------------------------------------------------------------


def grid_scenario(n: int, iterations: int) -> Scenario:
    with (SCENARIOS / "scenario-1.json").open() as f:
        d = json.load(f)
    k = n / d["area"]["nx"]
    d["area"]["nx"] = d["area"]["ny"] = n
    for c in d["prior"]["components"]:
        # Eq. 20 is in cell units: centre (i - 0.5) k + 0.5 and width c k^2 keep the prior in metres
        c["a"] = (c["a"] - 0.5) * k + 0.5
        c["b"] = (c["b"] - 0.5) * k + 0.5
        c["c"] = c["c"] * k * k
    d["stop"] = {"mode": "segments", "segments": 1}
    d["acor"]["iterations"] = iterations
    return Scenario.model_validate(d)


def bench_grid(repeats: int, iterations: int = 10) -> list[dict[str, Any]]:
    out = []
    plan_once(grid_scenario(40, 2))
    for n in (40, 100, 200, 400):
        scenario = grid_scenario(n, iterations)
        belief = BeliefGrid.from_scenario(scenario)
        plan_once(scenario)
        times = [timed(partial(plan_once, scenario)) for _ in range(repeats)]
        out.append({"cells_per_side": n, "sub": belief.sub, "sample_grid": list(belief.values.shape),
                    "median_s": statistics.median(times), "runs_s": times, "segments": 1,
                    "acor_iterations": iterations})
    return out


# -- main --------------------------------------------------------------------------------------


def check_targets(res: dict[str, Any]) -> dict[str, dict[str, Any]]:
    s2 = next(p for p in res["plans"] if p["scenario"] == "scenario-2")
    measured = {
        "scenario-2 plan wall time [s]": s2["median_s"],
        "evaluations/s (batch 80, uniform random)": next(
            e for e in res["evaluations"] if e["batch"] == 80 and e["candidates"] == "random")["evaluations_per_s"],
        "scenario-2 plan: evaluations per plan second": s2["evaluations"] / s2["median_s"],
        "evaluations/s (batch 80, all feasible)": next(
            e for e in res["evaluations"] if e["batch"] == 80 and e["candidates"] == "feasible")["evaluations_per_s"],
        "Dubins paths/s (n=1e6)": next(d for d in res["dubins"] if d["n"] == 1_000_000
                                       and d["solver"] == "shortest_paths")["paths_per_s"],
        "peak memory, scenario-2 plan [MB]": s2["vm_hwm_MB"] or s2["ru_maxrss_MB"],
    }
    out = {}
    for key, (op, limit) in TARGETS.items():
        v = measured[key]
        ok = v < limit if op == "<" else v >= limit
        out[key] = {"measured": v, "target": f"{op} {limit:g}", "met": bool(ok)}
    return out


def print_report(res: dict[str, Any]) -> None:
    m = res["machine"]
    print(f"machine: {m['processor'] or m['machine']}, {m['cpus']} CPUs, python {m['python']}, "
          f"numpy {m['numpy']}, load average before/after {m['loadavg_before']} / {m['loadavg_after']}")
    print(f"calibration (fixed numba loop, best of 5) before/after: {m['calibration_s_before'] * 1e3:.1f} / "
          f"{m['calibration_s_after'] * 1e3:.1f} ms (lower = faster VM at that moment)")
    print("\n1. Dubins shortest paths, batched (best of repeats)")
    print(f"   {'solver':>22} {'n':>10} {'time [ms]':>10} {'paths/s':>14}")
    for d in res["dubins"]:
        print(f"   {d['solver']:>22} {d['n']:>10,d} {d['best_s'] * 1e3:>10.3f} {d['paths_per_s']:>14,.0f}")
    print("\n2. SegmentProblem.evaluate, scenario-2 start state (median call)")
    print(f"   {'candidates':>17} {'batch':>6} {'ms/call':>9} {'best ms':>8} {'evaluations/s':>14} "
          f"{'best eval/s':>12} {'feasible':>9} {'horizon':>8}")
    for e in res["evaluations"]:
        print(f"   {e['candidates']:>17} {e['batch']:>6} {e['median_ms_per_call']:>9.2f} {e['best_ms_per_call']:>8.2f} "
              f"{e['evaluations_per_s']:>14,.0f} {e['evaluations_per_s_best']:>12,.0f} "
              f"{e['feasible_fraction']:>9.2f} {e['horizon_steps']:>8}")
    print("\n3. whole ACO_R plans, seed 0 (warm median; memory in a fresh process; evals = planned segments)")
    print(f"   {'scenario':>10} {'first [s]':>9} {'median [s]':>10} {'best [s]':>8} {'segs':>5} {'evals':>7} "
          f"{'tracemalloc [MB]':>16} {'VmHWM [MB]':>10} {'@import':>8} {'ru_maxrss':>9}  stop")
    for p in res["plans"]:
        print(f"   {p['scenario']:>10} {p['first_run_s']:>9.2f} {p['median_s']:>10.2f} {p['best_s']:>8.2f} {p['segments']:>5} "
              f"{p['evaluations']:>7} {p['tracemalloc_peak_MB']:>16.1f} {p['vm_hwm_MB'] or math.nan:>10.1f} "
              f"{p['vm_hwm_after_imports_MB'] or math.nan:>8.1f} {p['ru_maxrss_MB']:>9.1f}  {p['stop_reason']}")
    print("\n4. plan time vs grid size (scenario-1, nx = ny = N, 1 segment, 10 ACO_R iterations)")
    print(f"   {'N':>5} {'sub':>4} {'sample grid':>12} {'median [s]':>10}")
    for g in res["grid"]:
        print(f"   {g['cells_per_side']:>5} {g['sub']:>4} {'x'.join(map(str, g['sample_grid'])):>12} "
              f"{g['median_s']:>10.3f}")
    for b in res["breakdown"]:
        total_ev = sum(a["evaluations"] for a in b["attempts"])
        print(f"\n5. where the time goes: {b['scenario']} ACO_R plan under cProfile "
              f"({b['profiled_wall_s']:.2f} s; evaluate: {b['evaluate_calls']} calls, "
              f"{b['evaluate_cumtime_s']:.2f} s, {total_ev} candidates, "
              f"{total_ev / max(b['evaluate_calls'] or 1, 1):.1f} per call)")
        print(f"   {'attempt t0 [s]':>15} {'feasible':>9} {'candidates':>11} {'wall [s]':>9}")
        for a in b["attempts"]:
            print(f"   {a['t_start_s']:>15.0f} {str(a['feasible']):>9} {a['evaluations']:>11} {a['wall_s']:>9.3f}")
        print(f"   {'tottime [s]':>11} {'share':>6} {'calls':>7}  function")
        for r in b["top_tottime"]:
            print(f"   {r['tottime_s']:>11.3f} {r['tottime_s'] / b['profiled_wall_s']:>6.1%} {r['ncalls']:>7}  "
                  f"{r['function']}")
    print("\ntargets")
    for key, t in res["targets"].items():
        print(f"   {key:<36} {t['measured']:>14,.2f}  target {t['target']:<10} "
              f"{'met' if t['met'] else 'MISSED'}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--memory-child", metavar="SCENARIO", help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=RESULTS, help="JSON results file")
    args = ap.parse_args(argv)
    if args.memory_child:
        memory_child(args.memory_child)
        return 0
    repeats = 1 if args.quick else 3
    res: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "numpy": np.__version__, "cpus": os.cpu_count(),
                    "processor": platform.processor(), "machine": platform.machine(),
                    "platform": platform.platform(),
                    "loadavg_before": [round(v, 2) for v in os.getloadavg()],
                    "calibration_s_before": calibration_s()},
        "plans": bench_plans(2 * repeats - 1),
        "evaluations": bench_evaluations(0.5 if args.quick else 2.0),
        "dubins": bench_dubins(repeats),
        "grid": bench_grid(repeats),
        "breakdown": [plan_breakdown(n) for n in ("scenario-2", "scenario-1")],
    }
    res["machine"]["loadavg_after"] = [round(v, 2) for v in os.getloadavg()]
    res["machine"]["calibration_s_after"] = calibration_s()
    res["targets"] = check_targets(res)
    print_report(res)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(res, indent=1) + "\n")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
