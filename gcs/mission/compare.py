"""Is what the vehicle holds what we sent?  Item comparison after an autopilot's normalisations.

A real autopilot does not hand back the bytes it was given: it stores each
item in its own form and rebuilds a ``MISSION_ITEM_INT`` from that form on
download.  :func:`compare_items` accepts, field by field, either the value
that was sent (after the wire's float32 rounding) or the value the
autopilot's documented normalisation makes of it, and nothing else.  The
normalisations are those of ArduPilot's ``AP_Mission`` (mission items:
``mavlink_int_to_mission_cmd`` / ``mission_cmd_to_mavlink_int``) and
``MissionItemProtocol_Fence`` (fence items), read from its source and
confirmed against ArduPlane SITL:

==========================  ===================================================================
field                       accepted on download besides the float32-rounded value sent
==========================  ===================================================================
frame (items with a         the same frame in its other form: 6 (GLOBAL_RELATIVE_ALT_INT) as 3
position)                   (GLOBAL_RELATIVE_ALT), 5 (GLOBAL_INT) or 2 (MISSION) as 0 (GLOBAL),
                            11 (GLOBAL_TERRAIN_ALT_INT) as 10; fence items as 0 (GLOBAL)
frame (DO/condition items)  any (the item has no position; ArduPilot returns 0)
x, y (DO/condition items)   0 (ArduPilot stores no position for them)
x, y (items with a          within 1e-7 deg (1 unit of the int32 field)
position)
z                           the altitude truncated to whole centimetres (ArduPilot stores cm);
                            0 for fence items and DO/condition items
item 0 of the MISSION       with ``compare_home=False`` (ArduPilot: item 0 is the vehicle's own
                            home): only command, seq and mission type are compared
params of NAV_WAYPOINT      param1 (hold time) 0 (ArduPlane does not store it), param2
(16)                        (acceptance radius) and param3 (pass-by distance) truncated to whole
                            metres in [0, 255], param4 0
params of NAV_LOITER_UNLIM  param3 (radius) truncated to whole metres (sign = direction), others 0
(17)
params of NAV_TAKEOFF (22)  param1 (minimum pitch) truncated to a whole degree, others 0
params of DO_CHANGE_SPEED   param1 (speed type) truncated to an integer, param4 0
(178)
params of fence items       param1 (vertex count) truncated to an integer; param2-4 0
autocontinue                1 for MISSION items, 0 for FENCE items (what ArduPilot reports)
current                     not compared unless ``compare_current=True``
==========================  ===================================================================

A real difference - another command, a position more than 1e-7 deg away, an
altitude more than the centimetre truncation off, a parameter that is neither
what was sent nor its stored form, a missing or extra item - is reported as
an :class:`ItemMismatch`.

Examples
--------
>>> from dataclasses import replace
>>> sent = MissionItemInt(seq=1, frame=6, command=16, param2=5.0, x=-353632620, y=1491652370, z=100.0)
>>> compare_items([sent], [replace(sent, frame=3)])   # ArduPilot's float frame: the same frame
()
>>> [str(m) for m in compare_items([sent], [replace(sent, frame=3, z=101.0)])]
['mission item 1 z: expected 100.0, got 101.0']
>>> [str(m) for m in compare_items([sent], [replace(sent, x=sent.x + 2)])]
['mission item 1 x: expected -353632620, got -353632618']
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

from gcs.protocol import MissionItemInt, MissionType, quantize_item
from gcs.protocol.messages import float32

__all__ = ["ItemMismatch", "compare_items", "stored_form"]

_MAX_MISMATCHES = 20
_TYPE_NAMES = {
    int(MissionType.MISSION): "mission",
    int(MissionType.FENCE): "fence",
    int(MissionType.RALLY): "rally",
}

# MAV_FRAME: the form ArduPilot returns for each frame it accepts for an item with a position.
_FRAME_STORED = {0: 0, 2: 0, 5: 0, 3: 3, 6: 3, 10: 10, 11: 10}
_MAV_CMD_NAV_LAST = 95
# DO commands that ArduPilot stores with a position (AP_Mission::stored_in_location)
_DO_WITH_LOCATION = frozenset({179, 189, 191, 195, 201, 31014})
_NAV_WAYPOINT, _NAV_LOITER_UNLIM, _NAV_TAKEOFF, _DO_CHANGE_SPEED = 16, 17, 22, 178
_FENCE_VERTEX_COMMANDS = frozenset({5001, 5002})
_POSITION_TOLERANCE = 1  # int32 units of 1e-7 deg


@dataclass(frozen=True)
class ItemMismatch:
    """A difference between what was uploaded and what was downloaded.

    Attributes
    ----------
    mission_type : int
        List concerned.
    seq : int or None
        Item, or ``None`` for the item count.
    field : str
        ``MISSION_ITEM_INT`` field name (``"count"`` for the count).
    expected, got : str
        ``repr`` of both values.
    """

    mission_type: int
    seq: int | None
    field: str
    expected: str
    got: str

    def __str__(self) -> str:
        where = _TYPE_NAMES.get(self.mission_type, str(self.mission_type))
        item = "" if self.seq is None else f" item {self.seq}"
        return f"{where}{item} {self.field}: expected {self.expected}, got {self.got}"


def _trunc_uint(value: float, top: int) -> float:
    """C's conversion of a float to an unsigned integer field, clamped at ``top``."""
    if not math.isfinite(value) or value < 0.0:
        return value  # undefined in C: no normalisation, only the sent value is accepted
    return float(min(top, math.trunc(value)))


def _has_position(item: MissionItemInt) -> bool:
    if int(item.mission_type) == MissionType.FENCE:
        return True
    return item.command <= _MAV_CMD_NAV_LAST or item.command in _DO_WITH_LOCATION


