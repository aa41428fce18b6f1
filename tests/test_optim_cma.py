"""The batched local CMA-ES and ACO_R+'s measured-but-not-default options (issue 18).

``benchmarks/optimizer_variants.py`` compares these options on held-out seeds; here: they are
correct optimisers (a CMA-ES that learns a rotated ill-conditioned basin, wraps angles and survives
infeasible rows), and every option keeps ACO_R+'s contract (exact budget, same seed same result).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from test_optim_budget import CountingProblem  # tests/ is on sys.path (rootdir-relative import mode)

from planner.optim import ACORPlus, MaxIterations, minimize
from planner.optim.cma_local import LocalCMA


def _rotated(x: np.ndarray) -> np.ndarray:
    a = np.array([[1.0, 0.9, 0.0], [0.9, 1.0, 0.0], [0.0, 0.0, 100.0]])
    d = x - 1.0
    return np.asarray(np.einsum("ij,jk,ik->i", d, a, d))


def test_local_cma_learns_a_rotated_ill_conditioned_basin() -> None:
    cma = LocalCMA(np.zeros(3), np.ones(3), 12, np.random.default_rng(0))
    best = np.inf
    for _ in range(80):
        x = cma.ask()
        f = _rotated(x)
        cma.tell(x, f)
        best = min(best, float(f.min()))
    assert best < 1e-4  # from f(0) = 103.8
    assert np.all(cma.spread() < 0.05)  # it contracted onto the optimum


def test_local_cma_halves_its_step_when_almost_nothing_is_feasible_and_keeps_its_mean() -> None:
    cma = LocalCMA(np.full(2, 5.0), np.ones(2), 8, np.random.default_rng(1))
    x = cma.ask()
    f = np.full(x.shape[0], np.inf)
    f[0] = 1.0  # one feasible row: too few to recombine
    cma.tell(x, f)
    assert cma.sigma == 0.5 and np.all(cma.m == 0.0)


def test_local_cma_reads_a_wrapped_angle_as_the_small_step_it_is() -> None:
    cma = LocalCMA(np.array([math.pi - 0.01]), np.array([0.1]), 4, np.random.default_rng(2),
                   periodic=np.array([True]))
    x = np.array([[-math.pi + 0.01], [math.pi - 0.02], [math.pi - 0.03], [math.pi - 0.04]])  # the first wrapped
    cma.tell(x, np.array([0.0, 1.0, 2.0, 3.0]))
    assert abs(cma.m[0]) < 1.0  # a step of +0.02 rad (0.2 scaled units), not -2 pi + 0.02


OPTIONS: list[dict[str, Any]] = [
    {"local": "cma"}, {"local": "compass+cma"}, {"archive_fraction": 0.2}, {"adaptive_heuristic": True},
    {"scan_points": 0, "clip_local": False},
]


@pytest.mark.parametrize("options", OPTIONS)
def test_acor_plus_options_spend_exactly_the_budget_and_repeat_for_a_seed(options: dict[str, Any]) -> None:
    results = []
    for _ in range(2):
        prob = CountingProblem(feasible_fraction=0.3)
        algo = ACORPlus(40, 15, 0.2, 0.1, 20.0, np.random.default_rng(5), 777, **options)
        res = minimize(prob, algo, MaxIterations(10**6))
        assert res.n_evaluations == sum(prob.calls) == 777
        results.append((res.f, res.x.tolist()))
    assert results[0] == results[1]
    assert results[0][0] < 1e-2  # the optimum is 0 at (0.7, 2, 0, 0)


def test_acor_plus_refuses_an_unknown_local_search() -> None:
    with pytest.raises(ValueError, match="local"):
        ACORPlus(40, 15, 0.2, 0.1, 20.0, np.random.default_rng(5), 777, local="nelder-mead")
