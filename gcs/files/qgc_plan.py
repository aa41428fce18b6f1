"""QGroundControl ``.plan`` files (JSON): mission, geofence and rally points.

Layout written (QGC "Plan File Format", file version 1, mission version 2)::

    {"fileType": "Plan", "version": 1, "groundStation": "mts-gcs",
     "mission": {"version": 2, "firmwareType": 3, "vehicleType": 1,
                 "cruiseSpeed": .., "hoverSpeed": .., "globalPlanAltitudeMode": 1,
                 "plannedHomePosition": [lat, lon, alt_amsl],
                 "items": [{"type": "SimpleItem", "command": .., "frame": ..,
                            "params": [p1, p2, p3, p4, lat, lon, alt], "autoContinue": true,
                            "doJumpId": seq, "AMSLAltAboveTerrain": null,
                            "Altitude": alt, "AltitudeMode": 1}, ...]},
     "geoFence": {"version": 2, "circles": [...],
                  "polygons": [{"inclusion": true, "polygon": [[lat, lon], ...], "version": 1}]},
     "rallyPoints": {"version": 2, "points": [[lat, lon, alt], ...]}}

Conventions
-----------
* In QGC the home is ``plannedHomePosition``, not an item: mission item seq 0
  (the ArduPilot home) is written there and the items from seq 1 on go to
  ``items``.  Reading puts the home back at seq 0 as ``MAV_CMD_NAV_WAYPOINT`` in
  ``MAV_FRAME_GLOBAL``.
* QGC stores float-item frames: ``GLOBAL_RELATIVE_ALT_INT`` (6) is written as
  ``GLOBAL_RELATIVE_ALT`` (3) and read back as 6 (see
  :func:`gcs.mission.build.to_file_frame`).
* NaN parameters are written as ``null`` (as QGC does) and read back as NaN.
* ``current`` is not stored by the format; reading sets it to 1 on the home
  item and on the first fence item, 0 elsewhere (the convention of
  :mod:`gcs.mission.build`, which QGroundControl also follows on upload).
* Not stored by the format, so not round-tripped: the inclusion group of
  fence polygons (param2, read as 0) and any fence item order other than
  polygons, circles, return point.
* Only ``SimpleItem`` entries are supported; QGC ``ComplexItem`` (survey,
  corridor scan...) raises ``ValueError``.

All writes are atomic (:mod:`gcs.files.atomic`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs.files.atomic import atomic_write_text
from gcs.mission.build import (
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
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT,
    MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    from_file_frame,
    home_item,
    is_global_frame,
    to_file_frame,
    xy_scale,
)
from gcs.protocol.items import MissionItemInt, MissionType

__all__ = [
    "MAV_AUTOPILOT_ARDUPILOTMEGA",
    "MAV_TYPE_FIXED_WING",
    "QgcPlan",
    "qgc_plan_from_dict",
    "qgc_plan_to_dict",
    "read_qgc_plan",
    "write_qgc_plan",
]

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_FIXED_WING = 1

# QGC AltitudeMode values (QGroundControlQmlGlobal::AltMode)
_ALT_MODE_RELATIVE = 1
_ALT_MODE_ABSOLUTE = 2
_ALT_MODE_TERRAIN_FRAME = 4

_DEFAULT_CRUISE_SPEED_M_S = 15.0


@dataclass(frozen=True)
class QgcPlan:
    """Content of a ``.plan`` file.

    Attributes
    ----------
    mission_items : tuple of MissionItemInt
        seq 0 is the home (from ``plannedHomePosition``), then the items.
    fence_items : tuple of MissionItemInt
        Fence items (mission type FENCE), polygons first, then circles, then
        the breach return point if any.
    rally_items : tuple of MissionItemInt
        Rally points (mission type RALLY).
    cruise_speed_m_s, hover_speed_m_s : float
        QGC's planning speeds.
    firmware_type, vehicle_type : int
        ``MAV_AUTOPILOT`` and ``MAV_TYPE`` values.
    ground_station : str
        Name of the writing ground station.
    """

    mission_items: tuple[MissionItemInt, ...]
    fence_items: tuple[MissionItemInt, ...] = ()
    rally_items: tuple[MissionItemInt, ...] = ()
    cruise_speed_m_s: float = _DEFAULT_CRUISE_SPEED_M_S
    hover_speed_m_s: float = 5.0
    firmware_type: int = MAV_AUTOPILOT_ARDUPILOTMEGA
    vehicle_type: int = MAV_TYPE_FIXED_WING
    ground_station: str = "mts-gcs"


# ---------------------------------------------------------------------------
# writing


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
        cruise_speed_m_s = speeds[0] if speeds else _DEFAULT_CRUISE_SPEED_M_S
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


# ---------------------------------------------------------------------------
# reading


class _Reader:
    """Field access that reports ``<source>: <json path>: expected ...`` on error."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, expected: str, got: object) -> ValueError:
        shown = repr(got)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        return ValueError(f"{self.source}: {where}: expected {expected}, got {shown}")

    def obj(self, value: object, where: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(where, "an object", value)
        return value

    def key(self, mapping: dict[str, Any], key: str, where: str) -> Any:
        if key not in mapping:
            raise ValueError(f"{self.source}: {where}.{key}: missing")
        return mapping[key]

    def seq(self, value: object, where: str) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(where, "a list", value)
        return value

    def number(self, value: object, where: str, allow_null: bool = False) -> float:
        if value is None and allow_null:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where, "a number" + (" or null" if allow_null else ""), value)
        if not math.isfinite(value):
            raise self.fail(where, "a finite number", value)
        return float(value)

    def integer(self, value: object, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, "an integer", value)
        return value

    def lat_lon(self, value: object, where: str, n: int = 2) -> list[float]:
        values = self.seq(value, where)
        if len(values) != n:
            raise self.fail(where, f"[lat, lon{', alt' if n == 3 else ''}]", value)
        out = [self.number(v, f"{where}[{i}]") for i, v in enumerate(values)]
        if not -90.0 <= out[0] <= 90.0:
            raise self.fail(f"{where}[0]", "a latitude in [-90, 90]", out[0])
        if not -180.0 <= out[1] <= 180.0:
            raise self.fail(f"{where}[1]", "a longitude in [-180, 180]", out[1])
        return out


