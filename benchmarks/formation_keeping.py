"""Formation keeping, old law (``lag``) next to new (``slot``), on the stub and on ArduPlane SITL, in wind (issue 12).

Why: the figures issue 12 asks for, side by side, from one command, measured exactly as the tests
assert them:

* stub rows: :func:`formation_simtime.fly_simtime` (``tests/formation_simtime.py``, what
  ``tests/test_formation_wind_simtime.py`` asserts): scenario II, 20 segments, stub ArduPlane
  profile + ArduPlane dynamics (6 s speed lag, roll lag), wind from 250 deg in the scenario's
  ``wind`` block (the planner plans for it), seed 1, simulated time: deterministic, ~35 s wall;
* plain rows (``--plain``): the same on the plain stub (``mts-gcs demo``'s airframe: 1 s speed lag,
  instant roll; the slot law told that lag);
* ArduPlane rows (``--arduplane``): :func:`formation_arduplane.fly_arduplane`
  (``tests/formation_arduplane.py``, what ``tests/test_arduplane_formation.py`` asserts):
  ``scenarios/arduplane.json`` (24 segments, 22 m/s) on three fresh ArduPlane SITL instances at
  speed-up 4, ``SIM_WIND_SPD``/``SIM_WIND_DIR`` 270 and the same ``wind`` block; ~2 min wall a run,
  one fleet at a time.  Their figures leave out the SITL pace faults (``left out``: share of the
  flight; ``all p95 %``: the distance figure over the whole flight).

Per run: follower distance error p95 (% of d_LF, pooled), share of time with the azimuth in
[28, 92] deg, along-track slot error p95 per follower as the ``slot`` keeper measures it (the
``lag`` law keeps no such figure: "-"), all after the formation is established.  One PNG: per run,
distance error (%) and slot error (m) over time.

Usage: ``python benchmarks/formation_keeping.py [--winds 0,5,8] [--laws lag,slot] [--plain] [--arduplane]
[--out benchmarks/results/formation_keeping.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

NAMES = ("follower_1", "follower_2")


def run(fleet: str, wind: float, law: str, run_dir: Path) -> dict[str, Any]:
    t0 = time.monotonic()
    if fleet in ("stub", "plain"):
        from formation_simtime import fly_simtime

        f = fly_simtime(run_dir, wind, law, arduplane_dynamics=fleet == "stub")
    else:
        from formation_arduplane import fly_arduplane

        f = fly_arduplane(run_dir, wind, law)
    f["fleet"], f["wall_s"] = fleet, time.monotonic() - t0
    return f


def table(runs: list[dict[str, Any]]) -> str:
    lines = [f"{'fleet':<10}{'wind':>5} {'law':<5}{'segs':>5}{'dist p95 %':>11}{'az in':>7}{'slot p95 m f1/f2':>18}"
             f"{'all p95 %':>10}{'left out':>9}"]
    for f in runs:
        slot = "/".join("-" if f["slot_p95_m"].get(n) is None else f"{f['slot_p95_m'][n]:.0f}" for n in NAMES)
        extra = (f"{f['distance_p95_pct_all']:>10.1f}{f['excluded_share']:>9.2f}" if "excluded_share" in f
                 else f"{'':>10}{'':>9}")
        lines.append(f"{f['fleet']:<10}{f['wind_m_s']:>5g} {f['law']:<5}{f['segments']:>5}"
                     f"{f['distance_p95_pct']:>11.1f}{f['azimuth_inside']:>7.3f}{slot:>18}{extra}")
    return "\n".join(lines)


def plot(runs: list[dict[str, Any]], png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axs = plt.subplots(len(runs), 2, figsize=(12, 1.9 * len(runs)), squeeze=False)
    for (a, b), f in zip(axs, runs, strict=True):
        s = f["series"]
        for n in NAMES:
            a.plot(s["t_s"], s["distance_error_pct"][n], lw=0.6, label=n)
            h = np.array(s["slot_error_m"].get(n, [])).reshape(-1, 2)
            if len(h):
                b.plot(h[:, 0] - h[0, 0], h[:, 1], lw=0.6, label=n)
        a.axhspan(-10, 10, color="0.9")
        a.set_ylim(-30, 30)
        a.set_ylabel("dist err %", fontsize=7)
        b.axhspan(-50, 50, color="0.9")
        b.set_ylim(-150, 150)
        b.set_ylabel("slot err m", fontsize=7)
        title = f"{f['fleet']} wind {f['wind_m_s']:g} m/s, {f['law']}"
        a.set_title(title + ": distance error", fontsize=8)
        b.set_title(title + (": along-track slot error" if f["law"] == "slot" else ": (no slot figure)"), fontsize=8)
    axs[-1, 0].set_xlabel("vehicle s")
    axs[-1, 1].set_xlabel("vehicle s")
    axs[0, 0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(png, dpi=70)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--winds", default="0,5,8", help="wind speeds, m/s, comma-separated")
    ap.add_argument("--laws", default="lag,slot")
    ap.add_argument("--arduplane", action="store_true", help="also fly ArduPlane SITL (MTS_ARDUPLANE)")
    ap.add_argument("--plain", action="store_true",
                    help="also fly the plain stub (1 s speed lag, instant roll: mts-gcs demo's airframe)")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "formation_keeping.json")
    args = ap.parse_args()
    winds = [float(w) for w in args.winds.split(",") if w.strip()]
    laws = [x for x in args.laws.split(",") if x]
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    doc: dict[str, Any] = {"git": commit, "runs": []}
    fleets = ["stub"] + (["plain"] if args.plain else []) + (["arduplane"] if args.arduplane else [])
    with tempfile.TemporaryDirectory(prefix="formation-keeping-") as tmp:
        for fleet in fleets:
            for wind in winds:
                for law in laws:
                    print(f"{fleet} wind {wind:g} m/s law {law}", flush=True)
                    try:
                        doc["runs"].append(run(fleet, wind, law, Path(tmp) / f"{fleet}-{wind:g}-{law}" / "run"))
                    except Exception as exc:  # a failed run is reported, not hidden
                        print(f"   failed: {type(exc).__name__}: {exc}", flush=True)
                        doc.setdefault("failed", []).append({"fleet": fleet, "wind_m_s": wind, "law": law,
                                                             "error": f"{type(exc).__name__}: {exc}"})
                    args.out.parent.mkdir(parents=True, exist_ok=True)
                    args.out.write_text(json.dumps(doc, default=float) + "\n")
    print(table(doc["runs"]))
    if doc["runs"]:
        png = args.out.with_suffix(".png")
        plot(doc["runs"], png)
        print(f"wrote {png}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
