"""Planning jobs: ``plan_mission`` (or the lawnmower baseline) in a worker process, one job at a time.

``POST /plans`` queues a :class:`PlanJob`; a single worker thread runs the queue,
each job in a fresh ``spawn`` process so the planner's CPU never competes for
the API process's GIL.  The process may use ``cpu_limit_s`` seconds of CPU
(``Settings.plan_cpu_limit_s``); past that the kernel stops it and the job fails
with "cpu limit" (the budget of :mod:`web.budget` is checked before, this is
the backstop for what a budget cannot foresee).  The child reports every planned segment over a pipe
(``on_segment``), then the whole plan as ``plan.json`` data
(:func:`gcs.files.plan.plan_to_dict`).  Cancelling terminates the child.

Progress is per segment: ``plan_mission`` has no per-iteration callback, so
``iteration`` is the number of iterations the last finished segment used and the
convergence curve (``best_J_per_iteration``) arrives with each segment.
"""

from __future__ import annotations

import math
import multiprocessing
import queue
import signal
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

from planner.optim import NAMES
from planner.scenario import Scenario

OPTIMIZERS = (*NAMES, "lawnmower", "expanding-square", "sector")  # planner.optim's list + the patterns


def finite_or_none(x: float) -> float | None:
    """JSON has no NaN/inf: those become ``None``.

    Examples
    --------
    >>> finite_or_none(1.5), finite_or_none(float("inf"))
    (1.5, None)
    """
    x = float(x)
    return x if math.isfinite(x) else None


def segment_summary(seg: Any) -> dict[str, Any]:
    """What the panel shows of one planned segment (a :class:`planner.search.SegmentPlan`)."""
    return {
        "index": int(seg.index),
        "t_start_s": float(seg.t_start_s),
        "t_end_s": float(seg.t_end_s),
        "J": finite_or_none(seg.J),
        "ET": finite_or_none(seg.ET),
        "CB": finite_or_none(seg.CB),
        "azimuth_deg": finite_or_none(seg.azimuth_deg),
        "iterations_used": int(seg.iterations_used),
        "converged_iteration": int(seg.converged_iteration),
        "best_J_per_iteration": [finite_or_none(v) for v in seg.best_J_per_iteration],
        "remaining_mass_end": finite_or_none(seg.remaining_mass_end),
    }


def limit_cpu(cpu_limit_s: float) -> None:
    """Let this process use ``cpu_limit_s`` more seconds of CPU, then the kernel ends it (SIGXCPU, SIGKILL 5 s later).

    Counted from now (the imports before are not the job's); a no-op where
    ``resource`` has no ``RLIMIT_CPU``.
    """
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return
    used = resource.getrusage(resource.RUSAGE_SELF)
    soft = math.ceil(used.ru_utime + used.ru_stime + cpu_limit_s)
    resource.setrlimit(resource.RLIMIT_CPU, (soft, soft + 5))


def _plan_child(scenario_json: str, optimizer: str, seed: int, conn: Connection, cpu_limit_s: float) -> None:
    """Body of the planning process (spawned: imports happen here, then the CPU limit starts)."""
    try:
        import numpy as np

        from gcs.files.plan import plan_to_dict
        from planner.lawnmower import plan_lawnmower
        from planner.search import plan_mission

        limit_cpu(cpu_limit_s)

        scenario = Scenario.model_validate_json(scenario_json)
        rng = np.random.default_rng(seed)
        conn.send(("started", None))
        if optimizer in ("lawnmower", "expanding-square", "sector"):
            from planner.baselines import plan_baseline

            plan = plan_lawnmower(scenario, rng, seed=seed) if optimizer == "lawnmower" \
                else plan_baseline(scenario, optimizer, seed=seed)
            for seg in plan.segments:
                conn.send(("segment", segment_summary(seg)))
        else:
            plan = plan_mission(scenario, optimizer, rng, seed=seed,
                                on_segment=lambda seg: conn.send(("segment", segment_summary(seg))))
        d = plan_to_dict(plan)
        d["stop_reason"] = plan.stop_reason
        conn.send(("done", d))
    except Exception as exc:  # noqa: BLE001 - reported to the job, the parent decides
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


@dataclass
class PlanJob:
    """One planning job (mutable; read its fields under :attr:`Planner.lock`)."""

    id: str
    scenario_id: str
    scenario: Scenario
    optimizer: str
    seed: int
    status: str = "queued"  # queued, running, done, failed, cancelled
    created_s: float = field(default_factory=time.time)
    started_s: float | None = None
    finished_s: float | None = None
    segments: list[dict[str, Any]] = field(default_factory=list)
    error: str | None = None
    result: dict[str, Any] | None = None
    stop_reason: str | None = None
    cancel: threading.Event = field(default_factory=threading.Event)

    @property
    def finished(self) -> bool:
        return self.status in ("done", "failed", "cancelled")


