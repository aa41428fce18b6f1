"""A plan (``plan.json``) as GeoJSON features in WGS84: what a crew puts back on its map.

Every feature has a ``role`` property: ``area`` (the drawn polygon, the
search area, when the scenario has one, else the grid rectangle), ``grid`` (the
cell grid's rectangle), ``obstacle``, ``grown_obstacle`` (confidence area, grown
by Rs), ``start``, ``ipp``, ``target``, ``belief_cell`` (``probability`` =
the cell's share of the final belief), ``path`` (one LineString per vehicle),
``waypoint`` (the mission items uploaded, with ``seq``/``command``/``alt_m``),
``detection``.  The ``area``/``obstacle``/``ipp``/``target``/``start``
features re-import with ``mts-gcs scenario from-geojson``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from gcs.geo import geojson as gj
from gcs.geo.local_frame import LocalFrame

__all__ = ["belief_features", "plan_features", "scenario_features"]

#: at most this many positions per planned path (evenly thinned; the mission items keep every waypoint)
MAX_PATH_POINTS = 4000


def _lonlat(frame: LocalFrame, pts: Sequence[Sequence[float]] | np.ndarray) -> list[tuple[float, float]]:
    a = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    lat, lon = frame.to_wgs84(a[:, 0], a[:, 1])
    return list(zip(lon.tolist(), lat.tolist(), strict=True))


def scenario_features(sc: dict[str, Any], frame: LocalFrame) -> list[dict[str, Any]]:
    """Area, grid, obstacles, start, IPP and target of a scenario dict (metre form, with ``geo``)."""
    out: list[dict[str, Any]] = []
    area = sc["area"]
    w, h = float(area["width_m"]), float(area["height_m"])
    cell_m = w / int(area["nx"])
    rect = _lonlat(frame, [(0, 0), (w, 0), (w, h), (0, h)])
    drawn = (sc.get("geo") or {}).get("area_polygon_lonlat")
    if not drawn and area.get("polygon_m"):  # a drawn area given in metres
        drawn = _lonlat(frame, area["polygon_m"])
    out.append(gj.feature(gj.polygon(drawn if drawn else rect), role="area", name=sc.get("name", ""),
                          cell_m=cell_m, alt_m=frame.origin.alt_m))
    out.append(gj.feature(gj.polygon(rect), role="grid", nx=int(area["nx"]), ny=int(area["ny"]),
                          width_m=w, height_m=h))
    for ob in sc.get("obstacles") or []:
        out.append(gj.feature(gj.polygon(_lonlat(frame, ob["polygon_m"])), role="obstacle", name=ob.get("name", "")))
    st = sc.get("start")
    if st:
        out.append(gj.feature(gj.point(_lonlat(frame, [(st["x_m"], st["y_m"])])[0]), role="start",
                              heading_deg=st.get("heading_deg", 0.0)))
    prior = sc.get("prior") or {}
    rings = [t["prior"] for t in prior.get("terms", [])] if prior.get("kind") == "sum" else [prior]
    for p in rings:
        if p.get("kind") == "distance_rings":
            props = {k: p[k] for k in ("rings", "lognormal", "sector_weights") if p.get(k) is not None}
            out.append(gj.feature(gj.point(_lonlat(frame, [(p["ipp_x_m"], p["ipp_y_m"])])[0]), role="ipp", **props))
    tg = sc.get("target")
    if tg:
        out.append(gj.feature(gj.point(_lonlat(frame, [(tg["x_m"], tg["y_m"])])[0]), role="target"))
    return out


def belief_features(values: Sequence[Sequence[float]], width_m: float, height_m: float,
                    frame: LocalFrame, min_probability: float = 0.0) -> list[dict[str, Any]]:
    """One polygon per belief cell (``values[j][i]``, row 0 south) with its ``probability``."""
    v = np.asarray(values, dtype=np.float64)
    ny, nx = v.shape
    total = float(v.sum())
    prob = v / total if total > 0 else v
    xs, ys = np.linspace(0.0, width_m, nx + 1), np.linspace(0.0, height_m, ny + 1)
    gx, gy = np.meshgrid(xs, ys)
    lat, lon = frame.to_wgs84(gx, gy)
    out = []
    for j in range(ny):
        for i in range(nx):
            if prob[j, i] < min_probability:
                continue
            ring = [(lon[j, i], lat[j, i]), (lon[j, i + 1], lat[j, i + 1]), (lon[j + 1, i + 1], lat[j + 1, i + 1]),
                    (lon[j + 1, i], lat[j + 1, i])]
            out.append(gj.feature(gj.polygon(ring), role="belief_cell", i=i, j=j,
                                  probability=round(float(prob[j, i]), 9)))
    return out


def _thin(rows: np.ndarray, limit: int) -> np.ndarray:
    if len(rows) <= limit:
        return rows
    keep = np.unique(np.linspace(0, len(rows) - 1, limit).round().astype(int))
    kept: np.ndarray = rows[keep]
    return kept


def plan_features(plan: dict[str, Any], frame: LocalFrame, altitude_m: float = 120.0,
                  waypoints: bool = True) -> list[dict[str, Any]]:
    """Every layer of a plan dict (see the module docstring) in ``frame``."""
    from gcs.mission.from_plan import missions_from_plan
    from gcs.mission.mav_codes import is_global_frame
    from gcs.mission.options import MissionOptions

    sc = plan["scenario"]
    out = scenario_features(sc, frame)
    for poly in plan.get("grown_obstacles_m") or []:
        out.append(gj.feature(gj.polygon(_lonlat(frame, poly)), role="grown_obstacle"))
    fb = plan["final_belief"]
    out.extend(belief_features(fb["values"], sc["area"]["width_m"], sc["area"]["height_m"], frame))
    for name, rows in plan["trajectories"].items():
        a = _thin(np.asarray(rows, dtype=np.float64), MAX_PATH_POINTS)
        if len(a) < 2:
            continue
        out.append(gj.feature(gj.line(_lonlat(frame, a[:, 1:3])), role="path", vehicle=name,
                              t_start_s=float(a[0, 0]), t_end_s=float(a[-1, 0])))
    if waypoints:
        missions = missions_from_plan(plan, frame, MissionOptions(altitude_m=altitude_m))
        for name, items in missions.items():
            for it in items:
                if not is_global_frame(it.frame) or (it.x == 0 and it.y == 0):
                    continue
                out.append(gj.feature(gj.point((it.y / 1e7, it.x / 1e7)), role="waypoint", vehicle=name,
                                      seq=it.seq, command=it.command, alt_m=round(float(it.z), 3)))
    det = plan.get("detection")
    if det:
        out.append(gj.feature(gj.point(_lonlat(frame, [det["position_m"]])[0]), role="detection",
                              vehicle=det["vehicle"], t_s=det["t_s"]))
    return out
