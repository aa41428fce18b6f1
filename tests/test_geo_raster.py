"""Priors from a georeferenced raster (CSV / grey PNG with lon/lat bounds), resampled onto the grid."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from gcs.cli.main import main
from gcs.files.scenario import ScenarioError, load_scenario
from gcs.geo.local_frame import GeoOrigin, LocalFrame
from planner.scenario import minimal_scenario_dict

ORIGIN = GeoOrigin(-35.36, 149.16, 584.0)


def _scenario(tmp_path: Path, prior: dict) -> Path:
    d = minimal_scenario_dict()  # 20 km x 20 km, 40 x 40 cells
    d.update(geo={"origin": {"lat_deg": ORIGIN.lat_deg, "lon_deg": ORIGIN.lon_deg, "alt_m": ORIGIN.alt_m}}, prior=prior)
    p = tmp_path / "s.json"
    p.write_text(json.dumps(d))
    return p


def _area_bounds() -> list[float]:
    lat0, lon0 = LocalFrame(ORIGIN).to_wgs84(0.0, 0.0)
    lat1, lon1 = LocalFrame(ORIGIN).to_wgs84(20_000.0, 20_000.0)
    return [lon0, lat0, lon1, lat1]


def test_a_csv_raster_with_one_hot_pixel_puts_the_mass_in_the_cells_under_it(tmp_path: Path) -> None:
    w, s, e, n = _area_bounds()
    a = np.zeros((10, 10))
    a[2, 7] = 5.0  # row 0 = north: 3rd pixel row from the north, 8th column from the west
    np.savetxt(tmp_path / "p.csv", a, delimiter=",")
    sc = load_scenario(_scenario(tmp_path, {"kind": "raster", "path": "p.csv", "bounds_lonlat": [w, s, e, n]}))
    v = np.asarray(sc.prior.values)
    assert v.shape == (40, 40) and v.sum() > 0
    j, i = np.unravel_index(np.argmax(v), v.shape)
    # pixel (row 2, col 7) spans x in [14, 16] km, y in [14, 16] km (north-up): cells 28-31 in both
    assert 28 <= i <= 31 and 28 <= j <= 31, (i, j)
    ys, xs = np.nonzero(v)
    assert xs.min() >= 27 and xs.max() <= 32 and ys.min() >= 27 and ys.max() <= 32


def test_a_grey_png_raster_resamples_like_its_csv(tmp_path: Path) -> None:
    w, s, e, n = _area_bounds()
    rng = np.random.default_rng(3)
    a = rng.integers(0, 256, size=(25, 30)).astype(np.uint8)
    Image.fromarray(a, mode="L").save(tmp_path / "p.png")
    np.savetxt(tmp_path / "p.csv", a.astype(float), delimiter=",")
    b = [w - 0.01, s - 0.01, e + 0.01, n + 0.01]
    png = load_scenario(_scenario(tmp_path, {"kind": "raster", "path": "p.png", "bounds_lonlat": b}))
    csv = load_scenario(_scenario(tmp_path, {"kind": "raster", "path": "p.csv", "bounds_lonlat": b}))
    assert np.allclose(png.prior.values, csv.prior.values) and np.asarray(png.prior.values).min() >= 0


@pytest.mark.parametrize(("raster", "bounds", "message"), [
    ("neg", None, "values must be >= 0 (row 1, column 0 is -1)"),
    ("ok", [10.0, 10.0, 11.0, 11.0], "does not overlap the search area"),
    ("ok", [150.0, -35.0, 149.0, -34.0], "west < east"),
    ("rgb", None, "expected a grey PNG"),
])
def test_bad_rasters_are_refused_in_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                    raster: str, bounds: list[float] | None, message: str) -> None:
    if raster == "rgb":
        Image.fromarray(np.zeros((4, 4, 3), dtype=np.uint8), mode="RGB").save(tmp_path / "r.png")
        name = "r.png"
    else:
        a = np.ones((3, 3))
        if raster == "neg":
            a[1, 0] = -1.0
        np.savetxt(tmp_path / "r.csv", a, delimiter=",")
        name = "r.csv"
    path = _scenario(tmp_path, {"kind": "raster", "path": name, "bounds_lonlat": bounds or _area_bounds()})
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_scenario(path)
    assert main(["plan", str(path), "--out", str(tmp_path / "p.json"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "prior." in err[0] and not (tmp_path / "p.json").exists()
