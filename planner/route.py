"""Cost-to-go as the expected detection time of a coarse route over the belief's clusters (issue 10).

The tail of :mod:`planner.problem` charges the mass left after a segment with
a distance from the segment's end to it.  The soft-min distance
(:mod:`planner.potential`) cannot stall on a ring, but it is drawn to the
*nearest* mass whatever its weight: on paper scenario I it rates an end next to
the light, near mode (0.3 of the mass) the same as one on the way to the heavy,
far one (0.7), and the formation searches the light mode first - the heavy
mode's targets are found at ~400 s where a sector search flown straight at the
datum finds them at ~120 s.  Which mode first is a question of order, and the
quantity minimum-time search minimises is the expected detection time; so here
the distance is the mean *arrival* distance of a route over the clusters:

* the remaining belief is split into ``k`` (<= 5) weighted k-means clusters
  (centre ``c_i``, mass ``m_i``; :func:`planner.geodesic.weighted_kmeans`);
* searching cluster ``i`` takes a path of ``l_i = A_i / W`` (``A_i`` its
  effective area ``cell area x (sum b)^2 / sum b^2``, ``W`` the formation's
  swath, 6 Rs), and its mass is found on average half-way along it;
* a route visits the clusters in an order ``s``; from an end point ``q`` its
  mean arrival distance is
  ``D(q) = |q - c_s1| + (1 / M) sum_k m_sk (P_k + l_sk / 2)`` with ``P_k`` the
  distance flown from ``c_s1`` before cluster ``s_k`` is entered (the legs
  between centres and the search paths of the clusters before it);
* the tail uses ``min_s D(q)``: the order minimising the expected time from
  ``q``.  Only the first leg depends on ``q``, so the route table is built once
  per segment (every order, ``k! <= 120``) and a candidate costs ``k``
  distances.

This is Smith's ratio rule in a distance metric (mass first where the mass
per metre of transit and search is highest) and the "coarse global route over
belief clusters" of the issue.  Like the soft-min it is used in open areas
only (with obstacles the tail keeps its geodesic mean distance).  It is an
option, **off by default** (``planning.cost_to_go_route_clusters = 0``: the
soft-min, plans bit-identical); the paper's Eq. 9 stays reachable with
``cost_to_go_weight = 0``.

Why off: on paper scenario I the order it picks is the one MTS already flew
(the Gaussian mixture's ``d`` is a peak height, so the wide "light" mode holds
56 % of the mass and searching it first *is* the lower expected time), and on
the search-effectiveness benchmark it traded early finds for late ones
(``benchmarks/search_effectiveness.py --route-clusters 5``; README, Measured):
on held-out instances 100-102 of ring1/ring2/ring4/two_modes/ring6_dir (75
cases) mean detection time 2438 -> 2133 s and 3000 s finds 53 -> 59, but
median 482 -> 520 s and 481 s finds 37 -> 35, one ring2 target lost.

Examples
--------
>>> import numpy as np
>>> xy = np.array([[0.0, 5000.0], [0.0, -5000.0]])   # a heavy mode north, a light one south
>>> t = RouteTable.build(xy, np.array([0.7, 0.3]), 2, cell_area_m2=1e4, swath_m=1500.0)
>>> d = t.distance_m(np.array([[0.0, 1000.0], [0.0, -1000.0]]))  # equally near each mode
>>> bool(d[0] < d[1])   # towards the heavy mode first
True
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.geodesic import weighted_kmeans

FloatArray = NDArray[np.float64]
ROUTE_CLUSTERS_MAX = 5
"""At most this many clusters (5! = 120 orders, enumerated once per segment)."""


@dataclass(frozen=True)
class RouteTable:
    """The clusters' centres and, per first cluster, the best order's mean arrival distance after it."""

    centres_m: FloatArray  # (k, 2)
    after_first_m: FloatArray  # (k,) min over orders starting at cluster i of (1/M) sum_k m_sk (P_k + l_sk / 2)

    @classmethod
    def build(cls, cell_xy_m: FloatArray, cell_b: FloatArray, k: int, cell_area_m2: float,
              swath_m: float) -> RouteTable:
        """Route table of the weighted cells ``(m, 2)`` with ``k`` clusters (module docstring)."""
        if not 1 <= k <= ROUTE_CLUSTERS_MAX:
            raise ValueError(f"k: expected 1..{ROUTE_CLUSTERS_MAX} clusters, got {k}")
        centres, mass, labels = weighted_kmeans(cell_xy_m, cell_b, k)
        n = centres.shape[0]
        search = np.empty(n)
        for i in range(n):
            b = cell_b[labels == i]
            search[i] = cell_area_m2 * float(b.sum()) ** 2 / float((b * b).sum()) / swath_m if b.size else 0.0
        total = float(mass.sum())
        legs = np.hypot(*(centres[:, None, :] - centres[None, :, :]).transpose(2, 0, 1))
        best = np.full(n, math.inf)
        for order in itertools.permutations(range(n)):
            flown, cost = 0.0, 0.0
            for j, c in enumerate(order):
                if j:
                    flown += legs[order[j - 1], c]
                cost += mass[c] * (flown + 0.5 * search[c])
                flown += search[c]
            best[order[0]] = min(best[order[0]], cost / total)
        return cls(centres, best)

    def distance_m(self, points_m: FloatArray) -> FloatArray:
        """``min_s D(q)`` (module docstring) for each point ``(n, 2)``."""
        c = self.centres_m
        d = np.hypot(points_m[:, None, 0] - c[None, :, 0], points_m[:, None, 1] - c[None, :, 1])
        return np.asarray((d + self.after_first_m[None, :]).min(axis=1), dtype=np.float64)
