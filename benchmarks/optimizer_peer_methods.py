"""The methods ``benchmarks/optimizer_peers.py`` compares, each run on one :class:`Budgeted` problem.

Why a wrapper: libraries count evaluations differently (mealpy per epoch, pymoo per generation,
ACO_R's paper counting redraws); :class:`Budgeted` evaluates at most ``budget`` candidates whatever
the method asks (the rest get ``+inf`` without being evaluated), and records the best feasible J
after every candidate.  So every method is scored on exactly the same number of evaluations.

Seeded peers (``+h``) start from a population that is half heuristic ants (the planner's
``SegmentProblem.heuristic``) and half uniform random; unseeded ones from uniform random only.
Infeasible candidates are ``+inf`` for the project's optimisers and a 1e9 penalty for peers.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from planner.optim import ACOR, PSO, MaxIterations, build_algorithm, minimize
from planner.optim.base import NoFeasibleSolution
from planner.scenario import Scenario

PENALTY = 1e9


class _Ev:
    def __init__(self, f: np.ndarray) -> None:
        self.F = f


class Budgeted:
    """At most ``budget`` evaluations of ``problem``; best-so-far trace per candidate."""

    def __init__(self, problem: Any, budget: int) -> None:
        self.p = problem
        self.n_var, self.lower, self.upper, self.periodic = problem.n_var, problem.lower, problem.upper, problem.periodic
        self.budget = budget
        self.used = 0
        self.feasible = 0
        self.best = np.inf
        self.best_x: np.ndarray | None = None
        self.trace_n: list[int] = []  # evaluation index (1-based) of every improvement
        self.trace_f: list[float] = []

    def evaluate(self, x: np.ndarray) -> _Ev:
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        out = np.full(x.shape[0], np.inf)
        take = min(x.shape[0], self.budget - self.used)
        if take <= 0:
            return _Ev(out)
        f = np.asarray(self.p.evaluate(x[:take]).F, dtype=np.float64)
        out[:take] = f
        self.feasible += int(np.isfinite(f).sum())
        for i in np.flatnonzero(f < self.best):  # few: only improvements
            if f[i] < self.best:
                self.best = float(f[i])
                self.best_x = self.p.repair(x[i : i + 1])[0]
                self.trace_n.append(self.used + int(i) + 1)
                self.trace_f.append(self.best)
        self.used += take
        return _Ev(out)

    @property
    def exhausted(self) -> bool:
        return self.used >= self.budget

    def random(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return np.asarray(self.p.random(n, rng))

    def heuristic(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return np.asarray(self.p.heuristic(n, rng))

    def repair(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(self.p.repair(x))

    def scalar(self, x: np.ndarray) -> float:
        f = float(self.evaluate(np.asarray(x)[None, :]).F[0])
        return f if np.isfinite(f) else PENALTY


def _start(bp: Budgeted, n: int, seeded: bool, rng: np.random.Generator) -> np.ndarray:
    n_h = n // 2 if seeded else 0
    x = np.concatenate([bp.heuristic(n_h, rng), bp.random(n - n_h, rng)]) if n_h else bp.random(n, rng)
    return np.clip(bp.repair(x), bp.lower, bp.upper)


def run_project(name: str, scenario: Scenario, **acor: Any) -> Callable[[Budgeted, int], None]:
    """The planner's own optimiser ``name`` with the scenario's settings (``acor`` overrides)."""

    def run(bp: Budgeted, seed: int) -> None:
        a = scenario.acor.model_copy(update={"max_evaluations": bp.budget, **acor})
        p = scenario.pso.model_copy(update={"max_evaluations": bp.budget})
        algo, iters = build_algorithm(name, a, p, np.random.default_rng(seed))
        try:
            minimize(bp, algo, MaxIterations(iters))
        except NoFeasibleSolution:
            pass

    return run


def run_random(bp: Budgeted, seed: int) -> None:
    rng = np.random.default_rng(seed)
    while not bp.exhausted:
        bp.evaluate(bp.random(min(100, bp.budget - bp.used), rng))


def run_heuristic_only(bp: Budgeted, seed: int) -> None:
    rng = np.random.default_rng(seed)
    while not bp.exhausted:
        bp.evaluate(bp.repair(bp.heuristic(min(100, bp.budget - bp.used), rng)))


def mealpy_method(kind: str, seeded: bool) -> Callable[[Budgeted, int], None]:
    def run(bp: Budgeted, seed: int) -> None:
        from mealpy import ACOR as MACOR
        from mealpy import PSO as MPSO
        from mealpy import FloatVar

        pop = 50
        model = MACOR.OriginalACOR(epoch=100000, pop_size=pop) if kind == "acor" else \
            MPSO.OriginalPSO(epoch=100000, pop_size=pop)
        problem = {"obj_func": bp.scalar, "bounds": FloatVar(lb=bp.lower.tolist(), ub=bp.upper.tolist()),
                   "minmax": "min", "log_to": None}
        start = list(_start(bp, pop, seeded, np.random.default_rng(seed))) if seeded else None
        model.solve(problem, termination={"max_fe": bp.budget}, starting_solutions=start, seed=seed)

    return run


def pymoo_de(seeded: bool) -> Callable[[Budgeted, int], None]:
    def run(bp: Budgeted, seed: int) -> None:
        from pymoo.algorithms.soo.nonconvex.de import DE
        from pymoo.core.problem import Problem
        from pymoo.optimize import minimize as pm_minimize

        class P(Problem):  # type: ignore[misc]
            def _evaluate(self, x: np.ndarray, out: dict[str, Any], *args: Any, **kw: Any) -> None:
                f = bp.evaluate(x).F
                out["F"] = np.where(np.isfinite(f), f, PENALTY)

        pop = 50
        sampling = _start(bp, pop, True, np.random.default_rng(seed)) if seeded else None
        algo = DE(pop_size=pop, sampling=sampling) if seeded else DE(pop_size=pop)
        pm_minimize(P(n_var=bp.n_var, n_obj=1, xl=bp.lower, xu=bp.upper), algo, ("n_evals", bp.budget),
                    seed=seed, verbose=False)

    return run


def cma_es(seeded: bool) -> Callable[[Budgeted, int], None]:
    """CMA-ES in [0, 1]^d (popsize 16); seeded: the mean starts at the best of 32 start candidates."""

    def run(bp: Budgeted, seed: int) -> None:
        from cmaes import CMA

        rng = np.random.default_rng(seed)
        span = bp.upper - bp.lower
        mean = np.full(bp.n_var, 0.5)
        if seeded:
            x0 = _start(bp, 32, True, rng)
            f0 = bp.evaluate(x0).F
            if np.isfinite(f0).any():
                mean = np.clip((x0[int(np.argmin(f0))] - bp.lower) / span, 0.0, 1.0)
        opt = CMA(mean=mean, sigma=0.3 if not seeded else 0.1, bounds=np.array([[0.0, 1.0]] * bp.n_var),
                  seed=seed, population_size=16)
        while not bp.exhausted:
            if opt.should_stop():
                opt = CMA(mean=rng.uniform(0, 1, bp.n_var), sigma=0.3, bounds=np.array([[0.0, 1.0]] * bp.n_var),
                          seed=int(rng.integers(2**31)), population_size=16)
            zs = np.array([opt.ask() for _ in range(opt.population_size)])
            f = bp.evaluate(bp.lower + zs * span).F
            opt.tell([(z, float(v) if np.isfinite(v) else PENALTY) for z, v in zip(zs, f, strict=True)])

    return run


def methods(scenario: Scenario) -> dict[str, Callable[[Budgeted, int], None]]:
    """Every compared method by name (project ones first)."""
    from planner.optim import NAMES

    out: dict[str, Callable[[Budgeted, int], None]] = {
        "acor-paper": run_project("acor", scenario),
        "acor-budget": run_project("acor", scenario, counting="budget"),
        "acor-budget-p0": run_project("acor", scenario, counting="budget", heuristic_percent=0.0),
        "pso": run_project("pso", scenario),
    }
    for extra in NAMES:
        if extra not in ("acor", "pso"):
            out[extra] = run_project(extra, scenario)
    out.update({
        "random": run_random, "heuristic-only": run_heuristic_only,
        "mealpy-acor": mealpy_method("acor", False), "mealpy-acor+h": mealpy_method("acor", True),
        "mealpy-pso": mealpy_method("pso", False), "mealpy-pso+h": mealpy_method("pso", True),
        "pymoo-de": pymoo_de(False), "pymoo-de+h": pymoo_de(True),
        "cmaes": cma_es(False), "cmaes+h": cma_es(True),
    })
    return out


def timed(run: Callable[[Budgeted, int], None], bp: Budgeted, seed: int) -> float:
    t0 = time.perf_counter()
    run(bp, seed)
    return time.perf_counter() - t0


__all__ = ["ACOR", "PSO", "Budgeted", "methods", "timed"]
