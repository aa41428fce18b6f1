"""A probability map as a georeferenced raster (GeoTIFF, or CSV/PNG with explicit lon/lat bounds) -> a grid prior.

A GIS or a lost-person model hands over a raster; the planner needs ``ny x nx``
cell values in its local frame.  The prior form (the top-level ``prior``, or
a term of a ``sum`` prior: ``{"kind": "sum", "terms": [{"weight": .., "prior":
{"kind": "raster", ..}}, ..]}``)::

    {"kind": "raster", "path": "prob.tif"}
    {"kind": "raster", "path": "prob.csv" | "prob.png", "bounds_lonlat": [west, south, east, north]}

A GeoTIFF carries its own georeference and CRS (:mod:`gcs.geo.geotiff`:
EPSG:4326 or any EPSG code pyproj knows, e.g. UTM).  A CSV/PNG is a plain
lon/lat grid (EPSG:4326 pixels, as GIS exports it): row 0 is the **north**
edge, column 0 the west edge, each pixel spans ``(east - west) / columns`` by
``(north - south) / rows`` degrees.  CSV: numbers separated by commas; PNG: 8-
or 16-bit grey (a colour PNG is refused: its colours have no probability
scale).  Each scenario cell takes the mean of 4 x 4 samples (nearest pixel at
each sample's lon/lat in the scenario's frame), so the raster's and the grid's
resolutions need not match.  Refused in one line: a negative or non-finite
value, a raster that does not overlap the area, bounds that are not west <
east, south < north, an unknown CRS, and a scenario without ``geo.origin``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.geo.geotiff import GeoTiffError, read_geotiff
from gcs.geo.local_frame import GeoOrigin, LocalFrame

__all__ = ["RasterError", "raster_prior_values", "read_raster"]

TIFF_SUFFIXES = (".tif", ".tiff")

SAMPLES_PER_CELL = 4
MAX_PIXELS = 25_000_000  # a 5000 x 5000 raster


class RasterError(ValueError):
    """A raster prior that cannot be used; the message names the field."""


def read_raster(path: Path, where: str = "prior") -> NDArray[np.float64]:
    """The raster's values, row 0 north (``prior.path``: CSV or grey PNG); ``where`` names the prior in errors."""
    if not path.exists():
        raise RasterError(f"{where}.path: file not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        try:
            a = np.loadtxt(path, delimiter=",", dtype=np.float64, ndmin=2)
        except ValueError as exc:
            raise RasterError(f"{where}.path: {path.name}: not a CSV of numbers ({exc})") from None
    elif suffix == ".png":
        from PIL import Image

        try:
            with Image.open(path) as im:
                if im.width * im.height > MAX_PIXELS:
                    raise RasterError(f"{where}.path: {path.name}: {im.width} x {im.height} pixels, "
                                      f"at most {MAX_PIXELS}")
                if im.mode not in ("L", "I;16", "I", "I;16B"):
                    raise RasterError(f"{where}.path: {path.name}: expected a grey PNG (mode L or I;16), got mode "
                                      f"{im.mode!r} (colours carry no probability scale)")
                a = np.asarray(im, dtype=np.float64)
        except OSError as exc:
            raise RasterError(f"{where}.path: {path.name}: not a readable PNG ({exc})") from None
    else:
        raise RasterError(f"{where}.path: expected a .csv or .png raster, got {path.name!r}")
    if a.ndim != 2 or a.size == 0:
        raise RasterError(f"{where}.path: {path.name}: expected a 2-D raster, got shape {a.shape}")
    if a.size > MAX_PIXELS:
        raise RasterError(f"{where}.path: {path.name}: {a.shape[1]} x {a.shape[0]} values, at most {MAX_PIXELS}")
    return _checked(a, path.name, where)


def _checked(a: NDArray[np.float64], name: str, where: str) -> NDArray[np.float64]:
    if not np.all(np.isfinite(a)):
        raise RasterError(f"{where}.path: {name}: every value must be finite (found NaN or inf)")
    if np.any(a < 0):
        r, c = np.argwhere(a < 0)[0]
        raise RasterError(f"{where}.path: {name}: values must be >= 0 (row {r}, column {c} is {a[r, c]:g})")
    return a


def _bounds(b: Any, where: str) -> tuple[float, float, float, float]:
    if not isinstance(b, list | tuple) or len(b) != 4 or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in b):
        raise RasterError(f"{where}.bounds_lonlat: expected [west, south, east, north] in degrees, got {b!r}")
    w, s, e, n = (float(v) for v in b)
    if not (-180 <= w < e <= 180 and -90 <= s < n <= 90):
        raise RasterError(f"{where}.bounds_lonlat: expected -180 <= west < east <= 180 and -90 <= south < north <= 90, "
                          f"got {list(b)}")
    return w, s, e, n


def raster_prior_values(prior: dict[str, Any], area: dict[str, Any], origin: GeoOrigin,
                        base_dir: Path | None, where: str = "prior") -> list[list[float]]:
    """``values[j][i]`` (row 0 south) of the raster resampled onto the scenario's grid."""
    path = prior.get("path")
    if not isinstance(path, str):
        raise RasterError(f"{where}.path: expected the raster file (.tif, .csv or .png) as a string")
    p = Path(path)
    if not p.is_absolute() and base_dir is not None:
        p = base_dir / p
    nx, ny = int(area["nx"]), int(area["ny"])
    dx, dy = float(area["width_m"]) / nx, float(area["height_m"]) / ny
    k = SAMPLES_PER_CELL
    off = (np.arange(k) + 0.5) / k
    xs = (np.arange(nx)[:, None] + off[None, :]).ravel() * dx  # nx*k sample columns
    ys = (np.arange(ny)[:, None] + off[None, :]).ravel() * dy
    gx, gy = np.meshgrid(xs, ys)
    lat, lon = LocalFrame(origin).to_wgs84(gx, gy)
    if p.suffix.lower() in TIFF_SUFFIXES:
        if prior.get("bounds_lonlat") is not None:
            raise RasterError(f"{where}.bounds_lonlat: a GeoTIFF carries its own georeference; leave bounds_lonlat out")
        if not p.exists():
            raise RasterError(f"{where}.path: file not found: {p}")
        try:
            tiff = read_geotiff(p, MAX_PIXELS, where)
        except GeoTiffError as exc:
            raise RasterError(str(exc)) from None
        a = _checked(tiff.values, p.name, where)
        row, col = tiff.pixel_of(lat, lon)
        extent = f"the GeoTIFF (EPSG:{tiff.epsg})"
    else:
        w, s, e, n = _bounds(prior.get("bounds_lonlat"), where)
        a = read_raster(p, where)
        col = np.floor((lon - w) / (e - w) * a.shape[1]).astype(np.int64)
        row = np.floor((n - lat) / (n - s) * a.shape[0]).astype(np.int64)
        extent = f"the raster {[w, s, e, n]}"
    rows, cols = a.shape
    inside = (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
    if not inside.any():
        field = "path" if p.suffix.lower() in TIFF_SUFFIXES else "bounds_lonlat"
        raise RasterError(f"{where}.{field}: {extent} does not overlap the search area")
    vals = np.zeros(gx.shape)
    vals[inside] = a[row[inside], col[inside]]
    cells = vals.reshape(ny, k, nx, k).mean(axis=(1, 3))
    if cells.sum() <= 0:
        raise RasterError(f"{where}.path: the raster is 0 everywhere over the search area")
    out: list[list[float]] = cells.tolist()
    return out
