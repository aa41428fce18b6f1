"""A GeoJSON FeatureCollection drawn in a GIS -> a geo-referenced scenario (``mts-gcs scenario from-geojson``).

Features are picked by their ``role`` property (``properties.role``):

* ``area`` (one Polygon): the search area; ``cell_m`` (grid cell, default the
  template's), ``alt_m`` (home altitude AMSL, default 0) and ``name`` may be set
  on it.  The local origin goes on the south-west corner of its bounding
  rectangle (the grid); the polygon itself is the search area: no prior mass
  and no flight outside it, and it is the uploaded inclusion fence.
* ``obstacle`` (Polygon, any number): no-fly zones (``name`` optional).
* ``ipp`` (Point): the initial planning point; with ``r25_m``..``r95_m`` (or a
  ``rings`` object) the prior becomes ISRID distance rings around it.
* ``target`` (Point): the hidden survivor (simulation only).
* ``start`` (Point): the leader's start, ``heading_deg`` (from east,
  counter-clockwise) or ``course_deg`` (compass); default the IPP, else the area
  polygon's centroid (a point inside it when the centroid is not), heading north.

Everything else (UAVs, formation, optimiser, stop rule) comes from the template
scenario.  Without an IPP the prior is uniform over the cells whose centre lies
inside the drawn polygon (and zero outside it).  Every problem is one line.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import Point, Polygon

from gcs.geo.local_frame import LocalFrame
from gcs.geo.scenario_lonlat import LonLatError, lonlat_to_local, ring_lonlat

__all__ = ["ROLES", "scenario_from_geojson"]

ROLES = ("area", "obstacle", "ipp", "target", "start")
_RING_KEYS = ("r25_m", "r50_m", "r75_m", "r95_m")


_Found = dict[str, list[tuple[int, dict[str, Any]]]]


class GeoJsonError(ValueError):
    """A FeatureCollection that cannot become a scenario; the message names the feature."""


def _features(doc: Any, source: str) -> _Found:
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection" or not isinstance(doc.get("features"), list):
        raise GeoJsonError(f"{source}: expected a GeoJSON FeatureCollection")
    by_role: dict[str, list[tuple[int, dict[str, Any]]]] = {r: [] for r in ROLES}
    for k, f in enumerate(doc["features"]):
        if not isinstance(f, dict) or not isinstance(f.get("geometry"), dict):
            raise GeoJsonError(f"{source}: features[{k}]: expected a Feature with a geometry")
        role = (f.get("properties") or {}).get("role")
        if role in by_role:
            by_role[role].append((k, f))
    return by_role


def _geometry(k: int, f: dict[str, Any], kind: str, role: str) -> Any:
    g = f["geometry"]
    if g.get("type") != kind:
        raise GeoJsonError(f"features[{k}] (role {role}): expected a {kind}, got {g.get('type')!r}")
    coords = g.get("coordinates")
    if kind == "Polygon":
        if not isinstance(coords, list) or not coords:
            raise GeoJsonError(f"features[{k}] (role {role}): a Polygon needs a ring")
        if len(coords) > 1:
            raise GeoJsonError(f"features[{k}] (role {role}): polygons with holes are not supported; "
                               "draw the hole as an obstacle")
        return coords[0]
    return coords


def _one(by_role: _Found, role: str, required: bool) -> tuple[int, dict[str, Any]] | None:
    found = by_role[role]
    if len(found) > 1:
        raise GeoJsonError(f"role {role}: expected one feature, got {len(found)} (features {[k for k, _ in found]})")
    if not found and required:
        raise GeoJsonError(f"role {role}: expected one Polygon feature with properties.role = {role!r}, got none")
    return found[0] if found else None


def _rings(props: dict[str, Any], template_prior: dict[str, Any]) -> dict[str, Any] | None:
    if isinstance(props.get("rings"), dict):
        return dict(props["rings"])
    if all(k in props for k in _RING_KEYS):
        return {k: props[k] for k in _RING_KEYS}
    if template_prior.get("kind") == "distance_rings" and template_prior.get("rings"):
        return dict(template_prior["rings"])
    return None


def scenario_from_geojson(doc: Any, template: dict[str, Any], source: str = "geojson",
                          name: str | None = None) -> dict[str, Any]:
    """The scenario dict (lon/lat form, with ``geo``) of a FeatureCollection and a template scenario dict."""
    by_role = _features(doc, source)
    k_area, area_f = _one(by_role, "area", True) or (0, {})
    aprops = area_f.get("properties") or {}
    try:
        ring = ring_lonlat(_geometry(k_area, area_f, "Polygon", "area"), f"features[{k_area}] (role area)")
        t_area = template.get("area") or {}
        cell = aprops.get("cell_m") or (t_area["width_m"] / t_area["nx"] if "width_m" in t_area else None)
        if cell is None:
            raise GeoJsonError(f"features[{k_area}] (role area): give properties.cell_m (the template has no grid)")
        out: dict[str, Any] = {k: v for k, v in template.items() if k not in ("geo", "area", "obstacles", "start",
                                                                              "target", "prior")}
        out["name"] = name or aprops.get("name") or template.get("name", "geojson")
        out["description"] = f"from {source} (template {template.get('name', '?')})"
        out["geo"] = {"alt_m": float(aprops.get("alt_m", 0.0))}
        out["area"] = {"polygon_lonlat": [list(p) for p in ring], "cell_m": float(cell)}
        out["obstacles"] = []
        for k, f in by_role["obstacle"]:
            oring = ring_lonlat(_geometry(k, f, "Polygon", "obstacle"), f"features[{k}] (role obstacle)")
            oname = (f.get("properties") or {}).get("name") or f"obstacle {len(out['obstacles']) + 1}"
            out["obstacles"].append({"name": str(oname), "polygon_lonlat": [list(p) for p in oring]})
        ipp = _one(by_role, "ipp", False)
        ipp_ll: list[float] | None = None
        if ipp is not None:
            ipp_ll = _geometry(ipp[0], ipp[1], "Point", "ipp")
            iprops = ipp[1].get("properties") or {}
            rings = _rings(iprops, template.get("prior") or {})
            prior: dict[str, Any] = {"kind": "distance_rings", "ipp_lon_deg": ipp_ll[0], "ipp_lat_deg": ipp_ll[1]}
            if isinstance(iprops.get("lognormal"), dict):
                prior["lognormal"] = iprops["lognormal"]
            elif rings is not None:
                prior["rings"] = rings
            else:
                raise GeoJsonError(f"features[{ipp[0]}] (role ipp): give r25_m, r50_m, r75_m, r95_m (ISRID rings) "
                                   "or lognormal on the IPP, or use a distance-rings template")
            if iprops.get("sector_weights") is not None:
                prior["sector_weights"] = iprops["sector_weights"]
            out["prior"] = prior
        start = _one(by_role, "start", False)
        sprops = (start[1].get("properties") or {}) if start else {}
        s_ll = _geometry(start[0], start[1], "Point", "start") if start else ipp_ll
        st: dict[str, Any] = {}
        if "course_deg" in sprops:
            st["course_deg"] = sprops["course_deg"]
        else:
            st["heading_deg"] = sprops.get("heading_deg", 90.0)
        out["start"] = st
        if s_ll is not None:
            st.update(lon_deg=s_ll[0], lat_deg=s_ll[1])
        target = _one(by_role, "target", False)
        if target is not None:
            t_ll = _geometry(target[0], target[1], "Point", "target")
            out["target"] = {"lon_deg": t_ll[0], "lat_deg": t_ll[1]}
        elif (out.get("stop") or {}).get("mode") == "detection":
            out["stop"] = {**out["stop"], "mode": "segments"}  # nothing to detect: fly the N segments
        local = lonlat_to_local({**out, "prior": out.get("prior", {"kind": "grid", "values": [[1.0]]}),
                                 "start": st if s_ll is not None else {"x_m": 0.0, "y_m": 0.0}})
    except LonLatError as exc:
        raise GeoJsonError(f"{source}: {exc}") from None
    a = local["area"]
    if s_ll is None:  # the drawn area's centroid, or a point inside it when the centroid is not (an L shape)
        frame = LocalFrame(_origin(local))
        poly = Polygon(a["polygon_m"])
        c = poly.centroid if poly.contains(poly.centroid) else poly.representative_point()
        lat, lon = frame.to_wgs84(c.x, c.y)
        st.update(lon_deg=round(lon, 9), lat_deg=round(lat, 9))
    if "prior" not in out:
        out["prior"] = {"kind": "grid", "values": _inside_mask(local)}
    out["geo"] = {"origin": local["geo"]["origin"]}
    return out


def _origin(local: dict[str, Any]) -> Any:
    from gcs.geo.local_frame import GeoOrigin

    o = local["geo"]["origin"]
    return GeoOrigin(o["lat_deg"], o["lon_deg"], o["alt_m"])


def _inside_mask(local: dict[str, Any]) -> list[list[float]]:
    """1 for the cells whose centre lies in the drawn area polygon, 0 elsewhere (row 0 south)."""
    a = local["area"]
    frame = LocalFrame(_origin(local))
    ring = local["geo"]["area_polygon_lonlat"]
    x, y = frame.to_local([p[1] for p in ring], [p[0] for p in ring])
    poly = Polygon(np.column_stack([x, y]))
    dx, dy = a["width_m"] / a["nx"], a["height_m"] / a["ny"]
    return [[1.0 if poly.contains(Point((i + 0.5) * dx, (j + 0.5) * dy)) else 0.0 for i in range(a["nx"])]
            for j in range(a["ny"])]


def load_geojson(path: str | Path) -> Any:
    p = Path(path)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise GeoJsonError(f"{p}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise GeoJsonError(f"{p}: cannot read ({exc})") from None
    except json.JSONDecodeError as exc:
        raise GeoJsonError(f"{p}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
