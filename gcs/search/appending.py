"""Growing a vehicle's mission segment by segment, where it holds when the plan runs dry, and where it rejoins.

Pure (no link, no clock): the controller (:mod:`gcs.search.controller`) calls these on a
:class:`gcs.search.records.VehicleState`; the windowed uploads (:mod:`gcs.search.uploads`) then put
``v.mission`` on the vehicle.

Rules
-----
* A new segment is *appended*: the old final loiter's seq gets the new segment's first waypoint
  (its speed item, if any, right after it), nothing before it changes, and a new final loiter
  closes the list.  A vehicle holding at the old loiter keeps its index, as ArduPilot does, and
  finds a NAV item there.  No junction waypoint on top of the first new one (a zero-length leg can
  only be reached, not passed).
* A segment of a single time step (the planner cut it at the time cap) adds no waypoint: the
  vehicle keeps holding at the (moved) final loiter.
* The final loiter sits straight ahead of the segment's end on the vehicle's final heading (then
  the leader's), on the first circle clear of the grown obstacles and the area's border
  (:func:`planner.holding.hold_centre_m`); at the end itself when there is none within 8 Rmin.
* A vehicle that held is past the start of the segment appended since: it rejoins at the
  waypoint after the nearest one of its remaining mission, never flying back (a U-turn).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from gcs.geo.local_frame import LocalFrame
from gcs.mission.build import build_segment_items, build_vehicle_mission, last_commanded_speed
from gcs.mission.mav_codes import MAV_CMD_NAV_WAYPOINT
from gcs.mission.options import MissionOptions
from gcs.protocol.items import MissionItemInt
from gcs.search.records import VehicleState
from planner.holding import hold_centre_m
from planner.obstacles import ObstacleField

FloatArray = NDArray[np.float64]

__all__ = ["append_segment", "hold_point", "loiter_at", "nav_first", "rejoin_seq"]


def nav_first(items: list[MissionItemInt]) -> list[MissionItemInt]:
    """``items`` with the first ``NAV_WAYPOINT`` moved in front of the DO items before it (seq renumbered)."""
    i = next((k for k, it in enumerate(items) if it.command == MAV_CMD_NAV_WAYPOINT), 0)
    if i == 0:
        return items
    first = items[0].seq
    order = [items[i], *items[:i], *items[i + 1:]]
    return [replace(it, seq=first + k) for k, it in enumerate(order)]


def loiter_at(template: MissionItemInt, seq: int, frame: LocalFrame, x_m: float, y_m: float) -> MissionItemInt:
    """``template`` (a loiter item) moved to local ``(x_m, y_m)`` with sequence number ``seq``."""
    lat, lon = frame.to_wgs84(x_m, y_m)
    return replace(template, seq=seq, x=int(round(float(lat) * 1e7)), y=int(round(float(lon) * 1e7)))


def hold_point(obstacles: ObstacleField, end: FloatArray, lead_heading_rad: float, radius_m: float,
               search_m: float) -> tuple[float, float] | None:
    """Centre of the holding circle after the sample row ``end`` (``None``: no clear one within ``search_m``)."""
    return hold_centre_m(obstacles, (float(end[1]), float(end[2])), [float(end[3]), lead_heading_rad],
                         abs(radius_m), search_m)


def append_segment(v: VehicleState, samples: FloatArray, index: int, frame: LocalFrame, opts: MissionOptions,
                   hold_xy_m: tuple[float, float]) -> None:
    """Append segment ``index`` (``samples``: rows ``[t, x, y, heading, speed]``) to ``v.mission`` (rules above).

    ``hold_xy_m`` is where the new final loiter goes; ``v.segment_first_seq[index]`` gets the
    segment's first item as an index along the plan (it survives window re-bases).
    """
    hx, hy = hold_xy_m
    if not v.mission:
        v.mission = build_vehicle_mission(samples, frame, opts, include_takeoff=True, final_loiter=True)
        v.segment_first_seq[index] = 2
        v.mission[-1] = loiter_at(v.mission[-1], len(v.mission) - 1, frame, hx, hy)
        return
    body = v.mission[:-1]
    loiter = v.mission[-1]
    new = [] if samples.shape[0] < 3 else nav_first(build_segment_items(
        samples[1:], frame, opts, start_seq=len(body), last_commanded_speed_m_s=last_commanded_speed(body)))
    v.segment_first_seq[index] = v.seqmap.base + len(body)
    v.mission = [*body, *new, loiter_at(loiter, len(body) + len(new), frame, hx, hy)]


def rejoin_seq(mission: list[MissionItemInt], here_xy_m: tuple[float, float], frame: LocalFrame,
               from_seq: int) -> int | None:
    """The item a vehicle at ``here_xy_m`` that held should fly to next (``None``: keep going).

    The waypoint after the nearest ``NAV_WAYPOINT`` from ``from_seq`` on, if it is past ``from_seq``.
    """
    nav = [(i, it) for i, it in enumerate(mission) if i >= from_seq and it.command == MAV_CMD_NAV_WAYPOINT]
    if len(nav) < 2:
        return None
    xy = np.array([frame.to_local(it.x / 1e7, it.y / 1e7) for _, it in nav], dtype=np.float64)
    j = int(np.argmin(np.hypot(xy[:, 0] - here_xy_m[0], xy[:, 1] - here_xy_m[1])))
    j = min(j + 1, len(nav) - 1)
    return nav[j][0] if nav[j][0] > from_seq else None
