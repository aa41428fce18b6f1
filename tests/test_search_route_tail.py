"""The route tail (planner.route): the cost-to-go is the mean arrival distance of the best cluster order."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.belief import BeliefGrid
from planner.formation import initial_follower_state
from planner.problem import FleetState, MissionContext, SegmentProblem
from planner.route import RouteTable
from planner.scenario import Scenario, minimal_scenario_dict


def test_route_goes_to_the_heavy_mode_first_when_both_are_equally_near() -> None:
    xy = np.array([[0.0, 5000.0], [0.0, -5000.0]])
    t = RouteTable.build(xy, np.array([0.7, 0.3]), 2, cell_area_m2=1e-6, swath_m=1500.0)
    towards_heavy, towards_light = t.distance_m(np.array([[0.0, 1000.0], [0.0, -1000.0]]))
    assert towards_heavy < towards_light
    # the exact value: 4 km to the heavy mode, then 10 km on to the light one (point clusters: no search path)
    assert towards_heavy == pytest.approx(4000.0 + 0.3 * 10000.0, rel=1e-9)


def test_route_takes_a_light_mode_on_the_way_when_it_is_much_nearer() -> None:
    # Smith's ratio rule: the light mode 1 km away, the heavy one 10 km the other way
    xy = np.array([[0.0, 10000.0], [0.0, -1000.0]])
    t = RouteTable.build(xy, np.array([0.6, 0.4]), 2, cell_area_m2=1e-6, swath_m=1500.0)
    q = np.array([[0.0, 0.0]])
    light_first = 1000.0 + 0.6 * 11000.0
    heavy_first = 10000.0 + 0.4 * 11000.0
    assert t.distance_m(q)[0] == pytest.approx(min(light_first, heavy_first), rel=1e-9)
    assert light_first < heavy_first


def test_route_distance_is_lower_on_a_ring_than_at_its_empty_centre() -> None:
    th = np.linspace(0, 2 * math.pi, 72, endpoint=False)
    ring = 6000.0 * np.stack([np.cos(th), np.sin(th)], axis=1)
    t = RouteTable.build(ring, np.ones(th.size), 5, cell_area_m2=250000.0, swath_m=1500.0)
    centre, on_ring = t.distance_m(np.array([[0.0, 0.0], [5500.0, 0.0]]))
    assert on_ring < centre


def test_route_table_names_a_bad_cluster_count() -> None:
    with pytest.raises(ValueError, match="k: expected 1..5"):
        RouteTable.build(np.zeros((3, 2)), np.ones(3), 6, cell_area_m2=1.0, swath_m=1.0)


def _problem(clusters: int) -> SegmentProblem:
    d = minimal_scenario_dict()
    d.setdefault("planning", {})["cost_to_go_route_clusters"] = clusters
    sc = Scenario.model_validate(d)
    ctx = MissionContext.from_scenario(sc)
    st = sc.start
    lead = np.array([st.x_m, st.y_m, math.radians(st.heading_deg)])
    fol = initial_follower_state(lead, ctx.follower, math.radians(90.0), ctx.speed_m_s)
    return SegmentProblem(ctx, FleetState(0.0, lead, fol, 90.0), BeliefGrid.from_scenario(sc))


def test_tail_is_remaining_mass_times_the_route_distance_over_speed_and_zero_clusters_is_the_softmin() -> None:
    pb = _problem(5)
    assert pb.ctx.free_space is None and math.isfinite(pb.potential_length_m)
    ends = np.array([[pb.state.leader[0] + 800.0, pb.state.leader[1], 0.0],
                     [pb.state.leader[0], pb.state.leader[1] + 1500.0, 1.0]])
    tail = pb.cost_to_go_from(ends, np.zeros(2))
    want = pb.belief.mass * pb.route_table.distance_m(ends[:, :2]) / pb.ctx.speed_m_s
    np.testing.assert_allclose(tail, want, rtol=1e-12)
    off = _problem(0)
    soft = off.cost_to_go_from(ends, np.zeros(2))
    on_again = SegmentProblem(replace(off.ctx, cost_to_go_route_clusters=5), off.state, off.belief)
    np.testing.assert_allclose(on_again.cost_to_go_from(ends, np.zeros(2)), tail, rtol=1e-12)
    assert not np.allclose(soft, tail)
