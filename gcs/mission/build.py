"""Turn planned trajectories into ArduPilot MAVLink mission items and a geofence.

A planned trajectory is a table of samples at a fixed time step,
``[t_s, x_m, y_m, heading_rad, speed_m_s]`` (local frame, ``x`` east, ``y``
north, heading counter-clockwise from east).  ArduPlane flies straight lines
between waypoints, so the trajectory is approximated by a polyline whose
vertices are chosen as follows.

Item placement rule
-------------------
1. **Pieces.**  Each interval between two samples gets a turn rate
   ``(heading[i+1] - heading[i]) / dt`` (heading unwrapped).  An interval is
   *straight* when ``|rate| < straight_rate_threshold_deg_s``.  A *junction*
   is a sample where the interval before and the interval after differ in kind
   (straight vs turning), in turn direction, or in turn rate by more than
   ``turn_rate_tolerance_deg_s``.  Junctions cut the trajectory into pieces
   (straight legs and constant-rate arcs).  Every junction gets a waypoint.
2. **Heading steps.**  Each piece whose accumulated absolute heading change
   is ``A`` is split into ``n = ceil(A / max_heading_step_deg)`` parts of equal
   heading change ``A / n <= max_heading_step_deg``.  The split points are
   interpolated along the circular arc through the neighbouring samples, so an
   arc gets a waypoint at least every ``max_heading_step_deg`` (15 deg by
   default) even when one time step turns more than that.  A straight piece
   (``A`` about 0) keeps only its two ends.
3. **Ends.**  The first and the last sample are always waypoints.
4. **Speed.**  Walking the samples, the *commanded* speed starts at the first
   sample's speed (or at ``last_commanded_speed_m_s`` when continuing a
   previous upload).  At the first sample ``j`` whose planned speed differs
   from the commanded one by more than ``speed_tolerance_m_s``, sample
   ``j - 1`` (where the change starts) becomes a waypoint and a
   ``MAV_CMD_DO_CHANGE_SPEED`` to ``speed[j]`` follows it, i.e. sits just before
   the first waypoint flown at the new speed.  ArduPilot runs a DO command
   when the NAV item before it completes, so the leg starting at sample
   ``j - 1`` is flown at the new speed.  With ``command_initial_speed`` (the
   default) a first DO_CHANGE_SPEED to the commanded speed precedes the first
   waypoint.

Item conventions (ArduPilot)
----------------------------
* seq 0 is the home position: ``MAV_CMD_NAV_WAYPOINT`` in ``MAV_FRAME_GLOBAL``
  (altitude AMSL = the frame origin's altitude).  ArduPilot overwrites it with
  the real home on arming.
* seq 1 is ``MAV_CMD_NAV_TAKEOFF`` (param1 = minimum pitch, 15 deg) at the first
  trajectory point, relative altitude ``takeoff_altitude_m`` (by default 40 m, or the
  cruise altitude when lower: the climb to cruise continues on the first legs).
  The planned waypoints inside the take-off run (closer than ``takeoff_clearance_m``
  to home along the first sample's heading) are left out: ArduPlane ends the take-off
  straight ahead and flies to the next waypoint without cross-tracking, so one behind
  it is flown back to (a loop; see :mod:`gcs.mission.takeoff`).
* Waypoints are ``MAV_CMD_NAV_WAYPOINT`` in
  ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` (x/y = lat/lon * 1e7, z = relative
  altitude), param2 = acceptance radius.
* Speed changes are ``MAV_CMD_DO_CHANGE_SPEED`` (param1 = 0 airspeed,
  param2 = speed, param3 = -1 no throttle change) in ``MAV_FRAME_MISSION`` with
  x = y = z = 0.
* The mission ends with ``MAV_CMD_NAV_LOITER_UNLIM`` at the last point
  (param3 = loiter radius, positive clockwise; 0 = autopilot default).
* ``current`` is 1 on the home item (seq 0) and 0 on every other item, so
  every mission has exactly one current item.  MAVSDK (4.x ``MissionRaw``)
  refuses to upload a list whose ``current`` fields do not sum to exactly 1
  (``CURRENT_INVALID``, checked before it sends anything), and QGroundControl
  uploads the same way (it flags the first item it sends, which for
  ArduPilot is home).  ArduPilot ignores ``current`` 0/1 on upload (the
  active item is set with MISSION_SET_CURRENT; 2 and 3 outside an upload mean
  a guided "go to" or an altitude change) and on download reports
  ``current = 1`` on the item it is flying.
* ``seq`` equals the list index.

Fence items are ``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION`` (the search
area) and ``..._EXCLUSION`` (each grown obstacle) in ``MAV_FRAME_GLOBAL``,
param1 = vertex count of the polygon, mission type FENCE.  The first fence
item has ``current = 1`` (MAVSDK applies the same check to geofence
uploads; ArduPilot ignores the field).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.geo.local_frame import LocalFrame
from gcs.mission.takeoff import (
    DEFAULT_TAKEOFF_ALTITUDE_M,
    drop_takeoff_run,
    estimated_takeoff_run_m,
    resequenced,
)
from gcs.protocol.items import MissionItemInt, MissionType

__all__ = [
    "MAV_CMD_DO_CHANGE_SPEED",
    "MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION",
    "MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION",
    "MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION",
    "MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION",
    "MAV_CMD_NAV_FENCE_RETURN_POINT",
    "MAV_CMD_NAV_LOITER_UNLIM",
    "MAV_CMD_NAV_RALLY_POINT",
    "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_NAV_WAYPOINT",
    "MAV_FRAME_GLOBAL",
    "MAV_FRAME_GLOBAL_INT",
    "MAV_FRAME_GLOBAL_RELATIVE_ALT",
    "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT",
    "MAV_FRAME_GLOBAL_TERRAIN_ALT",
    "MAV_FRAME_GLOBAL_TERRAIN_ALT_INT",
    "MAV_FRAME_MISSION",
    "MissionOptions",
    "build_fence",
    "build_mission_for_segments",
    "build_segment_items",
    "build_vehicle_mission",
    "fence_from_plan",
    "follower_mission_options",
    "from_file_frame",
    "home_item",
    "is_global_frame",
    "last_commanded_speed",
    "missions_from_plan",
    "to_file_frame",
    "xy_scale",
]

# MAV_CMD values (checked against pymavlink in the tests).
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_NAV_FENCE_RETURN_POINT = 5000
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION = 5003
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004
MAV_CMD_NAV_RALLY_POINT = 5100

# MAV_FRAME values.
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT = 11

_GLOBAL_FRAMES = frozenset(
    {
        MAV_FRAME_GLOBAL,
        MAV_FRAME_GLOBAL_RELATIVE_ALT,
        MAV_FRAME_GLOBAL_INT,
        MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        MAV_FRAME_GLOBAL_TERRAIN_ALT,
        MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
_TO_FILE_FRAME = {
    MAV_FRAME_GLOBAL_INT: MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: MAV_FRAME_GLOBAL_TERRAIN_ALT,
}
_FROM_FILE_FRAME = {
    MAV_FRAME_GLOBAL_RELATIVE_ALT: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT: MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}

SAMPLE_COLUMNS = ("t_s", "x_m", "y_m", "heading_rad", "speed_m_s")
FloatArray = NDArray[np.float64]


def is_global_frame(frame: int) -> bool:
    """True for frames whose x/y are latitude/longitude."""
    return frame in _GLOBAL_FRAMES


def xy_scale(frame: int) -> float:
    """Scale between ``MISSION_ITEM_INT.x/y`` and the float value in that frame.

    Global frames: degrees * 1e7.  ``MAV_FRAME_MISSION``: the raw param5/6
    value.  Local frames: metres * 1e4 (MAVLink spec).

    Examples
    --------
    >>> xy_scale(MAV_FRAME_GLOBAL_RELATIVE_ALT_INT), xy_scale(MAV_FRAME_MISSION), xy_scale(1)
    (10000000.0, 1.0, 10000.0)
    """
    if frame in _GLOBAL_FRAMES:
        return 1e7
    if frame == MAV_FRAME_MISSION:
        return 1.0
    return 1e4


def to_file_frame(frame: int) -> int:
    """Frame as written to ``.plan``/``.waypoints`` files (QGC uses non-INT frames).

    ``GLOBAL_INT -> GLOBAL``, ``GLOBAL_RELATIVE_ALT_INT -> GLOBAL_RELATIVE_ALT``,
    ``GLOBAL_TERRAIN_ALT_INT -> GLOBAL_TERRAIN_ALT``; others unchanged.
    """
    return _TO_FILE_FRAME.get(frame, frame)


def from_file_frame(frame: int) -> int:
    """Inverse of :func:`to_file_frame` for the frames mts-gcs produces.

    ``GLOBAL_RELATIVE_ALT -> GLOBAL_RELATIVE_ALT_INT`` and
    ``GLOBAL_TERRAIN_ALT -> GLOBAL_TERRAIN_ALT_INT``.  ``GLOBAL`` stays
    ``GLOBAL`` (used for home and fence items), so a ``GLOBAL_INT`` item reads
    back as ``GLOBAL``; the two mean the same thing in ``MISSION_ITEM_INT``.
    """
    return _FROM_FILE_FRAME.get(frame, frame)


@dataclass(frozen=True)
class MissionOptions:
    """How trajectories become mission items.

    Parameters
    ----------
    altitude_m : float
        Cruise altitude relative to home, metres (> 0).
    max_heading_step_deg : float
        Largest heading change between consecutive waypoints, in (0, 180].
    acceptance_radius_m : float
        Waypoint acceptance radius (NAV_WAYPOINT param2), metres (> 0).
    speed_tolerance_m_s : float
        A speed command is issued when the planned speed differs from the last
        commanded one by more than this (> 0).
    loiter_radius_m : float or None
        Final loiter radius, positive clockwise, negative counter-clockwise;
        ``None`` lets the autopilot use its default (param3 = 0).
    takeoff_altitude_m : float or None
        Takeoff altitude relative to home; ``None`` means 40 m
        (:data:`gcs.mission.takeoff.DEFAULT_TAKEOFF_ALTITUDE_M`), or ``altitude_m`` when lower.
        NAV_TAKEOFF ends at this height; the aircraft climbs on to ``altitude_m`` on the first legs.
    takeoff_pitch_deg : float
        Minimum climb pitch for NAV_TAKEOFF (param1), degrees in [0, 45].
    takeoff_clearance_m : float or None
        Waypoints of a mission with NAV_TAKEOFF closer than this to home along the take-off heading
        (the first sample's) are left out, so the first one flown lies beyond the take-off run;
        ``None`` estimates the run from the take-off altitude
        (:func:`gcs.mission.takeoff.estimated_takeoff_run_m`, measured on ArduPlane SITL); 0 keeps all.
    straight_rate_threshold_deg_s : float
        Turn rates below this count as straight flight (>= 0).
    turn_rate_tolerance_deg_s : float
        Turn-rate jumps larger than this between consecutive intervals mark an
        arc-to-arc junction (> 0).
    command_initial_speed : bool
        Put a DO_CHANGE_SPEED to the first planned speed before the first
        waypoint.
    speed_waypoints : bool
        ``True``: a speed change gets its own waypoint where it starts (rule 4).
        ``False``: no extra waypoint; the change goes before the waypoint that ends
        the leg where it starts, at most one per waypoint (the last change wins) -
        the sparse profile of :func:`follower_mission_options`.
    """

    altitude_m: float = 120.0
    max_heading_step_deg: float = 15.0
    acceptance_radius_m: float = 60.0
    speed_tolerance_m_s: float = 0.5
    loiter_radius_m: float | None = None
    takeoff_altitude_m: float | None = None
    takeoff_pitch_deg: float = 15.0
    takeoff_clearance_m: float | None = None
    straight_rate_threshold_deg_s: float = 0.5
    turn_rate_tolerance_deg_s: float = 0.5
    command_initial_speed: bool = True
    speed_waypoints: bool = True

    def __post_init__(self) -> None:
        def finite(name: str, value: object) -> float:
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
            return float(value)

        if finite("altitude_m", self.altitude_m) <= 0:
            raise ValueError(f"altitude_m: expected > 0 m, got {self.altitude_m!r}")
        if not 0 < finite("max_heading_step_deg", self.max_heading_step_deg) <= 180:
            raise ValueError(f"max_heading_step_deg: expected in (0, 180], got {self.max_heading_step_deg!r}")
        if finite("acceptance_radius_m", self.acceptance_radius_m) <= 0:
            raise ValueError(f"acceptance_radius_m: expected > 0 m, got {self.acceptance_radius_m!r}")
        if finite("speed_tolerance_m_s", self.speed_tolerance_m_s) <= 0:
            raise ValueError(f"speed_tolerance_m_s: expected > 0 m/s, got {self.speed_tolerance_m_s!r}")
        if self.loiter_radius_m is not None:
            finite("loiter_radius_m", self.loiter_radius_m)
        if self.takeoff_altitude_m is not None and finite("takeoff_altitude_m", self.takeoff_altitude_m) <= 0:
            raise ValueError(f"takeoff_altitude_m: expected > 0 m, got {self.takeoff_altitude_m!r}")
        if self.takeoff_clearance_m is not None and finite("takeoff_clearance_m", self.takeoff_clearance_m) < 0:
            raise ValueError(f"takeoff_clearance_m: expected >= 0 m, got {self.takeoff_clearance_m!r}")
        if not 0 <= finite("takeoff_pitch_deg", self.takeoff_pitch_deg) <= 45:
            raise ValueError(f"takeoff_pitch_deg: expected in [0, 45] deg, got {self.takeoff_pitch_deg!r}")
        if finite("straight_rate_threshold_deg_s", self.straight_rate_threshold_deg_s) < 0:
            raise ValueError(
                f"straight_rate_threshold_deg_s: expected >= 0, got {self.straight_rate_threshold_deg_s!r}"
            )
        if finite("turn_rate_tolerance_deg_s", self.turn_rate_tolerance_deg_s) <= 0:
            raise ValueError(
                f"turn_rate_tolerance_deg_s: expected > 0, got {self.turn_rate_tolerance_deg_s!r}"
            )

    @property
    def effective_takeoff_altitude_m(self) -> float:
        """Takeoff altitude actually used (40 m, or ``altitude_m`` when lower, when not set)."""
        if self.takeoff_altitude_m is None:
            return min(self.altitude_m, DEFAULT_TAKEOFF_ALTITUDE_M)
        return self.takeoff_altitude_m

    @property
    def effective_takeoff_clearance_m(self) -> float:
        """Take-off clearance actually used (the estimated run when not set)."""
        if self.takeoff_clearance_m is None:
            return estimated_takeoff_run_m(self.effective_takeoff_altitude_m)
        return self.takeoff_clearance_m


def follower_mission_options(
    opts: MissionOptions, speed_tolerance_m_s: float = 3.0, turn_rate_tolerance_deg_s: float = 2.0
) -> MissionOptions:
    """``opts`` for a follower: a sparse speed profile (no waypoint of its own per speed change, a change
    only beyond ``speed_tolerance_m_s``) and arcs merged across turn-rate jumps up to
    ``turn_rate_tolerance_deg_s`` (still a waypoint every ``max_heading_step_deg``, on the planned path).

    The GCS commands each follower's speed from the position reports anyway (formation keeping by
    ``DO_CHANGE_SPEED`` commands), so the mission only needs the profile's large steps as a
    feed-forward that survives a lost link; every item saved keeps the rolling window on the vehicle
    short.

    Examples
    --------
    >>> o = follower_mission_options(MissionOptions(speed_tolerance_m_s=2.0))
    >>> o.speed_tolerance_m_s, o.turn_rate_tolerance_deg_s, o.speed_waypoints
    (3.0, 2.0, False)
    """
    from dataclasses import replace

    return replace(opts, speed_tolerance_m_s=max(opts.speed_tolerance_m_s, speed_tolerance_m_s),
                   turn_rate_tolerance_deg_s=max(opts.turn_rate_tolerance_deg_s, turn_rate_tolerance_deg_s),
                   speed_waypoints=False)


# ---------------------------------------------------------------------------
# validation


def validate_samples(samples: ArrayLike, name: str = "samples") -> FloatArray:
    """Check a trajectory table and return it as a float64 ``(n, 5)`` array.

    Raises
    ------
    ValueError
        Naming ``name`` and the column/row at fault: wrong shape, fewer than
        two rows, non-finite values, times not strictly increasing, or
        speeds not positive.
    """
    try:
        arr = np.array(samples, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name}: expected an (n, 5) numeric table [t_s, x_m, y_m, heading_rad, speed_m_s]"
        ) from None
    if arr.ndim != 2 or arr.shape[1] != len(SAMPLE_COLUMNS):
        raise ValueError(
            f"{name}: expected shape (n, 5) with columns {list(SAMPLE_COLUMNS)}, got shape {arr.shape}"
        )
    if arr.shape[0] < 2:
        raise ValueError(f"{name}: expected at least 2 rows, got {arr.shape[0]}")
    bad = ~np.isfinite(arr)
    if bad.any():
        row, col = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(f"{name}: column {SAMPLE_COLUMNS[col]} row {row} is not finite ({arr[row, col]!r})")
    dt = np.diff(arr[:, 0])
    if np.any(dt <= 0):
        row = int(np.argmax(dt <= 0)) + 1
        raise ValueError(f"{name}: column t_s must strictly increase; row {row} does not")
    if np.any(arr[:, 4] <= 0):
        row = int(np.argmax(arr[:, 4] <= 0))
        raise ValueError(f"{name}: column speed_m_s must be > 0; row {row} is {arr[row, 4]!r}")
    return arr


# ---------------------------------------------------------------------------
# placement


@dataclass(frozen=True)
class _Placement:
    """Waypoints chosen along a trajectory (internal)."""

    x_m: FloatArray
    y_m: FloatArray
    speed_before: tuple[float | None, ...]  # speed command to insert before each waypoint


def _arc_points(
    x0: FloatArray, y0: FloatArray, x1: FloatArray, y1: FloatArray, turn_rad: FloatArray, frac: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Points at fraction ``frac`` of the turn along circular arcs from p0 to p1.

    The arc through p0 and p1 turning ``turn_rad`` (signed) is used; ``frac = 0``
    gives p0 and ``frac = 1`` gives p1 exactly.  Tiny turns fall back to the chord.
    """
    dx = x1 - x0
    dy = y1 - y0
    chord = np.hypot(dx, dy)
    alpha = np.arctan2(dy, dx)
    half = 0.5 * turn_rad
    small = np.abs(turn_rad) < 1e-9
    safe_half = np.where(small, 1.0, half)
    radius = chord / (2.0 * np.sin(safe_half))
    phi = frac * turn_rad
    along = np.where(small, frac * chord, radius * (np.sin(phi - half) + np.sin(half)))
    across = np.where(small, 0.0, radius * (np.cos(half) - np.cos(phi - half)))
    ca, sa = np.cos(alpha), np.sin(alpha)
    return x0 + along * ca - across * sa, y0 + along * sa + across * ca


