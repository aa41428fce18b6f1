"""Search effectiveness: MTS (ACO_R) vs the parallel sweep, expanding square and sector search.

Prior families (issue 10): distance rings around an IPP with r50 = 1, 2, 4, 8 km (no direction) and
r50 = 2, 6 km with a direction of travel (8 sector weights), two Gaussian modes 6-12 km apart, uniform,
and the two paper scenarios.  Synthetic families live on a 30 km x 30 km area (50 x 50 cells).

Per family, ``--instances`` prior instances are drawn from fixed seeds (ring radii jittered +-15 %,
IPP and start jittered, directions and mode positions random); for each instance every method plans
once from the same start **without** a target, to a common time cap: the parallel sweep's
full-coverage time of the area (its flight time with an unlimited cap).  Neither MTS nor a baseline
sees the target before detecting it (their decisions depend only on non-detections), so a plan
flown to the cap gives the detection time of every target: ``--targets`` targets per instance are
drawn from the prior (cell by probability, uniform inside the cell) and each one's detection time is
the first 1-s sample where any vehicle has it within Rs.  Cases of one instance therefore share
plans (the per-case numbers are correlated within an instance; the JSON says which).  Not found =
the cap.

Prints per family and overall: fraction found, median and p90 detection time, and the median of the
per-case ratio MTS / best baseline (best = the fastest baseline on that case; ratios with both at
the cap count as 1).  Writes ``benchmarks/results/search_effectiveness.{json,csv,png}`` (PNG:
fraction of targets found against time, one line per method).

Usage: ``nice -n 15 python benchmarks/search_effectiveness.py [--instances 4] [--targets 5]
[--families ring1,...] [--first-instance 0] [--route-clusters K] [--workers 2 | --scheduler tcp://HOST:PORT] [--out-dir benchmarks/results]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.cli.study_args import add_study_arguments, study_settings  # noqa: E402
from gcs.study.runner import StudyTask, run_study  # noqa: E402
from gcs.study.tidy import write_tidy  # noqa: E402
from gcs.study.warm import warm_planner_kernels  # noqa: E402
from planner.baselines import plan_baseline  # noqa: E402
from planner.belief import prior_cells  # noqa: E402
from planner.lawnmower import plan_lawnmower  # noqa: E402
from planner.scenario import Scenario  # noqa: E402
from planner.search import MissionPlan, plan_mission  # noqa: E402

METHODS = ("mts", "lawnmower", "expanding-square", "sector")
BASELINE_METHODS = METHODS[1:]
SIZE_M = 30000.0
N_CELLS = 50
FAMILIES = ("ring1", "ring2", "ring4", "ring8", "ring2_dir", "ring6_dir", "two_modes", "uniform",
            "paper1", "paper2")
UAV = {"speed_m_s": 57, "max_bank_deg": 33, "sensor_radius_m": 250}


def _rings(r50_m: float, rng: np.random.Generator) -> dict[str, float]:
    """ISRID-like ring shape scaled to ``r50_m`` (r25 : r50 : r75 : r95 = 0.45 : 1 : 1.8 : 3.2), jittered."""
    r50 = r50_m * rng.uniform(0.85, 1.15)
    return {"r25_m": 0.45 * r50, "r50_m": r50, "r75_m": 1.8 * r50, "r95_m": 3.2 * r50}


def build_instance(family: str, k: int) -> dict[str, Any]:
    """Scenario dict of instance ``k`` of ``family`` (no target, no cap yet)."""
    rng = np.random.default_rng([hash_family(family), k])
    c = SIZE_M / 2
    base: dict[str, Any] = {"name": f"{family}-{k}",
                            "area": {"width_m": SIZE_M, "height_m": SIZE_M, "nx": N_CELLS, "ny": N_CELLS},
                            "uav": UAV}
    if family.startswith("ring"):
        r50 = float(family[4:].split("_")[0]) * 1000.0
        ipp = c + rng.uniform(-3000, 3000, size=2)
        prior: dict[str, Any] = {"kind": "distance_rings", "ipp_x_m": float(ipp[0]), "ipp_y_m": float(ipp[1]),
                                 "rings": _rings(r50, rng)}
        if family.endswith("_dir"):
            w = np.array([6.0, 3.0, 1.0, 0.5, 0.3, 0.5, 1.0, 3.0])
            prior["sector_weights"] = np.roll(w, int(rng.integers(8))).tolist()
        start = ipp + rng.uniform(-2000, 2000, size=2)
    elif family == "two_modes":
        sep = rng.uniform(6000, 12000)
        ang = rng.uniform(0, 2 * math.pi)
        mid = c + rng.uniform(-2000, 2000, size=2)
        p1 = mid + 0.5 * sep * np.array([math.cos(ang), math.sin(ang)])
        p2 = mid - 0.5 * sep * np.array([math.cos(ang), math.sin(ang)])
        cell = SIZE_M / N_CELLS
        sig = rng.uniform(1200, 2200) / cell
        comps = [{"a": float(p[0] / cell + 0.5), "b": float(p[1] / cell + 0.5), "c": 2 * sig * sig,
                  "d": float(w)} for p, w in ((p1, rng.uniform(0.4, 0.6)), (p2, rng.uniform(0.4, 0.6)))]
        prior = {"kind": "gaussian_mixture", "components": comps}
        start = mid + rng.uniform(-3000, 3000, size=2)
    elif family == "uniform":
        prior = {"kind": "grid", "values": np.ones((N_CELLS, N_CELLS)).tolist()}
        start = rng.uniform(3000, SIZE_M - 3000, size=2)
    else:
        d = json.loads((ROOT / "scenarios" / f"scenario-{family[-1]}.json").read_text())
        d.pop("target", None)
        d["name"] = f"{family}-{k}"
        return d
    base["prior"] = prior
    base["start"] = {"x_m": float(start[0]), "y_m": float(start[1]), "heading_deg": float(rng.uniform(0, 360))}
    return base


def hash_family(family: str) -> int:
    return sum((i + 1) * ord(ch) for i, ch in enumerate(family))


def draw_targets(s: Scenario, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 2)`` targets from the prior: a cell by its probability, uniform inside it (outside obstacles)."""
    cells = prior_cells(s)
    a = s.area
    dx, dy = a.width_m / a.nx, a.height_m / a.ny
    from shapely.geometry import Point, Polygon
    polys = [Polygon(o.polygon_m) for o in s.obstacles]
    out: list[tuple[float, float]] = []
    flat = cells.ravel() / cells.sum()
    while len(out) < n:
        idx = int(rng.choice(flat.size, p=flat))
        j, i = divmod(idx, a.nx)
        x, y = (i + rng.uniform()) * dx, (j + rng.uniform()) * dy
        if not any(p.contains(Point(x, y)) for p in polys):
            out.append((x, y))
    return np.array(out)


