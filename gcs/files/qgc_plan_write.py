"""Write QGroundControl ``.plan`` files: mission, geofence and rally items to QGC's JSON.

The layout and conventions are those of :mod:`gcs.files.qgc_plan`.  Every item is checked
before anything is written (sequence, mission type, finite parameters, whole fence
polygons), and the file is replaced atomically (:mod:`gcs.files.atomic`), so a refused
mission never leaves half a file.
"""

import json
import math
import os
from collections.abc import Sequence
from typing import Any

from gcs.files.atomic import atomic_write_text
from gcs.files.qgc_plan import DEFAULT_CRUISE_SPEED_M_S, MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_FIXED_WING
from gcs.mission.mav_codes import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_FENCE_RETURN_POINT,
    MAV_CMD_NAV_RALLY_POINT,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    is_global_frame,
    to_file_frame,
    xy_scale,
)
from gcs.protocol.items import MissionItemInt, MissionType

__all__ = ["qgc_plan_to_dict", "write_qgc_plan"]

# QGC AltitudeMode values (QGroundControlQmlGlobal::AltMode)
_ALT_MODE_RELATIVE = 1
_ALT_MODE_ABSOLUTE = 2
_ALT_MODE_TERRAIN_FRAME = 4


def _json_number(value: float, where: str) -> float | None:
    v = float(value)
    if math.isnan(v):
        return None
    if math.isinf(v):
        raise ValueError(f"{where}: expected a finite number or NaN, got {v!r}")
    return v


def _check_sequence(items: Sequence[MissionItemInt], name: str, mission_type: int) -> None:
    for k, item in enumerate(items):
        if not isinstance(item, MissionItemInt):
            raise ValueError(f"{name}[{k}]: expected a MissionItemInt, got {type(item).__name__}")
        if item.seq != k:
            raise ValueError(f"{name}[{k}]: expected seq {k}, got {item.seq}")
        if int(item.mission_type) != int(mission_type):
            raise ValueError(
                f"{name}[{k}]: expected mission_type {int(mission_type)}, got {int(item.mission_type)}"
            )


