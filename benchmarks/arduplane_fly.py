"""The same scenario flown closed-loop on real ArduPlane SITL and on the stub, in one run (issue 9).

Both fleets start on the ground at the formation's start slots (the SITL homes,
the stub's start states), ``mts-gcs fly`` runs as a subprocess against each,
and per vehicle the figures come from the run's tlogs (wall-stamped reports,
as :mod:`tests.arduplane_sitl` reads them) and ``summary.json``:

* received position rate: ``GLOBAL_POSITION_INT`` per second of vehicle time
  (``time_boot_ms``) and per wall second, while in AUTO;
* leader cross-track p95: distance of the leader's reports to the planned
  leader track (all segments' trajectories joined);
* follower distance error p95 and the share of time within +-10 % of d_LF
  (wall-time pairing, 0.1 s grid);
* slot error p95: distance of a follower to its slot, the planned
  leader-to-follower offset (in the leader's heading frame, at the plan time
  of the leader's nearest planned point) placed on the leader's reported pose;
* items on the vehicle (max): largest ``MISSION_COUNT`` the GCS sent, and
  ``NO_SPACE`` answers; upload retries and failures from ``summary.json``;
* take-off: how far along the start heading from its home the vehicle was when
  ArduPlane left ``NAV_TAKEOFF`` (``MISSION_CURRENT`` past it), and how far it
  then flew back towards home (along that heading) in the next 60 s of vehicle
  time: a first waypoint behind the climb-out point makes a loop.

Usage: ``python benchmarks/arduplane_fly.py [--scenario scenarios/arduplane.json] [--speedup 8]
[--stub-speedup 8] [--behind-m 0] [--base-port B] [--no-stub] [--out benchmarks/results/arduplane_fly.json]``;
needs ``MTS_ARDUPLANE`` (or the shared binary beside the repo).  ``--behind-m`` moves every home
back along the start heading (the old work-around for the take-off loop).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))
from arduplane_sitl import (  # noqa: E402
    arduplane_fleet,
    find_binary,
    formation_homes,
    origin_for,
    read_tlog,
    takeoff_figures,
    tlog_figures,
    to_local,
)
from pymavlink import mavutil  # noqa: E402

NAMES = ("leader", "follower_1", "follower_2")


#: How far behind the start slots the homes are by default (m; benchmarks/formation_keeping.py uses it too).
BEHIND_M = 0.0

def fly(scenario_path: Path, urls: list[str], origin: tuple[float, float, float], run_dir: Path,
        timeout_s: float) -> tuple[int, float]:
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "gcs.cli.main", "fly", str(scenario_path), "--vehicles", ",".join(urls),
                        f"--origin={origin[0]:.9f},{origin[1]:.9f},{origin[2]:g}", "--run-dir", str(run_dir)],
                       capture_output=True, text=True, timeout=timeout_s, cwd=REPO)
    print(r.stdout.splitlines()[0] if r.stdout else r.stderr[-500:], flush=True)
    return r.returncode, time.monotonic() - t0


def _planned(run_dir: Path) -> dict[str, np.ndarray]:
    segs = sorted((run_dir / "segments").glob("segment_*.json"), key=lambda p: int(p.stem.split("_")[1]))
    out: dict[str, list[np.ndarray]] = {n: [] for n in NAMES}
    for p in segs:
        d = json.loads(p.read_text())
        for n in NAMES:
            out[n].append(np.asarray(d["trajectories"][n], dtype=float))
    return {n: np.concatenate(v) if v else np.empty((0, 5)) for n, v in out.items()}


def _nearest_on_polyline(pts: np.ndarray, line: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point to a polyline and the index of the nearest vertex (chunked, no shapely)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(1), 1e-12)
    dist = np.empty(len(pts))
    idx = np.empty(len(pts), dtype=int)
    for k in range(0, len(pts), 256):
        p = pts[k:k + 256, None, :]
        t = np.clip(((p - a) * ab).sum(2) / L2, 0.0, 1.0)
        d = np.hypot(*(a + t[..., None] * ab - p).transpose(2, 0, 1))
        j = d.argmin(1)
        dist[k:k + 256] = d[np.arange(len(j)), j]
        idx[k:k + 256] = j + np.rint(t[np.arange(len(j)), j]).astype(int)
    return dist, idx


def _vehicle_per_wall(tlog: Path) -> float:
    m = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    rows = []
    try:
        while (msg := m.recv_match(type="GLOBAL_POSITION_INT")) is not None:
            rows.append((msg._timestamp, msg.time_boot_ms / 1000.0))
    finally:
        m.close()
    return (rows[-1][1] - rows[0][1]) / (rows[-1][0] - rows[0][0])


def _rates_and_items(tlog: Path) -> dict[str, Any]:
    m = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    boots, walls, counts, no_space, mode = [], [], [], 0, None
    try:
        while True:
            msg = m.recv_match(type=["GLOBAL_POSITION_INT", "MISSION_COUNT", "MISSION_ACK", "HEARTBEAT"])
            if msg is None:
                break
            t = msg.get_type()
            if t == "HEARTBEAT" and msg.get_srcSystem() < 200 and msg.get_srcComponent() == 1:
                mode = msg.custom_mode
            elif t == "GLOBAL_POSITION_INT" and mode == 10 and (msg.lat or msg.lon):
                boots.append(msg.time_boot_ms / 1000.0)
                walls.append(msg._timestamp)
            elif t == "MISSION_COUNT" and msg.get_srcSystem() >= 200 and msg.mission_type == 0:
                counts.append(msg.count)
            elif t == "MISSION_ACK" and msg.get_srcSystem() < 200 and msg.type == 4:
                no_space += 1
    finally:
        m.close()
    span_v = boots[-1] - boots[0] if len(boots) > 1 else float("nan")
    span_w = walls[-1] - walls[0] if len(walls) > 1 else float("nan")
    return {"position_rate_hz_vehicle_time": (len(boots) - 1) / span_v if len(boots) > 1 else None,
            "position_rate_hz_wall": (len(walls) - 1) / span_w if len(walls) > 1 else None,
            "items_max": max(counts, default=0), "no_space_acks": no_space}


def figures(run_dir: Path, scenario: dict[str, Any], origin: tuple[float, float, float],
            settle_s: float = 0.0, homes: list[tuple[float, float, float, float]] | None = None
            ) -> dict[str, Any]:
    """Per-vehicle figures over the AUTO window, without its first ``settle_s`` of vehicle time."""
    d_lf = scenario.get("formation", {}).get("distance_m", 2 * scenario["uav"]["sensor_radius_m"])
    area = (scenario["area"]["width_m"], scenario["area"]["height_m"])
    summary = json.loads((run_dir / "summary.json").read_text())
    ind = tlog_figures(run_dir, origin, area, d_lf)
    lo, hi = ind["window_wall_s"]
    plan = _planned(run_dir)
    logs = {n: read_tlog(run_dir / "tlogs" / f"{n}.tlog") for n in NAMES}
    # vehicle seconds per wall second, from the leader's wall-stamped reports and their time_boot_ms
    ratio = _vehicle_per_wall(run_dir / "tlogs" / "leader.tlog") if settle_s else 1.0
    grid = np.arange(lo + settle_s / ratio, hi, 0.1)
    pos = {}
    for n, g in logs.items():
        p = g.positions
        xy = to_local(p[:, 1], p[:, 2], origin)
        pos[n] = np.stack([np.interp(grid, p[:, 0], xy[:, 0]), np.interp(grid, p[:, 0], xy[:, 1])], axis=1)
    out: dict[str, Any] = {"summary": {k: summary.get(k) for k in (
        "end_reason", "verdict", "segments", "flight_time_s", "wall_time_s", "upload_retries", "upload_failures",
        "loitered_before_end", "obstacle_or_geofence_incursions")}, "vehicles": {}}
    lead_plan = plan["leader"]
    cross, near = (_nearest_on_polyline(pos["leader"], lead_plan[:, 1:3]) if len(lead_plan) > 1 and len(grid)
                   else (np.empty(0), np.empty(0, dtype=int)))
    # leader heading from its own motion on the grid
    dl = np.gradient(pos["leader"], axis=0) if len(grid) > 2 else np.zeros((len(grid), 2))
    hdg = np.arctan2(dl[:, 1], dl[:, 0])
    home_xy = (to_local(np.array([h[0] for h in homes]), np.array([h[1] for h in homes]), origin)
               if homes else None)
    for i, n in enumerate(NAMES):
        v: dict[str, Any] = _rates_and_items(run_dir / "tlogs" / f"{n}.tlog")
        if home_xy is not None:
            v.update(takeoff_figures(run_dir / "tlogs" / f"{n}.tlog", home_xy[i],
                                     math.radians(scenario["start"]["heading_deg"]), origin))
        v["upload_retries"] = summary["upload_retries"][n]
        v["upload_failures"] = summary.get("upload_failures", {}).get(n)
        if n == "leader":
            v["cross_track_p95_m"] = float(np.percentile(cross, 95)) if cross.size else None
        else:
            err = np.hypot(*(pos[n] - pos["leader"]).T) - d_lf
            v["distance_error_p95_m"] = float(np.percentile(np.abs(err), 95)) if err.size else None
            v["distance_error_p95_pct_of_dLF"] = 100.0 * v["distance_error_p95_m"] / d_lf if err.size else None
            v["time_within_10pct_of_dLF"] = float(np.mean(np.abs(err) <= 0.1 * d_lf)) if err.size else None
            fp = plan[n]
            if cross.size and len(fp) == len(lead_plan):
                k = np.clip(near, 0, len(lead_plan) - 1)
                rel = fp[k, 1:3] - lead_plan[k, 1:3]
                ph = lead_plan[k, 3]
                # planned offset in the planned leader's heading frame, placed on the flown leader
                bx = rel[:, 0] * np.cos(ph) + rel[:, 1] * np.sin(ph)
                by = -rel[:, 0] * np.sin(ph) + rel[:, 1] * np.cos(ph)
                slot = pos["leader"] + np.stack([bx * np.cos(hdg) - by * np.sin(hdg),
                                                 bx * np.sin(hdg) + by * np.cos(hdg)], axis=1)
                v["slot_error_p95_m"] = float(np.percentile(np.hypot(*(pos[n] - slot).T), 95))
        out["vehicles"][n] = v
    out["independent_from_tlogs"] = {k: ind[k] for k in ("flown_distance_m", "incursions",
                                                          "formation_distance_error_m", "min_follower_separation_m")}
    return out


def stub_starts_and_airframe(homes: list[tuple[float, float, float, float]], scenario: dict[str, Any],
                             origin: tuple[float, float, float], **airframe: Any) -> tuple[tuple[Any, ...], Any]:
    """Stub start states at ``homes`` and the ArduPlane SITL airframe (speeds, bank, radii; ``airframe`` adds fields).

    Shared with ``benchmarks/formation_keeping.py``.
    """
    from sitl_stub.vehicle import AirframeParams, StartState

    oxy = to_local(np.array([h[0] for h in homes]), np.array([h[1] for h in homes]), origin)
    h = math.radians(scenario["start"]["heading_deg"])
    starts = tuple(StartState(x_m=float(x), y_m=float(y), heading_rad=h) for x, y in oxy)
    u = scenario["uav"]
    params = AirframeParams(cruise_speed_m_s=u["speed_m_s"], min_speed_m_s=10.0 * 1.07,
                            max_speed_m_s=30.0 * 1.07, max_bank_deg=65.0, waypoint_radius_m=60.0,
                            loiter_radius_m=80.0, sensor_radius_m=u["sensor_radius_m"], **airframe)
    return starts, params


@contextlib.contextmanager
def threaded_stub_fleet(opts: Any) -> Iterator[list[str]]:
    """A 3-vehicle :class:`sitl_stub.server.SitlFleet` on its own loop thread; yields the GCS URLs."""
    from sitl_stub.server import SitlFleet

    loop = asyncio.new_event_loop()
    th = threading.Thread(target=loop.run_forever, daemon=True)
    th.start()
    fleet = SitlFleet(n=3, base_port=0, options=opts)
    asyncio.run_coroutine_threadsafe(fleet.start(), loop).result(10)
    try:
        yield [f"udp:127.0.0.1:{p}" for p in fleet.ports]
    finally:
        with contextlib.suppress(Exception):
            asyncio.run_coroutine_threadsafe(fleet.stop(), loop).result(10)
        loop.call_soon_threadsafe(loop.stop)
        th.join(5)


def run_stub(scenario_path: Path, homes: list[tuple[float, float, float, float]], scenario: dict[str, Any],
             origin: tuple[float, float, float], speedup: float, run_dir: Path, timeout_s: float) -> tuple[int, float]:
    from gcs.geo.local_frame import GeoOrigin
    from sitl_stub.arduplane import ArduPlaneBehaviour
    from sitl_stub.server import SitlOptions

    starts, params = stub_starts_and_airframe(homes, scenario, origin)
    # the stub's ArduPlane profile: normalised downloads, 655-item capacity, no fix and zero positions
    # for a while, own boot clocks, 1 Hz until a rate is asked for, prearm refusals, legacy requests
    opts = SitlOptions(speedup=speedup, origin=GeoOrigin(*origin), starts=starts, params=params,
                       arduplane=ArduPlaneBehaviour())
    with threaded_stub_fleet(opts) as urls:
        return fly(scenario_path, urls, origin, run_dir, timeout_s)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "arduplane.json")
    ap.add_argument("--speedup", type=float, default=8.0, help="ArduPlane SITL speed-up")
    ap.add_argument("--stub-speedup", type=float, default=8.0)
    ap.add_argument("--timeout-s", type=float, default=3600.0)
    ap.add_argument("--behind-m", type=float, default=BEHIND_M, help="homes this far behind the start slots")
    ap.add_argument("--base-port", type=int, default=0, help="ArduPlane SERIAL0 of instance 0 (0: free)")
    ap.add_argument("--no-stub", action="store_true", help="fly ArduPlane only")
    ap.add_argument("--runs-dir", type=Path, default=None, help="keep the run directories here")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "arduplane_fly.json")
    args = ap.parse_args()
    binary = find_binary()
    if binary is None:
        print("ArduPlane SITL not found: set MTS_ARDUPLANE=/path/to/arduplane", file=sys.stderr)
        return 2
    scenario = json.loads(args.scenario.read_text())
    origin = origin_for(scenario)
    doc: dict[str, Any] = {"scenario": str(args.scenario.relative_to(REPO)) if args.scenario.is_relative_to(REPO)
                           else str(args.scenario), "origin": origin, "behind_m": args.behind_m}
    homes = formation_homes(scenario, origin, behind_m=args.behind_m)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                           capture_output=True, text=True).stdout.split()
    doc["git"] = {"commit": commit, "dirty_files": dirty[1::2]}
    with tempfile.TemporaryDirectory(prefix="arduplane-fly-") as tmp:
        runs = args.runs_dir or Path(tmp)
        with arduplane_fleet(homes, speedup=args.speedup, binary=binary, base_port=args.base_port) as fleet:
            c0 = fleet.cpu_s()
            rc, wall = fly(args.scenario, fleet.urls, origin, runs / "arduplane", args.timeout_s)
            cpu = (fleet.cpu_s() - c0) / wall / fleet.n
        doc["arduplane"] = {"speedup": args.speedup, "exit": rc, "wall_s": wall, "sitl_cpu_per_instance": cpu,
                            **figures(runs / "arduplane", scenario, origin, homes=homes),
                            "after_first_60_s": figures(runs / "arduplane", scenario, origin, 60.0)["vehicles"]}
        if not args.no_stub:
            rc, wall = run_stub(args.scenario, homes, scenario, origin, args.stub_speedup, runs / "stub",
                                args.timeout_s)
            doc["stub"] = {"speedup": args.stub_speedup, "exit": rc, "wall_s": wall,
                           **figures(runs / "stub", scenario, origin, homes=homes),
                           "after_first_60_s": figures(runs / "stub", scenario, origin, 60.0)["vehicles"]}
    fleets = [fl for fl in ("arduplane", "stub") if fl in doc]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2, default=float) + "\n")
    keys = ("position_rate_hz_vehicle_time", "cross_track_p95_m", "distance_error_p95_pct_of_dLF",
            "time_within_10pct_of_dLF", "slot_error_p95_m", "items_max", "no_space_acks", "upload_retries",
            "takeoff_end_along_m", "flew_back_after_takeoff_m")
    print(f"{'vehicle':<12}{'fleet':<10}" + "".join(f"{k[:22]:>24}" for k in keys))
    for part, title in (("vehicles", "whole AUTO window"), ("after_first_60_s", "after the first 60 s")):
        print(title)
        for n in NAMES:
            for fl in fleets:
                v = doc[fl][part][n]
                cells = "".join(f"{'-' if v.get(k) is None else f'{v[k]:.3g}':>24}" for k in keys)
                print(f"{n:<12}{fl:<10}{cells}")
    for fl in fleets:
        s = doc[fl]["summary"]
        print(f"{fl}: exit {doc[fl]['exit']}, {s['end_reason']}, {s['segments']} segments, "
              f"{s['flight_time_s']:.0f} s of flight in {doc[fl]['wall_s']:.0f} s wall")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
