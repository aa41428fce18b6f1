"""One closed-loop search on the ArduPlane-dynamics stub in simulated time, and its formation figures (issue 12).

Shared by ``tests/test_formation_wind_simtime.py`` and ``benchmarks/formation_keeping.py`` so the
test's bounds and the benchmark's table are the same measurement.  The run is
:func:`gcs.search.demo.run_demo` with ``sim_time=True`` (deterministic for a seed, ~25 s wall for 20
segments): scenario II, no target, no sweep hand-over, a segment count as the stop, the stub's ArduPlane profile with
:func:`sitl_stub.arduplane.arduplane_dynamics` (6 s speed lag, roll lag) in a constant wind.

Figures, all after ``settle_s`` of leader time (the followers start in their slots, but the first
segment's speed profile is only reached after a few speed time constants):

* ``distance_p95_pct``: follower distance error p95, % of d_LF (both followers pooled), from the
  reported tracks paired on the GCS clock (:func:`gcs.study.run_outputs.resampled_tracks`);
* ``azimuth_inside``: share of samples whose azimuth lies in [az_min - 2, az_max + 2] deg (the
  issue's [28, 92]);
* ``slot_p95_m``: per follower, p95 of |along-track error to the planned slot| as the keeper
  measured it (``formation_keeping.followers.*.history``, 2 s samples; ``slot`` law only).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")

from gcs.files.scenario import load_scenario  # noqa: E402
from gcs.search.demo import DemoOptions, run_demo, sim_run_options  # noqa: E402
from gcs.search.runner import RunOptions  # noqa: E402
from gcs.study.run_outputs import resampled_tracks  # noqa: E402
from planner.formation import formation_metrics  # noqa: E402
from planner.scenario import Wind  # noqa: E402
from sitl_stub.dynamics import WindField  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "scenario-2.json"
SETTLE_S = 60.0


def fly_simtime(run_dir: Path, wind_m_s: float, law: str, *, seed: int = 1, segments: int = 20,
                wind_from_deg: float = 250.0, settle_s: float = SETTLE_S, scenario_wind: bool = True,
                arduplane_dynamics: bool = True) -> dict[str, Any]:
    """Fly one search (see the module docstring) into ``run_dir``; returns its figures.

    ``arduplane_dynamics`` False: the plain stub (1 s speed lag, instant roll), as ``mts-gcs demo``.
    """
    sc = load_scenario(SCENARIO)
    # MTS segments only: since the closed loop flies the sweep hand-over (issue 10), this no-target run
    # hands over to lanes after segment 7, flown line abreast at 90 deg (the edge of [28, 92]: azimuth
    # share 0.78 calm); the figures measure the keeper on the paper's formation, as they were calibrated
    sc = sc.model_copy(update={"target": None,
                               "stop": sc.stop.model_copy(update={"mode": "segments", "segments": segments}),
                               "planning": sc.planning.model_copy(update={"sweep_handover": False})})
    if wind_m_s > 0.0 and scenario_wind:  # the scenario's wind: the stub flies in it and the GCS plans for it
        sc = sc.model_copy(update={"wind": Wind(speed_m_s=wind_m_s, from_deg=wind_from_deg)})
        wind = WindField()
    else:  # only the stub knows the wind
        wind = WindField(speed_m_s=wind_m_s, from_deg=wind_from_deg)
    demo = DemoOptions(speedup=20.0, seed=seed, wind=wind, arduplane_dynamics=arduplane_dynamics)
    opts = sim_run_options(RunOptions(seed=seed, formation_law=law), demo.speedup)
    record, summary = run_demo(sc, run_dir, opts, demo, sim_time=True, sim_limit_s=30000)
    t, res = resampled_tracks(record)
    keep = t >= t[0] + settle_s if t.size else np.zeros(0, dtype=bool)
    fol = np.stack([res["follower_1"], res["follower_2"]])[:, keep]
    m = formation_metrics(res["leader"][keep], fol, sc.formation_distance_m)
    err = np.abs(m.distance_error_m).ravel()
    az = m.azimuth_deg.ravel()
    ok_err, ok_az = err[np.isfinite(err)], az[np.isfinite(az)]
    lo, hi = sc.formation.azimuth_min_deg - 2.0, sc.formation.azimuth_max_deg + 2.0
    slot: dict[str, float | None] = {}
    for name, f in (summary.get("formation_keeping") or {}).get("followers", {}).items():
        h = np.array(f["history_t_s_error_m_airspeed_m_s_wind_m_s"]).reshape(-1, 4)
        h = h[h[:, 0] >= h[0, 0] + settle_s] if len(h) else h
        slot[name] = float(np.percentile(np.abs(h[:, 1]), 95)) if len(h) else None
    series = {"t_s": (t[keep] - t[0]).round(1).tolist(),
              "distance_error_pct": {n: (100.0 * m.distance_error_m[i] / sc.formation_distance_m).round(2).tolist()
                                     for i, n in enumerate(("follower_1", "follower_2"))},
              "slot_error_m": {name: np.array(f["history_t_s_error_m_airspeed_m_s_wind_m_s"]).reshape(-1, 4)[:, :2]
                               .round(1).tolist()
                               for name, f in (summary.get("formation_keeping") or {}).get("followers", {}).items()}}
    return {"wind_m_s": wind_m_s, "scenario_wind": scenario_wind and wind_m_s > 0.0, "law": law, "series": series, "seed": seed, "segments": summary["segments"],
            "end_reason": summary["end_reason"],
            "distance_p95_pct": float(100.0 * np.percentile(ok_err, 95) / sc.formation_distance_m),
            "azimuth_inside": float(np.mean((ok_az >= lo) & (ok_az <= hi))),
            "azimuth_min_max_deg": [float(ok_az.min()), float(ok_az.max())],
            "slot_p95_m": slot, "samples": int(ok_err.size)}
