"""Position reports the closed loop can trust: rates asked, fix gating, receive stamps, bounded work.

Sans-IO: :class:`PositionFilter` and :class:`RateMeter` are fed message fields
and receive times and hold no socket; :class:`VehicleTelemetry` bundles them
for one vehicle of a run (:mod:`gcs.search.runner`).

Rules (issue 9; seen on real ArduPlane SITL)
--------------------------------------------
Rates
    The GCS asks (``MAV_CMD_SET_MESSAGE_INTERVAL``, falling back to
    ``REQUEST_DATA_STREAM``, see :meth:`gcs.link.commands.LinkCommands.request_message_rates`)
    for :data:`DEFAULT_RATES_HZ` at start, after a link regain and after a
    vehicle reboot: ArduPlane sends positions at 1 Hz otherwise.  Rates are in
    vehicle time; at a SITL speed-up ``S`` they arrive ``S`` times faster in
    wall time.  The received rate is measured on a sliding window in vehicle
    Hz (``time_boot_ms`` deltas) and wall Hz (GCS receive stamps).
Fix gating
    ``lat = lon = 0`` is never a position (ArduPlane sends it until its EKF has
    an origin, ~9 s after boot, whatever the GPS says).  Once a vehicle has
    sent ``GPS_RAW_INT``, a position counts only while its last ``fix_type``
    is >= 3 (3-D fix).  A vehicle that never sends ``GPS_RAW_INT`` (the
    simulated fleet in its default mode) has its non-zero positions accepted
    after ``no_gps_grace_s`` vehicle seconds of non-zero reports: an EKF that
    settles moves its first estimates, one that has settled does not.
Time base
    Every accepted report carries the GCS's monotonic receive time ``rx_s``
    (the link clock), the wall receive time ``rx_unix_s`` that the ``.tlog``
    recorded in front of the very packet, the vehicle's ``time_boot_ms`` and,
    once the vehicle sent ``SYSTEM_TIME``, its GPS (UNIX) time.  Vehicles are
    paired (formation error, separation, azimuth) on ``rx_s``, never on
    ``time_boot_ms``: each autopilot has its own boot clock.  Vehicle seconds
    (``vehicle_s``: flight time, look-ahead, the vehicle / wall rate) come
    from each vehicle's own boot-clock deltas, continued across a reboot.
Bounded work
    A report that implies more than ``max_speed_m_s`` since the previous one
    (a teleport: EKF reset, reboot at another place) or that follows a gap of
    more than ``max_join_gap_s`` vehicle seconds starts a new piece of track
    (``joined = False``): it is not flown distance, it is not densified, and so
    the points one report adds to the coverage are at most
    ``ceil(max_speed_m_s * max_join_gap_s / spacing_m)`` (:func:`step_points`).
"""

from __future__ import annotations

import collections
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DEFAULT_RATES_HZ",
    "PositionFilter",
    "PositionReport",
    "RateMeter",
    "VehicleTelemetry",
    "step_points",
]

FloatArray = NDArray[np.float64]

#: Rates asked for (vehicle Hz): positions for the loop and the formation keeper, the fix, mission
#: progress and airspeed.  10 Hz positions at speed-up 8 x 3 vehicles is 240 reports a wall second.
DEFAULT_RATES_HZ: Mapping[str, float] = MappingProxyType(
    {"GLOBAL_POSITION_INT": 10.0, "GPS_RAW_INT": 2.0, "MISSION_CURRENT": 2.0, "VFR_HUD": 4.0, "SYSTEM_TIME": 1.0}
)
_ZERO_E7 = 10  # |lat|, |lon| below 1e-6 deg: ArduPlane's "no origin yet" position
_REBOOT_BACK_S = 1.0  # time_boot_ms going back more than this is a reboot, less is a reordered packet


