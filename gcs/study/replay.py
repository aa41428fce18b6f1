"""``mts-gcs replay RUN_DIR``: a run's figures and a short report again, from its record alone.

What is read: ``scenario.json`` (the scenario as flown, with its ``geo.origin``),
``segments/segment_K.json`` (the planned trajectories), ``tlogs/VEHICLE.tlog`` (every position
report), ``summary.json`` (the search window and the detection) and ``events.json``.  The
tracks are rebuilt by feeding each tlog's ``GPS_RAW_INT``, ``SYSTEM_TIME`` and
``GLOBAL_POSITION_INT`` through the run's own :class:`~gcs.link.telemetry.PositionFilter`
(same gates, same local frame), stamped with the tlog record's wall time, which is the
instant the run stamped them with.  :func:`gcs.study.run_figures.figure_data` then gives the
arrays the run drew (``figure_data.npz``), up to the tlog's microsecond stamps.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.link.telemetry import PositionFilter
from gcs.link.tlog import read_tlog
from gcs.search.tracks import VehicleTrack
from planner.scenario import Scenario
from planner.search import VEHICLES

__all__ = ["ReplayError", "load_run", "replay_run", "track_from_tlog"]


class ReplayError(ValueError):
    """The folder is not a complete run directory (message names the missing file)."""


def track_from_tlog(path: Path, frame: LocalFrame, max_speed_m_s: float) -> VehicleTrack:
    """The accepted position reports of one ``.tlog``, as the run's intake kept them."""
    filt = PositionFilter(frame.to_local, max_speed_m_s=max_speed_m_s)
    track = VehicleTrack()
    for rec in read_tlog(path):
        msg = rec.message
        kind = msg.get_type()
        if kind == "GPS_RAW_INT":
            filt.gps_raw(int(msg.fix_type))
        elif kind == "SYSTEM_TIME":
            filt.system_time(int(msg.time_unix_usec), int(msg.time_boot_ms))
        elif kind == "GLOBAL_POSITION_INT":
            rep = filt.position(int(msg.lat), int(msg.lon), int(msg.time_boot_ms), rec.timestamp_s, rec.timestamp_s)
            if rep is None:
                continue
            vx, vy = int(msg.vx), int(msg.vy)
            heading = math.atan2(vx, vy) if (vx or vy) else math.radians(90.0 - int(msg.hdg) / 100.0)
            track.append(rep, heading, math.hypot(vx, vy) / 100.0)
    return track


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReplayError(f"{path}: missing (not a run directory, or one from before it was recorded)") from None
    except json.JSONDecodeError as exc:
        raise ReplayError(f"{path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None


def load_run(run_dir: Path) -> dict[str, Any]:
    """Everything :func:`replay_run` reads, checked: ``scenario``, ``segments``, ``summary``, ``events``, ``tracks``."""
    if not run_dir.is_dir():
        raise ReplayError(f"{run_dir}: no such run directory")
    scenario = Scenario.model_validate(_read_json(run_dir / "scenario.json"))
    if scenario.geo is None:
        raise ReplayError(f"{run_dir / 'scenario.json'}: geo.origin missing (every run directory records it)")
    o = scenario.geo.origin
    frame = LocalFrame(GeoOrigin(o.lat_deg, o.lon_deg, o.alt_m))
    segs = sorted((_read_json(p) for p in (run_dir / "segments").glob("segment_*.json")), key=lambda d: d["index"])
    summary = _read_json(run_dir / "summary.json")
    events = _read_json(run_dir / "events.json")
    max_speed = max(60.0, 3.0 * float(scenario.uav.speed_range_m_s[1]))  # as the run's intake
    tracks = {}
    for n in VEHICLES:
        p = run_dir / "tlogs" / f"{n}.tlog"
        if not p.exists():
            raise ReplayError(f"{p}: missing")
        tracks[n] = track_from_tlog(p, frame, max_speed)
    return {"scenario": scenario, "segments": segs, "summary": summary, "events": events, "tracks": tracks}


def report_text(run: dict[str, Any], figures: list[Path]) -> str:
    """A short report: outcome, segments, flown distance from the tlogs, formation, events by kind."""
    s = run["summary"]
    kinds: dict[str, int] = {}
    for e in run["events"]:
        kinds[e["kind"]] = kinds.get(e["kind"], 0) + 1
    flown = {n: float(np.nansum(np.hypot(np.diff(t.x_m), np.diff(t.y_m)))) for n, t in run["tracks"].items()}
    det = s.get("detection") or {}
    lines = [
        f"replay of {s.get('scenario')}: verdict {s.get('verdict')}, {s.get('end_reason')}",
        f"detection: {det.get('vehicle')} after {det.get('search_time_s')} s since AUTO" if det else "detection: none",
        f"segments planned: {len(run['segments'])} (numbered from 0)",
        "position reports from the tlogs: " + ", ".join(f"{n} {len(t.x_m)}" for n, t in run["tracks"].items()),
        "distance flown [m]: " + ", ".join(f"{n} {d:.0f}" for n, d in flown.items()),
        "events: " + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items())),
        "figures: " + ", ".join(p.name for p in figures),
    ]
    return "\n".join(lines) + "\n"


def replay_run(run_dir: Path, out_dir: Path) -> tuple[dict[str, np.ndarray], list[Path]]:
    """Recompute the figure data from ``run_dir``'s record, draw it into ``out_dir``; returns (data, files)."""
    from gcs.files.atomic import atomic_write_text
    from gcs.study.run_figures import draw_run_figures, figure_data, save_figure_data

    run = load_run(run_dir)
    s = run["summary"]
    planned = [{n: np.asarray(seg["trajectories"][n], dtype=np.float64) for n in VEHICLES} for seg in run["segments"]]
    data = figure_data(run["scenario"], planned, run["tracks"], (s.get("time_base") or {}).get("window_unix_s"),
                       s.get("detection"), [float(seg["t_start_s"]) for seg in run["segments"]])
    out_dir.mkdir(parents=True, exist_ok=True)
    files = [save_figure_data(data, out_dir / "figure_data.npz")]
    files += draw_run_figures(run["scenario"], data, out_dir, bool(s.get("found")))
    report = out_dir / "report.txt"
    atomic_write_text(report, report_text(run, files))
    return data, [*files, report]
