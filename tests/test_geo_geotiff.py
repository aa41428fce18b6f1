"""GeoTIFF priors (EPSG:4326 and UTM, written here with tifffile) and rasters as terms of a weighted sum."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tifffile
from pyproj import Transformer

from gcs.cli.main import main
from gcs.files.scenario import ScenarioError, load_scenario
from gcs.geo.local_frame import GeoOrigin, LocalFrame
from planner.belief import prior_cells
from planner.priors import gaussian_mixture_cells
from planner.scenario import GaussianMixturePrior, minimal_scenario_dict

ORIGIN = GeoOrigin(-35.36, 149.16, 584.0)
FRAME = LocalFrame(ORIGIN)
UTM_55S = 32755  # Canberra


def geokeys(model: int, code: int, raster_type: int = 1) -> list[int]:
    key = 3072 if model == 1 else 2048
    return [1, 1, 0, 3, 1024, 0, 1, model, 1025, 0, 1, raster_type, key, 0, 1, code]


def write_tiff(path: Path, a: np.ndarray, x0: float, y0: float, sx: float, sy: float, *,
               keys: Sequence[int] | None = None, nodata: str | None = None,
               transform: Sequence[float] | None = None, photometric: str = "minisblack",
               compression: str | None = None) -> Path:
    """A GeoTIFF as GDAL writes it: pixel scale + tiepoint (pixel (0, 0) corner at x0, y0) and GeoKeys."""
    tags: list[tuple[int, str, int, Any, bool]] = []
    if transform is not None:
        tags.append((34264, "d", 16, tuple(transform), False))
    else:
        tags += [(33550, "d", 3, (sx, sy, 0.0), False), (33922, "d", 6, (0.0, 0.0, 0.0, x0, y0, 0.0), False)]
    if keys is not None:
        tags.append((34735, "H", len(keys), tuple(keys), False))
    if nodata is not None:
        tags.append((42113, "s", 0, nodata, False))
    tifffile.imwrite(path, a, extratags=tags, photometric=photometric, metadata=None,
                     compression=compression)
    return path


def scenario(tmp_path: Path, prior: dict[str, Any]) -> Path:
    d = minimal_scenario_dict()  # 20 km x 20 km, 40 x 40 cells
    d.update(geo={"origin": {"lat_deg": ORIGIN.lat_deg, "lon_deg": ORIGIN.lon_deg, "alt_m": ORIGIN.alt_m}}, prior=prior)
    p = tmp_path / "s.json"
    p.write_text(json.dumps(d))
    return p


def area_bounds() -> list[float]:
    lat0, lon0 = FRAME.to_wgs84(0.0, 0.0)
    lat1, lon1 = FRAME.to_wgs84(20_000.0, 20_000.0)
    return [lon0, lat0, lon1, lat1]


def lonlat_tiff(tmp_path: Path, a: np.ndarray, name: str = "p.tif", **kw: Any) -> Path:
    w, s, e, n = area_bounds()
    rows, cols = a.shape[:2]
    return write_tiff(tmp_path / name, a, w, n, (e - w) / cols, (n - s) / rows, keys=geokeys(2, 4326), **kw)


def test_an_epsg_4326_geotiff_resamples_exactly_like_the_csv_with_the_same_bounds(tmp_path: Path) -> None:
    a = np.random.default_rng(5).random((25, 30)).astype(np.float32)
    lonlat_tiff(tmp_path, a)
    np.savetxt(tmp_path / "p.csv", a.astype(np.float64), delimiter=",")
    tif = load_scenario(scenario(tmp_path, {"kind": "raster", "path": "p.tif"}))
    csv = load_scenario(scenario(tmp_path, {"kind": "raster", "path": "p.csv", "bounds_lonlat": area_bounds()}))
    np.testing.assert_allclose(tif.prior.values, csv.prior.values, rtol=1e-12)


def test_a_utm_geotiff_puts_the_mass_of_its_hot_pixel_in_the_cells_under_it(tmp_path: Path) -> None:
    lat, lon = FRAME.to_wgs84(14_000.0, 6_000.0)  # the hot spot in the local frame
    e, n = Transformer.from_crs(4326, UTM_55S, always_xy=True).transform(lon, lat)
    a = np.zeros((30, 30), dtype=np.float32)  # 500 m pixels, the hot one (row 15, col 15) centred on the spot
    a[15, 15] = 7.0
    write_tiff(tmp_path / "utm.tif", a, e - 15.5 * 500, n + 15.5 * 500, 500.0, 500.0, keys=geokeys(1, UTM_55S))
    v = np.asarray(load_scenario(scenario(tmp_path, {"kind": "raster", "path": "utm.tif"})).prior.values)
    ys, xs = np.nonzero(v)
    # the 500 m pixel around (14, 6) km covers cells 27-28 x 11-12 (500 m cells), grid convergence moves it < 1 cell
    assert xs.min() >= 26 and xs.max() <= 29 and ys.min() >= 10 and ys.max() <= 13, (xs, ys)
    j, i = np.unravel_index(np.argmax(v), v.shape)
    assert abs((i + 0.5) * 500 - 14_000) <= 500 and abs((j + 0.5) * 500 - 6_000) <= 500


def test_pixel_is_point_moves_the_tiepoint_to_the_pixel_centre(tmp_path: Path) -> None:
    a = np.random.default_rng(6).random((20, 20))
    w, s, e, n = area_bounds()
    sx, sy = (e - w) / 20, (n - s) / 20
    write_tiff(tmp_path / "area.tif", a, w, n, sx, sy, keys=geokeys(2, 4326, raster_type=1))
    write_tiff(tmp_path / "point.tif", a, w + 0.5 * sx, n - 0.5 * sy, sx, sy, keys=geokeys(2, 4326, raster_type=2))
    by_area = load_scenario(scenario(tmp_path, {"kind": "raster", "path": "area.tif"})).prior.values
    by_point = load_scenario(scenario(tmp_path, {"kind": "raster", "path": "point.tif"})).prior.values
    np.testing.assert_allclose(by_point, by_area, rtol=1e-9)


def test_a_model_transformation_without_rotation_reads_like_scale_and_tiepoint(tmp_path: Path) -> None:
    a = np.random.default_rng(7).random((20, 20))
    w, s, e, n = area_bounds()
    sx, sy = (e - w) / 20, (n - s) / 20
    lonlat_tiff(tmp_path, a, "tie.tif")
    write_tiff(tmp_path / "mt.tif", a, 0, 0, 0, 0, keys=geokeys(2, 4326),
               transform=(sx, 0, 0, w, 0, -sy, 0, n, 0, 0, 0, 0, 0, 0, 0, 1))
    tie = load_scenario(scenario(tmp_path, {"kind": "raster", "path": "tie.tif"})).prior.values
    mt = load_scenario(scenario(tmp_path, {"kind": "raster", "path": "mt.tif"})).prior.values
    np.testing.assert_allclose(mt, tie, rtol=1e-9)


def test_a_deflate_compressed_geotiff_reads_like_the_uncompressed_one(tmp_path: Path) -> None:
    a = np.random.default_rng(8).random((16, 16))
    lonlat_tiff(tmp_path, a, "raw.tif")
    lonlat_tiff(tmp_path, a, "zip.tif", compression="zlib")
    raw = load_scenario(scenario(tmp_path, {"kind": "raster", "path": "raw.tif"})).prior.values
    packed = load_scenario(scenario(tmp_path, {"kind": "raster", "path": "zip.tif"})).prior.values
    np.testing.assert_array_equal(packed, raw)


def test_nodata_pixels_carry_no_mass(tmp_path: Path) -> None:
    a = np.full((10, 10), -9999.0)
    a[:, :5] = 1.0  # west half data, east half nodata
    lonlat_tiff(tmp_path, a, nodata="-9999")
    v = np.asarray(load_scenario(scenario(tmp_path, {"kind": "raster", "path": "p.tif"})).prior.values)
    assert v[:, 20:].sum() == 0.0 and v[:, :20].min() > 0


def test_a_raster_term_in_a_weighted_sum_is_normalised_and_weighted_like_any_term(tmp_path: Path) -> None:
    a = np.zeros((20, 20))
    a[5:8, 12:15] = 1.0
    lonlat_tiff(tmp_path, a)
    blob = {"kind": "gaussian_mixture", "components": [{"a": 10, "b": 10, "c": 8, "d": 1}]}
    prior = {"kind": "sum", "terms": [{"weight": 3, "prior": {"kind": "raster", "path": "p.tif"}},
                                      {"weight": 1, "prior": blob}]}
    sc = load_scenario(scenario(tmp_path, prior))
    alone = np.asarray(load_scenario(scenario(tmp_path, {"kind": "raster", "path": "p.tif"})).prior.values)
    expected = 0.75 * alone / alone.sum() + 0.25 * gaussian_mixture_cells(GaussianMixturePrior(**blob), 40, 40)
    np.testing.assert_allclose(prior_cells(sc), expected, rtol=0, atol=1e-12)
    # a CSV raster in a sum works the same way
    np.savetxt(tmp_path / "p.csv", a, delimiter=",")
    prior["terms"][0]["prior"] = {"kind": "raster", "path": "p.csv", "bounds_lonlat": area_bounds()}
    np.testing.assert_allclose(prior_cells(load_scenario(scenario(tmp_path, prior))), expected, rtol=0, atol=1e-12)


def _bad(tmp_path: Path, case: str) -> dict[str, Any]:
    ok = np.ones((4, 4))
    w, s, e, n = area_bounds()
    if case == "no_geokeys":
        write_tiff(tmp_path / "r.tif", ok, w, n, 0.1, 0.1)
    elif case == "user_crs":
        write_tiff(tmp_path / "r.tif", ok, w, n, 0.1, 0.1, keys=geokeys(1, 32767))
    elif case == "unknown_epsg":
        write_tiff(tmp_path / "r.tif", ok, w, n, 0.1, 0.1, keys=geokeys(1, 1))
    elif case == "negative":
        neg = ok.copy()
        neg[2, 1] = -0.5
        lonlat_tiff(tmp_path, neg, "r.tif")
    elif case == "outside":
        write_tiff(tmp_path / "r.tif", ok, 10.0, 50.0, 0.1, 0.1, keys=geokeys(2, 4326))
    elif case == "rotated":
        write_tiff(tmp_path / "r.tif", ok, 0, 0, 0, 0, keys=geokeys(2, 4326),
                   transform=(0.01, 0.001, 0, w, 0.001, -0.01, 0, n, 0, 0, 0, 0, 0, 0, 0, 1))
    elif case == "bands":
        lonlat_tiff(tmp_path, np.ones((4, 4, 3), dtype=np.uint8), "r.tif", photometric="rgb")
    elif case == "lzw":  # a deflate file relabelled LZW: tifffile needs imagecodecs for LZW, which is not kept
        lonlat_tiff(tmp_path, ok, "r.tif", compression="zlib")
        with tifffile.TiffFile(tmp_path / "r.tif", mode="r+b") as tif:
            tif.pages.first.tags[259].overwrite(5)
    elif case == "pages":
        lonlat_tiff(tmp_path, np.ones((3, 4, 4), dtype=np.uint8), "r.tif")  # three single-band images
    else:
        lonlat_tiff(tmp_path, ok, "r.tif")
    raster: dict[str, Any] = {"kind": "raster", "path": "r.tif"}
    if case == "bounds_given":
        raster["bounds_lonlat"] = area_bounds()
    if case == "in_sum":
        neg = ok.copy()
        neg[0, 0] = -1
        lonlat_tiff(tmp_path, neg, "r.tif")
        return {"kind": "sum", "terms": [{"weight": 1, "prior": minimal_scenario_dict()["prior"]},
                                         {"weight": 1, "prior": raster}]}
    return raster


@pytest.mark.parametrize(("case", "message"), [
    ("no_geokeys", "prior.path: r.tif: no GeoKeyDirectory tag, not a GeoTIFF"),
    ("user_crs", "prior.path: r.tif: unknown CRS: the Projected EPSG code is user-defined"),
    ("unknown_epsg", "prior.path: r.tif: unknown CRS EPSG:1"),
    ("negative", "prior.path: r.tif: values must be >= 0 (row 2, column 1 is -0.5)"),
    ("outside", "prior.path: the GeoTIFF (EPSG:4326) does not overlap the search area"),
    ("rotated", "prior.path: r.tif: a rotated or sheared raster is not supported"),
    ("bands", "prior.path: r.tif: expected one band (a 2-D raster), got shape (4, 4, 3)"),
    ("lzw", "prior.path: r.tif: cannot decode the pixels"),
    ("pages", "prior.path: r.tif: expected one band (one full-resolution image), got 3"),
    ("bounds_given", "prior.bounds_lonlat: a GeoTIFF carries its own georeference"),
    ("in_sum", "prior.terms[1].prior.path: r.tif: values must be >= 0"),
])
def test_bad_geotiffs_are_refused_in_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                     case: str, message: str) -> None:
    path = scenario(tmp_path, _bad(tmp_path, case))
    with pytest.raises(ScenarioError) as err:
        load_scenario(path)
    assert message in str(err.value), str(err.value)
    assert main(["plan", str(path), "--out", str(tmp_path / "p.json"), "--quiet"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and not (tmp_path / "p.json").exists()
