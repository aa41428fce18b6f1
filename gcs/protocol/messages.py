"""Conversion between :class:`MissionItemInt` and pymavlink message objects.

Every ``MISSION_*`` message the state machines emit is built here with the
``MAVLink_*_message`` classes of ``pymavlink.dialects.v20.ardupilotmega``.
The driver packs them with its own ``MAVLink`` instance, which sets the
source system/component; these builders set the *target* fields.

Incoming messages are read through :func:`int_field`, which never raises:
a missing or non-integer field simply reads as ``None``, so foreign or
corrupted messages are ignored rather than crashing a state machine.

``opaque_id`` (the mission id of newer MAVLink ``MISSION_ACK`` and
``MISSION_COUNT``) is written only when the installed dialect knows the
field, and read with :func:`opaque_id_of`, which returns ``None`` when the
message does not carry it.
"""

from __future__ import annotations

import math
import struct
from typing import Any, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.protocol.items import MissionItemInt

__all__ = [
    "GLOBAL_FRAMES",
    "LOCAL_FRAMES",
    "MAV_MISSION_ACCEPTED",
    "MAV_MISSION_DENIED",
    "MAV_MISSION_ERROR",
    "MAV_MISSION_INVALID_SEQUENCE",
    "MAV_MISSION_NO_SPACE",
    "MAV_MISSION_OPERATION_CANCELLED",
    "MAV_MISSION_UNSUPPORTED",
    "MSG_ID_MISSION_ACK",
    "MSG_ID_MISSION_CLEAR_ALL",
    "MSG_ID_MISSION_COUNT",
    "MSG_ID_MISSION_CURRENT",
    "MSG_ID_MISSION_ITEM",
    "MSG_ID_MISSION_ITEM_INT",
    "MSG_ID_MISSION_REQUEST",
    "MSG_ID_MISSION_REQUEST_INT",
    "MSG_ID_MISSION_REQUEST_LIST",
    "MSG_ID_MISSION_SET_CURRENT",
    "MavMessage",
    "float32",
    "int_field",
    "item_from_message",
    "item_to_legacy_message",
    "item_to_message",
    "mission_ack",
    "mission_clear_all",
    "mission_count",
    "mission_current",
    "mission_request",
    "mission_request_int",
    "mission_request_list",
    "mission_set_current",
    "msg_id",
    "opaque_id_of",
    "quantize_item",
    "source_of",
]

#: A ``pymavlink`` ``MAVLink_message`` object (pymavlink ships no type
#: information, so this is ``Any`` for the type checker).
MavMessage: TypeAlias = Any

MSG_ID_MISSION_ITEM: int = mavlink2.MAVLINK_MSG_ID_MISSION_ITEM
MSG_ID_MISSION_REQUEST: int = mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST
MSG_ID_MISSION_SET_CURRENT: int = mavlink2.MAVLINK_MSG_ID_MISSION_SET_CURRENT
MSG_ID_MISSION_CURRENT: int = mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT
MSG_ID_MISSION_REQUEST_LIST: int = mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_LIST
MSG_ID_MISSION_COUNT: int = mavlink2.MAVLINK_MSG_ID_MISSION_COUNT
MSG_ID_MISSION_CLEAR_ALL: int = mavlink2.MAVLINK_MSG_ID_MISSION_CLEAR_ALL
MSG_ID_MISSION_ACK: int = mavlink2.MAVLINK_MSG_ID_MISSION_ACK
MSG_ID_MISSION_REQUEST_INT: int = mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_INT
MSG_ID_MISSION_ITEM_INT: int = mavlink2.MAVLINK_MSG_ID_MISSION_ITEM_INT

#: ``MAV_MISSION_RESULT`` codes (``MISSION_ACK.type``) the state machines send or test for.
MAV_MISSION_ACCEPTED: int = mavlink2.MAV_MISSION_ACCEPTED
MAV_MISSION_ERROR: int = mavlink2.MAV_MISSION_ERROR
MAV_MISSION_UNSUPPORTED: int = mavlink2.MAV_MISSION_UNSUPPORTED
MAV_MISSION_NO_SPACE: int = mavlink2.MAV_MISSION_NO_SPACE
MAV_MISSION_INVALID_SEQUENCE: int = mavlink2.MAV_MISSION_INVALID_SEQUENCE
MAV_MISSION_DENIED: int = mavlink2.MAV_MISSION_DENIED
MAV_MISSION_OPERATION_CANCELLED: int = mavlink2.MAV_MISSION_OPERATION_CANCELLED

