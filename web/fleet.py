"""Where the vehicles come from: an in-process simulated fleet (``--sitl 3``) or given URLs (``--vehicles``).

A fleet provider hands the run service the three vehicle URLs (leader,
follower 1, follower 2).  Its coroutines run on the engine loop
(:mod:`web.engine`).

* :class:`SitlFleetProvider` starts :class:`sitl_stub.server.SitlFleet` on free
  loopback ports with the scenario's start formation (airborne, followers in
  their slots) and hidden target, like ``mts-gcs demo``; ``fresh=True`` (every
  run start) replaces the fleet by a new one at the start.  Runs against it get
  the demo's loopback timings (:func:`gcs.search.demo.sim_run_options`) and, with a
  :class:`LinkCut`, one vehicle's link is cut once like ``demo --cut-vehicle``.
* :class:`UrlFleet` returns fixed URLs (real autopilots, ArduPilot SITL or
  ``mts-gcs sitl``); the scenario does not move them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol

from gcs.geo.local_frame import GeoOrigin
from gcs.geo.origin import origin_of, resolve_origin
from gcs.link.signing import RADIO_IDS, SigningConfig
from gcs.link.url import LinkUrl
from gcs.search.demo import (
    DEFAULT_ORIGIN,
    SIM_AUTOPILOT_TRANSFER,
    airframe_for,
    cut_link_after_auto,
    fleet_starts,
    sim_run_options,
    stub_behaviour,
)
from gcs.search.runner import RunOptions, SearchRun
from planner.scenario import Scenario
from planner.search import VEHICLES
from sitl_stub.server import SitlFleet, SitlOptions

N_VEHICLES = 3

Emit = Callable[[str, str, str | None], None]
"""``emit(kind, message, vehicle)``: how a fleet reports an event to the run service's event log."""


@dataclass(frozen=True)
class LinkCut:
    """Cut one simulated vehicle's link once, ``at_wall_s`` after the run flies, for ``duration_s`` (wall).

    ``vehicle`` is the index in :data:`planner.search.VEHICLES` (0 leader, 1 and 2 the followers),
    as ``mts-gcs demo --cut-vehicle``.

    Examples
    --------
    >>> LinkCut(1).duration_s
    5.0
    >>> LinkCut(3)
    Traceback (most recent call last):
    ...
    ValueError: cut_vehicle: expected 0, 1 or 2 (leader, follower 1, follower 2), got 3
    """

    vehicle: int
    at_wall_s: float = 3.0
    duration_s: float = 5.0

    def __post_init__(self) -> None:
        if self.vehicle not in range(N_VEHICLES):
            raise ValueError(f"cut_vehicle: expected 0, 1 or 2 (leader, follower 1, follower 2), got {self.vehicle!r}")
        for name in ("at_wall_s", "duration_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0 and (v > 0 or name == "at_wall_s")):
                raise ValueError(f"cut_{name}: expected a finite number of seconds "
                                 f"{'>= 0' if name == 'at_wall_s' else '> 0'}, got {v!r}")


class FleetProvider(Protocol):
    """What the run service needs from a fleet."""

    kind: str
    signing: SigningConfig | None  # the links sign with this key and drop unsigned frames (serve --signing-key)

    def origin_for(self, scenario: Scenario | None) -> GeoOrigin:
        """Where ``scenario``'s local frame is on Earth (raises ``ValueError``, one line, when unknown)."""
        ...

    async def prepare(self, scenario: Scenario | None, fresh: bool) -> list[str]:
        """Vehicle URLs for ``scenario`` (``fresh``: new vehicles at the start, when the fleet can)."""
        ...

    async def close(self) -> None:
        """Stop whatever :meth:`prepare` started."""
        ...

    def describe(self) -> dict[str, Any]:
        """JSON-ready description for ``GET /config``."""
        ...

    def run_options(self, options: RunOptions) -> RunOptions:
        """The closed-loop run's options against this fleet (``options`` as the operator chose them)."""
        ...

    async def during_run(self, run: SearchRun, emit: Emit) -> None:
        """Runs next to ``run`` on the engine loop, cancelled when it ends (simulated faults)."""
        ...


class SitlFleetProvider:
    """Three simulated ArduPlanes in this process, started per scenario (see module docstring).

    Parameters
    ----------
    speedup : float
        Simulated seconds per wall second (> 0).
    seed : int
        Seed of the simulated links' randomness.
    loss : float
        Packet loss per direction in [0, 1).
    latency_ms : float
        One-way latency (>= 0).
    rate_hz : float, optional
        Position report rate; default ``max(10, 1.2 * speedup)`` as ``mts-gcs demo``.
    cut : LinkCut, optional
        Cut one vehicle's link once, in the first run that flies (``mts-gcs demo --cut-vehicle``).
    stub_profile : str
        What the simulated autopilots behave like (``gcs.search.demo.STUB_PROFILES``): ``"kind"`` (default,
        ``mts-gcs serve --sitl``) or ``"arduplane"`` (``mts-gcs demo``'s default,
        :data:`gcs.search.demo.DEMO_ARDUPLANE`).
    """

    kind = "sitl"
    signing: SigningConfig | None = None  # set by `serve --signing-key`: the simulated vehicles enforce it too

    def __init__(self, speedup: float = 20.0, seed: int = 1, loss: float = 0.0, latency_ms: float = 0.0,
                 rate_hz: float | None = None, cut: LinkCut | None = None, stub_profile: str = "kind") -> None:
        stub_behaviour(stub_profile)  # refuses an unknown name
        if not speedup > 0:
            raise ValueError(f"speedup: expected a positive number, got {speedup!r}")
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"loss: expected a probability in [0, 1), got {loss!r}")
        self.speedup = float(speedup)
        self.seed = seed
        self.loss = loss
        self.latency_ms = latency_ms
        self.rate_hz = rate_hz
        self.cut = cut
        self.stub_profile = stub_profile
        self.cut_done = False
        self.origin = DEFAULT_ORIGIN  # where the simulated fleet flies a scenario without geo.origin
        self.fleet: SitlFleet | None = None
        self.scenario_name: str | None = None
        self.starts = 0

    async def prepare(self, scenario: Scenario | None, fresh: bool) -> list[str]:
        if scenario is None:
            if self.fleet is None:
                raise ValueError("scenario: the simulated fleet starts at a scenario's start; none given")
            return self.urls()
        if self.fleet is not None and not fresh and self.scenario_name == scenario.name:
            return self.urls()
        await self.close()
        targets = ((scenario.target.x_m, scenario.target.y_m),) if scenario.target else ()
        opts = SitlOptions(
            speedup=self.speedup,
            rate_hz=self.rate_hz or max(10.0, 1.2 * self.speedup),
            loss=self.loss,
            latency_s=self.latency_ms / 1000.0,
            targets=targets,
            origin=self.origin_for(scenario),
            seed=self.seed + self.starts,
            starts=fleet_starts(scenario, 120.0),
            params=airframe_for(scenario),
            transfer=SIM_AUTOPILOT_TRANSFER,
            arduplane=stub_behaviour(self.stub_profile),
            signing=replace(self.signing, allow_unsigned=RADIO_IDS) if self.signing else None,
        )
        fleet = SitlFleet(N_VEHICLES, base_port=0, options=opts)
        await fleet.start()
        self.fleet, self.scenario_name = fleet, scenario.name
        self.starts += 1
        return self.urls()

    def origin_for(self, scenario: Scenario | None) -> GeoOrigin:
        """The scenario's ``geo.origin``; simulated aircraft can fly anywhere, so else ArduPilot SITL's CMAC."""
        return (origin_of(scenario) if scenario is not None else None) or self.origin

    def urls(self) -> list[str]:
        assert self.fleet is not None
        return [f"udp:127.0.0.1:{p}" for p in self.fleet.ports]

    async def close(self) -> None:
        fleet, self.fleet, self.scenario_name = self.fleet, None, None
        if fleet is not None:
            await fleet.stop()

    def describe(self) -> dict[str, Any]:
        cut = self.cut
        return {"kind": self.kind, "vehicles": N_VEHICLES, "speedup": self.speedup, "loss": self.loss,
                "scenario": self.scenario_name, "stub_profile": self.stub_profile,
                "link_cut": None if cut is None else {"vehicle": VEHICLES[cut.vehicle], "at_wall_s": cut.at_wall_s,
                                                      "duration_s": cut.duration_s, "done": self.cut_done}}

    def run_options(self, options: RunOptions) -> RunOptions:
        return sim_run_options(options, self.speedup)

    async def during_run(self, run: SearchRun, emit: Emit) -> None:
        cut, fleet = self.cut, self.fleet
        if cut is None or self.cut_done or fleet is None:
            return
        if not await cut_link_after_auto(run, fleet, cut.vehicle, cut.at_wall_s, cut.duration_s):
            return
        self.cut_done = True
        name = VEHICLES[cut.vehicle]
        emit("link_cut", f"{name}: link cut for {cut.duration_s:g} s (simulated radio blackout)", name)


