"""Rolling mission window (gcs.mission.window), capacity from NO_SPACE, and the run verdict (gcs.search.verdict)."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
from test_upload_e2e import close_all, mission, open_links, run  # noqa: E402

from gcs.mission.fleet_upload import upload_vehicle  # noqa: E402
from gcs.mission.upload_report import RetryPolicy, VehicleStatus  # noqa: E402
from gcs.mission.window import Roll, SeqMap, fit, is_nav, plan_roll, renumber  # noqa: E402
from gcs.protocol import MissionItemInt, Result  # noqa: E402
from gcs.search.verdict import VehicleHealth, exit_code, run_verdict  # noqa: E402
from sitl_stub.server import SitlFleet  # noqa: E402


def _continued(onboard: list[MissionItemInt], n_new: int) -> list[MissionItemInt]:
    """``onboard`` without its final item, then ``n_new`` more items (a new segment and a loiter)."""
    extra = mission(len(onboard) + n_new, variant=3)[len(onboard) - 1:]
    return renumber([*onboard[:-1], *extra])


def _ardupilot_mid_upload(before: list[MissionItemInt], after: list[MissionItemInt], written: int) -> list:
    """The vehicle's storage after ``written`` items of an upload of ``after`` over ``before``.

    ArduPilot truncates to the new count at MISSION_COUNT, then writes item by item in seq order.
    """
    kept = before[: len(after)]
    return [*after[:written], *kept[written:]] if written <= len(kept) else list(after[:written])


def _roll(cur: int = 141, n_on: int = 190, n_new: int = 40, cap: int = 200) -> tuple[list, list, Roll]:
    onboard = mission(n_on)
    wanted = _continued(onboard, n_new)
    roll = plan_roll(onboard, wanted, cur, cap)
    assert isinstance(roll, Roll), roll
    return onboard, wanted, roll


def test_window_keeps_the_rest_from_the_previous_nav_item_and_fits_the_capacity() -> None:
    onboard, wanted, roll = _roll()
    assert len(wanted) > 200 >= len(roll.window)
    assert roll.window[0] == onboard[0]  # home stays
    assert [it.seq for it in roll.window] == list(range(len(roll.window)))
    # every item from the NAV item before the current one on is in the window, same content
    p = roll.dropped + 1
    assert is_nav(onboard[p]) and all(not is_nav(it) for it in onboard[p + 1:141])
    for s in range(p, len(wanted)):
        assert roll.window[roll.new_seq(s)].command == wanted[s].command
        assert (roll.window[roll.new_seq(s)].x, roll.window[roll.new_seq(s)].y) == (wanted[s].x, wanted[s].y)


def test_bridge_upload_leaves_every_slot_the_vehicle_can_reach_unchanged_at_any_point_of_the_upload() -> None:
    onboard, _, roll = _roll(cur=141)
    assert len(roll.bridge) == len(onboard)  # same count: nothing truncated
    for written in range(len(roll.bridge) + 1):
        storage = _ardupilot_mid_upload(onboard, list(roll.bridge), written)
        assert len(storage) == len(onboard)
        # the vehicle flies item >= 141; whatever it reads next is what it would have read anyway
        assert storage[141:] == onboard[141:]
    # after the bridge, the copy of the current item holds the same item
    assert roll.bridge[roll.new_seq(141)].x == onboard[141].x and roll.new_seq(141) < roll.prefix_end


def test_window_upload_over_the_bridge_changes_nothing_the_vehicle_flies_from_the_copied_rest() -> None:
    onboard, _, roll = _roll(cur=141)
    here = roll.new_seq(141)
    for written in range(len(roll.window) + 1):
        storage = _ardupilot_mid_upload(list(roll.bridge), list(roll.window), written)
        # from the copied current item up to the old final loiter (which only MISSION_SET_CURRENT leaves)
        assert storage[here:roll.prefix_end - 1] == list(roll.bridge[here:roll.prefix_end - 1])
        assert len(storage) >= roll.prefix_end  # never truncated below the rest: no "mission complete" -> RTL


def test_a_single_rebased_upload_would_be_unsafe_on_ardupilot_which_is_why_there_is_a_bridge() -> None:
    onboard, _, roll = _roll(cur=141)
    direct = list(roll.window)  # what a one-step re-base would send over the flown mission
    storage = _ardupilot_mid_upload(onboard, direct, written=len(direct) // 2)
    assert len(storage) <= 142  # no slot 142: finishing the leg to 141 ends the mission (ArduPlane: RTL)


@pytest.mark.parametrize(("cur", "n_on", "n_new", "cap", "why"), [
    (60, 190, 40, 200, "does not fit in the"),  # not flown far enough to copy the rest in front
    (141, 190, 40, 40, "rest of the mission alone"),  # the rest alone fills the capacity
    (2, 190, 40, 200, "nothing flown to drop"),
])
def test_roll_is_refused_with_a_reason_when_it_cannot_be_done_safely(cur, n_on, n_new, cap, why) -> None:
    onboard = mission(n_on)
    out = plan_roll(onboard, _continued(onboard, n_new), cur, cap)
    assert isinstance(out, str) and why in out


def test_a_window_longer_than_the_capacity_is_cut_after_a_nav_item_and_ends_in_a_hold_there() -> None:
    onboard = mission(190)
    wanted = _continued(onboard, 200)  # a long new segment: the rest + it exceed the capacity
    roll = plan_roll(onboard, wanted, 141, 120)
    assert isinstance(roll, Roll)
    assert len(roll.window) <= 120 and roll.window[-1].command == wanted[-1].command  # the final loiter kind
    assert is_nav(roll.window[-2]) and (roll.window[-1].x, roll.window[-1].y) == (roll.window[-2].x, roll.window[-2].y)
    assert fit(wanted, len(wanted)) == wanted  # nothing cut when it fits


def test_progress_along_the_plan_never_goes_back_across_a_rebase() -> None:
    _, _, roll = _roll(cur=141)
    m = SeqMap()
    reports = [139, 141]  # old numbering, bridge going up
    m_before = [m.absolute(s) for s in reports]
    m.begin(roll.dropped, roll.prefix_end)
    during = [m.absolute(s) for s in (141, 142, roll.new_seq(142), roll.new_seq(143))]  # SET_CURRENT took effect
    m.commit()
    after = [m.absolute(s) for s in (roll.new_seq(143), roll.new_seq(144), roll.prefix_end + 3)]
    seq = m_before + during + after
    assert seq == sorted(seq) and seq[-1] == roll.prefix_end + 3 + roll.dropped
    assert m.to_seq(m.absolute(roll.new_seq(150))) == roll.new_seq(150)


def test_verdict_is_degraded_with_exit_3_when_a_vehicle_held_lost_uploads_or_its_link() -> None:
    common = dict(found=True, end_reason="target detected", has_target=True, upload_failure_limit=3,
                  link_loss_limit_s=30.0)
    assert run_verdict(vehicles=[VehicleHealth("leader")], **common) == ("found", [])
    for health, word in ((VehicleHealth("follower_2", held_at_final_loiter=True), "held"),
                         (VehicleHealth("follower_2", max_consecutive_upload_failures=3), "consecutive"),
                         (VehicleHealth("follower_2", link_lost_max_s=31.0), "link lost")):
        verdict, reasons = run_verdict(vehicles=[VehicleHealth("leader"), health], **common)
        assert verdict == "degraded" and exit_code(verdict) == 3
        assert len(reasons) == 1 and reasons[0].startswith("follower_2: ") and word in reasons[0]
    # two failures in a row are under the limit; a 29 s loss under 30 s
    ok = [VehicleHealth("follower_1", max_consecutive_upload_failures=2, link_lost_max_s=29.0)]
    assert run_verdict(vehicles=ok, **common)[0] == "found"


def test_verdict_keeps_the_other_exit_codes() -> None:
    base = dict(found=False, has_target=False, vehicles=[], upload_failure_limit=3, link_loss_limit_s=30.0)
    assert run_verdict(end_reason="5 segments flown", **base)[0] == "completed"
    assert run_verdict(end_reason="time cap reached", **{**base, "has_target": True})[0] == "not_found"
    assert run_verdict(end_reason="aborted by the operator", **base)[0] == "aborted"
    assert run_verdict(end_reason="cancelled by the operator", **base)[0] == "cancelled"
    assert run_verdict(end_reason="no feasible first segment", **base)[0] == "failed"
    assert [exit_code(v) for v in ("found", "completed", "not_found", "aborted", "failed", "cancelled")] == \
        [0, 0, 1, 1, 1, 130]


def test_no_space_above_a_count_the_vehicle_accepted_is_final_not_retried() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0) as fleet:
            fleet.endpoints[0].mission_server.max_items = 30  # the vehicle's capacity
            (link,) = await open_links(fleet.ports)
            retry = RetryPolicy(max_attempts=4, initial_backoff_s=0.05)
            small = await upload_vehicle(link, mission(25), retry=retry, verify=False)
            assert small.ok and small.summary().endswith("uploaded (not read back)")
            big = await upload_vehicle(link, mission(40), retry=retry, verify=False, no_space_final_above=25)
            assert big.status is VehicleStatus.NO_SPACE
            assert [a.result for a in big.attempts] == [Result.NO_SPACE]  # one attempt, no backoff
            assert "over the vehicle's capacity" in big.detail
            # without the knowledge it is taken for ArduPlane's transient boot NO_SPACE and retried
            again = await upload_vehicle(link, mission(40), retry=retry, verify=False)
            assert [a.result for a in again.attempts] == [Result.NO_SPACE] * 4
            await close_all([link], fleet)

    run(scenario)
