"""Checks run on a mission before a single byte of it is sent.

An upload that fails these checks finishes at once with the matching
:class:`~gcs.protocol.result.Result` and sends nothing, mirroring MAVSDK's
``UploadWorkItem::start``.  The same checks keep pymavlink's ``pack`` from
raising ``struct.error`` in the driver for out-of-range wire values.

Rules
-----
* ``seq`` equals the list index (``INVALID_SEQUENCE``); at most 65535 items.
* Every item has the transfer's ``mission_type`` (``MISSION_TYPE_MISMATCH``).
* For ``MISSION`` type at most one item has ``current == 1``; ``current`` and
  ``autocontinue`` are 0 or 1 (``CURRENT_INVALID`` / ``INVALID``).
* ``frame`` fits uint8 and ``command`` uint16 (``UNSUPPORTED_FRAME`` /
  ``UNSUPPORTED``).
* ``param1``..``param4`` are not infinite (``INVALID_PARAM1``..``4``).  NaN
  is allowed: MAVLink uses it for "keep the current value" (e.g. yaw).
* ``z`` is finite (``INVALID_PARAM7``); ``x``/``y`` fit int32
  (``INVALID_PARAM5_X``/``INVALID_PARAM6_Y``), and for global frames
  latitude is within +-90 deg and longitude within +-180 deg.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from gcs.protocol.items import MissionItemInt, MissionType
from gcs.protocol.messages import GLOBAL_FRAMES
from gcs.protocol.result import Result

__all__ = ["ItemProblem", "check_items", "check_mission_type"]

_INT32_MIN = -(2**31)
_INT32_MAX = 2**31 - 1
_MAX_ITEMS = 65535
_LAT_MAX_E7 = 90 * 10**7
_LON_MAX_E7 = 180 * 10**7
_KNOWN_MISSION_TYPES = frozenset(int(t) for t in MissionType)


@dataclass(frozen=True, slots=True)
class ItemProblem:
    """First problem found in a mission.

    Parameters
    ----------
    result
        The :class:`Result` the upload finishes with.
    index
        Position of the offending item in the list, or ``None`` for a
        problem with the list as a whole.
    field
        Name of the offending field (``"seq"``, ``"x"``, ...), or ``""``.
    message
        Human-readable explanation naming the field and what was expected.
    """

    result: Result
    index: int | None
    field: str
    message: str


def _is_int(value: object) -> bool:
    kind = type(value)
    return kind is int or (kind is not bool and isinstance(value, int))  # exact-type fast path first


def _is_number(value: object) -> bool:
    kind = type(value)
    return kind is float or kind is int or (kind is not bool and isinstance(value, int | float))


def check_mission_type(mission_type: object) -> ItemProblem | None:
    """Check that ``mission_type`` is a known ``MAV_MISSION_TYPE`` (MISSION, FENCE, RALLY)."""
    if not _is_int(mission_type) or mission_type not in _KNOWN_MISSION_TYPES:
        return ItemProblem(
            Result.MISSION_TYPE_MISMATCH,
            None,
            "mission_type",
            f"mission_type must be one of {sorted(_KNOWN_MISSION_TYPES)}, got {mission_type!r}",
        )
    return None


def _check_one(i: int, item: MissionItemInt, mission_type: int) -> ItemProblem | None:
    if not isinstance(item, MissionItemInt):
        return ItemProblem(Result.INVALID, i, "", f"item {i} must be a MissionItemInt, got {type(item)!r}")
    if not _is_int(item.seq) or item.seq != i:
        return ItemProblem(Result.INVALID_SEQUENCE, i, "seq", f"item {i}: seq must be {i}, got {item.seq!r}")
    if not _is_int(item.mission_type) or item.mission_type != mission_type:
        return ItemProblem(
            Result.MISSION_TYPE_MISMATCH,
            i,
            "mission_type",
            f"item {i}: mission_type must be {mission_type} like the transfer, got {item.mission_type!r}",
        )
    if not _is_int(item.current) or item.current not in (0, 1):
        return ItemProblem(
            Result.CURRENT_INVALID, i, "current", f"item {i}: current must be 0 or 1, got {item.current!r}"
        )
    if not _is_int(item.autocontinue) or item.autocontinue not in (0, 1):
        return ItemProblem(
            Result.INVALID,
            i,
            "autocontinue",
            f"item {i}: autocontinue must be 0 or 1, got {item.autocontinue!r}",
        )
    if not _is_int(item.frame) or not 0 <= item.frame <= 255:
        return ItemProblem(
            Result.UNSUPPORTED_FRAME,
            i,
            "frame",
            f"item {i}: frame must be an int in [0, 255], got {item.frame!r}",
        )
    if not _is_int(item.command) or not 0 <= item.command <= 65535:
        return ItemProblem(
            Result.UNSUPPORTED,
            i,
            "command",
            f"item {i}: command must be an int in [0, 65535], got {item.command!r}",
        )
    params = (
        ("param1", item.param1, Result.INVALID_PARAM1),
        ("param2", item.param2, Result.INVALID_PARAM2),
        ("param3", item.param3, Result.INVALID_PARAM3),
        ("param4", item.param4, Result.INVALID_PARAM4),
    )
    for name, value, result in params:
        if not _is_number(value) or math.isinf(value) or (math.isfinite(value) and abs(value) > 3.4e38):
            return ItemProblem(
                result, i, name, f"item {i}: {name} must be a float32 number or NaN, got {value!r}"
            )
    if not _is_number(item.z) or not math.isfinite(item.z) or abs(item.z) > 3.4e38:
        return ItemProblem(
            Result.INVALID_PARAM7, i, "z", f"item {i}: z must be a finite float32, got {item.z!r}"
        )
    for name, value, result, limit in (
        ("x", item.x, Result.INVALID_PARAM5_X, _LAT_MAX_E7),
        ("y", item.y, Result.INVALID_PARAM6_Y, _LON_MAX_E7),
    ):
        if not _is_int(value) or not _INT32_MIN <= value <= _INT32_MAX:
            return ItemProblem(result, i, name, f"item {i}: {name} must be an int32, got {value!r}")
        if item.frame in GLOBAL_FRAMES and abs(value) > limit:
            what = "latitude" if name == "x" else "longitude"
            return ItemProblem(
                result,
                i,
                name,
                f"item {i}: {name} ({what}, degE7) must be within +-{limit}, got {value}",
            )
    return None


def _plainly_fine(i: int, item: MissionItemInt, mission_type: int) -> bool:
    """All of :func:`_check_one` at once for the usual item (exact ``int`` / finite ``float`` fields).

    ``False`` only means "look closer": :func:`_check_one` then decides (and
    names the field), so this never accepts what it would refuse.
    """
    if type(item) is not MissionItemInt:
        return False
    seq, frame, command, current = item.seq, item.frame, item.command, item.current
    auto, mtype, x, y = item.autocontinue, item.mission_type, item.x, item.y
    if not (type(seq) is type(frame) is type(command) is type(current) is type(auto) is type(x) is type(y) is int
            and seq == i and mtype == mission_type and _is_int(mtype) and 0 <= current <= 1 and 0 <= auto <= 1
            and 0 <= frame <= 255 and 0 <= command <= 65535):  # fmt: skip
        return False
    for value in (item.param1, item.param2, item.param3, item.param4, item.z):
        if type(value) is not float or not -3.4e38 <= value <= 3.4e38:  # NaN params: the detailed way
            return False
    if frame in GLOBAL_FRAMES:
        return -_LAT_MAX_E7 <= x <= _LAT_MAX_E7 and -_LON_MAX_E7 <= y <= _LON_MAX_E7
    return _INT32_MIN <= x <= _INT32_MAX and _INT32_MIN <= y <= _INT32_MAX


def check_items(items: Sequence[MissionItemInt], mission_type: int) -> ItemProblem | None:
    """Return the first problem that forbids uploading ``items``, or ``None``.

    Parameters
    ----------
    items
        The mission, in upload order.
    mission_type
        ``MAV_MISSION_TYPE`` of the transfer.

    Examples
    --------
    >>> from gcs.protocol.items import MissionItemInt
    >>> ok = [MissionItemInt(seq=0, frame=6, command=16, current=1, x=473977000, y=85456000)]
    >>> check_items(ok, 0) is None
    True
    >>> check_items([MissionItemInt(seq=1, frame=6, command=16)], 0).result
    <Result.INVALID_SEQUENCE: 'invalid_sequence'>
    >>> check_items([MissionItemInt(seq=0, frame=6, command=16, x=910000000)], 0).field
    'x'
    """
    problem = check_mission_type(mission_type)
    if problem is not None:
        return problem
    if len(items) > _MAX_ITEMS:
        return ItemProblem(
            Result.NO_SPACE, None, "", f"a mission holds at most {_MAX_ITEMS} items, got {len(items)}"
        )
    n_current = 0
    for i, item in enumerate(items):
        if not _plainly_fine(i, item, mission_type):  # the detailed checks name the first problem
            problem = _check_one(i, item, mission_type)
            if problem is not None:
                return problem
        n_current += item.current
    if mission_type == MissionType.MISSION and n_current > 1:
        return ItemProblem(
            Result.CURRENT_INVALID,
            None,
            "current",
            f"at most one MISSION item may have current=1, got {n_current}",
        )
    return None
