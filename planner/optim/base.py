"""The optimiser contract (pymoo-style ask/tell) and the driver loop.

A :class:`Problem` evaluates a whole batch ``X[n, d]`` at once and returns an
object with an ``F`` array (``+inf`` for infeasible rows).  An
:class:`Algorithm` proposes batches with :meth:`ask` and learns from
:meth:`tell`; :func:`minimize` runs it until a :class:`Termination` says stop.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from planner.optim.termination import Termination

FloatArray = NDArray[np.float64]


class NoFeasibleSolution(RuntimeError):
    """No feasible candidate was found."""


class Evaluation(Protocol):
    @property
    def F(self) -> FloatArray: ...


class Problem(Protocol):
    """What the optimisers need from a problem."""

    n_var: int
    lower: FloatArray
    upper: FloatArray
    periodic: NDArray[np.bool_]

    def evaluate(self, x: FloatArray) -> Evaluation: ...

    def random(self, n: int, rng: np.random.Generator) -> FloatArray: ...

    def repair(self, x: FloatArray) -> FloatArray: ...


class HeuristicProblem(Problem, Protocol):
    def heuristic(self, n: int, rng: np.random.Generator) -> FloatArray: ...


@dataclass
class AlgorithmState:
    """Progress counters every algorithm keeps (read by terminations)."""

    iteration: int = 0
    n_evaluations: int = 0
    best_f: float = float("inf")
    best_x: FloatArray | None = None
    best_f_history: list[float] = field(default_factory=list)
    f_history: list[FloatArray] = field(default_factory=list)
    budget_exhausted: bool = False  # set by an algorithm whose evaluation budget is spent


class Algorithm(Protocol):
    state: AlgorithmState

    def setup(self, problem: Problem) -> None: ...

    def ask(self) -> FloatArray: ...

    def tell(self, x: FloatArray, f: FloatArray) -> None: ...


@dataclass(frozen=True)
class OptimizeResult:
    """Result of one optimisation run."""

    x: FloatArray
    f: float
    best_f_per_iteration: tuple[float, ...]
    f_per_iteration: tuple[FloatArray, ...]
    iterations: int
    n_evaluations: int

    def converged_iteration(self, rel_tol: float = 0.01) -> int:
        """First iteration whose best value is within ``rel_tol`` of the final best.

        Iteration 0 is the initial population/archive.
        """
        h = np.asarray(self.best_f_per_iteration)
        ok = np.abs(h - self.f) <= rel_tol * max(abs(self.f), 1e-12)
        return int(np.argmax(ok))


def minimize(problem: Problem, algorithm: Algorithm, termination: Termination) -> OptimizeResult:
    """Run ``algorithm`` on ``problem`` until ``termination``.

    Iteration 0 evaluates the initial population (``ask`` after ``setup``).
    The loop also stops once the algorithm reports its own evaluation budget
    spent (``state.budget_exhausted``), so a budgeted algorithm never needs a
    second termination object, and ``problem.evaluate`` is never called with an
    empty batch.
    """
    algorithm.setup(problem)
    termination.reset()
    while True:
        x = algorithm.ask()
        f = np.asarray(problem.evaluate(x).F, dtype=np.float64)
        algorithm.tell(x, f)
        if termination.update(algorithm.state) or algorithm.state.budget_exhausted:
            break
    st = algorithm.state
    if st.best_x is None:
        raise NoFeasibleSolution("the optimiser found no feasible solution")
    return OptimizeResult(
        x=np.array(st.best_x),
        f=float(st.best_f),
        best_f_per_iteration=tuple(st.best_f_history),
        f_per_iteration=tuple(st.f_history),
        iterations=st.iteration,
        n_evaluations=st.n_evaluations,
    )