class RateMeter:
    """Received rate on a sliding window, in vehicle Hz and wall Hz.

    Parameters
    ----------
    window_s : float
        Wall seconds kept (bounded memory: at most ``max_samples`` stamps).

    Examples
    --------
    >>> m = RateMeter(window_s=5.0)
    >>> for k in range(41):
    ...     m.add(rx_s=k * 0.0125, vehicle_s=k * 0.1)
    >>> round(m.vehicle_hz(), 3), round(m.wall_hz(), 3)
    (10.0, 80.0)
    """

    def __init__(self, window_s: float = 5.0, max_samples: int = 4096) -> None:
        self.window_s = float(window_s)
        self._win: collections.deque[tuple[float, float]] = collections.deque(maxlen=max_samples)
        self.count = 0
        self.first: tuple[float, float] | None = None
        self.last: tuple[float, float] | None = None

    def add(self, rx_s: float, vehicle_s: float) -> None:
        """Record one report received at ``rx_s`` (GCS clock) stamped ``vehicle_s`` (vehicle clock)."""
        self._win.append((rx_s, vehicle_s))
        while self._win and rx_s - self._win[0][0] > self.window_s:
            self._win.popleft()
        self.count += 1
        if self.first is None:
            self.first = (rx_s, vehicle_s)
        self.last = (rx_s, vehicle_s)

    def wall_hz(self) -> float | None:
        """Reports per GCS second on the window (``None`` with fewer than 2)."""
        if len(self._win) < 2 or self._win[-1][0] <= self._win[0][0]:
            return None
        return (len(self._win) - 1) / (self._win[-1][0] - self._win[0][0])

    def vehicle_hz(self) -> float | None:
        """Reports per vehicle second on the window (``None`` with fewer than 2)."""
        if len(self._win) < 2 or self._win[-1][1] <= self._win[0][1]:
            return None
        return (len(self._win) - 1) / (self._win[-1][1] - self._win[0][1])

    def span_wall_s(self) -> float:
        """GCS seconds between the first and the last report ever added."""
        return 0.0 if self.first is None or self.last is None else self.last[0] - self.first[0]


@dataclass(frozen=True)
class PositionReport:
    """One accepted position (see the module docstring for the time base)."""

    rx_s: float
    rx_unix_s: float
    vehicle_s: float
    boot_s: float
    lat_deg: float
    lon_deg: float
    x_m: float
    y_m: float
    joined: bool  # continues the previous report's piece of track (flown, densified)
    gps_unix_s: float | None = None


class PositionFilter:
    """Gate, stamp and join the ``GLOBAL_POSITION_INT`` of one vehicle (rules in the module docstring).

    Parameters
    ----------
    to_local : callable
        ``(lat_deg, lon_deg) -> (x_m, y_m)`` of the run's local frame (picklable: run records are
        sent to a worker process to write the run outputs).
    max_speed_m_s : float
        Above this between two reports, the second one is a jump, not flight.
    max_join_gap_s : float
        Vehicle seconds beyond which two reports are not joined.
    no_gps_grace_s : float
        For a vehicle without ``GPS_RAW_INT``: vehicle seconds of non-zero reports before they count.
    """

    def __init__(
        self,
        to_local: Callable[[float, float], Any],
        *,
        max_speed_m_s: float = 100.0,
        max_join_gap_s: float = 30.0,
        no_gps_grace_s: float = 3.0,
    ) -> None:
        self._to_local = to_local
        self.max_speed_m_s = float(max_speed_m_s)
        self.max_join_gap_s = float(max_join_gap_s)
        self.no_gps_grace_s = float(no_gps_grace_s)
        self.fix_type: int | None = None  # last GPS_RAW_INT fix_type (None: none since boot)
        self.gps_seen = False
        self.rejected: dict[str, int] = {"zero": 0, "no_fix": 0, "grace": 0, "stale": 0}
        self.jumps = 0
        self.reboots = 0
        self._offset_s = 0.0  # vehicle_s = boot_s + offset (continues across reboots)
        self._last_boot_s: float | None = None
        self._last: PositionReport | None = None
        self._nonzero_since_s: float | None = None
        self._unix_minus_boot_s: float | None = None

    def gps_raw(self, fix_type: int) -> None:
        """``GPS_RAW_INT.fix_type`` (0-1 no fix, 2 2-D, 3 3-D, 4+ DGPS/RTK)."""
        self.gps_seen = True
        self.fix_type = int(fix_type)

    def system_time(self, time_unix_usec: int, time_boot_ms: int) -> None:
        """``SYSTEM_TIME``: GPS (UNIX) time of the vehicle's boot clock, once it has one (non-zero)."""
        if time_unix_usec > 0:
            self._unix_minus_boot_s = time_unix_usec / 1e6 - time_boot_ms / 1000.0

    def _boot_step(self, boot_s: float) -> bool:
        """Advance the boot clock; ``False`` for a duplicate or reordered report."""
        last = self._last_boot_s
        if last is not None and boot_s <= last:
            if boot_s >= last - _REBOOT_BACK_S:
                self.rejected["stale"] += 1
                return False
            # rebooted: continue vehicle time, ask for the fix again
            self.reboots += 1
            self._offset_s += last
            self.fix_type = None
            self._nonzero_since_s = None
            self._unix_minus_boot_s = None
        self._last_boot_s = boot_s
        return True

    def position(self, lat_e7: int, lon_e7: int, time_boot_ms: int, rx_s: float,
                 rx_unix_s: float) -> PositionReport | None:
        """One ``GLOBAL_POSITION_INT``: the accepted report, or ``None`` (counted in :attr:`rejected`)."""
        boot_s = time_boot_ms / 1000.0
        if not self._boot_step(boot_s):
            return None
        vehicle_s = boot_s + self._offset_s
        if abs(lat_e7) < _ZERO_E7 and abs(lon_e7) < _ZERO_E7:
            self.rejected["zero"] += 1
            self._nonzero_since_s = None
            return None
        if self.gps_seen:
            if self.fix_type is None or self.fix_type < 3:
                self.rejected["no_fix"] += 1
                return None
        else:
            if self._nonzero_since_s is None:
                self._nonzero_since_s = vehicle_s
            if vehicle_s - self._nonzero_since_s < self.no_gps_grace_s:
                self.rejected["grace"] += 1
                return None
        lat, lon = lat_e7 / 1e7, lon_e7 / 1e7
        x, y = self._to_local(lat, lon)
        prev = self._last
        joined = False
        if prev is not None:
            dt = vehicle_s - prev.vehicle_s
            d = math.hypot(float(x) - prev.x_m, float(y) - prev.y_m)
            joined = 0.0 < dt <= self.max_join_gap_s and d <= self.max_speed_m_s * dt
            if dt > 0 and d > self.max_speed_m_s * dt:
                self.jumps += 1
        gps = None if self._unix_minus_boot_s is None else boot_s + self._unix_minus_boot_s
        rep = PositionReport(rx_s, rx_unix_s, vehicle_s, boot_s, lat, lon, float(x), float(y), joined, gps)
        self._last = rep
        return rep