def detection_times(plan: MissionPlan, targets: np.ndarray, rs_m: float, cap_s: float) -> list[float | None]:
    """First time any vehicle has each target within ``rs_m`` (``None``: not by the cap)."""
    pos = np.stack([plan.trajectories[n][:, 1:3] for n in ("leader", "follower_1", "follower_2")])  # (3, T, 2)
    t = plan.trajectories["leader"][:, 0]
    res: list[float | None] = []
    for tx, ty in targets:
        d = np.hypot(pos[..., 0] - tx, pos[..., 1] - ty).min(axis=0)
        hit = np.flatnonzero((d <= rs_m) & (t <= cap_s))
        res.append(float(t[hit[0]]) if hit.size else None)
    return res


def run_instance(job: tuple[str, int, int] | tuple[str, int, int, int | None]) -> dict[str, Any]:
    family, k, n_targets = job[:3]
    route_clusters = job[3] if len(job) > 3 else None
    d = build_instance(family, k)
    if route_clusters is not None:  # MTS's tail over a route of the belief's clusters (planner.route); 0: soft-min
        d.setdefault("planning", {})["cost_to_go_route_clusters"] = route_clusters
    d["stop"] = {"mode": "segments", "segments": 1000, "time_cap_s": 200000.0}
    s_full = Scenario.model_validate(d)
    t0 = time.process_time()
    sweep_full = plan_lawnmower(s_full)
    cap = float(sweep_full.duration_s)
    d["stop"]["time_cap_s"] = cap
    s = Scenario.model_validate(d)
    targets = draw_targets(s, n_targets, np.random.default_rng([hash_family(family), k, 7]))
    rs = s.uav.sensor_radius_m
    out: dict[str, Any] = {"family": family, "instance": k, "cap_s": cap, "targets": targets.tolist(),
                           "times": {}, "stop_reason": {}, "cpu_s": {}}
    for m in METHODS:
        c0 = time.process_time()
        if m == "mts":
            plan = plan_mission(s, "acor", np.random.default_rng(k), seed=k)
        elif m == "lawnmower":
            plan = sweep_full
        else:
            plan = plan_baseline(s, m)
        out["times"][m] = detection_times(plan, targets, rs, cap)
        out["stop_reason"][m] = plan.stop_reason
        out["cpu_s"][m] = time.process_time() - c0
    out["cpu_total_s"] = time.process_time() - t0
    return out


