"""Where ACO_R+ spends its budget: evaluations, feasibility and gains per phase (issue 18).

Why: to improve an optimiser at a fixed budget one must know which of its phases pays.  For each
captured problem and held-out seeds (default 100-109) this runs ACO_R+ at the nominal budget and
attributes every evaluated candidate to its phase - the initial archive, the heuristic, kernel and
exploring ants of an ACO_R iteration (``aco-div``: the iterations with floored sigma after a burst),
the stagnation bursts (scan batch included) and the final refinement - and prints per seed the
evaluations, the feasible share, the summed improvement of the archive's best it produced and how
many of its candidates entered the archive.

Usage: ``nice -n 15 python benchmarks/optimizer_phases.py [--problems II-seg3,I-seg0] [--first 100]
[--seeds 10] [--ring]``
"""

from __future__ import annotations

import argparse
import collections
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


class PhaseTraced(ACORPlus):
    """ACO_R+ that books every evaluated candidate to the phase that proposed it."""

    def setup(self, problem: Any) -> None:
        super().setup(problem)
        self.log: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0.0, 0.0, 0.0])
        self._kind = "archive"

    def ask(self) -> np.ndarray:
        if self.state.iteration == 0:
            self._kind = "archive"
        elif self._burst > 0:
            self._kind = "burst"
        elif self._refining():
            self._kind = "refine"
        else:
            self._kind = "aco-div" if self._diverse > 0 else "aco"
        return super().ask()

    def tell(self, x: np.ndarray, f: np.ndarray) -> None:
        before = float(self.archive_f[0]) if self.archive_f.size else np.inf
        worst = float(self.archive_f[-1]) if self.archive_f.size >= self.K else np.inf
        parts = {self._kind: slice(0, x.shape[0])}
        if self._kind.startswith("aco"):
            n_e = int(round(self.explore_fraction * self.H))
            parts = {"heuristic": slice(0, self._n_h), self._kind: slice(self._n_h, self.H - n_e),
                     "explore": slice(self.H - n_e, x.shape[0])}
        for name, sl in parts.items():
            ff = f[sl]
            if ff.size == 0:
                continue
            row = self.log[name]
            row[0] += ff.size
            row[1] += float(np.isfinite(ff).sum())
            m = float(np.min(ff))
            if np.isfinite(before) and m < before:
                row[2] += before - m
            row[3] += float((ff < worst).sum())
        super().tell(x, f)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--problems", default="")
    ap.add_argument("--first", type=int, default=100)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--ring", action="store_true")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.first < 0:
        print("--seeds: expected >= 1; --first: expected >= 0", file=sys.stderr)
        return 2
    problems = standard_problems() + (ring_problems() if args.ring else [])
    if args.problems:
        problems = [p for p in problems if p.name in args.problems.split(",")]
    for cp in problems:
        a = cp.scenario.acor
        budget = a.archive_size + a.new_solutions * a.iterations
        total: dict[str, np.ndarray] = collections.defaultdict(lambda: np.zeros(4))
        js = []
        for seed in range(args.first, args.first + args.seeds):
            bp = Budgeted(cp.build(), budget)
            algo = PhaseTraced(a.archive_size, a.new_solutions, a.xi, a.q, a.heuristic_percent,
                               np.random.default_rng(seed), budget)
            try:
                minimize(bp, algo, MaxIterations(10**6))
            except NoFeasibleSolution:
                pass
            js.append(bp.best)
            for k, v in algo.log.items():
                total[k] += np.asarray(v)
        print(f"{cp.name}: budget {budget}, median best J {np.median(js):.3f} (seeds {args.first}-"
              f"{args.first + args.seeds - 1})")
        for k, v in total.items():
            print(f"  {k:9s} evaluations/seed {v[0] / args.seeds:6.1f}  feasible {v[1] / max(v[0], 1):4.2f}  "
                  f"gain of the best/seed {v[2] / args.seeds:7.3f}  archive entries/seed {v[3] / args.seeds:6.1f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
