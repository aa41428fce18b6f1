"""GeoJSON (RFC 7946) building blocks and the validity check the exports must pass.

RFC 7946 wants ``[lon, lat]`` positions in WGS84, closed linear rings (first
position = last, at least four positions) with the exterior ring
counter-clockwise (the right-hand rule), and a ``FeatureCollection`` of
``Feature`` objects each with ``geometry`` and ``properties``.  QGIS,
geojson.io and Google Earth's importer all read that; :func:`validate` checks
exactly those rules so a test can refuse an export that breaks one.

Examples
--------
>>> ring = closed_ccw([(0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 0.0)])  # clockwise in
>>> ring[0] == ring[-1], signed_area(ring) > 0
(True, True)
>>> validate(collection([feature(polygon([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]), role="area")]))
[]
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

__all__ = ["closed_ccw", "collection", "feature", "line", "point", "polygon", "signed_area", "validate"]

#: decimals kept in exported positions: 1e-9 deg is 0.1 mm
DECIMALS = 9

LonLat = tuple[float, float]


def _pos(p: Sequence[float]) -> list[float]:
    return [round(float(p[0]), DECIMALS), round(float(p[1]), DECIMALS), *[round(float(v), 3) for v in p[2:3]]]


def signed_area(ring: Sequence[Sequence[float]]) -> float:
    """Shoelace area in the lon/lat plane: > 0 for a counter-clockwise ring."""
    s = 0.0
    for (x0, y0, *_), (x1, y1, *_) in zip(ring, [*ring[1:], ring[0]], strict=True):
        s += x0 * y1 - x1 * y0
    return 0.5 * s


def closed_ccw(points: Sequence[Sequence[float]]) -> list[list[float]]:
    """The ring closed (first = last) and turned counter-clockwise (RFC 7946's exterior rings)."""
    pts = [_pos(p) for p in points]
    if len(pts) > 1 and pts[0][:2] == pts[-1][:2]:
        pts = pts[:-1]
    if signed_area(pts) < 0:
        pts = pts[::-1]
    return [*pts, pts[0]]


def point(p: Sequence[float]) -> dict[str, Any]:
    return {"type": "Point", "coordinates": _pos(p)}


def line(points: Iterable[Sequence[float]]) -> dict[str, Any]:
    return {"type": "LineString", "coordinates": [_pos(p) for p in points]}


def polygon(points: Sequence[Sequence[float]]) -> dict[str, Any]:
    return {"type": "Polygon", "coordinates": [closed_ccw(points)]}


def feature(geometry: dict[str, Any], **properties: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": geometry, "properties": properties}


def collection(features: list[dict[str, Any]], **foreign: Any) -> dict[str, Any]:
    """A ``FeatureCollection``; ``foreign`` members (RFC 7946 section 6.1) describe the file."""
    return {"type": "FeatureCollection", **foreign, "features": features}


def _check_position(p: Any, where: str, errors: list[str]) -> None:
    if not isinstance(p, list) or len(p) not in (2, 3) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in p):
        errors.append(f"{where}: expected [lon, lat] or [lon, lat, alt] of finite numbers, got {p!r}")
        return
    if not (-180.0 <= p[0] <= 180.0 and -90.0 <= p[1] <= 90.0):
        errors.append(f"{where}: [lon, lat] {p[:2]} outside [-180, 180] x [-90, 90]")


def _check_geometry(g: Any, where: str, errors: list[str]) -> None:
    if not isinstance(g, dict) or "type" not in g:
        errors.append(f"{where}: expected a geometry object with a type")
        return
    kind, coords = g["type"], g.get("coordinates")
    if kind == "Point":
        _check_position(coords, f"{where}.coordinates", errors)
    elif kind in ("LineString", "MultiPoint"):
        if not isinstance(coords, list) or (kind == "LineString" and len(coords) < 2):
            errors.append(f"{where}: a {kind} needs a list of positions (a LineString at least two)")
            return
        for i, p in enumerate(coords):
            _check_position(p, f"{where}.coordinates[{i}]", errors)
    elif kind == "Polygon":
        if not isinstance(coords, list) or not coords:
            errors.append(f"{where}: a Polygon needs at least one linear ring")
            return
        for r, ring in enumerate(coords):
            w = f"{where}.coordinates[{r}]"
            if not isinstance(ring, list) or len(ring) < 4:
                errors.append(f"{w}: a linear ring needs at least four positions")
                continue
            for i, p in enumerate(ring):
                _check_position(p, f"{w}[{i}]", errors)
            if ring[0] != ring[-1]:
                errors.append(f"{w}: ring not closed (first position != last)")
            area = signed_area(ring[:-1])
            if r == 0 and area <= 0:
                errors.append(f"{w}: exterior ring must be counter-clockwise (right-hand rule)")
            if r > 0 and area >= 0:
                errors.append(f"{w}: hole must be clockwise (right-hand rule)")
    else:
        errors.append(f"{where}: geometry type {kind!r} not used by mts-gcs")


def validate(doc: Any) -> list[str]:
    """Every RFC 7946 rule ``doc`` breaks (empty list: valid)."""
    errors: list[str] = []
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        return ["top level: expected a FeatureCollection"]
    if "crs" in doc:
        errors.append("top level: 'crs' was removed by RFC 7946 (positions are WGS84 lon/lat)")
    feats = doc.get("features")
    if not isinstance(feats, list):
        return [*errors, "features: expected a list"]
    for k, f in enumerate(feats):
        where = f"features[{k}]"
        if not isinstance(f, dict) or f.get("type") != "Feature":
            errors.append(f"{where}: expected a Feature")
            continue
        if "properties" not in f or not (f["properties"] is None or isinstance(f["properties"], dict)):
            errors.append(f"{where}.properties: expected an object or null")
        _check_geometry(f.get("geometry"), f"{where}.geometry", errors)
    return errors
