"""Kinematic fixed-wing aircraft that flies ArduPlane-style missions.

:class:`FixedWingSim` is pure: no sockets, no clock, no MAVLink framing.  Its
own simulated time ``time_s`` (seconds since boot) only moves when the caller
calls :meth:`FixedWingSim.step` with a ``dt_s``.

Model
-----
Planar kinematics in local metres (``x`` east, ``y`` north, heading
``chi`` counter-clockwise from east)::

    x' = V cos(chi),   y' = V sin(chi),   chi' = u,   |u| <= V / Rmin(V)

with ``Rmin = V**2 / (g sqrt(n**2 - 1))``, ``n = 1 / cos(max_bank)``.  The
turn-rate command ``u`` comes from L1 guidance (:mod:`sitl_stub.guidance`).
Airspeed follows the commanded speed with a first-order lag inside
``[min_speed_m_s, max_speed_m_s]``; altitude (metres above home) follows the
commanded altitude with a first-order lag whose rate is clipped to the climb
and sink limits.  With ``AirframeParams.wind`` (:class:`sitl_stub.dynamics.WindField`)
the aircraft flies in a moving air mass: the state above is its air
velocity, its ground velocity adds the wind, and L1 steers on the ground
course and ground speed (as ArduPlane's does).  With ``AirframeParams.roll``
the bank follows the commanded one with a lag and a rate limit
(:func:`sitl_stub.dynamics.roll_step`).  There is no terrain and no landing.

On the ground the aircraft sits still until it is armed in ``AUTO`` (or
``TAKEOFF``); it then rolls straight ahead, accelerating towards the
commanded speed, and lifts off at ``min_speed_m_s``.  A forced disarm in the
air puts it back on the ground where it is (a crash, not a landing).

Mission execution (ArduPlane conventions)
-----------------------------------------
* Item ``seq 0`` is home; it is stored (and downloaded back) but never flown.
  Home is where the aircraft was armed (initially its start point).
* NAV commands (id <= ``MAV_CMD_NAV_LAST``) are flown one at a time.  The DO
  commands between two NAV commands run when the first one completes, just
  before the second starts (``AP_Mission::advance_current_nav_cmd``), so a
  ``DO_CHANGE_SPEED`` placed before a waypoint sets the speed of the leg to
  that waypoint.  ``MISSION_CURRENT`` reports the active NAV command.
* ``NAV_TAKEOFF``: climb straight ahead to ``z``.  ``NAV_WAYPOINT``: L1
  tracking of the segment from the previous waypoint (or from where the
  aircraft was when the leg started); reached within the acceptance radius
  (``param2``, 0 = ``waypoint_radius_m``) or when crossing the plane through
  the waypoint perpendicular to the segment.  ``NAV_LOITER_UNLIM``: circle
  forever, radius ``|param3|`` (0 = ``loiter_radius_m``), clockwise if
  ``param3 >= 0`` and counter-clockwise if negative.  ``NAV_LOITER_TIME``
  (``param1`` seconds) and ``NAV_LOITER_TURNS`` (``param1`` turns) count once
  the circle is captured.  ``NAV_RETURN_TO_LAUNCH``: fly home (reached within
  the loiter radius), then loiter there.  ``DO_CHANGE_SPEED``: new speed
  ``param2`` (m/s, ``<= 0`` = unchanged), clipped to the speed limits.  Other
  commands are skipped with a warning text.  Latitude and longitude ``0, 0``
  mean "here".
* Global frames: ``GLOBAL_RELATIVE_ALT[_INT]`` and ``GLOBAL_TERRAIN_ALT[_INT]``
  (flat terrain at home) give ``z`` above home, ``GLOBAL[_INT]`` above mean
  sea level (``z - origin.alt_m`` above home).
* When the last item is done the mission is complete and the aircraft
  switches to ``RTL`` (ArduPlane's behaviour) unless ``mission_end`` is
  :attr:`MissionEndAction.LOITER` (loiter where it is, staying in ``AUTO``).
  A GCS that feeds segments should end each segment with ``NAV_LOITER_UNLIM``.

Replacing the mission in flight
-------------------------------
:meth:`FixedWingSim.set_mission` swaps the whole mission atomically.  When
the active NAV item is unchanged at the same ``seq`` in the new mission (a GCS
appending the next segment), the aircraft simply keeps flying its current
leg and ``MISSION_CURRENT`` does not move.  Otherwise, while a mission is
running (airborne, started and not complete) and that ``seq`` is still in the
new mission (and not before its first NAV item past home and takeoff),
ArduPilot keeps its current index: whatever the new item at that ``seq`` is,
the DO items from there run (``DO_CHANGE_SPEED``...) and the next NAV item
starts, tracking from where the aircraft is (``AP_Mission::set_current_cmd``
on the same index, as ``restart_current_nav_cmd`` does when ArduCopter/Rover
see a changed mission; ArduPlane itself finishes its cached item first and
then continues from the next index of the new mission).  A GCS appending a segment whose first item, at the old
final loiter's ``seq``, is a ``DO_CHANGE_SPEED`` thus gets the speed changed
and the aircraft flies on to the segment's first waypoint; it never goes back
to the first waypoint.  In ``AUTO`` this happens at once; paused in another
mode (``LOITER``, ``GUIDED``...) that ``seq`` is where the next ``AUTO``
resumes.

When there was no running mission, or the index is not in the new mission
(shorter than the current ``seq``), airborne in ``AUTO`` the aircraft neither
stops nor turns back: it keeps flying and immediately starts the first NAV
item of the new mission that is neither home (``seq 0``) nor ``NAV_TAKEOFF``,
tracking from its present position; the DO items before that item are
applied.  (Real ArduPlane, given a mission shorter than its current index,
finishes the cached item and then ends the mission; the stub restarts at the
first NAV item instead.)  If the GCS then sends ``MISSION_SET_CURRENT``
(:meth:`FixedWingSim.set_current`), the aircraft continues with that item
instead, again from where it is.  Airborne in another mode, the same item
becomes the resume point for the next ``AUTO``; on the ground the mission
restarts from ``seq 1``.

Examples
--------
>>> sim = FixedWingSim(start=StartState(airborne=True, altitude_m=100.0))
>>> sim.mode.name, sim.airborne
('LOITER', True)
>>> events = sim.step(1.0)
>>> round(sim.speed_m_s, 1)
57.0
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum, IntEnum
from typing import TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.protocol.items import MissionItemInt, MissionType
from sitl_stub.dynamics import RollParams, WindField, roll_step
from sitl_stub.guidance import (
    G_M_S2,
    XY,
    L1Params,
    l1_loiter,
    l1_waypoint,
    max_turn_rate_rad_s,
    min_turn_radius_m,
    passed_finish_line,
    wrap_pi,
)

__all__ = [
    "DEFAULT_ORIGIN",
    "AirframeParams",
    "CommandOutcome",
    "CommandResult",
    "FixedWingSim",
    "FlightMode",
    "MissionCurrentChanged",
    "MissionEndAction",
    "MissionItemReached",
    "MissionRejected",
    "ModeChanged",
    "Severity",
    "SimEvent",
    "StartState",
    "StatusText",
    "TargetDetected",
    "VehicleState",
    "validate_mission",
]

#: ArduPilot SITL's default home (CMAC, Canberra), used when no origin is given.
DEFAULT_ORIGIN = GeoOrigin(-35.363262, 149.165237, 584.0)

#: ``MAV_CMD_COMPONENT_ARM_DISARM`` ``param2`` magic values (ArduPilot).
FORCE_ARM_MAGIC = 2989.0
FORCE_DISARM_MAGIC = 21196.0

_RELATIVE_FRAMES = frozenset(
    {
        mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
_ABSOLUTE_FRAMES = frozenset({mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT})
_GLOBAL_FRAMES = _RELATIVE_FRAMES | _ABSOLUTE_FRAMES

_CMD_WAYPOINT = mavlink2.MAV_CMD_NAV_WAYPOINT
_CMD_LOITER_UNLIM = mavlink2.MAV_CMD_NAV_LOITER_UNLIM
_CMD_LOITER_TURNS = mavlink2.MAV_CMD_NAV_LOITER_TURNS
_CMD_LOITER_TIME = mavlink2.MAV_CMD_NAV_LOITER_TIME
_CMD_RTL = mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH
_CMD_TAKEOFF = mavlink2.MAV_CMD_NAV_TAKEOFF
_CMD_CHANGE_SPEED = mavlink2.MAV_CMD_DO_CHANGE_SPEED
_CMD_SET_MODE = mavlink2.MAV_CMD_DO_SET_MODE
_CMD_MISSION_START = mavlink2.MAV_CMD_MISSION_START
_CMD_ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
_CMD_REPOSITION = mavlink2.MAV_CMD_DO_REPOSITION
_NAV_LAST = mavlink2.MAV_CMD_NAV_LAST
#: NAV commands whose x/y/z are a position that must be in a global frame.
_POSITIONED_NAV = frozenset({_CMD_WAYPOINT, _CMD_LOITER_UNLIM, _CMD_LOITER_TURNS, _CMD_LOITER_TIME})
_FLOWN_NAV = _POSITIONED_NAV | {_CMD_TAKEOFF, _CMD_RTL}

_TAKEOFF_ALT_TOLERANCE_M = 1.0
_MAX_SUBSTEP_S = 0.05
_TIME_EPS_S = 1e-6  # sums of 0.05 s steps are not exact


class FlightMode(IntEnum):
    """Flight modes, valued as ArduPlane's ``custom_mode`` numbers."""

    MANUAL = 0
    CIRCLE = 1
    AUTO = 10
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    GUIDED = 15