#: Frames whose ``x``/``y`` are latitude/longitude (degE7 in MISSION_ITEM_INT).
GLOBAL_FRAMES: frozenset[int] = frozenset(
    {
        mavlink2.MAV_FRAME_GLOBAL,
        mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink2.MAV_FRAME_GLOBAL_INT,
        mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)

#: Frames whose ``x``/``y`` are metres (metres * 1e4 in MISSION_ITEM_INT).
LOCAL_FRAMES: frozenset[int] = frozenset(
    {
        mavlink2.MAV_FRAME_LOCAL_NED,
        mavlink2.MAV_FRAME_LOCAL_ENU,
        mavlink2.MAV_FRAME_LOCAL_OFFSET_NED,
        mavlink2.MAV_FRAME_BODY_NED,
        mavlink2.MAV_FRAME_BODY_OFFSET_NED,
        mavlink2.MAV_FRAME_BODY_FRD,
        mavlink2.MAV_FRAME_LOCAL_FRD,
        mavlink2.MAV_FRAME_LOCAL_FLU,
    }
)

_ACK_HAS_OPAQUE = "opaque_id" in mavlink2.MAVLink_mission_ack_message.fieldnames
_COUNT_HAS_OPAQUE = "opaque_id" in mavlink2.MAVLink_mission_count_message.fieldnames
_FLOAT32 = struct.Struct("<f")
_FLOAT32X5 = struct.Struct("<5f")
_INT32_MIN = -(2**31)
_INT32_MAX = 2**31 - 1


_HEADER_CLASS = mavlink2.MAVLink_header


def msg_id(msg: object) -> int | None:
    """Message id of ``msg``, or ``None`` if it is not a MAVLink message."""
    header: Any = getattr(msg, "_header", None)
    if type(header) is _HEADER_CLASS and type(header.msgId) is int:  # pymavlink's own: what get_msgId returns
        value: int = header.msgId
        return value
    try:
        value = msg.get_msgId()  # type: ignore[attr-defined]
    except Exception:
        return None
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def source_of(msg: object) -> tuple[int, int] | None:
    """``(system_id, component_id)`` of the sender, or ``None`` if unknown."""
    header: Any = getattr(msg, "_header", None)
    if type(header) is _HEADER_CLASS:  # pymavlink's own: what get_srcSystem / get_srcComponent return
        system, component = header.srcSystem, header.srcComponent
        if type(system) is int and type(component) is int:
            return system, component
    try:
        system = msg.get_srcSystem()  # type: ignore[attr-defined]
        component = msg.get_srcComponent()  # type: ignore[attr-defined]
    except Exception:
        return None
    if not isinstance(system, int) or not isinstance(component, int):
        return None
    return system, component


def int_field(msg: object, name: str) -> int | None:
    """Integer field ``name`` of ``msg``; ``None`` if absent or not an int.

    Examples
    --------
    >>> int_field(mission_request_int(1, 1, seq=3), "seq")
    3
    >>> int_field(object(), "seq") is None
    True
    """
    value = getattr(msg, name, None)
    if type(value) is int:  # the hot path (~8 calls per message): pymavlink fields are plain ints
        return value
    if isinstance(value, bool) or not isinstance(value, int):
        return None
    return int(value)


def opaque_id_of(msg: object) -> int | None:
    """``opaque_id`` of a ``MISSION_ACK``/``MISSION_COUNT``; ``None`` if absent or 0."""
    value = int_field(msg, "opaque_id")
    return value if value else None


def float32(value: float) -> float:
    """Round ``value`` to the nearest IEEE float32, as the wire does.

    Examples
    --------
    >>> float32(0.1) == 0.1
    False
    >>> float32(0.5)
    0.5
    """
    if not math.isfinite(value):
        return float(value)
    try:
        return float(_FLOAT32.unpack(_FLOAT32.pack(value))[0])
    except OverflowError:
        return math.copysign(math.inf, value)


def quantize_item(item: MissionItemInt) -> MissionItemInt:
    """Return ``item`` with its float fields rounded to float32.

    This is exactly what a pack/unpack round trip does, so a quantized item
    compares equal to the item downloaded from a vehicle.
    """
    try:  # one pack / unpack for the five floats (the hot path of every verification)
        p1, p2, p3, p4, z = _FLOAT32X5.unpack(_FLOAT32X5.pack(item.param1, item.param2, item.param3, item.param4,
                                                              item.z))  # fmt: skip
    except (OverflowError, struct.error, TypeError):  # beyond float32 (or not a number): field by field
        p1, p2, p3, p4, z = (float32(v) for v in (item.param1, item.param2, item.param3, item.param4, item.z))
    return MissionItemInt(
        seq=item.seq,
        frame=item.frame,
        command=item.command,
        current=item.current,
        autocontinue=item.autocontinue,
        param1=p1,
        param2=p2,
        param3=p3,
        param4=p4,
        x=item.x,
        y=item.y,
        z=z,
        mission_type=item.mission_type,
    )


def item_to_message(
    item: MissionItemInt, target_system: int, target_component: int, *, seq: int | None = None
) -> MavMessage:
    """Build a ``MISSION_ITEM_INT`` message for ``item``.

    Parameters
    ----------
    item
        The item; its ``mission_type`` is copied to the message.
    target_system, target_component
        Receiver of the message.
    seq
        Sequence number to put on the wire (defaults to ``item.seq``).
    """
    return mavlink2.MAVLink_mission_item_int_message(
        target_system,
        target_component,
        item.seq if seq is None else seq,
        *_command_fields(item),
        item.x,
        item.y,
        item.z,
        item.mission_type,
    )


def _command_fields(item: MissionItemInt) -> tuple[int | float, ...]:
    """``frame`` ... ``param4``, in the order of ``MISSION_ITEM`` and ``MISSION_ITEM_INT``."""
    params = (item.param1, item.param2, item.param3, item.param4)
    return (item.frame, item.command, item.current, item.autocontinue, *params)


def _xy_scale(frame: int) -> float:
    if frame in GLOBAL_FRAMES:
        return 1e7
    if frame in LOCAL_FRAMES:
        return 1e4
    return 1.0


def item_to_legacy_message(item: MissionItemInt, target_system: int, target_component: int) -> MavMessage:
    """Build a legacy float ``MISSION_ITEM`` (39) for a client that asked with ``MISSION_REQUEST``.

    ``x``/``y`` are converted back to degrees (global frames) or metres
    (local frames); other frames carry the raw values.
    """
    scale = _xy_scale(item.frame)
    return mavlink2.MAVLink_mission_item_message(
        target_system,
        target_component,
        item.seq,
        *_command_fields(item),
        item.x / scale,
        item.y / scale,
        item.z,
        item.mission_type,
    )


def _float_field(msg: object, name: str) -> float | None:
    value = getattr(msg, name, None)
    if type(value) is float:
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value)


