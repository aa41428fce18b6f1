"""Continuous ant colony optimisation, ACO_R (Socha & Dorigo 2008; paper Eqs. 10-14).

The archive holds the ``K`` best feasible solutions sorted by ``F``.  Each new
ant picks one archive solution ``k`` (a kernel) with probability ``P_k``
(Eq. 13) from the rank weights ``w_k`` (Eq. 14) and samples every variable
from ``N(mu_k, sigma_k)`` with (Eq. 12)::

    sigma_k^n = xi * sum_r |mu_k^n - mu_r^n| / (K - 1)

The paper prints Eq. 12 as a signed sum, which is zero for the median
solution and negative for others; like Socha & Dorigo we use the absolute
differences ``|mu_k - mu_r|``.  For periodic variables (angles) the difference
is wrapped to ``(-pi, pi]`` first, and samples are wrapped, never clipped.

``p`` percent of the initial archive and of each iteration's ``H`` ants come
from the problem's heuristic (Algorithm 1, lines 4 and 13) when it offers one.
Only feasible solutions enter the archive; like Algorithm 1 (lines 2 and 12),
an iteration keeps drawing full batches of ants (up to ``max_rounds``) until
it has ``K`` (initial archive) or ``H`` (iteration) feasible ones; with no
feasible ant at all after ``2 * max_rounds`` initial batches it raises
:class:`~planner.optim.base.NoFeasibleSolution`.

Counting (``counting``) and the budget (``max_evaluations``):

- ``"paper"`` (default, today's plans bit for bit): the redraw rule above, so
  an iteration costs ``H`` to ``max_rounds * H`` evaluations and a run with
  ``MaxIterations(n)`` (the archive is iteration 0, then ``n - 1`` ant
  iterations) spends 2-2.5x the nominal ``K + H * n`` on our segment problems.
- ``"budget"``: every iteration is exactly one batch of ``H`` ants, feasible or
  not (infeasible ants simply cost their evaluation); only the initial archive
  is redrawn (batches of ``K``, up to ``max_rounds``) until it holds ``K``
  feasible solutions, as in paper counting (a thin archive makes Eq. 12's
  kernels collapse onto a few ants).  The run
  spends ``max_evaluations`` (default ``K + H * iterations``, i.e. the archive
  plus ``iterations`` ant batches) and stops there by itself.

In both modes every candidate passed to ``evaluate`` is counted in
``state.n_evaluations`` and, with ``max_evaluations`` set, never more than it
are asked for: the last batch is truncated and ``state.budget_exhausted`` ends
:func:`~planner.optim.base.minimize`.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numba
import numpy as np
from numpy.typing import NDArray

from planner.optim.base import AlgorithmState, NoFeasibleSolution, Problem

FloatArray = NDArray[np.float64]


def rank_weights(k: int, q: float) -> FloatArray:
    """Eq. 14 for ranks ``1..k``.

    Examples
    --------
    >>> w = rank_weights(5, 0.1)
    >>> bool(w[0] > w[1] > w[4])
    True
    """
    r = np.arange(k, dtype=np.float64)
    return np.asarray(
        np.exp(-(r**2) / (2.0 * q * q * k * k)) / (q * k * math.sqrt(2.0 * math.pi)), dtype=np.float64
    )


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _sigma_kernel(x: Any, periodic: Any) -> Any:
    k, d = x.shape
    out = np.zeros((k, d))
    two_pi = 2.0 * math.pi
    for j in range(d):
        for a in range(k):
            for r in range(a + 1, k):
                diff = abs(x[a, j] - x[r, j])
                if periodic[j]:
                    if diff >= two_pi:  # archive angles are wrapped, so this is rare
                        diff = diff % two_pi
                    if diff > math.pi:
                        diff = two_pi - diff
                out[a, j] += diff
                out[r, j] += diff
    return out


def kernel_sigma(archive_x: FloatArray, xi: float, periodic: NDArray[np.bool_]) -> FloatArray:
    """Eq. 12 with absolute (and, for periodic variables, wrapped) differences.

    ``sigma_k^n = xi * sum_r |mu_k^n - mu_r^n| / (K - 1)``: the paper prints a
    signed sum; Socha & Dorigo use the absolute differences, as here.  O(K^2 d)
    in numba (one archive of K = 80 takes microseconds).

    Examples
    --------
    >>> a = np.array([[0.0, 3.0], [1.0, -3.0], [2.0, 3.1]])
    >>> np.round(kernel_sigma(a, 1.0, np.array([False, True])), 3).tolist()
    [[1.5, 0.192], [1.0, 0.233], [1.5, 0.142]]
    """
    x = np.ascontiguousarray(archive_x, dtype=np.float64)
    per = np.ascontiguousarray(np.broadcast_to(np.asarray(periodic, dtype=np.bool_), (x.shape[1],)))
    k = x.shape[0]
    return np.asarray(xi * _sigma_kernel(x, per) / max(k - 1, 1), dtype=np.float64)


class ACOR:
    """ACO_R with heuristic ants; ``ask``/``tell`` over whole batches."""

    def __init__(
        self,
        archive_size: int,
        new_solutions: int,
        xi: float,
        q: float,
        heuristic_percent: float,
        rng: np.random.Generator,
        max_rounds: int = 6,
        counting: Literal["paper", "budget"] = "paper",
        max_evaluations: int | None = None,
    ) -> None:
        if counting not in ("paper", "budget"):
            raise ValueError(f"counting: expected 'paper' or 'budget', got {counting!r}")
        if max_evaluations is not None and max_evaluations < 1:
            raise ValueError(f"max_evaluations must be >= 1, got {max_evaluations}")
        if archive_size < 2:
            raise ValueError(f"archive_size (K) must be >= 2, got {archive_size}")
        if new_solutions < 1:
            raise ValueError(f"new_solutions (H) must be >= 1, got {new_solutions}")
        self.K = archive_size
        self.H = new_solutions
        self.xi = xi
        self.q = q
        self.p = heuristic_percent / 100.0
        self.rng = rng
        self.max_rounds = max_rounds
        self.counting = counting
        self.max_evaluations = max_evaluations
        self.state = AlgorithmState()

    def setup(self, problem: Problem) -> None:
        self.problem = problem
        self.state = AlgorithmState()
        self.archive_x = np.empty((0, problem.n_var))
        self.archive_f = np.empty(0)
        self._round = 0
        self._found = 0
        self._iter_f: list[float] = []
        self._weights = rank_weights(self.K, self.q)

    def _heuristic(self, n: int) -> FloatArray:
        h = getattr(self.problem, "heuristic", None)
        if h is None or n <= 0:
            return self.problem.random(n, self.rng)
        return np.asarray(h(n, self.rng), dtype=np.float64)

    def ask(self) -> FloatArray:
        x = self._ask()
        if self.max_evaluations is not None:
            x = x[: max(self.max_evaluations - self.state.n_evaluations, 0)]  # the last batch, truncated
        return x

    def _ask(self) -> FloatArray:
        # Every round draws a full batch (K ants for the initial archive, H per
        # iteration); rounds repeat until enough of them were feasible.  Extra
        # feasible ants simply compete for the archive.
        if self.state.iteration == 0:
            n = self.K
            n_h = int(round(self.p * n))
            x = np.concatenate([self._heuristic(n_h), self.problem.random(n - n_h, self.rng)])
            return self.problem.repair(x)
        n = self.H
        n_h = int(round(self.p * n))
        return self.problem.repair(np.concatenate([self._heuristic(n_h), self._sample(n - n_h)]))

    def _sample(self, n: int) -> FloatArray:
        k = self.archive_x.shape[0]
        w = self._weights[:k]
        idx = self.rng.choice(k, size=n, p=w / w.sum())
        sigma = kernel_sigma(self.archive_x, self.xi, self.problem.periodic)
        mu = self.archive_x[idx]
        return np.asarray(mu + sigma[idx] * self.rng.standard_normal(mu.shape), dtype=np.float64)

    def tell(self, x: FloatArray, f: FloatArray) -> None:
        st = self.state
        st.n_evaluations += x.shape[0]
        spent = self.max_evaluations is not None and st.n_evaluations >= self.max_evaluations
        st.budget_exhausted = spent
        ok = np.isfinite(f)
        self._found += int(ok.sum())
        self._iter_f.extend(f[ok].tolist())
        ax = np.concatenate([self.archive_x, x[ok]])
        af = np.concatenate([self.archive_f, f[ok]])
        order = np.argsort(af, kind="stable")[: self.K]
        self.archive_x, self.archive_f = ax[order], af[order]
        self._round += 1
        target = self.K if st.iteration == 0 else self.H
        if self.counting == "budget":
            target = self.K if st.iteration == 0 else 0  # one batch per iteration, whatever its feasibility
        if self._found < target and self._round < self.max_rounds and not spent:
            return  # keep drawing ants for this iteration (Algorithm 1, lines 2 / 12)
        if self.archive_f.size == 0:
            if st.iteration == 0 and self._round < 2 * self.max_rounds and not spent:
                return
            raise NoFeasibleSolution("ACO_R: no feasible candidate found for the initial archive")
        if st.iteration == 0 and self.archive_f.size < 2 and not spent:
            return
        st.best_f = float(self.archive_f[0])
        st.best_x = self.archive_x[0].copy()
        st.best_f_history.append(st.best_f)
        st.f_history.append(np.asarray(self._iter_f))
        st.iteration += 1
        self._round = 0
        self._found = 0
        self._iter_f = []