def _place(samples: FloatArray, opts: MissionOptions, last_commanded_speed_m_s: float | None) -> _Placement:
    t = samples[:, 0]
    x = samples[:, 1]
    y = samples[:, 2]
    heading = np.unwrap(samples[:, 3])
    speed = samples[:, 4]
    n = samples.shape[0]

    # 1. junctions
    dh = np.diff(heading)
    rate_deg_s = np.degrees(dh / np.diff(t))
    straight = np.abs(rate_deg_s) < opts.straight_rate_threshold_deg_s
    kind_change = straight[1:] != straight[:-1]
    turning_both = ~straight[1:] & ~straight[:-1]
    sign_change = np.sign(rate_deg_s[1:]) != np.sign(rate_deg_s[:-1])
    rate_jump = np.abs(rate_deg_s[1:] - rate_deg_s[:-1]) > opts.turn_rate_tolerance_deg_s
    junction = kind_change | (turning_both & (sign_change | rate_jump))
    breaks = np.concatenate(([0], np.flatnonzero(junction) + 1, [n - 1]))

    # 2. equal heading steps inside each piece (on accumulated |heading change|)
    cum = np.concatenate(([0.0], np.cumsum(np.abs(dh))))
    step_rad = math.radians(opts.max_heading_step_deg)
    totals = cum[breaks[1:]] - cum[breaks[:-1]]
    parts = np.maximum(1, np.ceil(totals / step_rad - 1e-9)).astype(np.int64)
    interior = parts - 1
    piece = np.repeat(np.arange(parts.size), interior)
    k = np.arange(piece.size) - np.repeat(np.cumsum(interior) - interior, interior) + 1
    targets = cum[breaks[:-1]][piece] + k * totals[piece] / parts[piece]
    idx = np.clip(np.searchsorted(cum, targets, side="left"), 1, n - 1)
    j = idx - 1  # interval holding each target
    seg = cum[j + 1] - cum[j]
    frac = np.where(seg > 0, (targets - cum[j]) / np.where(seg > 0, seg, 1.0), 0.0)

    # 3./4. integer waypoints: ends, junctions, speed-change starts
    speed_cmd: dict[int, float] = {}
    commanded = float(speed[0]) if last_commanded_speed_m_s is None else float(last_commanded_speed_m_s)
    initial: float | None = None
    if last_commanded_speed_m_s is not None:
        if abs(speed[0] - commanded) > opts.speed_tolerance_m_s:
            initial = float(speed[0])
            commanded = float(speed[0])
    elif opts.command_initial_speed:
        initial = float(speed[0])
    tol = opts.speed_tolerance_m_s
    for jj, value in enumerate(speed.tolist()):
        if jj > 0 and abs(value - commanded) > tol:
            speed_cmd[jj - 1] = value
            commanded = value

    if opts.speed_waypoints:
        fixed = np.unique(np.concatenate((breaks, np.fromiter(speed_cmd, dtype=np.int64, count=len(speed_cmd)))))
    else:
        fixed = np.unique(breaks)

    # merge: a fractional point that coincides with a sample becomes that sample
    u_frac = j + frac
    near = np.isclose(frac, 0.0, atol=1e-9) | np.isclose(frac, 1.0, atol=1e-9)
    snapped = np.rint(u_frac[near]).astype(np.int64)
    fixed = np.unique(np.concatenate((fixed, snapped)))
    keep_frac = ~near
    u_all = np.concatenate((fixed.astype(np.float64), u_frac[keep_frac]))
    order = np.argsort(u_all, kind="stable")
    u_sorted = u_all[order]
    # drop fractional points that land on a fixed sample index
    dup = np.concatenate(([False], np.diff(u_sorted) < 1e-12))
    u_sorted = u_sorted[~dup]

    wx = np.empty(u_sorted.size)
    wy = np.empty(u_sorted.size)
    is_int = np.isclose(u_sorted, np.rint(u_sorted), atol=1e-12)
    ii = np.rint(u_sorted[is_int]).astype(np.int64)
    wx[is_int] = x[ii]
    wy[is_int] = y[ii]
    if (~is_int).any():
        uf = u_sorted[~is_int]
        jf = np.floor(uf).astype(np.int64)
        ff = uf - jf
        px, py = _arc_points(x[jf], y[jf], x[jf + 1], y[jf + 1], dh[jf], ff)
        wx[~is_int] = px
        wy[~is_int] = py

    speed_before: list[float | None] = [None] * u_sorted.size
    if initial is not None:
        speed_before[0] = initial
    if opts.speed_waypoints:
        positions = {int(u): pos for pos, u in zip(np.flatnonzero(is_int), ii, strict=True)}
        for sample, value in speed_cmd.items():
            pos = positions[sample]
            speed_before[pos + 1] = value
    else:
        # before the waypoint ending the leg where the change starts; the last change wins (one per NAV item)
        for sample, value in speed_cmd.items():
            after = int(np.searchsorted(u_sorted, sample, side="right"))
            if after < u_sorted.size:
                speed_before[after] = value
    return _Placement(x_m=wx, y_m=wy, speed_before=tuple(speed_before))


