"""Telemetry rates as ArduPlane sets them: per-message intervals in simulated time (sans-IO).

:class:`StreamScheduler` keeps one interval per streamed message id and
says which messages are due at a simulated time.  It is fed the three ways a
GCS asks for rates:

* ``MAV_CMD_SET_MESSAGE_INTERVAL`` (511): ``param1`` message id,
  ``param2`` interval in microseconds, ``-1`` disables, ``0`` restores the
  default.  Faster than ``max_rate_hz`` is ``DENIED`` with ArduPilot's text
  "Requested rate for message ID N too fast. Increase SCHED_LOOP_RATE";
  a message the stub does not stream is ``DENIED`` with "No ap_message for
  mavlink id (N)" (both measured on ArduPlane 4.8 SITL).
* ``MAV_CMD_GET_MESSAGE_INTERVAL`` (510): answered with ``MESSAGE_INTERVAL``
  (interval in us, ``-1`` disabled; ``0`` and ``COMMAND_ACK(FAILED)`` for an
  unknown id), then ``COMMAND_ACK``.
* ``REQUEST_DATA_STREAM`` (66): sets every message of an ArduPilot stream
  group (``SRx_*``) to ``req_message_rate`` Hz, ``start_stop = 0`` or rate 0
  stops them; ``MAV_DATA_STREAM_ALL`` sets every group.

Intervals are simulated seconds (ArduPlane SITL runs its scheduler in
simulated time, so a 10 Hz request gives 10 Hz of ``time_boot_ms``, i.e.
``10 * speedup`` Hz of wall time).  Whatever is requested, one message is
never due more often than ``max_wall_rate_hz`` in wall time: the caller
passes the current speed-up.

Examples
--------
>>> s = StreamScheduler(default_interval_s=1.0)
>>> s.due(0.0, 1.0)[:2]
[1, 24]
>>> s.set_interval_us(33, 100_000)
(<CommandResult.ACCEPTED: 0>, '')
>>> s.interval_us(33), 33 in s.due(0.1, 1.0), 30 in s.due(0.1, 1.0)
(100000, True, False)
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl_stub.vehicle import CommandResult

__all__ = ["STREAM_GROUPS", "STREAMED", "StreamScheduler"]

_M = mavlink2
#: Message ids the stub streams (HEARTBEAT is fixed at 1 Hz, as in ArduPilot it is not in a group).
STREAMED: tuple[int, ...] = (
    _M.MAVLINK_MSG_ID_SYS_STATUS,
    _M.MAVLINK_MSG_ID_GPS_RAW_INT,
    _M.MAVLINK_MSG_ID_ATTITUDE,
    _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    _M.MAVLINK_MSG_ID_MISSION_CURRENT,
    _M.MAVLINK_MSG_ID_VFR_HUD,
    _M.MAVLINK_MSG_ID_WIND,
)
#: ArduPilot's stream groups (``GCS_MAVLINK::all_stream_entries``), restricted to what the stub sends.
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    _M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        _M.MAVLINK_MSG_ID_SYS_STATUS,
        _M.MAVLINK_MSG_ID_GPS_RAW_INT,
        _M.MAVLINK_MSG_ID_MISSION_CURRENT,
    ),
    _M.MAV_DATA_STREAM_POSITION: (_M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    _M.MAV_DATA_STREAM_EXTRA1: (_M.MAVLINK_MSG_ID_ATTITUDE,),
    _M.MAV_DATA_STREAM_EXTRA2: (_M.MAVLINK_MSG_ID_VFR_HUD,),
    _M.MAV_DATA_STREAM_EXTRA3: (_M.MAVLINK_MSG_ID_WIND,),
}
_HEARTBEAT = _M.MAVLINK_MSG_ID_HEARTBEAT


class StreamScheduler:
    """Per-message intervals (simulated seconds) and the next due time of each.

    Parameters
    ----------
    default_interval_s : float
        Interval of every streamed message until one is requested.
    max_rate_hz : float
        Fastest accepted request, simulated time.
    max_wall_rate_hz : float
        Cap per message in wall time (bounds what a requester can cause).
    """

    def __init__(self, default_interval_s: float = 1.0, max_rate_hz: float = 50.0,
                 max_wall_rate_hz: float = 100.0) -> None:  # fmt: skip
        for name, value in (("default_interval_s", default_interval_s), ("max_rate_hz", max_rate_hz),
                            ("max_wall_rate_hz", max_wall_rate_hz)):  # fmt: skip
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        self.default_interval_s = float(default_interval_s)
        self.max_rate_hz = float(max_rate_hz)
        self.max_wall_rate_hz = float(max_wall_rate_hz)
        self._interval: dict[int, float | None] = {m: self.default_interval_s for m in STREAMED}
        self._next: dict[int, float] = dict.fromkeys(STREAMED, 0.0)

    # ------------------------------------------------------------------ requests

    def interval_us(self, message_id: int) -> int:
        """Interval reported by ``MESSAGE_INTERVAL``: us, ``-1`` disabled, ``0`` unknown id."""
        if message_id == _HEARTBEAT:
            return 1_000_000
        if message_id not in self._interval:
            return 0
        interval = self._interval[message_id]
        return -1 if interval is None else round(interval * 1e6)

    def knows(self, message_id: int) -> bool:
        """Whether ``message_id`` is streamed (or HEARTBEAT)."""
        return message_id == _HEARTBEAT or message_id in self._interval

    def set_interval_us(self, message_id: float, interval_us: float) -> tuple[CommandResult, str]:
        """Apply ``MAV_CMD_SET_MESSAGE_INTERVAL``; return the ack result and a text to send ('' for none)."""
        if not (math.isfinite(message_id) and math.isfinite(interval_us)):
            return CommandResult.DENIED, ""
        mid = int(message_id)
        if mid not in self._interval:
            return CommandResult.DENIED, f"No ap_message for mavlink id ({mid})"
        us = int(interval_us)
        if us == -1:
            self._interval[mid] = None
            return CommandResult.ACCEPTED, ""
        if us == 0:
            return self._set(mid, self.default_interval_s), ""
        if us < 0:
            return CommandResult.DENIED, ""
        if us < 1e6 / self.max_rate_hz:
            return CommandResult.DENIED, f"Requested rate for message ID {mid} too fast. Increase SCHED_LOOP_RATE"
        return self._set(mid, us / 1e6), ""

    def request_data_stream(self, stream_id: int, rate_hz: int, start_stop: int) -> None:
        """Apply ``REQUEST_DATA_STREAM`` (unknown groups are ignored, rates capped at ``max_rate_hz``)."""
        if stream_id == _M.MAV_DATA_STREAM_ALL:
            groups = list(STREAM_GROUPS.values())
        elif stream_id in STREAM_GROUPS:
            groups = [STREAM_GROUPS[stream_id]]
        else:
            return
        for group in groups:
            for mid in group:
                if start_stop == 0 or rate_hz <= 0:
                    self._interval[mid] = None
                else:
                    self._set(mid, 1.0 / min(float(rate_hz), self.max_rate_hz))

    def _set(self, mid: int, interval_s: float) -> CommandResult:
        was = self._interval[mid]
        self._interval[mid] = interval_s
        if was is None or interval_s < was:
            self._next[mid] = -math.inf  # due at once, then on the new interval
        return CommandResult.ACCEPTED

    # ------------------------------------------------------------------ schedule

    def _period(self, interval: float, speedup: float) -> float:
        return max(interval, speedup / self.max_wall_rate_hz)

    def due(self, sim_s: float, speedup: float) -> list[int]:
        """Message ids due at simulated time ``sim_s`` (each then rescheduled), in id order."""
        out = []
        for mid in STREAMED:
            interval = self._interval[mid]
            if interval is None or sim_s < self._next[mid]:
                continue
            out.append(mid)
            period = self._period(interval, speedup)
            nxt = self._next[mid] + period
            self._next[mid] = nxt if math.isfinite(nxt) and nxt > sim_s - period else sim_s + period
        return out

    def next_due_s(self) -> float | None:
        """Earliest simulated due time of an enabled message (``None``: all disabled)."""
        times = [self._next[m] for m in STREAMED if self._interval[m] is not None]
        return min(times) if times else None
