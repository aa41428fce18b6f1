"""Detection time, MTS (ACO_R) vs lawnmower, flown closed-loop against the simulated ArduPlanes.

For each scenario and seed a hidden target is drawn from the scenario's prior
(cell by its probability, uniform inside the cell), the scenario is switched to
"search until detection" with a time cap, and both methods fly it through the
same runner (``gcs.search.demo.run_demo``), in simulated time by default (``--wall-clock``: at
``--speedup`` on the wall clock, one run at a time).  Runs are Dask tasks (:mod:`gcs.study.runner`,
``--workers N`` or ``--scheduler tcp://HOST:PORT``); the tidy table (one row per scenario x method x seed)
is written next to the JSON as ``.parquet`` and ``.csv``.  Prints median and p90 of
the detection time (the time cap when not found) and how many runs broke a
safety figure, and writes ``benchmarks/results/closed_loop_detection.json``
(``--out`` to write elsewhere).

The JSON records the code it measured (``git`` commit and whether tracked files
had uncommitted changes, with their paths) and, per run, the safety figures of
the run's ``summary.json`` (see :mod:`gcs.study.run_outputs`): end reason, obstacle
or geofence incursions per vehicle, ``MISSION_CURRENT`` regressions, vehicles
that loitered before the end, upload failures, link events per vehicle and
kind, formation error p95/max (% of ``d_LF``) and the minimum follower
separation, so a bad run is explained by the file.

Usage: ``python benchmarks/closed_loop_detection.py [--seeds 10] [--speedup 100] [--cap-s 3600]
[--scenarios scenario-1,scenario-2] [--workers 2 | --scheduler tcp://HOST:PORT] [--wall-clock] [--out PATH]``
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from gcs.cli.study_args import add_study_arguments, study_settings
from gcs.files.scenario import load_scenario
from gcs.search.demo import DemoOptions, run_demo
from gcs.search.runner import RunOptions
from gcs.study.runner import StudyTask, run_study
from gcs.study.tidy import write_tidy
from gcs.study.warm import warm_planner_kernels
from planner.belief import prior_cells
from planner.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]


def with_target(sc: Scenario, rng: np.random.Generator, cap_s: float) -> Scenario:
    cells = prior_cells(sc)
    idx = rng.choice(cells.size, p=cells.ravel() / cells.sum())
    j, i = np.unravel_index(idx, cells.shape)
    dx, dy = sc.area.width_m / sc.area.nx, sc.area.height_m / sc.area.ny
    x, y = (i + rng.random()) * dx, (j + rng.random()) * dy
    data = sc.model_dump()
    data["target"] = {"x_m": float(x), "y_m": float(y)}
    data["stop"] = {"mode": "detection", "segments": sc.stop.segments, "time_cap_s": cap_s}
    return Scenario.model_validate(data)


def git_state(root: Path) -> dict[str, Any]:
    """Commit of ``root`` and whether tracked files differ from it (``None`` values outside git)."""

    def git(*argv: str) -> str | None:
        try:
            done = subprocess.run(["git", *argv], cwd=root, capture_output=True, text=True, check=True, timeout=30)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no")
    changed = [line[3:] for line in status.splitlines()] if status is not None else None
    return {"commit": commit.strip() if commit else None,
            "dirty": bool(changed) if changed is not None else None,
            "changed_files": changed}


def safety_figures(summary: dict[str, Any]) -> dict[str, Any]:
    """The figures of a run's ``summary.json`` that tell whether (and where) it went wrong."""
    form = summary.get("formation_from_telemetry") or {}
    pct = form.get("distance_error_pct_of_dLF") or {}
    incursions = summary.get("obstacle_or_geofence_incursions") or {}
    links: dict[str, dict[str, int]] = {}
    for e in summary.get("link_events") or []:
        per = links.setdefault(str(e.get("vehicle")), {})
        per[e["kind"]] = per.get(e["kind"], 0) + 1
    return {
        "end_reason": summary.get("end_reason"),
        "incursions": sum(incursions.values()),
        "incursions_per_vehicle": incursions,
        "mission_current_regressions": summary.get("mission_current_regressions"),
        "loitered_before_end": summary.get("loitered_before_end"),
        "upload_failures": summary.get("upload_failures"),
        "link_events": links,
        "formation_p95_pct": pct.get("p95"),
        "formation_max_pct": pct.get("max"),
        "min_follower_separation_m": form.get("min_follower_separation_m"),
        "segments": summary.get("segments"),
    }


