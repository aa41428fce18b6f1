"""``mts-gcs demo`` and ``mts-gcs fly``: the closed-loop search with progress on the terminal.

``demo`` starts three simulated ArduPlanes (:mod:`sitl_stub`) in this process,
already airborne in formation at the scenario's start with the hidden target,
connects one :class:`~gcs.link.connection.MavLink` per vehicle (each writing a ``.tlog``),
flies :class:`~gcs.search.runner.SearchRun` and writes the run directory
(:mod:`gcs.study.run_outputs`).  ``fly`` does the same against vehicles that already
exist (``mts-gcs sitl`` or a real autopilot).

The simulated followers get the scenario's follower speed range and a 55 deg
bank limit: with Eq. 16 the outer follower flies up to 1.6 V in turns, which
needs more bank than the leader's 33 deg (see README).

The simulated fleet behaves like ArduPlane by default (``--stub-profile
arduplane``, :data:`DEMO_ARDUPLANE`): normalised downloads with the home as
item 0, the 655-item capacity, 1 Hz streams until the GCS asks for rates and
an own boot clock per vehicle.  Its boot-stage delays (no fix for 9 s, prearm
refusals, boot ``NO_SPACE``) are off: an aircraft airborne at the scenario's
start has long since booted.  ``--stub-profile kind`` keeps the kind stub.

Clocks: by default everything runs on the wall clock (the stub at ``speedup`` simulated
seconds per wall second), as against real vehicles.  :func:`run_demo` with ``sim_time=True``
(``mts-gcs demo --headless --sim-time``, the closed-loop e2e tests) runs the same coroutine on
a :class:`~gcs.search.simtime.SimTimeLoop`: the stub, the links and the runner in lockstep on a
simulated clock (the stub still at ``speedup`` simulated seconds per loop second, so every
timing keeps its meaning), planning taking zero loop time, the ``.tlog`` stamps on that clock.
A run is then the same for a seed at any machine speed or load; ``summary.json`` says which
clock a run used (``"clock": "wall"`` or ``"simulated"``).

This module and :mod:`gcs.cli.main` are the composition roots: the only ``gcs``
modules that may import :mod:`sitl_stub` (or :mod:`web`), and none of
``gcs`` may import them back (``tests/test_import_graph.py``).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import shutil
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

from gcs.cli.errors import connect_error
from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.geo.origin import origin_of, with_origin
from gcs.link.connection import MavLink
from gcs.link.signing import RADIO_IDS, SigningConfig, link_security
from gcs.link.tlog import TlogWriter
from gcs.protocol import TransferConfig
from gcs.search import simtime
from gcs.search.runner import RunError, RunEvent, RunOptions, RunRecord, SearchRun
from gcs.study.provenance import provenance, utc_now
from gcs.study.run_outputs import write_run_outputs
from planner.problem import MissionContext
from planner.scenario import Scenario
from planner.search import VEHICLES, initial_fleet_state
from sitl_stub.arduplane import ArduPlaneBehaviour, arduplane_dynamics
from sitl_stub.dynamics import WindField
from sitl_stub.server import SitlFleet, SitlOptions
from sitl_stub.vehicle import AirframeParams, StartState

DEFAULT_ORIGIN = GeoOrigin(-35.363262, 149.165237, 584.0)

#: ArduPlane's behaviours for a fleet already airborne at the scenario start: booted long ago, so the
#: boot stages (fix delay, prearm refusals, boot NO_SPACE) are over; everything else is ArduPlane's
DEMO_ARDUPLANE = ArduPlaneBehaviour(fix_delay_s=0.0, arm_ready_s=0.0, boot_no_space_s=0.0)
#: ``--stub-profile`` values: what the simulated autopilots behave like
STUB_PROFILES = ("arduplane", "kind")


def stub_behaviour(profile: str) -> ArduPlaneBehaviour | None:
    """``SitlOptions.arduplane`` of a ``--stub-profile`` name (``None``: the kind stub).

    Examples
    --------
    >>> stub_behaviour("arduplane") == DEMO_ARDUPLANE, stub_behaviour("kind")
    (True, None)
    """
    if profile not in STUB_PROFILES:
        raise ValueError(f"stub_profile: expected one of {', '.join(STUB_PROFILES)}, got {profile!r}")
    return DEMO_ARDUPLANE if profile == "arduplane" else None


@dataclass(frozen=True)
class DemoOptions:
    speedup: float = 20.0
    loss: float = 0.0
    latency_ms: float = 0.0
    seed: int = 1
    cut_vehicle: int | None = None  # index of a vehicle whose link is cut once
    cut_at_wall_s: float = 3.0  # wall seconds after the vehicles were switched to AUTO
    cut_duration_s: float = 5.0
    rate_hz: float | None = None
    lookahead_wall_s: float = 8.0  # at least this many wall seconds of flight uploaded ahead (sim_run_options)
    stub_profile: str = "arduplane"  # what the simulated autopilots behave like (STUB_PROFILES)
    origin: GeoOrigin | None = None  # where the simulated fleet flies (None: the scenario's geo.origin, else CMAC)
    wind: WindField = field(default_factory=WindField)  # the simulated air mass (calm by default)
    arduplane_dynamics: bool = False  # ArduPlane SITL's speed (TECS) and roll response, as `sitl --arduplane`
    signing: SigningConfig | None = None  # sign both sides with this key (`--signing-key`, gcs.link.signing)

    def __post_init__(self) -> None:
        stub_behaviour(self.stub_profile)  # refuses an unknown name


class ProgressPrinter:
    """One line per run event, plus a status line per segment (what a person follows)."""

    def __init__(self, run: SearchRun | None = None, stream: TextIO | None = None) -> None:
        self.run = run
        self.stream = stream or sys.stderr

    def status(self) -> str:
        if self.run is None:
            return ""
        parts = []
        for v in self.run.vehicles:
            hb = v.link.heartbeat
            mode = hb.mode_name if hb is not None else "?"
            parts.append(f"{v.name}:{v.link.state.value}/{mode}/seq {v.current_seq}/{len(v.mission)}")
        mass = self.run.belief_from_reports().mass
        return f"t={self.run.sim_time_s():6.0f} s  mass {mass:.3f}  " + "  ".join(parts)

    def __call__(self, ev: RunEvent) -> None:
        line = f"[{ev.wall_s:7.2f} s] {ev.kind:<13} {ev.message}"
        if ev.kind in ("planned", "uploaded") and self.run is not None and ev.kind == "planned":
            line += "\n            " + self.status()
        print(line, file=self.stream, flush=True)


def fleet_starts(scenario: Scenario, altitude_m: float) -> tuple[StartState, ...]:
    """Leader at the scenario start, followers in their slots, all airborne."""
    ctx = MissionContext.from_scenario(scenario)
    st = initial_fleet_state(ctx, scenario)
    lead = StartState(x_m=float(st.leader[0]), y_m=float(st.leader[1]), heading_rad=float(st.leader[2]),
                      airborne=True, altitude_m=altitude_m)
    fol = [StartState(x_m=float(f[0]), y_m=float(f[1]), heading_rad=float(f[2]), airborne=True,
                      altitude_m=altitude_m) for f in st.followers]
    return (lead, *fol)


#: The simulated airframe's airspeed lag (s) without ArduPlane dynamics (``--arduplane-dynamics``: 6 s).
SIM_SPEED_TIME_CONSTANT_S = 1.0


def airframe_for(scenario: Scenario) -> AirframeParams:
    lo, hi = scenario.uav.speed_range_m_s
    return AirframeParams(cruise_speed_m_s=scenario.uav.speed_m_s, min_speed_m_s=lo, max_speed_m_s=hi,
                          max_bank_deg=55.0, sensor_radius_m=scenario.uav.sensor_radius_m,
                          speed_time_constant_s=SIM_SPEED_TIME_CONSTANT_S)


def demo_airframe(scenario: Scenario, demo_options: DemoOptions) -> AirframeParams:
    """The simulated airframe of ``demo``: :func:`airframe_for` in ``demo_options``' wind and dynamics.

    The wind is ``demo_options.wind`` unless that is calm and the scenario has a ``wind`` block,
    which then sets the air mass (``--wind-m-s`` and friends override a scenario's wind).
    """
    wind = demo_options.wind
    if wind.calm and scenario.wind is not None:
        sw = scenario.wind
        wind = WindField(speed_m_s=sw.speed_m_s, from_deg=sw.from_deg, gust_m_s=sw.gust_m_s, seed=wind.seed)
    params = replace(airframe_for(scenario), wind=wind)
    return arduplane_dynamics(params) if demo_options.arduplane_dynamics else params


async def fly(
    scenario: Scenario,
    urls: Sequence[str],
    origin: GeoOrigin,
    run_dir: Path,
    options: RunOptions,
    on_event: Callable[[RunEvent], None] | None = None,
    on_run: Callable[[SearchRun], None] | None = None,
    during: Callable[[SearchRun], Any] | None = None,
    speedup: float | None = None,
    signing: SigningConfig | None = None,
) -> tuple[RunRecord, dict[str, Any]]:
    """Fly the search against existing vehicles at ``urls`` and write the run directory.

    ``speedup`` is recorded in ``summary.json``'s provenance (the simulated fleet's; ``None`` for
    vehicles on their own clock).  On Ctrl-C the record is written without figures (``mts-gcs replay``
    draws them) so that the process exits within a second.

    With ``signing`` every link signs and accepts only signed frames; ``summary.json``'s
    ``link_security`` records per link what was dropped (strangers, unsigned, badly signed).

    On a :class:`~gcs.search.simtime.SimTimeLoop` the ``.tlog`` files are stamped on its
    simulated clock (so a recomputation from them pairs the same instants as the run did) and
    ``summary.json`` gets ``"clock": "simulated"``; otherwise ``"wall"``.
    """
    created = not run_dir.exists()
    try:
        return await _fly(scenario, urls, origin, run_dir, options, on_event, on_run, during, speedup, signing)
    except _NotConnected as exc:  # nothing flew: the run directory this call made is removed again
        if created:
            shutil.rmtree(run_dir, ignore_errors=True)
        raise RunError(str(exc)) from None


class _NotConnected(Exception):
    """A link could not be opened (refused, unresolvable, port in use) or no vehicle answered: nothing flew."""


async def _fly(
    scenario: Scenario,
    urls: Sequence[str],
    origin: GeoOrigin,
    run_dir: Path,
    options: RunOptions,
    on_event: Callable[[RunEvent], None] | None,
    on_run: Callable[[SearchRun], None] | None,
    during: Callable[[SearchRun], Any] | None,
    speedup: float | None,
    signing: SigningConfig | None,
) -> tuple[RunRecord, dict[str, Any]]:
    started_utc = utc_now()
    (run_dir / "tlogs").mkdir(parents=True, exist_ok=True)
    frame = LocalFrame(origin)
    scenario = with_origin(scenario, origin)  # the run directory's scenario.json records where it flew
    loop = asyncio.get_running_loop()
    sim = isinstance(loop, simtime.SimTimeLoop)
    tlogs = [run_dir / "tlogs" / f"{n}.tlog" for n in VEHICLES]
    writers = [TlogWriter(p, clock=loop.unix_time) for p in tlogs] if isinstance(loop, simtime.SimTimeLoop) else []
    # (own writers on the simulated clock; MavLink opens and closes its own on the wall clock otherwise)
    links = [MavLink(u, name=n, tlog=writers[i] if writers else tlogs[i], signing=signing)
             for i, (u, n) in enumerate(zip(urls, VEHICLES, strict=True))]
    async with contextlib.AsyncExitStack() as stack:
        for w in writers:
            stack.callback(w.close)
        for link in links:
            try:
                await stack.enter_async_context(link)
            except OSError as exc:  # nothing flew: no run directory is left behind
                raise _NotConnected(f"--vehicles: {connect_error(link.url, exc)}") from None
        run = SearchRun(scenario, links, frame, options, on_event=on_event)
        if on_run is not None:
            on_run(run)
        extra = asyncio.ensure_future(during(run)) if during is not None else None
        interrupted = nothing_flew = False
        try:
            await run.run()
        except (asyncio.CancelledError, KeyboardInterrupt):
            interrupted = True  # Ctrl-C: the record is written at once, the figures are left to `replay`
            raise
        except RunError as exc:
            # no vehicle answered (no heartbeat, no position, nothing accepted): no record of a run that
            # never started; the caller removes the directory and says why in one line
            nothing_flew = not run.record.uploads and not any(v.track.t_s for v in run.record.vehicles.values())
            if nothing_flew:
                raise _NotConnected(str(exc)) from None
            raise
        finally:
            # also on Ctrl-C / errors: logs flushed, summary written (found = false)
            if extra is not None:
                extra.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await extra
            for link in links:
                if link.tlog is not None:
                    link.tlog.flush()
            if not nothing_flew:
                info = provenance(optimizer=options.optimizer, seed=options.seed,
                                  origin={"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg,
                                          "alt_m": origin.alt_m},
                                  speedup=speedup, vehicles=[str(u) for u in urls], started_utc=started_utc,
                                  ended_utc=utc_now())
                summary = write_run_outputs(run.record, run_dir, figures=not interrupted,
                                            extra={"clock": "simulated" if sim else "wall", "provenance": info,
                                                   "link_security": link_security(links)})
    return run.record, summary


SIM_AUTOPILOT_TRANSFER = TransferConfig(timeout_s=0.3, item_timeout_s=0.05, retries=40)
"""The simulated autopilot's side of the mission protocol: it re-requests lost items after 50 ms (wall);
at speed-up 50 the spec's 250 ms would cost 12 s of simulated flight per lost packet."""


