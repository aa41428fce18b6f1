"""Unit tests of the planner's models: belief/sensor, ET/CB, Eq. 16, followers, ACO_R pieces."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from gcs.files.scenario import load_scenario
from planner.belief import BeliefGrid, default_subsamples, prior_cells
from planner.cost import coverage_bandwidth, expected_detection_time, remaining_mass_curve
from planner.formation import (
    FollowerModel,
    formation_metrics,
    initial_follower_state,
    leader_turn_radius_m,
    simulate_followers,
)
from planner.geodesic import FreeSpace, GeodesicField, lattice_free_distance, point_along, weighted_kmeans
from planner.obstacles import ObstacleField
from planner.optim.acor import kernel_sigma, rank_weights
from planner.problem import FleetState, MissionContext, SegmentProblem
from planner.scenario import Scenario, minimal_scenario_dict

ROOT = Path(__file__).resolve().parents[1]


def test_prior_is_normalised_and_peaks_at_eq20_cell() -> None:
    s = Scenario.model_validate(minimal_scenario_dict())
    p = prior_cells(s)
    assert p.shape == (40, 40) and abs(p.sum() - 1) < 1e-12
    j, i = np.unravel_index(np.argmax(p), p.shape)
    assert (i + 1, j + 1) == (15, 15)  # a' = b' = 15, 1-based (i = column / x)


def test_subsampling_keeps_spacing_at_most_half_the_sensor_radius() -> None:
    assert default_subsamples(500, 250) == 4
    assert default_subsamples(50, 250) == 1


def test_observe_removes_exactly_the_points_inside_the_disk() -> None:
    g = BeliefGrid.from_cells(np.full((10, 10), 0.01), 1000, 1000, sub=4)
    pos = np.array([[500.0, 500.0]])
    h = g.observe(pos, 100.0)
    gx, gy = g.sample_xy()
    inside = np.hypot(gx - 500, gy - 500) <= 100
    assert np.all(h.values[inside] == 0) and np.all(h.values[~inside] == g.values[~inside])
    assert h.mass == pytest.approx(1 - inside.sum() * 0.01 / 16)


def test_et_kernel_matches_a_brute_force_sum_over_time() -> None:
    rng = np.random.default_rng(3)
    vals = rng.random((24, 24))
    vals /= vals.sum()
    pos = rng.uniform(0, 2400, size=(4, 3, 12, 2))
    count = np.array([12, 7, 1, 12])
    et, obs = expected_detection_time(vals, (100.0, 100.0), pos, count, 15, 180.0, 2.0)
    gx, gy = np.meshgrid((np.arange(24) + 0.5) * 100, (np.arange(24) + 0.5) * 100)
    for c in range(4):
        seen = np.zeros_like(vals, dtype=bool)
        total = 0.0
        for t in range(15):
            if t < count[c]:
                for u in range(3):
                    seen |= np.hypot(gx - pos[c, u, t, 0], gy - pos[c, u, t, 1]) <= 180.0
            total += vals[~seen].sum()
        assert et[c] == pytest.approx(2.0 * total, rel=1e-12)
        assert obs[c] == pytest.approx(vals[seen].sum(), rel=1e-12)


def test_remaining_mass_curve_is_monotone_and_matches_observe() -> None:
    g = BeliefGrid.from_cells(np.full((8, 8), 1 / 64), 800, 800, sub=2)
    pos = np.stack([np.stack([np.linspace(50, 750, 20), np.full(20, 400.0)], axis=1)])
    curve = remaining_mass_curve(g.values, g.spacing_m, pos, 120.0)
    assert np.all(np.diff(curve) <= 1e-15)
    assert curve[-1] == pytest.approx(g.observe(pos[0], 120.0).mass)


@pytest.mark.parametrize("psi_deg,expected", [(90.0, 1.0), (30.0, 2.0)])
def test_cb_is_1_for_form_a_and_2_for_form_b(psi_deg, expected) -> None:
    d, rs = 500.0, 250.0
    lead = np.zeros((1, 10, 3))
    lead[0, :, 0] = np.arange(10) * 57.0
    fol = np.zeros((1, 2, 10, 4))
    for k, sign in enumerate((1, -1)):
        fol[0, k, :, 0] = lead[0, :, 0] - d * math.cos(math.radians(psi_deg))
        fol[0, k, :, 1] = sign * d * math.sin(math.radians(psi_deg))
    cb = coverage_bandwidth(lead, fol, np.ones((1, 10), bool), rs)
    assert cb[0] == pytest.approx(expected)


def test_eq16_keeps_the_inner_follower_on_rmin() -> None:
    r = leader_turn_radius_m(510.0, 500.0, np.array([30.0, 60.0, 90.0]))
    inner = np.hypot(500 * np.cos(np.radians([30, 60, 90])), r - 500 * np.sin(np.radians([30, 60, 90])))
    assert np.all(inner >= 510.0 - 1e-9)
    assert r[-1] == pytest.approx(1010.0)


def _circle_leader(radius_m: float, v: float, n: int) -> np.ndarray:
    t = np.arange(n, dtype=float)
    om = np.where(t < 60, 0.0, v / radius_m)
    h = np.concatenate([[0.0], np.cumsum(om[:-1])])
    x = np.concatenate([[0.0], np.cumsum(v * np.cos(h[:-1] + om[:-1] / 2))])
    y = np.concatenate([[0.0], np.cumsum(v * np.sin(h[:-1] + om[:-1] / 2))])
    return np.stack([x, y, h], axis=1)


@pytest.mark.parametrize("psi_deg", [30.0, 60.0, 90.0])
def test_followers_hold_distance_and_azimuth_through_a_leader_turn(psi_deg) -> None:
    v, rmin, d = 57.0, 510.0, 500.0
    model = FollowerModel(distance_m=d, rmin_m=rmin, speed_min_m_s=0.5 * v, speed_max_m_s=1.6 * v)
    lead = _circle_leader(float(leader_turn_radius_m(rmin, d, psi_deg)), v, 240)
    init = initial_follower_state(lead[0], model, math.radians(psi_deg), v)
    out = simulate_followers(model, lead[None], np.full((1, 240), math.radians(psi_deg)), init, 1.0)
    m = formation_metrics(lead, out[0], d)
    assert np.abs(m.distance_error_m).max() < 0.1 * d
    assert np.abs(m.azimuth_deg - psi_deg).max() < 5.0
    assert np.all(out[0, :, :, 3] >= 0.5 * v - 1e-9) and np.all(out[0, :, :, 3] <= 1.6 * v + 1e-9)
    # Eq. 3: curvature never above 1 / Rmin (heading change per metre flown)
    dh = np.abs(np.diff(np.unwrap(out[0, :, :, 2], axis=1), axis=1))
    ds = np.hypot(np.diff(out[0, :, :, 0], axis=1), np.diff(out[0, :, :, 1], axis=1))
    assert np.max(dh / ds) <= 1.0 / rmin * 1.01


def test_follower_simulation_is_batched_consistently() -> None:
    v = 57.0
    model = FollowerModel(distance_m=500, rmin_m=510, speed_min_m_s=28.5, speed_max_m_s=91.2)
    lead = _circle_leader(1010.0, v, 120)
    init = initial_follower_state(lead[0], model, math.pi / 3, v)
    az = np.full((1, 120), math.pi / 3)
    one = simulate_followers(model, lead[None], az, init, 1.0)
    many = simulate_followers(model, np.repeat(lead[None], 5, 0), np.repeat(az, 5, 0), init, 1.0)
    assert np.array_equal(many[3], one[0])


def test_acor_sigma_uses_absolute_differences_not_the_papers_signed_sum() -> None:
    a = np.array([[0.0], [1.0], [4.0]])
    s = kernel_sigma(a, 0.5, np.array([False]))
    assert s[:, 0].tolist() == pytest.approx([0.5 * 5 / 2, 0.5 * 4 / 2, 0.5 * 7 / 2])
    assert np.all(s >= 0)


def test_acor_sigma_wraps_angle_differences() -> None:
    a = np.array([[math.pi - 0.1], [-math.pi + 0.1]])
    assert kernel_sigma(a, 1.0, np.array([True]))[0, 0] == pytest.approx(0.2)


def test_rank_weights_follow_eq14() -> None:
    k, q = 50, 0.1
    w = rank_weights(k, q)
    assert w[0] == pytest.approx(1 / (q * k * math.sqrt(2 * math.pi)))
    assert w[5] / w[0] == pytest.approx(math.exp(-25 / (2 * q * q * k * k)))


# -- geodesic cost-to-go (planner.geodesic) ------------------------------------------------------


def _wall_space() -> FreeSpace:
    wall = [[(4000, 0), (6000, 0), (6000, 8000), (4000, 8000)]]
    field = ObstacleField.build(wall, grow_m=250, width_m=10000, height_m=10000)
    return FreeSpace.build(field, clearance_m=250.0, resolution_m=100.0)


def test_lattice_free_distance_is_the_shortest_16_neighbour_path_without_obstacles() -> None:
    fs = FreeSpace.build(ObstacleField.build([], 250, 3000, 2000), 0.0, 100.0)
    src = fs.node_of(np.array([[1250.0, 850.0]]))
    dist = dijkstra(fs.graph, directed=False, indices=src)[0]
    ny, nx = fs.shape
    r, c = np.divmod(np.arange(ny * nx), nx)
    sr, sc = divmod(int(src[0]), nx)
    lattice = lattice_free_distance(r - sr, c - sc) * 100.0
    assert np.allclose(dist, lattice, atol=1e-9)
    straight = np.hypot(r - sr, c - sc) * 100.0
    assert np.all(lattice >= straight - 1e-9) and np.all(lattice <= 1.028 * straight + 1e-9)


def test_geodesic_detour_round_a_wall_matches_the_tangent_path_and_is_zero_in_the_open() -> None:
    fs = _wall_space()
    q = np.array([8000.0, 2000.0])
    g = GeodesicField.build(fs, q[None], np.array([1.0]))
    p = np.array([2000.0, 2000.0])
    # free space ends 500 m (Rs + d sin 30) from the wall: tangent to the rounded corner, over the top, down
    corner, radius = np.array([4000.0, 8000.0]), 500.0
    v = p - corner
    tangent = math.sqrt(float(v @ v) - radius**2)
    touch = math.atan2(v[1], v[0]) - math.acos(radius / math.hypot(*v)) + 2 * math.pi  # left side, ~166 deg
    arc = radius * (touch - math.pi / 2)
    geodesic = 2 * (tangent + arc) + 2000.0
    detour = float(g.detour_m(p[None])[0])
    # the 16-neighbour lattice is up to 2.7 % longer than the straight legs, the raster 100 m coarse
    assert detour == pytest.approx(geodesic - 6000.0, abs=0.04 * geodesic)
    assert float(g.detour_m(np.array([[7000.0, 5000.0]]))[0]) == 0.0  # straight view of q
    assert float(g.detour_to_m(0, p)) == pytest.approx(detour)


def test_sources_with_a_free_view_of_the_reach_disk_are_skipped_without_changing_detours() -> None:
    fs = _wall_space()
    pts = np.array([[8000.0, 2000.0], [9000.0, 9000.0], [2000.0, 9500.0]])
    w = np.array([0.5, 0.3, 0.2])
    centre, radius = np.array([8800.0, 4000.0]), 1000.0
    full = GeodesicField.build(fs, pts, w)
    near = GeodesicField.build(fs, pts, w, reach=(centre, radius))
    for j in (0, 1):  # same side of the wall as the disk: no Dijkstra, no detour
        assert np.all(near.predecessors[j] < 0) and np.all(near.detour_each_m[j] == 0)
    assert np.array_equal(near.detour_each_m[2], full.detour_each_m[2])  # behind the wall: searched
    rng = np.random.default_rng(0)
    ang, rad = rng.uniform(-math.pi, math.pi, 200), radius * np.sqrt(rng.uniform(0, 1, 200))
    q = centre + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    assert np.allclose(near.detour_m(q), full.detour_m(q))


def test_geodesic_path_runs_through_free_space_round_the_wall_and_is_taut() -> None:
    fs = _wall_space()
    g = GeodesicField.build(fs, np.array([[8000.0, 2000.0]]), np.array([1.0]))
    start = np.array([2000.0, 2000.0])
    poly = g.path_m(0, start, 20000.0)
    assert np.array_equal(poly[0], start)
    assert fs.line_of_sight(poly[:-1], poly[1:]).all()
    assert poly[:, 1].max() > 8000.0  # over the wall's end
    length = float(np.hypot(*np.diff(poly, axis=0).T).sum())
    assert length <= 6000.0 + float(g.detour_m(start[None])[0]) + 200.0
    p, h = point_along(poly, np.array([1000.0]))
    assert math.hypot(*(p[0] - start)) == pytest.approx(1000.0, abs=1.0)
    assert 1.0 < h[0] < math.pi / 2  # first leg heads north-east, towards the wall's end


def test_weighted_kmeans_centres_are_the_weighted_means_of_their_cells() -> None:
    rng = np.random.default_rng(4)
    xy = np.concatenate([rng.normal(0, 100, (50, 2)), rng.normal(5000, 100, (30, 2))])
    w = rng.uniform(0.1, 1.0, 80)
    c, m, lab = weighted_kmeans(xy, w, 4)
    assert m.sum() == pytest.approx(w.sum())
    for j in range(c.shape[0]):
        sel = lab == j
        assert np.allclose(c[j], (xy[sel] * w[sel, None]).sum(0) / w[sel].sum())
    c2, m2, lab2 = weighted_kmeans(xy, w, 4)
    assert np.array_equal(c, c2) and np.array_equal(lab, lab2)  # deterministic


def _problem_at(name: str, pose: tuple[float, float, float], psi_deg: float = 30.0) -> SegmentProblem:
    sc = load_scenario(ROOT / f"scenarios/{name}.json")
    ctx = MissionContext.from_scenario(sc)
    lead = np.array(pose)
    fol = initial_follower_state(lead, ctx.follower, math.radians(psi_deg), ctx.speed_m_s)
    return SegmentProblem(ctx, FleetState(0.0, lead, fol, psi_deg), BeliefGrid.from_scenario(sc))


def _tail_at(pb: SegmentProblem, poses: list[tuple[float, float, float]]) -> np.ndarray:
    tr = pb.simulate(pb.random(len(poses), np.random.default_rng(0)))
    lead = np.repeat(np.array(poses)[:, None, :], tr.leader.shape[1], axis=1)
    tr = replace(tr, leader=lead)
    return pb.cost_to_go(tr, np.zeros(len(poses)))


def test_tail_without_obstacles_is_the_straight_mean_distance_to_the_mass_with_the_former_tail() -> None:
    pb = _problem_at("scenario-1", (2000.0, 2000.0, 0.8))
    pb = SegmentProblem(replace(pb.ctx, cost_to_go_length_m=math.inf), pb.state, pb.belief)
    assert pb.ctx.free_space is None and pb.geodesic is None
    poses = [(2000.0, 2000.0, 0.0), (7000.0, 7000.0, 2.0), (15000.0, 3000.0, -1.0)]
    cells = pb.belief.cells()
    ny, nx = cells.shape
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * 500.0, (np.arange(ny) + 0.5) * 500.0)
    for (x, y, _), t in zip(poses, _tail_at(pb, poses), strict=True):
        mean_d = (np.hypot(gx - x, gy - y) * cells).sum() / cells.sum()
        assert t == pytest.approx(pb.belief.mass * mean_d / pb.ctx.speed_m_s, rel=1e-6)


def test_tail_without_obstacles_is_the_softmin_distance_to_the_mass() -> None:
    pb = _problem_at("scenario-1", (2000.0, 2000.0, 0.8))
    poses = [(2000.0, 2000.0, 0.0), (7000.0, 7000.0, 2.0), (15000.0, 3000.0, -1.0)]
    cells = pb.belief.cells()
    ny, nx = cells.shape
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * 500.0, (np.arange(ny) + 0.5) * 500.0)
    keep = cells > cells.max() * 1e-9
    mean0 = (np.hypot(gx - 2000.0, gy - 2000.0) * cells).sum() / cells.sum()
    length = max(min(pb.ctx.cost_to_go_length_m, 0.5 * mean0), pb.ctx.rmin_m)
    assert pb.potential_length_m == pytest.approx(length, rel=1e-9)
    for (x, y, _), t in zip(poses, _tail_at(pb, poses), strict=True):
        d, b = np.hypot(gx - x, gy - y)[keep], cells[keep]
        soft = -length * np.log((b * np.exp(-d / length)).sum() / b.sum())
        assert t == pytest.approx(pb.belief.mass * soft / pb.ctx.speed_m_s, rel=1e-6)


def test_tail_prefers_an_end_pose_lined_up_with_the_corridor() -> None:
    pb = _problem_at("scenario-2", (5000.0, 10000.0, 0.0))
    lined_up, into_wall, off_centre, turned_away = _tail_at(pb, [
        (8200.0, 10000.0, 0.0), (8200.0, 10000.0, math.pi / 2), (8200.0, 10400.0, 0.0),
        (8200.0, 10000.0, -0.5),
    ])
    assert lined_up < min(into_wall, off_centre, turned_away)
    assert off_centre - lined_up > 3.0  # seconds: the pull onto the centre line is not negligible


def test_free_space_of_the_narrowest_formation_keeps_only_the_corridor_middle() -> None:
    pb = _problem_at("scenario-2", (5000.0, 10000.0, 0.0))
    fs = pb.ctx.free_space
    assert fs is not None and fs.clearance_m == pytest.approx(250.0)  # d sin(30 deg)
    on_line = np.array([[x, 10000.0] for x in range(8000, 12001, 500)], dtype=float)
    assert fs.is_free(on_line).all()
    assert not fs.is_free(np.array([[10000.0, 10200.0], [10000.0, 9800.0]])).any()


def test_weight_zero_is_the_papers_eq9_exactly() -> None:
    pb = _problem_at("scenario-2", (5000.0, 10000.0, 0.0))
    pb0 = SegmentProblem(replace(pb.ctx, cost_to_go_weight=0.0), pb.state, pb.belief)
    x = pb0.random(40, np.random.default_rng(3))
    ev = pb0.evaluate(x, complete=True)
    assert np.array_equal(ev.J, ev.ET + ev.CB)
    assert np.array_equal(ev.feasible, pb.evaluate(x).feasible)


def test_free_space_reuses_dijkstra_trees_and_pickles_without_them() -> None:
    import pickle

    pb = _problem_at("scenario-2", (5000.0, 10000.0, 0.0))
    fs = pb.ctx.free_space
    assert fs is not None
    nodes = fs.node_of(np.array([[15000.0, 10000.0], [15000.0, 4000.0]]))
    d1, p1 = fs.shortest_from(nodes)
    d2, p2 = fs.shortest_from(nodes[::-1])
    assert np.array_equal(d1[::-1], d2) and np.array_equal(p1[::-1], p2)
    assert np.isfinite(d1[:, nodes]).all() and (d1[np.arange(2), nodes] == 0).all()
    clone = pickle.loads(pickle.dumps(fs))
    assert len(clone._trees) == 0 and len(fs._trees) >= 2
    assert np.array_equal(clone.shortest_from(nodes)[0], d1)
