"""A small batched CMA-ES (Hansen's (mu/mu_w, lambda) with rank-one and rank-mu updates) for local phases.

Why (issue 18): on the captured segment problems the one method that beat ACO_R+ on a smooth
basin (scenario I segment 1) was CMA-ES, which learns the basin's scaling and correlations
(distance vs bearing, turn vs azimuth) that a compass search along the axes cannot.  ACO_R+ runs
this CMA-ES around its archive's best for its stagnation bursts and its final refinement; one
generation is one batch, so the batched ``evaluate`` stays cheap.

It works in coordinates scaled per variable by the start steps ``scale`` (``x = scale * u``), so
the start distribution is ``N(mean, diag(scale^2))`` and ``sigma`` starts at 1.  Infeasible rows
(``+inf``) are ranked last and take no part in the recombination: the weights are renormalised
over the feasible members of the best ``mu``; with fewer than two feasible rows the mean stays and
``sigma`` halves (the distribution was too wide for the feasible set).  The rest is the textbook
algorithm (Hansen 2016, "The CMA Evolution Strategy: A Tutorial", default parameters).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class LocalCMA:
    """One CMA-ES run started at ``mean`` with per-variable start steps ``scale``."""

    def __init__(self, mean: FloatArray, scale: FloatArray, popsize: int, rng: np.random.Generator,
                 periodic: NDArray[np.bool_] | None = None) -> None:
        n = mean.size
        self.periodic = np.zeros(n, dtype=bool) if periodic is None else np.asarray(periodic, dtype=bool)
        self.n, self.lam, self.rng = n, max(popsize, 4), rng
        self.scale = np.asarray(scale, dtype=np.float64)
        self.m = np.zeros(n)
        self.origin = np.asarray(mean, dtype=np.float64).copy()
        self.sigma = 1.0
        mu = self.lam // 2
        w = math.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
        self.w = w / w.sum()
        self.mu = mu
        self.mueff = 1.0 / float(np.sum(self.w**2))
        me = self.mueff
        self.cc = (4 + me / n) / (n + 4 + 2 * me / n)
        self.cs = (me + 2) / (n + me + 5)
        self.c1 = 2 / ((n + 1.3) ** 2 + me)
        self.cmu = min(1 - self.c1, 2 * (me - 2 + 1 / me) / ((n + 2) ** 2 + me))
        self.damps = 1 + 2 * max(0.0, math.sqrt((me - 1) / (n + 1)) - 1) + self.cs
        self.chi_n = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
        self.pc = np.zeros(n)
        self.ps = np.zeros(n)
        self.C = np.eye(n)
        self.B = np.eye(n)
        self.D = np.ones(n)
        self.generation = 0

    def ask(self) -> FloatArray:
        """``lambda`` candidates in the problem's coordinates (not repaired)."""
        z = self.rng.standard_normal((self.lam, self.n))
        u = self.m + self.sigma * (z * self.D) @ self.B.T
        return np.asarray(self.origin + u * self.scale, dtype=np.float64)

    def tell(self, x: FloatArray, f: FloatArray) -> None:
        """Update from the evaluated rows ``x`` (possibly fewer than asked, or repaired) and their ``f``."""
        du = np.asarray(x, dtype=np.float64) - self.origin
        du[:, self.periodic] = (du[:, self.periodic] + math.pi) % (2 * math.pi) - math.pi  # wrapped angles
        u = du / self.scale
        order = np.argsort(f, kind="stable")[: self.mu]
        ok = order[np.isfinite(f[order])]
        self.generation += 1
        if ok.size < 2:
            self.sigma *= 0.5
            return
        w = self.w[: ok.size] / self.w[: ok.size].sum()
        me = 1.0 / float(np.sum(w**2))
        y = (u[ok] - self.m) / self.sigma
        yw = w @ y
        self.m = self.m + self.sigma * yw
        inv_sqrt = self.B @ np.diag(1.0 / self.D) @ self.B.T
        cs, cc, n = self.cs, self.cc, self.n
        self.ps = (1 - cs) * self.ps + math.sqrt(cs * (2 - cs) * me) * (inv_sqrt @ yw)
        norm_ps = float(np.linalg.norm(self.ps))
        hsig = norm_ps / math.sqrt(1 - (1 - cs) ** (2 * self.generation)) / self.chi_n < 1.4 + 2 / (n + 1)
        self.pc = (1 - cc) * self.pc + (math.sqrt(cc * (2 - cc) * me) * yw if hsig else 0.0)
        rank_mu = (y * w[:, None]).T @ y
        delta = (1 - float(hsig)) * cc * (2 - cc)
        self.C = ((1 - self.c1 - self.cmu) * self.C + self.c1 * (np.outer(self.pc, self.pc) + delta * self.C)
                  + self.cmu * rank_mu)
        self.sigma *= math.exp(min(1.0, (cs / self.damps) * (norm_ps / self.chi_n - 1)))
        self.C = (self.C + self.C.T) / 2
        d2, self.B = np.linalg.eigh(self.C)
        self.D = np.sqrt(np.maximum(d2, 1e-20))

    def spread(self) -> FloatArray:
        """Each variable's current standard deviation, in the problem's units."""
        return np.asarray(self.sigma * np.sqrt(np.diag(self.C)) * self.scale, dtype=np.float64)