def stored_form(item: MissionItemInt) -> MissionItemInt:
    """The item as ArduPilot returns it after storing it (see the module table).

    Examples
    --------
    >>> w = MissionItemInt(seq=3, frame=6, command=16, param1=2.0, param2=12.7, x=1, y=2, z=99.999)
    >>> s = stored_form(w)
    >>> (s.frame, s.param1, s.param2, round(s.z, 2))
    (3, 0.0, 12.0, 99.99)
    """
    q = quantize_item(item)
    p1, p2, p3, p4 = q.param1, q.param2, q.param3, q.param4
    frame, x, y, z, auto = q.frame, q.x, q.y, q.z, 1
    if int(q.mission_type) == MissionType.FENCE:
        frame, z, auto = 0, 0.0, 0
        if q.command in _FENCE_VERTEX_COMMANDS:
            p1 = _trunc_uint(p1, 255)
        p2 = p3 = p4 = 0.0
    elif _has_position(q):
        frame = _FRAME_STORED.get(q.frame, q.frame)
        if math.isfinite(z):
            # float32 cm, truncated, back to float32 m: each step rounded once to float32 as ArduPilot's
            # float arithmetic does (an exact double product / quotient of float32s, rounded once, is it)
            z = float32(float32(math.trunc(float32(z * 100.0))) / 100.0)
    else:
        frame, x, y, z = 0, 0, 0, 0.0
    if int(q.mission_type) == MissionType.MISSION:
        if q.command == _NAV_WAYPOINT:
            p1, p2, p3, p4 = 0.0, _trunc_uint(p2, 255), _trunc_uint(p3, 255), 0.0
        elif q.command == _NAV_LOITER_UNLIM:
            radius = _trunc_uint(abs(p3), 65535) if math.isfinite(p3) else p3
            p1, p2, p3, p4 = 0.0, 0.0, -radius if p3 < 0.0 else radius, 0.0
        elif q.command == _NAV_TAKEOFF:
            p1, p2, p3, p4 = _trunc_uint(p1, 65535), 0.0, 0.0, 0.0
        elif q.command == _DO_CHANGE_SPEED:
            p1, p4 = _trunc_uint(p1, 255), 0.0
    return MissionItemInt(seq=q.seq, frame=frame, command=q.command, current=q.current, autocontinue=auto, param1=p1,
                          param2=p2, param3=p3, param4=p4, x=x, y=y, z=z, mission_type=q.mission_type)  # fmt: skip


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _close_float(a: float, b: float) -> bool:
    """Equal up to float32 representation (one ulp at the value's magnitude)."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= 1.2e-7 * max(1.0, abs(a), abs(b))


def _field_ok(name: str, want: MissionItemInt, stored: MissionItemInt, have: MissionItemInt) -> bool:
    a, s, b = getattr(want, name), getattr(stored, name), getattr(have, name)
    if _same(a, b):
        return True
    if name == "frame" and not _has_position(want):
        return True
    if name in ("x", "y") and _has_position(want):
        return abs(int(a) - int(b)) <= _POSITION_TOLERANCE
    if isinstance(s, float) and isinstance(b, float):
        return _close_float(s, b)
    return _same(s, b)


def _key(item: MissionItemInt, with_current: bool) -> tuple[int | float, ...]:
    """Every compared field at once: equal keys pass (a NaN never does, and takes the field-by-field way)."""
    return (item.seq, item.frame, item.command, item.current if with_current else 0, item.autocontinue,
            item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z, item.mission_type)  # fmt: skip


def compare_items(
    expected: Sequence[MissionItemInt],
    got: Sequence[MissionItemInt],
    *,
    compare_current: bool = False,
    compare_home: bool = True,
    limit: int = _MAX_MISMATCHES,
) -> tuple[ItemMismatch, ...]:
    """Differences between the items sent and the items read back.

    Each field of each item must be the value sent (rounded to float32 as the
    wire does; NaN equals NaN) or the value an autopilot's documented
    normalisation makes of it (module table).  With ``compare_home=False``
    MISSION item 0 is compared on command, seq and mission type only.

    Examples
    --------
    >>> a = MissionItemInt(seq=0, frame=6, command=16, param1=0.1)
    >>> compare_items([a], [quantize_item(a)])
    ()
    >>> [str(m) for m in compare_items([a], [])]
    ['mission count: expected 1, got 0']
    """
    mission_type = int(expected[0].mission_type) if expected else int(got[0].mission_type) if got else 0
    if len(expected) != len(got):
        return (ItemMismatch(mission_type, None, "count", repr(len(expected)), repr(len(got))),)
    skip = set() if compare_current else {"current"}
    out: list[ItemMismatch] = []
    for want_raw, have in zip(expected, got, strict=True):
        want = quantize_item(want_raw)
        home = not compare_home and want.seq == 0 and int(want.mission_type) == MissionType.MISSION
        # the usual case first: all of it as sent, or all of it in the stored form
        key = None if home else _key(have, compare_current)
        if key is not None and key == _key(want, compare_current):
            continue
        stored = stored_form(want_raw)
        if key is not None and key == _key(stored, compare_current):
            continue
        for f in fields(MissionItemInt):
            name = f.name
            if name in skip or (home and name not in ("seq", "command", "mission_type")):
                continue
            if not _field_ok(name, want, stored, have):
                a, b = getattr(want, name), getattr(have, name)
                out.append(ItemMismatch(int(want.mission_type), int(want.seq), name, repr(a), repr(b)))
                if len(out) >= limit:
                    return tuple(out)
    return tuple(out)
