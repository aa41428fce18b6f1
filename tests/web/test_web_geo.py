"""The panel's geography: the map's local -> lat/lon fit, the tile URL, the origin of real vehicles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pyproj import Geod
from webtest_helpers import make_client

from gcs.cli.main import main
from gcs.geo.local_frame import GeoOrigin, LocalFrame
from web.geo_view import display_fit, evaluate_fit

GEOD = Geod(ellps="WGS84")


@pytest.mark.parametrize(("lat", "lon"), [(-35.36, 149.16), (47.4, 8.55), (64.1, -21.9)])
def test_map_fit_puts_every_point_of_a_50_km_area_within_5_cm_of_the_projection(lat: float, lon: float) -> None:
    origin = GeoOrigin(lat, lon, 100.0)
    fit = display_fit(origin, 50_000.0, 40_000.0)
    assert fit["residual_m"] < 0.05
    rng = np.random.default_rng(7)
    x, y = rng.uniform(-5_000, 55_000, 500), rng.uniform(-5_000, 45_000, 500)
    la, lo = LocalFrame(origin).to_wgs84(x, y)
    fla, flo = evaluate_fit(fit, x, y)
    assert np.max(GEOD.inv(lo, la, flo, fla)[2]) < 0.05


def test_scenario_map_carries_the_fit_of_its_origin_and_config_the_tile_url(tmp_path: Path) -> None:
    url = "https://tiles.example/{z}/{x}/{y}.png"
    with make_client(tmp_path, tiles_url=url) as c:
        assert c.get("/config").json()["tiles_url"] == url
        m = c.get("/scenarios/scenario-2/map").json()
        assert m["geo"]["origin"] == {"lat_deg": -35.363262, "lon_deg": 149.165237, "alt_m": 584.0}
        assert m["geo"]["residual_m"] < 0.05
        la, lo = evaluate_fit(m["geo"], np.array([15750.0]), np.array([9750.0]))
        ela, elo = LocalFrame(GeoOrigin(-35.363262, 149.165237, 584.0)).to_wgs84(15750.0, 9750.0)
        assert GEOD.inv(lo[0], la[0], elo, ela)[2] < 0.05
    with make_client(tmp_path) as c:
        assert c.get("/config").json()["tiles_url"] is None  # the graticule: no network needed


@pytest.mark.parametrize("tiles", ["tiles.example/{z}/{x}/{y}.png", "https://tiles.example/{z}/{x}.png"])
def test_serve_refuses_a_tile_url_without_scheme_or_placeholders(tiles: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", "--tiles", tiles]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mts-gcs: error: --tiles: ") and "{z}, {x} and {y}" in err[0]


def test_real_vehicles_without_any_origin_refuse_the_run_with_422_before_touching_a_link(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient
    from webtest_helpers import small_scenario

    from web.app import create_app
    from web.fleet import UrlFleet
    from web.settings import Settings

    fleet = UrlFleet(["udp:127.0.0.1:9", "udp:127.0.0.1:19", "udp:127.0.0.1:29"])  # serve --vehicles, no --origin
    with TestClient(create_app(Settings(runs_dir=tmp_path / "runs", run_figures=False, allowed_hosts=("testserver",)), fleet)) as c:
        sid = c.post("/scenarios", json=small_scenario("no-origin")).json()["id"]
        r = c.post("/run", json={"scenario_id": sid, "seed": 1})
        assert r.status_code == 422, r.text
        assert "has no geo.origin and no --origin" in str(r.json()["detail"])
        assert c.get("/scenarios/" + sid + "/map").json()["geo"] is None  # drawn in metres, said so
        assert c.get("/run").json()["phase"] in ("idle", None)
        assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())
