"""What a closed-loop run leaves in its run directory, and the numbers in ``summary.json``.

``run_dir/``
    ``scenario.json`` (the scenario flown), ``plan.json`` (every planned segment in the
    ``mts-gcs plan`` format), ``segments/segment_K.json`` (each segment with its trajectories and
    its ``origin``, ``backtrack``, ``stall_recovery_goal_m`` and ``tolerances``),
    ``missions/VEHICLE_upload_N.plan`` (the N-th list, from 1, that vehicle accepted, as sent, with
    the fence when one was sent: :mod:`gcs.study.run_record`), ``tlogs/VEHICLE.tlog`` (written by
    the links), ``events.json``, ``summary.json`` (with ``provenance``: version, git commit,
    command line, seed, optimiser, origin, speed-up, start/end UTC), ``README.txt`` (a person's
    summary), ``figure_data.npz`` and the PNGs of :mod:`gcs.study.run_figures` (``tracks.png``,
    ``formation_telemetry.png``, ``mass.png``; not drawn after Ctrl-C: ``mts-gcs replay`` draws them).

Telemetry metrics use the accepted position reports (:mod:`gcs.link.telemetry`: no
position before a 3-D fix, never lat = lon = 0) from the moment ``AUTO`` was
engaged until the search ended (detection, time cap or abort).  Vehicles are
**paired by the GCS receive time** (the links' monotonic clock, the same instant
as the ``.tlog`` record's wall stamp), never by their ``time_boot_ms``: every
track is resampled on one grid of GCS time, one leader-second apart (the
leader's own vehicle seconds per GCS second), linearly interpolated but not
across more than 3 vehicle seconds without reports nor across a jump.  The
``time_base`` block of ``summary.json`` gives the grid's window as UNIX seconds
of the ``.tlog`` stamps, so a recomputation from the tlogs by wall time uses
the same samples.  Flown distance and incursions count only steps that
continue the previous report (no jump, no long gap); the vehicles' heading is
taken from their reported velocity.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.files.atomic import atomic_write_text
from gcs.search.runner import RunRecord, densify
from planner.belief import BeliefGrid
from planner.cost import remaining_mass_curve
from planner.formation import formation_metrics
from planner.obstacles import ObstacleField
from planner.search import VEHICLES, concat_trajectories

FloatArray = NDArray[np.float64]


def _stats(x: FloatArray) -> dict[str, float | None]:
    if x.size == 0:
        return {"mean": None, "p95": None, "max": None, "min": None}
    return {"mean": float(np.mean(x)), "p95": float(np.percentile(x, 95)), "max": float(np.max(x)),
            "min": float(np.min(x))}


def pairing_grid(record: RunRecord, dt_s: float = 1.0) -> tuple[FloatArray, FloatArray, float]:
    """The GCS-time grid vehicles are paired on: ``(rx_s, t_s, rate)``.

    ``rx_s`` are GCS receive-clock times ``dt_s`` leader-seconds apart over the
    search window, ``t_s`` the leader's own time at each, ``rate`` the leader's
    vehicle seconds per GCS second over the window (the SITL speed-up).
    """
    lead = record.vehicles["leader"].track
    rx, ts = np.asarray(lead.rx_s, dtype=np.float64), np.asarray(lead.t_s, dtype=np.float64)
    if rx.size < 2 or rx[-1] <= rx[0]:
        return np.empty(0), np.empty(0), 1.0
    start = rx[0] if record.search_start_rx_s is None else max(rx[0], record.search_start_rx_s)
    end = rx[-1] if record.search_end_rx_s is None else min(rx[-1], record.search_end_rx_s)
    if end <= start:
        return np.empty(0), np.empty(0), 1.0
    dv = float(np.interp(end, rx, ts) - np.interp(start, rx, ts))
    rate = dv / (end - start) if dv > 0 else 1.0
    grid = np.arange(start, end, dt_s / rate)
    return grid, np.interp(grid, rx, ts), rate


def resampled_tracks(
    record: RunRecord, dt_s: float = 1.0, max_gap_s: float = 3.0
) -> tuple[FloatArray, dict[str, FloatArray]]:
    """Reported tracks paired on GCS receive time: ``t`` (leader seconds) and per vehicle ``(T, 3)`` x, y, heading.

    Samples farther than ``max_gap_s`` (vehicle seconds at the leader's rate) from any report,
    or inside a step that does not continue the previous report (a jump), are NaN.
    """
    grid, t, rate = pairing_grid(record, dt_s)
    if grid.size == 0:
        return np.empty(0), {n: np.empty((0, 3)) for n in VEHICLES}
    out: dict[str, FloatArray] = {}
    for name in VEHICLES:
        track = record.vehicles[name].track
        tr = track.array()
        rx = np.asarray(track.rx_s, dtype=np.float64)
        if tr.shape[0] < 2:
            out[name] = np.full((t.size, 3), np.nan)
            continue
        h = np.unwrap(tr[:, 3])
        res = np.stack([np.interp(grid, rx, tr[:, 1]), np.interp(grid, rx, tr[:, 2]),
                        np.interp(grid, rx, h)], axis=1)
        # no report within max_gap_s (link cut, lost packets) or across a jump: unknown, not interpolated
        k = np.clip(np.searchsorted(rx, grid), 1, len(rx) - 1)
        gap = np.minimum(np.abs(grid - rx[k - 1]), np.abs(rx[k] - grid)) * rate
        broken = ~np.asarray(track.joined, dtype=bool)[k] & (grid > rx[k - 1]) & (grid < rx[k])
        res[(gap > max_gap_s) | broken | (grid < rx[0]) | (grid > rx[-1])] = np.nan
        out[name] = res
    return t, out


def _time_base(record: RunRecord) -> dict[str, Any]:
    """Window of the pairing grid on the ``.tlog``'s wall clock (same instants as the GCS receive clock)."""
    lead = record.vehicles["leader"].track
    grid, _, rate = pairing_grid(record)
    if grid.size == 0 or not lead.rx_unix_s:
        return {"pairing": "GCS receive time", "window_unix_s": None, "vehicle_s_per_wall_s": None}
    offset = float(np.median(np.asarray(lead.rx_unix_s) - np.asarray(lead.rx_s)))
    return {"pairing": "GCS receive time (the .tlog record's wall stamp)",
            "window_unix_s": [float(grid[0] + offset), float(grid[-1] + offset)],
            "grid_step_wall_s": float(grid[1] - grid[0]) if grid.size > 1 else None,
            "vehicle_s_per_wall_s": rate}


def _telemetry_summary(record: RunRecord) -> dict[str, Any]:
    """Per vehicle: rates asked and received, gating counts, and its clock against the leader's.

    ``clock_behind_leader_s``: how many seconds the vehicle's own clock reads less than the
    leader's at the same GCS instant (a follower booted 51.6 s after the leader: ~51.6 at
    speed-up 1).  A diagnostic only: pairing never uses it.
    """
    out: dict[str, Any] = {}
    lead = record.vehicles["leader"].track
    for n in VEHICLES:
        v = record.vehicles[n]
        if v.telemetry is None:
            continue
        d = v.telemetry.summary()
        tr = v.track
        lo, hi = (max(lead.rx_s[0], tr.rx_s[0]), min(lead.rx_s[-1], tr.rx_s[-1])) if lead.rx_s and tr.rx_s else (0, -1)
        if hi >= lo:
            mid = 0.5 * (lo + hi)
            d["clock_behind_leader_s"] = float(np.interp(mid, lead.rx_s, lead.t_s) - np.interp(mid, tr.rx_s, tr.t_s))
        out[n] = d
    return out


def compute_summary(record: RunRecord) -> dict[str, Any]:
    sc = record.scenario
    d = sc.formation_distance_m
    rs = sc.uav.sensor_radius_m
    belief0 = BeliefGrid.from_scenario(sc)
    field = ObstacleField.build([ob.polygon_m for ob in sc.obstacles], rs, sc.area.width_m, sc.area.height_m,
                                area_polygon_m=sc.area.polygon_m)
    t, res = resampled_tracks(record)
    flown: dict[str, float] = {}
    incursions: dict[str, int] = {}
    for name in VEHICLES:
        track = record.vehicles[name].track
        tr = track.array()
        joined = np.asarray(track.joined, dtype=bool)
        # a step into a report that does not continue the previous one (jump, long gap) is not flown
        steps = np.hypot(*np.diff(tr[:, 1:3], axis=0).T) if len(tr) > 1 else np.empty(0)
        flown[name] = float(steps[joined[1:]].sum()) if len(tr) > 1 else 0.0
        pts = densify(tr, 20.0, track.joined) if len(tr) else np.empty((0, 2))
        incursions[name] = int(field.in_grown_exact(pts).sum() + field.outside_area(pts).sum()) if len(pts) else 0
    form: dict[str, Any] = {}
    if t.size:
        lead = res["leader"]
        fol = np.stack([res["follower_1"], res["follower_2"]])
        m = formation_metrics(lead, fol, d)
        err = np.abs(m.distance_error_m).ravel()
        form = {
            "distance_error_m": _stats(err[np.isfinite(err)]),
            "distance_error_pct_of_dLF": _stats(100.0 * err[np.isfinite(err)] / d),
            "azimuth_deg": _stats(m.azimuth_deg.ravel()[np.isfinite(m.azimuth_deg.ravel())]),
            "min_follower_separation_m": float(np.nanmin(m.follower_separation_m))
            if np.isfinite(m.follower_separation_m).any() else None,
            "samples_without_reports": int((~np.isfinite(err)).sum()),
        }
    # predicted (planned) vs flown remaining mass
    planned = concat_trajectories(record.segments) if record.segments else {}
    pred_curve = np.empty(0)
    if planned:
        pos = np.stack([planned[n][:, 1:3] for n in VEHICLES])
        pred_curve = remaining_mass_curve(belief0.values, belief0.spacing_m, pos, rs)
    flown_curve = np.empty(0)
    if t.size:
        pos = np.stack([res[n][:, :2] for n in VEHICLES])
        pos = np.where(np.isfinite(pos), pos, -1e9)
        flown_curve = remaining_mass_curve(belief0.values, belief0.spacing_m, pos, rs)
    link_events = [{"wall_s": e.wall_s, "kind": e.kind, "vehicle": e.vehicle, "message": e.message}
                   for e in record.events if e.kind in ("link_lost", "link_regained")]
    det = record.detection
    return {
        "scenario": sc.name,
        "found": bool(record.found),
        "end_reason": record.end_reason,
        "verdict": record.verdict,
        "verdict_reasons": list(record.verdict_reasons),
        "mission_items_max": {n: record.vehicles[n].max_items_onboard for n in VEHICLES},
        "mission_window_rolls": {n: record.vehicles[n].rolls for n in VEHICLES},
        "mission_capacity_learned": {n: record.vehicles[n].capacity_learned for n in VEHICLES},
        "upload_failures_consecutive_max": {n: record.vehicles[n].max_consecutive_upload_failures for n in VEHICLES},
        "link_lost_max_s": {n: record.vehicles[n].link_lost_max_s for n in VEHICLES},
        "detection": det,
        "wall_time_s": record.wall_time_s,
        "flight_time_s": float(t[-1] - t[0]) if t.size else 0.0,
        "segments": len(record.segments),
        "planning_time_s": record.planning_time_s,
        "flown_distance_m": flown,
        "time_base": _time_base(record),
        "telemetry": _telemetry_summary(record),
        "formation_from_telemetry": form,
        "formation_keeping": record.formation_keeping,
        "obstacle_or_geofence_incursions": incursions,
        "upload_retries": {n: record.vehicles[n].upload_retries for n in VEHICLES},
        "upload_failures": {n: record.vehicles[n].upload_failures for n in VEHICLES},
        "mission_current_regressions": {n: record.vehicles[n].current_regressions for n in VEHICLES},
        "loitered_before_end": {n: record.vehicles[n].loitered_early for n in VEHICLES},
        "link_events": link_events,
        "expected_detection_time_s": {
            "predicted_by_planner": float(pred_curve.sum() * sc.planning.dt_s) if pred_curve.size else None,
            "from_flight": float(flown_curve.sum()) if flown_curve.size else None,
        },
        "remaining_mass": {
            "predicted": pred_curve[::10].round(6).tolist(),
            "flown": flown_curve[::10].round(6).tolist(),
            "every_s": 10,
        },
    }


def write_run_outputs(record: RunRecord, run_dir: Path, figures: bool = True,
                      extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write everything listed in the module docstring; returns the summary (``extra`` merged in at the top)."""
    from gcs.study.run_record import readme_text, write_run_plan, write_sent_uploads

    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "segments").mkdir(exist_ok=True)
    atomic_write_text(run_dir / "scenario.json", record.scenario.model_dump_json(indent=2) + "\n")
    for s in record.segments:
        d = {
            "index": s.index, "t_start_s": s.t_start_s, "t_end_s": s.t_end_s, "waypoint_m": list(s.waypoint_m),
            "final_heading_rad": s.final_heading_rad, "azimuth_deg": s.azimuth_deg, "J": s.J, "ET": s.ET,
            "CB": s.CB, "tail": s.tail, "best_J_per_iteration": list(s.best_J_per_iteration),
            "iterations_used": s.iterations_used, "n_evaluations": s.n_evaluations,
            # why the segment is what it is (issue 10): optimizer / relaxed / fan / a pattern's name,
            # a backtrack, the stall recovery's goal, the tolerances used
            "origin": s.origin, "backtrack": s.backtrack,
            "stall_recovery_goal_m": None if s.stall_recovery_goal_m is None else list(s.stall_recovery_goal_m),
            "tolerances": s.tolerances,
            "trajectories": {k: np.round(v, 3).tolist() for k, v in s.trajectories.items()},
        }
        atomic_write_text(run_dir / "segments" / f"segment_{s.index}.json", json.dumps(d, default=_json_default) + "\n")
    write_sent_uploads(record, run_dir)
    write_run_plan(record, run_dir)
    events = [{"wall_s": round(e.wall_s, 3), "kind": e.kind, "vehicle": e.vehicle, "message": e.message}
              for e in record.events]
    atomic_write_text(run_dir / "events.json", json.dumps(events, indent=1) + "\n")
    summary = {**compute_summary(record), **(extra or {})}
    summary["figures"] = "drawn" if figures else "not drawn (interrupted): mts-gcs replay RUN_DIR draws them"
    atomic_write_text(run_dir / "summary.json", json.dumps(summary, indent=2, default=_json_default) + "\n")
    atomic_write_text(run_dir / "README.txt", readme_text(summary))
    if figures:
        write_run_figures(record, run_dir, summary)
    return summary


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    raise TypeError(type(o).__name__)


def write_run_figures(record: RunRecord, run_dir: Path, summary: dict[str, Any]) -> list[Path]:
    """``figure_data.npz`` and the PNGs of :mod:`gcs.study.run_figures` (the data a replay recomputes)."""
    from gcs.study.run_figures import draw_run_figures, figure_data, save_figure_data

    data = figure_data(record.scenario, [s.trajectories for s in record.segments],
                       {n: record.vehicles[n].track for n in VEHICLES},
                       (summary.get("time_base") or {}).get("window_unix_s"), record.detection,
                       [s.t_start_s for s in record.segments])
    save_figure_data(data, run_dir / "figure_data.npz")
    return draw_run_figures(record.scenario, data, run_dir, bool(record.found))
