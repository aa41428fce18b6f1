"""Closed-loop minimum-time search against real (or simulated) vehicles: the asyncio driver.

:class:`SearchRun` owns what has I/O - the three MAVLink links (leader, follower 1, follower 2),
the planning worker process (:mod:`gcs.search.worker`) and the running loop's clock
(:func:`gcs.search.clock.loop_time`) - and nothing else: every decision is taken by
:class:`gcs.search.controller.SearchController` (its module header states the rules: look-ahead,
appending, holding and rejoin, segment switching, end of the run, pause/abort, formation keeping).
The driver

1. waits for each vehicle's heartbeat and refuses anything that is not a fixed-wing ArduPilot
   (``RunError`` naming the vehicle and what was seen), asks for the telemetry rates and warms
   the worker up;
2. feeds the controller what the links report (positions, fix, clocks, ``MISSION_CURRENT``,
   ``WIND``/``VFR_HUD``, detections, link lost/regained) and the outcome of each command;
3. performs the controller's commands: plan in the worker, upload within each vehicle's capacity
   (:mod:`gcs.search.uploads`: appended, or re-based as a rolling window), ``MISSION_SET_CURRENT``,
   modes, arming, ``DO_CHANGE_SPEED``, events to the listener;
4. wakes the controller at its deadline (``on_timer``).

On Ctrl-C / cancellation the vehicles are told to loiter (``found = false``).  ``record.verdict``
(:mod:`gcs.search.verdict`) says ``degraded`` if a vehicle held, kept failing uploads or lost its
link too long.  Everything a run leaves is written by :mod:`gcs.study.run_outputs`.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import math
import multiprocessing
import time
from collections.abc import Callable, Coroutine, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.geo.local_frame import LocalFrame
from gcs.link.connection import LinkError, MavLink
from gcs.link.state import LinkState
from gcs.link.telemetry import DEFAULT_RATES_HZ, PositionFilter, VehicleTelemetry
from gcs.mission.transfer import set_current
from gcs.protocol.detection import DetectionDecoder
from gcs.search import commands as c
from gcs.search.clock import loop_time
from gcs.search.controller import SearchController
from gcs.search.fleet_modes import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_FIXED_WING, FleetModes
from gcs.search.intake import PositionMsg, ReportIntake
from gcs.search.panel import snapshot, vehicle_states
from gcs.search.records import RunError, RunEvent, RunOptions, RunRecord, VehicleRuntime, VehicleState
from gcs.search.tracks import PlanProgress, VehicleTrack, densify, reach_ground_speed_m_s
from gcs.search.uploads import WindowedUploads
from gcs.search.verdict import VehicleHealth, run_verdict
from gcs.search.worker import _WORKER, _pattern_step, _worker_init, _worker_plan, _worker_warmup
from planner.belief import BeliefGrid
from planner.problem import FleetState, MissionContext
from planner.scenario import Scenario
from planner.search import VEHICLES, SegmentPlan, SegmentStep

FloatArray = NDArray[np.float64]

__all__ = ["MAV_AUTOPILOT_ARDUPILOTMEGA", "MAV_TYPE_FIXED_WING", "PlanProgress", "RunError",
           "RunEvent", "RunOptions", "RunRecord", "SearchRun", "VehicleRuntime",
           "VehicleState", "VehicleTrack", "densify"]
_REEXPORTED = (_WORKER, _pattern_step, _worker_init, _worker_plan)  # tests and simtime use them from here

CANCELLED_REASON = "cancelled by the operator"
"""``RunRecord.end_reason`` once the run saw its cancellation (Ctrl-C, the panel): it winds down, loiter + record."""


def _terminate_workers(pool: concurrent.futures.ProcessPoolExecutor) -> None:
    """End ``pool``'s worker processes now (they ignore SIGINT; a plan may run for seconds)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            proc.terminate()


