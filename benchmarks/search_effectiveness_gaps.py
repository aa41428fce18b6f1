"""Where MTS's found curve falls below a baseline's: per family, the cases only one side has found by t.

Reads a ``search_effectiveness.json`` (``benchmarks/search_effectiveness.py``) and prints, for each
time in ``--times`` and each baseline, per family the cases the baseline has found by then and MTS
has not ("base-only") and the reverse ("mts-only"); their difference summed over families is the
curve's shortfall at that time.  Also the largest shortfall over a fine time grid and where it is,
and, with ``--compare OTHER.json`` (same cases), MTS's finds by each time in OTHER -> this file.

Usage: ``python benchmarks/search_effectiveness_gaps.py [benchmarks/results/search_effectiveness.json]
[--times 150,225,481,3000,6600] [--compare OTHER.json]``
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BASELINES = ("lawnmower", "expanding-square", "sector")


def _found(c: dict[str, Any], m: str, t: float) -> bool:
    return c[m] is not None and c[m] <= t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", nargs="?", type=Path, default=ROOT / "benchmarks/results/search_effectiveness.json")
    ap.add_argument("--times", default="150,225,481,3000,6600")
    ap.add_argument("--compare", type=Path, default=None)
    args = ap.parse_args()
    try:
        cases = json.loads(args.results.read_text())["cases"]
        times = [float(x) for x in args.times.split(",") if x.strip()]
    except (OSError, ValueError, KeyError) as exc:
        print(f"results/--times: cannot read ({exc})", file=sys.stderr)
        return 2
    for t in times:
        for b in BASELINES:
            base = collections.Counter(c["family"] for c in cases if _found(c, b, t) and not _found(c, "mts", t))
            mts = collections.Counter(c["family"] for c in cases if _found(c, "mts", t) and not _found(c, b, t))
            print(f"t {t:6.0f} s {b:<17} shortfall {sum(base.values()) - sum(mts.values()):3d}  "
                  f"base-only {dict(base)}  mts-only {dict(mts)}")
    grid = np.linspace(0.0, max(c["cap_s"] for c in cases), 800)
    for b in BASELINES:
        diff = np.array([sum(_found(c, b, t) for c in cases) - sum(_found(c, "mts", t) for c in cases)
                         for t in grid])
        i = int(np.argmax(diff))
        print(f"largest shortfall below {b}: {int(diff[i])} cases at {grid[i]:.0f} s")
    if args.compare is not None:
        key = lambda c: (c["family"], c["instance"], c["target"])  # noqa: E731
        other = {key(c): c for c in json.loads(args.compare.read_text())["cases"]}
        both = [c for c in cases if key(c) in other]
        row = " ".join(f"{t:.0f}: {sum(_found(other[key(c)], 'mts', t) for c in both)} -> "
                       f"{sum(_found(c, 'mts', t) for c in both)}" for t in times)
        print(f"MTS finds by t over {len(both)} common cases, {args.compare.name} -> {args.results.name}: {row}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
