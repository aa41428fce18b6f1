"""A GeoTIFF probability map: its pixels and georeference, read with tifffile (pure Python, a wheel).

What a GIS or a lost-person model (e.g. a QGIS/GDAL export) writes: one band,
north-up, georeferenced by ``ModelPixelScale`` + ``ModelTiepoint`` (or a
``ModelTransformation`` without rotation), with the CRS in the GeoKey directory:
``GeographicTypeGeoKey`` (EPSG:4326 or any geographic EPSG code pyproj knows)
or ``ProjectedCSTypeGeoKey`` (e.g. UTM, EPSG:32755).  ``PixelIsArea`` and
``PixelIsPoint`` are honoured; ``GDAL_NODATA`` pixels count as 0 (no mass).

Refused in one line naming the field: no georeference, a rotated or sheared
raster, a user-defined or unknown CRS, more than one band, more than
``MAX_PIXELS`` pixels (checked before decoding), a compression tifffile cannot
decode without imagecodecs (LZW, JPEG: save uncompressed or with deflate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["GeoTiff", "read_geotiff"]

TAG_PIXEL_SCALE = 33550
TAG_TIEPOINT = 33922
TAG_TRANSFORMATION = 34264
TAG_GEOKEYS = 34735
TAG_GDAL_NODATA = 42113
KEY_MODEL_TYPE = 1024  # 1 projected, 2 geographic, 3 geocentric
KEY_RASTER_TYPE = 1025  # 1 PixelIsArea, 2 PixelIsPoint
KEY_GEOGRAPHIC = 2048
KEY_PROJECTED = 3072
USER_DEFINED = 32767


class GeoTiffError(ValueError):
    """A GeoTIFF that cannot be used; the message names the field."""


@dataclass(frozen=True)
class GeoTiff:
    """Pixels (row 0 first in the file) and a north-up affine georeference in the raster's CRS.

    Model coordinates of the pixel corner ``(row, col)`` are
    ``(x0 + col * sx, y0 - row * sy)``; for a geographic CRS ``x`` is the
    longitude and ``y`` the latitude in degrees.
    """

    values: NDArray[np.float64]
    epsg: int
    x0: float
    y0: float
    sx: float
    sy: float

    def pixel_of(self, lat_deg: NDArray[np.float64], lon_deg: NDArray[np.float64],
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """``(row, col)`` of the pixel under each WGS84 point (may fall outside the raster)."""
        if self.epsg == 4326:
            x, y = lon_deg, lat_deg
        else:
            from pyproj import Transformer

            tr = Transformer.from_crs(4326, self.epsg, always_xy=True)
            x, y = tr.transform(lon_deg, lat_deg)
        col = np.floor((np.asarray(x) - self.x0) / self.sx).astype(np.int64)
        row = np.floor((self.y0 - np.asarray(y)) / self.sy).astype(np.int64)
        return row, col


def _geokeys(tags: Any, name: str, where: str) -> dict[int, int]:
    tag = tags.get(TAG_GEOKEYS)
    if tag is None:
        raise GeoTiffError(f"{where}.path: {name}: no GeoKeyDirectory tag, not a GeoTIFF (give the CRS, or use a "
                           "CSV/PNG with bounds_lonlat)")
    raw = [int(v) for v in tag.value]
    if len(raw) < 4 or len(raw) < 4 + 4 * raw[3]:
        raise GeoTiffError(f"{where}.path: {name}: malformed GeoKeyDirectory ({len(raw)} values)")
    keys: dict[int, int] = {}
    for k in range(raw[3]):
        key_id, location, _count, value = raw[4 + 4 * k: 8 + 4 * k]
        if location == 0:  # a SHORT stored in place (every key read here is one)
            keys[key_id] = value
    return keys


def _epsg(keys: dict[int, int], name: str, where: str) -> int:
    model = keys.get(KEY_MODEL_TYPE)
    key = {1: KEY_PROJECTED, 2: KEY_GEOGRAPHIC}.get(model or 0)
    if key is None:
        raise GeoTiffError(f"{where}.path: {name}: unknown CRS: GTModelTypeGeoKey is {model!r}, expected 1 "
                           "(projected) or 2 (geographic)")
    code = keys.get(key)
    if code is None or code == USER_DEFINED:
        what = "missing" if code is None else "user-defined (32767)"
        kind = "Projected" if key == KEY_PROJECTED else "Geographic"
        raise GeoTiffError(f"{where}.path: {name}: unknown CRS: the {kind} EPSG code is {what}; "
                           "save the raster with an EPSG CRS (e.g. EPSG:4326)")
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        CRS.from_epsg(code)
    except CRSError:
        raise GeoTiffError(f"{where}.path: {name}: unknown CRS EPSG:{code}") from None
    return code


def _affine(tags: Any, name: str, where: str) -> tuple[float, float, float, float]:
    """``x0, y0, sx, sy`` of the pixel-corner convention (PixelIsArea)."""
    scale, tie, trans = (tags.get(t) for t in (TAG_PIXEL_SCALE, TAG_TIEPOINT, TAG_TRANSFORMATION))
    if scale is not None and tie is not None:
        s, t = [float(v) for v in scale.value], [float(v) for v in tie.value]
        if len(s) < 2 or len(t) < 6:
            raise GeoTiffError(f"{where}.path: {name}: malformed ModelPixelScale/ModelTiepoint")
        sx, sy = s[0], s[1]
        x0, y0 = t[3] - t[0] * sx, t[4] + t[1] * sy
    elif trans is not None:
        m = [float(v) for v in trans.value]
        if len(m) < 8:
            raise GeoTiffError(f"{where}.path: {name}: malformed ModelTransformation")
        if m[1] != 0.0 or m[4] != 0.0:
            raise GeoTiffError(f"{where}.path: {name}: a rotated or sheared raster is not supported (warp it north-up)")
        sx, sy, x0, y0 = m[0], -m[5], m[3], m[7]
    else:
        raise GeoTiffError(f"{where}.path: {name}: no georeference (ModelPixelScale + ModelTiepoint or "
                           "ModelTransformation)")
    if not all(math.isfinite(v) for v in (x0, y0, sx, sy)) or sx == 0.0 or sy == 0.0:
        raise GeoTiffError(f"{where}.path: {name}: the pixel size must be finite and non-zero, got {sx!r} x {sy!r}")
    return x0, y0, sx, sy


def read_geotiff(path: Path, max_pixels: int, where: str = "prior") -> GeoTiff:
    """The first image of a GeoTIFF with its georeference; nodata pixels read as 0."""
    import tifffile

    name = path.name
    try:
        with tifffile.TiffFile(path) as tif:
            page = tif.pages[0]
            if not isinstance(page, tifffile.TiffPage):
                raise GeoTiffError(f"{where}.path: {name}: the first image has no tags of its own")
            tags = page.tags
            shape = tuple(int(v) for v in page.shape)
            if int(np.prod(shape)) > max_pixels:
                raise GeoTiffError(f"{where}.path: {name}: {shape} pixels, at most {max_pixels}")
            if len(shape) != 2:
                raise GeoTiffError(f"{where}.path: {name}: expected one band (a 2-D raster), got shape {shape}")
            full = sum(1 for pg in tif.pages if getattr(pg, "subfiletype", 0) == 0)  # overviews are reduced
            if full > 1:
                raise GeoTiffError(f"{where}.path: {name}: expected one band (one full-resolution image), got {full}")
            keys = _geokeys(tags, name, where)
            epsg = _epsg(keys, name, where)
            x0, y0, sx, sy = _affine(tags, name, where)
            nodata_tag = tags.get(TAG_GDAL_NODATA)
            try:
                a = np.asarray(page.asarray(), dtype=np.float64)
            except (ValueError, NotImplementedError, KeyError, RuntimeError) as exc:
                raise GeoTiffError(f"{where}.path: {name}: cannot decode the pixels ({exc}); save it uncompressed "
                                   "or with deflate") from None
    except tifffile.TiffFileError as exc:
        raise GeoTiffError(f"{where}.path: {name}: not a readable TIFF ({exc})") from None
    if keys.get(KEY_RASTER_TYPE) == 2:  # PixelIsPoint: the tiepoint is a pixel centre
        x0, y0 = x0 - 0.5 * sx, y0 + 0.5 * sy
    if nodata_tag is not None:
        try:
            nodata = float(str(nodata_tag.value).strip().strip("\x00"))
        except ValueError:
            raise GeoTiffError(f"{where}.path: {name}: GDAL_NODATA {nodata_tag.value!r} is not a number") from None
        a = np.where((a == nodata) | (np.isnan(a) & math.isnan(nodata)), 0.0, a)
    return GeoTiff(a, epsg, x0, y0, sx, sy)