_INT_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "mission_type")
_FLOAT_FIELDS = ("param1", "param2", "param3", "param4", "z")


_ITEM_INT_CLASS = mavlink2.MAVLink_mission_item_int_message


def _item_int_fast(msg: Any) -> MissionItemInt | None:
    """:func:`item_from_message` for a pymavlink ``MISSION_ITEM_INT`` whose fields have the parser's types.

    ``None`` when any field is not exactly what a parser makes (an int, a float,
    ``x``/``y`` within int32): the general path then decides.
    """
    seq, frame, command, current, auto, mtype = (msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                                                 msg.mission_type)  # fmt: skip
    p1, p2, p3, p4, x, y, z = msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z
    if not (type(seq) is type(frame) is type(command) is type(current) is type(auto) is type(mtype) is type(x)
            is type(y) is int and type(p1) is type(p2) is type(p3) is type(p4) is type(z) is float
            and _INT32_MIN <= x <= _INT32_MAX and _INT32_MIN <= y <= _INT32_MAX):  # fmt: skip
        return None
    return MissionItemInt(seq=seq, frame=frame, command=command, current=current, autocontinue=auto, param1=p1,
                          param2=p2, param3=p3, param4=p4, x=x, y=y, z=z, mission_type=mtype)  # fmt: skip


