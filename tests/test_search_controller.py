"""SearchController as a spec: events and a fake clock in, commands out (no links, no loop, no worker).

The segments are synthetic (a formation flying east, line abreast, 60 s per segment) so each rule
of :mod:`gcs.search.controller` is seen alone; the driver's part (uploads on the vehicle) is played
by :func:`_upload_all`, which puts each mission on board as the windowed uploads would.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.link.telemetry import PositionFilter, VehicleTelemetry
from gcs.mission.options import MissionOptions
from gcs.search import commands as c
from gcs.search.controller import SearchController
from gcs.search.intake import PositionMsg
from gcs.search.records import RunError, RunOptions, RunRecord, VehicleState
from planner.belief import BeliefGrid
from planner.problem import FleetState, MissionContext
from planner.scenario import Scenario, minimal_scenario_dict
from planner.search import VEHICLES, SegmentPlan, SegmentStep

FRAME = LocalFrame(GeoOrigin(47.0, 8.0, 400.0))
SEG_S = 60.0
SPEED = 57.0
Y = {"leader": 10000.0, "follower_1": 9500.0, "follower_2": 10500.0}


def _scenario(**stop: Any) -> Scenario:
    d = minimal_scenario_dict()
    d["stop"] = {"mode": "detection", "time_cap_s": 1800.0, **stop}
    d["target"] = {"x_m": 19000.0, "y_m": 19000.0}
    return Scenario.model_validate(d)


def _step(sc: Scenario, k: int) -> SegmentStep:
    t = np.arange(k * SEG_S, (k + 1) * SEG_S + 0.5, 1.0)
    traj = {n: np.column_stack([t, 1000.0 + SPEED * t, np.full_like(t, Y[n]), np.zeros_like(t),
                                np.full_like(t, SPEED)]) for n in VEHICLES}
    seg = SegmentPlan(k, float(t[0]), float(t[-1]), (float(traj["leader"][-1, 1]), Y["leader"]), 0.0, 0.0,
                      1.0, 1.0, 1.0, 0.0, (), (), 1, 1, 1, traj, 0.5)
    end = {n: traj[n][-1] for n in VEHICLES}
    nxt = FleetState(float(t[-1]), end["leader"][1:4].copy(),
                     np.stack([end["follower_1"][1:5], end["follower_2"][1:5]]), 0.0)
    return SegmentStep(seg, BeliefGrid.from_scenario(sc), None, nxt)


class Harness:
    """A controller, its vehicles and a fake clock; plays the driver's side of each command."""

    def __init__(self, sc: Scenario | None = None, **opts: Any) -> None:
        self.sc = sc or _scenario()
        base = {"mission": MissionOptions(speed_tolerance_m_s=2.0, loiter_radius_m=150.0), **opts}
        self.opts = RunOptions(**base)
        self.vehicles = [VehicleState(n) for n in VEHICLES]
        for v in self.vehicles:
            v.telemetry = VehicleTelemetry(PositionFilter(FRAME.to_local, max_speed_m_s=200.0))
        self.record = RunRecord(self.sc, self.opts)
        self.record.missions = {n: [] for n in VEHICLES}
        self.now = 0.0
        self.boot_ms = {n: 1000 for n in VEHICLES}
        self.ctl = SearchController(self.sc, MissionContext.from_scenario(self.sc), BeliefGrid.from_scenario(self.sc),
                                    FRAME, self.opts, self.record, self.vehicles, 0.0)
        self.v = {v.name: v for v in self.vehicles}

    # ---- the world's side
    def position(self, name: str, x_m: float, y_m: float, vehicle_s: float, fix: int = 3) -> list[c.Command]:
        self.ctl.on_gps_fix(name, fix)
        lat, lon = FRAME.to_wgs84(x_m, y_m)
        msg = PositionMsg(int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)), int(round(1000 * vehicle_s)),
                          0, int(SPEED * 100), 9000, self.now, 1.7e9 + self.now)
        return self.ctl.on_position(name, msg, self.now)

    def fly_to(self, plan_t_s: float, vehicles: tuple[str, ...] = VEHICLES) -> list[c.Command]:
        """Every vehicle reports where its plan puts it at ``plan_t_s`` (vehicle time = plan time)."""
        out: list[c.Command] = []
        for n in vehicles:
            out += self.position(n, 1000.0 + SPEED * plan_t_s, Y[n], plan_t_s)
        return out

    def answer_plans(self, cmds: list[c.Command], feasible: bool = True) -> list[c.Command]:
        out: list[c.Command] = []
        for cmd in cmds:
            if isinstance(cmd, c.Plan):
                step = _step(self.sc, cmd.index) if feasible else None
                out += self.answer_plans(self.ctl.on_plan_ready(cmd.index, step, 0.1, self.now), feasible)
            else:
                out.append(cmd)
        return out

    def upload_all(self, cmds: list[c.Command], fail: tuple[str, ...] = ()) -> list[c.Command]:
        out: list[c.Command] = []
        for cmd in cmds:
            if isinstance(cmd, c.Upload):
                v = self.v[cmd.vehicle]
                ok = cmd.vehicle not in fail
                if ok:
                    v.onboard = list(v.mission)
                v.uploaded_len = len(v.onboard)
                out += self.ctl.on_upload_result(cmd.vehicle, cmd.index, ok, self.now)
            else:
                out.append(cmd)
        return out

    def start_flying(self) -> None:
        self.fly_to(0.0)
        cmds = self.upload_all(self.answer_plans(self.ctl.start(self.now)))
        assert any(isinstance(x, c.Start) for x in cmds)
        self.ctl.on_started(self.now, self.now)
        assert self.ctl.phase == "flying"

    def timer(self, dt_s: float = 0.05) -> list[c.Command]:
        self.now += dt_s
        return self.ctl.on_timer(self.now)


