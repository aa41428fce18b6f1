"""Local east/north metres <-> WGS84 latitude/longitude.

The planner works in a flat local frame (``x`` east, ``y`` north, metres, origin
at the south-west corner of the search area).  MAVLink missions need WGS84
latitude/longitude.  :class:`LocalFrame` links the two with an azimuthal
equidistant projection centred on a :class:`GeoOrigin`
(``+proj=aeqd +lat_0=.. +lon_0=.. +ellps=WGS84 +units=m``).  Distances and
bearings measured from the origin are exact on the ellipsoid; other distances
are distorted by well under 0.01 % within 30 km of the origin.

Everything runs offline: the projection needs no grid files and no network.

Examples
--------
>>> frame = LocalFrame(GeoOrigin.parse("47.397742,8.545594,488"))
>>> lat_deg, lon_deg = frame.to_wgs84(0.0, 0.0)
>>> round(lat_deg, 6), round(lon_deg, 6)
(47.397742, 8.545594)
>>> x_m, y_m = frame.to_local(*frame.to_wgs84(1000.0, -250.0))
>>> round(x_m, 6), round(y_m, 6)
(1000.0, -250.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pyproj import CRS, Transformer

__all__ = ["GeoOrigin", "LocalFrame"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of a local frame.

    Parameters
    ----------
    lat_deg : float
        Latitude in degrees, in [-90, 90].
    lon_deg : float
        Longitude in degrees, in [-180, 180].
    alt_m : float
        Altitude above mean sea level in metres (used as the home altitude).

    Raises
    ------
    ValueError
        If a value is not a finite number or lies outside its range.

    Examples
    --------
    >>> GeoOrigin(47.4, 8.5, 488.0).lat_deg
    47.4
    >>> GeoOrigin(95.0, 8.5, 0.0)
    Traceback (most recent call last):
    ...
    ValueError: lat_deg: expected a latitude in [-90, 90] degrees, got 95.0
    """

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "alt_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"lat_deg: expected a latitude in [-90, 90] degrees, got {self.lat_deg!r}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"lon_deg: expected a longitude in [-180, 180] degrees, got {self.lon_deg!r}")

    @classmethod
    def parse(cls, text: str) -> GeoOrigin:
        """Parse ``"LAT,LON,ALT"`` (degrees, degrees, metres AMSL).

        ``"LAT,LON"`` is accepted too and gives ``alt_m = 0``.

        Examples
        --------
        >>> GeoOrigin.parse(" -35.363262, 149.165237, 584 ")
        GeoOrigin(lat_deg=-35.363262, lon_deg=149.165237, alt_m=584.0)
        >>> GeoOrigin.parse("1,2,x")
        Traceback (most recent call last):
        ...
        ValueError: origin: alt_m: expected a number, got 'x' (format 'LAT,LON,ALT')
        """
        parts = [p.strip() for p in text.split(",")]
        if len(parts) not in (2, 3):
            raise ValueError(f"origin: expected 'LAT,LON,ALT' (2 or 3 comma-separated numbers), got {text!r}")
        names = ("lat_deg", "lon_deg", "alt_m")
        values: list[float] = []
        for name, part in zip(names, parts, strict=False):
            try:
                values.append(float(part))
            except ValueError:
                raise ValueError(
                    f"origin: {name}: expected a number, got {part!r} (format 'LAT,LON,ALT')"
                ) from None
        return cls(*values)


