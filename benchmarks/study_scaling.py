"""Study scaling: a 64-plan Monte Carlo study on 1 and 2 local Dask workers, and the per-task overhead.

Plans scenario II (``scenarios/scenario-2.json`` as shipped, ACO_R) for seeds 0..N-1 through
:func:`gcs.study.montecarlo.run_montecarlo` three ways: in this process (no Dask), on a LocalCluster of
1 worker and of 2 workers (one thread each).  Prints wall time, speed-up of 2 workers over 1, and
checks the three tables are identical (wall-clock column aside).  The per-task overhead is the wall
time per task of a study of ``--tiny`` no-op tasks on 2 workers (scheduling, pickling, result
transfer).  Cluster start-up and the per-worker numba warm-up are timed apart and not counted in the
study walls.  Writes ``benchmarks/results/study_scaling.json``.

Point a study at a cluster instead: ``mts-gcs montecarlo SCENARIO --scheduler tcp://HOST:8786`` (start
``dask scheduler`` on one machine and ``dask worker tcp://HOST:8786 --nthreads 1`` on each other one,
with this package installed there).

Usage: ``nice -n 5 python benchmarks/study_scaling.py [--plans 64] [--tiny 200]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.files.scenario import load_scenario  # noqa: E402
from gcs.study.montecarlo import (  # noqa: E402
    MonteCarloResult,
    montecarlo_result,
    montecarlo_rows,
    montecarlo_tasks,
)
from gcs.study.runner import StudySettings, StudyTask, run_study  # noqa: E402
from gcs.study.warm import warm_planner_kernels  # noqa: E402


def _table(res: MonteCarloResult) -> list[dict[str, object]]:
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in montecarlo_rows(res)]


def _noop(i: int) -> int:
    return i


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", type=int, default=64)
    ap.add_argument("--tiny", type=int, default=200, help="no-op tasks for the overhead figure")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "study_scaling.json")
    args = ap.parse_args()
    sc = load_scenario(ROOT / "scenarios" / "scenario-2.json")
    load0 = os.getloadavg()
    walls: dict[str, float] = {}
    startups: dict[str, float] = {}
    tables = {}
    for label, workers in (("in_process", 0), ("1_worker", 1), ("2_workers", 2)):
        tasks = montecarlo_tasks(sc, args.plans, ["acor"], 0)
        outcome = run_study(tasks, StudySettings(workers=workers, desc=label), warmup=warm_planner_kernels)
        res = montecarlo_result(sc, args.plans, ["acor"], 0, tasks, outcome)
        walls[label], startups[label] = outcome.wall_s, outcome.startup_s
        tables[label] = _table(res)
        print(f"{label:>10}: {args.plans} plans in {walls[label]:6.1f} s wall after {startups[label]:4.1f} s "
              f"start-up + warm-up (sum of per-plan walls {sum(r.wall_s for r in res.runs):6.1f} s)", flush=True)
    identical = tables["in_process"] == tables["1_worker"] == tables["2_workers"]
    out = run_study([StudyTask(f"noop-{i}", _noop, (i,)) for i in range(args.tiny)],
                    StudySettings(workers=2, progress=False))
    startup = out.startup_s
    overhead_ms = out.wall_s / args.tiny * 1000.0
    speedup = walls["1_worker"] / walls["2_workers"]
    doc = {"plans": args.plans, "walls_s": walls, "startup_s": startups, "speedup_2_over_1": speedup, "tables_identical": identical,
           "cluster_startup_s": startup, "per_task_overhead_ms": overhead_ms, "tiny_tasks": args.tiny,
           "tiny_results_ok": len(out.results) == args.tiny, "loadavg_before": load0,
           "loadavg_after": os.getloadavg(), "nproc": os.cpu_count()}
    print(f"speed-up 2 workers over 1: {speedup:.2f}x; tables identical: {identical}; cluster start-up "
          f"{startup:.1f} s; per-task overhead {overhead_ms:.1f} ms ({args.tiny} no-op tasks); "
          f"load average before {load0[0]:.1f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
