"""Formation keeping, old law (``lag``) vs new (``slot``), on the stub with ArduPlane-like dynamics and wind,
and on ArduPlane SITL (issue 12).

Why: the figures the issue asks for, side by side, from one command.  Each run
is ``mts-gcs fly scenarios/arduplane.json`` against three vehicles starting on
the ground at the formation's start slots (as ``benchmarks/arduplane_fly.py``
does), with ``--formation-law lag|slot``; the figures come from the run's
tlogs (wall-stamped reports paired on the GCS's clock) via
``arduplane_fly.figures``, taken after the first 60 s of vehicle time (the
formation forms after take-off):

* follower distance error p95 (% of d_LF) and the share of time within +-10 %;
* slot error p95 (m): distance to the planned slot placed on the flown leader;
* speed commands and unrecoverable episodes (``summary.json``).

The stub: :func:`sitl_stub.arduplane.arduplane_dynamics` (6 s speed lag, roll
lag) and a wind from ``--wind-from-deg`` (default 270, a westerly) at each of
``--winds`` m/s, positions at 10 Hz of vehicle time.  ArduPlane SITL (``--arduplane``, needs ``MTS_ARDUPLANE`` or
the shared binary): ``SIM_WIND_SPD``/``SIM_WIND_DIR``, base port
``--base-port`` (12760, SITL -I from it).  Writes JSON and a PNG of distance
error and slot error over time per run.

Stub rows in simulated time (``--stub-mode simtime``, the default): instead of the wall-clock
stub fleet above, :func:`formation_simtime.fly_simtime` (``tests/formation_simtime.py``, the
measurement ``tests/test_formation_wind_simtime.py`` asserts on): scenario II, 20 segments, stub
ArduPlane profile + ArduPlane dynamics, wind from 250 deg, seed 1; deterministic, ~30 s wall a run.
Their figures are the keeper's along-track slot error (not the tlog slot distance) and the share of
time with the azimuth in [28, 92] deg; no PNG for them.  ``--stub-mode wall`` flies the old way.

Usage: ``python benchmarks/formation_keeping.py [--winds 0,5,8] [--laws lag,slot] [--arduplane]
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

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "benchmarks"))
from arduplane_fly import BEHIND_M, figures, stub_starts_and_airframe, threaded_stub_fleet  # noqa: E402
from arduplane_sitl import ArduPlaneFleet, find_binary, formation_homes, origin_for, read_tlog, to_local  # noqa: E402

NAMES = ("leader", "follower_1", "follower_2")


def fly(scenario_path: Path, urls: list[str], origin: tuple[float, float, float], run_dir: Path,
        law: str, timeout_s: float) -> tuple[int, float]:
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "gcs.cli.main", "fly", str(scenario_path), "--vehicles", ",".join(urls),
                        f"--origin={origin[0]:.9f},{origin[1]:.9f},{origin[2]:g}", "--run-dir", str(run_dir),
                        "--formation-law", law],
                       capture_output=True, text=True, timeout=timeout_s, cwd=REPO)
    print("   ", r.stdout.splitlines()[0] if r.stdout else r.stderr[-300:], flush=True)
    return r.returncode, time.monotonic() - t0


def run_stub(scenario_path: Path, scenario: dict[str, Any], origin: tuple[float, float, float], speedup: float,
             run_dir: Path, law: str, wind_m_s: float, wind_from_deg: float, timeout_s: float) -> tuple[int, float]:
    from gcs.geo.local_frame import GeoOrigin
    from sitl_stub.arduplane import arduplane_dynamics
    from sitl_stub.dynamics import WindField
    from sitl_stub.server import SitlOptions

    homes = formation_homes(scenario, origin, behind_m=BEHIND_M)
    starts, params = stub_starts_and_airframe(homes, scenario, origin,
                                              wind=WindField(speed_m_s=wind_m_s, from_deg=wind_from_deg))
    params = arduplane_dynamics(params)
    # 10 Hz positions in vehicle time (what the GCS asks ArduPlane for; the kind stub streams at a wall rate)
    opts = SitlOptions(speedup=speedup, origin=GeoOrigin(*origin), starts=starts, params=params, rate_hz=10.0 * speedup,
                       legacy_mission_request=True, boot_no_space_s=2.0, arm_ready_s=2.0)
    with threaded_stub_fleet(opts) as urls:
        return fly(scenario_path, urls, origin, run_dir, law, timeout_s)


class _Fleet(ArduPlaneFleet):
    """The harness's fleet with this benchmark's SITL instance numbers (-I 40..): two SITLs with the
    same -I on one machine disturb each other, and other benchmarks use the low ones."""

    @property
    def instance_base(self) -> int:
        return 40


def run_arduplane(scenario_path: Path, scenario: dict[str, Any], origin: tuple[float, float, float],
                  speedup: float, run_dir: Path, law: str, wind_m_s: float, wind_from_deg: float,
                  base_port: int, timeout_s: float) -> tuple[int, float]:
    binary = find_binary()
    if binary is None:
        raise SystemExit("ArduPlane SITL not found: set MTS_ARDUPLANE=/path/to/arduplane")
    params = {"SIM_WIND_SPD": wind_m_s, "SIM_WIND_DIR": wind_from_deg} if wind_m_s else {}
    fleet = _Fleet(binary, formation_homes(scenario, origin, behind_m=BEHIND_M), speedup, params,
                           base_port=base_port)
    try:
        fleet.start()
        fleet.wait_ready()
        return fly(scenario_path, fleet.urls, origin, run_dir, law, timeout_s)
    finally:
        fleet.stop()


def series(run_dir: Path, origin: tuple[float, float, float], d_lf: float) -> dict[str, np.ndarray]:
    """Follower distance error (% of d_LF) over wall time from the run's tlogs (0.5 s grid)."""
    logs = {n: read_tlog(run_dir / "tlogs" / f"{n}.tlog").positions for n in NAMES}
    lo = max(p[0, 0] for p in logs.values())
    hi = min(p[-1, 0] for p in logs.values())
    grid = np.arange(lo, hi, 0.5)
    pos = {}
    for n, p in logs.items():
        xy = to_local(p[:, 1], p[:, 2], origin)
        pos[n] = np.stack([np.interp(grid, p[:, 0], xy[:, 0]), np.interp(grid, p[:, 0], xy[:, 1])], axis=1)
    out = {"t_s": grid - grid[0]}
    for n in NAMES[1:]:
        out[n] = 100.0 * (np.hypot(*(pos[n] - pos["leader"]).T) - d_lf) / d_lf
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "arduplane.json")
    ap.add_argument("--winds", default="0,5,8", help="wind speeds, m/s, comma-separated")
    ap.add_argument("--wind-from-deg", type=float, default=270.0)
    ap.add_argument("--laws", default="lag,slot")
    ap.add_argument("--stub-speedup", type=float, default=8.0)
    ap.add_argument("--stub-mode", choices=("simtime", "wall"), default="simtime")
    ap.add_argument("--arduplane", action="store_true", help="also fly ArduPlane SITL")
    ap.add_argument("--arduplane-winds", default=None, help="winds for ArduPlane (default: --winds)")
    ap.add_argument("--speedup", type=float, default=8.0, help="ArduPlane SITL speed-up")
    ap.add_argument("--base-port", type=int, default=12760)
    ap.add_argument("--timeout-s", type=float, default=1800.0)
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "formation_keeping.json")
    args = ap.parse_args()
    scenario = json.loads(args.scenario.read_text())
    origin = origin_for(scenario)
    d_lf = scenario.get("formation", {}).get("distance_m", 2 * scenario["uav"]["sensor_radius_m"])
    winds = [float(w) for w in args.winds.split(",") if w.strip()]
    ap_winds = [float(w) for w in (args.arduplane_winds or args.winds).split(",") if w.strip()]
    laws = args.laws.split(",")
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    doc: dict[str, Any] = {"scenario": str(args.scenario), "git": commit, "wind_from_deg": args.wind_from_deg,
                           "d_LF_m": d_lf, "runs": []}
    plots: list[tuple[str, dict[str, np.ndarray]]] = []
    fleets = [("stub", w) for w in winds] + ([("arduplane", w) for w in ap_winds] if args.arduplane else [])
    with tempfile.TemporaryDirectory(prefix="formation-keeping-") as tmp:
        for fleet, wind in fleets:
            for law in laws:
                run_dir = Path(tmp) / f"{fleet}-{wind:g}-{law}"
                print(f"{fleet} wind {wind:g} m/s law {law}", flush=True)
                if fleet == "stub" and args.stub_mode == "simtime":
                    from formation_simtime import fly_simtime

                    t0 = time.monotonic()
                    fig_s = fly_simtime(run_dir, wind, law)
                    doc["runs"].append({"fleet": "stub-simtime", "wind_m_s": wind, "law": law, "exit": 0,
                                        "wall_s": time.monotonic() - t0, "segments": fig_s["segments"],
                                        "simtime": fig_s})
                    args.out.parent.mkdir(parents=True, exist_ok=True)
                    args.out.write_text(json.dumps(doc, indent=2, default=float) + "\n")
                    continue
                if fleet == "stub":
                    rc, wall = run_stub(args.scenario, scenario, origin, args.stub_speedup, run_dir, law, wind,
                                        args.wind_from_deg, args.timeout_s)
                else:
                    rc, wall = run_arduplane(args.scenario, scenario, origin, args.speedup, run_dir, law, wind,
                                             args.wind_from_deg, args.base_port, args.timeout_s)
                entry: dict[str, Any] = {"fleet": fleet, "wind_m_s": wind, "law": law, "exit": rc, "wall_s": wall}
                try:
                    fig = figures(run_dir, scenario, origin, 60.0)
                    summary = json.loads((run_dir / "summary.json").read_text())
                    entry["segments"] = fig["summary"]["segments"]
                    entry["verdict"] = summary.get("verdict")
                    entry["formation_keeping"] = summary.get("formation_keeping")
                    entry["followers"] = {n: {k: fig["vehicles"][n].get(k) for k in (
                        "distance_error_p95_pct_of_dLF", "time_within_10pct_of_dLF", "slot_error_p95_m")}
                        for n in NAMES[1:]}
                    entry["leader_cross_track_p95_m"] = fig["vehicles"]["leader"].get("cross_track_p95_m")
                    plots.append((f"{fleet} wind {wind:g} {law}", series(run_dir, origin, d_lf)))
                except Exception as exc:  # a failed run is reported, not hidden
                    entry["error"] = f"{type(exc).__name__}: {exc}"
                doc["runs"].append(entry)
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(json.dumps(doc, indent=2, default=float) + "\n")
    print(f"{'fleet':<10}{'wind':>5} {'law':<5}{'exit':>5}{'segs':>5}" + "".join(
        f"{n + ' ' + k:>22}" for n in ("f1", "f2") for k in ("p95%", "in10%", "slot95m")))
    for e in doc["runs"]:
        if "simtime" in e:
            f = e["simtime"]
            slot = " ".join("-" if v is None else f"{v:.0f}" for v in f["slot_p95_m"].values()) or "-"
            print(f"{e['fleet']:<13}{e['wind_m_s']:>5g} {e['law']:<5} segs {e['segments']} distance p95 "
                  f"{f['distance_p95_pct']:.1f} % (pooled)  azimuth in [28, 92] {f['azimuth_inside']:.2f}  "
                  f"along-track slot p95 m {slot}")
            continue
        cells = ""
        for n in NAMES[1:]:
            f = e.get("followers", {}).get(n, {})
            for k, fmt in (("distance_error_p95_pct_of_dLF", "{:.1f}"), ("time_within_10pct_of_dLF", "{:.2f}"),
                           ("slot_error_p95_m", "{:.0f}")):
                val = f.get(k)
                cells += f"{'-' if val is None else fmt.format(val):>22}"
        print(f"{e['fleet']:<10}{e['wind_m_s']:>5g} {e['law']:<5}{e['exit']:>5}{e.get('segments', '-')!s:>5}{cells}")
    if plots:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axs = plt.subplots(len(plots), 1, figsize=(10, 2.2 * len(plots)), sharex=True, squeeze=False)
        for ax, (title, s) in zip(axs[:, 0], plots, strict=True):
            for n in NAMES[1:]:
                ax.plot(s["t_s"], s[n], lw=0.8, label=n)
            ax.axhspan(-10, 10, color="0.9")
            ax.set_ylabel("dist err %")
            ax.set_title(title, fontsize=9)
            ax.set_ylim(-60, 60)
        axs[-1, 0].set_xlabel("wall s since all three report")
        axs[0, 0].legend(fontsize=7)
        fig.tight_layout()
        png = args.out.with_suffix(".png")
        fig.savefig(png, dpi=80)
        print(f"wrote {png}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
