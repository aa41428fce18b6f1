"""A non-rectangular drawn area is the search area: no mass, no flight and the fence follow the polygon.

An L-shaped area (12 x 12 km with its north-east 7 x 7 km quadrant cut out) is
drawn in lon/lat in the southern hemisphere.  The grid is its bounding
rectangle; the notch must stay empty of prior mass and of every planned
trajectory sample (leader and followers, MTS and the sweep hand-over, the
lawnmower baseline), and the uploaded inclusion fence is the drawn polygon.
"""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from pyproj import Geod
from shapely.geometry import Polygon

os.environ.setdefault("MAVLINK20", "1")
from test_mission_cli import FleetThread  # noqa: E402

from gcs.cli.main import main  # noqa: E402
from gcs.files.qgc_plan_read import read_qgc_plan  # noqa: E402
from gcs.files.scenario import ScenarioError, parse_scenario  # noqa: E402
from gcs.geo.local_frame import GeoOrigin, LocalFrame  # noqa: E402
from gcs.mission.fence import build_fence  # noqa: E402
from gcs.mission.mav_codes import MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION  # noqa: E402
from planner.belief import prior_cells  # noqa: E402
from planner.priors import any_prior_cells, inside_fraction_cells  # noqa: E402
from planner.problem import MissionContext  # noqa: E402

pytestmark = pytest.mark.timeout(300)
ROOT = Path(__file__).resolve().parents[1]
GEOD = Geod(ellps="WGS84")
L_M = [(0, 0), (12000, 0), (12000, 5000), (5000, 5000), (5000, 12000), (0, 12000)]
FRAME = LocalFrame(GeoOrigin(-35.36, 149.16, 580.0))


def l_lonlat() -> list[list[float]]:
    lat, lon = FRAME.to_wgs84(np.array([p[0] for p in L_M], float), np.array([p[1] for p in L_M], float))
    return [[round(a, 9), round(b, 9)] for a, b in zip(lon.tolist(), lat.tolist(), strict=True)]


def l_scenario(segments: int = 4) -> dict[str, Any]:
    d: dict[str, Any] = json.loads((ROOT / "scenarios" / "scenario-1.json").read_text())
    d.pop("geo")
    d["geo"] = {"alt_m": 580.0}
    d["area"] = {"polygon_lonlat": l_lonlat(), "cell_m": 500}
    # one blob centred in the notch (mass there must vanish), one in the west arm
    d["prior"] = {"kind": "gaussian_mixture", "components": [{"a": 20, "b": 20, "c": 30, "d": 1.0},
                                                             {"a": 4, "b": 18, "c": 10, "d": 0.5}]}
    d["start"] = {"x_m": 1500, "y_m": 1500, "heading_deg": 0}
    d["acor"]["iterations"] = 6
    d["stop"] = {"mode": "segments", "segments": segments}
    return d


def test_prior_mass_outside_the_drawn_polygon_is_zero_and_the_rest_is_renormalised() -> None:
    sc = parse_scenario(l_scenario())
    a = sc.area
    assert a.polygon_m is not None and (a.width_m, a.height_m, a.nx, a.ny) == (12000, 12000, 24, 24)
    cells = prior_cells(sc)
    frac = inside_fraction_cells(a.polygon_m, a.width_m, a.height_m, a.nx, a.ny)
    assert cells.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(cells[frac == 0] == 0.0)
    assert cells[10:, 10:].sum() == 0.0  # the notch: x, y > 5 km
    assert (frac == 0).sum() == 14 * 14 and (frac == 1).sum() == 24 * 24 - 14 * 14  # the L's edges run on cell lines
    rect = any_prior_cells(sc.prior, a.width_m, a.height_m, a.nx, a.ny)
    assert rect[10:, 10:].sum() > 0.5  # without the mask most of the mass would sit in the notch
    inside = frac == 1
    np.testing.assert_allclose(cells[inside], rect[inside] / rect[inside].sum(), rtol=1e-12)


def test_fraction_of_a_cell_cut_by_a_diagonal_edge_is_its_area_inside() -> None:
    frac = inside_fraction_cells([(0, 0), (1000, 0), (0, 1000)], 1000, 1000, 2, 2)
    np.testing.assert_allclose(frac, [[1.0, 0.5], [0.5, 0.0]], atol=1e-12)