# ---------------------------------------------------------------------------
# items


def _lat_lon_e7(
    frame: LocalFrame, x_m: ArrayLike, y_m: ArrayLike
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    lat, lon = frame.to_wgs84(np.atleast_1d(np.asarray(x_m, dtype=np.float64)), np.atleast_1d(y_m))
    return np.rint(lat * 1e7).astype(np.int64), np.rint(lon * 1e7).astype(np.int64)


def build_segment_items(
    samples: ArrayLike,
    frame: LocalFrame,
    opts: MissionOptions,
    *,
    start_seq: int = 0,
    last_commanded_speed_m_s: float | None = None,
) -> list[MissionItemInt]:
    """Waypoint and speed items for one stretch of trajectory (no home/takeoff/loiter).

    Parameters
    ----------
    samples : array_like, shape (n, 5)
        ``[t_s, x_m, y_m, heading_rad, speed_m_s]`` rows sorted by time.
    frame : LocalFrame
        Local frame of the samples.
    opts : MissionOptions
        Placement options (see the module docstring for the rule).
    start_seq : int
        ``seq`` of the first returned item.
    last_commanded_speed_m_s : float or None
        Speed already commanded before this stretch.  ``None`` starts a fresh
        mission (a speed command is issued first if
        ``opts.command_initial_speed``); otherwise a command is issued only if
        the first planned speed differs from it by more than the tolerance.

    Returns
    -------
    list of MissionItemInt
        ``NAV_WAYPOINT`` and ``DO_CHANGE_SPEED`` items, seq from ``start_seq``.
    """
    arr = validate_samples(samples)
    if isinstance(start_seq, bool) or not isinstance(start_seq, int) or start_seq < 0:
        raise ValueError(f"start_seq: expected an int >= 0, got {start_seq!r}")
    if last_commanded_speed_m_s is not None and not (
        math.isfinite(last_commanded_speed_m_s) and last_commanded_speed_m_s > 0
    ):
        raise ValueError(
            f"last_commanded_speed_m_s: expected a finite speed > 0, got {last_commanded_speed_m_s!r}"
        )
    placement = _place(arr, opts, last_commanded_speed_m_s)
    lat_e7, lon_e7 = _lat_lon_e7(frame, placement.x_m, placement.y_m)
    items: list[MissionItemInt] = []
    for lat, lon, spd in zip(lat_e7.tolist(), lon_e7.tolist(), placement.speed_before, strict=True):
        if spd is not None:
            items.append(_change_speed(start_seq + len(items), spd))
        items.append(
            MissionItemInt(
                seq=start_seq + len(items),
                frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                command=MAV_CMD_NAV_WAYPOINT,
                param2=float(opts.acceptance_radius_m),
                x=int(lat),
                y=int(lon),
                z=float(opts.altitude_m),
            )
        )
    return items


def home_item(lat_e7: int, lon_e7: int, alt_m: float) -> MissionItemInt:
    """The home item (seq 0): ``NAV_WAYPOINT`` in ``MAV_FRAME_GLOBAL``, altitude AMSL, ``current = 1``.

    It is the mission's one current item (see the module docstring).

    Examples
    --------
    >>> home = home_item(-353632620, 1491652370, 584.0)
    >>> (home.seq, home.command, home.frame, home.current, home.z)
    (0, 16, 0, 1, 584.0)
    """
    return MissionItemInt(
        seq=0,
        frame=MAV_FRAME_GLOBAL,
        command=MAV_CMD_NAV_WAYPOINT,
        current=1,
        x=int(lat_e7),
        y=int(lon_e7),
        z=float(alt_m),
    )


def _change_speed(seq: int, speed_m_s: float) -> MissionItemInt:
    return MissionItemInt(
        seq=seq,
        frame=MAV_FRAME_MISSION,
        command=MAV_CMD_DO_CHANGE_SPEED,
        param1=0.0,
        param2=float(speed_m_s),
        param3=-1.0,
        param4=0.0,
    )


def last_commanded_speed(items: Sequence[MissionItemInt]) -> float | None:
    """Speed of the last ``DO_CHANGE_SPEED`` in ``items`` (``None`` if there is none).

    Pass it as ``last_commanded_speed_m_s`` when building the next segment's
    upload, so the speed is re-commanded only if it must change.

    Examples
    --------
    >>> last_commanded_speed([_change_speed(0, 21.0), _change_speed(1, 23.5)])
    23.5
    """
    speeds = [it.param2 for it in items if it.command == MAV_CMD_DO_CHANGE_SPEED]
    return float(speeds[-1]) if speeds else None


def build_vehicle_mission(
    samples: ArrayLike,
    frame: LocalFrame,
    opts: MissionOptions,
    home_m: tuple[float, float] | None = None,
    include_takeoff: bool = True,
    final_loiter: bool = True,
    last_commanded_speed_m_s: float | None = None,
) -> list[MissionItemInt]:
    """Complete mission for one vehicle: home, takeoff, trajectory items, loiter.

    With the take-off, the trajectory's waypoints inside the take-off run are left out
    (``opts.takeoff_clearance_m``, see :mod:`gcs.mission.takeoff`).

    Parameters
    ----------
    samples, frame, opts
        The trajectory table, its local frame and the placement options, as
        for :func:`build_segment_items`.
    home_m : (float, float) or None
        Home position ``(x_m, y_m)``; ``None`` uses the first sample.
    include_takeoff : bool
        Add ``NAV_TAKEOFF`` at seq 1.
    final_loiter : bool
        End with ``NAV_LOITER_UNLIM`` at the last sample.
    last_commanded_speed_m_s : float or None
        See :func:`build_segment_items`.

    Returns
    -------
    list of MissionItemInt
        Items with ``seq`` equal to their index; seq 0 is home, the one item
        with ``current = 1``.

    Examples
    --------
    >>> from gcs.geo.local_frame import GeoOrigin
    >>> frame = LocalFrame(GeoOrigin(47.0, 8.0, 400.0))
    >>> samples = [[0, 0, 0, 0, 20], [1, 20, 0, 0, 20], [2, 40, 0, 0, 20]]
    >>> [item.command for item in build_vehicle_mission(samples, frame, MissionOptions(takeoff_clearance_m=0))]
    [16, 22, 178, 16, 16, 17]

    The default clearance (200 m for the 40 m take-off) leaves out the waypoint at home; the
    last one stays when none lies beyond the run:

    >>> [item.command for item in build_vehicle_mission(samples, frame, MissionOptions())]
    [16, 22, 178, 16, 17]
    """
    arr = validate_samples(samples)
    if home_m is None:
        home_xy = (float(arr[0, 1]), float(arr[0, 2]))
    else:
        try:
            hx, hy = (float(v) for v in home_m)
        except (TypeError, ValueError):
            raise ValueError(f"home_m: expected (x_m, y_m), got {home_m!r}") from None
        if not (math.isfinite(hx) and math.isfinite(hy)):
            raise ValueError(f"home_m: expected finite (x_m, y_m), got {home_m!r}")
        home_xy = (hx, hy)
    lat_e7, lon_e7 = _lat_lon_e7(
        frame, [home_xy[0], arr[0, 1], arr[-1, 1]], [home_xy[1], arr[0, 2], arr[-1, 2]]
    )
    items: list[MissionItemInt] = [home_item(int(lat_e7[0]), int(lon_e7[0]), float(frame.origin.alt_m))]
    if include_takeoff:
        items.append(
            MissionItemInt(
                seq=1,
                frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                command=MAV_CMD_NAV_TAKEOFF,
                param1=float(opts.takeoff_pitch_deg),
                x=int(lat_e7[1]),
                y=int(lon_e7[1]),
                z=float(opts.effective_takeoff_altitude_m),
            )
        )
    body = build_segment_items(
        arr, frame, opts, start_seq=len(items), last_commanded_speed_m_s=last_commanded_speed_m_s
    )
    if include_takeoff:
        body = resequenced(
            drop_takeoff_run(body, frame, home_xy, float(arr[0, 3]), opts.effective_takeoff_clearance_m),
            len(items),
        )
    items.extend(body)
    if final_loiter:
        items.append(
            MissionItemInt(
                seq=len(items),
                frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                command=MAV_CMD_NAV_LOITER_UNLIM,
                param3=0.0 if opts.loiter_radius_m is None else float(opts.loiter_radius_m),
                x=int(lat_e7[2]),
                y=int(lon_e7[2]),
                z=float(opts.altitude_m),
            )
        )
    return items


# ---------------------------------------------------------------------------
# fence


def _ring(value: object, name: str) -> FloatArray:
    try:
        ring = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a list of [x_m, y_m] vertices") from None
    if ring.ndim != 2 or ring.shape[1] != 2:
        raise ValueError(f"{name}: expected a list of [x_m, y_m] vertices, got shape {ring.shape}")
    if not np.all(np.isfinite(ring)):
        raise ValueError(f"{name}: vertices must be finite (found NaN or inf)")
    if ring.shape[0] >= 2 and np.array_equal(ring[0], ring[-1]):
        ring = ring[:-1]  # closed ring: drop the repeated first vertex
    if ring.shape[0] < 3:
        raise ValueError(f"{name}: expected at least 3 distinct vertices, got {ring.shape[0]}")
    return ring


def build_fence(
    area_width_m: float,
    area_height_m: float,
    grown_obstacles_m: Sequence[ArrayLike],
    frame: LocalFrame,
) -> list[MissionItemInt]:
    """Geofence items: the search area as inclusion, each grown obstacle as exclusion.

    Parameters
    ----------
    area_width_m, area_height_m : float
        The search area spans ``[0, width] x [0, height]`` in the local frame.
    grown_obstacles_m : sequence of array_like
        Exterior rings ``[[x_m, y_m], ...]`` of the obstacles grown by the
        sensor radius (closed or open rings).
    frame : LocalFrame
        Local frame of the coordinates.

    Returns
    -------
    list of MissionItemInt
        ``mission_type = FENCE``, frame ``MAV_FRAME_GLOBAL``, seq = index,
        ``current = 1`` on the first item only; each vertex item carries the
        vertex count of its polygon in param1.

    Examples
    --------
    >>> from gcs.geo.local_frame import GeoOrigin
    >>> frame = LocalFrame(GeoOrigin(47.0, 8.0, 400.0))
    >>> fence = build_fence(1000, 500, [[[100, 100], [200, 100], [150, 200]]], frame)
    >>> [(item.command, item.param1) for item in fence]  # doctest: +NORMALIZE_WHITESPACE
    [(5001, 4.0), (5001, 4.0), (5001, 4.0), (5001, 4.0), (5002, 3.0), (5002, 3.0), (5002, 3.0)]
    """
    for name, value in (("area_width_m", area_width_m), ("area_height_m", area_height_m)):
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
            or value <= 0
        ):
            raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
    w, h = float(area_width_m), float(area_height_m)
    polygons: list[tuple[int, FloatArray]] = [
        (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]))
    ]
    if isinstance(grown_obstacles_m, str | bytes) or not isinstance(grown_obstacles_m, Sequence):
        raise ValueError("grown_obstacles_m: expected a list of polygons (lists of [x_m, y_m])")
    for i, ring_value in enumerate(grown_obstacles_m):
        polygons.append(
            (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, _ring(ring_value, f"grown_obstacles_m[{i}]"))
        )
    all_xy = np.concatenate([ring for _, ring in polygons])
    lat_e7, lon_e7 = _lat_lon_e7(frame, all_xy[:, 0], all_xy[:, 1])
    items: list[MissionItemInt] = []
    for command, ring in polygons:
        count = ring.shape[0]
        for _ in range(count):
            k = len(items)
            items.append(
                MissionItemInt(
                    seq=k,
                    frame=MAV_FRAME_GLOBAL,
                    command=command,
                    current=int(k == 0),
                    param1=float(count),
                    x=int(lat_e7[k]),
                    y=int(lon_e7[k]),
                    mission_type=MissionType.FENCE,
                )
            )
    return items


