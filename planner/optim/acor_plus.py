"""ACO_R+ : the paper's ACO_R on an exact evaluation budget, with a batched local search.

Why (``benchmarks/optimizer_peers.py``, issue 18): on the captured segment problems ACO_R stops
improving after a few hundred evaluations (its archive collapses onto one basin) and a good part of
every batch is spent far from the best.  ACO_R+ keeps the paper's machinery and adds:

1. **An exact budget** ``max_evaluations``: every candidate counts, the last batch is truncated.
2. **The paper's archive** (``K`` feasible ants from up to ``max_rounds`` batches, ``p`` % heuristic)
   and ACO_R iterations (one batch of ``H`` per iteration, Eqs. 12-14).
3. **Stagnation**: when ``stall_iterations`` ACO_R iterations improved the best by less than
   0.1 % together, a local search burst (up to ``burst_batches`` batches) runs around the archive's best;
   the following ``stall_iterations`` ACO_R iterations sample with every kernel's sigma floored at
   ``diversity_floor`` of the variable's range (a collapsed archive has sigma ~ 0, so widening
   ``xi`` alone does not help), so the archive can leave the basin the burst just polished
   (scenario II segment 4: median best J 71.9 -> 68.4 over 5 seeds at 1280 evaluations).
4. **Exploring ants**: ``explore_fraction`` of every iteration's ants are drawn from the same
   kernels with sigma floored at ``explore_floor`` of each range, so a basin the archive never
   reached can still be found late (scenario II segment 3, 5 seeds: the worst seeds' best J
   134/176 -> 129/125; the medians of the other problems within their seed noise).
5. **Final refinement**: the last ``refine_fraction`` of the budget is a local search around the best.
6. **Coordinate scans** (``scan_points``): every burst and the final refinement open with one batch of
   ``scan_points`` stratified points along each variable's *whole* range through the best (the other
   variables fixed).  Why (issue 18, third pass): on scenario II segment 3 and scenario I segments 0-1
   the collapsed archive (spread 0.1-2 % of each range) sat 10-90 % of the distance range away from
   the best known candidate, bearing and turn nearly equal; halving compass steps never cross that.
7. **Projected local moves** (``clip_local``): local-search and scan points are clipped onto the
   bounds of the non-periodic variables instead of reflected, so an optimum *on* a bound (the best
   known candidates of II-3, I-0 and I-1 have the azimuth at 89.4-90 of [30, 90] deg, I-0's distance at
   its upper bound) is reachable exactly.

Both measured on held-out seeds 100-129 (30 seeds, 7 problems + 3 ring2 ones, nominal budget;
``benchmarks/optimizer_variants.py``): mean gap of the median to the best known J 1.48 -> 0.95 %
(II-3 6.14 -> 3.02, I-1 0.43 -> 0.23, ring2-0 3.93 -> 3.00, ring2-1 1.87 -> 0.65; I-0 2.18 -> 2.31).

The local search is a batched compass (pattern) search: the ``2 d`` points ``best +- step_j e_j``
plus ``d`` random-direction points, evaluated as one batch (the batched ``evaluate`` is several
times cheaper per candidate than single calls); on improvement the best moves and the steps
double, otherwise they halve.  The first steps are the best kernel's Eq. 12 sigma, floored at
1 % of each variable's range.  Infeasible probes are cheap (the rollout exits at the first
violated step) and simply count.  Every feasible candidate (ACO_R or local) competes for the archive.

One iteration is one ``tell`` (a batch of ants or one local-search batch); iteration 0 is the archive.

Options measured on held-out seeds (``benchmarks/optimizer_variants.py``) and off by default because
they did not win there: ``local="cma"`` (bursts and refinement by :class:`~planner.optim.cma_local.LocalCMA`)
or ``"compass+cma"`` (CMA-ES refinement only), ``archive_fraction`` (stop redrawing the initial
archive once that share of the budget is spent), ``adaptive_heuristic`` (the heuristic ants' share
halves when they enter the archive less often than the kernels' ants, grows by 1.5 when more often),
``archive_local`` (that share of every archive redraw drawn around the feasible candidates found so
far, sigma ``archive_sigma`` of each range), ``scan_lines`` (random-direction lines added to each
scan), ``scan_bounds`` (each scan includes both bounds exactly); ``scan_points=0, clip_local=False``
is the second pass's ACO_R+.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from planner.optim.acor import kernel_sigma, rank_weights
from planner.optim.base import AlgorithmState, NoFeasibleSolution, Problem
from planner.optim.cma_local import LocalCMA

FloatArray = NDArray[np.float64]


class ACORPlus:
    """ACO_R with an exact budget, stagnation bursts of pattern search and a final refinement."""

    def __init__(
        self,
        archive_size: int,
        new_solutions: int,
        xi: float,
        q: float,
        heuristic_percent: float,
        rng: np.random.Generator,
        max_evaluations: int,
        max_rounds: int = 6,
        stall_iterations: int = 3,
        refine_fraction: float = 0.2,
        burst_batches: int = 6,
        diversity_floor: float = 0.05,
        explore_fraction: float = 0.2,
        explore_floor: float = 0.3,
        local: str = "compass",
        cma_popsize: int = 12,
        cma_stale: int = 8,
        cma_floor: float = 0.01,
        archive_fraction: float = 1.0,
        adaptive_heuristic: bool = False,
        scan_points: int = 16,
        clip_local: bool = True,
        archive_local: float = 0.0,
        archive_sigma: float = 0.1,
        scan_lines: int = 0,
        scan_bounds: bool = False,
    ) -> None:
        if archive_size < 2 or new_solutions < 1 or max_evaluations < 1:
            raise ValueError(f"ACORPlus: need archive_size >= 2, new_solutions >= 1, max_evaluations >= 1; got "
                             f"{archive_size}, {new_solutions}, {max_evaluations}")
        if not 0.0 <= refine_fraction < 1.0:
            raise ValueError(f"refine_fraction must be in [0, 1), got {refine_fraction}")
        self.K, self.H, self.xi, self.q = archive_size, new_solutions, xi, q
        self.p = heuristic_percent / 100.0
        self.rng = rng
        self.max_evaluations = max_evaluations
        self.max_rounds = max_rounds
        self.stall_iterations = stall_iterations
        self.refine_fraction = refine_fraction
        self.burst_batches = burst_batches
        self.diversity_floor = diversity_floor
        self.explore_fraction = explore_fraction
        self.explore_floor = explore_floor
        if local not in ("cma", "compass", "compass+cma"):
            raise ValueError(f"local: expected 'cma', 'compass' or 'compass+cma', got {local!r}")
        self.local = local
        self.cma_popsize = cma_popsize
        self.cma_stale = cma_stale
        self.cma_floor = cma_floor
        self.archive_fraction = archive_fraction
        self.adaptive_heuristic = adaptive_heuristic
        if scan_points < 0:
            raise ValueError(f"scan_points must be >= 0, got {scan_points}")
        self.scan_points = scan_points
        self.clip_local = clip_local
        self.archive_local = archive_local
        self.archive_sigma = archive_sigma
        self.scan_lines = scan_lines
        self.scan_bounds = scan_bounds
        self.state = AlgorithmState()

    def setup(self, problem: Problem) -> None:
        self.problem = problem
        self.state = AlgorithmState()
        self.archive_x = np.empty((0, problem.n_var))
        self.archive_f = np.empty(0)
        self._weights = rank_weights(self.K, self.q)
        self._round = 0
        self._found = 0
        self._aco_best: list[float] = []  # best J after each ACO_R iteration since the last burst
        self._diverse = 0  # ACO_R iterations left with a widened xi
        self._burst = 0  # local-search batches left in the current burst
        self._step: FloatArray | None = None
        self._span = np.asarray(problem.upper - problem.lower, dtype=np.float64)
        self._last_local = False
        self._p_iter = self.p  # heuristic share of an iteration's ants (adapted when adaptive_heuristic)
        self._n_h = 0  # heuristic rows at the head of the last ACO_R batch
        self._cma: LocalCMA | None = None
        self._cma_best = np.inf  # best J of the current CMA-ES run
        self._cma_stale = 0  # its generations without improvement
        self._scan_due = False  # a coordinate scan opens the next local phase
        self._scanned_refine = False  # the final refinement's scan was drawn
        self._last_scan = False

    # ---- proposals -------------------------------------------------------------------------
    def _heuristic(self, n: int) -> FloatArray:
        h = getattr(self.problem, "heuristic", None)
        if h is None or n <= 0:
            return self.problem.random(n, self.rng)
        return np.asarray(h(n, self.rng), dtype=np.float64)

    def _refining(self) -> bool:
        left = self.max_evaluations - self.state.n_evaluations
        return left <= self.refine_fraction * self.max_evaluations

    def ask(self) -> FloatArray:
        st = self.state
        if st.iteration == 0:
            n_h = int(round(self.p * self.K))
            n_l = int(round(self.archive_local * self.K)) if self.archive_f.size else 0
            x = np.concatenate([self._heuristic(n_h), self._near_feasible(n_l),
                                self.problem.random(self.K - n_h - n_l, self.rng)])
            self._last_local = False
        elif self._burst > 0 or self._refining():
            if self.scan_points and self._burst == 0 and not self._scanned_refine:
                self._scanned_refine, self._scan_due = True, True
            if self.scan_points and self._scan_due:
                self._scan_due = False
                x = self._scan_batch()
                self._last_scan = True
            else:
                x = self._local_batch()
                self._last_scan = False
            if self.clip_local:
                x = self._clip(x)
            self._last_local = True
        else:
            n_h = int(round(self._p_iter * self.H))
            self._n_h = n_h
            floor = self.diversity_floor if self._diverse > 0 else 0.0
            n_e = int(round(self.explore_fraction * self.H))
            x = np.concatenate([self._heuristic(n_h), self._sample(self.H - n_h - n_e, floor),
                                self._sample(n_e, self.explore_floor)])
            self._last_local = False
        x = self.problem.repair(x)
        return x[: max(self.max_evaluations - st.n_evaluations, 0)]

    def _sample(self, n: int, floor: float) -> FloatArray:
        k = self.archive_x.shape[0]
        w = self._weights[:k]
        idx = self.rng.choice(k, size=n, p=w / w.sum())
        sigma = np.maximum(kernel_sigma(self.archive_x, self.xi, self.problem.periodic), floor * self._span)
        mu = self.archive_x[idx]
        return np.asarray(mu + sigma[idx] * self.rng.standard_normal(mu.shape), dtype=np.float64)

    def _near_feasible(self, n: int) -> FloatArray:
        """``n`` draws around feasible candidates found so far (uniformly chosen), sigma ``archive_sigma`` x range."""
        if n <= 0:
            return np.empty((0, self.problem.n_var))
        mu = self.archive_x[self.rng.integers(self.archive_x.shape[0], size=n)]
        return np.asarray(mu + self.archive_sigma * self._span * self.rng.standard_normal(mu.shape), dtype=np.float64)

    def _clip(self, x: FloatArray) -> FloatArray:
        """Project the bounded (non-periodic) variables onto their bounds instead of reflecting them."""
        lo, hi = np.asarray(self.problem.lower), np.asarray(self.problem.upper)
        per = np.asarray(self.problem.periodic, dtype=bool)
        return np.asarray(np.where(per, x, np.clip(x, lo, hi)), dtype=np.float64)

    def _scan_batch(self) -> FloatArray:
        """``scan_points`` points along each coordinate's whole range through the best, one batch.

        Why: on the captured problems the collapsed archive's best differs from the best known J's
        candidate mostly along one coordinate (the segment's distance, or the arrival turn) by 10-90 %
        of its range, with the other coordinates nearly equal; step-halving local search never gets
        there, a stratified scan of that line does.
        """
        best = self.archive_x[0]
        d, n = best.size, self.scan_points
        lo = np.asarray(self.problem.lower, dtype=np.float64)
        u = (np.arange(n)[None, :] + self.rng.uniform(size=(d, n))) / n  # stratified in [0, 1)
        pts = np.repeat(best[None, :], d * n, axis=0)
        for j in range(d):
            pts[j * n:(j + 1) * n, j] = lo[j] + u[j] * self._span[j]
            if self.scan_bounds and not self.problem.periodic[j] and n >= 2:
                pts[j * n, j], pts[(j + 1) * n - 1, j] = lo[j], lo[j] + self._span[j]
        if self.scan_lines:  # random lines through the best, +-1 range along a random unit direction
            v = self.rng.standard_normal((self.scan_lines, d))
            v /= np.linalg.norm(v, axis=1, keepdims=True)
            t = ((np.arange(n)[None, :] + self.rng.uniform(size=(self.scan_lines, n))) / n) * 2.0 - 1.0
            extra = best[None, None, :] + t[:, :, None] * v[:, None, :] * self._span[None, None, :]
            pts = np.concatenate([pts, extra.reshape(-1, d)])
        return pts

    def _start_step(self) -> FloatArray:
        sig = kernel_sigma(self.archive_x, self.xi, self.problem.periodic)[0]
        return np.asarray(np.maximum(sig, 1e-2 * self._span), dtype=np.float64)

    def _local_batch(self) -> FloatArray:
        use_cma = self.local == "cma" or (self.local == "compass+cma" and self._burst == 0)
        if use_cma:
            if self._cma is None:
                step = np.maximum(self._start_step(), self.cma_floor * self._span)
                self._cma = LocalCMA(self.archive_x[0], step, self.cma_popsize, self.rng,
                                     self.problem.periodic)
                self._cma_best, self._cma_stale = np.inf, 0
            return self._cma.ask()
        best = self.archive_x[0]
        d = best.size
        if self._step is None:
            self._step = self._start_step()
        step = self._step
        pts = [best + s * step[j] * np.eye(d)[j] for j in range(d) for s in (1.0, -1.0)]
        u = self.rng.standard_normal((d, d))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        pts.extend(best + u[i] * step for i in range(d))
        return np.asarray(pts, dtype=np.float64)

    # ---- learning --------------------------------------------------------------------------
    def tell(self, x: FloatArray, f: FloatArray) -> None:
        st = self.state
        st.n_evaluations += x.shape[0]
        spent = st.n_evaluations >= self.max_evaluations
        st.budget_exhausted = spent
        ok = np.isfinite(f)
        before = float(self.archive_f[0]) if self.archive_f.size else np.inf
        worst = float(self.archive_f[-1]) if self.archive_f.size >= self.K else np.inf
        if self.adaptive_heuristic and st.iteration > 0 and not self._last_local and self.p > 0:
            self._adapt_heuristic(f, worst)
        ax = np.concatenate([self.archive_x, x[ok]])
        af = np.concatenate([self.archive_f, f[ok]])
        order = np.argsort(af, kind="stable")[: self.K]
        self.archive_x, self.archive_f = ax[order], af[order]
        if st.iteration == 0:
            self._round += 1
            self._found += int(ok.sum())
            cheap = st.n_evaluations < self.archive_fraction * self.max_evaluations
            if self._found < self.K and self._round < self.max_rounds and not spent and cheap:
                return
            if self.archive_f.size == 0:
                if self._round < 2 * self.max_rounds and not spent:
                    return
                raise NoFeasibleSolution("ACO_R+: no feasible candidate found for the initial archive")
            if self.archive_f.size < 2 and not spent:
                return
        else:
            if self._last_local and self._last_scan:
                self._step = None  # the best may sit in a new basin: steps restart from its kernel
            elif self._last_local and self._cma is not None:
                self._cma_tell(x, f)
            elif self._last_local:
                self._adapt_step(bool(self.archive_f[0] < before))
            else:
                self._diverse = max(self._diverse - 1, 0)
                self._aco_best.append(float(self.archive_f[0]))
                n = self.stall_iterations
                if len(self._aco_best) > n and self._aco_best[-1] > self._aco_best[-1 - n] - 1e-3 * abs(
                        self._aco_best[-1 - n]):
                    self._aco_best.clear()  # less than 0.1 % better over the last n iterations: stalled
                    self._burst = self.burst_batches
                    self._scan_due = self.scan_points > 0
                    self._step = None
                    self._cma = None
        st.best_f = float(self.archive_f[0])
        st.best_x = self.archive_x[0].copy()
        st.best_f_history.append(st.best_f)
        st.f_history.append(np.asarray(f[ok]))
        st.iteration += 1

    def _adapt_step(self, improved: bool) -> None:
        assert self._step is not None
        self._step = self._step * (2.0 if improved else 0.5)
        if self._burst > 0:
            self._burst -= 1
            if self._burst == 0 or bool(np.all(self._step < 1e-4 * self._span)):
                self._burst = 0
                self._step = None
                self._diverse = self.stall_iterations

    def _cma_tell(self, x: FloatArray, f: FloatArray) -> None:
        assert self._cma is not None
        self._cma.tell(x, f)
        fb = float(np.min(f)) if f.size else np.inf
        if fb < self._cma_best - 1e-6 * abs(self._cma_best):
            self._cma_best, self._cma_stale = fb, 0
        else:
            self._cma_stale += 1
        converged = bool(np.all(self._cma.spread() < 1e-4 * self._span)) or self._cma_stale >= self.cma_stale
        if self._burst > 0:
            self._burst -= 1
            if self._burst == 0 or converged:
                self._burst = 0
                self._cma = None
                self._diverse = self.stall_iterations
        elif converged:
            self._cma = None  # the final refinement restarts at the archive's best

    def _adapt_heuristic(self, f: FloatArray, worst: float) -> None:
        """Give the heuristic ants the share they earn: their archive entry rate vs the kernels' ants'."""
        n_h = min(self._n_h, f.size)
        if n_h == 0:
            self._p_iter = min(self.p, self._p_iter * 2 + 1.0 / self.H)  # probe again
            return
        rate_h = float(np.mean(f[:n_h] < worst))
        rate_k = float(np.mean(f[n_h:] < worst)) if f.size > n_h else 0.0
        if rate_h < rate_k:
            self._p_iter *= 0.5
        elif rate_h > rate_k:
            self._p_iter = min(2 * self.p, self._p_iter * 1.5)
