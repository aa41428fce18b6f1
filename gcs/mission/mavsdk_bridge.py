"""MAVSDK 4.x ``MissionRaw`` as a second ground station, for interoperability tests and benchmarks.

Needs the ``mavsdk`` package (the ``test`` extra); it is imported when a
function here is called, so importing this module does not.

* :func:`to_mavsdk` / :func:`from_mavsdk` convert between
  :class:`gcs.protocol.MissionItemInt` and MAVSDK's ``MissionRaw.MissionItem``
  field by field (MAVSDK's item has the same 13 fields).
* :func:`mavsdk_vehicle` connects a MAVSDK instance in the ground-station
  configuration to one autopilot and yields its ``MissionRawAsync`` plugin.

What MAVSDK checks before it sends a mission (``UploadWorkItem::start`` in
``mavlink_mission_transfer_client.cpp``): the list is not empty, ``seq``
equals the list index, **the ``current`` fields sum to exactly 1**
(``CURRENT_INVALID`` otherwise) and every item has the transfer's
``mission_type``.  The same checks apply to geofence and rally uploads.

Examples
--------
>>> from gcs.protocol import MissionItemInt
>>> item = MissionItemInt(seq=0, frame=0, command=16, current=1, x=-353632620, y=1491652370, z=584.0)
>>> from_mavsdk(to_mavsdk([item])) == [item]
True
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator, Sequence
from dataclasses import dataclass
from typing import Any

from gcs.protocol import MissionItemInt

__all__ = ["MavsdkVehicle", "from_mavsdk", "mavsdk_vehicle", "to_mavsdk"]


def to_mavsdk(items: Sequence[MissionItemInt]) -> list[Any]:
    """Our items as ``mavsdk.plugins.mission_raw.MissionItem`` (same values, no checks)."""
    from mavsdk.plugins.mission_raw import MissionItem

    return [
        MissionItem(seq=it.seq, frame=it.frame, command=it.command, current=it.current,
                    autocontinue=it.autocontinue, param1=it.param1, param2=it.param2, param3=it.param3,
                    param4=it.param4, x=it.x, y=it.y, z=it.z, mission_type=it.mission_type)
        for it in items
    ]  # fmt: skip


def from_mavsdk(items: Sequence[Any]) -> list[MissionItemInt]:
    """MAVSDK ``MissionRaw.MissionItem`` values as :class:`MissionItemInt`."""
    return [
        MissionItemInt(seq=int(m.seq), frame=int(m.frame), command=int(m.command), current=int(m.current),
                       autocontinue=int(m.autocontinue), param1=float(m.param1), param2=float(m.param2),
                       param3=float(m.param3), param4=float(m.param4), x=int(m.x), y=int(m.y), z=float(m.z),
                       mission_type=int(m.mission_type))
        for m in items
    ]  # fmt: skip


@dataclass(frozen=True)
class MavsdkVehicle:
    """One autopilot as MAVSDK sees it.

    Attributes
    ----------
    system_id : int
        The autopilot's MAVLink system id.
    mission_raw : mavsdk.asyncio.plugins.mission_raw.MissionRawAsync
        Its ``MissionRaw`` plugin (upload/download/clear/set current).
    """

    system_id: int
    mission_raw: Any


@contextlib.asynccontextmanager
async def mavsdk_vehicle(url: str, timeout_s: float = 10.0) -> AsyncIterator[MavsdkVehicle]:
    """Connect MAVSDK (ground-station configuration) to the first autopilot heard on ``url``.

    Parameters
    ----------
    url : str
        A MAVSDK connection URL, e.g. ``udpout://127.0.0.1:14550`` (MAVSDK sends
        its heartbeat first: the right one for ``sitl_stub``, which answers the
        address it last heard from) or ``udpin://127.0.0.1:14550`` (listen).
    timeout_s : float
        How long to wait for the autopilot's heartbeat.

    Raises
    ------
    TimeoutError
        When no autopilot is heard on ``url`` within ``timeout_s``.
    """
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise TimeoutError(f"url: MAVSDK heard no autopilot on {url} within {timeout_s:g} s")
        plugin = MissionRawAsync(system)
        try:
            yield MavsdkVehicle(system_id=int(await system.get_system_id()), mission_raw=plugin)
        finally:
            plugin.destroy()