def sim_run_options(options: RunOptions, speedup: float, lookahead_wall_s: float = 8.0,
                    speed_time_constant_s: float = SIM_SPEED_TIME_CONSTANT_S) -> RunOptions:
    """``options`` for flying simulated autopilots on loopback at ``speedup`` (``demo`` and the panel's sim fleet).

    The GCS gives up on a lost packet much sooner than the spec's 1.5 s (a lost final ACK would
    otherwise cost 7.5 s = 6 min of flight at 50x) unless ``options`` has its own transfer timings,
    and at least ``lookahead_wall_s`` (8) wall seconds of flight are kept uploaded ahead: a lossy
    upload can take seconds and a link can be cut for several (the runner's default is 300 s of
    flight, plus three times the recent plan + upload time).  The ``slot`` formation law is told the
    simulated airframe's airspeed lag ``speed_time_constant_s`` (its schedule solved for ArduPlane's
    6 s on the 1 s stub led every speed step by seconds: formation error p95 5.1 % of d_LF against
    1.7 % with the stub's own lag, ``demo --sim-time`` at speed-up 1).

    Examples
    --------
    >>> o = sim_run_options(RunOptions(), 50.0)
    >>> o.lookahead_s, o.transfer.timeout_s
    (400.0, 0.4)
    """
    if options.transfer == TransferConfig():
        options = replace(options, transfer=TransferConfig(timeout_s=0.4, item_timeout_s=0.1, retries=5))
    return replace(options, lookahead_s=max(options.lookahead_s, lookahead_wall_s * speedup),
                   speed_time_constant_s=speed_time_constant_s)