@pytest.mark.parametrize("optimizer", ["acor", "lawnmower"])
def test_every_planned_sample_of_every_vehicle_stays_inside_an_l_shaped_area(tmp_path: Path, optimizer: str) -> None:
    scen = tmp_path / "l.json"
    scen.write_text(json.dumps(l_scenario(segments=12)))
    out = tmp_path / "plan.json"
    assert main(["plan", str(scen), "--seed", "1", "--optimizer", optimizer, "--out", str(out), "--quiet"]) == 0
    plan = json.loads(out.read_text())
    poly = Polygon(plan["scenario"]["area"]["polygon_m"])
    flown_in_notch = 0.0
    for name, rows in plan["trajectories"].items():
        a = np.asarray(rows, dtype=np.float64)
        assert len(a) > 300, name  # a real search, not a stub
        assert shapely.intersects_xy(poly, a[:, 1], a[:, 2]).all(), name
        flown_in_notch += float(((a[:, 1] > 5000) & (a[:, 2] > 5000)).sum())
    assert flown_in_notch == 0
    belief = np.asarray(plan["final_belief"]["values"])
    assert belief[10:, 10:].sum() == 0.0


def test_planner_keep_out_sees_the_outside_of_the_polygon_in_raster_exact_test_and_free_space() -> None:
    sc = parse_scenario(l_scenario())
    ctx = MissionContext.from_scenario(sc)
    notch = np.array([[8000.0, 8000.0], [5100.0, 11900.0], [11900.0, 5100.0]])
    arm = np.array([[2500.0, 9000.0], [9000.0, 2500.0]])
    assert ctx.obstacles.blocked(notch).all() and not ctx.obstacles.blocked(arm).any()
    assert ctx.obstacles.in_grown_exact(notch).all() and not ctx.obstacles.in_grown_exact(arm).any()
    assert ctx.obstacles.outside_polygon(notch).all() and not ctx.obstacles.outside_polygon(arm).any()
    assert ctx.obstacles.grown == ()  # the outside is no obstacle: no exclusion fence for it
    assert ctx.free_space is not None
    assert (ctx.free_space.outside_m(notch) > 0).all() and (ctx.free_space.outside_m(arm) == 0).all()


def test_the_inclusion_fence_of_a_drawn_area_is_its_polygon_within_half_a_metre() -> None:
    sc = parse_scenario(l_scenario())
    assert sc.area.polygon_m is not None
    hill = [[1000.0, 7000.0], [2000.0, 7000.0], [2000.0, 8000.0]]
    items = build_fence(sc.area.width_m, sc.area.height_m, [hill], FRAME, sc.area.polygon_m)
    inc = [it for it in items if it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION]
    exc = [it for it in items if it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION]
    assert len(inc) == len(L_M) and all(it.param1 == len(L_M) for it in inc)
    assert len(exc) == 3
    for it, (lon, lat) in zip(inc, l_lonlat(), strict=True):
        assert GEOD.inv(it.y / 1e7, it.x / 1e7, lon, lat)[2] < 0.5
    rect = build_fence(sc.area.width_m, sc.area.height_m, [], FRAME)
    assert [it.param1 for it in rect] == [4.0] * 4  # without a polygon: the rectangle, as before