class UrlFleet:
    """Vehicles that already exist at ``urls`` (leader, follower 1, follower 2).

    Raises
    ------
    ValueError
        Unless exactly three valid link URLs are given (message names ``vehicles``).

    Examples
    --------
    >>> UrlFleet(["udp:127.0.0.1:14550", "udp:127.0.0.1:14551", "udp:127.0.0.1:14552"]).describe()["kind"]
    'vehicles'
    >>> UrlFleet(["udp:127.0.0.1:14550"])
    Traceback (most recent call last):
    ...
    ValueError: vehicles: expected 3 URLs (leader, follower 1, follower 2), got 1
    """

    kind = "vehicles"
    signing: SigningConfig | None = None  # set by `serve --signing-key`

    def __init__(self, urls: Sequence[str], origin: GeoOrigin | None = None) -> None:
        urls = [u.strip() for u in urls if u.strip()]
        if len(urls) != N_VEHICLES:
            raise ValueError(f"vehicles: expected {N_VEHICLES} URLs (leader, follower 1, follower 2), got {len(urls)}")
        for u in urls:
            try:
                LinkUrl.parse(u)
            except ValueError as exc:
                raise ValueError(f"vehicles: {exc}") from None
        self._urls = list(urls)
        self.origin = origin  # ``serve --origin``: used when a scenario has no geo.origin, checked when it has

    def origin_for(self, scenario: Scenario | None) -> GeoOrigin:
        """The scenario's ``geo.origin`` and/or ``--origin`` (they must agree); neither is refused."""
        where = f"scenario {scenario.name!r}" if scenario is not None else "the panel (no scenario yet)"
        return resolve_origin(origin_of(scenario) if scenario is not None else None, self.origin, where)

    async def prepare(self, scenario: Scenario | None, fresh: bool) -> list[str]:
        return list(self._urls)

    async def close(self) -> None:
        return None

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "vehicles": N_VEHICLES, "urls": list(self._urls)}

    def run_options(self, options: RunOptions) -> RunOptions:
        return options

    async def during_run(self, run: SearchRun, emit: Emit) -> None:
        return None
