"""Tests for gcs.geo.local_frame: origin validation and the local <-> WGS84 frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pyproj import Geod

from gcs.geo.local_frame import GeoOrigin, LocalFrame

ORIGINS = [
    GeoOrigin(47.397742, 8.545594, 488.0),
    GeoOrigin(-35.363262, 149.165237, 584.0),
    GeoOrigin(0.0, 0.0, 0.0),
    GeoOrigin(69.5, -179.9, 10.0),  # near the antimeridian, high latitude
]


@pytest.mark.parametrize("origin", ORIGINS, ids=lambda o: f"{o.lat_deg},{o.lon_deg}")
def test_round_trip_is_below_one_millimetre_over_30_km(origin: GeoOrigin) -> None:
    frame = LocalFrame(origin)
    axis = np.linspace(-30_000.0, 30_000.0, 121)
    x_m, y_m = np.meshgrid(axis, axis)
    lat_deg, lon_deg = frame.to_wgs84(x_m, y_m)
    x2_m, y2_m = frame.to_local(lat_deg, lon_deg)
    assert x2_m.shape == x_m.shape
    assert np.max(np.abs(x2_m - x_m)) < 1e-3
    assert np.max(np.abs(y2_m - y_m)) < 1e-3


def test_origin_maps_to_zero_and_axes_point_east_and_north() -> None:
    origin = ORIGINS[0]
    frame = LocalFrame(origin)
    lat_deg, lon_deg = frame.to_wgs84(0.0, 0.0)
    assert lat_deg == pytest.approx(origin.lat_deg, abs=1e-12)
    assert lon_deg == pytest.approx(origin.lon_deg, abs=1e-12)
    lat_n, lon_n = frame.to_wgs84(0.0, 1000.0)
    assert lat_n > origin.lat_deg
    assert lon_n == pytest.approx(origin.lon_deg, abs=1e-12)
    lat_e, lon_e = frame.to_wgs84(1000.0, 0.0)
    assert lon_e > origin.lon_deg
    assert lat_e < origin.lat_deg + 1e-9  # east along a geodesic bends slightly south


def test_distance_from_origin_matches_the_wgs84_geodesic() -> None:
    origin = ORIGINS[1]
    frame = LocalFrame(origin)
    rng = np.random.default_rng(7)
    x_m = rng.uniform(-30_000.0, 30_000.0, 500)
    y_m = rng.uniform(-30_000.0, 30_000.0, 500)
    lat_deg, lon_deg = frame.to_wgs84(x_m, y_m)
    geod = Geod(ellps="WGS84")
    az_deg, _, dist_m = geod.inv(np.full(500, origin.lon_deg), np.full(500, origin.lat_deg), lon_deg, lat_deg)
    np.testing.assert_allclose(dist_m, np.hypot(x_m, y_m), atol=1e-6)
    # geodesic azimuth is clockwise from north; local bearing is atan2(east, north)
    bearing_deg = np.degrees(np.arctan2(x_m, y_m))
    diff_deg = (np.asarray(az_deg) - bearing_deg + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(diff_deg)) < 1e-7


def test_scalar_input_gives_floats_and_array_input_gives_arrays() -> None:
    frame = LocalFrame(ORIGINS[0])
    lat_deg, lon_deg = frame.to_wgs84(10.0, 20.0)
    assert isinstance(lat_deg, float) and isinstance(lon_deg, float)
    lat_a, lon_a = frame.to_wgs84(np.array([10.0, 11.0]), 20.0)  # broadcasts
    assert isinstance(lat_a, np.ndarray) and lat_a.shape == (2,)
    assert isinstance(lon_a, np.ndarray) and lon_a.shape == (2,)
    x_m, y_m = frame.to_local(lat_deg, lon_deg)
    assert isinstance(x_m, float)
    assert x_m == pytest.approx(10.0, abs=1e-6) and y_m == pytest.approx(20.0, abs=1e-6)


def test_non_finite_or_out_of_range_coordinates_raise_value_error_naming_the_field() -> None:
    frame = LocalFrame(ORIGINS[0])
    with pytest.raises(ValueError, match="x_m"):
        frame.to_wgs84(np.array([0.0, math.nan]), np.array([0.0, 0.0]))
    with pytest.raises(ValueError, match="y_m"):
        frame.to_wgs84(0.0, math.inf)
    with pytest.raises(ValueError, match="lat_deg"):
        frame.to_local(91.0, 8.0)
    with pytest.raises(ValueError, match="lon_deg"):
        frame.to_local(47.0, 181.0)
    with pytest.raises(ValueError, match="do not broadcast"):
        frame.to_wgs84(np.zeros(3), np.zeros(4))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"lat_deg": 90.5, "lon_deg": 0.0}, "lat_deg"),
        ({"lat_deg": -91.0, "lon_deg": 0.0}, "lat_deg"),
        ({"lat_deg": 0.0, "lon_deg": 180.01}, "lon_deg"),
        ({"lat_deg": math.nan, "lon_deg": 0.0}, "lat_deg"),
        ({"lat_deg": 0.0, "lon_deg": 0.0, "alt_m": math.inf}, "alt_m"),
        ({"lat_deg": "1", "lon_deg": 0.0}, "lat_deg"),
    ],
)
def test_geo_origin_rejects_bad_values_naming_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        GeoOrigin(**kwargs)  # type: ignore[arg-type]


def test_geo_origin_parse_accepts_lat_lon_alt_and_rejects_malformed_text() -> None:
    assert GeoOrigin.parse("47.5, 8.25, 500") == GeoOrigin(47.5, 8.25, 500.0)
    assert GeoOrigin.parse("47.5,8.25") == GeoOrigin(47.5, 8.25, 0.0)
    with pytest.raises(ValueError, match="LAT,LON,ALT"):
        GeoOrigin.parse("47.5")
    with pytest.raises(ValueError, match="lon_deg"):
        GeoOrigin.parse("47.5,east,3")
    with pytest.raises(ValueError, match="lat_deg"):
        GeoOrigin.parse("100,8,3")


def test_local_frame_is_bound_to_its_origin() -> None:
    origin = ORIGINS[2]
    frame = LocalFrame(origin)
    assert frame.origin is origin
    with pytest.raises(ValueError, match="origin"):
        LocalFrame((0.0, 0.0, 0.0))  # type: ignore[arg-type]
