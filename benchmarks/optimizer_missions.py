"""Whole missions planned with each optimiser on seeds 1-10: mission ET, detection, segment J (issue 18).

Why: a better segment optimum is not a better mission when the receding-horizon objective cannot
see the state a segment ends in (scenario I); this measures what the issue's "mission ET not worse
than today's on seeds 1-10" and "scenario II found in <= 260 s (seed 1)" ask, per seed, so a change
of optimiser can be judged on missions and not only on captured segment problems.

Usage: ``nice -n 15 python benchmarks/optimizer_missions.py [--scenarios scenario-1,scenario-2]
[--optimizers acor,acor+] [--seeds 10] [--out benchmarks/results/optimizer_missions.json]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs.files.scenario import load_scenario  # noqa: E402
from planner.optim import NAMES  # noqa: E402
from planner.search import plan_mission  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", default="scenario-1,scenario-2")
    ap.add_argument("--optimizers", default="acor,acor+")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--out", default="benchmarks/results/optimizer_missions.json")
    args = ap.parse_args(argv)
    opts = args.optimizers.split(",")
    bad = [o for o in opts if o not in NAMES]
    if bad or args.seeds < 1:
        print(f"--optimizers: expected some of {','.join(NAMES)}, got {bad}; --seeds: expected >= 1", file=sys.stderr)
        return 2
    out: dict[str, dict[str, list[dict[str, object]]]] = {}
    for name in args.scenarios.split(","):
        path = ROOT / "scenarios" / f"{name}.json"
        if not path.exists():
            print(f"--scenarios: no scenarios/{name}.json", file=sys.stderr)
            return 2
        sc = load_scenario(path)
        out[name] = {}
        for opt in opts:
            rows: list[dict[str, object]] = []
            for seed in range(1, args.seeds + 1):
                t0 = time.perf_counter()
                p = plan_mission(sc, opt, np.random.default_rng(seed), seed)
                rows.append({"seed": seed, "mission_et_s": p.mission_et_s,
                             "found_s": p.detection.t_s if p.detection is not None else None,
                             "segment_J": [s.J for s in p.segments],
                             "segment_evaluations": [s.n_evaluations for s in p.segments],
                             "wall_s": time.perf_counter() - t0, "stop_reason": p.stop_reason})
                r = rows[-1]
                print(f"{name} {opt} seed {seed}: ET {p.mission_et_s:.1f} s, found {r['found_s']}, "
                      f"segment J {np.round(r['segment_J'], 1).tolist()}", flush=True)
            out[name][opt] = rows
            print(f"{name} {opt}: mean ET {np.mean([r['mission_et_s'] for r in rows]):.1f} s", flush=True)
    dest = Path(args.out)
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps({"written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "results": out},
                               default=float))
    print(f"wrote {dest}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
