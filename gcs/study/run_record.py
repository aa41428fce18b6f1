"""The parts of a run directory that make it a record: ``plan.json``, the uploads as sent, ``README.txt``.

``plan.json`` is the run's planned segments in the ``mts-gcs plan`` format (so ``mts-gcs upload``
and ``mts-gcs export`` take it); ``missions/VEHICLE_upload_N.plan`` is the N-th list (from 1) that
vehicle accepted, exactly as sent (a window re-base sends a bridge and a window: two uploads);
``README.txt`` says in a few lines what the run was and how to reproduce it.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Any

import numpy as np

from gcs.files.atomic import atomic_write_text
from gcs.files.plan import plan_to_dict
from gcs.files.qgc_plan_write import write_qgc_plan
from gcs.search.records import RunRecord
from planner.belief import BeliefGrid
from planner.problem import MissionContext
from planner.search import VEHICLES, Detection, assemble_plan

__all__ = ["readme_text", "write_run_plan", "write_sent_uploads"]


def write_run_plan(record: RunRecord, run_dir: Path) -> Path | None:
    """``plan.json`` of the segments the run planned (``None`` when it planned none)."""
    if not record.segments:
        return None
    sc = record.scenario
    ctx = MissionContext.from_scenario(sc)
    belief0 = BeliefGrid.from_scenario(sc)
    trajs = [s.trajectories for s in record.segments]
    pos = np.concatenate([np.stack([t[n][:, 1:3] for n in VEHICLES]) for t in trajs], axis=1).reshape(-1, 2)
    final = belief0.observe(pos, sc.uav.sensor_radius_m)
    det = record.detection
    t_det = det.get("search_time_s") if det else None  # plan time = mission time since AUTO
    detection = None if not det else Detection(float(det.get("t_s", 0.0) if t_det is None else t_det),
                                               str(det["vehicle"]), tuple(det["position_m"]))
    plan = assemble_plan(sc, record.options.optimizer, record.options.seed, ctx, belief0, final,
                         list(record.segments), detection, stop_reason=record.end_reason)
    d = plan_to_dict(plan)
    path = run_dir / "plan.json"
    atomic_write_text(path, json.dumps(d, separators=(",", ":")) + "\n")
    return path


def write_sent_uploads(record: RunRecord, run_dir: Path) -> list[Path]:
    """``missions/VEHICLE_upload_N.plan`` for every accepted upload, numbered from 1 per vehicle."""
    folder = run_dir / "missions"
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for u in record.uploads:
        p = folder / f"{u.vehicle}_upload_{u.number}.plan"
        write_qgc_plan(p, u.items, u.fence, cruise_speed_m_s=record.scenario.uav.speed_m_s)
        out.append(p)
    return out


def readme_text(summary: dict[str, Any]) -> str:
    """A person's summary of a run directory (what, outcome, how to reproduce, what is where)."""
    prov = summary.get("provenance") or {}
    det = summary.get("detection") or {}
    found = (f"FOUND by {det.get('vehicle')} after {det['search_time_s']:.0f} s of search (mission time since AUTO)"
             if summary.get("found") and det.get("search_time_s") is not None
             else f"not found ({summary.get('end_reason') or 'no end reason'})")
    form = (summary.get("formation_from_telemetry") or {}).get("distance_error_pct_of_dLF") or {}
    p95 = form.get("p95")
    cmd = " ".join(shlex.quote(w) for w in prov.get("command_line", [])) or "(not recorded)"
    lines = [
        f"mts-gcs run: {summary.get('scenario')}",
        f"verdict: {summary.get('verdict')} - {found}",
        f"segments planned: {summary.get('segments')} (numbered from 0, as segment_K.json, the logs and the figures)",
        f"flight time: {summary.get('flight_time_s', 0.0):.0f} s since AUTO; {summary.get('clock', 'wall')} clock, "
        f"{summary.get('wall_time_s', 0.0):.1f} s run time",
        f"formation distance error p95: {p95:.1f} % of d_LF" if p95 is not None else "formation: no telemetry",
        f"optimiser: {prov.get('optimizer')}, seed {prov.get('seed')}, speed-up {prov.get('speedup')}",
        f"origin: {prov.get('origin')}",
        f"started {prov.get('started_utc')}, ended {prov.get('ended_utc')} (UTC)",
        f"mts-gcs {prov.get('version')}, git {prov.get('git_commit') or 'none'}",
        f"command: {cmd}",
        "",
        "files: scenario.json (as flown), plan.json (all planned segments, mts-gcs plan format),",
        "  segments/segment_K.json, missions/VEHICLE_upload_N.plan (N-th accepted upload, as sent),",
        "  tlogs/VEHICLE.tlog, events.json, summary.json, figure_data.npz + PNGs ("
        + str(summary.get("figures", "drawn")) + ")",
        "replay: mts-gcs replay THIS_DIR  (figures and report again from the tlogs; --upload URL,URL,URL",
        "  sends the last missions again)",
    ]
    return "\n".join(lines) + "\n"
