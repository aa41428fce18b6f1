"""Where a vehicle can hold (circle) safely after the end of its planned path.

A vehicle that reaches the end of its uploaded mission (the next segment is
late, its link is lost, the search ended) circles around its final loiter
point.  At the end of a segment in a corridor such a circle cuts through the
obstacles' confidence areas.  :func:`hold_centre_m` moves the circle straight
ahead along the vehicle's final heading to the first place where the whole
circle (plus a margin) is clear of the grown obstacles and inside the search
area, and where the straight way there is clear too.

Examples
--------
>>> from planner.obstacles import ObstacleField
>>> walls = [[(9000, 0), (11000, 0), (11000, 9400), (9000, 9400)],
...          [(9000, 10600), (11000, 10600), (11000, 20000), (9000, 20000)]]
>>> field = ObstacleField.build(walls, grow_m=250, width_m=20000, height_m=20000)
>>> hold_centre_m(field, (10000.0, 10000.0), 0.0, 510.0, 4000.0)   # in the corridor, heading east
(11650.0, 10000.0)
>>> hold_centre_m(field, (10000.0, 10000.0), 0.0, 510.0, 1000.0) is None   # no clear place within 1 km
True
>>> hold_centre_m(field, (5000.0, 10000.0), 0.0, 510.0, 4000.0)           # open ground: hold where it is
(5000.0, 10000.0)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import shapely
from shapely.geometry import LineString, Point

from planner.obstacles import ObstacleField


def hold_centre_m(
    obstacles: ObstacleField,
    end_xy_m: Sequence[float],
    heading_rad: float | Sequence[float],
    radius_m: float,
    max_run_m: float,
    margin_m: float = 100.0,
    step_m: float = 50.0,
) -> tuple[float, float] | None:
    """Centre of a clear holding circle straight ahead of an end pose, or ``None`` if there is none.

    Parameters
    ----------
    obstacles : the mission's grown obstacles and area.
    end_xy_m : where the planned path ends.
    heading_rad : the heading there, or several directions to try in order (e.g. a follower's
        own heading, then the leader's).
    radius_m : the holding circle's radius (> 0).
    max_run_m : how far past the end the centre may lie.
    margin_m : extra clearance of the circle from the grown obstacles and the area's border.
    step_m : spacing of the positions tried along each direction.

    Returns
    -------
    The first centre at ``end + s u(heading)``, ``s = 0, step, ..., max_run``,
    whose circle of ``radius_m + margin_m`` stays inside the area and off the
    grown obstacles and whose straight way from the end does not cross them
    (the first direction that has one wins).
    """
    if not radius_m > 0 or not math.isfinite(radius_m):
        raise ValueError(f"radius_m: expected a finite number > 0, got {radius_m}")
    if not max_run_m >= 0:
        raise ValueError(f"max_run_m: expected >= 0, got {max_run_m}")
    headings = [float(heading_rad)] if isinstance(heading_rad, (int, float)) else [float(h) for h in heading_rad]
    for h in headings:
        centre = _along(obstacles, (float(end_xy_m[0]), float(end_xy_m[1])), h, radius_m + margin_m, max_run_m,
                        step_m)
        if centre is not None:
            return centre
    return None


def _along(
    obstacles: ObstacleField, end: tuple[float, float], heading_rad: float, clear: float, max_run_m: float,
    step_m: float,
) -> tuple[float, float] | None:
    x0, y0 = end
    ux, uy = math.cos(heading_rad), math.sin(heading_rad)
    union = obstacles.union
    n = int(math.floor(max_run_m / step_m)) + 1
    for k in range(n):
        s = k * step_m
        cx, cy = x0 + s * ux, y0 + s * uy
        if not (clear <= cx <= obstacles.width_m - clear and clear <= cy <= obstacles.height_m - clear):
            continue
        if union is None:
            return cx, cy
        if shapely.intersects(union, Point(cx, cy).buffer(clear, quad_segs=8)):
            continue
        if s > 0 and shapely.intersects(union, LineString([(x0, y0), (cx, cy)])):
            return None  # the way ahead is blocked before any clear place
        return cx, cy
    return None