class MissionEndAction(Enum):
    """What the aircraft does when the last mission item is done."""

    RTL = "rtl"
    LOITER = "loiter"


class CommandResult(IntEnum):
    """Mirror of ``MAV_RESULT``."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(IntEnum):
    """Mirror of ``MAV_SEVERITY``."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


# --------------------------------------------------------------------------- events


@dataclass(frozen=True, slots=True)
class MissionItemReached:
    """A NAV mission item was completed (``MISSION_ITEM_REACHED``)."""

    seq: int


@dataclass(frozen=True, slots=True)
class MissionCurrentChanged:
    """The active mission item changed (``MISSION_CURRENT``)."""

    seq: int


@dataclass(frozen=True, slots=True)
class ModeChanged:
    """The flight mode changed."""

    mode: FlightMode


@dataclass(frozen=True, slots=True)
class StatusText:
    """A human-readable message (``STATUSTEXT``)."""

    severity: Severity
    text: str


@dataclass(frozen=True, slots=True)
class TargetDetected:
    """A hidden target came inside the sensor disk (reported once per target).

    The sensor is perfect (as in the MTS paper): the reported target
    position is the true one.
    """

    target_index: int
    target_x_m: float
    target_y_m: float
    target_lat_deg: float
    target_lon_deg: float
    time_s: float
    vehicle_x_m: float
    vehicle_y_m: float


SimEvent: TypeAlias = MissionItemReached | MissionCurrentChanged | ModeChanged | StatusText | TargetDetected


