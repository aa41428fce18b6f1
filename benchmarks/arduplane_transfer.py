"""Upload + verify of the scenario-1 plan's three missions on real ArduPlane SITL: adaptive vs fixed timers.

What is timed, per repetition: ``gcs.mission.fleet_upload.upload_and_verify`` of the three
missions that ``mts-gcs plan scenarios/scenario-1.json --seed 1`` gives (home, take-off,
trajectory, loiter per vehicle) to three ArduPlane SITL instances at once, over their TCP
SERIAL0, fresh :class:`~gcs.link.connection.MavLink` per repetition (so each run starts
without a round-trip estimate, as a new GCS session would):

* **adaptive** (the default): RTT-adaptive timers (``gcs.protocol.rtt``), upload push
  (ArduPilot heartbeat), download window 5;
* **fixed**: ``TransferConfig(adaptive_timers=False)`` and a one-request download
  (``download_window=1``), i.e. the spec's fixed timers as before issue 16.

The two modes alternate repetition by repetition on the same fleet (``--speedup 1``: wall
time is the autopilot's time, its 1 s item re-request timer included).  Loopback TCP loses
nothing, so this measures the pipelining and the per-message cost against the real
autopilot, not loss recovery (that is ``benchmarks/upload_speed.py`` on the stub).

Run ``python benchmarks/arduplane_transfer.py`` from the repository root (~2 minutes);
results go to ``benchmarks/results/arduplane_transfer.json``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
for extra in (ROOT, ROOT / "tests"):
    if str(extra) not in sys.path:
        sys.path.insert(0, str(extra))
os.environ.setdefault("MAVLINK20", "1")

from arduplane_sitl import ENV_BINARY, arduplane_fleet, find_binary, formation_homes, mts_gcs, origin_for  # noqa: E402

from gcs.files.atomic import atomic_write_text  # noqa: E402
from gcs.geo.local_frame import GeoOrigin, LocalFrame  # noqa: E402
from gcs.link.connection import MavLink  # noqa: E402
from gcs.mission.fleet_upload import DEFAULT_DOWNLOAD_CONFIG, upload_and_verify  # noqa: E402
from gcs.mission.from_plan import missions_from_plan  # noqa: E402
from gcs.mission.options import MissionOptions  # noqa: E402
from gcs.protocol import MissionItemInt, TransferConfig  # noqa: E402

SCENARIO = ROOT / "scenarios" / "scenario-1.json"
RESULTS = ROOT / "benchmarks" / "results" / "arduplane_transfer.json"
MODES = ("adaptive", "fixed")


def scenario_missions(scenario_path: Path = SCENARIO, seed: int = 1) -> tuple[dict[str, Any], list[str],
                                                                              list[list[MissionItemInt]]]:  # fmt: skip
    """The scenario, its vehicle names and their missions, from ``mts-gcs plan``."""
    scenario = dict(json.loads(scenario_path.read_text()))
    with tempfile.TemporaryDirectory(prefix="h16-plan-") as tmp:
        out = Path(tmp) / "plan.json"
        r = mts_gcs("plan", str(scenario_path), "--seed", str(seed), "--out", str(out), "--quiet")
        if r.returncode != 0:
            raise RuntimeError(f"mts-gcs plan failed: {r.stderr.strip()[-400:]}")
        plan = json.loads(out.read_text())
    origin = origin_for(scenario)
    by_name = missions_from_plan(plan, LocalFrame(GeoOrigin(*origin)), MissionOptions())
    names = list(by_name)
    return scenario, names, [list(by_name[n]) for n in names]


def configs(mode: str) -> dict[str, TransferConfig]:
    """``upload_and_verify`` keyword arguments of a mode (empty: the defaults, adaptive)."""
    if mode == "fixed":
        return {"upload_config": TransferConfig(adaptive_timers=False),
                "download_config": replace(DEFAULT_DOWNLOAD_CONFIG, adaptive_timers=False, download_window=1)}  # fmt: skip
    return {}


async def one_run(urls: list[str], names: list[str], missions: list[list[MissionItemInt]], mode: str) -> dict[str, Any]:
    links = [MavLink(url, name=name) for url, name in zip(urls, names, strict=True)]
    try:
        for link in links:
            await link.open()
        for link in links:
            await link.wait_heartbeat(30.0)
        t0 = time.perf_counter()
        result = await upload_and_verify(links, missions, names=names, **configs(mode))
        wall = time.perf_counter() - t0
    finally:
        for link in links:
            await link.close()
    return {
        "mode": mode,
        "wall_s": wall,
        "ok": result.ok,
        "vehicles": [
            {"name": v.name, "items": v.mission_count, "ok": v.ok, "upload_s": v.upload_s, "verify_s": v.verify_s,
             "attempts": [(a.phase, a.result.value) for a in v.attempts], "rtt": v.rtt, "detail": v.summary()}
            for v in result.vehicles
        ],  # fmt: skip
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--reps", type=int, default=3, help="repetitions per mode (alternating), default 3")
    ap.add_argument("--speedup", type=float, default=1.0, help="SITL speed-up (default 1: real time)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    if args.reps < 1 or not 0.1 <= args.speedup <= 20:
        ap.error(f"--reps >= 1 and --speedup in [0.1, 20] expected, got {args.reps}, {args.speedup}")
    binary = find_binary()
    if binary is None:
        print(f"ArduPlane SITL not found: set {ENV_BINARY}=/path/to/arduplane", file=sys.stderr)
        return 2
    scenario, names, missions = scenario_missions()
    homes = formation_homes(scenario, origin_for(scenario))
    print(f"scenario-1 plan: {', '.join(f'{n} {len(m)} items' for n, m in zip(names, missions, strict=True))}; "
          f"ArduPlane SITL x3, speed-up {args.speedup:g}", flush=True)  # fmt: skip
    runs: list[dict[str, Any]] = []
    with arduplane_fleet(homes, speedup=args.speedup, ready=False, binary=binary) as fleet:
        fleet.wait_ready(prearm=False)  # EKF origin set: past the boot NO_SPACE window
        for rep in range(args.reps):
            for mode in MODES if rep % 2 == 0 else MODES[::-1]:
                run = asyncio.run(one_run(fleet.urls, names, missions, mode))
                runs.append(run)
                split = ", ".join(f"{v['name']} {v['upload_s']:.2f}/{v['verify_s']:.2f}" for v in run["vehicles"])
                print(f"  rep {rep + 1} {mode:8s}: {run['wall_s']:.2f} s, ok={run['ok']} (upload/verify {split})",
                      flush=True)  # fmt: skip
    summary: dict[str, Any] = {}
    for mode in MODES:
        walls = [r["wall_s"] for r in runs if r["mode"] == mode]
        vs = [v for r in runs if r["mode"] == mode for v in r["vehicles"]]
        summary[mode] = {
            "median_s": statistics.median(walls), "min_s": min(walls), "max_s": max(walls),
            "all_ok": all(r["ok"] for r in runs if r["mode"] == mode),
            "median_upload_s": statistics.median(v["upload_s"] for v in vs),
            "median_verify_s": statistics.median(v["verify_s"] for v in vs),
        }  # fmt: skip
    for mode, s in summary.items():
        print(f"{mode:8s}: median {s['median_s']:.2f} s ({s['min_s']:.2f}-{s['max_s']:.2f}), upload "
              f"{s['median_upload_s']:.2f} s, verify {s['median_verify_s']:.2f} s per vehicle, ok={s['all_ok']}")  # fmt: skip
    out = {
        "what": "upload + verify of the scenario-1 plan's 3 missions on 3 ArduPlane SITL (TCP loopback)",
        "items": dict(zip(names, [len(m) for m in missions], strict=True)),
        "speedup": args.speedup,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "loadavg": os.getloadavg()},
        "summary": summary,
        "runs": runs,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