def _stats(times: list[float | None], cap: list[float]) -> dict[str, float]:
    v = np.array([c if t is None else t for t, c in zip(times, cap, strict=True)])
    return {"found": float(np.mean([t is not None for t in times])), "median_s": float(np.median(v)),
            "p90_s": float(np.quantile(v, 0.9))}


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    cases: list[dict[str, Any]] = []
    for r in results:
        for i in range(len(r["targets"])):
            cases.append({"family": r["family"], "instance": r["instance"], "target": i, "cap_s": r["cap_s"],
                          **{m: r["times"][m][i] for m in METHODS}})
    summary: dict[str, Any] = {}
    for fam in [*dict.fromkeys(c["family"] for c in cases), "overall"]:
        sel = [c for c in cases if fam == "overall" or c["family"] == fam]
        caps = [c["cap_s"] for c in sel]
        row: dict[str, Any] = {"cases": len(sel)}
        for m in METHODS:
            row[m] = _stats([c[m] for c in sel], caps)
        ratios = []
        for c in sel:
            mts = c["cap_s"] if c["mts"] is None else c["mts"]
            best = min(c["cap_s"] if c[b] is None else c[b] for b in BASELINE_METHODS)
            ratios.append(mts / best if best > 0 else 1.0)
        row["ratio_mts_to_best_baseline_median"] = float(np.median(ratios))
        row["ratio_mts_to_best_baseline_p90"] = float(np.quantile(ratios, 0.9))
        best_median = min(row[b]["median_s"] for b in BASELINE_METHODS)
        row["mts_median_over_best_baseline_median"] = row["mts"]["median_s"] / best_median
        summary[fam] = row
    return {"cases": cases, "summary": summary}


TIDY_COLUMNS = ("family", "instance", "target", "method", "seed", "cap_s", "found", "detection_t_s", "stop_reason")