def _e7(value: float) -> int:
    return round(value * 1e7)


def _read_item(r: _Reader, raw: object, seq: int, where: str) -> MissionItemInt:
    entry = r.obj(raw, where)
    kind = r.key(entry, "type", where)
    if kind != "SimpleItem":
        raise r.fail(f"{where}.type", "'SimpleItem' (ComplexItem is not supported)", kind)
    command = r.integer(r.key(entry, "command", where), f"{where}.command")
    file_frame = r.integer(r.key(entry, "frame", where), f"{where}.frame")
    params_raw = r.seq(r.key(entry, "params", where), f"{where}.params")
    if len(params_raw) != 7:
        raise r.fail(f"{where}.params", "a list of 7 numbers (null allowed)", params_raw)
    params = [r.number(p, f"{where}.params[{i}]", allow_null=True) for i, p in enumerate(params_raw)]
    auto = entry.get("autoContinue", True)
    if not isinstance(auto, bool):
        raise r.fail(f"{where}.autoContinue", "true or false", auto)
    frame = from_file_frame(file_frame)
    scale = xy_scale(frame)
    x_f = 0.0 if math.isnan(params[4]) else params[4]
    y_f = 0.0 if math.isnan(params[5]) else params[5]
    return MissionItemInt(
        seq=seq,
        frame=frame,
        command=command,
        current=0,
        autocontinue=int(auto),
        param1=params[0],
        param2=params[1],
        param3=params[2],
        param4=params[3],
        x=round(x_f * scale),
        y=round(y_f * scale),
        z=0.0 if math.isnan(params[6]) else params[6],
        mission_type=MissionType.MISSION,
    )


def _read_fence(r: _Reader, raw: object) -> list[MissionItemInt]:
    fence = r.obj(raw, "geoFence")
    items: list[MissionItemInt] = []

    def add(command: int, lat_lon: list[float], param1: float, z: float = 0.0) -> None:
        items.append(
            MissionItemInt(
                seq=len(items),
                frame=MAV_FRAME_GLOBAL,
                command=command,
                current=int(not items),
                param1=param1,
                x=_e7(lat_lon[0]),
                y=_e7(lat_lon[1]),
                z=z,
                mission_type=MissionType.FENCE,
            )
        )

    for i, poly_raw in enumerate(r.seq(fence.get("polygons", []), "geoFence.polygons")):
        where = f"geoFence.polygons[{i}]"
        poly = r.obj(poly_raw, where)
        inclusion = r.key(poly, "inclusion", where)
        if not isinstance(inclusion, bool):
            raise r.fail(f"{where}.inclusion", "true or false", inclusion)
        vertices = r.seq(r.key(poly, "polygon", where), f"{where}.polygon")
        if len(vertices) < 3:
            raise r.fail(f"{where}.polygon", "at least 3 [lat, lon] vertices", vertices)
        command = (
            MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
            if inclusion
            else MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        )
        for j, vertex in enumerate(vertices):
            add(command, r.lat_lon(vertex, f"{where}.polygon[{j}]"), float(len(vertices)))
    for i, circ_raw in enumerate(r.seq(fence.get("circles", []), "geoFence.circles")):
        where = f"geoFence.circles[{i}]"
        circ = r.obj(circ_raw, where)
        inclusion = r.key(circ, "inclusion", where)
        if not isinstance(inclusion, bool):
            raise r.fail(f"{where}.inclusion", "true or false", inclusion)
        body = r.obj(r.key(circ, "circle", where), f"{where}.circle")
        centre = r.lat_lon(r.key(body, "center", f"{where}.circle"), f"{where}.circle.center")
        radius = r.number(r.key(body, "radius", f"{where}.circle"), f"{where}.circle.radius")
        if radius <= 0:
            raise r.fail(f"{where}.circle.radius", "a radius > 0 m", radius)
        command = MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if inclusion else MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
        add(command, centre, radius)
    if "breachReturn" in fence:
        ret = r.seq(fence["breachReturn"], "geoFence.breachReturn")
        if len(ret) == 3:
            lat_lon = r.lat_lon(ret[:2], "geoFence.breachReturn")
            alt = r.number(ret[2], "geoFence.breachReturn[2]", allow_null=True)
        else:
            lat_lon = r.lat_lon(ret, "geoFence.breachReturn")
            alt = 0.0
        add(MAV_CMD_NAV_FENCE_RETURN_POINT, lat_lon, 0.0, 0.0 if math.isnan(alt) else alt)
    return items


