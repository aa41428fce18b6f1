"""Build a named optimiser from a scenario's ``acor``/``pso`` blocks, with its evaluation budget.

Why one place: the planner (:func:`planner.search.make_algorithm`), the tests
and ``benchmarks/optimizer_peers.py`` must give an optimiser the same budget.

Iteration and budget semantics (also in the README):

- ``acor`` with ``counting: paper`` and no ``max_evaluations`` is the paper's
  ACO_R exactly as planned before budgets existed: ``MaxIterations(iterations)``
  where the archive is iteration 0, and each iteration redraws ants until ``H``
  are feasible, so the evaluations spent are not ``K + H x iterations``.
- ``acor`` with ``counting: budget`` spends exactly ``max_evaluations`` (default
  ``K + H x iterations``: the archive plus ``iterations`` single batches).
- ``acor+`` (:class:`~planner.optim.acor_plus.ACORPlus`, the ``acor`` block's K, H, xi, q, p)
  always spends exactly the ``acor`` budget, ``max_evaluations`` or ``K + H x iterations``.
- ``pso`` spends ``swarm_size x iterations`` (the swarm is iteration 0), or
  ``max_evaluations`` when set.

Every candidate handed to ``evaluate`` counts; ``max_evaluations`` is never
exceeded (the last batch is truncated).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, get_args

import numpy as np

from planner.optim.acor import ACOR
from planner.optim.acor_plus import ACORPlus
from planner.optim.base import Algorithm
from planner.optim.pso import PSO

if TYPE_CHECKING:
    from planner.scenario import AcorSettings, PsoSettings

OptimizerName = Literal["acor", "pso", "acor+"]
"""The optimisers' names: the one list the CLI, Monte Carlo, the closed loop and the web panel accept."""
NAMES: tuple[str, ...] = get_args(OptimizerName)
UNBOUNDED_ITERATIONS = 1_000_000  # budgeted runs end on their budget, not on this


def acor_budget(a: AcorSettings) -> int | None:
    """Evaluations one ``acor`` run may spend (``None``: paper counting, no cap).

    Examples
    --------
    >>> from planner.scenario import AcorSettings
    >>> acor_budget(AcorSettings(archive_size=80, new_solutions=30, iterations=40, counting="budget"))
    1280
    >>> acor_budget(AcorSettings()) is None
    True
    """
    if a.max_evaluations is not None:
        return a.max_evaluations
    if a.counting == "budget":
        return a.archive_size + a.new_solutions * a.iterations
    return None


def build_algorithm(
    name: str, acor: AcorSettings, pso: PsoSettings, rng: np.random.Generator
) -> tuple[Algorithm, int]:
    """The optimiser ``name`` and the iteration count for ``MaxIterations``."""
    if name == "acor":
        a = acor
        budget = acor_budget(a)
        algo = ACOR(a.archive_size, a.new_solutions, a.xi, a.q, a.heuristic_percent, rng,
                    counting=a.counting, max_evaluations=budget)
        return algo, a.iterations if a.counting == "paper" else UNBOUNDED_ITERATIONS
    if name == "acor+":
        a = acor
        budget_plus = a.max_evaluations or a.archive_size + a.new_solutions * a.iterations
        plus = ACORPlus(a.archive_size, a.new_solutions, a.xi, a.q, a.heuristic_percent, rng, budget_plus)
        return plus, UNBOUNDED_ITERATIONS
    if name == "pso":
        p = pso
        algo_p = PSO(p.swarm_size, p.inertia, p.inertia_damping, p.personal_coeff, p.global_coeff, rng,
                     max_evaluations=p.max_evaluations)
        return algo_p, p.iterations if p.max_evaluations is None else UNBOUNDED_ITERATIONS
    raise ValueError(f"optimizer: expected one of {', '.join(NAMES)}, got {name!r}")