def _kinds(cmds: list[c.Command]) -> list[str]:
    return [type(x).__name__ for x in cmds if not isinstance(x, c.Emit)]


def _events(h: Harness, kind: str) -> list[str]:
    return [e.message for e in h.record.events if e.kind == kind]


# ------------------------------------------------------------------------------ reports
def test_ignores_position_before_fix() -> None:
    h = Harness()
    h.position("leader", 2000.0, 10000.0, 1.0, fix=1)
    h.position("leader", 2057.0, 10000.0, 2.0, fix=2)
    assert h.v["leader"].track.t_s == []
    h.position("leader", 2114.0, 10000.0, 3.0, fix=3)
    assert h.v["leader"].track.t_s == [pytest.approx(3.0)]
    assert h.ctl.sim_time_s() == pytest.approx(3.0)


def test_accepted_positions_remove_belief_mass_under_the_flown_track() -> None:
    h = Harness()
    before = h.ctl.belief_from_reports().mass
    for k in range(20):
        h.position("leader", 6500.0 + SPEED * k, 7500.0, float(k))  # through the prior's peak
    assert h.ctl.belief_from_reports().mass < before


# ------------------------------------------------------------------------------ start-up
def test_plans_segment_zero_then_the_lookahead_before_uploading_anything() -> None:
    h = Harness()
    first = h.ctl.start(0.0)
    assert _kinds(first) == ["Plan"] and first[-1].index == 0  # type: ignore[union-attr]
    cmds = h.answer_plans(first)
    # 300 s of look-ahead at 60 s per segment: segments 0..4, then one upload per vehicle
    assert len(h.record.segments) == 5
    assert sorted(x.vehicle for x in cmds if isinstance(x, c.Upload)) == sorted(VEHICLES)
    assert all(x.index == 4 for x in cmds if isinstance(x, c.Upload))
    assert h.ctl.phase == "uploading"


def test_no_feasible_first_segment_ends_the_run_without_commanding_a_vehicle() -> None:
    h = Harness()
    cmds = h.answer_plans(h.ctl.start(0.0), feasible=False)
    assert _kinds(cmds) == ["Done"]
    assert h.record.end_reason == "no feasible first segment"


def test_first_upload_that_reaches_no_vehicle_fails_the_run() -> None:
    h = Harness()
    cmds = h.upload_all(h.answer_plans(h.ctl.start(0.0)), fail=("follower_2",))
    fails = [x for x in cmds if isinstance(x, c.Fail)]
    assert len(fails) == 1 and isinstance(fails[0].error, RunError)
    assert "could not be uploaded to every vehicle" in str(fails[0].error)


