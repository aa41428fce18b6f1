"""One study runner: independent plans as Dask tasks on a local or remote ``dask.distributed`` cluster.

A study (``mts-gcs montecarlo``, ``benchmarks/search_effectiveness.py``,
``benchmarks/closed_loop_detection.py``) is a list of :class:`StudyTask` - a
picklable function, its arguments, and the case and seed it stands for.
:func:`run_study` submits them to

* a ``distributed.LocalCluster`` by default: ``workers`` processes with one
  thread each (numba kernels hold the GIL-free hot loops, but the planner is
  written for one thread per process), each with a memory limit, the numba
  caches warmed once per worker by ``warmup`` before the first task; or
* an existing cluster, ``scheduler="tcp://HOST:PORT"`` (``dask scheduler`` +
  ``dask worker`` started elsewhere, with this package installed on the
  workers); or
* this process, ``workers=0`` (no Dask at all: for debugging and doctests).

Progress is one tqdm bar fed by Dask's futures as they complete.  Results are
returned by task key in the order the tasks were given, whatever order they
completed in, so aggregation downstream is order-independent and a study gives
the same table on 1 or N workers for the same seeds (only wall-clock columns
differ).  A task that raises - or whose worker dies, e.g. past its memory
limit - becomes a :class:`TaskFailure` naming its case and seed; the other
tasks complete.

Examples
--------
>>> outcome = run_study([StudyTask("a", divmod, (7, 2)), StudyTask("b", divmod, (1, 0), seed=3)],
...                     StudySettings(workers=0, progress=False))
>>> outcome.results
{'a': (3, 1)}
>>> [(f.key, f.seed, f.error) for f in outcome.failures]
[('b', 3, 'ZeroDivisionError: integer division or modulo by zero')]
"""

from __future__ import annotations

import logging
import time
import traceback
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from tqdm import tqdm

__all__ = ["StudyOutcome", "StudySettings", "StudyTask", "TaskFailure", "run_study"]


@dataclass(frozen=True)
class StudyTask:
    """One independent unit of a study.

    ``fn(*args)`` must be picklable (a module-level function; cloudpickle also
    ships functions of a script's ``__main__`` by value) and deterministic in
    its arguments (seeds travel in ``args``).  ``key`` is unique in the study;
    ``case`` and ``seed`` only describe the task in a failure report.
    """

    key: str
    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()
    case: Mapping[str, Any] = field(default_factory=dict)
    seed: int | None = None


@dataclass(frozen=True)
class TaskFailure:
    """A task that raised (``error`` = one line ``Type: message``, ``detail`` = the traceback)."""

    key: str
    case: Mapping[str, Any]
    seed: int | None
    error: str
    detail: str = ""

    def line(self) -> str:
        """One line for a person: which case and seed failed, and why."""
        case = ", ".join(f"{k}={v}" for k, v in self.case.items())
        seed = "" if self.seed is None else f" seed {self.seed}"
        return f"task {self.key}{seed}{' (' + case + ')' if case else ''} failed: {self.error}"


@dataclass(frozen=True)
class StudySettings:
    """Where and how a study runs.

    Attributes
    ----------
    workers : int
        Local worker processes (one thread each); ``0`` runs the tasks in this
        process without Dask.  Ignored with ``scheduler``.
    scheduler : str or None
        Address of an existing ``dask.distributed`` scheduler, e.g.
        ``"tcp://10.0.0.5:8786"``.
    memory_limit : str
        Per local worker, in Dask's notation (``"4GiB"``); a worker past it is
        restarted and its task reported failed.
    progress : bool
        Show the tqdm bar on stderr.
    desc : str
        The bar's label.
    connect_timeout_s : float
        How long to try to reach ``scheduler``.
    """

    workers: int = 2
    scheduler: str | None = None
    memory_limit: str = "4GiB"
    progress: bool = True
    desc: str = "study"
    connect_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 0:
            raise ValueError(f"workers: expected an integer >= 0, got {self.workers!r}")
        if self.scheduler is not None and not self.scheduler.strip():
            raise ValueError("scheduler: expected an address like tcp://HOST:PORT, got an empty string")


@dataclass(frozen=True)
class StudyOutcome:
    """What a study produced: ``results`` by key (tasks' order), ``failures`` in the tasks' order.

    ``startup_s`` is the cluster start (or connection) plus the per-worker warm-up, ``wall_s`` the time
    from the first submission to the last result.
    """

    results: dict[str, Any]
    failures: tuple[TaskFailure, ...]
    workers: int
    wall_s: float
    startup_s: float = 0.0


