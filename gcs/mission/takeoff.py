"""Where a fixed-wing take-off ends, and the planned waypoints it makes pointless.

ArduPlane flies ``NAV_TAKEOFF`` straight ahead on the heading it had on the
ground until it reaches the item's altitude; then it flies to the next NAV item
*without cross-tracking* (``set_next_WP`` with ``next_wp_crosstrack`` false:
the leg starts at the aircraft's own position).  A waypoint that lies behind
that climb-out point - the planned path's first few hundred metres, which start
at home - is therefore flown back to, a loop of ~1 km that leaves the aircraft
about a minute behind its plan and its formation slot.  What an ArduPlane user
does instead, and what :func:`drop_takeoff_run` does: take off to a modest
height (the climb to cruise altitude continues on the first legs) and start the
mission at the first planned waypoint beyond the take-off run.

The run is ``ground roll + climb`` measured on ArduPlane SITL's ``plane``
model (see :data:`TAKEOFF_GROUND_ROLL_M`, :data:`TAKEOFF_CLIMB_RUN_PER_M`);
another airframe sets ``MissionOptions.takeoff_clearance_m`` itself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

from gcs.geo.local_frame import LocalFrame
from gcs.protocol.items import MissionItemInt

__all__ = [
    "DEFAULT_TAKEOFF_ALTITUDE_M",
    "TAKEOFF_CLIMB_RUN_PER_M",
    "TAKEOFF_GROUND_ROLL_M",
    "drop_takeoff_run",
    "estimated_takeoff_run_m",
]

_NAV_WAYPOINT = 16
_DO_CHANGE_SPEED = 178

#: take-off height when none is given (capped at the cruise altitude): low enough that the run
#: ends inside a first segment of a few hundred metres, high enough to be clear of the ground
DEFAULT_TAKEOFF_ALTITUDE_M = 40.0
#: ground distance from home to the point where ArduPlane SITL's plane leaves the ground (m)
TAKEOFF_GROUND_ROLL_M = 100.0
#: ground distance per metre of climb to the take-off altitude (m/m; a ~22 deg climb path): with
#: the roll, 400 m for a 120 m take-off, where ArduPlane SITL's three planes ended it 379-400 m out,
#: and 200 m for 40 m (they ended it 150-176 m out: the estimate errs on the far side)
TAKEOFF_CLIMB_RUN_PER_M = 2.5


def estimated_takeoff_run_m(takeoff_altitude_m: float) -> float:
    """Ground distance from home, along the take-off heading, where NAV_TAKEOFF completes.

    Examples
    --------
    >>> estimated_takeoff_run_m(40.0)
    200.0
    """
    return TAKEOFF_GROUND_ROLL_M + TAKEOFF_CLIMB_RUN_PER_M * float(takeoff_altitude_m)


def drop_takeoff_run(
    items: Sequence[MissionItemInt],
    frame: LocalFrame,
    home_m: tuple[float, float],
    heading_rad: float,
    clearance_m: float,
) -> list[MissionItemInt]:
    """The trajectory items after NAV_TAKEOFF without the waypoints inside the take-off run.

    Parameters
    ----------
    items : sequence of MissionItemInt
        The trajectory's items as they follow NAV_TAKEOFF (``NAV_WAYPOINT`` and
        ``DO_CHANGE_SPEED``), in order.
    frame : LocalFrame
        The frame of ``home_m``.
    home_m : (float, float)
        Where the take-off starts (local metres).
    heading_rad : float
        The take-off heading (counter-clockwise from east).
    clearance_m : float
        Waypoints closer than this to home along the heading are dropped (>= 0; 0 keeps all).

    Returns
    -------
    list of MissionItemInt
        From the first ``NAV_WAYPOINT`` at or beyond ``clearance_m`` on, everything as given; of the
        leading items before it only the last ``DO_CHANGE_SPEED`` (ArduPlane runs the DO items in a
        row when the take-off completes, so only the last speed would stand) and any other DO item.
        When no waypoint reaches the clearance the last one is kept: a mission needs a NAV item to
        fly, and the trajectory is then shorter than the run.  ``seq`` is left to the caller.
    """
    if not (math.isfinite(clearance_m) and clearance_m >= 0):
        raise ValueError(f"takeoff_clearance_m: expected a finite number >= 0 m, got {clearance_m!r}")
    nav = [i for i, it in enumerate(items) if it.command == _NAV_WAYPOINT]
    if clearance_m == 0 or not nav:
        return list(items)
    ux, uy = math.cos(heading_rad), math.sin(heading_rad)
    first = nav[-1]
    for i in nav:
        x, y = frame.to_local(items[i].x / 1e7, items[i].y / 1e7)
        if (x - home_m[0]) * ux + (y - home_m[1]) * uy >= clearance_m:
            first = i
            break
    lead = [it for it in items[:first] if it.command != _NAV_WAYPOINT]
    speeds = [k for k, it in enumerate(lead) if it.command == _DO_CHANGE_SPEED]
    kept = [it for k, it in enumerate(lead) if it.command != _DO_CHANGE_SPEED or k == speeds[-1]]
    return [*kept, *items[first:]]


def resequenced(items: Sequence[MissionItemInt], start_seq: int) -> list[MissionItemInt]:
    """``items`` with ``seq`` = ``start_seq`` + index (unchanged items are returned as they are)."""
    return [it if it.seq == start_seq + k else replace(it, seq=start_seq + k) for k, it in enumerate(items)]
