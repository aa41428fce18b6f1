"""``gcs.mission.compare``: verification accepts what a real autopilot does to items, and nothing more.

The normalisations are ArduPilot's (``AP_Mission::mavlink_int_to_mission_cmd`` /
``mission_cmd_to_mavlink_int``, ``MissionItemProtocol_Fence``); the ArduPlane SITL tests check the
same on the real binary.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from gcs.mission.compare import compare_items, stored_form
from gcs.protocol import MissionItemInt, MissionType

HOME = MissionItemInt(seq=0, frame=0, command=16, current=1, x=-353632620, y=1491652300, z=584.0)
TAKEOFF = MissionItemInt(seq=1, frame=6, command=22, param1=12.0, x=-353632620, y=1491652300, z=120.0)
WAYPOINT = MissionItemInt(seq=2, frame=6, command=16, param2=10.0, x=-353600000, y=1491700000, z=120.0)
SPEED = MissionItemInt(seq=3, frame=2, command=178, param1=0.0, param2=23.5, param3=-1.0)
LOITER = MissionItemInt(seq=4, frame=6, command=17, param3=-60.0, x=-353500000, y=1491800000, z=120.0)
MISSION = [HOME, TAKEOFF, WAYPOINT, SPEED, LOITER]
FENCE = [
    MissionItemInt(seq=i, frame=5, command=5001, param1=4.0, x=-353700000 + 1000 * i, y=1491600000,
                   mission_type=MissionType.FENCE, current=1 if i == 0 else 0)
    for i in range(4)
]


def as_arduplane_returns(items: list[MissionItemInt]) -> list[MissionItemInt]:
    """What ArduPlane SITL hands back (seen on the real binary): stored forms, its own home as item 0."""
    out = [replace(stored_form(i), current=0) for i in items]
    if items and items[0].mission_type == MissionType.MISSION:
        out[0] = MissionItemInt(seq=0, frame=0, command=16, x=-353632610, y=1491652290, z=583.99)
    return out


def test_verification_accepts_the_items_as_arduplane_returns_them() -> None:
    got = as_arduplane_returns(MISSION)
    assert [g.frame for g in got] == [0, 3, 3, 0, 3]  # 6 -> 3 for NAV items, the DO item's 2 -> 0
    assert compare_items(MISSION, got, compare_home=False) == ()
    assert compare_items(FENCE, as_arduplane_returns(FENCE)) == ()


def test_verification_accepts_items_returned_verbatim() -> None:
    assert compare_items(MISSION, MISSION) == ()
    assert compare_items(FENCE, FENCE) == ()


def test_home_item_is_compared_in_full_unless_told_it_is_the_vehicles_own_home() -> None:
    got = as_arduplane_returns(MISSION)
    found = compare_items(MISSION, got, compare_home=True)
    assert {m.field for m in found} >= {"x", "y"} and {m.seq for m in found} == {0}
    wrong_command = [replace(got[0], command=22)] + got[1:]
    assert [(m.seq, m.field) for m in compare_items(MISSION, wrong_command, compare_home=False)] == [(0, "command")]


def test_frame_of_a_do_item_is_ignored_but_a_nav_items_frame_is_not() -> None:
    assert compare_items([SPEED], [replace(SPEED, frame=0)]) == ()
    assert compare_items([SPEED], [replace(SPEED, frame=6)]) == ()
    found = compare_items([WAYPOINT], [replace(stored_form(WAYPOINT), frame=0)])  # relative -> absolute altitude
    assert [(m.field, m.expected, m.got) for m in found] == [("frame", "6", "0")]
    assert compare_items([WAYPOINT], [replace(WAYPOINT, frame=3)]) == ()
    assert compare_items([replace(WAYPOINT, frame=5)], [replace(WAYPOINT, frame=0)]) == ()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("command", 17),
        ("x", WAYPOINT.x + 2),  # 2e-7 deg
        ("y", WAYPOINT.y - 5),
        ("z", 121.0),
        ("z", 119.98),  # more than the centimetre truncation
        ("param2", 20.0),  # acceptance radius
        ("param3", 5.0),
    ],
)
def test_a_real_difference_still_fails(field: str, value: object) -> None:
    got = as_arduplane_returns(MISSION)
    got[2] = replace(got[2], **{field: value})
    found = compare_items(MISSION, got, compare_home=False)
    assert [(m.seq, m.field) for m in found] == [(2, field)]


def test_positions_within_one_int32_unit_and_altitudes_truncated_to_centimetres_pass() -> None:
    w = replace(WAYPOINT, z=120.4567)
    got = replace(stored_form(w), x=w.x + 1)
    assert abs(got.z - 120.45) < 1e-5
    assert compare_items([w], [got]) == ()
    assert [m.field for m in compare_items([w], [replace(got, z=120.46)])] == ["z"]


def test_parameters_arduplane_cannot_store_are_modelled_not_waved_through() -> None:
    w = replace(WAYPOINT, param1=3.0, param2=12.7, param3=300.0)  # hold time, radius, pass-by
    s = stored_form(w)
    assert (s.param1, s.param2, s.param3) == (0.0, 12.0, 255.0)
    assert compare_items([w], [s]) == ()
    # a speed change keeps its speed exactly (float): any other speed is a difference
    assert [m.field for m in compare_items([SPEED], [replace(stored_form(SPEED), param2=22.0)])] == ["param2"]
    assert stored_form(LOITER).param3 == -60.0
    assert stored_form(replace(LOITER, param3=59.9)).param3 == 59.0


def test_missing_or_extra_items_are_a_count_mismatch() -> None:
    found = compare_items(MISSION, MISSION[:-1])
    assert [(m.field, m.expected, m.got) for m in found] == [("count", "5", "4")]
    assert str(found[0]) == "mission count: expected 5, got 4"