TIDY_COLUMNS = ("scenario", "method", "seed", "found", "detection_time_s", "end_reason", "incursions",
                "formation_p95_pct", "min_follower_separation_m", "segments", "wall_s")


def is_unsafe(row: dict[str, Any]) -> bool:
    """Whether a run entered an obstacle/geofence, regressed MISSION_CURRENT or loitered before the end."""
    return bool(row["incursions"] or any((row["mission_current_regressions"] or {}).values())
                or any((row["loitered_before_end"] or {}).values()))


def closed_loop_run(name: str, method: str, seed: int, speedup: float, cap_s: float, sim_time: bool) -> dict[str, Any]:
    """One study task: fly ``name`` with ``method`` on seed ``seed``'s hidden target; the run's row."""
    sc = with_target(load_scenario(ROOT / "scenarios" / f"{name}.json"), np.random.default_rng(1000 + seed), cap_s)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        record, summary = run_demo(sc, Path(tmp), RunOptions(optimizer=method, seed=seed),
                                   DemoOptions(speedup=speedup, seed=seed), sim_time=sim_time)
        wall = time.perf_counter() - t0
    assert sc.target is not None  # set by with_target
    det = summary["detection"]
    t_det = det["search_time_s"] if (summary["found"] and det and det.get("search_time_s") is not None) else cap_s
    return {"scenario": name, "method": method, "seed": seed, "found": summary["found"],
            "detection_time_s": t_det, "wall_s": wall, "target": [sc.target.x_m, sc.target.y_m],
            **safety_figures(summary)}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--speedup", type=float, default=100.0)
    ap.add_argument("--cap-s", type=float, default=3600.0)
    ap.add_argument("--scenarios", default="scenario-1,scenario-2")
    ap.add_argument("--wall-clock", action="store_true",
                    help="fly on the wall clock at --speedup (default: simulated time, the same at any machine load "
                         "and however many runs share the CPU)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "closed_loop_detection.json")
    add_study_arguments(ap)
    args = ap.parse_args()
    code = git_state(ROOT)  # before the runs: the code that is measured
    tasks = [StudyTask(f"{s}-{m}-{k}", closed_loop_run, (s, m, k, args.speedup, args.cap_s, not args.wall_clock),
                       case={"scenario": s, "method": m}, seed=k)
             for s in args.scenarios.split(",") for k in range(args.seeds) for m in ("acor", "lawnmower")]
    if args.wall_clock and (args.scheduler or args.workers > 1):
        print("--wall-clock: runs sharing the CPU would change each other's timing; use --workers 0 or 1",
              file=sys.stderr)
        return 2
    outcome = run_study(tasks, study_settings(args, "closed-loop runs"), warmup=warm_planner_kernels)
    for f in outcome.failures:
        print(f.line(), file=sys.stderr)
    rows = list(outcome.results.values())
    write_tidy([{k: r[k] for k in TIDY_COLUMNS} for r in rows], TIDY_COLUMNS, args.out.with_suffix(""))
    print(f"\n{'scenario':<12}{'method':<11}{'found':>7}{'median s':>10}{'p90 s':>9}{'wall s':>8}{'unsafe':>8}")
    summary_rows = []
    for name in args.scenarios.split(","):
        for method in ("acor", "lawnmower"):
            sel = [r for r in rows if r["scenario"] == name and r["method"] == method]
            t = np.array([r["detection_time_s"] for r in sel])
            found = sum(r["found"] for r in sel)
            med, p90 = float(np.median(t)), float(np.percentile(t, 90))
            wall = float(np.mean([r["wall_s"] for r in sel]))
            unsafe = sum(is_unsafe(r) for r in sel)
            print(f"{name:<12}{method:<11}{found:>4}/{len(sel):<2}{med:>10.0f}{p90:>9.0f}{wall:>8.1f}"
                  f"{unsafe:>5}/{len(sel):<2}")
            summary_rows.append({"scenario": name, "method": method, "found": found, "runs": len(sel),
                                 "median_detection_s": med, "p90_detection_s": p90, "mean_wall_s": wall,
                                 "runs_with_incursions": sum(bool(r["incursions"]) for r in sel),
                                 "runs_unsafe": unsafe})
    out: Path = args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = {"git": code, "args": {**vars(args), "out": str(out)}, "workers": outcome.workers,
           "failed": [{"key": f.key, **f.case, "seed": f.seed, "error": f.error} for f in outcome.failures],
           "summary": summary_rows, "runs": rows}
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out} and the tidy table {out.with_suffix('.parquet').name} / {out.with_suffix('.csv').name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
