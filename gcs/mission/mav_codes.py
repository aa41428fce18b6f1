"""MAVLink numbers that mission items are made of: ``MAV_CMD`` and ``MAV_FRAME`` values, frame scales.

The few ``MAV_CMD``/``MAV_FRAME`` values the mission builders and the mission files
(:mod:`gcs.files.qgc_plan_write`, :mod:`gcs.files.wpl`) use, written out so they read as
names (checked against pymavlink in the tests), plus the frame rules shared by everyone
who turns ``MISSION_ITEM_INT`` fields into numbers: which frames are global, the
``x``/``y`` scale per frame, and the float frames QGC files use instead of the INT ones.
"""

from __future__ import annotations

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
    "from_file_frame",
    "is_global_frame",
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