class LocalFrame:
    """Azimuthal equidistant local frame centred on ``origin``.

    ``x`` is east and ``y`` north, in metres.  The pyproj transformer is built
    once, in the constructor.  Both conversions accept scalars or arrays (any
    broadcastable shapes) and return floats for scalar input, arrays otherwise.

    Parameters
    ----------
    origin : GeoOrigin
        Geodetic point mapped to ``(0, 0)``.
    """

    def __init__(self, origin: GeoOrigin) -> None:
        if not isinstance(origin, GeoOrigin):
            raise ValueError(f"origin: expected a GeoOrigin, got {type(origin).__name__}")
        self._origin = origin
        proj = (
            f"+proj=aeqd +lat_0={origin.lat_deg!r} +lon_0={origin.lon_deg!r} "
            "+x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs"
        )
        geographic = "+proj=longlat +ellps=WGS84 +no_defs"
        self._to_geo = Transformer.from_crs(CRS.from_proj4(proj), CRS.from_proj4(geographic), always_xy=True)
        self._to_xy = Transformer.from_crs(CRS.from_proj4(geographic), CRS.from_proj4(proj), always_xy=True)

    @property
    def origin(self) -> GeoOrigin:
        """The geodetic origin of this frame."""
        return self._origin

    def __repr__(self) -> str:
        return f"LocalFrame({self._origin!r})"

    @overload
    def to_wgs84(self, x_m: float, y_m: float) -> tuple[float, float]: ...

    @overload
    def to_wgs84(self, x_m: ArrayLike, y_m: ArrayLike) -> tuple[FloatArray, FloatArray]: ...

    def to_wgs84(self, x_m: ArrayLike, y_m: ArrayLike) -> tuple[float, float] | tuple[FloatArray, FloatArray]:
        """Convert local east/north metres to ``(lat_deg, lon_deg)``.

        Raises
        ------
        ValueError
            If an input is not finite or the shapes do not broadcast.
        """
        x, y, scalar = _pair("x_m", x_m, "y_m", y_m)
        lon, lat = self._to_geo.transform(x, y, errcheck=True)
        lat_a = np.asarray(lat, dtype=np.float64)
        lon_a = np.asarray(lon, dtype=np.float64)
        if scalar:
            return float(lat_a), float(lon_a)
        return lat_a, lon_a

    @overload
    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]: ...

    @overload
    def to_local(self, lat_deg: ArrayLike, lon_deg: ArrayLike) -> tuple[FloatArray, FloatArray]: ...

    def to_local(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike
    ) -> tuple[float, float] | tuple[FloatArray, FloatArray]:
        """Convert ``(lat_deg, lon_deg)`` to local ``(x_m, y_m)`` (east, north).

        Raises
        ------
        ValueError
            If an input is not finite, a latitude is outside [-90, 90] or a
            longitude outside [-180, 180].
        """
        lat, lon, scalar = _pair("lat_deg", lat_deg, "lon_deg", lon_deg)
        if np.any(np.abs(lat) > 90.0):
            raise ValueError("lat_deg: expected latitudes in [-90, 90] degrees")
        if np.any(np.abs(lon) > 180.0):
            raise ValueError("lon_deg: expected longitudes in [-180, 180] degrees")
        x, y = self._to_xy.transform(lon, lat, errcheck=True)
        x_a = np.asarray(x, dtype=np.float64)
        y_a = np.asarray(y, dtype=np.float64)
        if scalar:
            return float(x_a), float(y_a)
        return x_a, y_a


def _pair(name_a: str, a: ArrayLike, name_b: str, b: ArrayLike) -> tuple[FloatArray, FloatArray, bool]:
    """Validate and broadcast two coordinate inputs; report whether both were scalars."""
    arrays: list[FloatArray] = []
    for name, value in ((name_a, a), (name_b, b)):
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected a number or an array of numbers") from None
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: expected finite values (found NaN or inf)")
        arrays.append(arr)
    scalar = arrays[0].ndim == 0 and arrays[1].ndim == 0
    try:
        a_b, b_b = np.broadcast_arrays(arrays[0], arrays[1])
    except ValueError:
        raise ValueError(
            f"{name_a}, {name_b}: shapes {arrays[0].shape} and {arrays[1].shape} do not broadcast"
        ) from None
    return np.array(a_b, dtype=np.float64), np.array(b_b, dtype=np.float64), scalar
