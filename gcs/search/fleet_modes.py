"""What the driver tells the whole fleet at once: wait for it, arm it and switch it to AUTO, change its mode.

A mixin of :class:`gcs.search.runner.SearchRun` (it provides ``vehicles``, ``opts`` and ``_emit``);
these are the I/O behind the controller's ``Start`` and ``SetMode`` commands and the checks before
a run (a fixed-wing ArduPilot on every link, else :class:`gcs.search.records.RunError`).
"""

from __future__ import annotations

import asyncio
from typing import Any

from gcs.link.connection import LinkError
from gcs.search.records import RunError, RunOptions, VehicleRuntime

__all__ = ["FleetModes", "MAV_AUTOPILOT_ARDUPILOTMEGA", "MAV_TYPE_FIXED_WING"]

MAV_TYPE_FIXED_WING = 1
MAV_AUTOPILOT_ARDUPILOTMEGA = 3


class FleetModes:
    """Fleet-wide link commands of a run (see the module docstring)."""

    vehicles: list[VehicleRuntime]
    opts: RunOptions

    def _emit(self, kind: str, message: str, vehicle: str | None = None, **data: Any) -> None:
        raise NotImplementedError

    async def _wait_vehicles(self) -> None:
        async def one(v: VehicleRuntime) -> None:
            try:
                hb = await v.link.wait_heartbeat(timeout_s=self.opts.heartbeat_timeout_s)
            except LinkError:
                raise RunError(f"{v.name} ({v.link.url}): no heartbeat within "
                               f"{self.opts.heartbeat_timeout_s:g} s") from None
            if self.opts.require_fixed_wing and (
                hb.type != MAV_TYPE_FIXED_WING or hb.autopilot != MAV_AUTOPILOT_ARDUPILOTMEGA
            ):
                raise RunError(
                    f"{v.name} ({v.link.url}): expected a fixed-wing ArduPilot (MAV_TYPE 1, MAV_AUTOPILOT 3), "
                    f"heartbeat says type {hb.type}, autopilot {hb.autopilot}"
                )

        await asyncio.gather(*(one(v) for v in self.vehicles))

    async def _start_flying(self) -> None:
        """Arm every vehicle (retrying while ArduPlane's PreArm refuses), then switch all to AUTO at once."""

        async def arm(v: VehicleRuntime) -> None:
            hb = v.link.heartbeat
            if hb is None or hb.armed:
                return
            for _ in range(30):  # ArduPlane refuses to arm for ~15 s after boot (PreArm)
                ack = await v.link.arm()
                if ack.accepted:
                    return
                await asyncio.sleep(1.0)
            raise RunError(f"{v.name}: arming refused ({ack.result_name})")

        async def auto(v: VehicleRuntime) -> None:
            ack = await v.link.set_mode("AUTO", timeout_s=0.3, retries=10)
            if not ack.accepted:
                raise RunError(f"{v.name}: AUTO refused ({ack.result_name})")

        await asyncio.gather(*(arm(v) for v in self.vehicles))
        await asyncio.gather(*(auto(v) for v in self.vehicles))  # together: the formation starts as one

    async def _all_mode(self, mode: str, reason: str) -> bool:
        ok = True

        async def one(v: VehicleRuntime) -> None:
            nonlocal ok
            if not v.link.is_up:
                ok = False
                self._emit("error", f"{v.name}: link down, cannot command {mode}", v.name)
                return
            try:
                ack = await v.link.set_mode(mode, timeout_s=0.5, retries=4)
                if not ack.accepted:
                    ok = False
                    self._emit("error", f"{v.name}: {mode} refused ({ack.result_name})", v.name)
            except Exception as exc:  # noqa: BLE001 - report and keep going
                ok = False
                self._emit("error", f"{v.name}: {mode} command failed: {exc}", v.name)

        await asyncio.gather(*(one(v) for v in self.vehicles))
        self._emit("state", f"all vehicles told to {mode} ({reason})")
        return ok

    async def _all_loiter(self, reason: str) -> None:
        await self._all_mode("LOITER", reason)