def test_search_clock_starts_with_the_leaders_time_when_all_are_in_auto() -> None:
    h = Harness()
    h.fly_to(0.0)
    h.position("leader", 1000.0, Y["leader"], 7.0)
    cmds = h.upload_all(h.answer_plans(h.ctl.start(0.0)))
    assert _kinds(cmds) == ["Start"]
    h.ctl.on_started(42.0, 1.0)
    assert h.record.search_start_s == pytest.approx(7.0) and h.record.search_start_rx_s == 42.0
    assert "all vehicles armed and in AUTO" in _events(h, "state")


# ------------------------------------------------------------------------------ flying
def test_plans_next_segment_when_lookahead_below_threshold() -> None:
    h = Harness()
    h.start_flying()
    assert "Plan" not in _kinds(h.timer())  # 300 s ahead: enough
    h.fly_to(30.0)  # 270 s ahead: less than lookahead_s
    cmds = h.timer()
    plans = [x for x in cmds if isinstance(x, c.Plan)]
    assert len(plans) == 1 and plans[0].index == 5
    assert plans[0].state.t_s == pytest.approx(5 * SEG_S)


def test_one_plan_and_upload_at_a_time() -> None:
    h = Harness()
    h.start_flying()
    h.fly_to(30.0)
    plan = [x for x in h.timer() if isinstance(x, c.Plan)][0]
    assert "Plan" not in _kinds(h.timer()) and "Plan" not in _kinds(h.timer())
    uploads = h.ctl.on_plan_ready(plan.index, _step(h.sc, plan.index), 0.2, h.now)
    assert _kinds(uploads).count("Upload") == 3
    assert "Plan" not in _kinds(h.timer())  # uploads still under way
    h.upload_all(uploads)
    assert len(h.ctl.sizer.cycle_s) == 1


def test_failed_upload_is_retried_with_next_segment() -> None:
    h = Harness()
    h.start_flying()
    h.fly_to(30.0)
    cmds = h.upload_all(h.answer_plans(h.timer()), fail=("follower_1",))
    f1 = h.v["follower_1"]
    assert len(f1.onboard) < len(f1.mission)  # segment 5 did not reach it
    h.fly_to(90.0)
    cmds = h.answer_plans(h.timer())
    up = [x for x in cmds if isinstance(x, c.Upload) and x.vehicle == "follower_1"]
    assert up and up[0].index == 6  # the next segment's upload carries the whole mission again
    h.upload_all(cmds)
    assert f1.onboard == f1.mission and f1.segment_first_seq.keys() >= {5, 6}


def test_holds_when_lookahead_runs_dry_then_rejoins() -> None:
    h = Harness()
    h.start_flying()
    f2 = h.v["follower_2"]
    h.fly_to(305.0, ("follower_2",))  # follower 2 ahead of everyone, past its last planned point
    h.ctl.on_mission_current("follower_2", f2.uploaded_len - 1, h.now)  # at its final loiter
    assert f2.loitered_early and _events(h, "loiter")
    h.fly_to(30.0, ("leader", "follower_1"))
    cmds = h.upload_all(h.answer_plans(h.timer()))
    rejoin = [x for x in cmds if isinstance(x, c.SetCurrent)]
    assert [x.vehicle for x in rejoin] == ["follower_2"]
    assert rejoin[0].seq > f2.segment_first_seq[5]  # ahead along the new segment, never back
    assert h.ctl.uploads_busy == {"follower_2"}  # the cycle ends with the rejoin, not before
    h.fly_to(35.0, ("leader", "follower_1"))
    assert "Plan" not in _kinds(h.timer())
    h.ctl.on_set_current_result("follower_2", rejoin[0].seq, "ACCEPTED", h.now)
    assert not h.ctl.uploads_busy and any("rejoins its plan" in m for m in _events(h, "state"))


def test_reaching_the_final_loiter_on_the_last_segment_is_no_hold() -> None:
    h = Harness(_scenario(mode="segments", segments=5))
    h.start_flying()
    h.fly_to(30.0)
    h.timer()  # no more segments to plan: the missions on board are complete
    f1 = h.v["follower_1"]
    h.ctl.on_mission_current("follower_1", f1.uploaded_len - 1, h.now)
    assert not f1.loitered_early