class SearchRun(WindowedUploads, FleetModes):
    """One closed-loop search (see the module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        links: Sequence[MavLink],
        frame: LocalFrame,
        options: RunOptions | None = None,
        on_event: Callable[[RunEvent], None] | None = None,
    ) -> None:
        if len(links) != 3:
            raise ValueError(f"links: expected 3 (leader, follower_1, follower_2), got {len(links)}")
        self.scenario = scenario
        self.frame = frame
        opts = options or RunOptions()
        if opts.mission.loiter_radius_m is None:
            # hold on the tightest circle the aircraft flies (the autopilot's default may be wider)
            opts = replace(opts, mission=replace(opts.mission, loiter_radius_m=scenario.uav.min_turn_radius_m))
        self.opts = opts
        self.on_event = on_event
        self.ctx = MissionContext.from_scenario(scenario)
        self.belief0 = BeliefGrid.from_scenario(scenario)
        self.record = RunRecord(scenario, self.opts)
        self.vehicles = [VehicleRuntime(n, link) for n, link in zip(VEHICLES, links, strict=True)]
        self.by_name = {v.name: v for v in self.vehicles}
        self.record.vehicles = {v.name: v for v in self.vehicles}
        self.record.missions = {v.name: [] for v in self.vehicles}
        max_speed = max(60.0, 3.0 * float(scenario.uav.speed_range_m_s[1]))
        for v in self.vehicles:
            # the frame's method, not the run's: the record is pickled to write the run outputs
            v.telemetry = VehicleTelemetry(PositionFilter(frame.to_local, max_speed_m_s=max_speed))
            v.progress.max_ground_speed_m_s = reach_ground_speed_m_s(scenario)
        self.rates_hz: dict[str, float] = dict(DEFAULT_RATES_HZ)
        self._rate_tasks: set[asyncio.Future[None]] = set()
        self._work: set[asyncio.Future[None]] = set()  # plans, uploads, set-currents, start: dropped at the end
        self._modes: list[asyncio.Future[bool]] = []
        self._decoder = DetectionDecoder()
        self._done = False
        self._failure: BaseException | None = None
        self.upload_progress: dict[str, float] = {n: 0.0 for n in VEHICLES}
        self._t0 = loop_time()
        self.ctl = SearchController(scenario, self.ctx, self.belief0, frame, self.opts, self.record, self.vehicles,
                                    self._t0)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._pool: concurrent.futures.Executor | None = None

    # -------------------------------------------------------------- what the controller keeps
    @property
    def phase(self) -> str:
        return self.ctl.phase

    @phase.setter
    def phase(self, value: str) -> None:
        self.ctl.phase = value

    @property
    def paused(self) -> bool:
        return self.ctl.phase == "paused"

    @property
    def _stall(self) -> Any:
        return self.ctl._stall

    @property
    def _clock(self) -> Any:
        return self.ctl.sizer.clock

    @property
    def _cycle_wall_s(self) -> Any:
        return self.ctl.sizer.cycle_s

    def plan_time_s(self) -> float:
        return self.ctl.plan_time_s()

    def sim_time_s(self) -> float:
        return self.ctl.sim_time_s()

    def time_cap_passed(self) -> bool:
        return self.ctl.time_cap_passed()

    def vehicle_time_rate(self) -> float:
        return self.ctl.sizer.vehicle_time_rate()

    def lookahead_s(self) -> float:
        return self.ctl.sizer.lookahead_s()

    def belief_from_reports(self) -> BeliefGrid:
        return self.ctl.belief_from_reports()

    def _append_segment(self, seg: SegmentPlan) -> None:
        self.ctl.append_segment_plan(seg)

    def _hold_point(self, v: VehicleState, end: FloatArray, index: int) -> tuple[float, float]:
        x_m, y_m = self._do(self.ctl.hold_xy, v, end, index)
        return float(x_m), float(y_m)

    def rejoin_seq(self, v: VehicleState, from_seq: int) -> int | None:
        return self.ctl.rejoin(v, from_seq)

    # -------------------------------------------------------------- events and commands
    def _do(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Call a controller method that may emit, then perform what it queued."""
        self.ctl.now_s = max(self.ctl.now_s, loop_time())
        out = fn(*args)
        self._execute(self.ctl.take_commands())
        return out

    def _emit(self, kind: str, message: str, vehicle: str | None = None, **data: Any) -> None:
        self.ctl.now_s = max(self.ctl.now_s, loop_time())
        self.ctl._emit(kind, message, vehicle, **data)
        self._execute(self.ctl.take_commands())

    def _execute(self, cmds: list[c.Command]) -> None:
        for cmd in cmds:
            if isinstance(cmd, c.Emit):
                if self.on_event is not None:
                    self.on_event(cmd.event)
            elif isinstance(cmd, c.ChangeSpeed):
                self._change_speed(self.by_name[cmd.vehicle], cmd.airspeed_m_s)
            elif isinstance(cmd, c.RequestRates):
                self.request_rates_soon(self.by_name[cmd.vehicle], cmd.why)
            elif isinstance(cmd, c.Plan):
                self._spawn(self._run_plan(cmd))
            elif isinstance(cmd, c.Upload):
                self._spawn(self._run_upload(cmd))
            elif isinstance(cmd, c.SetCurrent):
                self._spawn(self._run_set_current(cmd))
            elif isinstance(cmd, c.Start):
                self._spawn(self._run_start())
            elif isinstance(cmd, c.SetMode):
                self._modes.append(asyncio.ensure_future(self._all_mode(cmd.mode, cmd.reason)))
            elif isinstance(cmd, c.Fail):
                self._failure = self._failure or cmd.error
            elif isinstance(cmd, c.Done):
                if self.record.search_end_s is not None:
                    self.record.search_end_rx_s = self.vehicles[0].link.now()
                self._done = True

    def _spawn(self, coro: Coroutine[Any, Any, None]) -> None:
        async def guarded() -> None:
            try:
                await coro
            except asyncio.CancelledError:
                raise
            except BaseException as exc:  # noqa: BLE001 - handed to the main loop, raised there
                self._failure = self._failure or exc

        task = asyncio.ensure_future(guarded())
        self._work.add(task)
        task.add_done_callback(self._work.discard)

    def _change_speed(self, v: VehicleRuntime, airspeed_m_s: float) -> None:
        if v.link.target_system is None:
            return
        v.link.send(mavlink2.MAVLink_command_long_message(
            v.link.target_system, v.link.target_component, mavlink2.MAV_CMD_DO_CHANGE_SPEED, 0,
            0.0, airspeed_m_s, -1.0, 0.0, 0.0, 0.0, 0.0))

    async def _run_plan(self, cmd: c.Plan) -> None:
        assert self._loop is not None and self._pool is not None
        step, dt = await self._loop.run_in_executor(
            self._pool, _worker_plan, cmd.state, cmd.belief.values, self.opts.optimizer, self.opts.seed, cmd.index,
            self.scenario.stop.time_cap_s, cmd.goal_m, cmd.handover)
        self._execute(self.ctl.on_plan_ready(cmd.index, step, dt, loop_time()))

    async def _plan(self, loop: asyncio.AbstractEventLoop, pool: concurrent.futures.Executor,
                    state: FleetState, belief: BeliefGrid, k: int) -> SegmentStep | None:
        """Plan segment ``k`` from ``state`` on ``belief`` in the worker, recorded as the controller does."""
        cmd = self._do(self.ctl.request_plan, k, state, belief)
        step, dt = await loop.run_in_executor(pool, _worker_plan, state, belief.values, self.opts.optimizer,
                                              self.opts.seed, k, self.scenario.stop.time_cap_s, cmd.goal_m)
        self.ctl.plan_busy = None
        self._do(self.ctl.record_plan, k, step, dt)
        return step

    async def _run_upload(self, cmd: c.Upload) -> None:
        v = self.by_name[cmd.vehicle]
        fence = self.record.fences.get(v.name) if cmd.with_fence else None
        ok = await self._upload(v, cmd.label, fence)
        v.uploaded_len = len(v.onboard)
        self._execute(self.ctl.on_upload_result(v.name, cmd.index, ok, loop_time()))

    async def _run_set_current(self, cmd: c.SetCurrent) -> None:
        v = self.by_name[cmd.vehicle]
        out = await set_current(v.link, cmd.seq, config=self.opts.transfer)
        self._execute(self.ctl.on_set_current_result(v.name, cmd.seq, out.result.name, loop_time()))

    async def _run_start(self) -> None:
        await self._start_flying()
        self._execute(self.ctl.on_started(self.vehicles[0].link.now(), loop_time()))

    # -------------------------------------------------------------- telemetry
    def _listener(self, v: VehicleRuntime) -> Callable[[Any], None]:
        ctl = self.ctl

        def on_msg(msg: Any) -> None:
            t = msg.get_type()
            if t == "GLOBAL_POSITION_INT":
                rx, unix = self._rx_stamps(v)
                self._execute(ctl.on_position(v.name, PositionMsg.from_mavlink(msg, rx, unix), loop_time()))
            elif t == "GPS_RAW_INT":
                ctl.on_gps_fix(v.name, int(msg.fix_type))
            elif t == "SYSTEM_TIME":
                ctl.on_system_time(v.name, int(msg.time_unix_usec), int(msg.time_boot_ms))
            elif t == "MISSION_CURRENT":
                self._execute(ctl.on_mission_current(v.name, int(msg.seq), loop_time()))
            elif t in ("WIND", "VFR_HUD"):
                ctl.on_air(v.name, msg)
            elif t in ("STATUSTEXT", "NAMED_VALUE_INT"):
                report = self._decoder.feed(msg)
                if report is not None:
                    rx, _ = self._rx_stamps(v)
                    self._execute(ctl.on_detection(v.name, report, rx, loop_time()))

        return on_msg

    @staticmethod
    def _telemetry(v: VehicleState) -> VehicleTelemetry:
        return ReportIntake.telemetry(v)

    @staticmethod
    def _rx_stamps(v: VehicleRuntime) -> tuple[float, float]:
        """The link's receive stamps of the message being delivered (GCS clock, tlog wall)."""
        rx = float(getattr(v.link, "last_rx_s", math.nan))
        unix = float(getattr(v.link, "last_rx_unix_s", math.nan))
        if not math.isfinite(rx):  # fed without a link (tests, replays)
            rx, unix = loop_time(), time.time()
        return rx, unix

    def request_rates_soon(self, v: VehicleRuntime, why: str) -> None:
        """Ask ``v`` for :attr:`rates_hz` in the background (start, link regained, reboot)."""
        try:
            task = asyncio.ensure_future(self._request_rates(v, why))
        except RuntimeError:  # no running loop (unit tests feeding messages by hand)
            return
        self._rate_tasks.add(task)
        task.add_done_callback(self._rate_tasks.discard)

    async def _request_rates(self, v: VehicleRuntime, why: str) -> None:
        tel = self._telemetry(v)
        try:
            res = await v.link.request_message_rates(self.rates_hz)
        except (LinkError, ValueError, OSError) as exc:
            self._emit("error", f"{v.name}: cannot ask for telemetry rates ({why}): {exc}", v.name)
            return
        tel.requests += 1
        tel.requested_hz = dict(res.requested_hz)
        tel.request_results = dict(res.results)
        tel.fallback_streams = dict(res.fallback_streams)
        tel.requested_at_rx_s = v.link.now()
        tel.rate_reported = False
        self._emit("telemetry", f"{v.name}: rates asked ({why}): {res.summary()}", v.name,
                   accepted=res.all_accepted)

    def _state_listener(self, v: VehicleRuntime) -> Callable[[LinkState, LinkState], None]:
        def on_state(old: LinkState, new: LinkState) -> None:
            if new == LinkState.LOST:
                self._execute(self.ctl.on_link(v.name, False, loop_time(), v.link.lost_after_s))
            elif new == LinkState.UP and old == LinkState.LOST:
                self._execute(self.ctl.on_link(v.name, True, loop_time()))

        return on_state

    # -------------------------------------------------------------- operator commands
    async def _modes_now(self, cmds: list[c.Command]) -> bool:
        self._execute([x for x in cmds if not isinstance(x, c.SetMode)])
        results = [await self._all_mode(x.mode, x.reason) for x in cmds if isinstance(x, c.SetMode)]
        return all(results)

    async def pause(self) -> bool:
        """Loiter every vehicle; no new segment is planned or uploaded until :meth:`resume`."""
        return await self._modes_now(self.ctl.on_pause(loop_time()))

    async def resume(self) -> bool:
        """Back to AUTO: the vehicles continue their missions where they left them."""
        return await self._modes_now(self.ctl.on_resume(loop_time()))

    async def abort(self) -> None:
        """End the run: every vehicle is told to RTL."""
        self._execute(self.ctl.on_abort(loop_time()))

    # -------------------------------------------------------------- main
    async def run(self) -> RunRecord:
        """Fly the search; always returns the record (``found`` tells the outcome)."""
        loop = asyncio.get_running_loop()
        self._loop = loop
        self._t0 = loop_time()
        self.ctl.t0_s = self.ctl.now_s = self._t0
        unsubs = []
        for v in self.vehicles:
            unsubs.append(v.link.add_listener(self._listener(v)))
            unsubs.append(v.link.add_state_listener(self._state_listener(v)))
        pool = concurrent.futures.ProcessPoolExecutor(
            1, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init,
            initargs=(self.scenario.model_dump_json(),),
        )
        self._pool = pool
        try:
            warm = loop.run_in_executor(pool, _worker_warmup)
            self.phase = "connecting"
            await self._wait_vehicles()
            for v in self.vehicles:
                self.request_rates_soon(v, "start")
            await warm
            await self._drive()
        except asyncio.CancelledError:
            self.record.end_reason = CANCELLED_REASON
            self._drop_work()
            _terminate_workers(pool)  # a plan in flight is not waited for (Ctrl-C exits at once)
            await asyncio.shield(self._all_loiter("run cancelled"))
            raise
        finally:
            for u in unsubs:
                u()
            self._drop_work()
            pool.shutdown(wait=False, cancel_futures=True)
            for task in list(self._rate_tasks):
                task.cancel()
            self.record.wall_time_s = loop_time() - self._t0
            if self.record.formation_keeping:  # the vehicles flew: the keeping law's final figures
                self.record.formation_keeping = self.ctl.formation.summary()
            self._set_verdict()
            self.phase = "done"
        return self.record

    async def _drive(self) -> None:
        """Feed the controller its timer until it says ``Done``; perform its commands as they come."""
        self._execute(self.ctl.start(loop_time()))
        while not self._done and self._failure is None:
            await asyncio.sleep(max(self.ctl.next_deadline() - loop_time(), 0.0))
            if self._done or self._failure is not None:
                break
            self._execute(self.ctl.on_timer(loop_time()))
        if self._failure is not None:
            raise self._failure
        self._drop_work()
        for m in self._modes:
            with contextlib.suppress(Exception):
                await m

    def _drop_work(self) -> None:
        for task in list(self._work):
            task.cancel()

    def _set_verdict(self) -> None:
        """``record.verdict``: found / completed / degraded ... (:func:`gcs.search.verdict.run_verdict`)."""
        self.ctl.now_s = max(self.ctl.now_s, loop_time())
        for v in self.vehicles:
            self.ctl.close_link_loss(v)
        health = [VehicleHealth(v.name, v.loitered_early, v.max_consecutive_upload_failures, v.link_lost_max_s)
                  for v in self.vehicles]
        self.record.verdict, self.record.verdict_reasons = run_verdict(
            found=self.record.found, end_reason=self.record.end_reason, has_target=self.scenario.target is not None,
            vehicles=health, upload_failure_limit=self.opts.upload_failure_limit,
            link_loss_limit_s=self.opts.link_loss_limit_s)
        if self.record.verdict_reasons:
            self._emit("error", "run degraded: " + "; ".join(self.record.verdict_reasons))

    # -------------------------------------------------------------- state for the panel / API
    def vehicle_states(self) -> list[dict[str, Any]]:
        """Link, mode, armed, position, heading, speed, mission progress and heartbeat age per vehicle."""
        return vehicle_states(self)

    def snapshot(self, track_every: int = 5) -> dict[str, Any]:
        """JSON-ready state of the run (vehicles, segments, tracks, belief, events)."""
        return snapshot(self, track_every)
