"""The detection report: how a vehicle tells the GCS it found the target (encode and decode).

Shared MAVLink vocabulary: the simulated ArduPlane (:mod:`sitl_stub`) encodes
it and the GCS (:mod:`gcs.search.runner`) decodes it, so it lives here, in the
sans-IO protocol package both import, rather than in either side (which
made ``gcs`` and ``sitl_stub`` import each other).  Nothing here does I/O
or reads a clock.

Format
------
When the sensor disk first covers a target the vehicle sends, in this order
and with the same ``t`` = ``time_boot_ms`` of the detection:

1. ``STATUSTEXT`` severity ``MAV_SEVERITY_NOTICE``, text
   ``"MTS DETECT x=<x_m> y=<y_m> t=<time_boot_ms>"`` (target position in the
   vehicle's local frame, metres east/north of its origin, one decimal);
2. ``NAMED_VALUE_INT`` ``name="DET_LAT"``, ``value`` = target latitude * 1e7,
   ``time_boot_ms = t``;
3. ``NAMED_VALUE_INT`` ``name="DET_LON"``, ``value`` = target longitude * 1e7,
   ``time_boot_ms = t``.

The sender may repeat the triple (same ``t``) to survive packet loss.  The
latitude/longitude pair is authoritative; the text is for humans and for a
GCS that shares the vehicle's origin.  :class:`DetectionDecoder` (or
:func:`decode_detections`) turns received messages back into
:class:`DetectionReport` objects, one per ``(system id, t)``; its memory is
bounded whatever a remote party sends.

Examples
--------
>>> msgs = detection_messages(120.0, -40.5, -35.36, 149.17, 12345)
>>> [m.get_type() for m in msgs]
['STATUSTEXT', 'NAMED_VALUE_INT', 'NAMED_VALUE_INT']
>>> [(r.lat_deg, r.lon_deg, r.x_m, r.time_boot_ms) for r in decode_detections(msgs)]
[(-35.36, 149.17, 120.0, 12345)]
"""

from __future__ import annotations

import re
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.protocol.messages import MavMessage

__all__ = [
    "DETECTION_LAT_NAME",
    "DETECTION_LON_NAME",
    "DETECTION_TEXT_PREFIX",
    "DetectionDecoder",
    "DetectionReport",
    "decode_detections",
    "detection_messages",
    "detection_text",
    "parse_detection_text",
]

DETECTION_TEXT_PREFIX = "MTS DETECT"
DETECTION_LAT_NAME = "DET_LAT"
DETECTION_LON_NAME = "DET_LON"

_DETECTION_RE = re.compile(r"^MTS DETECT x=(?P<x>-?\d+(?:\.\d+)?) y=(?P<y>-?\d+(?:\.\d+)?) t=(?P<t>\d+)\s*$")
_STATUSTEXT_LEN = 50  # STATUSTEXT.text is char[50]


@dataclass(frozen=True, slots=True)
class DetectionReport:
    """A target detection as received by the GCS.

    Attributes
    ----------
    system_id : int
        MAVLink system id of the reporting vehicle (0 if unknown).
    time_boot_ms : int
        Vehicle boot time of the detection; identifies the report.
    lat_deg, lon_deg : float
        Target position (WGS84).
    x_m, y_m : float or None
        Target position in the vehicle's local frame, from the ``STATUSTEXT``
        (``None`` if that message was not received).
    """

    system_id: int
    time_boot_ms: int
    lat_deg: float
    lon_deg: float
    x_m: float | None = None
    y_m: float | None = None


def detection_text(x_m: float, y_m: float, time_boot_ms: int) -> str:
    """The ``STATUSTEXT`` text of a detection.

    Examples
    --------
    >>> detection_text(1234.56, -7.0, 99)
    'MTS DETECT x=1234.6 y=-7.0 t=99'
    """
    return f"{DETECTION_TEXT_PREFIX} x={x_m:.1f} y={y_m:.1f} t={time_boot_ms}"


def parse_detection_text(text: str) -> tuple[float, float, int] | None:
    """``(x_m, y_m, time_boot_ms)`` from a detection text, or ``None``.

    Examples
    --------
    >>> parse_detection_text("MTS DETECT x=1.5 y=-2 t=7")
    (1.5, -2.0, 7)
    >>> parse_detection_text("Reached waypoint #3") is None
    True
    """
    match = _DETECTION_RE.match(text.rstrip("\x00"))
    if match is None:
        return None
    return float(match["x"]), float(match["y"]), int(match["t"])


