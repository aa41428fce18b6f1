"""What the web panel and the API show of a running search: per-vehicle state and a JSON snapshot.

Read-only views of a :class:`gcs.search.runner.SearchRun` (its links' heartbeats, its controller's
tracks, segments and belief); nothing here decides anything.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.search.clock import loop_time
from gcs.search.intake import ReportIntake
from planner.search import VEHICLES

if TYPE_CHECKING:
    from gcs.search.runner import SearchRun

__all__ = ["snapshot", "vehicle_states"]


def vehicle_states(run: SearchRun) -> list[dict[str, Any]]:
    """Link, mode, armed, position, heading, speed, mission progress and heartbeat age per vehicle."""
    out = []
    now = loop_time()
    for v in run.vehicles:
        hb = v.link.heartbeat
        tr = v.track
        last = len(tr.t_s) - 1
        out.append({
            "name": v.name,
            "link": v.link.state.value,
            "mode": hb.mode_name if hb is not None else None,
            "armed": hb.armed if hb is not None else None,
            "x_m": tr.x_m[last] if last >= 0 else None,
            "y_m": tr.y_m[last] if last >= 0 else None,
            "heading_rad": tr.heading_rad[last] if last >= 0 else None,
            "speed_m_s": tr.speed_m_s[last] if last >= 0 else None,
            "mission_seq": v.current_seq,
            "mission_total": len(v.mission),
            "heartbeat_age_s": (v.link.now() - hb.received_s) if hb is not None else None,
            "upload_progress": run.upload_progress[v.name],
            "upload_retries": v.upload_retries,
            "upload_failures": v.upload_failures,
            "speed_commands": v.speed_commands,
            "telemetry": ReportIntake.telemetry(v).summary(),
            "wall_s": now,
        })
    return out

def snapshot(run: SearchRun, track_every: int = 5) -> dict[str, Any]:
    """JSON-ready state of the run (vehicles, segments, tracks, belief, events)."""
    seg = run.record.segments[-1] if run.record.segments else None
    belief = run.belief_from_reports()
    return {
        "phase": run.phase,
        "scenario": run.scenario.name,
        "segment": seg.index if seg is not None else None,
        "plan_time_s": run.plan_time_s(),
        "vehicles": run.vehicle_states(),
        "planned": {n: np.round(seg.trajectories[n][:, 1:3], 1).tolist() for n in VEHICLES} if seg else {},
        "tracks": {v.name: [[round(x, 1), round(y, 1)] for x, y in
                            zip(v.track.x_m[::track_every], v.track.y_m[::track_every], strict=True)]
                   for v in run.vehicles},
        "belief": {"nx": belief.nx, "ny": belief.ny, "mass": belief.mass,
                   "cells": np.round(belief.cells(), 8).tolist()},
        "segments": [{"index": s.index, "J": s.J, "ET": s.ET, "CB": s.CB, "azimuth_deg": s.azimuth_deg,
                      "best_J_per_iteration": list(s.best_J_per_iteration)} for s in run.record.segments],
        "detection": run.record.detection,
        "found": run.record.found,
        "end_reason": run.record.end_reason,
    }