def test_last_segment_flown_ends_the_run_with_the_segment_count() -> None:
    h = Harness(_scenario(mode="segments", segments=5))
    h.start_flying()
    for t in (60.0, 120.0, 180.0, 240.0):
        h.fly_to(t)
        assert "Done" not in _kinds(h.timer())
    h.fly_to(299.5)
    cmds = h.timer()
    assert _kinds(cmds)[-2:] == ["SetMode", "Done"]
    assert h.record.end_reason == "5 segments flown" and not h.record.found


def test_time_cap_ends_run() -> None:
    h = Harness(_scenario(time_cap_s=200.0))
    h.start_flying()
    h.fly_to(100.0)
    assert "Done" not in _kinds(h.timer())
    h.position("leader", 1000.0 + SPEED * 150.0, Y["leader"], 201.0)  # a leader behind its plan: vehicle time counts
    cmds = h.timer()
    assert "Done" in _kinds(cmds)
    assert h.record.end_reason.startswith("time cap reached")
    mode = [x for x in cmds if isinstance(x, c.SetMode)]
    assert mode[0].mode == "LOITER"


def test_loiters_all_on_detection() -> None:
    h = Harness()
    h.start_flying()
    h.fly_to(40.0)
    plan = [x for x in h.timer() if isinstance(x, c.Plan)][0]
    from gcs.protocol.detection import DetectionReport

    lat, lon = FRAME.to_wgs84(3000.0, 10000.0)
    cmds = h.ctl.on_detection("follower_1", DetectionReport(2, 41000, float(lat), float(lon)), h.now, h.now)
    cmds = [x for x in cmds if not isinstance(x, c.Emit)]
    assert _kinds(cmds) == ["SetMode", "Done"] and cmds[-2].mode == "LOITER"  # type: ignore[union-attr]
    assert h.record.found and h.record.end_reason == "target detected"
    assert h.record.detection is not None and h.record.detection["vehicle"] == "follower_1"
    assert h.ctl.on_plan_ready(plan.index, _step(h.sc, plan.index), 0.1, h.now) == []  # dropped


def test_abort_sends_every_vehicle_home() -> None:
    h = Harness()
    with pytest.raises(RunError, match="has not started"):
        h.ctl.on_abort(0.0)
    h.start_flying()
    cmds = h.ctl.on_abort(h.now)
    assert [(x.mode, x.reason) for x in cmds if isinstance(x, c.SetMode)] == [("RTL", "aborted by the operator")]
    assert _kinds(cmds)[-1] == "Done"


def test_pause_loiters_and_plans_nothing_until_resume() -> None:
    h = Harness()
    h.start_flying()
    assert [x.mode for x in h.ctl.on_pause(h.now) if isinstance(x, c.SetMode)] == ["LOITER"]
    with pytest.raises(RunError, match="not flying"):
        h.ctl.on_pause(h.now)
    h.fly_to(30.0)
    assert "Plan" not in _kinds(h.timer())
    assert [x.mode for x in h.ctl.on_resume(h.now) if isinstance(x, c.SetMode)] == ["AUTO"]
    assert "Plan" in _kinds(h.timer())


def test_lost_link_is_timed_and_a_regained_one_gets_its_mission_and_rates_again() -> None:
    h = Harness()
    h.start_flying()
    h.ctl.on_link("follower_1", False, 10.0, 5.0)
    h.now = 50.0
    cmds = h.ctl.on_link("follower_1", True, 50.0)
    f1 = h.v["follower_1"]
    assert f1.link_lost_max_s == pytest.approx(40.0) and f1.needs_resync
    assert [x.why for x in cmds if isinstance(x, c.RequestRates)] == ["link regained"]
    h.fly_to(30.0)
    h.upload_all(h.answer_plans(h.timer()))
    assert not f1.needs_resync and any("re-sent after the link came back" in m for m in _events(h, "state"))


def test_lag_law_speeds_up_a_lagging_follower_and_not_one_without_link() -> None:
    h = Harness(formation_law="lag")
    h.start_flying()
    h.fly_to(40.0, ("leader",))
    h.fly_to(30.0, ("follower_1", "follower_2"))  # both 10 s behind their slots
    h.ctl.on_link("follower_2", False, h.now, 5.0)
    speeds = [x for x in h.timer(0.2) if isinstance(x, c.ChangeSpeed)]
    assert [x.vehicle for x in speeds] == ["follower_1"]
    assert speeds[0].airspeed_m_s > SPEED