def _call(fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[bool, Any, str]:
    """Run one task on a worker; an exception comes back as data (its line and traceback)."""
    try:
        return True, fn(*args), ""
    except Exception as exc:  # noqa: BLE001 - a failed case is a result of the study, not its end
        return False, f"{type(exc).__name__}: {exc}".splitlines()[0], traceback.format_exc()


def _check_keys(tasks: Sequence[StudyTask]) -> None:
    seen: set[str] = set()
    for t in tasks:
        if t.key in seen:
            raise ValueError(f"tasks: key {t.key!r} given twice; every task needs its own key")
        seen.add(t.key)


def run_study(
    tasks: Sequence[StudyTask],
    settings: StudySettings,
    warmup: Callable[[], object] | None = None,
) -> StudyOutcome:
    """Run every task once (see the module docstring) and collect results and failures.

    Parameters
    ----------
    tasks : sequence of StudyTask
        Independent tasks with distinct keys.
    settings : StudySettings
        Local workers, a remote scheduler, or in-process.
    warmup : callable, optional
        Run once per worker before the tasks (e.g. compile or load numba
        kernels from the on-disk cache), so the first tasks do not pay for it.

    Returns
    -------
    StudyOutcome

    Raises
    ------
    ValueError
        Duplicate task keys.
    OSError
        The scheduler cannot be reached (message names the address).
    """
    _check_keys(tasks)
    t0 = time.perf_counter()
    done: dict[str, tuple[bool, Any, str]] = {}
    with tqdm(total=len(tasks), disable=not settings.progress, desc=settings.desc, unit="task") as bar:
        if settings.scheduler is None and settings.workers == 0:
            if warmup is not None:
                warmup()
            n_workers = 0
            t1 = time.perf_counter()
            for t in tasks:
                done[t.key] = _call(t.fn, t.args)
                bar.update(1)
            t2 = time.perf_counter()
        else:
            with _client(settings) as client:
                if warmup is not None:
                    client.run(warmup)
                n_workers = len(client.scheduler_info().get("workers", {}))
                t1 = time.perf_counter()
                done.update(_submit_all(client, tasks, bar))
                t2 = time.perf_counter()
    results: dict[str, Any] = {}
    failures: list[TaskFailure] = []
    for t in tasks:
        ok, value, detail = done[t.key]
        if ok:
            results[t.key] = value
        else:
            failures.append(TaskFailure(t.key, dict(t.case), t.seed, str(value), detail))
    return StudyOutcome(results, tuple(failures), n_workers, t2 - t1, t1 - t0)


def _submit_all(client: Any, tasks: Sequence[StudyTask], bar: tqdm[Any]) -> dict[str, tuple[bool, Any, str]]:
    from distributed import as_completed

    token = uuid.uuid4().hex[:12]  # keys unique per study: a long-lived cluster must not reuse old results
    futures = {client.submit(_call, t.fn, t.args, key=f"mts-{token}-{i}", pure=False): t.key
               for i, t in enumerate(tasks)}
    out: dict[str, tuple[bool, Any, str]] = {}
    for fut in as_completed(futures):
        key = futures[fut]
        if fut.status == "finished":
            out[key] = fut.result()
        else:  # the worker died (memory limit, crash) or the task was lost
            exc = fut.exception()
            out[key] = (False, f"{type(exc).__name__}: {exc}".splitlines()[0], "")
        bar.set_postfix_str(key)
        bar.update(1)
        fut.release()
    return out


@contextmanager
def _client(settings: StudySettings) -> Iterator[Any]:
    import dask
    from distributed import Client, LocalCluster

    if settings.scheduler is not None:
        try:
            client = Client(settings.scheduler, timeout=settings.connect_timeout_s)
        except (OSError, TimeoutError) as exc:
            raise OSError(f"scheduler: cannot reach {settings.scheduler}: {exc}") from None
        try:
            yield client
        finally:
            client.close()
        return
    # Worker processes may start process pools of their own (the closed-loop planner): not daemonic.
    with dask.config.set({"distributed.worker.daemon": False}):
        cluster = LocalCluster(
            n_workers=settings.workers, threads_per_worker=1, processes=True, memory_limit=settings.memory_limit,
            host="127.0.0.1", dashboard_address=None, silence_logs=logging.ERROR,
        )
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()
