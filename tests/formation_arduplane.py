"""One ``mts-gcs fly --formation-law slot`` on three ArduPlane SITL aircraft, and its formation figures (issue 12).

Shared by ``tests/test_arduplane_formation.py`` and ``benchmarks/formation_keeping.py``.  The
fleet stands at the formation's start slots of ``scenarios/arduplane.json`` (22 m/s cruise,
24 segments); with ``wind_m_s`` > 0 ArduPlane flies in ``SIM_WIND_SPD``/``SIM_WIND_DIR`` and the
scenario gets the same ``wind`` block, so the planner plans for it (:mod:`planner.wind`).

The fleet runs at :data:`SPEEDUP` (4): every figure is taken in vehicle or GCS time, but three
SITL processes keep a common pace only with CPU to spare, see there.

Figures, after the formation is established (``settle_s`` of the leader's *vehicle* time after
the last vehicle entered AUTO: take-off and climb-out; mapped to the tlog's wall stamps through
the leader's ``time_boot_ms``, so a slow machine does not move the window):

* ``distance_p95_pct``: follower distance error p95, % of d_LF (both followers pooled; tlog
  positions paired on the tlog's wall stamps, 0.1 s grid);
* ``azimuth_inside``: share of samples with the azimuth (from the leader's tail, its heading from
  its own motion) in [az_min - 2, az_max + 2] deg;
* ``slot_p95_m``: per follower, p95 of |along-track error to the planned slot| as the keeper
  measured it (``summary.json`` ``formation_keeping``, 2 s samples of vehicle time).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from arduplane_sitl import AUTO_MODE, arduplane_fleet, formation_homes, origin_flag, origin_for, run_cli, to_local
from pymavlink import mavutil

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "arduplane.json"
NAMES = ("leader", "follower_1", "follower_2")
SETTLE_S = 60.0
#: ArduPlane SITL's speed-up.  At 8, on 2 cores at load ~7, single instances fell to 6-7x for a few wall
#: seconds while the others kept 8x (follower_1's clock drifted 4.2 vehicle s, ~90 m at 22 m/s, against
#: the leader's over one run; the reports of one link came 1-2 vehicle s late, p95); at 4, same load, 2.2 s
#: and 0.1-1 s (2026-12-17, ``clock_divergence_s`` below).  A run takes ~2 min wall instead of ~1.
SPEEDUP = 4.0
#: A pace fault (see :func:`_pace`): a vehicle clock outside [PACE_LO, PACE_HI] x the fleet's pace over a
#: wall second; the figures leave out its window and the RECOVERY_S vehicle seconds after it (the keeper
#: brings a follower back from a ~100 m displacement in ~30 s).
PACE_LO, PACE_HI, RECOVERY_S = 0.8, 1.2, 30.0


def _positions(tlog: Path) -> tuple[np.ndarray, float | None]:
    """``(n, 4)`` rows wall_s, lat, lon, time_boot_s, and the wall time of the first AUTO heartbeat."""
    m = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    rows, auto = [], None
    try:
        while (msg := m.recv_match(type=["GLOBAL_POSITION_INT", "HEARTBEAT"])) is not None:
            if msg.get_type() == "HEARTBEAT":
                if auto is None and msg.get_srcComponent() == 1 and msg.get_srcSystem() < 200 \
                        and msg.custom_mode == AUTO_MODE:
                    auto = msg._timestamp
            elif not (msg.lat == 0 and msg.lon == 0):
                rows.append((msg._timestamp, msg.lat / 1e7, msg.lon / 1e7, msg.time_boot_ms / 1e3))
    finally:
        m.close()
    return np.array(rows, dtype=float).reshape(-1, 4), auto


def _pace(logs: dict[str, tuple[np.ndarray, float | None]], wall_from: float, wall_to: float) -> dict[str, Any]:
    """How the three instances' own clocks kept pace over the figures' window, and the wall intervals
    in which they did not (1 s windows of wall time).

    Each vehicle's ``time_boot_ms`` is read against the GCS's receive stamps of its *own* reports (never
    against another vehicle's clock).  ArduPlane SITL reaches its ``--speedup`` only with CPU to spare:
    a starved instance stops for a moment while the others fly on, so the fleet is displaced by what
    no GCS can command (or, the same to the figures, one link's reports reach the GCS late, in a
    burst).  A window in which any vehicle's clock ran outside [PACE_LO, PACE_HI] x the fleet's median
    pace (the speed-up it reached) is a
    *pace fault*; it and the ``RECOVERY_S`` vehicle seconds after it are left out of the figures.
    ``clock_divergence_s``: per follower, the range of (its vehicle seconds - the leader's) elapsed
    since the window's start."""
    grid = np.arange(wall_from, wall_to, 1.0)
    if grid.size < 2:
        return {"vehicle_s_per_wall_s": {}, "clock_divergence_s": {}, "pace_faults": 0, "excluded": []}
    boot = {n: np.interp(grid, p[:, 0], p[:, 3]) for n, (p, _) in logs.items()}
    rates = {n: round(float((b[-1] - b[0]) / (grid[-1] - grid[0])), 3) for n, b in boot.items()}
    lead = boot["leader"] - boot["leader"][0]
    div = {n: round(float(np.ptp((boot[n] - boot[n][0]) - lead)), 2) for n in NAMES[1:]}
    window = np.stack([np.diff(b) / np.diff(grid) for b in boot.values()])  # (3, windows) vehicle s per wall s
    pace = float(np.median(window))
    fault = np.any((window < PACE_LO * pace) | (window > PACE_HI * pace), axis=0)
    excluded: list[tuple[float, float]] = []
    for k in np.flatnonzero(fault):
        a, b = float(grid[k]), float(grid[k + 1]) + RECOVERY_S / pace
        if excluded and a <= excluded[-1][1]:
            excluded[-1] = (excluded[-1][0], b)
        else:
            excluded.append((a, b))
    return {"vehicle_s_per_wall_s": rates, "clock_divergence_s": div, "pace_faults": int(fault.sum()),
            "excluded": excluded}


def _outside(t: np.ndarray, intervals: list[tuple[float, float]]) -> np.ndarray:
    keep = np.ones(t.shape, dtype=bool)
    for a, b in intervals:
        keep &= ~((t >= a) & (t < b))
    return keep


def figures(run_dir: Path, scenario: dict[str, Any], settle_s: float = SETTLE_S) -> dict[str, Any]:
    """The module docstring's figures of the flight in ``run_dir``."""
    origin = origin_for(scenario)
    d_lf = scenario.get("formation", {}).get("distance_m", 2 * scenario["uav"]["sensor_radius_m"])
    logs = {n: _positions(run_dir / "tlogs" / f"{n}.tlog") for n in NAMES}
    autos = [a for _, a in logs.values()]
    if any(a is None for a in autos):
        raise AssertionError(f"a vehicle never reported AUTO: {autos}")
    lead = logs["leader"][0]
    t_auto = max(a for a in autos if a is not None)
    boot_auto = float(np.interp(t_auto, lead[:, 0], lead[:, 3]))
    wall_from = float(np.interp(boot_auto + settle_s, lead[:, 3], lead[:, 0]))
    wall_to = min(p[-1, 0] for p, _ in logs.values())
    ratio = float(np.polyfit(lead[:, 0], lead[:, 3], 1)[0]) if len(lead) > 1 else 1.0  # vehicle s per wall s
    grid = np.arange(wall_from, wall_to, 0.1)
    pace = _pace(logs, wall_from, wall_to)
    keep = _outside(grid, pace["excluded"])
    pos = {}
    for n, (p, _) in logs.items():
        xy = to_local(p[:, 1], p[:, 2], origin)
        pos[n] = np.stack([np.interp(grid, p[:, 0], xy[:, 0]), np.interp(grid, p[:, 0], xy[:, 1])], axis=1)
    dl = np.gradient(pos["leader"], axis=0)
    hdg = np.arctan2(dl[:, 1], dl[:, 0])
    err, az = [], []
    for n in NAMES[1:]:
        rel = pos[n] - pos["leader"]
        err.append(np.abs(np.hypot(*rel.T) - d_lf))
        xl = rel[:, 0] * np.cos(hdg) + rel[:, 1] * np.sin(hdg)
        yl = -rel[:, 0] * np.sin(hdg) + rel[:, 1] * np.cos(hdg)
        az.append(np.degrees(np.arctan2(np.abs(yl), -xl)))
    e_all = np.concatenate(err)
    e, a = np.concatenate([x[keep] for x in err]), np.concatenate([x[keep] for x in az])
    f = scenario.get("formation", {})
    lo, hi = f.get("azimuth_min_deg", 30.0) - 2.0, f.get("azimuth_max_deg", 90.0) + 2.0
    summary = json.loads((run_dir / "summary.json").read_text())
    slot: dict[str, float | None] = {}
    for name, fk in (summary.get("formation_keeping") or {}).get("followers", {}).items():
        h = np.array(fk["history_t_s_error_m_airspeed_m_s_wind_m_s"]).reshape(-1, 4)
        h = h[h[:, 0] >= h[0, 0] + settle_s] if len(h) else h
        if len(h):  # the keeper's samples are in the follower's own vehicle time: to wall by its own reports
            p = logs[name][0]
            h = h[_outside(np.interp(h[:, 0], p[:, 3], p[:, 0]), pace["excluded"])]
        slot[name] = float(np.percentile(np.abs(h[:, 1]), 95)) if len(h) else None
    series = {"t_s": ((grid - grid[0]) * ratio).round(1).tolist() if grid.size else [],
              "distance_error_pct": {n: (100.0 * (np.hypot(*(pos[n] - pos["leader"]).T) - d_lf) / d_lf)[::10]
                                     .round(2).tolist() for n in NAMES[1:]},
              "slot_error_m": {name: np.array(fk["history_t_s_error_m_airspeed_m_s_wind_m_s"]).reshape(-1, 4)[:, :2]
                               .round(1).tolist()
                               for name, fk in (summary.get("formation_keeping") or {}).get("followers", {}).items()}}
    series["t_s"] = series["t_s"][::10]
    return {"segments": summary["segments"], "end_reason": summary["end_reason"], "series": series,
            "vehicle_s_per_wall_s": pace["vehicle_s_per_wall_s"], "clock_divergence_s": pace["clock_divergence_s"],
            "pace_faults": pace["pace_faults"], "excluded_share": float(1.0 - keep.mean()) if keep.size else math.nan,
            "distance_p95_pct_all": float(100.0 * np.percentile(e_all, 95) / d_lf) if e_all.size else math.nan,
            "verdict": summary.get("verdict"), "samples": int(e.size),
            "distance_p95_pct": float(100.0 * np.percentile(e, 95) / d_lf) if e.size else math.nan,
            "distance_within_10pct": float(np.mean(e <= 0.1 * d_lf)) if e.size else math.nan,
            "azimuth_inside": float(np.mean((a >= lo) & (a <= hi))) if a.size else math.nan,
            "slot_p95_m": slot,
            "speed_commands": {n: fk.get("speed_commands") for n, fk in
                               (summary.get("formation_keeping") or {}).get("followers", {}).items()}}


def fly_arduplane(run_dir: Path, wind_m_s: float, law: str = "slot", *, wind_from_deg: float = 270.0,
                  speedup: float = SPEEDUP, base_port: int = 0, timeout_s: float = 1500.0,
                  scenario_wind: bool = True) -> dict[str, Any]:
    """Fly the scenario on a fresh ArduPlane SITL fleet (always stopped); returns :func:`figures` + the exit.

    ``scenario_wind`` False: only ArduPlane knows the wind (the scenario has no ``wind`` block).
    """
    scenario = json.loads(SCENARIO.read_text())
    # MTS segments only, as tests/formation_simtime.py: the sweep hand-over (issue 10) flies lanes line
    # abreast at 90 deg, the edge of the azimuth bound; these figures measure the keeper on the paper's formation
    scenario.setdefault("planning", {})["sweep_handover"] = False
    params: dict[str, float] = {}
    if wind_m_s > 0.0:
        params = {"SIM_WIND_SPD": wind_m_s, "SIM_WIND_DIR": wind_from_deg}
    if wind_m_s > 0.0 and scenario_wind:
        scenario["wind"] = {"speed_m_s": wind_m_s, "from_deg": wind_from_deg}
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    path = run_dir.parent / f"{run_dir.name}-scenario.json"
    path.write_text(json.dumps(scenario))
    origin = origin_for(scenario)
    with arduplane_fleet(formation_homes(scenario, origin), speedup=speedup, params=params,
                         base_port=base_port) as fleet:
        r = run_cli(["fly", str(path), "--vehicles", ",".join(fleet.urls), *origin_flag(origin),
                     "--run-dir", str(run_dir), "--formation-law", law], timeout_s=timeout_s)
    out = figures(run_dir, scenario)
    out.update({"wind_m_s": wind_m_s, "scenario_wind": scenario_wind and wind_m_s > 0.0, "law": law,
                "exit": r.returncode, "timed_out": r.timed_out})
    return out