def test_upload_with_fence_puts_the_drawn_polygon_on_every_vehicle_and_it_downloads_within_half_a_metre(
        tmp_path: Path) -> None:
    scen, plan = tmp_path / "l.json", tmp_path / "plan.json"
    scen.write_text(json.dumps(l_scenario(segments=2)))
    assert main(["plan", str(scen), "--seed", "2", "--out", str(plan), "--quiet"]) == 0
    fleet = FleetThread()
    try:  # real MAVLink 2 mission protocol (mission type FENCE) to the simulated fleet on 127.0.0.1
        assert main(["upload", str(plan), "--vehicles", fleet.urls, "--fence", "--quiet"]) == 0
        fences = []
        for i in range(3):
            out = tmp_path / f"v{i}.plan"
            assert main(["download", "--vehicle", fleet.urls.split(",")[i], "--out", str(out), "--fence"]) == 0
            fences.append(read_qgc_plan(out).fence_items)
    finally:
        fleet.close()
    drawn = l_lonlat()
    for items in fences:
        assert [it.command for it in items] == [MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * len(L_M)
        for it, (lon, lat) in zip(items, drawn, strict=True):
            assert GEOD.inv(it.y / 1e7, it.x / 1e7, lon, lat)[2] < 0.5


def test_export_shows_the_drawn_polygon_as_the_area_within_half_a_metre(tmp_path: Path) -> None:
    scen = tmp_path / "l.json"
    scen.write_text(json.dumps(l_scenario(segments=2)))
    plan = tmp_path / "plan.json"
    assert main(["plan", str(scen), "--seed", "2", "--out", str(plan), "--quiet"]) == 0
    out = tmp_path / "plan.geojson"
    assert main(["export", str(plan), "--format", "geojson", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    (area,) = [f for f in doc["features"] if f["properties"]["role"] == "area"]
    ring = area["geometry"]["coordinates"][0]
    assert len(ring) == len(L_M) + 1 and ring[0] == ring[-1]
    drawn = l_lonlat()
    for p in ring[:-1]:  # the export may turn the ring (right-hand rule) but keeps every vertex
        assert min(GEOD.inv(p[0], p[1], q[0], q[1])[2] for q in drawn) < 0.5


@pytest.mark.parametrize(("mutate", "message"), [
    (lambda d: d["start"].update(x_m=9000, y_m=9000), "start: the leader's start must lie inside the search area "
                                                      "(area.polygon_m)"),
    (lambda d: d.update(target={"x_m": 9000, "y_m": 9000}), "target: must lie inside the search area (area.polygon_m)"),
    (lambda d: d["area"].update(polygon_m=[[0, 0], [13000, 0], [0, 9000]]), "area: polygon_m: must lie within the area"),
    (lambda d: d["area"].update(polygon_m=[[0, 0], [9000, 9000], [9000, 0], [0, 9000]]),
     "area: polygon_m: must be a simple polygon"),
    (lambda d: d.update(prior={"kind": "gaussian_mixture", "components": [{"a": 20, "b": 20, "c": 0.01, "d": 1}]}),
     None),
])
def test_bad_polygon_scenarios_are_refused_in_one_line_naming_the_field(mutate: Any, message: str | None) -> None:
    d = parse_scenario(l_scenario()).model_dump(mode="json")
    d = copy.deepcopy(d)
    mutate(d)
    if message is None:  # all the mass in the notch: the scenario validates, the prior refuses
        sc = parse_scenario(d)
        with pytest.raises(ValueError, match="prior: no prior mass lies inside area.polygon_m"):
            prior_cells(sc)
        return
    with pytest.raises(ScenarioError) as err:
        parse_scenario(d)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_scenario_without_polygon_dumps_no_polygon_key_so_its_plan_json_is_unchanged() -> None:
    d = json.loads((ROOT / "scenarios" / "scenario-2.json").read_text())
    dumped = parse_scenario(d).model_dump(mode="json")
    assert "polygon_m" not in dumped["area"]
    assert json.loads(parse_scenario(d).model_dump_json())["area"] == d["area"]


def test_a_closed_loop_search_of_an_l_shaped_area_flies_inside_it_and_its_export_shows_the_polygon(
        tmp_path: Path) -> None:
    """Simulated clock (deterministic at any machine speed): the reported tracks, not only the plan, stay inside."""
    scen, run = tmp_path / "l.json", tmp_path / "run"
    scen.write_text(json.dumps(l_scenario(segments=4)))
    assert main(["demo", "--scenario", str(scen), "--headless", "--sim-time", "--seed", "1",
                 "--run-dir", str(run)]) == 0
    summary = json.loads((run / "summary.json").read_text())
    assert sum(summary["obstacle_or_geofence_incursions"].values()) == 0  # counts leaving the polygon too
    out = tmp_path / "run.geojson"
    assert main(["export", str(run), "--format", "geojson", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    tracks = [f for f in doc["features"] if f["properties"]["role"] == "track"]
    assert len(tracks) == 3
    poly = Polygon(L_M)
    for f in tracks:
        ll = np.asarray(f["geometry"]["coordinates"], dtype=np.float64)
        assert len(ll) > 100
        x, y = FRAME.to_local(ll[:, 1], ll[:, 0])
        assert shapely.intersects_xy(poly, x, y).all(), f["properties"]["vehicle"]
        assert not ((x > 5000) & (y > 5000)).any()
    (area,) = [f for f in doc["features"] if f["properties"]["role"] == "area"]
    assert len(area["geometry"]["coordinates"][0]) == len(L_M) + 1
