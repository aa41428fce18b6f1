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
  :func:`gcs.mission.mav_codes.to_file_frame`).
* NaN parameters are written as ``null`` (as QGC does) and read back as NaN.
* ``current`` is not stored by the format; reading sets it to 1 on the home
  item and on the first fence item, 0 elsewhere (the convention of
  :mod:`gcs.mission.build` and :mod:`gcs.mission.fence`, which QGroundControl also follows on upload).
* Not stored by the format, so not round-tripped: the inclusion group of
  fence polygons (param2, read as 0) and any fence item order other than
  polygons, circles, return point.
* Only ``SimpleItem`` entries are supported; QGC ``ComplexItem`` (survey,
  corridor scan...) raises ``ValueError``.

Writing is :mod:`gcs.files.qgc_plan_write` (atomic, :mod:`gcs.files.atomic`), reading
:mod:`gcs.files.qgc_plan_read`; this module owns the format (above) and the :class:`QgcPlan`
both exchange, so the writer and the reader agree on one set of defaults.
"""

from __future__ import annotations

from dataclasses import dataclass

from gcs.protocol.items import MissionItemInt

__all__ = [
    "DEFAULT_CRUISE_SPEED_M_S",
    "MAV_AUTOPILOT_ARDUPILOTMEGA",
    "MAV_TYPE_FIXED_WING",
    "QgcPlan",
]

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_FIXED_WING = 1

#: ``cruiseSpeed`` written when the mission commands no speed, and read when the file has none.
DEFAULT_CRUISE_SPEED_M_S = 15.0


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
    cruise_speed_m_s: float = DEFAULT_CRUISE_SPEED_M_S
    hover_speed_m_s: float = 5.0
    firmware_type: int = MAV_AUTOPILOT_ARDUPILOTMEGA
    vehicle_type: int = MAV_TYPE_FIXED_WING
    ground_station: str = "mts-gcs"
