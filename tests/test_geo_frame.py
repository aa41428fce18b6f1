"""The local frame's accuracy and scenario fields given in lon/lat (gcs.geo.scenario_lonlat)."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
from pyproj import Geod

from gcs.cli.main import main
from gcs.files.scenario import ScenarioError, parse_scenario
from gcs.geo.local_frame import GeoOrigin, LocalFrame
from planner.scenario import minimal_scenario_dict

GEOD = Geod(ellps="WGS84")
ORIGINS = [(-35.36, 149.16), (47.4, 8.55), (0.0, -179.9), (64.1, -21.9)]


@pytest.mark.parametrize(("lat", "lon"), ORIGINS)
def test_positions_round_trip_below_a_millimetre_and_distances_within_half_a_metre_of_the_geodesic_at_50_km(
        lat: float, lon: float) -> None:
    frame = LocalFrame(GeoOrigin(lat, lon, 0.0))
    # every point within 50 km of the origin: a 35.3 km square from the origin plus the axes out to 50 km
    side = 50_000.0 / np.sqrt(2.0)
    pts = [(x, y) for x in np.linspace(0, side, 8) for y in np.linspace(0, side, 8)]
    pts += [(50_000.0, 0.0), (0.0, 50_000.0), (-50_000.0, 0.0), (0.0, -50_000.0)]
    a = np.asarray(pts)
    la, lo = frame.to_wgs84(a[:, 0], a[:, 1])
    x, y = frame.to_local(la, lo)
    assert np.max(np.hypot(x - a[:, 0], y - a[:, 1])) < 1e-3
    worst = 0.0
    for i, j in itertools.combinations(range(len(a)), 2):
        geodesic = GEOD.inv(lo[i], la[i], lo[j], la[j])[2]
        worst = max(worst, abs(geodesic - float(np.hypot(*(a[i] - a[j])))))
    assert worst < 0.5, worst
    # from the origin the azimuthal-equidistant frame is exact
    for p in range(len(a)):
        assert abs(GEOD.inv(lon, lat, lo[p], la[p])[2] - float(np.hypot(*a[p]))) < 1e-3


def _lonlat_scenario(lat0: float, lon0: float) -> dict:
    """A 9 x 8 km area drawn in lon/lat (a pentagon) with an obstacle, IPP, start and target."""
    frame = LocalFrame(GeoOrigin(lat0, lon0, 300.0))

    def ll(x: float, y: float) -> list[float]:
        la, lo = frame.to_wgs84(x, y)
        return [lo, la]

    d = minimal_scenario_dict()
    d.update(
        geo={"alt_m": 300.0},
        area={"polygon_lonlat": [ll(0, 0), ll(9000, 0), ll(9000, 6000), ll(4000, 8000), ll(0, 6000), ll(0, 0)],
              "cell_m": 500},
        obstacles=[{"name": "hill", "polygon_lonlat": [ll(5000, 5000), ll(6000, 5000), ll(6000, 6000)]}],
        prior={"kind": "distance_rings", "ipp_lon_deg": ll(3000, 3000)[0], "ipp_lat_deg": ll(3000, 3000)[1],
               "rings": {"r25_m": 500, "r50_m": 1000, "r75_m": 2000, "r95_m": 3000}},
        start={"lon_deg": ll(1500, 1500)[0], "lat_deg": ll(1500, 1500)[1], "course_deg": 0.0},
        target={"lon_deg": ll(4000, 4000)[0], "lat_deg": ll(4000, 4000)[1]},
    )
    return d


@pytest.mark.parametrize(("lat", "lon"), ORIGINS[:2])
def test_a_scenario_drawn_in_lonlat_becomes_metres_with_its_origin_on_the_south_west_corner(
        lat: float, lon: float) -> None:
    d = _lonlat_scenario(lat, lon)
    sc = parse_scenario(d)
    assert sc.geo is not None and sc.geo.projection == "aeqd"
    o = sc.geo.origin
    # the drawn polygon's south-west corner is the origin (within a millimetre; the polygon started there)
    assert GEOD.inv(lon, lat, o.lon_deg, o.lat_deg)[2] < 0.01 and o.alt_m == 300.0
    assert (sc.area.width_m, sc.area.height_m, sc.area.nx, sc.area.ny) == (9000.0, 8000.0, 18, 16)
    assert sc.start.x_m == pytest.approx(1500, abs=0.01) and sc.start.y_m == pytest.approx(1500, abs=0.01)
    assert sc.start.heading_deg == pytest.approx(90.0)  # compass 0 = north = 90 deg from east
    assert (sc.target.x_m, sc.target.y_m) == pytest.approx((4000, 4000), abs=0.01)
    assert np.asarray(sc.obstacles[0].polygon_m) == pytest.approx(np.array([[5000, 5000], [6000, 5000],
                                                                            [6000, 6000]]), abs=0.01)
    assert (sc.prior.ipp_x_m, sc.prior.ipp_y_m) == pytest.approx((3000, 3000), abs=0.01)
    assert len(sc.geo.area_polygon_lonlat) == 5  # closing vertex dropped


def test_lonlat_fields_without_any_origin_are_refused_naming_geo_origin(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    d = minimal_scenario_dict()
    d["target"] = {"lon_deg": 149.2, "lat_deg": -35.3}
    with pytest.raises(ScenarioError, match="geo.origin: positions are given in lon/lat"):
        parse_scenario(d)
    path = tmp_path / "s.json"
    path.write_text(json.dumps(d))
    assert main(["plan", str(path), "--out", str(tmp_path / "p.json"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "geo.origin" in err[0] and not (tmp_path / "p.json").exists()


@pytest.mark.parametrize(("mutate", "message"), [
    (lambda d: d["area"]["polygon_lonlat"][1].__setitem__(0, 200.0), "longitude 200.0 outside"),
    (lambda d: d["area"]["polygon_lonlat"].__setitem__(slice(2, None), []), "at least 3 distinct"),
    (lambda d: d["area"].__setitem__("cell_m", -1), "area.cell_m"),
    (lambda d: d.__setitem__("geo", {"origin": {"lat_deg": d["area"]["polygon_lonlat"][0][1] + 0.05,
                                                "lon_deg": d["area"]["polygon_lonlat"][0][0]}}),
     "south-west corner"),
])
def test_bad_lonlat_fields_are_refused_in_one_line_naming_the_field(mutate, message: str) -> None:
    d = _lonlat_scenario(-35.36, 149.16)
    mutate(d)
    with pytest.raises(ScenarioError, match=message) as exc:
        parse_scenario(d)
    assert "\n" not in str(exc.value)