def _read_rally(r: _Reader, raw: object) -> list[MissionItemInt]:
    rally = r.obj(raw, "rallyPoints")
    items: list[MissionItemInt] = []
    for i, point in enumerate(r.seq(rally.get("points", []), "rallyPoints.points")):
        lat, lon, alt = r.lat_lon(point, f"rallyPoints.points[{i}]", n=3)
        items.append(
            MissionItemInt(
                seq=i,
                frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                command=MAV_CMD_NAV_RALLY_POINT,
                x=_e7(lat),
                y=_e7(lon),
                z=alt,
                mission_type=MissionType.RALLY,
            )
        )
    return items


def qgc_plan_from_dict(data: object, source: str = "<plan>") -> QgcPlan:
    """Parse a ``.plan`` JSON object (already decoded); ``source`` names it in errors."""
    r = _Reader(source)
    top = r.obj(data, "top level")
    file_type = r.key(top, "fileType", "top level")
    if file_type != "Plan":
        raise r.fail("fileType", "'Plan'", file_type)
    version = r.key(top, "version", "top level")
    if version != 1:
        raise r.fail("version", "1", version)
    mission = r.obj(r.key(top, "mission", "top level"), "mission")
    mission_version = r.key(mission, "version", "mission")
    if mission_version != 2:
        raise r.fail("mission.version", "2", mission_version)
    home = r.lat_lon(r.key(mission, "plannedHomePosition", "mission"), "mission.plannedHomePosition", n=3)
    items: list[MissionItemInt] = [home_item(_e7(home[0]), _e7(home[1]), home[2])]
    raw_items = r.seq(r.key(mission, "items", "mission"), "mission.items")
    for i, raw in enumerate(raw_items):
        items.append(_read_item(r, raw, i + 1, f"mission.items[{i}]"))
    fence = _read_fence(r, top["geoFence"]) if "geoFence" in top else []
    rally = _read_rally(r, top["rallyPoints"]) if "rallyPoints" in top else []
    cruise = r.number(mission.get("cruiseSpeed", _DEFAULT_CRUISE_SPEED_M_S), "mission.cruiseSpeed")
    hover = r.number(mission.get("hoverSpeed", 5.0), "mission.hoverSpeed")
    firmware = r.integer(mission.get("firmwareType", MAV_AUTOPILOT_ARDUPILOTMEGA), "mission.firmwareType")
    vehicle = r.integer(mission.get("vehicleType", MAV_TYPE_FIXED_WING), "mission.vehicleType")
    station = top.get("groundStation", "")
    if not isinstance(station, str):
        raise r.fail("groundStation", "a string", station)
    return QgcPlan(
        mission_items=tuple(items),
        fence_items=tuple(fence),
        rally_items=tuple(rally),
        cruise_speed_m_s=cruise,
        hover_speed_m_s=hover,
        firmware_type=firmware,
        vehicle_type=vehicle,
        ground_station=station,
    )


def read_qgc_plan(path: str | os.PathLike[str]) -> QgcPlan:
    """Read a QGroundControl ``.plan`` file.

    Raises
    ------
    ValueError
        Naming the file, the JSON location (``mission.items[3].params``) and
        what was expected, for invalid JSON or a malformed plan.
    OSError
        If the file cannot be read.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{p}: expected UTF-8 JSON text ({exc.reason} at byte {exc.start})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(
            f"{p}: line {exc.lineno} column {exc.colno}: expected valid JSON ({exc.msg})"
        ) from None
    return qgc_plan_from_dict(data, source=str(p))
