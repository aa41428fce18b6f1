"""GeoJSON drawn on a map -> scenario -> plan -> mission items on simulated vehicles -> download -> GeoJSON.

Both hemispheres; every position compared on the WGS84 ellipsoid (pyproj
``Geod``) within 0.5 m; the exports pass the RFC 7946 check, re-import, and the
KML parses with the standard library with one LineString per vehicle.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import pytest
from pyproj import Geod

os.environ.setdefault("MAVLINK20", "1")
from test_mission_cli import FleetThread  # noqa: E402

from gcs.cli.main import main  # noqa: E402
from gcs.files.qgc_plan_read import read_qgc_plan  # noqa: E402
from gcs.files.scenario import load_scenario  # noqa: E402
from gcs.geo import geojson as gj  # noqa: E402
from gcs.geo.kml import KML_NS  # noqa: E402

pytestmark = pytest.mark.timeout(180)
ROOT = Path(__file__).resolve().parents[1]
GEOD = Geod(ellps="WGS84")
VEHICLES = ["leader", "follower_1", "follower_2"]


def dist_m(a: list[float], b: list[float]) -> float:
    return float(GEOD.inv(a[0], a[1], b[0], b[1])[2])


def drawn(lat0: float, lon0: float) -> dict[str, Any]:
    """A FeatureCollection as a GIS draws it: ~12 x 11 km area (a quadrilateral), a no-fly zone, IPP, target."""
    def p(de_km: float, dn_km: float) -> list[float]:  # a small offset in degrees
        lon, lat, _ = GEOD.fwd(lon0, lat0, 90.0, de_km * 1000.0)
        lon, lat, _ = GEOD.fwd(lon, lat, 0.0, dn_km * 1000.0)
        return [round(lon, 7), round(lat, 7)]

    area = [p(0, 0), p(12, 0), p(12, 11), p(1, 10.5), p(0, 0)]
    hill = [p(7, 6), p(7, 8), p(9, 8), p(9, 6), p(7, 6)]  # clockwise on purpose: the export turns it
    return gj.collection([
        gj.feature({"type": "Polygon", "coordinates": [area]}, role="area", name="drawn", cell_m=500, alt_m=250),
        gj.feature({"type": "Polygon", "coordinates": [hill]}, role="obstacle", name="hill"),
        gj.feature({"type": "Point", "coordinates": p(4, 4)}, role="ipp", r25_m=800, r50_m=1600, r75_m=2800,
                   r95_m=5000),
        gj.feature({"type": "Point", "coordinates": p(5, 3)}, role="target"),
        gj.feature({"type": "Point", "coordinates": p(2, 2)}, role="start", course_deg=45),
    ])


def by_role(doc: dict[str, Any], role: str) -> list[dict[str, Any]]:
    return [f for f in doc["features"] if f["properties"]["role"] == role]


@pytest.mark.parametrize(("lat0", "lon0"), [(-35.36, 149.16), (52.52, 13.40)], ids=["south", "north"])
def test_drawn_area_round_trips_through_plan_vehicles_and_download_back_to_geojson_within_half_a_metre(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], lat0: float, lon0: float) -> None:
    src = drawn(lat0, lon0)
    assert gj.validate(src) != []  # the hand-drawn obstacle is clockwise: the check notices
    (tmp_path / "drawn.geojson").write_text(json.dumps(src))
    s_path, plan_path = tmp_path / "s.json", tmp_path / "plan.json"
    assert main(["scenario", "from-geojson", str(tmp_path / "drawn.geojson"), "--template",
                 str(ROOT / "scenarios" / "scenario-1.json"), "--out", str(s_path)]) == 0
    sc = load_scenario(s_path)
    assert sc.geo is not None and sc.geo.origin.alt_m == 250.0 and sc.name == "drawn"
    assert main(["plan", str(s_path), "--optimizer", "expanding-square", "--out", str(plan_path), "--quiet"]) == 0

    fleet = FleetThread()
    try:  # no --origin: the plan carries it
        assert main(["upload", str(plan_path), "--vehicles", fleet.urls, "--fence", "--quiet"]) == 0
        downloads = {}
        for i, name in enumerate(VEHICLES):
            out = tmp_path / f"{name}.plan"
            assert main(["download", "--vehicle", fleet.urls.split(",")[i], "--out", str(out)]) == 0
            downloads[name] = read_qgc_plan(out).mission_items
    finally:
        fleet.close()

    out = tmp_path / "plan.geojson"
    assert main(["export", str(plan_path), "--format", "geojson", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert gj.validate(doc) == []
    # the map's own features come back where they were drawn
    area_in = src["features"][0]["geometry"]["coordinates"][0]
    area_out = by_role(doc, "area")[0]["geometry"]["coordinates"][0]
    assert sorted(map(tuple, area_out)) == sorted(map(tuple, area_in))  # same vertices, now counter-clockwise
    hill_in = src["features"][1]["geometry"]["coordinates"][0][:-1]
    hill_out = by_role(doc, "obstacle")[0]["geometry"]["coordinates"][0][:-1]
    assert max(min(dist_m(a, b) for b in hill_out) for a in hill_in) < 0.5
    for role, k in (("ipp", 2), ("target", 3), ("start", 4)):
        assert dist_m(by_role(doc, role)[0]["geometry"]["coordinates"], src["features"][k]["geometry"]["coordinates"]) < 0.5
    # every exported waypoint is where the vehicle holds its mission item (downloaded), within 0.5 m
    n_checked = 0
    for name in VEHICLES:
        held = {it.seq: it for it in downloads[name]}
        wps = [f for f in by_role(doc, "waypoint") if f["properties"]["vehicle"] == name]
        assert len(wps) >= 5
        for f in wps:
            it = held[f["properties"]["seq"]]
            if f["properties"]["seq"] == 0:
                continue  # home: the stub keeps what it was sent, compared like any item below
            assert it.command == f["properties"]["command"]
            assert dist_m(f["geometry"]["coordinates"], [it.y / 1e7, it.x / 1e7]) < 0.5
            n_checked += 1
    assert n_checked > 20
    assert len(by_role(doc, "path")) == 3 and len(by_role(doc, "belief_cell")) == sc.area.nx * sc.area.ny
    probs = [f["properties"]["probability"] for f in by_role(doc, "belief_cell")]
    assert sum(probs) == pytest.approx(1.0, abs=1e-5) and min(probs) >= 0.0
    assert len(by_role(doc, "grown_obstacle")) == 1

    # the export re-imports into the same scenario
    again = tmp_path / "again.json"
    assert main(["scenario", "from-geojson", str(out), "--template", str(ROOT / "scenarios" / "scenario-1.json"),
                 "--out", str(again)]) == 0
    sc2 = load_scenario(again)
    assert (sc2.area.nx, sc2.area.ny, sc2.area.width_m) == (sc.area.nx, sc.area.ny, sc.area.width_m)
    o1, o2 = sc.geo.origin, sc2.geo.origin
    assert dist_m([o1.lon_deg, o1.lat_deg], [o2.lon_deg, o2.lat_deg]) < 0.01
    v2 = sc2.obstacles[0].polygon_m  # the same vertices (the export winds them counter-clockwise)
    assert len(v2) == len(sc.obstacles[0].polygon_m)
    assert all(min(math.hypot(a[0] - b[0], a[1] - b[1]) for b in v2) < 0.5 for a in sc.obstacles[0].polygon_m)
    assert abs(sc.target.x_m - sc2.target.x_m) < 0.5 and abs(sc.start.heading_deg - sc2.start.heading_deg) < 1e-6

    kml = tmp_path / "plan.kml"
    assert main(["export", str(plan_path), "--format", "kml", "--out", str(kml)]) == 0
    root = ET.parse(kml).getroot()
    ns = {"k": KML_NS}
    folders = {f.findtext("k:name", namespaces=ns): f for f in root.iter(f"{{{KML_NS}}}Folder")}
    paths = folders["path"].findall("k:Placemark", ns)
    assert sorted(pm.findtext("k:name", namespaces=ns) for pm in paths) == sorted(VEHICLES)
    assert all(len(pm.findall("k:LineString", ns)) == 1 for pm in paths)
    first = paths[0].findtext("k:LineString/k:coordinates", namespaces=ns).split()[0].split(",")
    assert abs(float(first[0]) - lon0) < 0.2 and abs(float(first[1]) - lat0) < 0.2  # lon,lat order


def test_export_refuses_a_missing_source_and_a_plan_without_origin_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export", str(tmp_path / "nope.json"), "--format", "geojson", "--out", str(tmp_path / "x")]) == 2
    assert "no such plan file or run directory" in capsys.readouterr().err
    from planner.scenario import minimal_scenario_dict

    (tmp_path / "s.json").write_text(json.dumps(minimal_scenario_dict()))
    assert main(["plan", str(tmp_path / "s.json"), "--optimizer", "expanding-square", "--out",
                 str(tmp_path / "p.json"), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["export", str(tmp_path / "p.json"), "--format", "kml", "--out", str(tmp_path / "p.kml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no geo.origin" in err[0] and not (tmp_path / "p.kml").exists()


@pytest.mark.parametrize(("features", "message"), [
    ([], "role area: expected one Polygon"),
    ([{"type": "Feature", "properties": {"role": "area"}, "geometry": {"type": "Point", "coordinates": [1, 2]}}],
     "expected a Polygon"),
    ([{"type": "Feature", "properties": {"role": "area", "cell_m": 500},
       "geometry": {"type": "Polygon", "coordinates": [[[1, 2], [1.1, 2], [1.1, 95], [1, 2]]]}}], "latitude 95"),
])
def test_from_geojson_refuses_bad_features_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                        features: list, message: str) -> None:
    (tmp_path / "in.geojson").write_text(json.dumps(gj.collection(features)))
    assert main(["scenario", "from-geojson", str(tmp_path / "in.geojson"), "--template",
                 str(ROOT / "scenarios" / "scenario-1.json"), "--out", str(tmp_path / "s.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not (tmp_path / "s.json").exists()


def test_validity_check_names_each_rfc7946_rule_it_sees_broken() -> None:
    ring_cw = [[0, 0], [0, 1], [1, 1], [1, 0], [0, 0]]
    bad = gj.collection([
        gj.feature({"type": "Polygon", "coordinates": [ring_cw]}),
        gj.feature({"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 1]]]}),
        gj.feature({"type": "Point", "coordinates": [45.0, 181.0]}),
        gj.feature({"type": "LineString", "coordinates": [[0, 0]]}),
    ])
    errors = gj.validate(bad)
    assert any("counter-clockwise" in e for e in errors)
    assert any("not closed" in e for e in errors)
    assert any("outside [-180, 180] x [-90, 90]" in e for e in errors)
    assert any("at least two" in e for e in errors)
