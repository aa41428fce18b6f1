"""A run directory as GeoJSON features: what was flown, where the survivor was seen, what happened.

Reads only the run directory (``scenario.json`` with its ``geo.origin``,
``segments/segment_K.json``, ``tlogs/VEHICLE.tlog``, ``summary.json``,
``events.json``), so a run can be put on a map long after it flew.  Roles
besides the scenario's (:func:`gcs.geo.export_plan.scenario_features`):
``track`` (one LineString per vehicle, the positions the vehicle reported in
its ``.tlog``), ``path`` (per vehicle, the planned segments joined),
``detection`` and ``event`` (a point per event at its vehicle's - else the
leader's - reported position when it happened).

Event times are GCS wall seconds since the run started; the ``.tlog`` stamps
are UNIX seconds.  The offset between the two comes from the detection (its
wall time and the tlog instant its vehicle was nearest the detection point,
``timing = "detection"``) or, without one, from the first tlog record
(``timing = "tlog start"``, good to the links' opening time).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from gcs.geo import geojson as gj
from gcs.geo.export_plan import scenario_features
from gcs.geo.local_frame import LocalFrame
from gcs.geo.origin import OriginError, origin_from_dict
from gcs.study.tlog_metrics import positions_from_tlog
from planner.search import VEHICLES

__all__ = ["run_features"]

#: at most this many positions per flown track (evenly thinned)
MAX_TRACK_POINTS = 5000


def _read(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: file not found (not a run directory?)") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: invalid JSON at line {exc.lineno}: {exc.msg}") from None


def run_frame(run_dir: Path) -> tuple[dict[str, Any], LocalFrame]:
    """The run's scenario dict and its local frame (refused without an origin)."""
    sc = _read(run_dir / "scenario.json")
    origin = origin_from_dict(sc, str(run_dir / "scenario.json"))
    if origin is None:
        raise OriginError(f"origin: {run_dir / 'scenario.json'} has no geo.origin (a run flown before origins "
                          "were recorded); it cannot be placed on a map")
    return sc, LocalFrame(origin)


def _thin(a: np.ndarray, limit: int) -> np.ndarray:
    if len(a) <= limit:
        return a
    kept: np.ndarray = a[np.unique(np.linspace(0, len(a) - 1, limit).round().astype(int))]
    return kept


def run_features(run_dir: str | Path) -> list[dict[str, Any]]:
    """Every layer of a run directory (see the module docstring)."""
    rd = Path(run_dir)
    sc, frame = run_frame(rd)
    out = scenario_features(sc, frame)
    # planned paths: the segments' trajectories joined per vehicle
    seg_files = sorted((rd / "segments").glob("segment_*.json"), key=lambda p: int(p.stem.split("_")[1]))
    planned: dict[str, list[list[float]]] = {n: [] for n in VEHICLES}
    for p in seg_files:
        seg = _read(p)
        for n, rows in (seg.get("trajectories") or {}).items():
            planned.setdefault(n, []).extend([r[1], r[2]] for r in rows)
    for n, pts in planned.items():
        if len(pts) >= 2:
            lat, lon = frame.to_wgs84(*np.asarray(_thin(np.asarray(pts), 4000)).T)
            out.append(gj.feature(gj.line(zip(lon.tolist(), lat.tolist(), strict=True)), role="path", vehicle=n,
                                  segments=len(seg_files)))
    tracks: dict[str, np.ndarray] = {}
    for n in VEHICLES:
        tlog = rd / "tlogs" / f"{n}.tlog"
        if not tlog.exists():
            continue
        pos = positions_from_tlog(tlog)  # unix s, lat, lon
        if len(pos) < 2:
            continue
        tracks[n] = pos
        t = _thin(pos, MAX_TRACK_POINTS)
        out.append(gj.feature(gj.line(zip(t[:, 2].tolist(), t[:, 1].tolist(), strict=True)), role="track",
                              vehicle=n, t_start_unix_s=float(pos[0, 0]), t_end_unix_s=float(pos[-1, 0]),
                              reports=len(pos)))
    summary = _read(rd / "summary.json") if (rd / "summary.json").exists() else {}
    det = summary.get("detection")
    offset, timing = None, "none"
    if det and det.get("position_m") is not None:
        lat, lon = frame.to_wgs84(*det["position_m"])
        out.append(gj.feature(gj.point((lon, lat)), role="detection", vehicle=det.get("vehicle"),
                              search_time_s=det.get("search_time_s"), wall_s=det.get("wall_s")))
        tr = tracks.get(det.get("vehicle", ""))
        if tr is not None and det.get("wall_s") is not None:
            x, y = frame.to_local(tr[:, 1], tr[:, 2])
            k = int(np.argmin(np.hypot(x - det["position_m"][0], y - det["position_m"][1])))
            offset, timing = float(tr[k, 0]) - float(det["wall_s"]), "detection"
    if offset is None and tracks:
        offset, timing = min(float(t[0, 0]) for t in tracks.values()), "tlog start"
    events = _read(rd / "events.json") if (rd / "events.json").exists() else []
    for e in events:
        if offset is None or e.get("kind") == "telemetry":
            continue
        tr = tracks.get(e.get("vehicle") or "leader") if tracks else None
        if tr is None:
            continue
        t_unix = offset + float(e.get("wall_s", 0.0))
        lat = float(np.interp(t_unix, tr[:, 0], tr[:, 1]))
        lon = float(np.interp(t_unix, tr[:, 0], tr[:, 2]))
        out.append(gj.feature(gj.point((lon, lat)), role="event", kind=e.get("kind"), vehicle=e.get("vehicle"),
                              wall_s=e.get("wall_s"), message=str(e.get("message", ""))[:500], timing=timing))
    return out
