"""The geofence uploaded with a search: the area to stay in and the obstacles to stay out of.

Fence items are ``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION`` (the search
area: the drawn polygon when the scenario has one, else the rectangle) and
``..._EXCLUSION`` (each grown obstacle) in ``MAV_FRAME_GLOBAL``,
param1 = vertex count of the polygon, mission type FENCE.  The first fence
item has ``current = 1`` (MAVSDK applies the same check to geofence
uploads; ArduPilot ignores the field).

Separate from the mission builders because a fence depends only on the scenario (area and
grown obstacles), never on a trajectory.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.geo.local_frame import LocalFrame
from gcs.mission.build import lat_lon_e7
from gcs.mission.mav_codes import (
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_FRAME_GLOBAL,
)
from gcs.protocol.items import MissionItemInt, MissionType

__all__ = ["build_fence"]


def _ring(value: object, name: str) -> NDArray[np.float64]:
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
    area_polygon_m: ArrayLike | None = None,
) -> list[MissionItemInt]:
    """Geofence items: the search area as inclusion, each grown obstacle as exclusion.

    Parameters
    ----------
    area_width_m, area_height_m : float
        The search area spans ``[0, width] x [0, height]`` in the local frame.
    area_polygon_m : array_like, optional
        The drawn search area (``scenario.area.polygon_m``): its vertices are the
        inclusion polygon instead of the rectangle's four corners.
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
    inclusion = (np.array([[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]) if area_polygon_m is None
                 else _ring(area_polygon_m, "area_polygon_m"))
    polygons: list[tuple[int, NDArray[np.float64]]] = [(MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, inclusion)]
    if isinstance(grown_obstacles_m, str | bytes) or not isinstance(grown_obstacles_m, Sequence):
        raise ValueError("grown_obstacles_m: expected a list of polygons (lists of [x_m, y_m])")
    for i, ring_value in enumerate(grown_obstacles_m):
        polygons.append(
            (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, _ring(ring_value, f"grown_obstacles_m[{i}]"))
        )
    all_xy = np.concatenate([ring for _, ring in polygons])
    lat_e7, lon_e7 = lat_lon_e7(frame, all_xy[:, 0], all_xy[:, 1])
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


