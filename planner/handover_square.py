"""Expanding-square candidate of the sweep hand-over (issue 10).

On wide ring priors (ISRID rings of r50 = 4-8 km) the remaining belief after
MTS's first segments is an annulus around the IPP.  Parallel lanes cross it
from edge to edge; the IAMSAR expanding square (square spiral out from the
datum) covers it in order of distance from the IPP, which is the order in
which the probability per area decreases - it was the fastest baseline there
(benchmark medians ~2300-3900 s against the lanes' ~6000-7300 s).  So the
hand-over offers it as one more candidate, scored by the same truncated
expected time and coverage rule as the lanes (:mod:`planner.handover`).

The square is the baseline's (:func:`planner.baselines.expanding_square_points`:
datum, track spacing, clamped corners), but only the part of it that still
sees probability: each sample of the remaining belief is owned by the first
leg whose swath (corner-to-corner segment, half the swath either side)
covers it; the leading legs whose owned mass together is below
``LEFT_OUT_FRACTION / 2`` of the remaining mass (ground MTS already searched)
and the trailing ones likewise are dropped.  Legs are flown as the baseline
flies them (:func:`planner.baselines._legs`: corners as arcs of the Eq. 16
radius, approach through a gate when the direct one is blocked) and cut at
the first blocked leg.  Pure: no I/O; deterministic.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planner.baselines import _box, _cut, _legs, datum_m, expanding_square_points
from planner.belief import BeliefGrid
from planner.lawnmower import LANE_OVERLAP, _Leg, _Setup, _swath_m

FloatArray = NDArray[np.float64]
KIND = "expanding-square"


def leg_masses(pts: list[FloatArray], belief: BeliefGrid, half_swath_m: float) -> FloatArray:
    """Mass of ``belief`` first covered by each corner-to-corner leg of ``pts`` (``len(pts) - 1`` values)."""
    v = belief.values
    keep = v > 0
    gx, gy = belief.sample_xy()
    x, y, w = gx[keep], gy[keep], v[keep]
    owner = np.full(w.size, len(pts), dtype=np.int64)
    for i in range(len(pts) - 2, -1, -1):  # later legs first: the earliest covering leg overwrites
        p, q = pts[i], pts[i + 1]
        d = q - p
        ell2 = float(d @ d)
        t = np.clip(((x - p[0]) * d[0] + (y - p[1]) * d[1]) / ell2, 0.0, 1.0) if ell2 > 0 else np.zeros(w.size)
        near = np.hypot(x - (p[0] + t * d[0]), y - (p[1] + t * d[1])) <= half_swath_m
        owner[near] = i
    return np.asarray(np.bincount(owner, weights=w, minlength=len(pts) + 1)[: len(pts) - 1], dtype=np.float64)


def square_legs(st: _Setup, leader: FloatArray, belief: BeliefGrid, left_s: float,
                left_out_fraction: float, side_lap: float = LANE_OVERLAP) -> tuple[tuple[_Leg, ...], int]:
    """Legs of the expanding square about the scenario's datum flown from ``leader``, trimmed to the belief.

    Also the number of leading legs flown before the square first reaches
    the box edge (its corners clamped: from there on its legs run along the
    edge, over ground already covered).  Empty when no leg of the square sees
    any remaining probability.
    """
    datum = np.array(datum_m(st.ctx.scenario))
    box = _box(st)
    approach = datum - leader[:2]
    h0 = float(math.atan2(approach[1], approach[0])) if float(np.hypot(*approach)) > 1.0 else float(leader[2])
    h_sq = round((h0 - 0.25 * math.pi) / (0.5 * math.pi)) * 0.5 * math.pi
    swath = _swath_m(st.ctx.sensor_radius_m, st.distance_m, st.psi0_deg)
    pts = expanding_square_points(datum, h_sq, swath * (1.0 - side_lap), box, left_s * st.speed_m_s)
    if len(pts) < 2:
        return (), 0
    mass = leg_masses(pts, belief, 0.5 * swath)
    total = float(mass.sum())
    if not total > 0:
        return (), 0
    cum = np.cumsum(mass)
    slack = 0.5 * left_out_fraction * belief.mass
    k0 = int(np.searchsorted(cum, slack, side="right"))
    k1 = int(np.searchsorted(cum, cum[-1] - slack, side="left"))
    k0, k1 = min(k0, len(mass) - 1), max(min(k1, len(mass) - 1), min(k0, len(mass) - 1))
    start = np.asarray(leader, dtype=np.float64)
    sel = pts[k0:k1 + 2]
    legs, _ = _cut(st, _legs(st, start, sel, KIND))
    on_edge = [i for i, p in enumerate(sel) if min(p[0] - box[0], box[1] - p[0], p[1] - box[2], box[3] - p[1]) < 1.0]
    # corner i of sel ends leg 2 i (+1 approach) of _legs: straight legs alternate with corner arcs
    clamp_legs = min(len(legs), 2 * on_edge[0] + 1) if on_edge else len(legs)
    return tuple(legs), clamp_legs