def item_from_message(msg: object) -> MissionItemInt | None:
    """Convert a ``MISSION_ITEM_INT`` (or legacy ``MISSION_ITEM``) message to an item.

    Legacy float ``x``/``y`` are scaled to the integer encoding (degE7 for
    global frames, metres * 1e4 for local frames, rounded raw values
    otherwise).  Returns ``None`` for any other message or a message whose
    fields are missing or malformed; it never raises.

    Examples
    --------
    >>> item = MissionItemInt(seq=2, frame=6, command=16, x=473977000, y=85456000, z=50.0)
    >>> item_from_message(item_to_message(item, 1, 1)) == item
    True
    """
    if type(msg) is _ITEM_INT_CLASS:  # the hot path: a parsed MISSION_ITEM_INT, checked in one go
        item = _item_int_fast(msg)
        if item is not None:
            return item
    kind = msg_id(msg)
    if kind not in (MSG_ID_MISSION_ITEM_INT, MSG_ID_MISSION_ITEM):
        return None
    ints = {name: int_field(msg, name) for name in _INT_FIELDS}
    floats = {name: _float_field(msg, name) for name in _FLOAT_FIELDS}
    if None in ints.values() or None in floats.values():
        return None
    frame = ints["frame"]
    assert frame is not None
    if kind == MSG_ID_MISSION_ITEM_INT:
        x, y = int_field(msg, "x"), int_field(msg, "y")
    else:
        xf, yf = _float_field(msg, "x"), _float_field(msg, "y")
        if xf is None or yf is None or not (math.isfinite(xf) and math.isfinite(yf)):
            return None
        scale = _xy_scale(frame)
        x, y = round(xf * scale), round(yf * scale)
    if x is None or y is None or not (_INT32_MIN <= x <= _INT32_MAX and _INT32_MIN <= y <= _INT32_MAX):
        return None
    return MissionItemInt(
        seq=ints["seq"],  # type: ignore[arg-type]
        frame=frame,
        command=ints["command"],  # type: ignore[arg-type]
        current=ints["current"],  # type: ignore[arg-type]
        autocontinue=ints["autocontinue"],  # type: ignore[arg-type]
        param1=floats["param1"],  # type: ignore[arg-type]
        param2=floats["param2"],  # type: ignore[arg-type]
        param3=floats["param3"],  # type: ignore[arg-type]
        param4=floats["param4"],  # type: ignore[arg-type]
        x=x,
        y=y,
        z=floats["z"],  # type: ignore[arg-type]
        mission_type=ints["mission_type"],  # type: ignore[arg-type]
    )


def _with_opaque_id(msg: MavMessage, dialect_has_field: bool, opaque_id: int) -> MavMessage:
    if dialect_has_field or opaque_id:
        # Without dialect support the attribute survives in-process links only.
        msg.opaque_id = opaque_id
    return msg


def mission_count(
    target_system: int, target_component: int, count: int, mission_type: int = 0, opaque_id: int = 0
) -> MavMessage:
    """``MISSION_COUNT``; ``opaque_id`` is set only if the dialect has the field."""
    msg = mavlink2.MAVLink_mission_count_message(target_system, target_component, count, mission_type)
    return _with_opaque_id(msg, _COUNT_HAS_OPAQUE, opaque_id)


def mission_ack(
    target_system: int, target_component: int, mav_result: int, mission_type: int = 0, opaque_id: int = 0
) -> MavMessage:
    """``MISSION_ACK`` with ``type = mav_result`` (a ``MAV_MISSION_RESULT`` code)."""
    msg = mavlink2.MAVLink_mission_ack_message(target_system, target_component, mav_result, mission_type)
    return _with_opaque_id(msg, _ACK_HAS_OPAQUE, opaque_id)


def mission_request_int(
    target_system: int, target_component: int, seq: int, mission_type: int = 0
) -> MavMessage:
    """``MISSION_REQUEST_INT`` for item ``seq``."""
    return mavlink2.MAVLink_mission_request_int_message(target_system, target_component, seq, mission_type)


def mission_request(target_system: int, target_component: int, seq: int, mission_type: int = 0) -> MavMessage:
    """Legacy ``MISSION_REQUEST`` (40) for item ``seq``."""
    return mavlink2.MAVLink_mission_request_message(target_system, target_component, seq, mission_type)


def mission_request_list(target_system: int, target_component: int, mission_type: int = 0) -> MavMessage:
    """``MISSION_REQUEST_LIST``."""
    return mavlink2.MAVLink_mission_request_list_message(target_system, target_component, mission_type)


def mission_clear_all(target_system: int, target_component: int, mission_type: int = 0) -> MavMessage:
    """``MISSION_CLEAR_ALL``."""
    return mavlink2.MAVLink_mission_clear_all_message(target_system, target_component, mission_type)


def mission_set_current(target_system: int, target_component: int, seq: int) -> MavMessage:
    """``MISSION_SET_CURRENT`` (MISSION type only, per the message definition)."""
    return mavlink2.MAVLink_mission_set_current_message(target_system, target_component, seq)


def mission_current(seq: int, total: int = 0, mission_state: int = 0, mission_mode: int = 0) -> MavMessage:
    """``MISSION_CURRENT`` (broadcast, no target fields)."""
    return mavlink2.MAVLink_mission_current_message(seq, total, mission_state, mission_mode)
