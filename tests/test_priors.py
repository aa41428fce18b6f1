"""Distance-ring (ISRID) priors, lognormal distance, direction sectors and weighted sums (issue 10)."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.cli.main import main
from gcs.files.scenario import ScenarioError, parse_scenario
from planner.belief import prior_cells
from planner.scenario import Scenario, minimal_scenario_dict

RINGS = {"r25_m": 1000.0, "r50_m": 2000.0, "r75_m": 4000.0, "r95_m": 6000.0}


def _scenario(prior: dict[str, Any], size_m: float = 40000, n: int = 160) -> Scenario:
    d = copy.deepcopy(minimal_scenario_dict())
    d["area"] = {"width_m": size_m, "height_m": size_m, "nx": n, "ny": n}
    d["prior"] = prior
    return Scenario.model_validate(d)


def _mass_within(s: Scenario, x0: float, y0: float, r_m: float) -> float:
    cells = prior_cells(s)
    a = s.area
    xs = (np.arange(a.nx) + 0.5) * a.width_m / a.nx
    ys = (np.arange(a.ny) + 0.5) * a.height_m / a.ny
    gx, gy = np.meshgrid(xs, ys)
    return float(cells[np.hypot(gx - x0, gy - y0) <= r_m].sum())


def test_distance_rings_put_the_stated_fractions_within_each_ring() -> None:
    s = _scenario({"kind": "distance_rings", "ipp_x_m": 20000, "ipp_y_m": 20000, "rings": RINGS})
    for r, frac in ((1000.0, 0.25), (2000.0, 0.50), (4000.0, 0.75), (6000.0, 0.95)):
        assert _mass_within(s, 20000, 20000, r) == pytest.approx(frac, abs=0.02)
    assert _mass_within(s, 20000, 20000, 6000 + 4000 + 300) == pytest.approx(1.0, abs=1e-9)


def test_lognormal_distance_has_half_its_mass_within_its_median() -> None:
    mu = math.log(3.0)  # median 3 km
    s = _scenario({"kind": "distance_rings", "ipp_x_m": 20000, "ipp_y_m": 20000,
                   "lognormal": {"mu_ln_km": mu, "sigma_ln_km": 0.5}})
    assert _mass_within(s, 20000, 20000, 3000.0) == pytest.approx(0.5, abs=0.02)
    # a ring, not a blob: the IPP's own neighbourhood holds almost nothing
    assert _mass_within(s, 20000, 20000, 800.0) < 0.01


def test_sector_weights_put_the_mass_in_the_direction_of_travel() -> None:
    # 4 sectors centred on 0 (east), 90, 180, 270 deg: all weight east
    s = _scenario({"kind": "distance_rings", "ipp_x_m": 20000, "ipp_y_m": 20000, "rings": RINGS,
                   "sector_weights": [1, 0, 0, 0]})
    cells = prior_cells(s)
    a = s.area
    xs = (np.arange(a.nx) + 0.5) * a.width_m / a.nx - 20000
    ys = (np.arange(a.ny) + 0.5) * a.height_m / a.ny - 20000
    gx, gy = np.meshgrid(xs, ys)
    east = (gx > 0) & (np.abs(gy) <= gx + 1e-9)
    assert float(cells[east].sum()) == pytest.approx(1.0, abs=1e-9)
    assert float(cells.sum()) == pytest.approx(1.0, abs=1e-12)


def test_rings_cut_by_the_area_border_keep_the_inside_mass_normalised() -> None:
    s = _scenario({"kind": "distance_rings", "ipp_x_m": 0, "ipp_y_m": 0, "rings": RINGS}, size_m=20000, n=40)
    c = prior_cells(s)
    assert float(c.sum()) == pytest.approx(1.0, abs=1e-12) and (c >= 0).all()


def test_sum_prior_is_the_weighted_mean_of_its_normalised_terms() -> None:
    ring = {"kind": "distance_rings", "ipp_x_m": 10000, "ipp_y_m": 10000, "rings": RINGS}
    blob = {"kind": "gaussian_mixture", "components": [{"a": 30, "b": 30, "c": 3, "d": 5.0}]}
    s = _scenario({"kind": "sum", "terms": [{"weight": 3, "prior": ring}, {"weight": 1, "prior": blob}]},
                  size_m=20000, n=40)
    expected = 0.75 * prior_cells(_scenario(ring, 20000, 40)) + 0.25 * prior_cells(_scenario(blob, 20000, 40))
    np.testing.assert_allclose(prior_cells(s), expected, rtol=0, atol=1e-12)


BAD = [
    ("rings not increasing", {"kind": "distance_rings", "ipp_x_m": 1, "ipp_y_m": 1,
                              "rings": {**RINGS, "r50_m": 500.0}}, "prior.rings: rings must increase"),
    ("rings and lognormal", {"kind": "distance_rings", "ipp_x_m": 1, "ipp_y_m": 1, "rings": RINGS,
                             "lognormal": {"mu_ln_km": 0, "sigma_ln_km": 1}}, "prior: give exactly one of"),
    ("neither", {"kind": "distance_rings", "ipp_x_m": 1, "ipp_y_m": 1}, "prior: give exactly one of"),
    ("sigma <= 0", {"kind": "distance_rings", "ipp_x_m": 1, "ipp_y_m": 1,
                    "lognormal": {"mu_ln_km": 0, "sigma_ln_km": 0}}, "prior.lognormal.sigma_ln_km"),
    ("negative sector", {"kind": "distance_rings", "ipp_x_m": 1, "ipp_y_m": 1, "rings": RINGS,
                         "sector_weights": [1, -1]}, "prior: sector_weights: every weight"),
    ("IPP outside", {"kind": "distance_rings", "ipp_x_m": -5, "ipp_y_m": 1, "rings": RINGS},
     "prior.ipp_x_m/ipp_y_m: the IPP"),
    ("sum weight 0", {"kind": "sum", "terms": [{"weight": 0, "prior": {"kind": "distance_rings", "ipp_x_m": 1,
                                                                       "ipp_y_m": 1, "rings": RINGS}}]},
     "prior.terms.0.weight"),
    ("IPP outside in a sum", {"kind": "sum", "terms": [{"weight": 1, "prior": {
        "kind": "distance_rings", "ipp_x_m": 1, "ipp_y_m": 99999, "rings": RINGS}}]},
     "prior.terms[0].prior.ipp_x_m/ipp_y_m"),
]


@pytest.mark.parametrize(("case", "prior", "needle"), BAD, ids=[c[0] for c in BAD])
def test_bad_ring_priors_are_refused_with_one_line_naming_the_field(
    case: str, prior: dict[str, Any], needle: str
) -> None:
    d = copy.deepcopy(minimal_scenario_dict())
    d["prior"] = prior
    with pytest.raises(ScenarioError) as ei:
        parse_scenario(d)
    msg = str(ei.value)
    assert "\n" not in msg and needle in msg, msg


def test_cli_refuses_a_bad_ring_prior_with_exit_2_and_no_file(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    d = copy.deepcopy(minimal_scenario_dict())
    d["prior"] = BAD[0][1]
    f = tmp_path / "s.json"
    f.write_text(json.dumps(d))
    out = tmp_path / "plan.json"
    assert main(["plan", str(f), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "prior.rings" in err[0]
    assert not out.exists()
