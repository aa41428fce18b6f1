"""Scenario fields given in WGS84 longitude/latitude -> the planner's local metres.

A crew draws its area, no-fly zones and IPP on a map.  A scenario file may give
them in lon/lat (RFC 7946 order: ``[lon, lat]``) instead of metres; this module
rewrites such a dict into the metre form :class:`planner.scenario.Scenario`
validates, and adds the ``geo`` block so the origin travels with the data.

The local frame is :class:`gcs.geo.local_frame.LocalFrame`: azimuthal
equidistant on WGS84 centred on ``geo.origin``, the area's south-west corner.
Positions convert exactly (a lon/lat -> metres -> lon/lat round trip is below
a millimetre); distances between two points within 50 km of the origin differ
from the WGS84 geodesic by under 0.5 m (``tests/test_geo_frame.py``).

Lon/lat forms (each next to its metre form; give one of the two):

* ``area``: ``{"polygon_lonlat": [[lon, lat], ...], "cell_m": 500}``: the grid
  is the polygon's bounding rectangle in the local frame, rounded up to whole
  cells, and the polygon itself (``area.polygon_m``) is the search area: no
  prior mass and no flight outside it, and it is the inclusion fence.  Without
  ``geo.origin`` the origin is put on its south-west corner.
* ``obstacles[i].polygon_lonlat``, ``start.lon_deg``/``lat_deg`` (with
  ``heading_deg`` from east counter-clockwise or ``course_deg`` clockwise from
  north), ``target.lon_deg``/``lat_deg``, a distance-rings prior's
  ``ipp_lon_deg``/``ipp_lat_deg`` (also inside a ``sum``).
* ``geo``: ``{"origin": {"lat_deg", "lon_deg", "alt_m"}}`` (``alt_m``: home
  altitude AMSL, default 0).
"""

from __future__ import annotations

import math
from typing import Any

from gcs.geo.local_frame import GeoOrigin, LocalFrame

__all__ = ["LonLatError", "has_lonlat", "lonlat_to_local", "ring_lonlat", "south_west_origin"]

_POINT_KEYS = (("start", "start"), ("target", "target"))


class LonLatError(ValueError):
    """A lon/lat field that cannot be converted; the message names it."""


