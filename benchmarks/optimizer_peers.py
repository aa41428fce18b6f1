"""ACO_R against independent optimisers on segment problems captured from real plans (issue 18).

Problems (``benchmarks/optimizer_capture.py``): scenario II segments 0-4 and scenario I segments 0-1
of the seed-1 ACO_R plans (``--ring``: also segments 0-2 of a distance-rings prior plan), each rebuilt at its planned start state and checked to re-evaluate the
plan's chosen candidate to the plan's exact J.  Every method gets the same number of evaluations,
the scenario's nominal budget ``K + H x iterations`` (1280 for II, 650 for I; ``--budget-scale``
multiplies it), enforced by :class:`optimizer_peer_methods.Budgeted` whatever the method asks.

Per problem and method over ``--seeds`` seeds it prints the median and IQR of the best J, the
median number of evaluations to get within 1 % of the best J known (any method, any seed, and the
plan's own J; ``-`` when fewer than half the seeds get there), the feasibility rate of evaluated
candidates, wall time per 1000 evaluations as a ratio to ``acor-paper`` in the same run, and the
method's rank by median best J.  JSON to ``benchmarks/results/optimizer_peers.json``.

Peers need the ``bench`` extra (mealpy, pymoo, cmaes): benchmark-only, never runtime dependencies.

Usage: ``nice -n 15 python benchmarks/optimizer_peers.py [--seeds 10] [--methods a,b] [--problems
II-seg0,...] [--budget-scale 1] [--ring] [--out benchmarks/results/optimizer_peers.json]``
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from optimizer_capture import ring_problems, standard_problems  # noqa: E402
from optimizer_peer_methods import Budgeted, methods, timed  # noqa: E402


def _evals_to(trace_n: list[int], trace_f: list[float], target: float) -> float:
    for n, f in zip(trace_n, trace_f, strict=True):
        if f <= target:
            return float(n)
    return math.inf


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--methods", default="")
    ap.add_argument("--problems", default="")
    ap.add_argument("--budget-scale", type=float, default=1.0)
    ap.add_argument("--ring", action="store_true", help="add 3 segments of a distance-rings prior plan")
    ap.add_argument("--out", default="benchmarks/results/optimizer_peers.json")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.budget_scale <= 0:
        print("--seeds: expected >= 1; --budget-scale: expected > 0", file=sys.stderr)
        return 2
    problems = standard_problems() + (ring_problems() if args.ring else [])
    if args.problems:
        want = args.problems.split(",")
        problems = [p for p in problems if p.name in want]
    runs: dict[str, dict[str, list[dict[str, float]]]] = {}
    summary: dict[str, dict[str, dict[str, float]]] = {}
    for cp in problems:
        a = cp.scenario.acor
        budget = int(round(args.budget_scale * (a.archive_size + a.new_solutions * a.iterations)))
        ms = methods(cp.scenario)
        names = args.methods.split(",") if args.methods else list(ms)
        unknown = [n for n in names if n not in ms]
        if unknown:
            print(f"--methods: unknown {unknown}; expected some of {','.join(ms)}", file=sys.stderr)
            return 2
        runs[cp.name] = {}
        for name in names:
            rows = []
            for seed in range(args.seeds):
                bp = Budgeted(cp.build(), budget)
                wall = timed(ms[name], bp, seed)
                rows.append({"best_J": bp.best, "used": bp.used, "feasible": bp.feasible, "wall_s": wall,
                             "trace_n": bp.trace_n, "trace_f": bp.trace_f})
            runs[cp.name][name] = rows  # type: ignore[assignment]
            print(f"  {cp.name} {name}: median {np.median([r['best_J'] for r in rows]):.3f}", flush=True)
        best_known = min([cp.plan_J] + [r["best_J"] for rs in runs[cp.name].values() for r in rs])
        summ: dict[str, dict[str, float]] = {}
        for name, rows in runs[cp.name].items():
            bj = np.array([r["best_J"] for r in rows])
            ev = np.array([_evals_to(r["trace_n"], r["trace_f"], best_known * 1.01) for r in rows])  # type: ignore[arg-type]
            for r, e in zip(rows, ev, strict=True):  # the JSON keeps per-run numbers, not the traces
                r["evals_to_1pct"] = float(e)
                del r["trace_n"], r["trace_f"]
            used = sum(r["used"] for r in rows)
            summ[name] = {
                "median_J": float(np.median(bj)), "q1_J": float(np.percentile(bj, 25)),
                "q3_J": float(np.percentile(bj, 75)),
                "gap_pct": float(100 * (np.median(bj) - best_known) / abs(best_known)),
                "evals_to_1pct": float(np.median(ev)),
                "feasible_rate": float(sum(r["feasible"] for r in rows) / max(used, 1)),
                "wall_ms_per_1000": float(1e6 * sum(r["wall_s"] for r in rows) / max(used, 1)),
                "max_used": float(max(r["used"] for r in rows)),
            }
        order = sorted(summ, key=lambda n: summ[n]["median_J"])
        for rank, n in enumerate(order, 1):
            summ[n]["rank"] = float(rank)
        ref = summ.get("acor-paper", summ[order[0]])["wall_ms_per_1000"]
        print(f"\n{cp.name}: budget {budget}, best known J {best_known:.3f} (plan: J {cp.plan_J:.3f} "
              f"with {cp.plan_n_evaluations} evaluations)")
        print(f"  {'method':16s} {'median J':>10s} {'IQR':>17s} {'gap %':>7s} {'ev->1%':>7s} {'feas':>5s} "
              f"{'ms/1000':>8s} {'x ref':>6s} rank")
        for n in order:
            s = summ[n]
            e = "-" if not math.isfinite(s["evals_to_1pct"]) else f"{s['evals_to_1pct']:.0f}"
            print(f"  {n:16s} {s['median_J']:10.3f} {s['q1_J']:8.3f}-{s['q3_J']:8.3f} {s['gap_pct']:7.2f} {e:>7s} "
                  f"{s['feasible_rate']:5.2f} {s['wall_ms_per_1000']:8.0f} {s['wall_ms_per_1000'] / ref:6.2f} "
                  f"{int(s['rank'])}")
        summary[cp.name] = {"budget": budget, "best_known_J": best_known, "plan_J": cp.plan_J,  # type: ignore[dict-item]
                            "plan_n_evaluations": cp.plan_n_evaluations, "methods": summ}
    if summary:
        names = list(next(iter(summary.values()))["methods"])  # type: ignore[call-overload]
        print("\nmean rank over problems:")
        for n in sorted(names, key=lambda n: np.mean([summary[p]["methods"][n]["rank"] for p in summary])):  # type: ignore[index]
            print(f"  {n:16s} {np.mean([summary[p]['methods'][n]['rank'] for p in summary]):5.2f}")  # type: ignore[index]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"seeds": args.seeds, "budget_scale": args.budget_scale,
                               "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                               "summary": summary, "runs": runs}, default=float))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
