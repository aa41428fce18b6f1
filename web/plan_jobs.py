"""Planning jobs as the run service exposes them: submit, look up, cancel, the public view.

A mixin of :class:`web.service.RunService`; the jobs run in :mod:`web.planning`.
"""

from __future__ import annotations

from typing import Any

from web.errors import Conflict, Invalid, NotFound
from web.planning import PlanJob


class PlanJobs:
    """Planning jobs of the service (404/409/422 as :mod:`web.errors`)."""

    # ------------------------------------------------------------------ plans
    def start_plan(self, scenario_id: str, optimizer: str, seed: int) -> PlanJob:
        entry = self.scenario(scenario_id)
        try:
            return self.planner.submit(scenario_id, entry.scenario, optimizer, seed)
        except OverflowError as exc:
            raise Conflict(str(exc)) from None
        except ValueError as exc:
            raise Invalid([(("body", "optimizer"), str(exc))]) from None

    def plan(self, plan_id: str) -> PlanJob:
        job = self.planner.get(plan_id)
        if job is None:
            raise NotFound(f"plan {plan_id!r} not found")
        return job

    def plan_result(self, plan_id: str) -> dict[str, Any]:
        job = self.plan(plan_id)
        if job.status != "done" or job.result is None:
            raise Conflict(f"plan {plan_id!r} is {job.status}, no result" + (f": {job.error}" if job.error else ""))
        return job.result

    def cancel_plan(self, plan_id: str) -> PlanJob:
        job = self.plan(plan_id)
        if job.finished:
            raise Conflict(f"plan {plan_id!r} is already {job.status}")
        self.planner.cancel(plan_id)
        return job

    # ------------------------------------------------------------------ public views
    def plan_public(self, job: PlanJob, with_curves: bool = True) -> dict[str, Any]:
        with self.planner.lock:
            segs = list(job.segments)
            last = segs[-1] if segs else None
            d = {
                "id": job.id, "scenario_id": job.scenario_id, "optimizer": job.optimizer, "seed": job.seed,
                "status": job.status, "created_s": job.created_s, "started_s": job.started_s,
                "finished_s": job.finished_s, "error": job.error, "stop_reason": job.stop_reason,
                "progress": {
                    "segments_done": len(segs),
                    "segment": last["index"] if last else None,
                    "iteration": last["iterations_used"] if last else None,
                    "best_J": last["J"] if last else None,
                    "J": last["J"] if last else None, "ET": last["ET"] if last else None,
                    "CB": last["CB"] if last else None,
                    "remaining_mass": last["remaining_mass_end"] if last else None,
                },
                "segments": segs if with_curves else [
                    {k: v for k, v in s.items() if k != "best_J_per_iteration"} | {"best_J_per_iteration": []}
                    for s in segs],
                "result_url": f"/plans/{job.id}/result" if job.status == "done" else None,
            }
        return d