async def cut_link_after_auto(run: SearchRun, fleet: SitlFleet, vehicle: int, at_wall_s: float,
                              duration_s: float) -> bool:
    """Once ``run`` flies, wait ``at_wall_s`` wall seconds, then cut ``vehicle``'s link for ``duration_s`` (wall).

    The simulated radio drops every datagram in and out meanwhile; the run reports ``link_lost``
    after its heartbeat timeout and ``link_regained`` when the cut ends.  Returns right after the cut
    starts (``True``), or ``False`` when the run ended first.
    """
    while run.phase not in ("flying", "paused", "done"):
        await asyncio.sleep(0.05)
    if run.phase != "done":
        await asyncio.sleep(at_wall_s)  # wall seconds after AUTO
    if run.phase == "done":
        return False
    fleet.endpoints[vehicle].cut_link(fleet.now_s(), duration_s)
    return True


async def demo(
    scenario: Scenario,
    run_dir: Path,
    options: RunOptions,
    demo_options: DemoOptions,
    on_event: Callable[[RunEvent], None] | None = None,
    on_run: Callable[[SearchRun], None] | None = None,
) -> tuple[RunRecord, dict[str, Any]]:
    """Start the simulated fleet, fly the search against it, stop everything."""
    targets = ((scenario.target.x_m, scenario.target.y_m),) if scenario.target else ()
    origin = demo_options.origin or origin_of(scenario) or DEFAULT_ORIGIN  # the CLI refuses a missing one
    airframe = demo_airframe(scenario, demo_options)
    sopt = SitlOptions(
        speedup=demo_options.speedup,
        rate_hz=demo_options.rate_hz or max(10.0, 1.2 * demo_options.speedup),
        loss=demo_options.loss,
        latency_s=demo_options.latency_ms / 1000.0,
        targets=targets,
        origin=origin,
        seed=demo_options.seed,
        starts=fleet_starts(scenario, options.mission.altitude_m),
        params=airframe,
        slow_until_auto=True,
        transfer=SIM_AUTOPILOT_TRANSFER,
        arduplane=stub_behaviour(demo_options.stub_profile),
        signing=replace(demo_options.signing, allow_unsigned=RADIO_IDS) if demo_options.signing else None,
    )
    options = sim_run_options(options, demo_options.speedup, demo_options.lookahead_wall_s,
                              airframe.speed_time_constant_s)
    async with SitlFleet(3, base_port=0, options=sopt) as fleet:
        urls = [f"udp:127.0.0.1:{p}" for p in fleet.ports]

        async def cut(run: SearchRun) -> None:
            if demo_options.cut_vehicle is not None:
                await cut_link_after_auto(run, fleet, demo_options.cut_vehicle, demo_options.cut_at_wall_s,
                                          demo_options.cut_duration_s)

        return await fly(scenario, urls, origin, run_dir, options, on_event, on_run, cut, demo_options.speedup,
                         demo_options.signing)


