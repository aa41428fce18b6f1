"""A vehicle's committed mission list as others see it: its opaque id and the change event.

The vehicle side (:class:`gcs.protocol.server.MissionServer`) reports every replaced
list as a :class:`MissionChanged` and names each list with :func:`mission_opaque_id`
(the id sent in ``MISSION_ACK``/``MISSION_COUNT``).  They live apart from the server's
state machine because the flight sim (``sitl_stub``) and the tests consume them without
caring how the upload protocol reached the list.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

from gcs.protocol.items import MissionItemInt

__all__ = ["MissionChanged", "mission_opaque_id"]

_ITEM_STRUCT = struct.Struct("<HBHBBddddiidB")  # doubles: any Python float packs


@dataclass(frozen=True, slots=True)
class MissionChanged:
    """A list of the vehicle was replaced (upload accepted, or cleared).

    Parameters
    ----------
    mission_type
        Which list changed.
    items
        The new list (empty when cleared).
    opaque_id
        New mission id, as sent in ``MISSION_ACK``/``MISSION_COUNT``.
    time_s
        ``now`` of the change.
    cleared
        ``True`` for ``MISSION_CLEAR_ALL`` or ``MISSION_COUNT(0)``.
    partner
        ``(system, component)`` of the GCS that caused the change.
    """

    mission_type: int
    items: tuple[MissionItemInt, ...]
    opaque_id: int
    time_s: float
    cleared: bool
    partner: tuple[int, int]



def mission_opaque_id(mission_type: int, items: Sequence[MissionItemInt]) -> int:
    """Deterministic non-zero 32-bit id of a mission (CRC32 of its items).

    Examples
    --------
    >>> mission_opaque_id(0, []) == mission_opaque_id(0, [])
    True
    >>> mission_opaque_id(0, []) != mission_opaque_id(1, [])
    True
    """
    crc = zlib.crc32(bytes([mission_type & 0xFF]))
    for it in items:
        packed = _ITEM_STRUCT.pack(
            it.seq & 0xFFFF,
            it.frame & 0xFF,
            it.command & 0xFFFF,
            it.current & 0xFF,
            it.autocontinue & 0xFF,
            it.param1,
            it.param2,
            it.param3,
            it.param4,
            it.x,
            it.y,
            it.z,
            it.mission_type & 0xFF,
        )
        crc = zlib.crc32(packed, crc)
    return crc or 1