def step_points(x0_m: float, y0_m: float, x1_m: float, y1_m: float, spacing_m: float) -> FloatArray:
    """Points on the step from ``(x0, y0)`` (excluded) to ``(x1, y1)`` (included), at most ``spacing_m`` apart.

    Examples
    --------
    >>> step_points(0.0, 0.0, 100.0, 0.0, 40.0)[:, 0].round(3).tolist()
    [33.333, 66.667, 100.0]
    """
    d = math.hypot(x1_m - x0_m, y1_m - y0_m)
    n = max(int(math.ceil(d / spacing_m)), 1)
    f = np.arange(1, n + 1) / n
    return np.column_stack([x0_m + (x1_m - x0_m) * f, y0_m + (y1_m - y0_m) * f])


@dataclass
class VehicleTelemetry:
    """Telemetry state of one vehicle in a run: filter, rate meter, what was asked and answered."""

    filter: PositionFilter
    meter: RateMeter = field(default_factory=RateMeter)
    requested_hz: dict[str, float] = field(default_factory=dict)
    request_results: dict[str, str] = field(default_factory=dict)
    fallback_streams: dict[int, float] = field(default_factory=dict)
    requests: int = 0
    requested_at_rx_s: float | None = None
    rate_reported: bool = False
    handled_reboots: int = 0
    pending_points: list[FloatArray] = field(default_factory=list)  # coverage not yet in the belief
    points_added: int = 0

    def rate_event_due(self, rx_s: float, after_s: float = 5.0) -> bool:
        """Once per run: ``after_s`` GCS seconds after the rate request was answered."""
        if self.rate_reported or self.requested_at_rx_s is None or rx_s - self.requested_at_rx_s < after_s:
            return False
        self.rate_reported = True
        return True

    def summary(self) -> dict[str, object]:
        """Per-vehicle block of ``summary.json`` / ``vehicle_states()``."""
        m = self.meter
        span = m.span_wall_s()
        mean_wall = (m.count - 1) / span if m.count > 1 and span > 0 else None
        mean_veh = None
        if m.first is not None and m.last is not None and m.count > 1 and m.last[1] > m.first[1]:
            mean_veh = (m.count - 1) / (m.last[1] - m.first[1])
        return {
            "requested_hz": dict(self.requested_hz),
            "set_message_interval": dict(self.request_results),
            "fallback_request_data_stream": {str(k): v for k, v in self.fallback_streams.items()},
            "rate_requests": self.requests,
            "position_rate_vehicle_hz": m.vehicle_hz(),
            "position_rate_wall_hz": m.wall_hz(),
            "position_rate_mean_vehicle_hz": mean_veh,
            "position_rate_mean_wall_hz": mean_wall,
            "positions_accepted": m.count,
            "positions_rejected": dict(self.filter.rejected),
            "fix_type": self.filter.fix_type,
            "jumps": self.filter.jumps,
            "reboots": self.filter.reboots,
        }
