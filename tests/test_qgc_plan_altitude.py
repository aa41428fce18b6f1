"""A QGC ``.plan``'s altitudes and positions are never guessed (issue 14).

QGroundControl writes ``null`` for an altitude it does not know (terrain-relative items before
their terrain query returns); reading that as 0.0 in an absolute frame sends an aircraft to sea
level.  Each case is refused with one line naming the item, or read the way QGC's
``Altitude``/``AltitudeMode`` say.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import pytest

from gcs.files.qgc_plan_read import qgc_plan_from_dict
from gcs.mission.mav_codes import MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

BASE: dict[str, Any] = {
    "fileType": "Plan",
    "version": 1,
    "mission": {
        "version": 2,
        "plannedHomePosition": [47.0, 8.0, 400.0],
        "items": [],
    },
}


def plan(*items: dict[str, Any], fence: dict[str, Any] | None = None) -> dict[str, Any]:
    data = copy.deepcopy(BASE)
    data["mission"]["items"] = [dict(type="SimpleItem", autoContinue=True, doJumpId=i + 1, **it)
                                for i, it in enumerate(items)]  # fmt: skip
    if fence is not None:
        data["geoFence"] = fence
    return data


def waypoint(frame: int = 3, alt: float | None = 100.0, lat: float | None = 47.1, **extra: Any) -> dict[str, Any]:
    return dict(command=16, frame=frame, params=[0, 0, 0, None, lat, 8.1, alt], **extra)


def refused(data: dict[str, Any]) -> str:
    with pytest.raises(ValueError) as exc:
        qgc_plan_from_dict(data, source="field.plan")
    message = str(exc.value)
    assert "\n" not in message and message.startswith("field.plan: ")
    return message


def test_a_null_altitude_is_refused_naming_the_item_never_read_as_zero() -> None:
    assert "mission.items[1].params[6]: expected an altitude for command 16 in frame 0" in refused(
        plan(waypoint(), waypoint(frame=0, alt=None)))
    assert "mission.items[0].params[6]" in refused(plan(waypoint(frame=3, alt=None)))
    # QGC's own form: AltitudeMode and Altitude null
    assert "mission.items[0].Altitude: expected a number" in refused(
        plan(waypoint(alt=None, Altitude=None, AltitudeMode=1, AMSLAltAboveTerrain=None)))


def test_a_missing_altitude_or_a_null_position_is_refused_naming_the_item() -> None:
    assert "mission.items[0].Altitude: missing" in refused(plan(waypoint(AltitudeMode=2, frame=0)))
    assert "mission.items[0].params[4]: expected a latitude for command 16" in refused(plan(waypoint(lat=None)))
    loiter = dict(command=17, frame=3, params=[0, 0, 80, 0, 47.1, None, 100])
    assert "mission.items[0].params[5]: expected a longitude for command 17" in refused(plan(loiter))


def test_altitude_mode_relative_and_amsl_are_honoured_and_checked_against_the_frame() -> None:
    p = qgc_plan_from_dict(plan(waypoint(frame=3, alt=120.0, Altitude=120.0, AltitudeMode=1),
                                waypoint(frame=0, alt=730.5, Altitude=730.5, AltitudeMode=2)))  # fmt: skip
    rel, amsl = p.mission_items[1:]
    assert (rel.frame, rel.z) == (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 120.0)
    assert (amsl.frame, amsl.z) == (MAV_FRAME_GLOBAL, 730.5)
    assert "mission.items[0].frame: expected frame 3 for AltitudeMode 1, got 0" in refused(
        plan(waypoint(frame=0, Altitude=100.0, AltitudeMode=1)))
    assert "mission.items[0].params[6]: expected the item's Altitude 90" in refused(
        plan(waypoint(alt=100.0, Altitude=90.0, AltitudeMode=1)))


def test_terrain_altitudes_are_refused_unless_qgc_computed_the_amsl_altitude() -> None:
    assert "AltitudeMode: expected 1 (relative) or 2 (AMSL); 4 (terrain frame) is not supported" in refused(
        plan(waypoint(frame=10, Altitude=60.0, AltitudeMode=4)))
    assert "mission.items[0].AMSLAltAboveTerrain: expected the AMSL altitude" in refused(
        plan(waypoint(frame=0, alt=None, Altitude=60.0, AltitudeMode=3, AMSLAltAboveTerrain=None)))
    p = qgc_plan_from_dict(plan(waypoint(frame=0, alt=None, Altitude=60.0, AltitudeMode=3,
                                         AMSLAltAboveTerrain=512.25)))  # fmt: skip
    item = p.mission_items[1]
    assert (item.frame, item.z) == (MAV_FRAME_GLOBAL, 512.25)  # QGC's terrain + 60 m, absolute
    assert "AltitudeMode: expected 0 or 5" in refused(plan(waypoint(AltitudeMode=7)))


def test_items_without_a_position_keep_their_null_params_and_a_null_fence_return_altitude_is_refused() -> None:
    speed = dict(command=178, frame=2, params=[1, 22.0, -1, 0, None, None, None])
    item = qgc_plan_from_dict(plan(speed)).mission_items[1]
    assert item.command == 178 and item.param2 == 22.0 and item.z == 0.0  # no altitude in a DO item
    takeoff = dict(command=22, frame=3, params=[15, 0, 0, None, None, None, 50])  # plane: altitude only
    assert qgc_plan_from_dict(plan(takeoff)).mission_items[1].z == 50.0
    assert math.isnan(qgc_plan_from_dict(plan(takeoff)).mission_items[1].param4)
    fence = {"version": 2, "polygons": [], "circles": [], "breachReturn": [47.0, 8.0, None]}
    assert "geoFence.breachReturn[2]: expected a number" in refused(plan(waypoint(), fence=fence))
