"""What real ArduPlane does that a kind simulator does not: the stub's ArduPlane profile.

:class:`ArduPlaneBehaviour` holds one field per behaviour, with ArduPlane's
numbers as defaults; ``SitlOptions(arduplane=ArduPlaneBehaviour())`` (or
``mts-gcs sitl --arduplane``) turns the profile on.  Without it the stub
keeps its kind default behaviour.  The numbers come from ArduPilot's source
(``libraries/AP_Mission/AP_Mission.cpp``,
``libraries/GCS_MAVLink/MissionItemProtocol*.cpp``) and from probing the
ArduPlane 4.8.0-dev SITL binary in ``shared/tools/arduplane`` over MAVLink 2
(``pymavlink``, one instance, speed-up 4); each field says which.

This module is pure: :func:`stored_item` (what ArduPlane gives back on
download for an uploaded item), :func:`home_item`, :func:`boot_offsets_s`,
:func:`gps_raw_int` and :func:`global_position_int_before_fix`.  The
MAVLink side lives in :mod:`sitl_stub.arduplane_link`.

Storage of mission items (``AP_Mission`` 15-byte commands)
---------------------------------------------------------
Only what a command stores survives an upload/download round trip:

* frames: NAV items with a location come back ``GLOBAL_RELATIVE_ALT`` (3)
  when sent in 3 or 6, ``GLOBAL`` (0) when sent in 0, 5 or ``MISSION`` (2),
  ``GLOBAL_TERRAIN_ALT`` (10) when sent in 10 or 11; every command without a
  stored location (DO/condition items, ``NAV_RETURN_TO_LAUNCH``) comes back
  in frame 0 with ``x = y = 0``, ``z = 0``;
* altitude: stored as integer centimetres (``z * 100`` in float32, truncated
  towards zero), returned as ``cm * 0.01`` in float32 (``700.12345`` ->
  ``700.1199951171875``, home 584.09 -> ``584.0899658203125``, measured);
* ``NAV_WAYPOINT``: ``param1`` dropped; ``param2`` (acceptance radius) and
  ``param3`` (pass-by distance) kept as integers 0..255;
* ``NAV_LOITER_UNLIM``: radius ``|param3|`` as an integer, sign = direction
  (``-123.4`` -> ``-123``, measured);
* ``NAV_LOITER_TURNS``: turns ``min(255, param1)`` as an integer, radius to
  255 m as an integer, above in steps of 10 m; ``param4`` 0/1;
* ``NAV_LOITER_TIME``: seconds as a 16-bit integer, ``param3`` -1/+1,
  ``param4`` 0/1;
* ``NAV_TAKEOFF``: ``param1`` (minimum pitch) as an integer;
* ``DO_CHANGE_SPEED``: speed type as an 8-bit integer, speed and throttle
  as float32, ``param4`` dropped (``17.3`` -> ``17.299999237060547``,
  measured);
* ``DO_JUMP``: target and repeat count (16-bit signed, -1 = forever) as integers;
* ``current`` is 0 and ``autocontinue`` 1 on download.

Item 0 on download is the vehicle's home (``NAV_WAYPOINT``, frame 0, ``z``
its altitude above mean sea level), not what was uploaded as item 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.protocol.items import MissionItemInt, MissionType
from gcs.protocol.messages import float32
from sitl_stub.dynamics import ARDUPLANE_ROLL, ARDUPLANE_SPEED_TIME_CONSTANT_S
from sitl_stub.vehicle import AirframeParams, CommandResult, Severity, VehicleState

__all__ = [
    "ArduPlaneBehaviour",
    "arduplane_dynamics",
    "boot_offsets_s",
    "global_position_int_before_fix",
    "gps_raw_int",
    "home_item",
    "stored_item",
]

_F_GLOBAL = mavlink2.MAV_FRAME_GLOBAL
_F_RELATIVE = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT
_F_TERRAIN = mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT
_FRAME_ON_DOWNLOAD = {
    mavlink2.MAV_FRAME_GLOBAL: _F_GLOBAL,
    mavlink2.MAV_FRAME_GLOBAL_INT: _F_GLOBAL,
    mavlink2.MAV_FRAME_MISSION: _F_GLOBAL,
    mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT: _F_RELATIVE,
    mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: _F_RELATIVE,
    mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT: _F_TERRAIN,
    mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: _F_TERRAIN,
}
#: Commands whose x/y/z ArduPilot stores as a location (``AP_Mission::stored_in_location``).
_LOCATION_COMMANDS = frozenset(
    {
        mavlink2.MAV_CMD_NAV_WAYPOINT,
        mavlink2.MAV_CMD_NAV_LOITER_UNLIM,
        mavlink2.MAV_CMD_NAV_LOITER_TURNS,
        mavlink2.MAV_CMD_NAV_LOITER_TIME,
        mavlink2.MAV_CMD_NAV_LAND,
        mavlink2.MAV_CMD_NAV_TAKEOFF,
        mavlink2.MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT,
        mavlink2.MAV_CMD_NAV_LOITER_TO_ALT,
        mavlink2.MAV_CMD_NAV_SPLINE_WAYPOINT,
        mavlink2.MAV_CMD_NAV_GUIDED_ENABLE,
        mavlink2.MAV_CMD_DO_SET_HOME,
        mavlink2.MAV_CMD_DO_LAND_START,
        mavlink2.MAV_CMD_DO_GO_AROUND,
        mavlink2.MAV_CMD_DO_SET_ROI,
        mavlink2.MAV_CMD_NAV_VTOL_TAKEOFF,
        mavlink2.MAV_CMD_NAV_VTOL_LAND,
        mavlink2.MAV_CMD_NAV_PAYLOAD_PLACE,
    }
)


_F32_CENTI = float32(0.01)


def _check_int(name: str, value: object, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name}: expected an int in [{low}, {high}], got {value!r}")
    return value


def _check_s(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
        raise ValueError(f"{name}: expected a finite number of seconds >= 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ArduPlaneBehaviour:
    """The stub's ArduPlane profile: one field per behaviour, ArduPlane's numbers by default.

    Boot-time behaviours (``fix_delay_s``, ``arm_ready_s``,
    ``boot_no_space_s``) count simulated seconds since the fleet started,
    for every vehicle whatever its boot-clock offset, so that a GCS meets
    each of them on every vehicle.

    Parameters
    ----------
    mission_capacity : int
        Largest ``MISSION_COUNT`` accepted for the mission (SITL: 655,
        measured); above it ``MISSION_ACK(NO_SPACE)`` at the count and the
        text "Only 655 items are supported" (``MissionItemProtocol::handle_mission_count``).
    fence_capacity, rally_capacity : int
        The same for the fence (84, measured) and rally points (50, measured).
    normalise_download : bool
        Download what ArduPlane stores (module docstring), item 0 = home.
    legacy_mission_request : bool
        Request upload items with ``MISSION_REQUEST`` (40); ArduPlane 4.8
        sent only 40 in the probe (``queued_request_send``).
    fix_delay_s : float
        Simulated seconds without a GPS fix: ``GLOBAL_POSITION_INT`` with
        ``lat = lon = 0`` and ``GPS_RAW_INT`` ``fix_type`` 0 (measured: first
        real position 8-12 s after boot).
    fix_type : int
        ``GPS_RAW_INT.fix_type`` once fixed (SITL reports 6, RTK fixed).
    satellites, eph_cm, epv_cm : int
        ``GPS_RAW_INT`` once fixed (SITL: 10, 121, 200).
    arm_ready_s : float
        Arming refused this many simulated seconds after boot (measured
        ~20 s: "Arm: Gyros inconsistent" until 20 s, accepted at 22 s).
    arm_refused_texts : tuple of (until_s, text)
        ``STATUSTEXT`` (severity CRITICAL) of a refused arm command by boot
        stage, measured: "Arm: System not initialised" before "ArduPilot
        Ready" (~2 s), then "Arm: Accels inconsistent" (seen at 2-6 s, with
        "Arm: AHRS: waiting for home"), then "Arm: Gyros inconsistent" (seen
        at 16-20 s); the stage limits between are approximate.
    arm_refused_result : CommandResult
        ``COMMAND_ACK`` result of a refused arm (ArduPlane: ``FAILED``, measured).
    boot_no_space_s : float
        ``MISSION_COUNT`` answered ``NO_SPACE`` with "Only 0 items are
        supported" during the first simulated seconds (measured: before
        "ArduPilot Ready", ~2 s; the very first answer was UNSUPPORTED).
    boot_offsets_s : tuple of float, optional
        Each vehicle's boot clock at the fleet's simulated time 0
        (``time_boot_ms = offset + simulated time``); one per vehicle.
    boot_offset_max_s : float
        Without ``boot_offsets_s`` the offsets are drawn uniformly from
        ``[0, boot_offset_max_s)`` by a generator seeded by ``SitlOptions.seed``.
    default_interval_s : float
        Interval of every stream until a rate is requested (SR0_* defaults:
        1 Hz, measured), in simulated seconds.
    max_rate_hz : float
        Fastest interval ``MAV_CMD_SET_MESSAGE_INTERVAL`` accepts (ArduPlane's
        50 Hz loop, ``SCHED_LOOP_RATE``); faster is ``DENIED`` (measured).
    max_wall_rate_hz : float
        Cap per message in wall time, whatever the speed-up (a bound on what
        a requester can make the stub send; not an ArduPlane behaviour).
    flight_plan_text : bool
        Send "Flight plan received" after an accepted mission upload.
    """

    mission_capacity: int = 655
    fence_capacity: int = 84
    rally_capacity: int = 50
    normalise_download: bool = True
    legacy_mission_request: bool = True
    fix_delay_s: float = 9.0
    fix_type: int = 6
    satellites: int = 10
    eph_cm: int = 121
    epv_cm: int = 200
    arm_ready_s: float = 20.0
    arm_refused_texts: tuple[tuple[float, str], ...] = (
        (2.0, "Arm: System not initialised"),
        (10.0, "Arm: Accels inconsistent"),
        (math.inf, "Arm: Gyros inconsistent"),
    )
    arm_refused_result: CommandResult = CommandResult.FAILED
    boot_no_space_s: float = 2.0
    boot_offsets_s: tuple[float, ...] | None = None
    boot_offset_max_s: float = 120.0
    default_interval_s: float = 1.0
    max_rate_hz: float = 50.0
    max_wall_rate_hz: float = 100.0
    flight_plan_text: bool = True

    def __post_init__(self) -> None:
        for name in ("mission_capacity", "fence_capacity", "rally_capacity"):
            _check_int(name, getattr(self, name), 0, 65535)
        _check_int("fix_type", self.fix_type, 0, 8)
        _check_int("satellites", self.satellites, 0, 255)
        _check_int("eph_cm", self.eph_cm, 0, 65535)
        _check_int("epv_cm", self.epv_cm, 0, 65535)
        for name in ("fix_delay_s", "arm_ready_s", "boot_no_space_s", "boot_offset_max_s"):
            _check_s(name, getattr(self, name))
        for name in ("default_interval_s", "max_rate_hz", "max_wall_rate_hz"):
            if _check_s(name, getattr(self, name)) <= 0.0:
                raise ValueError(f"{name}: expected a number > 0, got {getattr(self, name)!r}")
        if self.boot_offsets_s is not None:
            for i, value in enumerate(self.boot_offsets_s):
                _check_s(f"boot_offsets_s[{i}]", value)
        if not isinstance(self.arm_refused_result, CommandResult):
            raise ValueError(f"arm_refused_result: expected a CommandResult, got {self.arm_refused_result!r}")
        if not self.arm_refused_texts or not all(
            len(stage) == 2 and isinstance(stage[1], str) and stage[1] for stage in self.arm_refused_texts
        ):
            raise ValueError("arm_refused_texts: expected (until_s, non-empty text) stages, at least one")

    @property
    def arm_refused_severity(self) -> Severity:
        """Severity of the refusal text (ArduPilot sends arming failures as CRITICAL)."""
        return Severity.CRITICAL

    def capacity(self, mission_type: int) -> int | None:
        """Largest count accepted for ``mission_type`` (``None``: not limited here)."""
        capacities: dict[int, int] = {
            MissionType.MISSION: self.mission_capacity,
            MissionType.FENCE: self.fence_capacity,
            MissionType.RALLY: self.rally_capacity,
        }
        return capacities.get(int(mission_type))


def boot_offsets_s(behaviour: ArduPlaneBehaviour, n: int, seed: int | None) -> list[float]:
    """Boot-clock offset of each of ``n`` vehicles, in seconds (whole milliseconds).

    Examples
    --------
    >>> boot_offsets_s(ArduPlaneBehaviour(boot_offsets_s=(60.0, 8.5)), 2, None)
    [60.0, 8.5]
    >>> a = boot_offsets_s(ArduPlaneBehaviour(), 3, 7)
    >>> a == boot_offsets_s(ArduPlaneBehaviour(), 3, 7), all(0 <= x < 120 for x in a)
    (True, True)
    """
    if behaviour.boot_offsets_s is not None:
        if len(behaviour.boot_offsets_s) != n:
            raise ValueError(
                f"boot_offsets_s: expected {n} offsets (one per vehicle), got {len(behaviour.boot_offsets_s)}"
            )
        return [float(v) for v in behaviour.boot_offsets_s]
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    draws = rng.uniform(0.0, behaviour.boot_offset_max_s, size=n)
    return [math.floor(float(v) * 1000.0) / 1000.0 for v in draws]


# --------------------------------------------------------------------------- mission storage


def _u(value: float, high: int) -> int:
    """Float to unsigned C integer: truncated towards zero, clipped to ``[0, high]``."""
    if not math.isfinite(value) or value <= 0.0:
        return 0
    return min(int(value), high)


def _stored_alt_m(z: float) -> float:
    centimetres = float32(float32(z) * 100.0)  # packet.z * 100.0f, then int32 (truncation)
    if not math.isfinite(centimetres):
        return 0.0
    return float32(float32(math.trunc(centimetres)) * _F32_CENTI)  # alt_cm * 0.01f


def _stored_params(item: MissionItemInt) -> tuple[float, float, float, float]:
    cmd = item.command
    p1, p2, p3, p4 = item.param1, item.param2, item.param3, item.param4
    if cmd == mavlink2.MAV_CMD_NAV_WAYPOINT:
        return 0.0, float(_u(p2, 255)), float(_u(p3, 255)), 0.0
    if cmd == mavlink2.MAV_CMD_NAV_LOITER_UNLIM:
        radius = float(_u(abs(p3), 65535))
        return 0.0, 0.0, -radius if p3 < 0 else radius, 0.0
    if cmd == mavlink2.MAV_CMD_NAV_LOITER_TURNS:
        turns = float(_u(min(255.0, p1), 255))
        r = abs(p3)
        radius = float(_u(r, 255)) if r <= 255 else 10.0 * _u(min(255.0, r * 0.1), 255)
        return turns, 0.0, -radius if p3 < 0 else radius, 1.0 if p4 > 0 else 0.0
    if cmd == mavlink2.MAV_CMD_NAV_LOITER_TIME:
        return float(_u(p1, 65535)), 0.0, -1.0 if p3 < 0 else 1.0, 1.0 if p4 > 0 else 0.0
    if cmd == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return 0.0, 0.0, 0.0, 0.0
    if cmd == mavlink2.MAV_CMD_NAV_TAKEOFF:
        return float(_u(p1, 65535)), 0.0, 0.0, 0.0
    if cmd == mavlink2.MAV_CMD_DO_CHANGE_SPEED:
        return float(_u(p1, 255)), float32(p2), float32(p3), 0.0
    if cmd == mavlink2.MAV_CMD_DO_JUMP:
        times = min(max(math.trunc(p2), -32768), 32767) if math.isfinite(p2) else 0  # int16, -1 = forever
        return float(_u(p1, 65535)), float(times), 0.0, 0.0
    if cmd == mavlink2.MAV_CMD_CONDITION_DELAY:
        return float32(p1), 0.0, 0.0, 0.0
    return float32(p1), float32(p2), float32(p3), float32(p4)


def stored_item(item: MissionItemInt) -> MissionItemInt:
    """What ArduPlane returns on download for an uploaded MISSION ``item`` (not item 0).

    Fence and rally items are returned unchanged (float32 params only).

    Examples
    --------
    >>> wp = MissionItemInt(seq=2, frame=6, command=16, x=-353612610, y=1491672300, z=700.12345)
    >>> s = stored_item(wp)
    >>> s.frame, s.x, s.z
    (3, -353612610, 700.1199951171875)
    >>> s = stored_item(MissionItemInt(seq=3, frame=2, command=178, param2=17.3, param3=-1, x=5, z=7.7))
    >>> s.frame, s.param2, s.param3, s.x, s.z
    (0, 17.299999237060547, -1.0, 0, 0.0)
    """
    if item.mission_type != MissionType.MISSION:
        return replace(
            item,
            param1=float32(item.param1),
            param2=float32(item.param2),
            param3=float32(item.param3),
            param4=float32(item.param4),
            z=float32(item.z),
        )
    p1, p2, p3, p4 = _stored_params(item)
    if item.command in _LOCATION_COMMANDS:
        frame = _FRAME_ON_DOWNLOAD.get(item.frame, item.frame)
        x, y, z = item.x, item.y, _stored_alt_m(item.z)
    else:
        frame, x, y, z = _F_GLOBAL, 0, 0, 0.0
    return replace(
        item, frame=frame, current=0, autocontinue=1, param1=p1, param2=p2, param3=p3, param4=p4, x=x, y=y, z=z
    )


def home_item(lat_deg: float, lon_deg: float, alt_amsl_m: float) -> MissionItemInt:
    """Item 0 as ArduPlane downloads it: its home as a frame-0 ``NAV_WAYPOINT``.

    Examples
    --------
    >>> h = home_item(-35.3632611, 149.1652301, 584.09)
    >>> h.frame, h.command, h.x, h.y, h.z
    (0, 16, -353632611, 1491652301, 584.0899658203125)
    """
    return MissionItemInt(
        seq=0,
        frame=_F_GLOBAL,
        command=mavlink2.MAV_CMD_NAV_WAYPOINT,
        current=0,
        autocontinue=1,
        x=round(lat_deg * 1e7),
        y=round(lon_deg * 1e7),
        z=_stored_alt_m(alt_amsl_m),
    )


def downloaded_mission(items: Sequence[MissionItemInt], home: MissionItemInt) -> list[MissionItemInt]:
    """The whole MISSION list as ArduPlane serves it: ``home`` then the stored items."""
    return [home] + [stored_item(it) for it in items[1:]] if items else []


# --------------------------------------------------------------------------- GPS


def gps_raw_int(state: VehicleState, behaviour: ArduPlaneBehaviour, fixed: bool, time_boot_s: float) -> Any:
    """``GPS_RAW_INT`` as ArduPlane SITL sends it, before (``fixed=False``) and after its fix.

    Before the fix everything is zero with ``eph = epv = 65535`` (unknown),
    as measured; after, ``time_usec`` is the vehicle's boot clock in
    microseconds (SITL, measured), altitudes are above mean sea level.
    """
    if not fixed:
        return mavlink2.MAVLink_gps_raw_int_message(
            time_usec=0, fix_type=0, lat=0, lon=0, alt=0, eph=65535, epv=65535, vel=0, cog=0,
            satellites_visible=0, alt_ellipsoid=0, h_acc=0, v_acc=0, vel_acc=0, hdg_acc=0, yaw=0,
        )  # fmt: skip
    alt_mm = round(state.altitude_amsl_m * 1000.0)
    cog_cdeg = round(math.degrees(math.atan2(math.cos(state.heading_rad), math.sin(state.heading_rad))) * 100.0)
    return mavlink2.MAVLink_gps_raw_int_message(
        time_usec=int(max(time_boot_s, 0.0) * 1e6),
        fix_type=behaviour.fix_type,
        lat=round(state.lat_deg * 1e7),
        lon=round(state.lon_deg * 1e7),
        alt=alt_mm,
        eph=behaviour.eph_cm,
        epv=behaviour.epv_cm,
        vel=min(round(state.speed_m_s * 100.0), 65535),
        cog=cog_cdeg % 36000,
        satellites_visible=behaviour.satellites,
        alt_ellipsoid=alt_mm,
        h_acc=300,
        v_acc=300,
        vel_acc=0,
        hdg_acc=0,
        yaw=0,
    )


def global_position_int_before_fix(state: VehicleState, time_boot_ms: int) -> Any:
    """``GLOBAL_POSITION_INT`` before the EKF origin is set: ``lat = lon = 0``, heights relative."""
    rel_mm = round(state.altitude_m * 1000.0)
    return mavlink2.MAVLink_global_position_int_message(
        time_boot_ms=time_boot_ms, lat=0, lon=0, alt=rel_mm, relative_alt=rel_mm, vx=0, vy=0, vz=0,
        hdg=round(math.degrees(state.yaw_rad) * 100.0) % 36000,
    )  # fmt: skip


def arduplane_dynamics(params: AirframeParams) -> AirframeParams:
    """``params`` with ArduPlane SITL's speed and roll response (:mod:`sitl_stub.dynamics`).

    Why: TECS answers a ``DO_CHANGE_SPEED`` over ~6 s and the bank lags its
    demand; a stub that does either at once hides the timing errors a
    formation keeper must correct.  Speeds, bank limit and wind are kept.
    """
    return replace(params, speed_time_constant_s=ARDUPLANE_SPEED_TIME_CONSTANT_S, roll=ARDUPLANE_ROLL)
