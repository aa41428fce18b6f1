"""ACO_R+ variants on the captured segment problems, on held-out seeds (issue 18).

Why: a change to ACO_R+ must be chosen on seeds the scored benchmark (``optimizer_peers.py``,
seeds 0-9) never sees, or it is tuned to them.  This runs each variant (keyword overrides of
:class:`planner.optim.ACORPlus`) at the scenario's nominal budget on seeds ``--first``..``--first +
--seeds - 1`` (default 100-129) and prints the median best J and its gap to the best J known from
``benchmarks/results/optimizer_peers*.json`` (any method, seeds 0-9).  ``--ring`` adds the three
distance-rings problems as a second check.

Usage: ``nice -n 15 python benchmarks/optimizer_variants.py [--first 100] [--seeds 30] [--ring]``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from optimizer_capture import ring_problems, standard_problems  # noqa: E402
from optimizer_peer_methods import Budgeted  # noqa: E402

from planner.optim import ACORPlus, MaxIterations, minimize  # noqa: E402
from planner.optim.base import NoFeasibleSolution  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},  # ACO_R+ as shipped: compass bursts + refinement, coordinate scans, projected local moves
    "pass2": {"scan_points": 0, "clip_local": False},  # the second pass's ACO_R+ (no scans, reflected moves)
    "scan-reflect": {"clip_local": False},  # scans, local moves reflected into the bounds
    "clip-noscan": {"scan_points": 0},  # projected local moves, no scans
    "scan24": {"scan_points": 24},
    "scan+lines4": {"scan_lines": 4},  # 4 random-direction lines added to every scan
    "scan+bounds": {"scan_bounds": True},  # every scan includes both bounds exactly
    "archive-near0.5": {"archive_local": 0.5},  # half of each archive redraw near the feasible found so far
    "refine0.3": {"refine_fraction": 0.3},
    "stall2": {"stall_iterations": 2},
    "no-explore": {"explore_fraction": 0.0},
    "cma": {"local": "cma"},  # CMA-ES for bursts and refinement (planner/optim/cma_local.py)
    "archive<=20%": {"archive_fraction": 0.2},  # the initial archive's redraws stop at 20 % of the budget
    "adaptive-h": {"adaptive_heuristic": True},  # heuristic ants' share follows their archive entry rate
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--first", type=int, default=100)
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--ring", action="store_true")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.first < 0:
        print("--seeds: expected >= 1; --first: expected >= 0", file=sys.stderr)
        return 2
    sets = [("optimizer_peers.json", standard_problems())]
    if args.ring:
        sets.append(("optimizer_peers_ring.json", ring_problems()))
    print(f"median best J over seeds {args.first}-{args.first + args.seeds - 1} (gap % to the best known J)")
    for ref_file, problems in sets:
        ref = json.loads((RESULTS / ref_file).read_text())["summary"]
        for cp in problems:
            a = cp.scenario.acor
            budget = a.archive_size + a.new_solutions * a.iterations
            best_known = float(ref[cp.name]["best_known_J"])
            peers = {m: v["median_J"] for m, v in ref[cp.name]["methods"].items() if not m.startswith("acor")}
            top = min(peers, key=lambda m: peers[m])
            cells = []
            for name, kw in VARIANTS.items():
                js = []
                for seed in range(args.first, args.first + args.seeds):
                    bp = Budgeted(cp.build(), budget)
                    algo = ACORPlus(a.archive_size, a.new_solutions, a.xi, a.q, a.heuristic_percent,
                                    np.random.default_rng(seed), budget, **kw)
                    try:
                        minimize(bp, algo, MaxIterations(10**6))
                    except NoFeasibleSolution:
                        pass
                    js.append(bp.best)
                med = float(np.median(js))
                cells.append(f"{name} {med:.3f} ({100 * (med - best_known) / abs(best_known):+.2f})")
            print(f"{cp.name}: budget {budget}, best known {best_known:.3f}, best peer median (seeds 0-9) "
                  f"{top} {peers[top]:.3f}\n  " + "\n  ".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