def tidy_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per case (family x instance x target) x method x seed (the instance's planning seed)."""
    rows = []
    for r in sorted(results, key=lambda r: (FAMILIES.index(r["family"]), r["instance"])):
        for i in range(len(r["targets"])):
            for m in METHODS:
                t = r["times"][m][i]
                rows.append({"family": r["family"], "instance": r["instance"], "target": i, "method": m,
                             "seed": r["instance"], "cap_s": r["cap_s"], "found": t is not None,
                             "detection_t_s": t, "stop_reason": r["stop_reason"][m]})
    return rows


def curve_dominance(cases: list[dict[str, Any]]) -> dict[str, int]:
    """Per baseline: the largest shortfall (in cases) of MTS's found-count curve below it over time."""
    grid = np.linspace(0, max(c["cap_s"] for c in cases), 400)
    found = {m: np.array([sum(1 for c in cases if c[m] is not None and c[m] <= t) for t in grid])
             for m in METHODS}
    return {b: int(max(0, (found[b] - found["mts"]).max())) for b in BASELINE_METHODS}


def plot(cases: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tmax = max(c["cap_s"] for c in cases)
    grid = np.linspace(0, tmax, 500)
    fig, ax = plt.subplots(figsize=(8, 5))
    for m in METHODS:
        f = [np.mean([c[m] is not None and c[m] <= t for c in cases]) for t in grid]
        ax.plot(grid / 60.0, f, label=m)
    ax.set_xlabel("time [min]")
    ax.set_ylabel("fraction of targets found")
    ax.set_title(f"search effectiveness, {len(cases)} cases")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _git() -> dict[str, Any]:
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True).stdout.split("\n")
        return {"commit": head, "dirty": [ln[3:] for ln in dirty if ln.strip()]}
    except OSError:
        return {}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=4, help="prior instances per family")
    ap.add_argument("--first-instance", type=int, default=0,
                    help="first instance index (e.g. 100 for a held-out set; the scored cases are 0..instances-1)")
    ap.add_argument("--targets", type=int, default=5, help="targets per instance")
    ap.add_argument("--route-clusters", type=int, choices=range(6), default=None,
                    help="planning.cost_to_go_route_clusters for MTS (planner.route; default: the scenario's)")
    ap.add_argument("--families", default=",".join(FAMILIES))
    add_study_arguments(ap)
    ap.add_argument("--jobs", dest="workers", type=int, help="same as --workers (kept for old command lines)")
    ap.add_argument("--out-dir", type=Path, default=ROOT / "benchmarks" / "results")
    args = ap.parse_args()
    fams = [f.strip() for f in args.families.split(",") if f.strip()]
    bad = [f for f in fams if f not in FAMILIES]
    if bad:
        print(f"--families: unknown {bad}; expected some of {','.join(FAMILIES)}", file=sys.stderr)
        return 2

    tasks = [StudyTask(f"{f}-{k}", run_instance, ((f, k, args.targets, args.route_clusters),), case={"family": f, "instance": k}, seed=k)
             for f in fams for k in range(args.first_instance, args.first_instance + args.instances)]
    t0 = time.perf_counter()
    try:
        outcome = run_study(tasks, study_settings(args, "instances"), warmup=warm_planner_kernels)
    except OSError as exc:
        print(exc, file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    for f in outcome.failures:
        print(f.line(), file=sys.stderr)
    results: list[dict[str, Any]] = list(outcome.results.values())
    if not results:
        print("no instance completed", file=sys.stderr)
        return 1
    out = summarise(results)
    out["dominance_shortfall_cases"] = curve_dominance(out["cases"])
    out["meta"] = {"instances_per_family": args.instances, "first_instance": args.first_instance,
                   "route_clusters": args.route_clusters, "targets_per_instance": args.targets,
                   "families": fams, "wall_s": wall, "workers": outcome.workers,
                   "failed": [{"key": f.key, **f.case, "seed": f.seed, "error": f.error} for f in outcome.failures], "cpu_s": sum(r["cpu_total_s"] for r in results),
                   "git": _git(), "nproc": os.cpu_count(),
                   "per_instance": [{k: r[k] for k in ("family", "instance", "cap_s", "stop_reason", "cpu_s")}
                                    for r in results]}
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "search_effectiveness.json").write_text(json.dumps(out, indent=1) + "\n")
    write_tidy(tidy_rows(results), TIDY_COLUMNS, args.out_dir / "search_effectiveness")
    plot(out["cases"], args.out_dir / "search_effectiveness.png")
    hdr = f"{'family':<10} {'n':>4} " + " ".join(f"{m[:14]:>26}" for m in METHODS) + "  MTS/best(med)"
    print(hdr)
    print(f"{'':<10} {'':>4} " + " ".join(f"{'found  med_s  p90_s':>26}" for _ in METHODS))
    for fam, row in out["summary"].items():
        cells = " ".join(f"{row[m]['found']:>8.2f} {row[m]['median_s']:>8.0f} {row[m]['p90_s']:>8.0f}"
                         for m in METHODS)
        print(f"{fam:<10} {row['cases']:>4} {cells}  {row['ratio_mts_to_best_baseline_median']:.2f}")
    print(f"MTS found-curve shortfall below each baseline (max cases): {out['dominance_shortfall_cases']}")
    print(f"{len(out['cases'])} cases, wall {wall:.0f} s, cpu {out['meta']['cpu_s']:.0f} s; wrote "
          f"{args.out_dir}/search_effectiveness.{{json,csv,parquet,png}}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