def _alt_mode(frame: int) -> int:
    if frame in (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT):
        return _ALT_MODE_ABSOLUTE
    if frame in (MAV_FRAME_GLOBAL_TERRAIN_ALT, MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
        return _ALT_MODE_TERRAIN_FRAME
    return _ALT_MODE_RELATIVE


def _simple_item(item: MissionItemInt, where: str) -> dict[str, Any]:
    scale = xy_scale(item.frame)
    params = [
        _json_number(item.param1, f"{where}.param1"),
        _json_number(item.param2, f"{where}.param2"),
        _json_number(item.param3, f"{where}.param3"),
        _json_number(item.param4, f"{where}.param4"),
        item.x / scale,
        item.y / scale,
        _json_number(item.z, f"{where}.z"),
    ]
    out: dict[str, Any] = {}
    if is_global_frame(item.frame):
        out["AMSLAltAboveTerrain"] = None
        out["Altitude"] = params[6]
        out["AltitudeMode"] = _alt_mode(item.frame)
    out.update(
        {
            "autoContinue": bool(item.autocontinue),
            "command": int(item.command),
            "doJumpId": int(item.seq),
            "frame": to_file_frame(int(item.frame)),
            "params": params,
            "type": "SimpleItem",
        }
    )
    return out


def _lat_lon(item: MissionItemInt) -> list[float]:
    return [item.x / 1e7, item.y / 1e7]


def _geofence(fence_items: Sequence[MissionItemInt]) -> dict[str, Any]:
    polygons: list[dict[str, Any]] = []
    circles: list[dict[str, Any]] = []
    out: dict[str, Any] = {"version": 2}
    k = 0
    while k < len(fence_items):
        item = fence_items[k]
        where = f"fence_items[{k}]"
        if not is_global_frame(item.frame):
            raise ValueError(f"{where}: expected a global frame, got frame {item.frame}")
        if item.command in (
            MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
        ):
            count = item.param1
            if not (math.isfinite(count) and count >= 3 and count == int(count)):
                raise ValueError(
                    f"{where}.param1: expected the polygon vertex count (integer >= 3), got {count}"
                )
            n = int(count)
            ring = fence_items[k : k + n]
            if len(ring) < n or any(v.command != item.command or v.param1 != count for v in ring):
                raise ValueError(
                    f"{where}: polygon announces {n} vertices but the next items do not all match "
                    f"(command {item.command}, param1 {n})"
                )
            polygons.append(
                {
                    "inclusion": item.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                    "polygon": [_lat_lon(v) for v in ring],
                    "version": 1,
                }
            )
            k += n
        elif item.command in (MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION):
            if not (math.isfinite(item.param1) and item.param1 > 0):
                raise ValueError(f"{where}.param1: expected a circle radius > 0 m, got {item.param1}")
            circles.append(
                {
                    "circle": {"center": _lat_lon(item), "radius": float(item.param1)},
                    "inclusion": item.command == MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                    "version": 1,
                }
            )
            k += 1
        elif item.command == MAV_CMD_NAV_FENCE_RETURN_POINT:
            if "breachReturn" in out:
                raise ValueError(f"{where}: only one fence return point is allowed")
            out["breachReturn"] = [*_lat_lon(item), _json_number(item.z, f"{where}.z")]
            k += 1
        else:
            raise ValueError(f"{where}.command: expected a fence command (5000-5004), got {item.command}")
    out["circles"] = circles
    out["polygons"] = polygons
    return out


def qgc_plan_to_dict(
    mission_items: Sequence[MissionItemInt],
    fence_items: Sequence[MissionItemInt] = (),
    *,
    rally_items: Sequence[MissionItemInt] = (),
    cruise_speed_m_s: float | None = None,
    hover_speed_m_s: float = 5.0,
    firmware_type: int = MAV_AUTOPILOT_ARDUPILOTMEGA,
    vehicle_type: int = MAV_TYPE_FIXED_WING,
    ground_station: str = "mts-gcs",
) -> dict[str, Any]:
    """Build the ``.plan`` JSON object (see :func:`write_qgc_plan`)."""
    mission_items = list(mission_items)
    fence_items = list(fence_items)
    rally_items = list(rally_items)
    if not mission_items:
        raise ValueError("mission_items: expected at least the home item at seq 0")
    _check_sequence(mission_items, "mission_items", MissionType.MISSION)
    _check_sequence(fence_items, "fence_items", MissionType.FENCE)
    _check_sequence(rally_items, "rally_items", MissionType.RALLY)
    home = mission_items[0]
    if home.command != MAV_CMD_NAV_WAYPOINT or not is_global_frame(home.frame):
        raise ValueError(
            "mission_items[0]: expected the home position (MAV_CMD_NAV_WAYPOINT in a global frame), "
            f"got command {home.command} frame {home.frame}"
        )
    if cruise_speed_m_s is None:
        speeds = [
            it.param2 for it in mission_items if it.command == MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0
        ]
        cruise_speed_m_s = speeds[0] if speeds else DEFAULT_CRUISE_SPEED_M_S
    for name, value in (("cruise_speed_m_s", cruise_speed_m_s), ("hover_speed_m_s", hover_speed_m_s)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: expected a finite speed > 0, got {value!r}")
    points = []
    for k, item in enumerate(rally_items):
        if item.command != MAV_CMD_NAV_RALLY_POINT or not is_global_frame(item.frame):
            raise ValueError(f"rally_items[{k}]: expected MAV_CMD_NAV_RALLY_POINT in a global frame")
        points.append([*_lat_lon(item), _json_number(item.z, f"rally_items[{k}].z")])
    return {
        "fileType": "Plan",
        "geoFence": _geofence(fence_items),
        "groundStation": str(ground_station),
        "mission": {
            "cruiseSpeed": float(cruise_speed_m_s),
            "firmwareType": int(firmware_type),
            "globalPlanAltitudeMode": _ALT_MODE_RELATIVE,
            "hoverSpeed": float(hover_speed_m_s),
            "items": [_simple_item(it, f"mission_items[{it.seq}]") for it in mission_items[1:]],
            "plannedHomePosition": [*_lat_lon(home), _json_number(home.z, "mission_items[0].z")],
            "vehicleType": int(vehicle_type),
            "version": 2,
        },
        "rallyPoints": {"points": points, "version": 2},
        "version": 1,
    }


def write_qgc_plan(
    path: str | os.PathLike[str],
    mission_items: Sequence[MissionItemInt],
    fence_items: Sequence[MissionItemInt] = (),
    *,
    rally_items: Sequence[MissionItemInt] = (),
    cruise_speed_m_s: float | None = None,
    hover_speed_m_s: float = 5.0,
    firmware_type: int = MAV_AUTOPILOT_ARDUPILOTMEGA,
    vehicle_type: int = MAV_TYPE_FIXED_WING,
    ground_station: str = "mts-gcs",
) -> None:
    """Write a QGroundControl ``.plan`` file atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file.
    mission_items : sequence of MissionItemInt
        seq 0 = home (becomes ``plannedHomePosition``), then the mission.
    fence_items : sequence of MissionItemInt
        Fence polygons/circles/return point (mission type FENCE).
    rally_items : sequence of MissionItemInt
        Rally points (mission type RALLY).
    cruise_speed_m_s : float or None
        ``None`` takes the first DO_CHANGE_SPEED speed, else 15 m/s.
    hover_speed_m_s : float
        QGC hover speed (unused by fixed wings).
    firmware_type, vehicle_type : int
        ``MAV_AUTOPILOT`` (3 = ArduPilot) and ``MAV_TYPE`` (1 = fixed wing).
    ground_station : str
        Written to ``groundStation``.

    Raises
    ------
    ValueError
        If the items are out of sequence, of the wrong mission type, or cannot
        be represented (e.g. an infinite parameter, a broken fence polygon).
    """
    data = qgc_plan_to_dict(
        mission_items,
        fence_items,
        rally_items=rally_items,
        cruise_speed_m_s=cruise_speed_m_s,
        hover_speed_m_s=hover_speed_m_s,
        firmware_type=firmware_type,
        vehicle_type=vehicle_type,
        ground_station=ground_station,
    )
    atomic_write_text(path, json.dumps(data, indent=4, allow_nan=False) + "\n")

