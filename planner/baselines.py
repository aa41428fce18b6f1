"""IAMSAR baselines flown by the same formation: expanding square (SS) and sector search (VS).

Both are planned from the scenario's start with the lawnmower's machinery
(:mod:`planner.lawnmower`: same formation at ``initial_azimuth_deg``, same
swath, Dubins legs of the Eq. 16 radius R, followers simulated, the same
:class:`~planner.search.MissionPlan`), so the benchmark compares search
patterns, not vehicle models.  The parallel sweep is
:func:`planner.lawnmower.plan_lawnmower` (it already starts with the lane
nearest the start and flies outwards greedily).

* **Datum**: the IPP of a ``distance_rings`` prior (of the heaviest ring term
  of a sum), else the centre of the prior's heaviest cell (of the heaviest cells' centroid on a tie,
  e.g. a uniform prior).
* **Expanding square** (IAMSAR SS): from the datum, legs of (S, S: flown as one diagonal, shorter
  than the turns), 2S, 2S, 3S,
  ... with 90 deg left turns, track spacing ``S`` = the lawnmower's lane
  spacing (swath less 10 % side-lap); first leg along the approach heading.
* **Sector search** (IAMSAR VS): three triangles of side ``r`` with 120 deg
  right turns through the datum, then the pattern again rotated 30 deg;
  ``r`` is the distance from the datum within which 75 % of the prior lies,
  at least ``2 S``.
* Every corner is clamped into the box where the formation and a turn of
  radius R fit (followers' half width + R + the lawnmower's guard margin from
  the edge); consecutive duplicates are dropped.  Each leg is checked like a
  lawnmower connection (leader and follower slots clear of the grown
  obstacles and the edge); the pattern ends before the first blocked leg, or
  once the legs exceed ``stop.time_cap_s`` of flight, or (SS) once the square
  covers the box.

Examples
--------
>>> import numpy as np
>>> from planner.scenario import Scenario, minimal_scenario_dict
>>> plan = plan_baseline(Scenario.model_validate(minimal_scenario_dict()), "expanding-square")
>>> plan.optimizer, plan.segments[1].origin
('expanding-square', 'expanding-square')
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from planner.belief import prior_cells
from planner.dubins import shortest_paths
from planner.lawnmower import GUARD_MARGIN_M, LANE_OVERLAP, _find_gates, _fly, _Leg, _Setup, _swath_m
from planner.mission_plan import MissionPlan
from planner.scenario import DistanceRingsPrior, Scenario, SumPrior

FloatArray = NDArray[np.float64]
BaselineName = Literal["expanding-square", "sector"]
BASELINES: tuple[str, ...] = ("expanding-square", "sector")
SECTOR_MASS_FRACTION = 0.75


def datum_m(scenario: Scenario) -> tuple[float, float]:
    """The search datum: a ring prior's IPP, else the centre of the prior's heaviest cell."""
    pr = scenario.prior
    rings: list[tuple[float, DistanceRingsPrior]] = []
    if isinstance(pr, DistanceRingsPrior):
        rings = [(1.0, pr)]
    elif isinstance(pr, SumPrior):
        rings = [(t.weight, t.prior) for t in pr.terms if isinstance(t.prior, DistanceRingsPrior)]
    if rings:
        best = max(rings, key=lambda wr: wr[0])[1]
        return best.ipp_x_m, best.ipp_y_m
    cells = prior_cells(scenario)
    a = scenario.area
    top = cells >= cells.max() * (1.0 - 1e-9)
    if int(top.sum()) > 1:  # no single heaviest cell (e.g. a uniform prior): the centroid of the heaviest ones
        gx, gy = np.meshgrid((np.arange(a.nx) + 0.5) * a.width_m / a.nx, (np.arange(a.ny) + 0.5) * a.height_m / a.ny)
        return float(gx[top].mean()), float(gy[top].mean())
    j, i = np.unravel_index(int(np.argmax(cells)), cells.shape)
    return (float(i) + 0.5) * a.width_m / a.nx, (float(j) + 0.5) * a.height_m / a.ny


def mass_radius_m(scenario: Scenario, centre_m: tuple[float, float], fraction: float) -> float:
    """Smallest distance from ``centre_m`` within which ``fraction`` of the prior lies (cell centres)."""
    cells = prior_cells(scenario)
    a = scenario.area
    gx, gy = np.meshgrid((np.arange(a.nx) + 0.5) * a.width_m / a.nx, (np.arange(a.ny) + 0.5) * a.height_m / a.ny)
    r = np.hypot(gx - centre_m[0], gy - centre_m[1]).ravel()
    order = np.argsort(r)
    cum = np.cumsum(cells.ravel()[order])
    k = int(np.searchsorted(cum, fraction * cum[-1]))
    return float(r[order[min(k, r.size - 1)]])


def _box(st: _Setup) -> tuple[float, float, float, float]:
    """``x_lo, x_hi, y_lo, y_hi`` where a corner keeps the formation and its turn inside the area."""
    m = st.distance_m * math.sin(math.radians(st.psi0_deg)) + st.radius_m + GUARD_MARGIN_M
    a = st.ctx.scenario.area
    return m, max(m, a.width_m - m), m, max(m, a.height_m - m)


def _clamp(p: FloatArray, box: tuple[float, float, float, float]) -> FloatArray:
    return np.array([min(max(p[0], box[0]), box[1]), min(max(p[1], box[2]), box[3])])


def expanding_square_points(datum: FloatArray, heading_rad: float, spacing_m: float,
                            box: tuple[float, float, float, float], max_length_m: float) -> list[FloatArray]:
    """Corners of the expanding square from ``datum`` (clamped into ``box``), until it covers the box."""
    pts = [_clamp(datum, box)]
    raw = datum.astype(np.float64).copy()
    reach = max(abs(datum[0] - box[0]), abs(box[1] - datum[0]), abs(datum[1] - box[2]), abs(box[3] - datum[1]))
    # the first two legs (S, S) are shorter than the turns (S < 2 R): fly datum -> their end diagonally
    raw = raw + spacing_m * np.array([math.cos(heading_rad) - math.sin(heading_rad),
                                      math.sin(heading_rad) + math.cos(heading_rad)])
    total, k = 0.0, 2
    while total < max_length_m:
        length = spacing_m * (k // 2 + 1)
        h = heading_rad + 0.5 * math.pi * k
        raw = raw + length * np.array([math.cos(h), math.sin(h)])
        p = _clamp(raw, box)
        if float(np.hypot(*(p - pts[-1]))) > 1.0:
            total += float(np.hypot(*(p - pts[-1])))
            pts.append(p)
        k += 1
        if spacing_m * (k // 2) / 2.0 > reach + spacing_m:  # the square's half size exceeds the box
            break
    return pts


def sector_points(datum: FloatArray, heading_rad: float, radius_m: float,
                  box: tuple[float, float, float, float]) -> list[FloatArray]:
    """VS: three 120 deg right-turn triangles through the datum, then again rotated 30 deg (clamped)."""
    pts = [_clamp(datum, box)]
    for rot in (0.0, math.radians(30.0)):
        h = heading_rad + rot
        for _ in range(3):
            a = datum + radius_m * np.array([math.cos(h), math.sin(h)])
            b = a + radius_m * np.array([math.cos(h - 2 * math.pi / 3), math.sin(h - 2 * math.pi / 3)])
            for p in (a, b, datum):
                q = _clamp(p, box)
                if float(np.hypot(*(q - pts[-1]))) > 1.0:
                    pts.append(q)
            h += 2 * math.pi / 3  # the inbound leg continues through the datum as the next outbound leg
    return pts


def _legs(st: _Setup, start: FloatArray, pts: list[FloatArray], kind: str) -> list[_Leg]:
    """Legs (approach) -> pts[0] -> pts[1] ... with each corner flown as one arc of radius R.

    A straight leg from ``pts[i]`` to ``pts[i + 1]`` starts and ends the
    tangent length ``R tan(|turn| / 2)`` away from its corners (at most half
    the leg), so the Dubins connection between two legs is the corner's arc and
    the track stays on the pattern's lines instead of cutting inside by up to R.
    The approach is direct, or through one of the lawnmower's gates (a straight
    passage flown at ``azimuth_min_deg``) when the direct one is blocked.
    """
    heads = [math.atan2(float(q[1] - p[1]), float(q[0] - p[0])) for p, q in zip(pts[:-1], pts[1:], strict=True)]
    if not heads:
        return _approach(st, start, np.array([pts[0][0], pts[0][1], float(start[2])]))
    lens = [float(np.hypot(*(q - p))) for p, q in zip(pts[:-1], pts[1:], strict=True)]
    turn = [0.0] + [abs(math.remainder(b - a, 2 * math.pi)) for a, b in zip(heads[:-1], heads[1:], strict=True)]
    turn.append(0.0)
    tangent = [st.radius_m * math.tan(min(t, math.radians(170.0)) / 2.0) for t in turn]
    poses: list[tuple[FloatArray, FloatArray]] = []
    for i, (h, ell) in enumerate(zip(heads, lens, strict=True)):
        a, b = tangent[i], tangent[i + 1]
        if a + b > ell:
            a, b = a * ell / (a + b), b * ell / (a + b)
        u = np.array([math.cos(h), math.sin(h)])
        p0, p1 = pts[i] + a * u, pts[i + 1] - b * u
        poses.append((np.array([p0[0], p0[1], h]), np.array([p1[0], p1[1], h])))
    legs = _approach(st, start, poses[0][0])
    for i, (p0, p1) in enumerate(poses):
        if i > 0:
            legs.append(_Leg(poses[i - 1][1], p0, st.psi0_deg, kind))
        legs.append(_Leg(p0, p1, st.psi0_deg, kind))
    return legs


def _psi_starts(st: _Setup, legs: list[_Leg], lengths: FloatArray) -> FloatArray:
    """Azimuth at the start of each leg (the ramp towards each leg's command, as the lawnmower flies it)."""
    out = np.empty(len(legs))
    psi = st.psi0_deg
    for i, lg in enumerate(legs):
        out[i] = psi
        psi = float(st.ramp_deg(psi, lg.psi_cmd_deg, float(lengths[i]) / st.speed_m_s))
    return out


def _blocked(st: _Setup, legs: list[_Leg]) -> tuple[NDArray[np.bool_], FloatArray]:
    """Per leg: does the formation (slots, azimuth ramp) hit the guard; and the legs' lengths."""
    paths = shortest_paths(np.array([lg.start for lg in legs]), np.array([lg.goal for lg in legs]), st.radius_m)
    cmd = np.array([lg.psi_cmd_deg for lg in legs])
    return st.paths_blocked(paths, _psi_starts(st, legs, paths.total_length_m), cmd), paths.total_length_m


def _approach(st: _Setup, start: FloatArray, goal: FloatArray) -> list[_Leg]:
    direct = [_Leg(start, goal, st.psi0_deg, "approach")]
    if not _blocked(st, direct)[0].any():
        return direct
    best: tuple[float, list[_Leg]] | None = None
    for g in _find_gates(st):
        entry, exit_ = np.array(g.entry_pose), np.array(g.exit_pose)
        legs = [_Leg(start, entry, st.psi0_deg, "transit"), _Leg(entry, exit_, st.psi_min_deg, "gate"),
                _Leg(exit_, goal, st.psi0_deg, "approach")]
        bad, length = _blocked(st, legs)
        if not bad.any() and (best is None or float(length.sum()) < best[0]):
            best = (float(length.sum()), legs)
    return direct if best is None else best[1]


def _cut(st: _Setup, legs: list[_Leg]) -> tuple[list[_Leg], bool]:
    """Legs up to the first blocked one and up to the time cap; whether a leg was blocked."""
    bad, length = _blocked(st, legs)
    cum = np.cumsum(length)
    cap_m = st.ctx.scenario.stop.time_cap_s * st.speed_m_s
    n = len(legs)
    if bad.any():
        n = int(np.argmax(bad))
    over = np.flatnonzero(cum > cap_m)
    if over.size:
        n = min(n, int(over[0]) + 1)
    return legs[:n], bool(bad.any() and int(np.argmax(bad)) < n + 1)


def plan_baseline(scenario: Scenario, name: str, seed: int | None = None) -> MissionPlan:
    """Plan ``name`` (``"expanding-square"`` or ``"sector"``) for ``scenario`` (see the module docstring).

    Raises
    ------
    ValueError
        For an unknown ``name``, or when not even the approach to the datum is flyable.
    """
    if name not in BASELINES:
        raise ValueError(f"optimizer: expected one of {', '.join(BASELINES)}, got {name!r}")
    st = _Setup.build(scenario, "x")
    start = np.array([scenario.start.x_m, scenario.start.y_m, math.radians(scenario.start.heading_deg)])
    datum = np.array(datum_m(scenario))
    box = _box(st)
    approach = datum - start[:2]
    h0 = float(math.atan2(approach[1], approach[0])) if float(np.hypot(*approach)) > 1.0 else float(start[2])
    spacing = _swath_m(st.ctx.sensor_radius_m, st.distance_m, st.psi0_deg) * (1.0 - LANE_OVERLAP)
    if name == "expanding-square":
        cap_m = scenario.stop.time_cap_s * st.speed_m_s
        # axis-aligned with the area; the first (diagonal) leg within 45 deg of the approach heading
        h_sq = round((h0 - 0.25 * math.pi) / (0.5 * math.pi)) * 0.5 * math.pi
        pts = expanding_square_points(datum, h_sq, spacing, box, cap_m)
    else:
        r = max(mass_radius_m(scenario, (float(datum[0]), float(datum[1])), SECTOR_MASS_FRACTION), 2.0 * spacing)
        pts = sector_points(datum, h0, r, box)
    legs, blocked = _cut(st, _legs(st, start, pts, name))
    if not legs:
        raise ValueError(f"start: the {name} pattern cannot even fly to its datum ({datum[0]:.0f}, {datum[1]:.0f}) m")
    done = f"{name} pattern flown" + (" (ended before a leg blocked by an obstacle or the edge)" if blocked else "")
    return _fly(st, legs, seed, 0, name=name, done_reason=done)
