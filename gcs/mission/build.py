"""Turn planned trajectories into ArduPilot MAVLink mission items.

The waypoints come from the placement rule (:mod:`gcs.mission.placement`); this module
wraps them in the items ArduPilot expects around a mission (home, take-off, speed
commands, final loiter).  The geofence is :mod:`gcs.mission.fence`, whole plans
:mod:`gcs.mission.from_plan`, the MAVLink numbers :mod:`gcs.mission.mav_codes`.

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
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.geo.local_frame import LocalFrame
from gcs.mission.mav_codes import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
)
from gcs.mission.options import MissionOptions
from gcs.mission.placement import place_waypoints, validate_samples
from gcs.mission.takeoff import drop_takeoff_run, resequenced
from gcs.protocol.items import MissionItemInt

__all__ = [
    "build_segment_items",
    "build_vehicle_mission",
    "home_item",
    "last_commanded_speed",
    "lat_lon_e7",
]


def lat_lon_e7(
    frame: LocalFrame, x_m: ArrayLike, y_m: ArrayLike
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Local ``(x_m, y_m)`` as ``MISSION_ITEM_INT`` latitude/longitude (degrees * 1e7, rounded)."""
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
        Placement options (the rule is in :mod:`gcs.mission.placement`).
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
    placement = place_waypoints(arr, opts, last_commanded_speed_m_s)
    lat_e7, lon_e7 = lat_lon_e7(frame, placement.x_m, placement.y_m)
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
    lat_e7, lon_e7 = lat_lon_e7(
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


