"""ACO_R+'s coordinate scans and bound-projected local moves (issue 18, third pass).

Why these two: on the captured segment problems the collapsed archive sat far from the best known
candidate along one variable (the segment's distance), and the best known candidates have the
azimuth on its bound.  Here: a scan batch covers each variable's whole range once per stratum with
the others at the best, and projected local moves reach an optimum on a bound exactly, which
reflected moves do not.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_optim_budget import CountingProblem  # tests/ is on sys.path (rootdir-relative import mode)

from planner.optim import ACORPlus, MaxIterations, minimize


class _Ev:
    def __init__(self, f: np.ndarray) -> None:
        self.F = f


class OnTheBound(CountingProblem):
    """Linear in x0 towards its upper bound 1 (the optimum is on the bound), quadratic elsewhere;
    ``repair`` reflects the bounded variables into their bounds, as ``SegmentProblem.repair`` does."""

    def evaluate(self, x: np.ndarray) -> _Ev:
        self.calls.append(x.shape[0])
        return _Ev((1.0 - x[:, 0]) + (1 - np.cos(x[:, 1] - 2.0)) + x[:, 2] ** 2 + x[:, 3] ** 2)

    def repair(self, x: np.ndarray) -> np.ndarray:
        y = np.array(x, dtype=np.float64)
        y[:, 1] = (y[:, 1] + math.pi) % (2 * math.pi) - math.pi
        for j in (0, 2, 3):
            lo, span = self.lower[j], self.upper[j] - self.lower[j]
            u = (y[:, j] - lo) % (2 * span)
            y[:, j] = lo + np.where(u > span, 2 * span - u, u)
        return y


def test_a_scan_batch_covers_every_variables_range_once_per_stratum_with_the_others_at_the_best() -> None:
    prob = CountingProblem()
    algo = ACORPlus(10, 5, 0.2, 0.1, 0.0, np.random.default_rng(0), 500, scan_points=8)
    algo.setup(prob)
    best = np.array([0.7, 2.0, 0.1, -0.2])
    algo.archive_x = best[None, :]
    pts = algo._scan_batch()
    assert pts.shape == (4 * 8, 4)
    for j in range(4):
        line = pts[j * 8:(j + 1) * 8]
        others = [k for k in range(4) if k != j]
        assert np.all(line[:, others] == best[others])
        strata = np.floor((line[:, j] - prob.lower[j]) / (prob.upper[j] - prob.lower[j]) * 8)
        assert sorted(strata.tolist()) == list(range(8))


@pytest.mark.parametrize("seed", range(3))
def test_projected_local_moves_reach_an_optimum_on_a_bound_exactly_and_reflected_ones_do_not(seed: int) -> None:
    found = {}
    for clip in (True, False):
        algo = ACORPlus(20, 10, 0.2, 0.1, 0.0, np.random.default_rng(seed), 600, clip_local=clip)
        res = minimize(OnTheBound(), algo, MaxIterations(10**6))
        assert res.n_evaluations == 600
        found[clip] = float(res.x[0])
    assert found[True] == 1.0
    assert found[False] < 1.0


def test_scans_and_projection_keep_the_exact_budget_and_the_same_result_for_a_seed() -> None:
    results = []
    for _ in range(2):
        prob = CountingProblem(feasible_fraction=0.3)
        algo = ACORPlus(40, 15, 0.2, 0.1, 20.0, np.random.default_rng(11), 731, scan_points=16, scan_lines=2,
                        scan_bounds=True, archive_local=0.5)
        res = minimize(prob, algo, MaxIterations(10**6))
        assert res.n_evaluations == sum(prob.calls) == 731
        results.append((res.f, res.x.tolist()))
    assert results[0] == results[1]
    assert results[0][0] < 1e-2 and math.isfinite(results[0][0])


def test_acor_plus_refuses_a_negative_scan_size() -> None:
    with pytest.raises(ValueError, match="scan_points"):
        ACORPlus(40, 15, 0.2, 0.1, 20.0, np.random.default_rng(5), 777, scan_points=-1)