class Planner:
    """The job registry and its worker thread (see module docstring)."""

    def __init__(self, max_jobs: int = 100, on_change: Callable[[PlanJob, str], None] | None = None,
                 cpu_limit_s: float = 600.0) -> None:
        self.cpu_limit_s = cpu_limit_s
        self.lock = threading.Lock()
        self.jobs: dict[str, PlanJob] = {}
        self.max_jobs = max_jobs
        self.on_change = on_change
        self._queue: queue.Queue[PlanJob | None] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._ctx = multiprocessing.get_context("spawn")

    def start(self) -> None:
        self._thread = threading.Thread(target=self._work, name="mts-gcs-planner", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 10.0) -> None:
        with self.lock:
            for job in self.jobs.values():
                job.cancel.set()
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join(timeout_s)

    def submit(self, scenario_id: str, scenario: Scenario, optimizer: str, seed: int) -> PlanJob:
        """Queue a job; raises ``OverflowError`` when ``max_jobs`` unfinished-or-kept jobs exist."""
        if optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer: expected one of {', '.join(OPTIMIZERS)}, got {optimizer!r}")
        with self.lock:
            if len(self.jobs) >= self.max_jobs:
                # forget the oldest finished job; refuse when all are still queued or running
                done = [j for j in self.jobs.values() if j.finished]
                if not done:
                    raise OverflowError(f"{len(self.jobs)} planning jobs are queued or running")
                del self.jobs[min(done, key=lambda j: j.created_s).id]
            job = PlanJob(uuid.uuid4().hex[:12], scenario_id, scenario, optimizer, seed)
            self.jobs[job.id] = job
        self._queue.put(job)
        return job

    def _set(self, job: PlanJob, **kw: Any) -> None:
        with self.lock:
            for k, v in kw.items():
                setattr(job, k, v)
        if self.on_change is not None and "status" in kw:
            self.on_change(job, kw["status"])

    def _work(self) -> None:
        while True:
            job = self._queue.get()
            if job is None:
                return
            if job.cancel.is_set() or job.finished:
                if not job.finished:
                    self._set(job, status="cancelled", finished_s=time.time())
                continue
            try:
                self._run(job)
            except Exception as exc:  # noqa: BLE001 - a job failure never stops the worker
                self._set(job, status="failed", error=f"{type(exc).__name__}: {exc}", finished_s=time.time())

    def _run(self, job: PlanJob) -> None:
        parent, child = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(target=_plan_child, args=(job.scenario.model_dump_json(), job.optimizer,
                                                           job.seed, child, self.cpu_limit_s), daemon=True)
        self._set(job, status="running", started_s=time.time())
        proc.start()
        child.close()
        outcome: tuple[str, Any] | None = None
        try:
            while outcome is None:
                if job.cancel.is_set():
                    outcome = ("cancelled", None)
                    break
                if parent.poll(0.1):
                    try:
                        kind, data = parent.recv()
                    except EOFError:
                        proc.join(5.0)
                        outcome = ("error", self._ended(proc.exitcode))
                        break
                    if kind == "segment":
                        with self.lock:
                            job.segments.append(data)
                    elif kind in ("done", "error"):
                        outcome = (kind, data)
                elif not proc.is_alive() and not parent.poll(0):
                    outcome = ("error", self._ended(proc.exitcode))
        finally:
            if proc.is_alive():
                proc.terminate()
            proc.join(5.0)
            parent.close()
        kind, data = outcome
        now = time.time()
        if kind == "done" and isinstance(data, dict):
            self._set(job, result=data, stop_reason=data.get("stop_reason"))
            self._set(job, status="done", finished_s=now)
        elif kind == "cancelled":
            self._set(job, status="cancelled", finished_s=now)
        else:
            self._set(job, status="failed", error=str(data), finished_s=now)

    def _ended(self, exitcode: int | None) -> str:
        """Why the planning process ended without a result (``cpu limit`` when the kernel stopped it)."""
        if exitcode == -signal.SIGXCPU:
            return f"cpu limit: planning used more than {self.cpu_limit_s:g} s of CPU and was stopped"
        if exitcode == -signal.SIGKILL:
            return f"cpu limit ({self.cpu_limit_s:g} s, hard) or out of memory: the planning process was killed"
        return f"planning process ended (exit code {exitcode})"

    def get(self, job_id: str) -> PlanJob | None:
        with self.lock:
            return self.jobs.get(job_id)

    def list(self) -> list[PlanJob]:
        with self.lock:
            return sorted(self.jobs.values(), key=lambda j: j.created_s)

    def cancel(self, job_id: str) -> PlanJob | None:
        job = self.get(job_id)
        if job is not None and not job.finished:
            job.cancel.set()
            if job.status == "queued":
                self._set(job, status="cancelled", finished_s=time.time())
        return job