def run_demo(
    scenario: Scenario,
    run_dir: Path,
    options: RunOptions,
    demo_options: DemoOptions,
    *,
    sim_time: bool = False,
    sim_limit_s: float | None = None,
    on_event: Callable[[RunEvent], None] | None = None,
    on_run: Callable[[SearchRun], None] | None = None,
) -> tuple[RunRecord, dict[str, Any]]:
    """Run :func:`demo` to its end on a fresh loop: the wall clock, or simulated time (``sim_time``).

    ``sim_limit_s`` bounds the simulated seconds (a hang guard, :class:`~gcs.search.simtime.SimTimeLimit`).
    """
    coro = demo(scenario, run_dir, options, demo_options, on_event=on_event, on_run=on_run)
    if sim_time:
        return simtime.run(coro, limit_s=sim_limit_s)
    return asyncio.run(coro)


def format_result(summary: dict[str, Any]) -> str:
    det = summary.get("detection")
    form = summary.get("formation_from_telemetry") or {}
    derr = (form.get("distance_error_pct_of_dLF") or {}).get("p95")
    if summary.get("verdict") == "degraded":
        found = ("DEGRADED (" + "; ".join(summary.get("verdict_reasons", [])) + f"; {summary['end_reason']}"
                 + (f"; found by {det['vehicle']}" if summary["found"] and det else "") + ")")
    elif summary["found"] and det:
        # search_time_s: since AUTO, on the GCS's time base; t_s is the detecting vehicle's own boot clock
        # (ArduPlane's, or the stub's ArduPlane profile's, starts whenever that vehicle booted)
        after = det.get("search_time_s")
        found = (f"FOUND by {det['vehicle']} after {after:.0f} s of search" if after is not None
                 else f"FOUND by {det['vehicle']} at t={det['t_s']:.0f} s (its boot clock)")
    elif summary["end_reason"].endswith("segments flown"):
        found = f"completed ({summary['end_reason']}; no hidden target)"
    else:
        found = f"not found ({summary['end_reason']})"
    # on a simulated clock the run's own duration is in simulated (loop) seconds, not wall time
    clock = "simulated run time" if summary.get("clock") == "simulated" else "wall"
    extra = f", formation error p95 {derr:.1f} % of d_LF" if derr is not None and math.isfinite(derr) else ""
    return (f"{summary['scenario']}: {found}; {summary['segments']} segments, flight {summary['flight_time_s']:.0f} s, "
            f"{clock} {summary['wall_time_s']:.1f} s{extra}; incursions "
            f"{sum(summary['obstacle_or_geofence_incursions'].values())}")
