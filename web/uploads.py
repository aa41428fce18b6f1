"""Mission uploads and downloads of the service (per-vehicle progress).

A mixin of :class:`web.service.RunService`.
"""

from __future__ import annotations

import asyncio
import time
import uuid
from typing import Any

import numpy as np

from gcs.geo.local_frame import LocalFrame
from gcs.link.connection import LinkError
from gcs.mission.build import build_vehicle_mission
from gcs.mission.fence import build_fence
from gcs.mission.options import MissionOptions
from gcs.mission.transfer import download, upload
from gcs.protocol import MissionType, Result
from gcs.protocol.items import MissionItemInt
from planner.search import VEHICLES
from web.errors import Conflict, Invalid, NotFound, VehicleTimeout
from web.planning import PlanJob
from web.records import (
    UploadJob,
    VehicleUpload,
    item_dict,
)


class MissionUploads:
    """Mission upload jobs and on-board downloads."""

    # ------------------------------------------------------------------ missions
    def start_upload(self, plan_id: str, fence: bool) -> UploadJob:
        job = self.plan(plan_id)
        if job.status != "done" or job.result is None:
            raise Conflict(f"plan {plan_id!r} is {job.status}; upload needs a finished plan")
        self._check_origin(job.scenario)
        with self.lock:
            self._check_idle("upload")
            up = UploadJob(uuid.uuid4().hex[:12], plan_id, fence, vehicles={n: VehicleUpload(n) for n in VEHICLES})
            self._upload = up
            self._uploads[up.id] = up
            if len(self._uploads) > 100:
                del self._uploads[next(iter(self._uploads))]
        self.emit("upload", f"mission upload {up.id}: plan {plan_id} to {', '.join(VEHICLES)}"
                  + (" with fence" if fence else ""), data={"upload_id": up.id})
        self.engine.submit(self._upload_main(up, job))
        return up

    def upload_job(self, upload_id: str) -> UploadJob:
        up = self._uploads.get(upload_id)
        if up is None:
            raise NotFound(f"mission upload {upload_id!r} not found")
        return up

    def upload_jobs(self) -> list[UploadJob]:
        return list(self._uploads.values())

    async def _upload_main(self, up: UploadJob, job: PlanJob) -> None:
        plan = job.result
        assert plan is not None
        try:
            await self._ensure_vehicles(job.scenario, fresh=False, tlog_dir=None)
            frame = LocalFrame(self._connected_origin())
            opts = MissionOptions(speed_tolerance_m_s=2.0)
            fence_items: list[MissionItemInt] = []
            if up.fence:
                sc = job.scenario
                fence_items = build_fence(sc.area.width_m, sc.area.height_m, plan["grown_obstacles_m"], frame,
                                          sc.area.polygon_m)

            async def one(i: int, name: str) -> None:
                vu = up.vehicles[name]
                link = self._links[i]
                try:
                    await link.wait_heartbeat(timeout_s=10.0)
                except LinkError as exc:
                    vu.status, vu.detail = "failed", str(exc)
                    return
                rows = np.asarray(plan["trajectories"][name], dtype=np.float64)
                items = build_vehicle_mission(rows, frame, opts, include_takeoff=True, final_loiter=True)
                vu.items, vu.fence_items, vu.status = len(items), len(fence_items), "uploading"

                def progress(p: float) -> None:
                    vu.progress = p * (0.8 if fence_items else 1.0)

                out = await upload(link, items, mission_type=MissionType.MISSION, on_progress=progress,
                                   timeout_s=30.0)
                if out.result != Result.SUCCESS:
                    vu.status, vu.detail = "failed", f"mission: {out.result.name} {out.detail}".strip()
                    return
                if fence_items:
                    out = await upload(link, fence_items, mission_type=MissionType.FENCE,
                                       on_progress=lambda p: setattr(vu, "progress", 0.8 + 0.2 * p), timeout_s=30.0)
                    if out.result != Result.SUCCESS:
                        vu.status, vu.detail = "failed", f"fence: {out.result.name} {out.detail}".strip()
                        return
                vu.status, vu.progress = "done", 1.0

            await asyncio.gather(*(one(i, n) for i, n in enumerate(VEHICLES)))
            bad = [v for v in up.vehicles.values() if v.status != "done"]
            up.status = "failed" if bad else "done"
            for v in up.vehicles.values():
                if v.status == "done":
                    self.emit("uploaded", f"{v.vehicle}: plan {up.plan_id} uploaded ({v.items} items"
                              + (f", fence {v.fence_items}" if v.fence_items else "") + ")", v.vehicle)
                else:
                    self.emit("upload_failed", f"{v.vehicle}: upload of plan {up.plan_id} failed: {v.detail}",
                              v.vehicle)
        except Exception as exc:  # noqa: BLE001 - reported on the job
            up.status, up.error = "failed", f"{type(exc).__name__}: {exc}"
            self.emit("upload_failed", f"mission upload {up.id} failed: {up.error}")
        finally:
            up.finished_s = time.time()

    async def download(self, vehicle: str, kind: str) -> list[dict[str, Any]]:
        if vehicle not in VEHICLES:
            raise NotFound(f"vehicle {vehicle!r} not found (vehicles: {', '.join(VEHICLES)})")
        mtype = {"mission": MissionType.MISSION, "fence": MissionType.FENCE, "rally": MissionType.RALLY}.get(kind)
        if mtype is None:
            raise Invalid([(("query", "kind"), f"expected mission, fence or rally, got {kind!r}")])
        links = self._links
        if not links:
            raise Conflict("no vehicles connected yet (start a run or upload a plan first)")
        link = links[VEHICLES.index(vehicle)]
        if not link.is_up:
            raise Conflict(f"{vehicle}: link is {link.state.value}")

        async def go() -> Any:
            return await download(link, mission_type=mtype, timeout_s=15.0)

        try:
            out = await self.engine.run(go(), timeout_s=20.0)
        except (TimeoutError, LinkError) as exc:
            raise VehicleTimeout(f"{vehicle}: download failed: {exc or 'timeout'}") from None
        if out.result != Result.SUCCESS:
            if out.result == Result.TIMEOUT:
                raise VehicleTimeout(f"{vehicle}: download timed out {out.detail}".strip())
            raise Conflict(f"{vehicle}: download refused: {out.result.name} {out.detail}".strip())
        return [item_dict(it) for it in out.items]

    @staticmethod
    def upload_public(up: UploadJob) -> dict[str, Any]:
        return {"id": up.id, "plan_id": up.plan_id, "fence": up.fence, "status": up.status,
                "created_s": up.created_s, "finished_s": up.finished_s, "error": up.error,
                "vehicles": [{"vehicle": v.vehicle, "status": v.status, "progress": round(v.progress, 4),
                              "items": v.items, "fence_items": v.fence_items, "detail": v.detail}
                             for v in up.vehicles.values()]}