@dataclass(frozen=True, slots=True)
class CommandOutcome:
    """Result of a command: the ``MAV_RESULT`` and any status texts to send."""

    result: CommandResult
    texts: tuple[StatusText, ...] = ()


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True, slots=True)
class AirframeParams:
    """Performance and autopilot parameters (defaults: the MTS paper's aircraft).

    Parameters
    ----------
    cruise_speed_m_s : float
        Initial commanded airspeed (paper: 57 m/s).
    min_speed_m_s, max_speed_m_s : float
        Airspeed limits; ``min < cruise <= max``.  ``min_speed_m_s`` is also
        the lift-off speed.
    max_bank_deg : float
        Bank limit (paper: 33 degrees, ``Rmin`` about 510 m at 57 m/s).
    speed_time_constant_s, altitude_time_constant_s : float
        First-order lags of airspeed and altitude.
    max_climb_rate_m_s, max_sink_rate_m_s : float
        Vertical rate limits.
    waypoint_radius_m : float
        Default waypoint acceptance radius (ArduPlane ``WP_RADIUS``).
    loiter_radius_m : float
        Default loiter radius (``WP_LOITER_RAD``); loiters default to clockwise.
    rtl_altitude_m : float
        RTL altitude above home (``ALT_HOLD_RTL``).
    takeoff_altitude_m : float
        Target altitude of the TAKEOFF mode (``TKOFF_ALT``).
    sensor_radius_m : float
        Radius of the downward-looking detection disk (paper: 250 m).
    l1 : L1Params
        L1 guidance tuning.
    mission_end : MissionEndAction
        Behaviour at the end of the mission.
    roll : RollParams
        Roll response (default: instant, the kinematic model; ArduPlane's:
        :data:`sitl_stub.dynamics.ARDUPLANE_ROLL`).
    wind : WindField
        The air mass the aircraft flies in (default: calm); the same field for
        the whole fleet when the fleet shares these parameters.
    """

    cruise_speed_m_s: float = 57.0
    min_speed_m_s: float = 40.0
    max_speed_m_s: float = 70.0
    max_bank_deg: float = 33.0
    speed_time_constant_s: float = 3.0
    altitude_time_constant_s: float = 4.0
    max_climb_rate_m_s: float = 5.0
    max_sink_rate_m_s: float = 5.0
    waypoint_radius_m: float = 90.0
    loiter_radius_m: float = 600.0
    rtl_altitude_m: float = 100.0
    takeoff_altitude_m: float = 50.0
    sensor_radius_m: float = 250.0
    l1: L1Params = field(default_factory=L1Params)
    mission_end: MissionEndAction = MissionEndAction.RTL
    roll: RollParams = field(default_factory=RollParams)
    wind: WindField = field(default_factory=WindField)

    def __post_init__(self) -> None:
        positive = (
            "cruise_speed_m_s",
            "min_speed_m_s",
            "max_speed_m_s",
            "speed_time_constant_s",
            "altitude_time_constant_s",
            "max_climb_rate_m_s",
            "max_sink_rate_m_s",
            "waypoint_radius_m",
            "loiter_radius_m",
            "sensor_radius_m",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        for name in ("rtl_altitude_m", "takeoff_altitude_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
        if not 0.0 < self.max_bank_deg < 90.0:
            raise ValueError(f"max_bank_deg: expected a number in (0, 90), got {self.max_bank_deg!r}")
        if not self.min_speed_m_s < self.cruise_speed_m_s <= self.max_speed_m_s:
            raise ValueError(
                "cruise_speed_m_s: expected min_speed_m_s < cruise_speed_m_s <= max_speed_m_s, got "
                f"{self.min_speed_m_s!r} < {self.cruise_speed_m_s!r} <= {self.max_speed_m_s!r}"
            )

    @property
    def max_bank_rad(self) -> float:
        """Bank limit in radians."""
        return math.radians(self.max_bank_deg)


@dataclass(frozen=True, slots=True)
class StartState:
    """Where and how the aircraft starts.

    On the ground (default) it is disarmed in ``MANUAL`` with zero speed.
    ``airborne=True`` starts it armed, at cruise speed and ``altitude_m``
    above home, loitering (``LOITER``) around the start point.
    """

    x_m: float = 0.0
    y_m: float = 0.0
    heading_rad: float = 0.0
    airborne: bool = False
    altitude_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "heading_rad", "altitude_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
        if self.airborne and self.altitude_m <= 0.0:
            raise ValueError(f"altitude_m: expected > 0 for an airborne start, got {self.altitude_m!r}")
        if not self.airborne and self.altitude_m != 0.0:
            raise ValueError(f"altitude_m: expected 0 for a start on the ground, got {self.altitude_m!r}")


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Snapshot of the aircraft for telemetry.

    ``roll_rad``/``pitch_rad`` use the aircraft convention (right wing down,
    nose up positive); ``yaw_rad`` is the MAVLink yaw (from north, clockwise,
    in ``[-pi, pi)``).  ``mission_state`` is a ``MISSION_STATE`` value.
    """

    time_s: float
    x_m: float
    y_m: float
    lat_deg: float
    lon_deg: float
    altitude_m: float
    altitude_amsl_m: float
    heading_rad: float
    yaw_rad: float
    speed_m_s: float
    climb_rate_m_s: float
    turn_rate_rad_s: float
    roll_rad: float
    pitch_rad: float
    armed: bool
    airborne: bool
    mode: FlightMode
    mission_seq: int
    mission_count: int
    mission_state: int
    ground_vx_east_m_s: float = math.nan  # NaN: no wind, the air velocity along heading_rad
    ground_vy_north_m_s: float = math.nan


# --------------------------------------------------------------------------- mission validation


class MissionRejected(ValueError):
    """A mission the aircraft cannot fly.

    Attributes
    ----------
    seq : int
        Offending item.
    mav_mission_result : int
        The ``MAV_MISSION_RESULT`` to send back in ``MISSION_ACK``.
    """

    def __init__(self, seq: int, mav_mission_result: int, message: str) -> None:
        super().__init__(f"mission item {seq}: {message}")
        self.seq = seq
        self.mav_mission_result = mav_mission_result


def validate_mission(items: Sequence[MissionItemInt]) -> None:
    """Check that ``items`` is a mission this aircraft can store and fly.

    Raises
    ------
    MissionRejected
        If ``items[i].seq != i``, the mission type is not ``MISSION``, a
        positioned NAV command is not in a global frame, or a latitude /
        longitude is out of range.

    Examples
    --------
    >>> validate_mission([MissionItemInt(seq=0, frame=0, command=16)])
    >>> validate_mission([MissionItemInt(seq=1, frame=0, command=16)])  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    ...
    MissionRejected: mission item 1: seq: expected 0 (its index), got 1
    """
    for index, item in enumerate(items):
        if not isinstance(item, MissionItemInt):
            raise MissionRejected(
                index, mavlink2.MAV_MISSION_ERROR, f"expected a MissionItemInt, got {item!r}"
            )
        if item.seq != index:
            raise MissionRejected(
                item.seq,
                mavlink2.MAV_MISSION_INVALID_SEQUENCE,
                f"seq: expected {index} (its index), got {item.seq}",
            )
        if item.mission_type != MissionType.MISSION:
            raise MissionRejected(
                index,
                mavlink2.MAV_MISSION_UNSUPPORTED,
                f"mission_type: expected 0 (MISSION), got {item.mission_type}",
            )
        if index == 0:
            continue  # home: overwritten by the vehicle, never flown
        if item.command in _POSITIONED_NAV and item.frame not in _GLOBAL_FRAMES:
            raise MissionRejected(
                index,
                mavlink2.MAV_MISSION_UNSUPPORTED_FRAME,
                f"frame: expected a global frame (0, 3, 5, 6, 10, 11) for command {item.command}, "
                f"got {item.frame}",
            )
        if item.command in _POSITIONED_NAV:
            if not -900_000_000 <= item.x <= 900_000_000:
                raise MissionRejected(
                    index,
                    mavlink2.MAV_MISSION_INVALID_PARAM5_X,
                    f"x: expected a latitude in degE7, got {item.x}",
                )
            if not -1_800_000_000 <= item.y <= 1_800_000_000:
                raise MissionRejected(
                    index,
                    mavlink2.MAV_MISSION_INVALID_PARAM6_Y,
                    f"y: expected a longitude in degE7, got {item.y}",
                )


# --------------------------------------------------------------------------- internal legs


class _LegKind(Enum):
    HOLD = "hold"  # keep heading (MANUAL)
    TAKEOFF = "takeoff"  # climb straight ahead
    WAYPOINT = "waypoint"
    LOITER = "loiter"
    CIRCLE = "circle"  # constant-rate turn, no position


@dataclass(frozen=True, slots=True)
class _Leg:
    kind: _LegKind
    altitude_m: float
    target: XY = (0.0, 0.0)
    prev: XY = (0.0, 0.0)
    seq: int | None = None  # mission item, None outside a mission
    accept_radius_m: float = 0.0
    radius_m: float = 0.0
    direction: int = -1
    loiter_time_s: float = 0.0  # NAV_LOITER_TIME, 0 = not timed
    loiter_turns: float = 0.0  # NAV_LOITER_TURNS, 0 = not counted
    complete_on_arrival: bool = False  # NAV_RETURN_TO_LAUNCH


def _is_nav(item: MissionItemInt) -> bool:
    return bool(item.command <= _NAV_LAST)


def _first_flight_nav(items: Sequence[MissionItemInt]) -> int | None:
    """First NAV item after home that is not NAV_TAKEOFF."""
    for item in items[1:]:
        if _is_nav(item) and item.command != _CMD_TAKEOFF:
            return item.seq
    return None


# --------------------------------------------------------------------------- simulator


class FixedWingSim:
    """One simulated fixed-wing aircraft with an ArduPlane-like autopilot.

    Parameters
    ----------
    params : AirframeParams
        Performance and autopilot parameters.
    origin : GeoOrigin
        Geodetic point of local ``(0, 0)``; its altitude is the home altitude.
    start : StartState
        Initial position, heading and whether airborne.  The start point is home.
    targets : sequence of (x_m, y_m)
        Hidden targets for the sensor (local metres).
    arm_ready_after_s : float
        Arming is refused (pre-arm check) until this much simulated time
        after boot, unless forced.
    arm_refusal : (CommandResult, str or sequence of (until_s, str))
        Result and CRITICAL text of a refused arm (default: the stub's kind
        ``TEMPORARILY_REJECTED``; the ArduPlane profile uses ArduPlane's
        ``FAILED`` and its texts by boot stage: the text of the first stage
        whose ``until_s`` is after the present time, else the last one).

    Attributes are read-only views of the state (``x_m``, ``y_m``,
    ``heading_rad``, ``speed_m_s``, ``altitude_m``, ``armed``, ``mode``, ...);
    change them through the methods.

    Examples
    --------
    >>> sim = FixedWingSim(arm_ready_after_s=10.0)
    >>> sim.arm().result.name
    'TEMPORARILY_REJECTED'
    >>> _ = sim.step(10.0)
    >>> sim.arm().result.name
    'ACCEPTED'
    """

    def __init__(
        self,
        *,
        params: AirframeParams | None = None,
        origin: GeoOrigin = DEFAULT_ORIGIN,
        start: StartState | None = None,
        targets: Sequence[XY] = (),
        arm_ready_after_s: float = 0.0,
        arm_refusal: tuple[CommandResult, str | Sequence[tuple[float, str]]] = (
            CommandResult.TEMPORARILY_REJECTED,
            "PreArm: AHRS: waiting for home",
        ),
    ) -> None:
        self._p = params if params is not None else AirframeParams()
        start = start if start is not None else StartState()
        if not (math.isfinite(arm_ready_after_s) and arm_ready_after_s >= 0.0):
            raise ValueError(f"arm_ready_after_s: expected a finite number >= 0, got {arm_ready_after_s!r}")
        self._frame = LocalFrame(origin)
        self._origin = origin
        self._targets: tuple[XY, ...] = tuple((float(t[0]), float(t[1])) for t in targets)
        for i, (tx, ty) in enumerate(self._targets):
            if not (math.isfinite(tx) and math.isfinite(ty)):
                raise ValueError(f"targets[{i}]: expected finite (x_m, y_m), got {(tx, ty)!r}")
        self._arm_ready_after_s = float(arm_ready_after_s)
        texts = arm_refusal[1]
        stages = ((math.inf, texts),) if isinstance(texts, str) else tuple((float(t), str(x)) for t, x in texts)
        if not stages:
            raise ValueError("arm_refusal: expected a text or at least one (until_s, text) stage")
        self._arm_refusal = (CommandResult(arm_refusal[0]), stages)
        self._detected: set[int] = set()
        self._events: list[SimEvent] = []

        self.time_s = 0.0
        self._x = float(start.x_m)
        self._y = float(start.y_m)
        self._heading = wrap_pi(float(start.heading_rad))
        self._home: XY = (self._x, self._y)
        self._altitude = float(start.altitude_m)
        self._climb = 0.0
        self._turn_rate = 0.0
        self._bank = 0.0
        self._wind: tuple[float, float] = (0.0, 0.0)
        self._speed_cmd = self._p.cruise_speed_m_s
        self._airborne = start.airborne
        self._armed = start.airborne
        self._speed = self._p.cruise_speed_m_s if start.airborne else 0.0
        self._mode = FlightMode.LOITER if start.airborne else FlightMode.MANUAL

        self._mission: tuple[MissionItemInt, ...] = ()
        self._run_prefix_dos = False
        self._current_seq = 0
        self._resume_seq = 1
        self._mission_done = False
        self._mission_started = False
        self._leg: _Leg | None = None
        self._loiter_clock_s: float | None = None
        self._loiter_turned_rad = 0.0
        if start.airborne:
            self._leg = self._loiter_here()
        else:
            self._leg = self._hold_leg()

    # ------------------------------------------------------------------ read-only state

    @property
    def params(self) -> AirframeParams:
        """Airframe parameters."""
        return self._p

    @property
    def frame(self) -> LocalFrame:
        """The local frame used for lat/lon conversion."""
        return self._frame

    @property
    def x_m(self) -> float:
        """East position in metres."""
        return self._x

    @property
    def y_m(self) -> float:
        """North position in metres."""
        return self._y

    @property
    def heading_rad(self) -> float:
        """Course, math angle from east, counter-clockwise, in ``[-pi, pi)``."""
        return self._heading

    @property
    def speed_m_s(self) -> float:
        """Airspeed (= ground speed) in m/s."""
        return self._speed

    @property
    def commanded_speed_m_s(self) -> float:
        """Commanded airspeed in m/s."""
        return self._speed_cmd

    @property
    def altitude_m(self) -> float:
        """Altitude above home in metres."""
        return self._altitude

    @property
    def turn_rate_rad_s(self) -> float:
        """Heading rate of the last step (counter-clockwise positive)."""
        return self._turn_rate

    @property
    def armed(self) -> bool:
        """Whether the motor is armed."""
        return self._armed

    @property
    def airborne(self) -> bool:
        """Whether the aircraft is flying."""
        return self._airborne

    @property
    def mode(self) -> FlightMode:
        """Current flight mode."""
        return self._mode

    @property
    def home_xy(self) -> XY:
        """Home position (local metres)."""
        return self._home

    @property
    def mission(self) -> tuple[MissionItemInt, ...]:
        """The stored mission (``seq 0`` is home)."""
        return self._mission

    @property
    def current_seq(self) -> int:
        """The mission item ``MISSION_CURRENT`` reports."""
        return self._current_seq

    @property
    def mission_complete(self) -> bool:
        """Whether the last mission item has been done."""
        return self._mission_done

    @property
    def detected_targets(self) -> frozenset[int]:
        """Indices of targets already detected."""
        return frozenset(self._detected)

    def max_turn_rate_rad_s(self) -> float:
        """Turn-rate limit ``V / Rmin`` at the current speed (0 when stopped)."""
        if self._speed <= 0.0:
            return 0.0
        return max_turn_rate_rad_s(self._speed, self._p.max_bank_rad)

    def state(self) -> VehicleState:
        """Snapshot of the state, with latitude/longitude, for telemetry."""
        lat, lon = self._frame.to_wgs84(self._x, self._y)
        speed = self._speed
        roll = -math.atan(speed * self._turn_rate / G_M_S2) if self._airborne else 0.0
        gvx, gvy = self.ground_velocity_m_s()
        pitch = math.asin(max(-1.0, min(1.0, self._climb / speed))) if speed > 0.0 and self._airborne else 0.0
        return VehicleState(
            time_s=self.time_s,
            x_m=self._x,
            y_m=self._y,
            lat_deg=lat,
            lon_deg=lon,
            altitude_m=self._altitude,
            altitude_amsl_m=self._origin.alt_m + self._altitude,
            heading_rad=self._heading,
            yaw_rad=wrap_pi(0.5 * math.pi - self._heading),
            speed_m_s=speed,
            climb_rate_m_s=self._climb,
            turn_rate_rad_s=self._turn_rate,
            roll_rad=roll,
            pitch_rad=pitch,
            armed=self._armed,
            airborne=self._airborne,
            mode=self._mode,
            mission_seq=self._current_seq,
            mission_count=len(self._mission),
            mission_state=self._mission_state(),
            ground_vx_east_m_s=gvx,
            ground_vy_north_m_s=gvy,
        )

    def ground_velocity_m_s(self) -> tuple[float, float]:
        """Ground velocity (east, north): air velocity plus the wind while airborne."""
        wx, wy = self._wind if self._airborne else (0.0, 0.0)
        return self._speed * math.cos(self._heading) + wx, self._speed * math.sin(self._heading) + wy

    def _mission_state(self) -> int:
        if len(self._mission) <= 1:
            return int(mavlink2.MISSION_STATE_NO_MISSION)
        if self._mission_done:
            return int(mavlink2.MISSION_STATE_COMPLETE)
        if not self._mission_started:
            return int(mavlink2.MISSION_STATE_NOT_STARTED)
        if self._mode == FlightMode.AUTO:
            return int(mavlink2.MISSION_STATE_ACTIVE)
        return int(mavlink2.MISSION_STATE_PAUSED)

    # ------------------------------------------------------------------ events

    def drain_events(self) -> list[SimEvent]:
        """Return and forget the events queued since the last call (or step)."""
        events, self._events = self._events, []
        return events

    def _emit(self, event: SimEvent) -> None:
        self._events.append(event)

    def _text(self, severity: Severity, text: str) -> StatusText:
        status = StatusText(severity, text)
        self._emit(status)
        return status

    def _set_current(self, seq: int) -> None:
        if seq != self._current_seq:
            self._current_seq = seq
            self._emit(MissionCurrentChanged(seq))

    # ------------------------------------------------------------------ mission API

    def set_mission(self, items: Sequence[MissionItemInt]) -> None:
        """Replace the whole mission atomically (see the module docstring).

        Raises
        ------
        MissionRejected
            If the mission is invalid; the old mission is kept.
        """
        new = tuple(items)
        validate_mission(new)
        old = self._mission
        cur = self._current_seq
        if (
            self._airborne
            and self._mode == FlightMode.AUTO
            and self._mission_started
            and not self._mission_done
            and self._leg is not None
            and 0 < cur < min(len(old), len(new))
            and _is_nav(new[cur])
            and new[cur] == old[cur]
        ):
            # The active NAV item is unchanged at the same seq (the GCS appended
            # the next segment): keep flying the current leg, like ArduPilot
            # keeping its current index across a mission upload.
            self._mission = new
            return
        was_running = self._mission_started and not self._mission_done
        self._mission = new
        self._run_prefix_dos = False
        self._mission_done = False
        self._mission_started = False
        if self._airborne:
            first = _first_flight_nav(new)
            # ArduPilot keeps its current index across an upload while that index is
            # still in the mission (AP_Mission::restart_current_nav_cmd ->
            # set_current_cmd(index)): whatever the new item there is, the DO items
            # from that index run and the next NAV item starts.  Never back to the start.
            keep_index = was_running and first is not None and first <= cur < len(new)
            if self._mode == FlightMode.AUTO:
                self._mission_started = True
                if first is None:
                    self._complete_mission()
                    return
                if keep_index:
                    # e.g. the old final loiter became the first waypoint of the appended
                    # segment, or a DO_CHANGE_SPEED followed by that waypoint
                    self._start_from(cur)
                    return
                for item in new[1:first]:
                    if not _is_nav(item):
                        self._run_do(item)
                self._start_from(first)
            elif keep_index:
                # paused mission (LOITER, GUIDED...): the next AUTO resumes at the same index
                self._mission_started = True
                self._resume_seq = cur
                self._set_current(cur)
            else:
                self._resume_seq = first if first is not None else len(new)
                self._run_prefix_dos = True
                self._set_current(self._resume_seq if first is not None else 0)
        else:
            self._resume_seq = 1
            self._set_current(1 if len(new) > 1 else 0)
            if self._mode == FlightMode.AUTO:
                self._leg = None  # restart on the ground

    def clear_mission(self) -> None:
        """Delete the mission.  In ``AUTO`` in the air this ends the mission."""
        self._mission = ()
        self._run_prefix_dos = False
        self._mission_started = False
        self._resume_seq = 1
        self._set_current(0)
        if self._mode == FlightMode.AUTO and self._airborne:
            self._complete_mission()
        else:
            self._mission_done = False
            if self._mode == FlightMode.AUTO:
                self._leg = None

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item (``MISSION_SET_CURRENT``).

        ``seq 0`` (home) means ``seq 1``.  In ``AUTO`` (armed) the item starts
        now, tracking from the present position; otherwise it is where the
        next ``AUTO`` resumes.

        Returns
        -------
        bool
            ``False`` (nothing changed) if ``seq`` is not a valid item.
        """
        n = len(self._mission)
        if not 0 <= seq < n:
            return False
        if seq == 0:
            if n < 2:
                return False
            seq = 1
        self._mission_done = False
        self._run_prefix_dos = False
        if self._mode == FlightMode.AUTO and self._armed:
            self._mission_started = True
            self._start_from(seq)
        else:
            self._resume_seq = seq
            self._set_current(seq)
        return True

    # ------------------------------------------------------------------ mission execution

    def _start_from(self, seq: int) -> None:
        """Run DO items from ``seq`` up to the next NAV item, then start it."""
        index = seq
        while index < len(self._mission) and not _is_nav(self._mission[index]):
            self._run_do(self._mission[index])
            index += 1
        self._start_nav(index, prev=(self._x, self._y))

    def _start_nav(self, index: int, prev: XY) -> None:
        """Start NAV item ``index``, skipping unflyable NAV items (and running DO items in between)."""
        while index < len(self._mission):
            item = self._mission[index]
            if item.command in _FLOWN_NAV:
                break
            if _is_nav(item):
                self._text(Severity.WARNING, f"Skipping unsupported mission command {item.command}")
            else:
                self._run_do(item)
            index += 1
        if index >= len(self._mission):
            self._complete_mission()
            return
        item = self._mission[index]
        self._leg = self._leg_for(item, prev)
        self._loiter_clock_s = None
        self._loiter_turned_rad = 0.0
        self._set_current(index)

    def _item_xy_alt(self, item: MissionItemInt) -> tuple[XY, float]:
        if item.x == 0 and item.y == 0:
            return (self._x, self._y), self._altitude
        x, y = self._frame.to_local(item.x / 1e7, item.y / 1e7)
        if item.frame in _ABSOLUTE_FRAMES:
            alt = float(item.z) - self._origin.alt_m
        else:
            alt = float(item.z)
        return (x, y), alt

    def _leg_for(self, item: MissionItemInt, prev: XY) -> _Leg:
        p = self._p
        if item.command == _CMD_TAKEOFF:
            alt = float(item.z) - self._origin.alt_m if item.frame in _ABSOLUTE_FRAMES else float(item.z)
            return _Leg(_LegKind.TAKEOFF, altitude_m=alt, target=(self._x, self._y), seq=item.seq)
        if item.command == _CMD_RTL:
            return _Leg(
                _LegKind.LOITER,
                altitude_m=p.rtl_altitude_m,
                target=self._home,
                seq=item.seq,
                radius_m=p.loiter_radius_m,
                direction=-1,
                complete_on_arrival=True,
            )
        target, alt = self._item_xy_alt(item)
        if item.command == _CMD_WAYPOINT:
            accept = item.param2 if item.param2 > 0.0 else p.waypoint_radius_m
            return _Leg(
                _LegKind.WAYPOINT,
                altitude_m=alt,
                target=target,
                prev=prev,
                seq=item.seq,
                accept_radius_m=accept,
            )
        radius = abs(item.param3) if item.param3 != 0.0 else p.loiter_radius_m
        direction = 1 if item.param3 < 0.0 else -1
        return _Leg(
            _LegKind.LOITER,
            altitude_m=alt,
            target=target,
            seq=item.seq,
            radius_m=radius,
            direction=direction,
            loiter_time_s=max(item.param1, 0.0) if item.command == _CMD_LOITER_TIME else 0.0,
            loiter_turns=max(item.param1, 0.0) if item.command == _CMD_LOITER_TURNS else 0.0,
        )

    def _run_do(self, item: MissionItemInt) -> None:
        if item.command == _CMD_CHANGE_SPEED:
            self._change_speed(item.param2)
        else:
            self._text(Severity.WARNING, f"Skipping unsupported mission command {item.command}")

    def _change_speed(self, speed_m_s: float) -> None:
        if math.isfinite(speed_m_s) and speed_m_s > 0.0:
            self._speed_cmd = min(max(speed_m_s, self._p.min_speed_m_s), self._p.max_speed_m_s)

    def _complete_mission(self) -> None:
        self._mission_done = True
        self._resume_seq = 1
        if self._p.mission_end == MissionEndAction.RTL:
            self._text(Severity.INFO, "Mission complete, changing mode to RTL")
            self._enter_mode(FlightMode.RTL)
        else:
            self._text(Severity.INFO, "Mission complete, loitering")
            self._leg = self._loiter_here()

    def _mission_leg_done(self, leg: _Leg, reason: str) -> None:
        assert leg.seq is not None
        self._emit(MissionItemReached(leg.seq))
        if reason:
            self._text(Severity.INFO, reason)
        prev = leg.target if leg.kind == _LegKind.WAYPOINT else (self._x, self._y)
        index = leg.seq + 1
        while index < len(self._mission) and not _is_nav(self._mission[index]):
            self._run_do(self._mission[index])
            index += 1
        self._start_nav(index, prev=prev)

    # ------------------------------------------------------------------ legs outside missions

    def _hold_leg(self) -> _Leg:
        return _Leg(_LegKind.HOLD, altitude_m=self._altitude)

    def _loiter_here(self) -> _Leg:
        return _Leg(
            _LegKind.LOITER,
            altitude_m=self._altitude,
            target=(self._x, self._y),
            radius_m=self._p.loiter_radius_m,
            direction=-1,
        )

    # ------------------------------------------------------------------ modes and commands

    def _enter_mode(self, mode: FlightMode) -> None:
        if mode == self._mode:
            return
        if self._mode == FlightMode.AUTO and not self._mission_done and self._leg is not None:
            if self._leg.seq is not None:
                self._resume_seq = self._leg.seq
        self._mode = mode
        self._emit(ModeChanged(mode))
        p = self._p
        if mode == FlightMode.AUTO:
            self._leg = None
            if self._armed:
                self._begin_auto()
        elif mode in (FlightMode.LOITER, FlightMode.GUIDED):
            self._leg = self._loiter_here()
        elif mode == FlightMode.RTL:
            self._leg = _Leg(
                _LegKind.LOITER, altitude_m=p.rtl_altitude_m, target=self._home, radius_m=p.loiter_radius_m
            )
        elif mode == FlightMode.CIRCLE:
            self._leg = _Leg(_LegKind.CIRCLE, altitude_m=self._altitude, radius_m=p.loiter_radius_m)
        elif mode == FlightMode.TAKEOFF:
            self._leg = _Leg(_LegKind.TAKEOFF, altitude_m=max(p.takeoff_altitude_m, self._altitude))
        else:
            self._leg = self._hold_leg()

    def _begin_auto(self) -> None:
        if self._mission_done:
            self._mission_done = False
            self._resume_seq = 1
        self._mission_started = True
        if self._resume_seq >= len(self._mission):
            self._complete_mission()
            return
        if self._run_prefix_dos:
            # A mission replaced in the air resumes after home/takeoff: apply the DO items skipped.
            self._run_prefix_dos = False
            for item in self._mission[1 : self._resume_seq]:
                if not _is_nav(item):
                    self._run_do(item)
        self._start_from(self._resume_seq)

    def set_mode(self, mode: int) -> CommandOutcome:
        """Change flight mode (ArduPlane ``custom_mode`` number).

        Returns ``DENIED`` for a mode number this autopilot does not have.
        """
        try:
            new = FlightMode(int(mode))
        except (ValueError, OverflowError):
            return CommandOutcome(
                CommandResult.DENIED, (self._text(Severity.WARNING, f"Unknown mode {mode}"),)
            )
        self._enter_mode(new)
        return CommandOutcome(CommandResult.ACCEPTED)

    def arm(self, force: bool = False) -> CommandOutcome:
        """Arm; refused before ``arm_ready_after_s`` unless ``force``."""
        if self._armed:
            return CommandOutcome(CommandResult.ACCEPTED)
        if not force and self.time_s + _TIME_EPS_S < self._arm_ready_after_s:
            result, stages = self._arm_refusal
            refusal = next((text for until_s, text in stages if self.time_s < until_s), stages[-1][1])
            return CommandOutcome(result, (self._text(Severity.CRITICAL, refusal),))
        self._armed = True
        if not self._airborne:
            self._home = (self._x, self._y)
        self._text(Severity.INFO, "Throttle armed")
        if self._mode == FlightMode.AUTO:
            self._begin_auto()
        return CommandOutcome(CommandResult.ACCEPTED)

    def disarm(self, force: bool = False) -> CommandOutcome:
        """Disarm; refused in the air unless ``force`` (which drops the aircraft)."""
        if not self._armed:
            return CommandOutcome(CommandResult.ACCEPTED)
        if self._airborne and not force:
            text = self._text(Severity.WARNING, "Disarm refused: in flight")
            return CommandOutcome(CommandResult.DENIED, (text,))
        self._armed = False
        self._airborne = False
        self._speed = 0.0
        self._altitude = 0.0
        self._climb = 0.0
        self._turn_rate = 0.0
        self._text(Severity.INFO, "Throttle disarmed")
        if self._mode == FlightMode.AUTO:
            self._leg = None
        return CommandOutcome(CommandResult.ACCEPTED)

    def guided_goto(self, x_m: float, y_m: float, altitude_m: float) -> CommandOutcome:
        """Switch to ``GUIDED`` and loiter at ``(x_m, y_m)`` (``DO_REPOSITION``)."""
        if not (math.isfinite(x_m) and math.isfinite(y_m) and math.isfinite(altitude_m)):
            return CommandOutcome(CommandResult.DENIED)
        self._enter_mode(FlightMode.GUIDED)
        self._leg = _Leg(
            _LegKind.LOITER, altitude_m=altitude_m, target=(x_m, y_m), radius_m=self._p.loiter_radius_m
        )
        return CommandOutcome(CommandResult.ACCEPTED)

    def handle_command(self, command: int, params: Sequence[float]) -> CommandOutcome:
        """Execute a ``COMMAND_LONG``/``COMMAND_INT`` command.

        Parameters
        ----------
        command : int
            ``MAV_CMD`` id.
        params : sequence of 7 floats
            ``param1..param7``; for ``COMMAND_INT`` pass ``x``/``y`` converted
            to degrees.

        Supported: ``COMPONENT_ARM_DISARM`` (``param2`` 2989 forces arming,
        21196 forces disarming), ``DO_SET_MODE`` (``param1`` must have
        ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``, ``param2`` the mode),
        ``MISSION_START`` (``param1`` first item, 0 = resume),
        ``NAV_RETURN_TO_LAUNCH``, ``DO_CHANGE_SPEED`` (``param2`` m/s) and
        ``DO_REPOSITION`` (``param5..7`` lat, lon, relative alt; outside
        ``GUIDED`` only with ``MAV_DO_REPOSITION_FLAGS_CHANGE_MODE`` in
        ``param2``).  Anything else is ``UNSUPPORTED``.
        """
        if len(params) != 7:
            raise ValueError(f"params: expected 7 values (param1..param7), got {len(params)}")
        p = [float(v) for v in params]
        if command == _CMD_ARM_DISARM:
            if p[0] == 1.0:
                return self.arm(force=p[1] == FORCE_ARM_MAGIC)
            if p[0] == 0.0:
                return self.disarm(force=p[1] == FORCE_DISARM_MAGIC)
            return CommandOutcome(CommandResult.DENIED)
        if command == _CMD_SET_MODE:
            if not math.isfinite(p[0]) or not int(p[0]) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return CommandOutcome(CommandResult.DENIED)
            if not math.isfinite(p[1]):
                return CommandOutcome(CommandResult.DENIED)
            return self.set_mode(int(p[1]))
        if command == _CMD_MISSION_START:
            if len(self._mission) < 2:
                return CommandOutcome(CommandResult.DENIED, (self._text(Severity.WARNING, "No mission"),))
            first = int(p[0]) if math.isfinite(p[0]) else 0
            if first >= len(self._mission) or first < 0:
                return CommandOutcome(CommandResult.DENIED)
            if first > 0:
                self._resume_seq = first
                self._mission_done = False
            elif self._mission_done:
                self._resume_seq = 1
            if self._mode == FlightMode.AUTO:
                if first > 0 or self._mission_done:
                    self._mission_done = False
                    self._mission_started = True
                    self._start_from(self._resume_seq)
            else:
                self._enter_mode(FlightMode.AUTO)
            return CommandOutcome(CommandResult.ACCEPTED)
        if command == _CMD_RTL:
            self._enter_mode(FlightMode.RTL)
            return CommandOutcome(CommandResult.ACCEPTED)
        if command == _CMD_CHANGE_SPEED:
            if not (math.isfinite(p[1]) and p[1] > 0.0):
                return CommandOutcome(CommandResult.DENIED)
            self._change_speed(p[1])
            return CommandOutcome(CommandResult.ACCEPTED)
        if command == _CMD_REPOSITION:
            lat, lon, alt = p[4], p[5], p[6]
            if not (math.isfinite(lat) and math.isfinite(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
                return CommandOutcome(CommandResult.DENIED)
            change_mode = math.isfinite(p[1]) and int(p[1]) & mavlink2.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
            if self._mode != FlightMode.GUIDED and not change_mode:
                return CommandOutcome(
                    CommandResult.FAILED
                )  # ArduPlane: only in GUIDED unless asked to switch
            x, y = self._frame.to_local(lat, lon)
            return self.guided_goto(x, y, alt if math.isfinite(alt) else self._altitude)
        return CommandOutcome(CommandResult.UNSUPPORTED)

    # ------------------------------------------------------------------ physics

    def step(self, dt_s: float) -> list[SimEvent]:
        """Advance the simulation by ``dt_s`` seconds (sub-stepped at 0.05 s).

        Returns
        -------
        list of SimEvent
            Everything that happened since the previous call, in order
            (including events of commands handled in between).
        """
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s: expected a finite number > 0, got {dt_s!r}")
        n = max(1, math.ceil(dt_s / _MAX_SUBSTEP_S - 1e-9))
        h = dt_s / n
        for _ in range(n):
            self._advance(h)
            self.time_s += h
        return self.drain_events()

    def _advance(self, h: float) -> None:
        p = self._p
        if not self._armed:
            return
        if self._mode == FlightMode.AUTO and self._leg is None:
            self._begin_auto()
        leg = self._leg
        if not self._airborne:
            if leg is None or self._mode not in (FlightMode.AUTO, FlightMode.TAKEOFF):
                return
            if leg.kind in (_LegKind.HOLD, _LegKind.CIRCLE):
                return
            self._speed += (self._speed_cmd - self._speed) * (1.0 - math.exp(-h / p.speed_time_constant_s))
            self._move(h, 0.0)
            if self._speed >= p.min_speed_m_s:
                self._airborne = True
                self._speed = max(self._speed, p.min_speed_m_s)
            return
        if leg is None:  # pragma: no cover - AUTO always has a leg once begun
            leg = self._hold_leg()
            self._leg = leg
        speed_cmd = min(max(self._speed_cmd, p.min_speed_m_s), p.max_speed_m_s)
        self._speed += (speed_cmd - self._speed) * (1.0 - math.exp(-h / p.speed_time_constant_s))
        self._speed = min(max(self._speed, p.min_speed_m_s), p.max_speed_m_s)
        if not p.wind.calm:
            self._wind = p.wind.velocity_m_s(self.time_s)
        # L1 steers the ground course at ground speed; its lateral acceleration becomes a bank
        if p.wind.calm:
            course, gs = self._heading, self._speed
        else:
            gvx, gvy = self.ground_velocity_m_s()
            course, gs = math.atan2(gvy, gvx), max(math.hypot(gvx, gvy), 1.0)
        limit = max_turn_rate_rad_s(self._speed, p.max_bank_rad) * self._speed / gs
        rate_g, captured = self._guidance(leg, limit, course, gs)
        rate = rate_g * gs / self._speed
        if p.roll.roll_time_constant_s > 0.0:
            self._bank, rate = roll_step(self._bank, rate, self._speed, p.max_bank_rad, p.roll, h)
        error = leg.altitude_m - self._altitude
        self._climb = min(max(error / p.altitude_time_constant_s, -p.max_sink_rate_m_s), p.max_climb_rate_m_s)
        self._altitude += self._climb * h
        x0, y0 = self._x, self._y
        self._move(h, rate)
        self._sense(x0, y0)
        self._check_leg(leg, captured, h)

    def _guidance(self, leg: _Leg, limit: float, course_rad: float, ground_speed_m_s: float) -> tuple[float, bool]:
        pos = (self._x, self._y)
        if leg.kind == _LegKind.WAYPOINT:
            cmd = l1_waypoint(pos, course_rad, ground_speed_m_s, leg.prev, leg.target, limit, self._p.l1)
            return cmd.turn_rate_rad_s, cmd.captured
        if leg.kind == _LegKind.LOITER:
            radius = max(leg.radius_m, min_turn_radius_m(self._speed, self._p.max_bank_rad))
            cmd = l1_loiter(
                pos, course_rad, ground_speed_m_s, leg.target, radius, leg.direction, limit, self._p.l1
            )
            return cmd.turn_rate_rad_s, cmd.captured
        if leg.kind == _LegKind.CIRCLE:
            rate = leg.direction * ground_speed_m_s / max(leg.radius_m, 1.0)
            return min(max(rate, -limit), limit), True
        return 0.0, True

    def _move(self, h: float, rate: float) -> None:
        v = self._speed
        chi = self._heading
        if abs(rate) > 1e-9:
            chi1 = chi + rate * h
            self._x += v / rate * (math.sin(chi1) - math.sin(chi))
            self._y += v / rate * (math.cos(chi) - math.cos(chi1))
        else:
            self._x += v * math.cos(chi) * h
            self._y += v * math.sin(chi) * h
        if self._airborne:
            self._x += self._wind[0] * h
            self._y += self._wind[1] * h
        self._heading = wrap_pi(chi + rate * h)
        self._turn_rate = rate

    def _sense(self, x0: float, y0: float) -> None:
        radius = self._p.sensor_radius_m
        dx, dy = self._x - x0, self._y - y0
        seg_sq = dx * dx + dy * dy
        for index, (tx, ty) in enumerate(self._targets):
            if index in self._detected:
                continue
            t = 0.0 if seg_sq <= 0.0 else min(max(((tx - x0) * dx + (ty - y0) * dy) / seg_sq, 0.0), 1.0)
            if math.hypot(x0 + t * dx - tx, y0 + t * dy - ty) <= radius:
                self._detected.add(index)
                lat, lon = self._frame.to_wgs84(tx, ty)
                self._emit(TargetDetected(index, tx, ty, lat, lon, self.time_s, self._x, self._y))

    def _check_leg(self, leg: _Leg, captured: bool, h: float) -> None:
        if leg.kind == _LegKind.TAKEOFF:
            if self._altitude >= leg.altitude_m - _TAKEOFF_ALT_TOLERANCE_M:
                if leg.seq is not None and self._mode == FlightMode.AUTO:
                    self._mission_leg_done(leg, "")
                elif self._mode == FlightMode.TAKEOFF:
                    self._leg = self._loiter_here()
            return
        if leg.seq is None or self._mode != FlightMode.AUTO or leg is not self._leg:
            return
        dist = math.hypot(self._x - leg.target[0], self._y - leg.target[1])
        if leg.kind == _LegKind.WAYPOINT:
            if dist <= leg.accept_radius_m:
                self._mission_leg_done(leg, f"Reached waypoint #{leg.seq} dist {dist:.0f}m")
            elif passed_finish_line((self._x, self._y), leg.prev, leg.target):
                self._mission_leg_done(leg, f"Passed waypoint #{leg.seq} dist {dist:.0f}m")
            return
        if leg.kind != _LegKind.LOITER:
            return
        if leg.complete_on_arrival:
            radius = max(leg.radius_m, min_turn_radius_m(self._speed, self._p.max_bank_rad))
            if dist <= max(radius, self._p.waypoint_radius_m):
                self._mission_leg_done(leg, "Reached RTL location")
            return
        if not captured:
            return
        if leg.loiter_time_s > 0.0:
            if self._loiter_clock_s is None:
                self._loiter_clock_s = self.time_s
            if self.time_s + h - self._loiter_clock_s >= leg.loiter_time_s:
                self._mission_leg_done(leg, f"Loiter time complete #{leg.seq}")
        elif leg.loiter_turns > 0.0:
            self._loiter_turned_rad += abs(self._turn_rate) * h
            if self._loiter_turned_rad >= 2.0 * math.pi * leg.loiter_turns:
                self._mission_leg_done(leg, f"Loiter turns complete #{leg.seq}")
