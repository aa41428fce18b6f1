"""Particle swarm optimisation baseline (paper Table 5) on the same ask/tell contract.

Velocity update ``v = w v + c1 r1 (p_best - x) + c2 r2 (g_best - x)`` with an
inertia ``w`` damped by ``inertia_damping`` each iteration, velocities limited
to 10 % of each variable's range, periodic variables' differences wrapped and
positions wrapped (angles) or reflected (bounded variables) by the problem's
``repair``.  Infeasible particles get ``F = inf`` and never become a personal
or global best.  Iteration 0 is the random initial swarm, so ``MaxIterations(n)``
spends exactly ``swarm_size * n`` evaluations (the swarm plus ``n - 1`` moves).
With ``max_evaluations`` the last move is truncated to the particles the budget
still pays for (the run ends there, so the rest are never evaluated) and ``state.budget_exhausted``
ends :func:`~planner.optim.base.minimize`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from planner.optim.base import AlgorithmState, Problem

FloatArray = NDArray[np.float64]


class PSO:
    def __init__(
        self,
        swarm_size: int,
        inertia: float,
        inertia_damping: float,
        personal_coeff: float,
        global_coeff: float,
        rng: np.random.Generator,
        max_evaluations: int | None = None,
    ) -> None:
        if max_evaluations is not None and max_evaluations < 1:
            raise ValueError(f"max_evaluations must be >= 1, got {max_evaluations}")
        if swarm_size < 2:
            raise ValueError(f"swarm_size must be >= 2, got {swarm_size}")
        self.n = swarm_size
        self.w0 = inertia
        self.damping = inertia_damping
        self.c1 = personal_coeff
        self.c2 = global_coeff
        self.rng = rng
        self.max_evaluations = max_evaluations
        self.state = AlgorithmState()

    def setup(self, problem: Problem) -> None:
        self.problem = problem
        self.state = AlgorithmState()
        self.w = self.w0
        span = problem.upper - problem.lower
        self.vmax = 0.1 * span
        self.x = problem.random(self.n, self.rng)
        self.v = np.zeros_like(self.x)
        self.pbest_x = self.x.copy()
        self.pbest_f = np.full(self.n, np.inf)

    def _delta(self, a: FloatArray, b: FloatArray) -> FloatArray:
        d = a - b
        return np.where(self.problem.periodic, (d + math.pi) % (2 * math.pi) - math.pi, d)

    def ask(self) -> FloatArray:
        x = self._ask()
        if self.max_evaluations is not None:
            x = x[: max(self.max_evaluations - self.state.n_evaluations, 0)]
        return x

    def _ask(self) -> FloatArray:
        if self.state.iteration == 0 and self.state.n_evaluations == 0:
            return self.x
        g = self.state.best_x if self.state.best_x is not None else self.pbest_x[0]
        r1 = self.rng.random(self.x.shape)
        r2 = self.rng.random(self.x.shape)
        self.v = (
            self.w * self.v
            + self.c1 * r1 * self._delta(self.pbest_x, self.x)
            + self.c2 * r2 * self._delta(g[None, :], self.x)
        )
        self.v = np.clip(self.v, -self.vmax, self.vmax)
        self.x = self.problem.repair(self.x + self.v)
        self.w *= self.damping
        return self.x

    def tell(self, x: FloatArray, f: FloatArray) -> None:
        st = self.state
        st.n_evaluations += x.shape[0]
        st.budget_exhausted = self.max_evaluations is not None and st.n_evaluations >= self.max_evaluations
        m = x.shape[0]  # < swarm_size only for a truncated last batch
        better = np.zeros(self.n, dtype=bool)
        better[:m] = f < self.pbest_f[:m]
        self.pbest_x[better] = x[better[:m]]
        self.pbest_f[better] = f[better[:m]]
        i = int(np.argmin(self.pbest_f))
        if np.isfinite(self.pbest_f[i]) and self.pbest_f[i] < st.best_f:
            st.best_f = float(self.pbest_f[i])
            st.best_x = self.pbest_x[i].copy()
        if st.best_x is None and st.iteration >= 0:
            # no feasible particle yet: keep the swarm moving, record nothing
            st.f_history.append(f[np.isfinite(f)])
            st.best_f_history.append(float("inf"))
            st.iteration += 1
            return
        st.best_f_history.append(st.best_f)
        st.f_history.append(f[np.isfinite(f)])
        st.iteration += 1
