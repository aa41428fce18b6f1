"""A scenario's optional ``wind`` block: validated pure data, and the air mass the demo's stub flies in (issue 12)."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from gcs.search.demo import DemoOptions, demo_airframe
from planner.scenario import Scenario, minimal_scenario_dict
from sitl_stub.dynamics import WindField


def _scenario(**wind: float) -> Scenario:
    d = minimal_scenario_dict()
    d["wind"] = wind
    return Scenario.model_validate(d)


def test_scenario_without_wind_flies_calm_unless_the_demo_gives_one() -> None:
    sc = Scenario.model_validate(minimal_scenario_dict())
    assert sc.wind is None
    assert demo_airframe(sc, DemoOptions()).wind.calm
    assert demo_airframe(sc, DemoOptions(wind=WindField(speed_m_s=3.0, from_deg=90.0))).wind.mean_m_s() == \
        pytest.approx((-3.0, 0.0))


def test_scenario_wind_block_sets_the_demo_stubs_air_mass() -> None:
    sc = _scenario(speed_m_s=5.0, from_deg=270.0, gust_m_s=1.0)
    w = demo_airframe(sc, DemoOptions(arduplane_dynamics=True)).wind
    assert (w.speed_m_s, w.from_deg, w.gust_m_s) == (5.0, 270.0, 1.0)
    assert w.mean_m_s() == pytest.approx((5.0, 0.0))  # from the west: blows towards the east


def test_demo_wind_overrides_the_scenarios() -> None:
    sc = _scenario(speed_m_s=5.0, from_deg=270.0)
    w = demo_airframe(sc, DemoOptions(wind=WindField(speed_m_s=8.0, from_deg=0.0))).wind
    assert (w.speed_m_s, w.from_deg) == (8.0, 0.0)


@pytest.mark.parametrize(("field", "value"), [("speed_m_s", -1.0), ("gust_m_s", -0.5), ("speed_m_s", 100.0),
                                              ("from_deg", 720.0), ("knots", 3.0)])
def test_bad_wind_block_is_refused_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ValidationError) as exc:
        _scenario(**{field: value})
    assert field in str(exc.value) and "wind" in str(exc.value)
