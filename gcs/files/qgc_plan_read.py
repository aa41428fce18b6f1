"""Read QGroundControl ``.plan`` files into a :class:`~gcs.files.qgc_plan.QgcPlan`.

A ``.plan`` comes from another program (QGroundControl, a user's editor), so every field
is checked and a malformed one is refused with one line naming the file, the JSON path
(``mission.items[3].params``) and what was expected.  The layout and conventions are those
of :mod:`gcs.files.qgc_plan`.

Altitudes and positions are never guessed (issue 14): QGroundControl writes ``null`` for an
altitude it does not know (a terrain-relative item whose terrain query has not finished), and
reading that as 0.0 in an absolute frame would command an aircraft to sea level.  So a ``null``
or missing altitude of an item in a global frame or of a command that flies to a position, and a
``null`` latitude/longitude of such a command, is refused naming the item.  QGC's per-item
``Altitude`` / ``AltitudeMode`` are honoured and checked against ``frame`` and ``params[6]``:
1 relative (frame 3), 2 AMSL (frame 0), 3 "calculated above terrain" (QGC's own AMSL from its
terrain data: frame 0 and ``AMSLAltAboveTerrain``, refused while that is null), 4 terrain frame
(frame 10: refused, mts-gcs has no terrain data to check or plan against).
"""

import json
import math
import os
from pathlib import Path
from typing import Any

from gcs.files.qgc_plan import DEFAULT_CRUISE_SPEED_M_S, MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_FIXED_WING, QgcPlan
from gcs.mission.build import home_item
from gcs.mission.mav_codes import (
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_FENCE_RETURN_POINT,
    MAV_CMD_NAV_RALLY_POINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    from_file_frame,
    is_global_frame,
    xy_scale,
)
from gcs.protocol.items import MissionItemInt, MissionType

__all__ = ["qgc_plan_from_dict", "read_qgc_plan"]

#: Commands that fly to (or point at) their params 5-7: latitude, longitude and altitude must be given.
_POSITION_COMMANDS = frozenset({16, 17, 18, 19, 21, 22, 31, 82, 84, 85, 192, 195, 201})
#: NAV_TAKEOFF: ArduPlane climbs out along its heading; only the altitude is needed.
_ALTITUDE_ONLY_COMMANDS = frozenset({22})
# QGC AltitudeMode values (QGroundControlQmlGlobal::AltMode) and the file frame each one implies
_ALT_RELATIVE, _ALT_AMSL, _ALT_CALC_ABOVE_TERRAIN, _ALT_TERRAIN_FRAME = 1, 2, 3, 4
_MODE_FRAMES = {_ALT_RELATIVE: (3, 6), _ALT_AMSL: (0, 5), _ALT_CALC_ABOVE_TERRAIN: (0, 5)}
#: 0 (mixed: a mission-wide setting) and 5 (none: not an altitude) leave the meaning to ``frame``
_ALT_BY_FRAME = (0, 5)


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
    _check_altitude(r, entry, command, file_frame, params, where)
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


def _check_altitude(r: _Reader, entry: dict[str, Any], command: int, file_frame: int, params: list[float],
                    where: str) -> None:  # fmt: skip
    """Refuse a null position/altitude where one is flown to; honour and check ``AltitudeMode`` (module doc).

    ``params[6]`` may be replaced (AltitudeMode 3: QGC's ``AMSLAltAboveTerrain``).
    """
    if "AltitudeMode" in entry:
        mode = entry["AltitudeMode"]
        if mode == _ALT_TERRAIN_FRAME:
            raise r.fail(f"{where}.AltitudeMode", "1 (relative) or 2 (AMSL); 4 (terrain frame) is not supported: "
                         "mts-gcs has no terrain data (set the item relative or AMSL in QGC)", mode)
        if isinstance(mode, bool) or (mode not in _MODE_FRAMES and mode not in _ALT_BY_FRAME):
            raise r.fail(f"{where}.AltitudeMode", "0 or 5 (the frame decides), 1 (relative), 2 (AMSL) or 3 "
                         "(calculated above terrain)", mode)
        if mode in _MODE_FRAMES and file_frame not in _MODE_FRAMES[mode]:
            raise r.fail(f"{where}.frame", f"frame {_MODE_FRAMES[mode][0]} for AltitudeMode {mode}", file_frame)
        if mode == _ALT_CALC_ABOVE_TERRAIN:
            amsl = entry.get("AMSLAltAboveTerrain")
            if amsl is None:
                raise r.fail(f"{where}.AMSLAltAboveTerrain", "the AMSL altitude QGC computed from terrain "
                             "(AltitudeMode 3); null means its terrain query never finished", amsl)
            params[6] = r.number(amsl, f"{where}.AMSLAltAboveTerrain")
        elif mode in _MODE_FRAMES or entry.get("Altitude") is not None:
            altitude = r.number(r.key(entry, "Altitude", where), f"{where}.Altitude", allow_null=True)
            if math.isnan(altitude):
                raise r.fail(f"{where}.Altitude", "a number (an altitude is never read as 0)", None)
            if not math.isnan(params[6]) and abs(params[6] - altitude) > 1e-6:
                raise r.fail(f"{where}.params[6]", f"the item's Altitude {altitude:g}", params[6])
            params[6] = altitude
    flies_to = command in _POSITION_COMMANDS
    if (flies_to or is_global_frame(from_file_frame(file_frame))) and math.isnan(params[6]):
        raise r.fail(f"{where}.params[6]", f"an altitude for command {command} in frame {file_frame} "
                     "(null is never read as 0 m)", None)
    if flies_to and command not in _ALTITUDE_ONLY_COMMANDS:
        for k, name in ((4, "latitude"), (5, "longitude")):
            if math.isnan(params[k]):
                raise r.fail(f"{where}.params[{k}]", f"a {name} for command {command} (null is never read as 0)",
                             None)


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
            alt = r.number(ret[2], "geoFence.breachReturn[2]")  # null: refused, never 0 m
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
    cruise = r.number(mission.get("cruiseSpeed", DEFAULT_CRUISE_SPEED_M_S), "mission.cruiseSpeed")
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
