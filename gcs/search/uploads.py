"""Mission uploads of the closed-loop runner within each vehicle's capacity (a mixin of ``SearchRun``).

Kept apart from :mod:`gcs.search.runner` (telemetry, planning, the run itself): appended missions while they
fit, the rolling window of :mod:`gcs.mission.window` (bridge, ``MISSION_SET_CURRENT``, window) when
they do not, the capacity learned from ``NO_SPACE``, and the per-vehicle failure counts the verdict
(:mod:`gcs.search.verdict`) reads.
"""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING, Any

from gcs.mission.fleet_upload import upload_vehicle
from gcs.mission.mav_codes import MAV_CMD_NAV_WAYPOINT
from gcs.mission.transfer import set_current
from gcs.mission.upload_report import RetryPolicy, UploadProgress, VehicleStatus
from gcs.mission.window import Roll, fit, is_nav, plan_roll, renumber
from gcs.protocol.items import MissionItemInt
from gcs.search.clock import loop_time
from gcs.search.records import SentUpload

if TYPE_CHECKING:
    from gcs.geo.local_frame import LocalFrame
    from gcs.search.records import RunOptions, RunRecord, VehicleRuntime


class WindowedUploads:
    """Upload methods of :class:`gcs.search.runner.SearchRun` (it provides the attributes below)."""

    opts: RunOptions
    record: RunRecord
    frame: LocalFrame
    upload_progress: dict[str, float]

    def _emit(self, kind: str, message: str, vehicle: str | None = None, **data: Any) -> None:
        raise NotImplementedError

    def capacity(self, v: VehicleRuntime) -> int:
        """Most items ``v`` may hold: ``max_mission_items``, or less once a NO_SPACE taught us its capacity."""
        cap = self.opts.max_mission_items
        return cap if v.capacity_learned is None else min(cap, v.capacity_learned)

    async def _send(self, v: VehicleRuntime, items: list[MissionItemInt], label: str,
                    fence: list[MissionItemInt] | None = None) -> bool:
        """Upload ``items`` (and ``fence``) with :func:`gcs.mission.fleet_upload.upload_vehicle`: retries with
        exponential backoff (ArduPlane's NO_SPACE at boot, timeouts, loss), a lost final ACK settled by
        download; the reason is reported when it fails.  A NO_SPACE for a list longer than one the
        vehicle accepted before is not retried: it teaches the vehicle's capacity (``count - 1``)."""
        retry = RetryPolicy(max_attempts=self.opts.upload_attempts, initial_backoff_s=self.opts.upload_backoff_s)

        def progress(p: UploadProgress) -> None:
            self.upload_progress[v.name] = p.fraction

        res = await upload_vehicle(
            v.link, items, fence, name=v.name, upload_config=self.opts.transfer, retry=retry, verify=False,
            heartbeat_timeout_s=self.opts.upload_heartbeat_wait_s, on_progress=progress,
            no_space_final_above=v.max_accepted or None,
        )
        v.upload_retries += res.upload_retries
        if res.ok:
            v.onboard = list(items)
            n_sent = 1 + sum(1 for u in self.record.uploads if u.vehicle == v.name)
            self.record.uploads.append(SentUpload(v.name, n_sent, list(items), list(fence or ()), label))
            v.max_accepted = max(v.max_accepted, len(items))
            v.max_items_onboard = max(v.max_items_onboard, len(items))
            v.consecutive_upload_failures = 0
            # truthful: these uploads are not read back ("uploaded", not "uploaded and verified")
            self._emit("uploaded", f"{v.name}: {label} uploaded ({len(items)} items; {res.summary()})", v.name,
                       items=len(items), retries=res.upload_retries, verified=res.verified)
            return True
        if res.status is VehicleStatus.NO_SPACE and v.max_accepted and len(items) > v.max_accepted:
            # max_accepted <= capacity < len(items): take the middle (bisection over the refusals, so a
            # few round trips find it; it may stay a little under the real capacity, never over it)
            v.capacity_learned = min(v.capacity_learned or len(items), (v.max_accepted + len(items)) // 2)
            self._emit("state", f"{v.name}: {len(items)} items refused with NO_SPACE after {v.max_accepted} were "
                       f"accepted: capacity taken as {v.capacity_learned}", v.name, capacity=v.capacity_learned)
            return False  # not a failure yet: :meth:`_upload` tries again within the capacity learned
        self._count_failure(v, f"{label} failed ({res.summary()})", res.status.value)
        return False

    def _count_failure(self, v: VehicleRuntime, message: str, reason: str) -> None:
        v.upload_failures += 1
        v.consecutive_upload_failures += 1
        v.max_consecutive_upload_failures = max(v.max_consecutive_upload_failures, v.consecutive_upload_failures)
        self._emit("upload_failed", f"{v.name}: {message}; will retry with the next segment", v.name,
                   reason=reason, consecutive=v.consecutive_upload_failures)

    async def _upload(self, v: VehicleRuntime, label: str, fence: list[MissionItemInt] | None = None) -> bool:
        """Put ``v.mission`` on the vehicle within its capacity: appended as it is while it fits, else as a
        re-based window (:meth:`_roll`), else cut to what fits (:func:`gcs.mission.window.fit`; the rest
        follows when the window can roll); again at once while NO_SPACE refusals teach a smaller capacity."""
        for _ in range(12):  # again while NO_SPACE refusals teach a smaller capacity
            cap = self.capacity(v)
            learned = v.capacity_learned
            if len(v.mission) <= cap:
                ok = await self._send(v, list(v.mission), label, fence)
            elif v.uploaded_len == 0:
                ok = await self._send(v, fit(v.mission, cap), f"{label} (cut to {cap} items)", fence)
            else:
                ok = await self._roll(v, label, cap)
            if ok or v.capacity_learned == learned:
                return ok
        self._count_failure(v, f"{label} failed: still refused with NO_SPACE at {len(v.onboard)} items", "NoSpace")
        return False

    async def _roll(self, v: VehicleRuntime, label: str, cap: int) -> bool:
        """Re-base the mission on the vehicle to a window of at most ``cap`` items (:mod:`gcs.mission.window`):
        bridge upload, ``MISSION_SET_CURRENT`` to the copy of the item flown, window upload.  When no roll
        is possible yet, the mission is extended as far as ``cap`` allows."""
        roll = plan_roll(v.onboard, v.mission, v.current_seq, cap)
        if isinstance(roll, str):
            cut = fit(v.mission, cap)
            nav_on = sum(1 for it in v.onboard if is_nav(it))
            if sum(1 for it in cut if is_nav(it)) > nav_on:
                return await self._send(v, cut, f"{label} (cut to {len(cut)} items: {roll})")
            self._count_failure(v, f"{label}: window not rolled now ({roll})", "window")
            return False
        v.seqmap.begin(roll.dropped, roll.prefix_end)
        if not await self._send(v, list(roll.bridge), f"{label}: bridge for a {len(roll.window)}-item window"):
            v.seqmap.abort()
            return False
        target = await self._set_current_copy(v, roll)
        if target is None:
            v.seqmap.abort()  # the vehicle still flies the old numbering; the bridge keeps its rest intact
            self._count_failure(v, f"{label}: MISSION_SET_CURRENT to the re-based item was not confirmed", "window")
            return False
        v.rolls += 1
        window = list(roll.window)
        ok = await self._send(v, window, f"{label}: window (re-based by {roll.dropped}; item {target})")
        v.seqmap.commit()
        v.mission = renumber([v.mission[0], *v.mission[roll.dropped + 1:]])  # the whole plan, new numbering
        self.record.missions[v.name].append(list(window))
        if not ok:
            # the vehicle flies the rest copied to the bridge's first slots, up to the old final loiter there
            v.onboard = list(roll.bridge[: roll.prefix_end])
        return ok

    async def _set_current_copy(self, v: VehicleRuntime, roll: Roll) -> int | None:
        """Send the vehicle (bridge on board) to the window copy of the item it flies; ``None`` if refused.

        Not while it is about to reach that item (within two acceptance radii): a switch arriving just
        after it moved on would send it back to a waypoint it has passed.
        """
        t_end = loop_time() + 5.0
        while loop_time() < t_end and self._near_target(v):
            await asyncio.sleep(self.opts.poll_s)
        for _ in range(3):
            seq = v.current_seq
            if seq < roll.prefix_end:  # already in the new numbering
                return seq
            target = roll.new_seq(seq)
            out = await set_current(v.link, target, config=self.opts.transfer)
            if out.ok:
                self._emit("state", f"{v.name}: window re-based by {roll.dropped} items; item {seq} is now {target}",
                           v.name, seq=seq, new_seq=target)
                return target
        return None

    def _near_target(self, v: VehicleRuntime) -> bool:
        if not v.track.t_s or not 0 < v.current_seq < len(v.onboard):
            return False
        it = v.onboard[v.current_seq]
        if it.command != MAV_CMD_NAV_WAYPOINT:
            return False
        x, y = self.frame.to_local(it.x / 1e7, it.y / 1e7)
        d = math.hypot(float(x) - v.track.x_m[-1], float(y) - v.track.y_m[-1])
        return d < 2.0 * max(float(it.param2), 1.0)