# ---------------------------------------------------------------------------
# plan.json


def _field(mapping: Mapping[str, Any], key: str, path: str) -> Any:
    if not isinstance(mapping, Mapping):
        raise ValueError(f"{path}: expected an object, got {type(mapping).__name__}")
    if key not in mapping:
        raise ValueError(f"{path}.{key}: missing" if path else f"{key}: missing")
    return mapping[key]


def _check_plan(plan: Mapping[str, Any]) -> None:
    if not isinstance(plan, Mapping):
        raise ValueError(f"plan: expected a dict, got {type(plan).__name__}")
    fmt = _field(plan, "format", "plan")
    if fmt != "mts-gcs-plan":
        raise ValueError(f"plan.format: expected 'mts-gcs-plan', got {fmt!r}")
    version = _field(plan, "version", "plan")
    if version != 1:
        raise ValueError(f"plan.version: expected 1, got {version!r}")


def _trajectory(plan: Mapping[str, Any], vehicle: str) -> FloatArray:
    _check_plan(plan)
    vehicles = _field(plan, "vehicles", "plan")
    if not isinstance(vehicles, Sequence) or vehicle not in vehicles:
        raise ValueError(f"vehicle: {vehicle!r} is not in plan.vehicles {vehicles!r}")
    trajectories = _field(plan, "trajectories", "plan")
    rows = _field(trajectories, vehicle, "plan.trajectories")
    return validate_samples(rows, name=f"plan.trajectories.{vehicle}")