def test_deadline_is_the_next_formation_step_or_the_poll_period() -> None:
    h = Harness(formation_period_s=0.1, poll_s=0.5)
    h.start_flying()
    assert h.ctl.next_deadline() == pytest.approx(h.now + 0.1)
    h2 = Harness(formation_period_s=1.0, poll_s=0.05)
    h2.start_flying()
    assert h2.ctl.next_deadline() == pytest.approx(h2.now + 0.05)


def test_a_one_step_segment_appends_no_waypoint_but_moves_the_loiter() -> None:
    h = Harness()
    h.ctl.append(_step(h.sc, 0))
    before = {v.name: list(v.mission) for v in h.vehicles}
    short = _step(h.sc, 1)
    seg = replace(short.segment, trajectories={k: t[:2] for k, t in short.segment.trajectories.items()})
    h.ctl.append(replace(short, segment=seg))
    for v in h.vehicles:
        assert len(v.mission) == len(before[v.name]) and v.mission[:-1] == before[v.name][:-1]


def test_slot_law_commands_a_lagging_follower_faster_and_reports_its_figures_at_the_end() -> None:
    h = Harness()  # the default law
    h.start_flying()
    h.fly_to(40.0, ("leader",))
    cmds = h.fly_to(30.0, ("follower_1", "follower_2"))  # the slot law answers each follower report
    speeds = {x.vehicle: x.airspeed_m_s for x in cmds + h.timer(0.2) if isinstance(x, c.ChangeSpeed)}
    assert set(speeds) == {"follower_1", "follower_2"} and min(speeds.values()) > SPEED
    h.ctl.on_abort(h.now)
    fk = h.record.formation_keeping
    assert fk["law"] == "slot" and fk["followers"]["follower_1"]["speed_commands"] == 1
    assert h.ctl.formation.schedules["follower_1"].tau == h.opts.speed_time_constant_s == 6.0


def test_slot_law_schedules_for_the_speed_lag_it_is_told() -> None:
    h = Harness(speed_time_constant_s=1.0)
    assert {s.tau for s in h.ctl.formation.schedules.values()} == {1.0}


def test_controller_and_its_collaborators_import_no_io() -> None:
    """No sockets, clock, asyncio, processes or links in the controller's modules (AST, not a runtime probe)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "gcs" / "search"
    pure = ["controller", "commands", "flight", "intake", "appending", "lookahead", "formation_loop",
            "formation_keeping", "records", "tracks", "verdict", "stall"]
    banned = ("asyncio", "socket", "time", "multiprocessing", "concurrent", "threading", "subprocess",
              "gcs.link.connection", "gcs.search.clock", "gcs.search.runner", "gcs.mission.transfer",
              "gcs.mission.fleet_upload", "gcs.search.uploads", "gcs.search.worker")
    for name in pure:
        tree = ast.parse((root / f"{name}.py").read_text())
        for node in ast.walk(tree):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import)
                    else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for m in mods:
                if isinstance(node, ast.ImportFrom) and _under_type_checking(tree, node):
                    continue
                assert not any(m == b or m.startswith(b + ".") for b in banned), f"{name}.py imports {m}"


def _under_type_checking(tree: Any, node: Any) -> bool:
    import ast

    for n in ast.walk(tree):
        if isinstance(n, ast.If) and isinstance(n.test, ast.Name) and n.test.id == "TYPE_CHECKING":
            if any(node is x for x in ast.walk(n)):
                return True
    return False


def test_a_timer_a_hair_before_the_deadline_counts_so_the_deadline_moves_on() -> None:
    """An event loop fires timers up to its clock resolution early; the deadline must still move ahead."""
    h = Harness(formation_period_s=0.1, poll_s=0.5)
    h.start_flying()
    for _ in range(50):
        deadline = h.ctl.next_deadline()
        h.now = deadline - 1e-12  # fired one tick early
        h.ctl.on_timer(h.now)
        assert h.ctl.next_deadline() > h.now + 0.05
