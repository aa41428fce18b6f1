"""The soft-min (discounted-mass) tail draws the formation onto a ring prior instead of its empty centre."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from planner.potential import softmin_distance_m
from planner.problem import _mean_distance
from planner.scenario import Scenario
from planner.search import plan_mission

SIZE_M = 24000.0
R95_M = 8000.0


def ring_scenario(bearing_deg: float, length_m: float | None, time_cap_s: float = 5000.0,
                  stall_window: int = 3, sweep_handover: bool = True, start_grid: bool = True) -> Scenario:
    """ISRID-like rings around the IPP at the centre; the formation starts at the IPP; target at 0.8 r95."""
    c = SIZE_M / 2
    d: dict[str, Any] = {
        "name": "ring", "area": {"width_m": SIZE_M, "height_m": SIZE_M, "nx": 48, "ny": 48},
        "prior": {"kind": "distance_rings", "ipp_x_m": c, "ipp_y_m": c,
                  "rings": {"r25_m": 2000, "r50_m": 3500, "r75_m": 5500, "r95_m": R95_M}},
        "uav": {"speed_m_s": 57, "max_bank_deg": 33, "sensor_radius_m": 250},
        "start": {"x_m": c, "y_m": c, "heading_deg": 0},
        "target": {"x_m": c + 0.8 * R95_M * math.cos(math.radians(bearing_deg)),
                   "y_m": c + 0.8 * R95_M * math.sin(math.radians(bearing_deg))},
        "planning": {"cost_to_go_length_m": length_m, "stall_window_segments": stall_window,
                     "sweep_handover": sweep_handover, "start_grid": start_grid},
        "stop": {"mode": "detection", "time_cap_s": time_cap_s},
    }
    return Scenario.model_validate(d)


def test_softmin_distance_is_lowest_on_a_ring_where_the_mean_distance_is_lowest_at_its_centre() -> None:
    th = np.linspace(0, 2 * math.pi, 72, endpoint=False)
    ring = 6000.0 * np.stack([np.cos(th), np.sin(th)], axis=1)
    b = np.ones(th.size)
    q = np.array([[0.0, 0.0], [5500.0, 0.0]])
    soft = softmin_distance_m(q, ring, b, np.zeros(th.size, np.int64), np.zeros((2, 1)), 0.5 * 6000.0)
    mean = _mean_distance(q, ring, b)
    assert mean[0] < mean[1]  # the former tail: the empty centre looks best
    assert soft[1] < soft[0]  # the soft-min: on the ring looks best
    assert soft[0] == pytest.approx(6000.0, rel=1e-9)  # all mass at 6 km from the centre


def test_softmin_distance_tends_to_the_mean_distance_for_a_long_length() -> None:
    rng = np.random.default_rng(3)
    cells = rng.uniform(0, 10000, size=(50, 2))
    b = rng.uniform(0.1, 1.0, size=50)
    q = rng.uniform(0, 10000, size=(5, 2))
    soft = softmin_distance_m(q, cells, b, np.zeros(50, np.int64), np.zeros((5, 1)), 1e9)
    np.testing.assert_allclose(soft, _mean_distance(q, cells, b), rtol=1e-5)
    assert (softmin_distance_m(q, cells, b, np.zeros(50, np.int64), np.zeros((5, 1)), 2000.0)
            <= _mean_distance(q, cells, b) + 1e-9).all()


def test_the_mean_distance_tail_stalls_on_a_ring_and_the_softmin_tail_finds_the_target_at_0_8_r95() -> None:
    # the tails alone: the stall detector, the sweep hand-over and the first segment's grid off in both
    old = plan_mission(ring_scenario(120.0, None, stall_window=0, sweep_handover=False, start_grid=False), "acor",
                       np.random.default_rng(1), seed=1)
    new = plan_mission(ring_scenario(120.0, 5000.0, stall_window=0, sweep_handover=False, start_grid=False),
                       "acor", np.random.default_rng(1), seed=1)
    assert old.detection is None and old.stop_reason == "time cap reached"
    # the stall: over the old plan's last 1500 s the remaining mass dropped by less than 2 % of the prior
    t = old.trajectories["leader"][:, 0]
    assert old.remaining_mass[t >= t[-1] - 1500][0] - old.remaining_mass[-1] < 0.02
    assert new.detection is not None and new.stop_reason == "target detected"


def test_the_softmin_tail_still_finds_the_target_at_0_8_r95_after_the_grid_first_segment() -> None:
    plan = plan_mission(ring_scenario(120.0, 5000.0, stall_window=0, sweep_handover=False), "acor",
                        np.random.default_rng(1), seed=1)
    assert plan.segments[0].origin == "grid"  # the grid's first segment beat ACO_R's here
    assert plan.detection is not None and plan.stop_reason == "target detected"


@pytest.mark.parametrize("bearing_deg", [30.0, 200.0, 290.0])
def test_the_softmin_tail_finds_a_target_at_0_8_r95_in_other_directions(bearing_deg: float) -> None:
    plan = plan_mission(ring_scenario(bearing_deg, 5000.0), "acor", np.random.default_rng(1), seed=1)
    assert plan.detection is not None