def build_mission_for_segments(
    plan: Mapping[str, Any],
    vehicle: str,
    segment_indices: Sequence[int],
    frame: LocalFrame,
    opts: MissionOptions,
    *,
    include_takeoff: bool | None = None,
    final_loiter: bool = True,
    last_commanded_speed_m_s: float | None = None,
) -> list[MissionItemInt]:
    """Mission for consecutive plan segments of one vehicle (closed-loop upload).

    The vehicle's trajectory is cut to ``[t_start_s, t_end_s]`` of the first
    and last segment given.  Home is the vehicle's first planned sample (the
    same for every upload).  ``include_takeoff=None`` means "only when the
    first segment is segment 0".

    Raises
    ------
    ValueError
        If the plan is malformed, the vehicle unknown, the indices empty, not
        consecutive ascending or out of range, or the slice has < 2 samples.
    """
    full = _trajectory(plan, vehicle)
    segments = _field(plan, "segments", "plan")
    if not isinstance(segments, Sequence) or not segments:
        raise ValueError("plan.segments: expected a non-empty list")
    idx = [int(i) for i in segment_indices]
    if not idx:
        raise ValueError("segment_indices: expected at least one segment index")
    if any(b != a + 1 for a, b in zip(idx, idx[1:], strict=False)):
        raise ValueError(f"segment_indices: expected consecutive ascending indices, got {idx}")
    if idx[0] < 0 or idx[-1] >= len(segments):
        raise ValueError(f"segment_indices: expected indices in [0, {len(segments) - 1}], got {idx}")
    t0 = float(_field(segments[idx[0]], "t_start_s", f"plan.segments[{idx[0]}]"))
    t1 = float(_field(segments[idx[-1]], "t_end_s", f"plan.segments[{idx[-1]}]"))
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise ValueError(f"plan.segments: expected t_start_s < t_end_s, got [{t0}, {t1}]")
    eps = 1e-9 * max(1.0, abs(t1))
    mask = (full[:, 0] >= t0 - eps) & (full[:, 0] <= t1 + eps)
    part = full[mask]
    if part.shape[0] < 2:
        raise ValueError(
            f"plan.trajectories.{vehicle}: fewer than 2 samples in [{t0}, {t1}] s for segments {idx}"
        )
    return build_vehicle_mission(
        part,
        frame,
        opts,
        home_m=(float(full[0, 1]), float(full[0, 2])),
        include_takeoff=(idx[0] == 0) if include_takeoff is None else include_takeoff,
        final_loiter=final_loiter,
        last_commanded_speed_m_s=last_commanded_speed_m_s,
    )


