"""The panel's map transform: local metres -> WGS84 as a cubic polynomial the browser evaluates.

The planner, the links and the service all work in the local frame
(:class:`gcs.geo.local_frame.LocalFrame`, azimuthal equidistant on WGS84).
The browser has no pyproj, so the server fits ``lat(u, v)`` and ``lon(u, v)``
(``u = x / W``, ``v = y / H``) as full cubics over the area plus a 25 % margin
by least squares and reports the largest error of the fit on a finer grid
(``residual_m``: millimetres for a 20 km area; the test requires < 0.05 m).
The cursor read-out needs no inverse: Leaflet gives the lat/lon itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pyproj import Geod

from gcs.geo.local_frame import GeoOrigin, LocalFrame

__all__ = ["display_fit", "evaluate_fit"]

_EXPONENTS = [(i, j) for i in range(4) for j in range(4 - i)]  # u^i v^j, i + j <= 3
_GEOD = Geod(ellps="WGS84")


def _design(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.column_stack([u ** i * v ** j for i, j in _EXPONENTS])


def display_fit(origin: GeoOrigin, width_m: float, height_m: float) -> dict[str, Any]:
    """Coefficients of the cubic fit (``terms``: ``[i, j]`` of ``u^i v^j``) and its worst error in metres."""
    frame = LocalFrame(origin)
    g = np.linspace(-0.25, 1.25, 25)
    u, v = (a.ravel() for a in np.meshgrid(g, g))
    lat, lon = frame.to_wgs84(u * width_m, v * height_m)
    a = _design(u, v)
    c_lat = np.linalg.lstsq(a, lat - origin.lat_deg, rcond=None)[0]
    c_lon = np.linalg.lstsq(a, lon - origin.lon_deg, rcond=None)[0]
    fit = {"origin": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg, "alt_m": origin.alt_m},
           "width_m": width_m, "height_m": height_m, "terms": [list(t) for t in _EXPONENTS],
           "lat": c_lat.tolist(), "lon": c_lon.tolist()}
    g2 = np.linspace(-0.25, 1.25, 61)
    u2, v2 = (b.ravel() for b in np.meshgrid(g2, g2))
    lat2, lon2 = frame.to_wgs84(u2 * width_m, v2 * height_m)
    flat, flon = evaluate_fit(fit, u2 * width_m, v2 * height_m)
    fit["residual_m"] = float(np.max(_GEOD.inv(lon2, lat2, flon, flat)[2]))
    return fit


def evaluate_fit(fit: dict[str, Any], x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the panel's ``toLatLng`` computes (the same sums, in numpy)."""
    a = _design(np.asarray(x_m) / fit["width_m"], np.asarray(y_m) / fit["height_m"])
    return (fit["origin"]["lat_deg"] + a @ np.asarray(fit["lat"]),
            fit["origin"]["lon_deg"] + a @ np.asarray(fit["lon"]))