def _num(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise LonLatError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def _lonlat(p: Any, where: str) -> tuple[float, float]:
    if not isinstance(p, list | tuple) or len(p) < 2:
        raise LonLatError(f"{where}: expected a [lon, lat] pair, got {p!r}")
    lon, lat = _num(p[0], f"{where}[0] (lon)"), _num(p[1], f"{where}[1] (lat)")
    if not -180.0 <= lon <= 180.0:
        raise LonLatError(f"{where}: longitude {lon!r} outside [-180, 180] (GeoJSON order is [lon, lat])")
    if not -90.0 <= lat <= 90.0:
        raise LonLatError(f"{where}: latitude {lat!r} outside [-90, 90] (GeoJSON order is [lon, lat])")
    return lon, lat


def ring_lonlat(ring: Any, where: str) -> list[tuple[float, float]]:
    """An open ring of ``(lon, lat)`` (a closing vertex equal to the first is dropped); >= 3 vertices."""
    if not isinstance(ring, list):
        raise LonLatError(f"{where}: expected a list of [lon, lat] pairs")
    pts = [_lonlat(p, f"{where}[{i}]") for i, p in enumerate(ring)]
    if len(pts) >= 2 and pts[0] == pts[-1]:
        pts = pts[:-1]
    if len(set(pts)) < 3:
        raise LonLatError(f"{where}: expected at least 3 distinct [lon, lat] vertices, got {len(set(pts))}")
    return pts


def has_lonlat(data: dict[str, Any]) -> bool:
    """Whether any field of the scenario dict is given in lon/lat."""
    area = data.get("area")
    if isinstance(area, dict) and "polygon_lonlat" in area:
        return True
    for ob in data.get("obstacles") or []:
        if isinstance(ob, dict) and "polygon_lonlat" in ob:
            return True
    for key, _ in _POINT_KEYS:
        v = data.get(key)
        if isinstance(v, dict) and ("lon_deg" in v or "lat_deg" in v):
            return True
    return any("ipp_lon_deg" in t or "ipp_lat_deg" in t for t in _ring_priors(data.get("prior")))


def _ring_priors(prior: Any) -> list[dict[str, Any]]:
    if not isinstance(prior, dict):
        return []
    if prior.get("kind") == "sum":
        return [t["prior"] for t in prior.get("terms") or [] if isinstance(t, dict) and isinstance(t.get("prior"), dict)
                and t["prior"].get("kind") == "distance_rings"]
    return [prior] if prior.get("kind") == "distance_rings" else []


def _origin(geo: Any) -> GeoOrigin | None:
    if geo is None or (isinstance(geo, dict) and geo.get("origin") is None):
        return None
    if not isinstance(geo, dict) or not isinstance(geo.get("origin"), dict):
        raise LonLatError("geo.origin: expected {\"lat_deg\": .., \"lon_deg\": .., \"alt_m\": ..}")
    o = geo["origin"]
    try:
        return GeoOrigin(o.get("lat_deg"), o.get("lon_deg"), o.get("alt_m", 0.0))
    except ValueError as exc:
        raise LonLatError(f"geo.origin.{exc}") from None


def south_west_origin(ring: list[tuple[float, float]], alt_m: float) -> GeoOrigin:
    """The origin on the south-west corner of the ring's bounding rectangle in its own local frame.

    The frame depends on the origin, so the corner is found by fixed-point
    iteration (three rounds move it by well under a millimetre).
    """
    lon0 = min(p[0] for p in ring)
    lat0 = min(p[1] for p in ring)
    origin = GeoOrigin(lat0, lon0, alt_m)
    for _ in range(6):
        frame = LocalFrame(origin)
        x, y = frame.to_local([p[1] for p in ring], [p[0] for p in ring])
        x0, y0 = float(x.min()), float(y.min())
        if abs(x0) < 1e-4 and abs(y0) < 1e-4:
            break
        lat, lon = frame.to_wgs84(x0, y0)
        origin = GeoOrigin(lat, lon, alt_m)
    return origin


def lonlat_to_local(data: dict[str, Any]) -> dict[str, Any]:
    """The scenario dict with every lon/lat field replaced by its metre form and ``geo`` filled in.

    A dict without lon/lat fields is returned unchanged (its ``geo`` block, if
    any, is left to the model's validation).

    Raises
    ------
    LonLatError
        A lon/lat field without any origin to refer it to, a malformed pair, an
        area polygon reaching west or south of a given origin.
    """
    if not has_lonlat(data):
        return data
    out = dict(data)
    geo_in = out.get("geo")
    origin = _origin(geo_in)
    area = out.get("area")
    area_ring: list[tuple[float, float]] | None = None
    if isinstance(area, dict) and "polygon_lonlat" in area:
        area_ring = ring_lonlat(area["polygon_lonlat"], "area.polygon_lonlat")
        if origin is None:
            alt = _num(geo_in.get("alt_m", 0.0), "geo.alt_m") if isinstance(geo_in, dict) else 0.0
            origin = south_west_origin(area_ring, alt)
    if origin is None:
        raise LonLatError("geo.origin: positions are given in lon/lat but the scenario has no geo.origin "
                          "(and no area.polygon_lonlat to put it on)")
    frame = LocalFrame(origin)

    def xy(lon: float, lat: float) -> tuple[float, float]:
        x, y = frame.to_local(lat, lon)
        return round(x, 4), round(y, 4)

    if area_ring is not None:
        assert isinstance(area, dict)
        cell = _num(area.get("cell_m"), "area.cell_m")
        if cell <= 0:
            raise LonLatError(f"area.cell_m: expected a positive cell size in metres, got {cell!r}")
        pts = [xy(*p) for p in area_ring]
        west = min(p[0] for p in pts)
        south = min(p[1] for p in pts)
        if west < -0.5 or south < -0.5:
            raise LonLatError(f"area.polygon_lonlat: reaches {max(-west, -south):.1f} m west/south of geo.origin, "
                              "which must be the area's south-west corner (leave geo.origin out to have it computed)")
        # a vertex within 1 mm past a cell line is on it (lon/lat round trips move vertices by < 1 mm)
        nx = max(2, math.ceil((max(p[0] for p in pts) - 1e-3) / cell))
        ny = max(2, math.ceil((max(p[1] for p in pts) - 1e-3) / cell))
        extra = {k: v for k, v in area.items() if k not in ("polygon_lonlat", "cell_m")}
        out["area"] = {**extra, "width_m": nx * cell, "height_m": ny * cell, "nx": nx, "ny": ny,
                       "polygon_m": [[max(0.0, x), max(0.0, y)] for x, y in pts]}
    obstacles = []
    for i, ob in enumerate(out.get("obstacles") or []):
        if isinstance(ob, dict) and "polygon_lonlat" in ob:
            ring = ring_lonlat(ob["polygon_lonlat"], f"obstacles[{i}].polygon_lonlat")
            ob = {**{k: v for k, v in ob.items() if k != "polygon_lonlat"}, "polygon_m": [list(xy(*p)) for p in ring]}
        obstacles.append(ob)
    if "obstacles" in out:
        out["obstacles"] = obstacles
    for key, where in _POINT_KEYS:
        v = out.get(key)
        if isinstance(v, dict) and ("lon_deg" in v or "lat_deg" in v):
            lon, lat = _lonlat([v.get("lon_deg"), v.get("lat_deg")], f"{where}.lon_deg/lat_deg")
            rest = {k: val for k, val in v.items() if k not in ("lon_deg", "lat_deg", "course_deg")}
            x, y = xy(lon, lat)
            rest.update(x_m=x, y_m=y)
            if "course_deg" in v:
                rest["heading_deg"] = round((90.0 - _num(v["course_deg"], f"{where}.course_deg")) % 360.0, 9)
            out[key] = rest
    out["prior"] = _prior_local(out.get("prior"), xy)
    geo_out = {k: v for k, v in (geo_in or {}).items() if k not in ("alt_m",)} if isinstance(geo_in, dict) else {}
    geo_out["origin"] = {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg, "alt_m": origin.alt_m}
    if area_ring is not None:
        geo_out["area_polygon_lonlat"] = [list(p) for p in area_ring]
    out["geo"] = geo_out
    return out


def _prior_local(prior: Any, xy: Any) -> Any:
    def one(p: dict[str, Any], where: str) -> dict[str, Any]:
        if p.get("kind") != "distance_rings" or not ("ipp_lon_deg" in p or "ipp_lat_deg" in p):
            return p
        lon, lat = _lonlat([p.get("ipp_lon_deg"), p.get("ipp_lat_deg")], f"{where}.ipp_lon_deg/ipp_lat_deg")
        x, y = xy(lon, lat)
        rest = {k: v for k, v in p.items() if k not in ("ipp_lon_deg", "ipp_lat_deg")}
        return {**rest, "ipp_x_m": x, "ipp_y_m": y}

    if not isinstance(prior, dict):
        return prior
    if prior.get("kind") == "sum" and isinstance(prior.get("terms"), list):
        terms = []
        for k, t in enumerate(prior["terms"]):
            if isinstance(t, dict) and isinstance(t.get("prior"), dict):
                t = {**t, "prior": one(t["prior"], f"prior.terms[{k}].prior")}
            terms.append(t)
        return {**prior, "terms": terms}
    return one(prior, "prior")