def detection_messages(x_m: float, y_m: float, lat_deg: float, lon_deg: float, time_boot_ms: int) -> list[MavMessage]:
    """The three messages that report a target at ``(x_m, y_m)`` / ``(lat_deg, lon_deg)`` (see the module docstring)."""
    text = detection_text(x_m, y_m, time_boot_ms).encode("ascii", errors="replace")[:_STATUSTEXT_LEN]
    return [
        mavlink2.MAVLink_statustext_message(severity=mavlink2.MAV_SEVERITY_NOTICE, text=text),
        mavlink2.MAVLink_named_value_int_message(
            time_boot_ms=time_boot_ms, name=DETECTION_LAT_NAME.encode(), value=round(lat_deg * 1e7)
        ),
        mavlink2.MAVLink_named_value_int_message(
            time_boot_ms=time_boot_ms, name=DETECTION_LON_NAME.encode(), value=round(lon_deg * 1e7)
        ),
    ]


def _text_field(msg: MavMessage, name: str) -> str:
    value = getattr(msg, name, "")
    if isinstance(value, bytes):
        value = value.decode("ascii", errors="replace")
    return str(value).rstrip("\x00")


def _system_of(msg: MavMessage) -> int:
    try:
        system = msg.get_srcSystem()
    except Exception:
        return 0
    return system if isinstance(system, int) else 0


def _msg_type(msg: MavMessage) -> str:
    try:
        return str(msg.get_type())
    except Exception:
        return ""


class DetectionDecoder:
    """Reassemble :class:`DetectionReport` objects from received messages.

    Feed every message (any type; others are ignored).  A report is returned
    once, when both ``DET_LAT`` and ``DET_LON`` of one ``(system id, t)``
    have arrived; repeats are ignored.  Memory is bounded by ``max_pending``
    (pending and finished keys each), so a vehicle sending endless distinct
    stamps cannot grow it.

    Examples
    --------
    >>> decoder = DetectionDecoder()
    >>> msgs = detection_messages(1.0, 2.0, 10.0, 20.0, 1000)
    >>> [decoder.feed(m) for m in msgs + msgs][2]
    DetectionReport(system_id=0, time_boot_ms=1000, lat_deg=10.0, lon_deg=20.0, x_m=1.0, y_m=2.0)
    """

    def __init__(self, max_pending: int = 64) -> None:
        if max_pending < 1:
            raise ValueError(f"max_pending: expected >= 1, got {max_pending!r}")
        self._max = max_pending
        self._pending: OrderedDict[tuple[int, int], dict[str, float]] = OrderedDict()
        self._done: OrderedDict[tuple[int, int], None] = OrderedDict()

    def _slot(self, key: tuple[int, int]) -> dict[str, float]:
        slot = self._pending.get(key)
        if slot is None:
            slot = {}
            self._pending[key] = slot
            while len(self._pending) > self._max:
                self._pending.popitem(last=False)
        return slot

    def feed(self, msg: MavMessage) -> DetectionReport | None:
        """Consume one message; return a report when one completes."""
        kind = _msg_type(msg)
        system = _system_of(msg)
        if kind == "STATUSTEXT":
            parsed = parse_detection_text(_text_field(msg, "text"))
            if parsed is None:
                return None
            x_m, y_m, t_ms = parsed
            key = (system, t_ms)
            if key in self._done:
                return None
            slot = self._slot(key)
            slot["x"], slot["y"] = x_m, y_m
            return None
        if kind != "NAMED_VALUE_INT":
            return None
        name = _text_field(msg, "name")
        value = getattr(msg, "value", None)
        stamp = getattr(msg, "time_boot_ms", None)
        if name not in (DETECTION_LAT_NAME, DETECTION_LON_NAME):
            return None
        if not isinstance(value, int) or not isinstance(stamp, int):
            return None
        key = (system, stamp)
        if key in self._done:
            return None
        slot = self._slot(key)
        slot["lat" if name == DETECTION_LAT_NAME else "lon"] = value / 1e7
        if "lat" not in slot or "lon" not in slot:
            return None
        del self._pending[key]
        self._done[key] = None
        while len(self._done) > self._max:
            self._done.popitem(last=False)
        return DetectionReport(system, stamp, slot["lat"], slot["lon"], slot.get("x"), slot.get("y"))


def decode_detections(msgs: Iterable[MavMessage]) -> list[DetectionReport]:
    """All complete, distinct detection reports in ``msgs`` (in arrival order)."""
    decoder = DetectionDecoder()
    reports = []
    for msg in msgs:
        report = decoder.feed(msg)
        if report is not None:
            reports.append(report)
    return reports
