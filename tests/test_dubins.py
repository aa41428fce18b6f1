"""Tests for :mod:`planner.dubins`.

The reference used here is written independently of the module, in plain Python
(``math`` only, one path at a time): circle centres and tangent lines from elementary
geometry (``asin`` for the tangent angle, both middle circles for CCC words), and
every candidate is checked by integrating its pieces before it may count.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.dubins import (
    WORDS,
    DubinsPaths,
    DubinsSamples,
    pose_at,
    sample,
    shortest_paths,
    wrap_angle_rad,
)
from planner.dubins_numba import shortest_paths_numba

Solver = Callable[..., DubinsPaths]
SOLVERS = pytest.mark.parametrize("solve", [shortest_paths, shortest_paths_numba], ids=["numpy", "numba"])

TWO_PI = 2.0 * math.pi
Pose = tuple[float, float, float]

# --------------------------------------------------------------------------------------
# Plain-Python reference
# --------------------------------------------------------------------------------------

_DIR = {"L": 1.0, "R": -1.0}


def _centre(pose: Pose, turn: float, r: float) -> tuple[float, float]:
    """Centre of the turning circle (turn=+1 left, -1 right) of a pose."""
    x, y, h = pose
    return x - turn * r * math.sin(h), y + turn * r * math.cos(h)


def _turn_angle(h_from: float, h_to: float, turn: float) -> float:
    """Angle swept turning in direction ``turn`` from heading h_from to h_to, in [0, 2pi)."""
    a = math.fmod(turn * (h_to - h_from), TWO_PI)
    if a < 0.0:
        a += TWO_PI
    if a > TWO_PI - 1e-10 or a < 1e-10:
        a = 0.0
    return a


def _heading_on_circle(point: tuple[float, float], centre: tuple[float, float], turn: float) -> float:
    """Heading of a vehicle at ``point`` circling ``centre`` in direction ``turn``."""
    ux = turn * (point[0] - centre[0])
    uy = turn * (point[1] - centre[1])
    # point = centre + turn*r*(sin h, -cos h)
    return math.atan2(ux, -uy)


def ref_advance(pose: Pose, piece: str, length: float, r: float) -> Pose:
    """Closed-form motion along one piece (centre-based, independent of the module)."""
    x, y, h = pose
    if piece == "S":
        return x + length * math.cos(h), y + length * math.sin(h), h
    turn = _DIR[piece]
    cx, cy = _centre(pose, turn, r)
    h2 = h + turn * length / r
    return cx + turn * r * math.sin(h2), cy - turn * r * math.cos(h2), h2


def ref_pose_at(start: Pose, word: str, lengths: tuple[float, float, float], r: float, s: float) -> Pose:
    pose = start
    for piece, length in zip(word, lengths, strict=True):
        if s <= length:
            return ref_advance(pose, piece, s, r)
        pose = ref_advance(pose, piece, length, r)
        s -= length
    return pose


def ref_end(start: Pose, word: str, lengths: tuple[float, float, float], r: float) -> Pose:
    return ref_pose_at(start, word, lengths, r, sum(lengths))


def _pose_close(a: Pose, b: Pose, tol_m: float) -> bool:
    dh = abs(float(wrap_angle_rad(a[2] - b[2])))
    return math.hypot(a[0] - b[0], a[1] - b[1]) <= tol_m and dh <= 1e-6


def ref_candidates(start: Pose, goal: Pose, r: float) -> list[tuple[str, tuple[float, float, float]]]:
    """All geometric candidates of the six words (both middle circles for CCC)."""
    out: list[tuple[str, tuple[float, float, float]]] = []
    h0, h1 = start[2], goal[2]
    for word in WORDS:
        d1, d3 = _DIR[word[0]], _DIR[word[2]]
        c1 = _centre(start, d1, r)
        c3 = _centre(goal, d3, r)
        vx, vy = c3[0] - c1[0], c3[1] - c1[1]
        dist = math.hypot(vx, vy)
        if word[1] == "S":
            if dist < 1e-12 * r and d1 == d3:
                out.append((word, (r * _turn_angle(h0, h1, d1), 0.0, 0.0)))
                continue
            if dist == 0.0:
                continue
            k = -r * (d3 - d1) / dist
            if abs(k) > 1.0 + 1e-12:
                continue
            psi = math.atan2(vy, vx)
            phi = psi + math.asin(max(-1.0, min(1.0, k)))
            straight = math.sqrt(max(dist * dist - (r * (d3 - d1)) ** 2, 0.0))
            out.append(
                (word, (r * _turn_angle(h0, phi, d1), straight, r * _turn_angle(phi, h1, d3)))
            )
        else:
            if dist > 4.0 * r * (1.0 + 1e-12) or dist == 0.0:
                continue
            half = 0.5 * dist
            off = math.sqrt(max(4.0 * r * r - half * half, 0.0))
            mx, my = c1[0] + 0.5 * vx, c1[1] + 0.5 * vy
            nx, ny = -vy / dist, vx / dist
            for sign in (1.0, -1.0):
                c2 = (mx + sign * off * nx, my + sign * off * ny)
                t12 = (0.5 * (c1[0] + c2[0]), 0.5 * (c1[1] + c2[1]))
                t23 = (0.5 * (c2[0] + c3[0]), 0.5 * (c2[1] + c3[1]))
                ha = _heading_on_circle(t12, c1, d1)
                hb = _heading_on_circle(t23, c2, -d1)
                out.append(
                    (
                        word,
                        (
                            r * _turn_angle(h0, ha, d1),
                            r * _turn_angle(ha, hb, -d1),
                            r * _turn_angle(hb, h1, d3),
                        ),
                    )
                )
    return out


def ref_shortest_length(start: Pose, goal: Pose, r: float) -> float:
    best = math.inf
    for word, lengths in ref_candidates(start, goal, r):
        if _pose_close(ref_end(start, word, lengths, r), goal, 1e-7 * r + 1e-9):
            best = min(best, sum(lengths))
    return best


# --------------------------------------------------------------------------------------
# Helpers and strategies
# --------------------------------------------------------------------------------------


def _one(paths: DubinsPaths, i: int = 0) -> tuple[Pose, Pose, float, str, tuple[float, float, float]]:
    s = paths.start[i]
    g = paths.goal[i]
    lengths = paths.lengths_m[i]
    return (
        (float(s[0]), float(s[1]), float(s[2])),
        (float(g[0]), float(g[1]), float(g[2])),
        float(paths.radius_m[i]),
        WORDS[int(paths.word[i])],
        (float(lengths[0]), float(lengths[1]), float(lengths[2])),
    )


def _assert_heading_equal(a: float, b: float, tol: float = 1e-9) -> None:
    assert abs(float(wrap_angle_rad(a - b))) <= tol


coord = st.floats(-1000.0, 1000.0, allow_nan=False)
heading = st.floats(-4.0 * math.pi, 4.0 * math.pi, allow_nan=False)
radius = st.floats(0.5, 200.0, allow_nan=False)
# Goal offsets in units of R and heading changes: either exactly zero or at least 1e-6
# away from it.  Within ~1e-9 R of a degenerate configuration the module deliberately
# snaps (a piece under 1e-9 R is 0, an angle within 1e-9 of 2*pi is 0), so there the
# true optimum (often a full loop) and the snapped answer legitimately differ; those
# cases have their own example tests below.
offset = st.one_of(
    st.just(0.0),
    st.floats(1e-6, 6.0),
    st.floats(-6.0, -1e-6),
    st.sampled_from([1.0, 2.0, -2.0, 4.0, -4.0]),
)
turn = st.one_of(
    st.sampled_from([0.0, math.pi, -math.pi, TWO_PI, -TWO_PI, math.pi / 2]),
    st.floats(-4.0 * math.pi, 4.0 * math.pi).filter(
        lambda a: min(a % TWO_PI, TWO_PI - a % TWO_PI) >= 1e-6
    ),
)


@st.composite
def pairs(draw: st.DrawFn) -> tuple[Pose, Pose, float]:
    r = draw(radius)
    start = (draw(coord), draw(coord), draw(heading))
    goal = (start[0] + r * draw(offset), start[1] + r * draw(offset), start[2] + draw(turn))
    return start, goal, r


PROP = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------------------------------
# Textbook and degenerate cases
# --------------------------------------------------------------------------------------


@SOLVERS
@pytest.mark.parametrize("r", [1.0, 7.5, 120.0])
def test_goal_straight_ahead_same_heading_is_pure_straight_of_distance(solve: Solver, r: float) -> None:
    p = solve([0.0, 0.0, 0.0], [4.0 * r, 0.0, 0.0], r)
    assert p.lengths_m[0].tolist() == [0.0, 4.0 * r, 0.0]
    assert p.total_length_m[0] == 4.0 * r


@SOLVERS
def test_goal_straight_ahead_along_oblique_heading_is_pure_straight(solve: Solver) -> None:
    h = 1.234
    r = 30.0
    p = solve([10.0, -5.0, h], [10.0 + 500.0 * math.cos(h), -5.0 + 500.0 * math.sin(h), h], r)
    assert p.lengths_m[0, 0] == 0.0 and p.lengths_m[0, 2] == 0.0
    assert p.lengths_m[0, 1] == pytest.approx(500.0, abs=1e-9)


@SOLVERS
@pytest.mark.parametrize("r", [1.0, 25.0])
def test_half_circle_left_to_reversed_heading_is_lsl_of_pi_r(solve: Solver, r: float) -> None:
    p = solve([0.0, 0.0, 0.0], [0.0, 2.0 * r, math.pi], r)
    assert WORDS[int(p.word[0])] == "LSL"
    assert p.lengths_m[0, 0] == pytest.approx(math.pi * r, rel=1e-12)
    assert p.lengths_m[0, 1] == 0.0 and p.lengths_m[0, 2] == 0.0


@SOLVERS
def test_half_circle_right_to_reversed_heading_is_rsr_of_pi_r(solve: Solver) -> None:
    p = solve([0.0, 0.0, 0.0], [0.0, -20.0, math.pi], 10.0)
    assert p.total_length_m[0] == pytest.approx(10.0 * math.pi, rel=1e-12)
    # Ties between words describing the same curve are allowed (e.g. LSR with empty L, S):
    # every non-empty piece must be the right arc.
    nonempty = p.lengths_m[0] > 0.0
    assert nonempty.sum() == 1
    assert (p.curvature_per_m[0][nonempty] == -0.1).all()


@SOLVERS
def test_quarter_turn_then_straight_is_ls(solve: Solver) -> None:
    # Start (0,0,0), R = 1: quarter circle left ends at (1, 1, pi/2); then 3 m straight.
    p = solve([0.0, 0.0, 0.0], [1.0, 4.0, math.pi / 2], 1.0)
    assert WORDS[int(p.word[0])] in ("LSL", "LSR")
    assert p.lengths_m[0].tolist() == pytest.approx([math.pi / 2, 3.0, 0.0], abs=1e-9)


@SOLVERS
def test_coincident_pose_gives_zero_length_and_single_sample_equal_to_start(solve: Solver) -> None:
    start = np.array([12.0, -3.0, 2.5])
    p = solve(start, start, 15.0)
    assert p.lengths_m[0].tolist() == [0.0, 0.0, 0.0]
    assert p.total_length_m[0] == 0.0
    smp = sample(p, 1.0)
    assert smp.count.tolist() == [1]
    assert smp.pose.shape == (1, 1, 3)
    assert smp.pose[0, 0, :2].tolist() == [12.0, -3.0]
    _assert_heading_equal(float(smp.pose[0, 0, 2]), 2.5, 0.0)
    assert smp.valid.tolist() == [[True]]


@SOLVERS
def test_coincident_pose_with_unwrapped_heading_gives_zero_length(solve: Solver) -> None:
    p = solve([1.0, 2.0, 0.5], [1.0, 2.0, 0.5 + 6.0 * math.pi], 3.0)
    assert p.total_length_m[0] == 0.0


@SOLVERS
@pytest.mark.parametrize("dh", [1e-12, -1e-12, 5e-10, -5e-10, TWO_PI - 1e-12])
def test_heading_change_below_snap_tolerance_gives_zero_length_not_a_loop(solve: Solver, dh: float) -> None:
    p = solve([5.0, 6.0, 1.0], [5.0, 6.0, 1.0 + dh], 10.0)
    assert p.lengths_m[0].tolist() == [0.0, 0.0, 0.0]


@SOLVERS
@pytest.mark.parametrize("dx_r, dy_r", [(1e-13, 0.0), (0.0, 5e-10), (-3e-10, 3e-10)])
def test_goal_offset_below_snap_tolerance_gives_zero_length(solve: Solver, dx_r: float, dy_r: float) -> None:
    r = 20.0
    p = solve([0.0, 0.0, 0.3], [dx_r * r, dy_r * r, 0.3], r)
    assert p.total_length_m[0] == 0.0


@SOLVERS
def test_heading_change_just_above_snap_tolerance_needs_a_full_loop(solve: Solver) -> None:
    # 1e-6 rad to the left at the same point: the shortest path is (about) one full loop.
    p = solve([0.0, 0.0, 0.0], [0.0, 0.0, 1e-6], 1.0)
    ref = ref_shortest_length((0.0, 0.0, 0.0), (0.0, 0.0, 1e-6), 1.0)
    assert p.total_length_m[0] == pytest.approx(ref, abs=1e-9)
    assert p.total_length_m[0] > 6.0


@SOLVERS
@pytest.mark.parametrize("turn", [1.0, -1.0])
@pytest.mark.parametrize("phi", [1e-6, 0.3, 1.0, math.pi / 2, 3.0, math.pi, 3.5, 5.0, 6.2, TWO_PI - 1e-6])
def test_goal_on_start_turning_circle_gives_single_arc_without_loop(solve: Solver, turn: float, phi: float) -> None:
    r = 40.0
    x0, y0, h0 = 100.0, -50.0, 0.7
    cx, cy = x0 - turn * r * math.sin(h0), y0 + turn * r * math.cos(h0)
    h1 = h0 + turn * phi
    goal = (cx + turn * r * math.sin(h1), cy - turn * r * math.cos(h1), h1)
    p = solve([x0, y0, h0], goal, r)
    assert p.total_length_m[0] == pytest.approx(r * phi, abs=1e-7 * r)
    # Several words describe this one arc (e.g. LSL with empty S and L, LSR with empty S, R);
    # whichever is reported, exactly one piece is non-empty and it is the arc.
    lengths = p.lengths_m[0]
    assert ((lengths >= 0.0) & (lengths < TWO_PI * r)).all()
    nonempty = lengths > 0.0
    assert nonempty.sum() == 1
    assert p.curvature_per_m[0][nonempty][0] == turn / r


@SOLVERS
def test_goal_on_start_turning_circle_matches_brute_force_reference(solve: Solver) -> None:
    r = 1.0
    for phi in np.linspace(0.01, TWO_PI - 0.01, 60):
        goal = (math.sin(phi), 1.0 - math.cos(phi), float(phi))
        p = solve([0.0, 0.0, 0.0], goal, r)
        assert p.total_length_m[0] == pytest.approx(ref_shortest_length((0.0, 0.0, 0.0), goal, r), abs=1e-9)


@SOLVERS
def test_goal_one_radius_behind_with_same_heading_is_a_loop_of_two_pi_r_plus_r(solve: Solver) -> None:
    # Turn around (pi R), go back 1 R, turn around again (pi R): LSL or RSR (a tie).
    p = solve([0.0, 0.0, 0.0], [-1.0, 0.0, 0.0], 1.0)
    assert p.total_length_m[0] == pytest.approx(TWO_PI + 1.0, abs=1e-12)
    assert p.total_length_m[0] == pytest.approx(
        ref_shortest_length((0.0, 0.0, 0.0), (-1.0, 0.0, 0.0), 1.0), abs=1e-9
    )
    assert WORDS[int(p.word[0])] in ("LSL", "RSR")
    np.testing.assert_allclose(p.lengths_m[0], [math.pi, 1.0, math.pi], atol=1e-12)


@SOLVERS
def test_ccc_word_chosen_for_close_goal_with_reversed_heading(solve: Solver) -> None:
    # Start (0,0,0), goal (0, 0.5, pi), R = 1: circles overlap, so a CCC word is optimal.
    p = solve([0.0, 0.0, 0.0], [0.0, 0.5, math.pi], 1.0)
    assert WORDS[int(p.word[0])] in ("RLR", "LRL")
    assert p.lengths_m[0, 1] >= math.pi  # Dubins: middle arc of an optimal CCC exceeds pi*R
    assert p.total_length_m[0] == pytest.approx(
        ref_shortest_length((0.0, 0.0, 0.0), (0.0, 0.5, math.pi), 1.0), abs=1e-9
    )


@SOLVERS
def test_each_word_is_chosen_somewhere_in_a_random_batch(solve: Solver) -> None:
    rng = np.random.default_rng(1)
    n = 20_000
    start = np.column_stack([np.zeros(n), np.zeros(n), rng.uniform(-math.pi, math.pi, n)])
    goal = np.column_stack([rng.uniform(-4, 4, n), rng.uniform(-4, 4, n), rng.uniform(-math.pi, math.pi, n)])
    p = solve(start, goal, 1.0)
    assert set(np.unique(p.word).tolist()) == set(range(len(WORDS)))


# --------------------------------------------------------------------------------------
# Against the brute-force reference
# --------------------------------------------------------------------------------------


@SOLVERS
def test_length_equals_brute_force_reference_for_random_pairs(solve: Solver) -> None:
    rng = np.random.default_rng(20240501)
    n = 400
    r = rng.uniform(0.5, 100.0, n)
    start = np.column_stack([rng.uniform(-300, 300, n), rng.uniform(-300, 300, n), rng.uniform(-7, 7, n)])
    scale = np.where(rng.random(n) < 0.5, 1.5, 8.0)  # half of them close: CCC words appear
    goal = np.column_stack(
        [
            start[:, 0] + r * scale * rng.uniform(-1, 1, n),
            start[:, 1] + r * scale * rng.uniform(-1, 1, n),
            rng.uniform(-7, 7, n),
        ]
    )
    p = solve(start, goal, r)
    for i in range(n):
        s, g, ri, word, lengths = _one(p, i)
        ref = ref_shortest_length(s, g, ri)
        assert p.total_length_m[i] == pytest.approx(ref, abs=1e-8 * ri), (i, word)
        assert _pose_close(ref_end(s, word, lengths, ri), g, 1e-6 * ri + 1e-9), (i, word)


@SOLVERS
@PROP
@given(pairs())
def test_property_length_matches_reference_and_path_reaches_goal(solve: Solver, case: tuple[Pose, Pose, float]) -> None:
    start, goal, r = case
    p = solve(start, goal, r)
    s, g, ri, word, lengths = _one(p)
    assert p.total_length_m[0] == pytest.approx(ref_shortest_length(s, g, ri), abs=1e-7 * r)
    assert _pose_close(ref_end(s, word, lengths, ri), g, 1e-6 * r + 1e-9)


@SOLVERS
@PROP
@given(pairs())
def test_property_lengths_are_well_formed_and_at_least_the_straight_line(solve: Solver,
    case: tuple[Pose, Pose, float],
) -> None:
    start, goal, r = case
    p = solve(start, goal, r)
    lengths = p.lengths_m[0]
    assert (lengths >= 0.0).all()
    assert lengths[0] < TWO_PI * r and lengths[2] < TWO_PI * r
    if WORDS[int(p.word[0])][1] != "S":
        assert lengths[1] < TWO_PI * r
    assert not ((lengths > 0.0) & (lengths < 1e-9 * r)).any()
    chord = math.hypot(goal[0] - start[0], goal[1] - start[1])
    # Pieces under 1e-9 R are snapped to 0, so a goal within ~1e-9 R counts as reached.
    assert p.total_length_m[0] >= chord - 2e-9 * r - 1e-12 * chord


@SOLVERS
@PROP
@given(pairs(), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-math.pi, math.pi))
def test_property_length_is_invariant_to_rigid_motion(solve: Solver,
    case: tuple[Pose, Pose, float], tx: float, ty: float, rot: float
) -> None:
    start, goal, r = case
    c, s = math.cos(rot), math.sin(rot)

    def move(pose: Pose) -> Pose:
        return (c * pose[0] - s * pose[1] + tx, s * pose[0] + c * pose[1] + ty, pose[2] + rot)

    a = solve(start, goal, r).total_length_m[0]
    b = solve(move(start), move(goal), r).total_length_m[0]
    # Near-ties between words may flip, but the optimal length itself is continuous.
    assert b == pytest.approx(a, abs=1e-6 * r)


# --------------------------------------------------------------------------------------
# Sampling and pose_at
# --------------------------------------------------------------------------------------


@SOLVERS
@PROP
@given(pairs(), st.floats(0.05, 3.0))
def test_property_sampled_path_ends_exactly_at_goal_and_is_curvature_bounded(solve: Solver,
    case: tuple[Pose, Pose, float], step_frac: float
) -> None:
    start, goal, r = case
    step = step_frac * r
    p = solve(start, goal, r)
    smp = sample(p, step)
    c = int(smp.count[0])
    assert smp.valid[0].sum() == c and smp.valid[0, :c].all()
    pose = smp.pose[0, :c]
    s_m = smp.arclength_m[0, :c]
    # Ends at the goal (heading wrapped-equal) and starts at the start.
    assert math.hypot(pose[-1, 0] - goal[0], pose[-1, 1] - goal[1]) <= 1e-6 * r + 1e-9
    _assert_heading_equal(float(pose[-1, 2]), goal[2])
    # (For a zero-length path the single sample is the goal, equal to the start within 1e-9 R.)
    assert math.hypot(pose[0, 0] - start[0], pose[0, 1] - start[1]) <= 1e-6 * r + 1e-9
    _assert_heading_equal(float(pose[0, 2]), start[2], 1e-8)
    # Headings are wrapped.
    assert ((smp.pose[..., 2] > -math.pi) & (smp.pose[..., 2] <= math.pi)).all()
    # Arclengths: 0, step, 2 step, ..., total; last interval in (0, step].
    total = float(p.total_length_m[0])
    assert s_m[0] == 0.0 and s_m[-1] == total
    if c > 1:
        np.testing.assert_allclose(s_m[:-1], step * np.arange(c - 1), rtol=0, atol=1e-9 * (1 + total))
        last = s_m[-1] - s_m[-2]
        assert 0.0 < last <= step * (1 + 1e-9)
    # Curvature bound between consecutive samples.
    ds = np.diff(s_m)
    dh = np.abs(wrap_angle_rad(np.diff(pose[:, 2])))
    assert (dh <= np.minimum(ds / r, math.pi) + 1e-9).all()
    dist = np.hypot(np.diff(pose[:, 0]), np.diff(pose[:, 1]))
    tol = 1e-6 * r + 1e-9
    assert (dist <= ds + tol).all()
    chord_min = 2.0 * r * np.sin(np.minimum(ds / (2.0 * r), math.pi / 2))  # tightest turn
    small = ds <= math.pi * r
    assert (dist[small] >= chord_min[small] - tol).all()
    assert np.isin(np.round(smp.curvature_per_m[0] * r, 12), [-1.0, 0.0, 1.0]).all()


@SOLVERS
@PROP
@given(pairs(), st.floats(0.1, 2.0))
def test_property_samples_agree_with_independent_piecewise_integration(solve: Solver,
    case: tuple[Pose, Pose, float], step_frac: float
) -> None:
    start, goal, r = case
    p = solve(start, goal, r)
    smp = sample(p, step_frac * r)
    s0, g0, ri, word, lengths = _one(p)
    bounds = np.cumsum(lengths)
    for j in range(int(smp.count[0])):
        sj = float(smp.arclength_m[0, j])
        ref = ref_pose_at(s0, word, lengths, ri, sj)
        got = smp.pose[0, j]
        assert math.hypot(got[0] - ref[0], got[1] - ref[1]) <= 1e-6 * r + 1e-9
        _assert_heading_equal(float(got[2]), ref[2], 1e-8)
        # Curvature: the piece containing sj (skip samples on a piece boundary).
        if np.min(np.abs(bounds - sj)) > 1e-9 * r:
            piece = int(np.searchsorted(bounds, sj, side="right"))
            piece = min(piece, 2)
            expect = {"L": 1.0 / ri, "R": -1.0 / ri, "S": 0.0}[word[piece]]
            assert smp.curvature_per_m[0, j] == pytest.approx(expect, rel=1e-12)


@SOLVERS
def test_sample_positions_match_numerical_integration_of_sampled_curvature(solve: Solver) -> None:
    rng = np.random.default_rng(7)
    n = 30
    start = np.column_stack([rng.uniform(-50, 50, n), rng.uniform(-50, 50, n), rng.uniform(-4, 4, n)])
    goal = np.column_stack([rng.uniform(-50, 50, n), rng.uniform(-50, 50, n), rng.uniform(-4, 4, n)])
    r = rng.uniform(5.0, 20.0, n)
    p = solve(start, goal, r)
    fine = 2000
    s_grid = np.linspace(0.0, 1.0, fine + 1)[None, :] * p.total_length_m[:, None]
    poses = pose_at(p, s_grid)
    # Midpoint-rule integration of x' = cos h, y' = sin h with the headings from pose_at.
    for i in range(n):
        h = np.unwrap(poses[i, :, 2])
        ds = np.diff(s_grid[i])
        hm = 0.5 * (h[:-1] + h[1:])
        x = start[i, 0] + np.concatenate([[0.0], np.cumsum(ds * np.cos(hm))])
        y = start[i, 1] + np.concatenate([[0.0], np.cumsum(ds * np.sin(hm))])
        err = np.hypot(x - poses[i, :, 0], y - poses[i, :, 1]).max()
        assert err <= 1e-4 * p.total_length_m[i] + 1e-9
        assert math.hypot(x[-1] - goal[i, 0], y[-1] - goal[i, 1]) <= 1e-4 * p.total_length_m[i] + 1e-9
        # Heading rate never exceeds 1/R.
        assert (np.abs(np.diff(h)) <= ds / r[i] + 1e-9).all()


@SOLVERS
def test_sample_total_multiple_of_step_has_no_duplicate_end(solve: Solver) -> None:
    p = solve([0.0, 0.0, 0.0], [30.0, 0.0, 0.0], 10.0)
    smp = sample(p, 10.0)
    assert smp.count.tolist() == [4]
    assert smp.arclength_m[0].tolist() == [0.0, 10.0, 20.0, 30.0]
    np.testing.assert_allclose(smp.pose[0, :, 0], [0.0, 10.0, 20.0, 30.0], atol=1e-12)


@SOLVERS
def test_sample_total_not_multiple_of_step_has_short_last_interval(solve: Solver) -> None:
    p = solve([0.0, 0.0, 0.0], [25.0, 0.0, 0.0], 10.0)
    smp = sample(p, 10.0)
    assert smp.arclength_m[0].tolist() == [0.0, 10.0, 20.0, 25.0]
    assert smp.pose[0, -1].tolist() == [25.0, 0.0, 0.0]
    assert (smp.curvature_per_m[0] == 0.0).all()


@SOLVERS
def test_sample_pads_with_invalid_entries_repeating_end_pose(solve: Solver) -> None:
    start = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.0, 5.0, 1.0]])
    goal = np.array([[10.0, 0.0, 0.0], [0.0, 20.0, math.pi], [5.0, 5.0, 1.0]])
    p = solve(start, goal, 10.0)
    smp = sample(p, 4.0)
    assert isinstance(smp, DubinsSamples)
    m = smp.pose.shape[1]
    assert smp.pose.shape == (3, m, 3) and smp.arclength_m.shape == (3, m)
    assert smp.count.tolist() == [4, int(math.ceil(10 * math.pi / 4)) + 1, 1]
    assert m == int(smp.count.max())
    for i in range(3):
        c = int(smp.count[i])
        assert smp.valid[i].tolist() == [True] * c + [False] * (m - c)
        end = smp.pose[i, c - 1]
        assert (smp.pose[i, c:] == end).all()
        assert (smp.arclength_m[i, c:] == p.total_length_m[i]).all()
        assert (smp.curvature_per_m[i, c:] == smp.curvature_per_m[i, c - 1]).all()
    # The half circle: every sample is on the left arc.
    np.testing.assert_allclose(smp.curvature_per_m[1], 0.1, rtol=1e-15)


@SOLVERS
def test_sample_with_max_samples_pads_to_that_width_and_rejects_too_small(solve: Solver) -> None:
    p = solve([0.0, 0.0, 0.0], [25.0, 0.0, 0.0], 10.0)
    smp = sample(p, 10.0, max_samples=7)
    assert smp.pose.shape == (1, 7, 3)
    assert smp.count.tolist() == [4]
    assert smp.valid[0].tolist() == [True] * 4 + [False] * 3
    with pytest.raises(ValueError, match="max_samples"):
        sample(p, 10.0, max_samples=3)
    with pytest.raises(ValueError, match="max_samples"):
        sample(p, 10.0, max_samples=0)


@SOLVERS
@pytest.mark.parametrize("step", [0.0, -1.0, float("nan"), float("inf")])
def test_sample_rejects_bad_step_naming_step_m(solve: Solver, step: float) -> None:
    p = solve([0.0, 0.0, 0.0], [25.0, 0.0, 0.0], 10.0)
    with pytest.raises(ValueError, match="step_m"):
        sample(p, step)


@SOLVERS
def test_sample_curvature_of_lsl_with_straight_reports_each_piece(solve: Solver) -> None:
    # R = 1: quarter left (pi/2), 3 m straight; sample on a fine grid.
    p = solve([0.0, 0.0, 0.0], [1.0, 4.0, math.pi / 2], 1.0)
    smp = sample(p, 0.25)
    s_m = smp.arclength_m[0, : smp.count[0]]
    k = smp.curvature_per_m[0, : smp.count[0]]
    assert (k[s_m < math.pi / 2 - 1e-9] == 1.0).all()
    assert (k[s_m > math.pi / 2 + 1e-9] == 0.0).all()
    assert k[-1] == 0.0  # end belongs to the last non-empty piece


@SOLVERS
def test_pose_at_clamps_to_path_and_accepts_shared_arclengths(solve: Solver) -> None:
    p = solve([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [[0.0, 20.0, math.pi], [30.0, 0.0, 0.0]], 10.0)
    got = pose_at(p, [-5.0, 0.0, 5.0 * math.pi, 1e9])
    assert got.shape == (2, 4, 3)
    np.testing.assert_allclose(got[0, 0], [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(got[0, 2], [10.0, 10.0, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(got[0, 3], [0.0, 20.0, math.pi], atol=1e-12)
    np.testing.assert_allclose(got[1, 2], [5.0 * math.pi, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(got[1, 3], [30.0, 0.0, 0.0], atol=1e-12)


@SOLVERS
@PROP
@given(pairs())
def test_property_pose_at_total_length_is_goal(solve: Solver, case: tuple[Pose, Pose, float]) -> None:
    start, goal, r = case
    p = solve(start, goal, r)
    end = pose_at(p, p.total_length_m[:, None])[0, 0]
    assert math.hypot(end[0] - goal[0], end[1] - goal[1]) <= 1e-6 * r + 1e-9
    _assert_heading_equal(float(end[2]), goal[2], 1e-8)


@SOLVERS
def test_pose_at_rejects_bad_arclengths_naming_s_m(solve: Solver) -> None:
    p = solve([0.0, 0.0, 0.0], [25.0, 0.0, 0.0], 10.0)
    with pytest.raises(ValueError, match="s_m"):
        pose_at(p, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="s_m"):
        pose_at(p, [[0.0, float("nan")]])
    with pytest.raises(ValueError, match="s_m"):
        pose_at(p, np.zeros((1, 2, 3)))


# --------------------------------------------------------------------------------------
# Batching, broadcasting, per-path radius
# --------------------------------------------------------------------------------------


@SOLVERS
def test_batched_result_equals_each_pair_computed_alone(solve: Solver) -> None:
    rng = np.random.default_rng(99)
    n = 300
    r = rng.uniform(1.0, 50.0, n)
    start = np.column_stack([rng.uniform(-100, 100, n), rng.uniform(-100, 100, n), rng.uniform(-7, 7, n)])
    goal = np.column_stack([rng.uniform(-100, 100, n), rng.uniform(-100, 100, n), rng.uniform(-7, 7, n)])
    goal[::10] = start[::10]  # some coincident pairs
    p = solve(start, goal, r)
    smp = sample(p, 3.0)
    for i in range(n):
        q = solve(start[i], goal[i], r[i])
        assert len(q) == 1
        assert q.word[0] == p.word[i]
        np.testing.assert_array_equal(q.lengths_m[0], p.lengths_m[i])
        one = sample(q, 3.0)
        c = int(one.count[0])
        assert c == smp.count[i]
        np.testing.assert_allclose(one.pose[0, :c], smp.pose[i, :c], rtol=1e-12, atol=1e-9)


def test_batch_larger_than_internal_block_matches_small_batches() -> None:
    rng = np.random.default_rng(5)
    n = 40_000
    start = np.column_stack([rng.uniform(-9, 9, n), rng.uniform(-9, 9, n), rng.uniform(-4, 4, n)])
    goal = np.column_stack([rng.uniform(-9, 9, n), rng.uniform(-9, 9, n), rng.uniform(-4, 4, n)])
    r = rng.uniform(0.5, 3.0, n)
    whole = shortest_paths(start, goal, r)
    parts = [shortest_paths(start[i : i + 777], goal[i : i + 777], r[i : i + 777]) for i in range(0, n, 777)]
    np.testing.assert_array_equal(whole.word, np.concatenate([q.word for q in parts]))
    np.testing.assert_allclose(whole.lengths_m, np.concatenate([q.lengths_m for q in parts]), rtol=1e-13)


@SOLVERS
def test_single_start_broadcasts_against_many_goals_and_radii(solve: Solver) -> None:
    goals = np.array([[40.0, 0.0, 0.0], [0.0, 20.0, math.pi], [0.0, -20.0, math.pi]])
    p = solve([0.0, 0.0, 0.0], goals, np.array([10.0, 10.0, 10.0]))
    assert len(p) == 3 and p.start.shape == (3, 3) and p.radius_m.shape == (3,)
    np.testing.assert_allclose(p.total_length_m, [40.0, 10 * math.pi, 10 * math.pi], rtol=1e-12)


@SOLVERS
def test_radius_can_differ_per_path_and_length_scales_with_radius(solve: Solver) -> None:
    rng = np.random.default_rng(3)
    n = 200
    start = np.column_stack([np.zeros(n), np.zeros(n), rng.uniform(-4, 4, n)])
    goal_unit = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(-4, 4, n)])
    r = rng.uniform(1.0, 100.0, n)
    goal = goal_unit * np.column_stack([r, r, np.ones(n)])
    p = solve(start, goal, r)
    unit = solve(start, goal_unit, 1.0)
    np.testing.assert_allclose(p.total_length_m, unit.total_length_m * r, rtol=1e-9)
    assert np.array_equal(p.radius_m, r)


@SOLVERS
def test_results_are_frozen_and_read_only(solve: Solver) -> None:
    p = solve([0.0, 0.0, 0.0], [25.0, 0.0, 0.0], 10.0)
    with pytest.raises(AttributeError):
        p.word = np.zeros(1, dtype=np.int64)  # type: ignore[misc]
    with pytest.raises(ValueError):
        p.lengths_m[0, 0] = 1.0


@SOLVERS
def test_empty_batch_gives_empty_results(solve: Solver) -> None:
    p = solve(np.zeros((0, 3)), np.zeros((0, 3)), 1.0)
    assert len(p) == 0 and p.total_length_m.shape == (0,)
    smp = sample(p, 1.0)
    assert smp.count.shape == (0,) and smp.pose.shape[0] == 0


# --------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------


@SOLVERS
@pytest.mark.parametrize("bad_r", [0.0, -1.0, np.array([1.0, 0.0]), float("nan"), float("inf")])
def test_non_positive_or_non_finite_radius_raises_naming_radius_m(solve: Solver, bad_r: object) -> None:
    start = np.zeros((2, 3))
    goal = np.ones((2, 3))
    with pytest.raises(ValueError, match="radius_m"):
        solve(start, goal, bad_r)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", ["start", "goal"])
@pytest.mark.parametrize(
    "bad",
    [np.zeros(2), np.zeros((2, 2)), np.zeros((2, 3, 1)), np.array([0.0, float("nan"), 0.0]), "abc"],
)
@SOLVERS
def test_bad_pose_input_raises_naming_the_argument(solve: Solver, name: str, bad: object) -> None:
    ok = np.zeros(3)
    args = {"start": ok, "goal": ok, "radius_m": 1.0}
    args[name] = bad
    with pytest.raises(ValueError, match=name):
        solve(**args)  # type: ignore[arg-type]


@SOLVERS
def test_mismatched_batch_sizes_raise(solve: Solver) -> None:
    with pytest.raises(ValueError, match="number of pairs"):
        solve(np.zeros((2, 3)), np.zeros((3, 3)), 1.0)
    with pytest.raises(ValueError, match="radius_m"):
        solve(np.zeros((2, 3)), np.zeros((2, 3)), np.ones(3))
    with pytest.raises(ValueError, match="radius_m"):
        solve(np.zeros((2, 3)), np.zeros((2, 3)), np.ones((2, 1)))


def test_dubins_paths_constructor_checks_shapes() -> None:
    with pytest.raises(ValueError, match="lengths_m"):
        DubinsPaths(
            start=np.zeros((1, 3)),
            goal=np.zeros((1, 3)),
            radius_m=np.ones(1),
            word=np.zeros(1, dtype=np.int64),
            lengths_m=np.zeros((2, 3)),
        )


def test_wrap_angle_maps_into_half_open_interval() -> None:
    a = np.array([math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 0.0, 7.0, -7.0])
    w = wrap_angle_rad(a)
    assert ((w > -math.pi) & (w <= math.pi)).all()
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
    assert w[0] == math.pi and w[1] == math.pi


@SOLVERS
def test_same_position_different_heading_matches_reference(solve: Solver) -> None:
    p = solve([3.0, 4.0, 0.0], [3.0, 4.0, math.pi / 2], 2.0)
    ref = ref_shortest_length((3.0, 4.0, 0.0), (3.0, 4.0, math.pi / 2), 2.0)
    assert p.total_length_m[0] == pytest.approx(ref, abs=1e-9)


def test_numba_twin_agrees_with_the_numpy_solver_on_random_and_degenerate_pairs() -> None:
    rng = np.random.default_rng(11)
    n = 20_000
    start = np.column_stack([rng.uniform(-50, 50, n), rng.uniform(-50, 50, n), rng.uniform(-10, 10, n)])
    goal = np.column_stack([rng.uniform(-50, 50, n), rng.uniform(-50, 50, n), rng.uniform(-10, 10, n)])
    goal[:1000] = start[:1000]  # coincident poses
    goal[500:1000, 2] += TWO_PI  # the same with an unwrapped heading
    r = rng.uniform(1.0, 30.0, n)
    a, b = shortest_paths(start, goal, r), shortest_paths_numba(start, goal, r)
    assert np.array_equal(a.word, b.word)
    # numpy's arctan2/arccos and libm's differ in the last bit now and then
    np.testing.assert_allclose(b.lengths_m, a.lengths_m, rtol=0, atol=1e-9)
    assert (b.lengths_m[:1000] == 0.0).all()