def missions_from_plan(
    plan: Mapping[str, Any], frame: LocalFrame, opts: MissionOptions
) -> dict[str, list[MissionItemInt]]:
    """Full missions (home, takeoff, trajectory, loiter) for every vehicle of a plan.

    Returns
    -------
    dict of str to list of MissionItemInt
        Keyed by vehicle name, in ``plan["vehicles"]`` order.
    """
    _check_plan(plan)
    vehicles = _field(plan, "vehicles", "plan")
    if not isinstance(vehicles, Sequence) or isinstance(vehicles, str) or not vehicles:
        raise ValueError("plan.vehicles: expected a non-empty list of vehicle names")
    return {str(v): build_vehicle_mission(_trajectory(plan, str(v)), frame, opts) for v in vehicles}


def fence_from_plan(plan: Mapping[str, Any], frame: LocalFrame) -> list[MissionItemInt]:
    """:func:`build_fence` from ``plan["scenario"]["area"]`` and ``plan["grown_obstacles_m"]``."""
    _check_plan(plan)
    area = _field(_field(plan, "scenario", "plan"), "area", "plan.scenario")
    width = _field(area, "width_m", "plan.scenario.area")
    height = _field(area, "height_m", "plan.scenario.area")
    grown = plan.get("grown_obstacles_m", [])
    return build_fence(width, height, grown, frame)
