"""The origin travels with the data: plan.json and run directories record it, commands refuse a missing
or conflicting one in one line with exit 2, and ``demo --origin`` flies the fleet there."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from gcs.cli.main import main  # noqa: E402
from gcs.files.plan import plan_origin, read_plan  # noqa: E402
from gcs.geo.local_frame import GeoOrigin, LocalFrame  # noqa: E402
from gcs.geo.origin import OriginError, resolve_origin  # noqa: E402
from gcs.study.tlog_metrics import positions_from_tlog  # noqa: E402
from planner.scenario import minimal_scenario_dict  # noqa: E402
from web.fleet import SitlFleetProvider, UrlFleet  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
URLS = "udp:127.0.0.1:9,udp:127.0.0.1:19,udp:127.0.0.1:29"


def _one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def _plan(tmp_path: Path, scenario: dict, name: str = "plan.json") -> Path:
    sc = tmp_path / f"{name}.scenario.json"
    sc.write_text(json.dumps(scenario))
    out = tmp_path / name
    assert main(["plan", str(sc), "--optimizer", "expanding-square", "--out", str(out), "--quiet"]) == 0
    return out


def _with_geo(lat: float, lon: float, alt: float) -> dict:
    return {**minimal_scenario_dict(), "geo": {"origin": {"lat_deg": lat, "lon_deg": lon, "alt_m": alt}}}


def test_plan_json_records_the_scenarios_origin_at_the_top_and_in_the_scenario_echo(tmp_path: Path) -> None:
    d = read_plan(_plan(tmp_path, _with_geo(47.4, 8.55, 488.0)))
    assert d["origin"] == {"lat_deg": 47.4, "lon_deg": 8.55, "alt_m": 488.0, "projection": "aeqd"}
    assert d["scenario"]["geo"]["origin"] == {"lat_deg": 47.4, "lon_deg": 8.55, "alt_m": 488.0}
    assert plan_origin(d) == GeoOrigin(47.4, 8.55, 488.0)
    assert read_plan(_plan(tmp_path, minimal_scenario_dict(), "bare.json"))["origin"] is None


def test_upload_of_a_plan_without_origin_and_without_flag_is_refused_before_any_link(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan = _plan(tmp_path, minimal_scenario_dict())
    capsys.readouterr()
    assert main(["upload", str(plan), "--vehicles", URLS, "--quiet"]) == 2
    line = _one_error_line(capsys)
    assert "has no geo.origin and no --origin" in line and "(no default)" in line


def test_upload_with_an_origin_flag_that_conflicts_with_the_plans_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan = _plan(tmp_path, _with_geo(-35.36, 149.16, 584.0))
    capsys.readouterr()
    assert main(["upload", str(plan), "--vehicles", URLS, "--origin", "-35.37,149.16,584", "--quiet"]) == 2
    line = _one_error_line(capsys)
    assert line.startswith("mts-gcs: error: --origin: ") and "conflicts with" in line and "1109" in line


def test_fly_without_any_origin_is_refused_and_writes_no_run_directory(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sc = tmp_path / "s.json"
    sc.write_text(json.dumps(minimal_scenario_dict()))
    run_dir = tmp_path / "run"
    assert main(["fly", str(sc), "--vehicles", URLS, "--run-dir", str(run_dir)]) == 2
    assert "has no geo.origin and no --origin" in _one_error_line(capsys)
    assert not run_dir.exists()


def test_demo_refuses_a_scenario_without_origin_and_a_conflicting_flag(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sc = tmp_path / "s.json"
    sc.write_text(json.dumps(minimal_scenario_dict()))
    assert main(["demo", "--headless", "--scenario", str(sc), "--run-dir", str(tmp_path / "a")]) == 2
    assert "has no geo.origin" in _one_error_line(capsys)
    assert main(["demo", "--headless", "--origin", "10,10,0", "--run-dir", str(tmp_path / "b")]) == 2
    assert "conflicts with" in _one_error_line(capsys)  # scenario-2 records CMAC
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_panel_fleets_take_the_scenarios_origin_and_real_vehicles_refuse_none(tmp_path: Path) -> None:
    from gcs.files.scenario import parse_scenario

    bare = parse_scenario(minimal_scenario_dict())
    geo = parse_scenario(_with_geo(47.4, 8.55, 488.0))
    with pytest.raises(OriginError, match="has no geo.origin"):
        UrlFleet(URLS.split(",")).origin_for(bare)
    assert UrlFleet(URLS.split(",")).origin_for(geo) == GeoOrigin(47.4, 8.55, 488.0)
    assert UrlFleet(URLS.split(","), GeoOrigin(1.0, 2.0, 3.0)).origin_for(bare) == GeoOrigin(1.0, 2.0, 3.0)
    with pytest.raises(OriginError, match="conflicts with"):
        UrlFleet(URLS.split(","), GeoOrigin(1.0, 2.0, 3.0)).origin_for(geo)
    assert SitlFleetProvider().origin_for(geo) == GeoOrigin(47.4, 8.55, 488.0)


def test_origins_within_half_a_metre_agree_and_the_data_wins() -> None:
    a = GeoOrigin(-35.0, 149.0, 500.0)
    b = GeoOrigin(-35.000002, 149.0, 500.2)  # 0.22 m south, 0.2 m up
    assert resolve_origin(a, b, "x") is a
    with pytest.raises(OriginError):
        resolve_origin(a, GeoOrigin(-35.0, 149.0, 501.0), "x")


@pytest.mark.timeout(240)
def test_demo_with_origin_flies_the_fleet_there_and_the_run_directory_records_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = json.loads((ROOT / "scenarios" / "scenario-2.json").read_text())
    del d["geo"]
    sc = tmp_path / "s.json"
    sc.write_text(json.dumps(d))
    run_dir = tmp_path / "run"
    rc = main(["demo", "--headless", "--scenario", str(sc), "--origin", "47.397742,8.545594,488", "--speedup", "50",
               "--optimizer", "expanding-square", "--run-dir", str(run_dir)])
    assert rc in (0, 1), capsys.readouterr().err
    recorded = json.loads((run_dir / "scenario.json").read_text())["geo"]["origin"]
    assert recorded == {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0}
    frame = LocalFrame(GeoOrigin(47.397742, 8.545594, 488.0))
    pos = positions_from_tlog(run_dir / "tlogs" / "leader.tlog")
    assert len(pos) > 10
    x, y = frame.to_local(pos[:, 1], pos[:, 2])
    # the leader starts at the scenario's start (metres in the frame about the given origin) ...
    assert np.hypot(x[0] - d["start"]["x_m"], y[0] - d["start"]["y_m"]) < 200.0
    # ... and flies inside the area, i.e. in Switzerland, not near Canberra
    assert np.all((x > -1000) & (x < d["area"]["width_m"] + 1000) & (y > -1000) & (y < d["area"]["height_m"] + 1000))
    # the run directory goes back onto a map: flown tracks from the tlogs, detection, events
    from gcs.geo import geojson as gj

    out = tmp_path / "run.geojson"
    assert main(["export", str(run_dir), "--format", "geojson", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert gj.validate(doc) == []
    tracks = [f for f in doc["features"] if f["properties"]["role"] == "track"]
    assert sorted(f["properties"]["vehicle"] for f in tracks) == ["follower_1", "follower_2", "leader"]
    lead = next(f for f in tracks if f["properties"]["vehicle"] == "leader")["geometry"]["coordinates"]
    assert lead[0] == pytest.approx([pos[0, 2], pos[0, 1]], abs=1e-7)  # lon, lat of the first report
    events = [f for f in doc["features"] if f["properties"]["role"] == "event"]
    assert events and all(f["properties"]["timing"] in ("detection", "tlog start") for f in events)
    if rc == 0:
        det = next(f for f in doc["features"] if f["properties"]["role"] == "detection")["geometry"]["coordinates"]
        tx, ty = frame.to_local(det[1], det[0])
        assert np.hypot(tx - d["target"]["x_m"], ty - d["target"]["y_m"]) <= 1.5 * d["uav"]["sensor_radius_m"]
