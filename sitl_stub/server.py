"""UDP MAVLink 2 front end of the simulated ArduPlane fleet.

Two layers:

* :class:`VehicleEndpoint` is sans-IO: it owns one :class:`FixedWingSim`,
  one vehicle-role :class:`gcs.protocol.MissionServer`, the MAVLink 2
  framing (a pymavlink ``MAVLink`` object writing to a bytes buffer, no
  ``mavutil`` connection) and two :class:`FaultyLink` queues (inbound and
  outbound).  Feed it datagrams and the time, ask it for the datagrams to
  send and for its next wake-up time.
* :class:`SitlFleet` is the thin asyncio driver: one UDP socket per vehicle
  bound to ``host:base_port + i`` (system id ``i + 1``, component 1) and one
  task that advances every endpoint and sleeps until the next wake-up or
  the next datagram.

Addressing is ``udpin``-like: a vehicle sends to the last address it heard
a valid MAVLink message from, and, when ``gcs_address`` is set, also to that
address from the start (``udpout``-like) and to no one else: datagrams from
another address are then dropped.  Unknown-id and bad-CRC frames never count
as a valid message; with ``signing`` only frames signed with the key do
(:mod:`sitl_stub.link_guard`).

Clocks
------
``now_s`` given to an endpoint is wall-clock seconds since the fleet
started.  The simulated clock is ``now_s * speedup``; physics advances in
fixed 0.05 s steps of simulated time.  Telemetry rates (HEARTBEAT 1 Hz,
SYS_STATUS 1 Hz, MISSION_CURRENT 1 Hz, GLOBAL_POSITION_INT and ATTITUDE at
``rate_hz``) and the mission-protocol timeouts are in wall time, so a GCS
sees normal rates and timeouts at any speed-up; ``time_boot_ms`` carries
the simulated time.  ``arm_ready_s`` and ``boot_no_space_s`` are simulated
seconds since boot.

ArduPlane profile
-----------------
With ``SitlOptions.arduplane`` set (an
:class:`~sitl_stub.arduplane.ArduPlaneBehaviour`, ``mts-gcs sitl --arduplane``)
the endpoint behaves like ArduPlane SITL instead of kindly (rules in
:mod:`sitl_stub.arduplane_link`): HEARTBEAT and every stream run in
*simulated* time, 1 Hz until a rate is requested with
``MAV_CMD_SET_MESSAGE_INTERVAL`` or ``REQUEST_DATA_STREAM`` (``rate_hz`` is
unused); each vehicle stamps ``time_boot_ms`` with its own boot clock
(offset + simulated time, detection reports included); positions are
``lat = lon = 0`` and ``GPS_RAW_INT`` has no fix for ``fix_delay_s``;
arming is ``FAILED`` with ArduPlane's texts for ``arm_ready_s``; uploads are
requested with legacy ``MISSION_REQUEST``; ``MISSION_COUNT`` over the
capacity (655 / fence 84 / rally 50) or during the boot seconds is
``NO_SPACE``; downloads return what ArduPlane stores (normalised frames,
integer-packed params, float32, item 0 = home).  The kind default is
unchanged when ``arduplane`` is ``None``.

Robustness: every datagram is parsed on its own in ``robust_parsing`` mode
inside ``try``/``except`` (a truncated packet never spills into the next
datagram); garbage, unknown or foreign-target messages are dropped; an
error while handling one message is logged and the endpoint keeps running.

Handled messages: ``COMMAND_LONG``/``COMMAND_INT`` (see
:meth:`FixedWingSim.handle_command`, plus ``REQUEST_MESSAGE`` and
``REQUEST_AUTOPILOT_CAPABILITIES``), ``SET_MODE`` (acked as command 11, like
ArduPilot), ``MISSION_SET_CURRENT`` (answered with ``MISSION_CURRENT`` from
the sim), and every other ``MISSION_*`` message through the
``MissionServer``.  A MISSION list the server accepted but the sim cannot
fly (:class:`~sitl_stub.vehicle.MissionRejected`) is rolled back and its
final ``MISSION_ACK(ACCEPTED)`` replaced by the sim's error code.

Examples
--------
>>> async def demo() -> list[int]:
...     async with SitlFleet(n=2, base_port=0, speedup=10.0) as fleet:  # 0: any free ports
...         await asyncio.sleep(0.2)
...         return [e.system_id for e in fleet.endpoints]
>>> asyncio.run(demo())
[1, 2]
"""

from __future__ import annotations

import asyncio
import functools
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.geo.local_frame import GeoOrigin
from gcs.link.signing import SigningConfig
from gcs.protocol import MissionServer, MissionType, TransferConfig
from gcs.protocol.messages import mission_ack
from sitl_stub import telemetry
from sitl_stub.arduplane import ArduPlaneBehaviour, boot_offsets_s
from sitl_stub.arduplane_link import ArduPlaneLink
from sitl_stub.faults import FaultyLink
from sitl_stub.guidance import XY
from sitl_stub.link_guard import LinkGuard
from sitl_stub.vehicle import (
    DEFAULT_ORIGIN,
    AirframeParams,
    CommandResult,
    FixedWingSim,
    FlightMode,
    MissionCurrentChanged,
    MissionRejected,
    SimEvent,
    StartState,
    TargetDetected,
)

__all__ = ["Address", "SitlFleet", "SitlOptions", "VehicleEndpoint", "effective_options", "start_states"]

_LOG = logging.getLogger(__name__)

#: A UDP address ``(host, port)``.
Address = tuple[str, int]

_COMPONENT_ID = 1
_MAX_STEPS_PER_ADVANCE = 4000
_MIN_PHYSICS_WAKE_S = 0.002
_MAX_SLEEP_S = 0.1
#: iterations in a row with a wake-up already due before the fleet yields a physics wake-up instead
#: of zero (a due time that never fires must not freeze a simulated clock, see ``SitlFleet._run``)
_MAX_SPINS = 64

_REQUESTABLE = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: "heartbeat",
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: "sys_status",
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: "attitude",
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "global_position_int",
    mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT: "mission_current",
    mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: "autopilot_version",
}


def _finite(name: str, value: float, *, minimum: float | None = None, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    if positive and value <= 0.0:
        raise ValueError(f"{name}: expected a number > 0, got {value!r}")
    if minimum is not None and value < minimum:
        raise ValueError(f"{name}: expected a number >= {minimum}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class SitlOptions:
    """Settings shared by every vehicle of a :class:`SitlFleet`.

    Parameters
    ----------
    host : str
        Address the UDP sockets bind to.
    speedup : float
        Simulated seconds per wall second (> 0).
    rate_hz : float
        GLOBAL_POSITION_INT and ATTITUDE rate in wall time (> 0).
    loss, duplicate : float
        Per-packet drop / duplicate probabilities, each direction.
    latency_s : float
        One-way delay added in each direction (wall seconds).
    boot_no_space_s : float
        ``MISSION_COUNT`` is answered ``MAV_MISSION_NO_SPACE`` during the first
        simulated seconds after boot (ArduPlane before its storage is ready).
    arm_ready_s : float
        Arming is refused ("PreArm: ...") for this many simulated seconds.
    legacy_mission_request : bool
        Request upload items with ``MISSION_REQUEST`` instead of ``MISSION_REQUEST_INT``.
    targets : tuple of (x_m, y_m)
        Hidden targets in the local frame.
    origin : GeoOrigin
        Geodetic origin of the local frame (and home altitude).
    seed : int or None
        Seed of the fault randomness.
    gcs_address : (host, port) or None
        The known GCS: send everything to this address from the start (``udpout``-like) and
        accept datagrams from it only.
    signing : SigningConfig or None
        Sign every frame out and accept only frames signed with this key (``mts-gcs sitl
        --signing-key``); vehicle ``i`` uses link id ``i``.
    start : StartState
        Start of vehicle 0; vehicle ``i`` starts ``i * spacing_m`` to the
        right of it (perpendicular to the start heading).
    spacing_m : float
        Lateral spacing of the start points.
    params : AirframeParams
        Aircraft parameters.
    transfer : TransferConfig
        Mission-protocol timings of the vehicle role (default: spec timeouts,
        20 re-requests per item, ~5 s like ArduPilot's persistent re-requests,
        so a 200-item upload at 20 % loss does not give up).
    detection_repeats : int
        How many times (1 s apart) the detection report is sent.
    starts : tuple of StartState, optional
        One start per vehicle (overrides ``start``/``spacing_m``), e.g. a
        formation already airborne at the search start.
    slow_until_auto : bool
        Simulated time runs at real time (speed-up 1) until every vehicle is in
        ``AUTO``, then at ``speedup`` for all of them: the formation
        waits at its start while the GCS connects and plans, instead of
        circling there for ``speedup`` times as long.
    arduplane : ArduPlaneBehaviour or None
        ArduPlane's behaviours (:mod:`sitl_stub.arduplane`); ``None`` keeps
        the kind default.  When set, its ``legacy_mission_request``,
        ``arm_ready_s`` and ``boot_no_space_s`` replace the fields of the same
        name (see :func:`effective_options`) and ``rate_hz`` is unused: the
        streams run at ArduPlane's rates in simulated time.
    """

    host: str = "127.0.0.1"
    speedup: float = 1.0
    rate_hz: float = 10.0
    loss: float = 0.0
    latency_s: float = 0.0
    duplicate: float = 0.0
    boot_no_space_s: float = 0.0
    arm_ready_s: float = 0.0
    legacy_mission_request: bool = False
    targets: tuple[XY, ...] = ()
    origin: GeoOrigin = DEFAULT_ORIGIN
    seed: int | None = None
    gcs_address: Address | None = None
    start: StartState = field(default_factory=StartState)
    spacing_m: float = 50.0
    params: AirframeParams = field(default_factory=AirframeParams)
    transfer: TransferConfig = field(default_factory=lambda: TransferConfig(retries=20))
    detection_repeats: int = 3
    physics_dt_s: float = 0.05
    starts: tuple[StartState, ...] | None = None
    slow_until_auto: bool = False
    arduplane: ArduPlaneBehaviour | None = None
    signing: SigningConfig | None = None

    def __post_init__(self) -> None:
        _finite("speedup", self.speedup, positive=True)
        _finite("rate_hz", self.rate_hz, positive=True)
        _finite("latency_s", self.latency_s, minimum=0.0)
        _finite("boot_no_space_s", self.boot_no_space_s, minimum=0.0)
        _finite("arm_ready_s", self.arm_ready_s, minimum=0.0)
        _finite("spacing_m", self.spacing_m, minimum=0.0)
        _finite("physics_dt_s", self.physics_dt_s, positive=True)
        for name in ("loss", "duplicate"):
            value = _finite(name, getattr(self, name))
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name}: expected a probability in [0, 1], got {value!r}")
        if isinstance(self.detection_repeats, bool) or not isinstance(self.detection_repeats, int):
            raise ValueError(f"detection_repeats: expected an int >= 1, got {self.detection_repeats!r}")
        if self.detection_repeats < 1:
            raise ValueError(f"detection_repeats: expected an int >= 1, got {self.detection_repeats!r}")
        if self.gcs_address is not None:
            host, port = self.gcs_address
            if not isinstance(port, int) or not 1 <= port <= 65535:
                raise ValueError(f"gcs_address: expected (host, port) with port in [1, 65535], got {port!r}")
            if not host:
                raise ValueError("gcs_address: expected a non-empty host")
        if self.arduplane is not None and not isinstance(self.arduplane, ArduPlaneBehaviour):
            raise ValueError(f"arduplane: expected an ArduPlaneBehaviour or None, got {self.arduplane!r}")


def effective_options(options: SitlOptions) -> SitlOptions:
    """``options`` with the ArduPlane profile's boot and protocol numbers applied (idempotent).

    Examples
    --------
    >>> effective_options(SitlOptions(arduplane=ArduPlaneBehaviour())).legacy_mission_request
    True
    >>> effective_options(SitlOptions()) == SitlOptions()
    True
    """
    ap = options.arduplane
    if ap is None:
        return options
    return replace(
        options,
        legacy_mission_request=ap.legacy_mission_request,
        arm_ready_s=ap.arm_ready_s,
        boot_no_space_s=ap.boot_no_space_s,
    )


def start_states(start: StartState, n: int, spacing_m: float) -> list[StartState]:
    """Start states of ``n`` vehicles: vehicle ``i`` is ``i * spacing_m`` right of ``start``.

    Examples
    --------
    >>> [(round(s.x_m), round(s.y_m)) for s in start_states(StartState(), 3, 50.0)]
    [(0, 0), (0, -50), (0, -100)]
    """
    right = (math.sin(start.heading_rad), -math.cos(start.heading_rad))
    return [
        replace(start, x_m=start.x_m + i * spacing_m * right[0], y_m=start.y_m + i * spacing_m * right[1])
        for i in range(n)
    ]


class _PacketBuffer:
    """File-like sink for ``MAVLink.send``: collects each packed message."""

    def __init__(self) -> None:
        self._packets: list[bytes] = []

    def write(self, data: bytes) -> None:
        self._packets.append(bytes(data))

    def take(self) -> list[bytes]:
        packets, self._packets = self._packets, []
        return packets


class VehicleEndpoint:
    """Sans-IO MAVLink endpoint of one simulated vehicle.

    Parameters
    ----------
    sim : FixedWingSim
        The aircraft.
    system_id : int
        MAVLink system id (1..255); component id is 1.
    options : SitlOptions
        Rates, faults and protocol options.
    rng_in, rng_out : numpy.random.Generator
        Randomness of the inbound and outbound fault queues.
    boot_offset_s : float
        The vehicle's boot clock at simulated time 0 (ArduPlane profile only).
    """

    def __init__(
        self,
        sim: FixedWingSim,
        system_id: int,
        options: SitlOptions,
        rng_in: np.random.Generator,
        rng_out: np.random.Generator,
        boot_offset_s: float = 0.0,
    ) -> None:
        if isinstance(system_id, bool) or not isinstance(system_id, int) or not 1 <= system_id <= 255:
            raise ValueError(f"system_id: expected an int in [1, 255], got {system_id!r}")
        self.sim = sim
        self.system_id = system_id
        options = effective_options(options)
        self._opt = options
        self.arduplane: ArduPlaneLink | None = (
            ArduPlaneLink(options.arduplane, sim, boot_offset_s) if options.arduplane is not None else None
        )
        self._buffer = _PacketBuffer()
        self._mav = mavlink2.MAVLink(self._buffer, srcSystem=system_id, srcComponent=_COMPONENT_ID)
        self.guard = LinkGuard(self._mav, options.signing, system_id - 1)
        self._server = self._new_server(None)
        self._inbound: FaultyLink[tuple[bytes, Address]] = FaultyLink(
            options.loss, options.latency_s, options.duplicate, rng_in
        )
        self._outbound: FaultyLink[bytes] = FaultyLink(
            options.loss, options.latency_s, options.duplicate, rng_out
        )
        self._last_addr: Address | None = None
        self._steps = 0
        self._next_heartbeat = 0.0
        self._next_status = 0.0
        self._next_position = 0.0
        self._repeats: list[tuple[float, int, list[Any]]] = []
        self.received_messages = 0
        self.handler_errors = 0
        self.link_cut_until_s = -math.inf  # wall time; everything in and out is dropped before it
        self._rate = 1.0 if options.slow_until_auto else options.speedup  # simulated s per wall s
        self._base_wall_s = 0.0
        self._base_steps = 0

    # ----------------------------------------------------------------- setup

    @property
    def bad_datagrams(self) -> int:
        """Datagrams holding bytes that did not parse (bad CRC, unknown ids, truncation)."""
        return self.guard.bad_datagrams

    def _new_server(self, missions: dict[int, tuple[Any, ...]] | None) -> MissionServer:
        opt = self._opt
        no_space = opt.boot_no_space_s / opt.speedup if opt.boot_no_space_s > 0.0 else None
        return MissionServer(
            system_id=self.system_id,
            component_id=_COMPONENT_ID,
            config=opt.transfer,
            use_legacy_request=opt.legacy_mission_request,
            no_space_until=no_space,
            missions=missions,
        )

    @property
    def mission_server(self) -> MissionServer:
        """The vehicle-role mission protocol machine."""
        return self._server

    @property
    def last_address(self) -> Address | None:
        """Address a valid MAVLink message was last received from."""
        return self._last_addr

    # ----------------------------------------------------------------- input

    def receive_datagram(self, data: bytes, addr: Address, now_s: float) -> None:
        """Queue one received datagram (inbound faults apply)."""
        if now_s < self.link_cut_until_s:
            return
        self._inbound.push((bytes(data), addr), now_s)

    def cut_link(self, now_s: float, duration_s: float) -> None:
        """Simulate a radio blackout: drop every datagram in and out for ``duration_s``."""
        self.link_cut_until_s = now_s + duration_s

    def _parse(self, data: bytes) -> list[Any]:
        guard = self.guard
        try:
            msgs = guard.parser.parse_buffer(data) or []
        except Exception:
            guard.bad_datagrams += 1
            guard.parser = guard.new_parser()
            return []
        if guard.parser.buf_len() > 0:
            guard.parser = guard.new_parser()  # truncated packet: never join it to the next datagram
        good, broken = guard.sort(msgs)
        if broken:
            guard.bad_datagrams += 1
        return good

    # ----------------------------------------------------------------- output

    def _send(self, msgs: Sequence[Any], now_s: float) -> None:
        for msg in msgs:
            try:
                self._mav.send(msg)  # packs, numbers (seq) and writes into self._buffer
            except Exception:  # out-of-range field: drop this message, keep running
                _LOG.exception("sysid %d: cannot pack %s", self.system_id, msg.get_type())
            for packet in self._buffer.take():
                self._outbound.push(packet, now_s)

    def _destinations(self) -> list[Address]:
        out: list[Address] = []
        if self._opt.gcs_address is not None:
            out.append(self._opt.gcs_address)
        if self._last_addr is not None and self._last_addr not in out:
            out.append(self._last_addr)
        return out

    def datagrams_due(self, now_s: float) -> list[tuple[bytes, Address]]:
        """Datagrams to send now, each with its destination."""
        due = self._outbound.pop_due(now_s)
        if not due or now_s < self.link_cut_until_s:
            return []
        destinations = self._destinations()
        return [(packet, addr) for packet in due for addr in destinations]

    # ----------------------------------------------------------------- time

    @property
    def rate(self) -> float:
        """Simulated seconds per wall second now."""
        return self._rate

    def set_rate(self, now_s: float, rate: float) -> None:
        """Change the simulated-time rate from ``now_s`` on (continuous simulated time)."""
        self._step_physics(now_s)
        self._base_steps = self._steps
        self._base_wall_s = now_s
        self._rate = rate

    def next_wakeup_s(self, now_s: float) -> float:
        """Wall time at which :meth:`advance` should run next."""
        opt = self._opt
        physics = self._base_wall_s + (self._steps + 1 - self._base_steps) * opt.physics_dt_s / self._rate
        times = [
            max(physics, now_s + _MIN_PHYSICS_WAKE_S),
            self._next_heartbeat,
            self._next_status,
            self._next_position,
        ]
        for queue_due in (
            self._inbound.next_due_s(),
            self._outbound.next_due_s(),
            self._server.next_deadline(),
        ):
            if queue_due is not None:
                times.append(queue_due)
        if self._repeats:
            times.append(min(r[0] for r in self._repeats))
        if self.arduplane is not None:
            times.append(self._wall_of_sim(self.arduplane.next_due_s()))
        return min(times)

    def _sim_now(self, now_s: float) -> float:
        """Continuous simulated time at wall time ``now_s`` (physics runs in whole steps)."""
        return self._base_steps * self._opt.physics_dt_s + (now_s - self._base_wall_s) * self._rate

    def _wall_of_sim(self, sim_s: float) -> float:
        """Earliest wall time at which :meth:`_sim_now` reaches ``sim_s``.

        Rounded up to the float that gets there: otherwise a wake-up computed from a simulated
        due time can land one ulp short of it, nothing fires, and on a simulated clock (which does
        not move while the fleet spins, :mod:`gcs.search.simtime`) the fleet would spin for ever.
        """
        wall = self._base_wall_s + (sim_s - self._base_steps * self._opt.physics_dt_s) / self._rate
        for _ in range(8):
            if not math.isfinite(wall) or self._sim_now(wall) >= sim_s:
                break
            wall = math.nextafter(wall, math.inf)
        return wall

    def advance(self, now_s: float) -> None:
        """Run physics up to ``now_s``, handle due input, timers and telemetry."""
        self._step_physics(now_s)
        for data, addr in self._inbound.pop_due(now_s):
            if self._opt.gcs_address is not None and addr != self._opt.gcs_address:
                self.guard.foreign_datagrams += 1  # a known GCS: nobody else is heard
                continue
            for msg in self._parse(data):
                if self.guard.teaches_address(msg):
                    self._last_addr = addr
                self.received_messages += 1
                try:
                    self._handle(msg, now_s)
                except Exception:
                    self.handler_errors += 1
                    _LOG.exception("sysid %d: error handling %s", self.system_id, msg.get_type())
        deadline = self._server.next_deadline()
        if deadline is not None and now_s >= deadline:
            self._send(self._server.on_timer(now_s), now_s)
        self._periodic(now_s)

    def _step_physics(self, now_s: float) -> None:
        opt = self._opt
        target = self._base_steps + math.floor((now_s - self._base_wall_s) * self._rate / opt.physics_dt_s + 1e-9)
        todo = min(target - self._steps, _MAX_STEPS_PER_ADVANCE)
        for _ in range(max(todo, 0)):
            self._steps += 1
            events = self.sim.step(opt.physics_dt_s)
            if events:
                self._announce(events, now_s)
        if target - self._steps > _MAX_STEPS_PER_ADVANCE:
            self._steps = target - _MAX_STEPS_PER_ADVANCE  # too far behind: let simulated time slip

    def _announce(self, events: Sequence[SimEvent], now_s: float, skip_current: bool = False) -> None:
        state = self.sim.state()
        out: list[Any] = []
        for event in events:
            if isinstance(event, MissionCurrentChanged):
                self._server.set_current_seq(event.seq)
                if skip_current:
                    continue
            if isinstance(event, TargetDetected) and self.arduplane is not None:
                event = replace(event, time_s=self.arduplane.time_boot_s(event.time_s))
            msgs = telemetry.messages_for_event(event, state)
            if isinstance(event, TargetDetected) and self._opt.detection_repeats > 1:
                self._repeats.append((now_s + 1.0, self._opt.detection_repeats - 1, msgs))
            out.extend(msgs)
        self._send(out, now_s)

    def _periodic(self, now_s: float) -> None:
        msgs: list[Any] = []
        state = None
        if self.arduplane is not None:
            prearm = self.sim.time_s + 1e-6 >= self._opt.arm_ready_s
            msgs = self.arduplane.periodic(self._sim_now(now_s), self._rate, prearm, self._opt.loss)
            self._next_heartbeat = self._next_status = self._next_position = math.inf
        if now_s >= self._next_heartbeat:
            state = self.sim.state()
            msgs.append(telemetry.heartbeat(state))
            self._next_heartbeat = max(self._next_heartbeat + 1.0, now_s + 0.5)
        if now_s >= self._next_status:
            state = state or self.sim.state()
            prearm = self.sim.time_s + 1e-6 >= self._opt.arm_ready_s
            msgs.append(
                telemetry.sys_status(state, prearm_ok=prearm, drop_rate_comm_pct=100.0 * self._opt.loss)
            )
            msgs.append(telemetry.mission_current(state))
            self._next_status = max(self._next_status + 1.0, now_s + 0.5)
        if now_s >= self._next_position:
            state = state or self.sim.state()
            msgs.append(telemetry.global_position_int(state))
            msgs.append(telemetry.attitude(state))
            msgs.append(telemetry.vfr_hud(state))
            msgs.append(telemetry.wind(state))
            period = 1.0 / self._opt.rate_hz
            self._next_position = max(self._next_position + period, now_s + 0.5 * period)
        if self._repeats:
            keep = []
            for due, left, report in self._repeats:
                if now_s >= due:
                    msgs.extend(report)
                    if left > 1:
                        keep.append((due + 1.0, left - 1, report))
                else:
                    keep.append((due, left, report))
            self._repeats = keep
        if msgs:
            self._send(msgs, now_s)
            self.guard.note()

    # ----------------------------------------------------------------- handlers

    def _for_me(self, msg: Any) -> bool:
        system = getattr(msg, "target_system", 0)
        component = getattr(msg, "target_component", 0)
        return system in (0, self.system_id) and component in (0, _COMPONENT_ID)

    def _handle(self, msg: Any, now_s: float) -> None:
        kind = msg.get_type()
        if kind == "REQUEST_DATA_STREAM":
            if self.arduplane is not None and self._for_me(msg):
                self.arduplane.handle_request_data_stream(msg)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_me(msg):
                self._handle_command(msg, now_s)
        elif kind == "SET_MODE":
            if getattr(msg, "target_system", 0) in (0, self.system_id):
                self._handle_set_mode(msg, now_s)
        elif kind == "MISSION_SET_CURRENT":
            if self._for_me(msg):
                self.sim.set_current(int(msg.seq))
                self._announce(self.sim.drain_events(), now_s, skip_current=True)
                self._send([telemetry.mission_current(self.sim.state())], now_s)
        elif kind.startswith("MISSION_"):
            self._handle_mission(msg, now_s)
        elif kind == "SETUP_SIGNING" and self._for_me(msg):
            self.guard.setup_signing(msg)

    def _ack(self, msg: Any, command: int, result: CommandResult | int, now_s: float) -> None:
        self._announce(self.sim.drain_events(), now_s)
        ack = telemetry.command_ack(command, result, msg.get_srcSystem(), msg.get_srcComponent())
        self._send([ack], now_s)

    def _handle_set_mode(self, msg: Any, now_s: float) -> None:
        if not int(msg.base_mode) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result: CommandResult | int = CommandResult.DENIED
        else:
            result = self.sim.set_mode(int(msg.custom_mode)).result
        self._ack(msg, mavlink2.MAVLINK_MSG_ID_SET_MODE, result, now_s)

    def _handle_command(self, msg: Any, now_s: float) -> None:
        command = int(msg.command)
        if msg.get_type() == "COMMAND_LONG":
            params = [float(getattr(msg, f"param{i}")) for i in range(1, 8)]
        else:
            z = float(msg.z)
            if int(msg.frame) in (mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT):
                z -= self._opt.origin.alt_m  # the sim works in metres above home
            params = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4),
                      msg.x / 1e7, msg.y / 1e7, z]  # fmt: skip
        extra: list[Any] = []
        if self.arduplane is not None:
            answer = self.arduplane.handle_command(command, params, (msg.get_srcSystem(), msg.get_srcComponent()))
            if answer is not None:
                self._send(answer, now_s)
                return
        if command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            name = _REQUESTABLE.get(int(params[0])) if math.isfinite(params[0]) else None
            if name is None:
                result: CommandResult | int = CommandResult.DENIED
            else:
                result = CommandResult.ACCEPTED
                extra.append(self._requested(name))
        elif command == mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = CommandResult.ACCEPTED
            extra.append(telemetry.autopilot_version(self.system_id))
        else:
            result = self.sim.handle_command(command, params).result
        self._ack(msg, command, result, now_s)
        self._send(extra, now_s)

    def _requested(self, name: str) -> Any:
        if name == "autopilot_version":
            return telemetry.autopilot_version(self.system_id)
        builder = getattr(telemetry, name)
        state = self.sim.state()
        return builder(self.arduplane.boot_state(state) if self.arduplane is not None else state)

    def _handle_mission(self, msg: Any, now_s: float) -> None:
        ap = self.arduplane
        if ap is not None and msg.get_type() == "MISSION_COUNT" and self._for_me(msg):
            refusal = ap.refuse_count(msg)
            if refusal is not None:
                self._send(refusal, now_s)
                return
        before = dict(self._server.missions)
        replies = self._server.on_message(msg, now_s)
        rejected = False
        for change in self._server.pop_events():
            if change.mission_type != MissionType.MISSION:
                continue
            if change.cleared:
                self.sim.clear_mission()
                continue
            try:
                self.sim.set_mission(change.items)
            except MissionRejected as exc:
                self._server = self._new_server(before)
                self._server.set_current_seq(self.sim.current_seq)
                replies = [self._reject_ack(r, exc) for r in replies]
                rejected = True
                self.sim.drain_events()
                self._send([telemetry.statustext(mavlink2.MAV_SEVERITY_WARNING, str(exc))], now_s)
        if ap is not None:
            replies = ap.rewrite_replies(msg, replies, self._server.mission(MissionType.MISSION))
            if not rejected:
                replies = replies + ap.upload_texts(msg, replies)
        self._send(replies, now_s)
        self._announce(self.sim.drain_events(), now_s)

    @staticmethod
    def _reject_ack(reply: Any, exc: MissionRejected) -> Any:
        if reply.get_type() == "MISSION_ACK" and reply.type == mavlink2.MAV_MISSION_ACCEPTED:
            if reply.mission_type == MissionType.MISSION:
                return mission_ack(reply.target_system, reply.target_component, exc.mav_mission_result, 0)
        return reply


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, fleet: SitlFleet, index: int) -> None:
        self._fleet = fleet
        self._index = index

    def datagram_received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        self._fleet._on_datagram(self._index, data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable: the GCS went away
        _LOG.debug("udp error on vehicle %d: %s", self._index + 1, exc)


class SitlFleet:
    """``n`` simulated ArduPlanes on UDP ports ``base_port .. base_port + n - 1``.

    Use as ``async with SitlFleet(n=3, base_port=14550, speedup=5.0) as fleet:``;
    keyword overrides are applied to ``options`` (a :class:`SitlOptions`).
    Vehicle ``i`` has system id ``i + 1``; its simulator is
    ``fleet.endpoints[i].sim``.

    Parameters
    ----------
    n : int
        Number of vehicles (1..255).
    base_port : int
        UDP port of vehicle 0 (``0`` lets the OS pick free ports, see ``ports``).
    options : SitlOptions, optional
        Shared settings.
    **overrides
        Fields of :class:`SitlOptions` to replace.
    """

    def __init__(self, n: int = 3, base_port: int = 14550, *, options: SitlOptions | None = None,
                 **overrides: Any) -> None:  # fmt: skip
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 255:
            raise ValueError(f"n: expected an int in [1, 255], got {n!r}")
        if isinstance(base_port, bool) or not isinstance(base_port, int):
            raise ValueError(f"base_port: expected an int, got {base_port!r}")
        if base_port != 0 and not 1 <= base_port <= 65536 - n:
            raise ValueError(
                f"base_port: expected 0 or a port in [1, {65536 - n}] for {n} vehicles, got {base_port}"
            )
        opt = options if options is not None else SitlOptions()
        self.options = effective_options(replace(opt, **overrides) if overrides else opt)
        self.n = n
        self.base_port = base_port
        opt = self.options
        seeds = np.random.SeedSequence(opt.seed).spawn(2 * n)
        if opt.starts is not None and len(opt.starts) != n:
            raise ValueError(f"starts: expected {n} start states (one per vehicle), got {len(opt.starts)}")
        starts = list(opt.starts) if opt.starts is not None else start_states(opt.start, n, opt.spacing_m)
        offsets = boot_offsets_s(opt.arduplane, n, opt.seed) if opt.arduplane is not None else [0.0] * n
        refusal = (
            (opt.arduplane.arm_refused_result, opt.arduplane.arm_refused_texts)
            if opt.arduplane is not None
            else (CommandResult.TEMPORARILY_REJECTED, "PreArm: AHRS: waiting for home")
        )
        self.endpoints: list[VehicleEndpoint] = []
        for i in range(n):
            sim = FixedWingSim(
                params=opt.params,
                origin=opt.origin,
                start=starts[i],
                targets=opt.targets,
                arm_ready_after_s=opt.arm_ready_s,
                arm_refusal=refusal,
            )
            self.endpoints.append(
                VehicleEndpoint(
                    sim,
                    i + 1,
                    opt,
                    np.random.default_rng(seeds[2 * i]),
                    np.random.default_rng(seeds[2 * i + 1]),
                    boot_offset_s=offsets[i],
                )
            )
        self._transports: list[asyncio.DatagramTransport] = []
        self._task: asyncio.Task[None] | None = None
        self._wake = asyncio.Event()
        self._t0: float | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.ports: list[int] = []

    def now_s(self) -> float:
        """Wall seconds since :meth:`start`."""
        assert self._loop is not None and self._t0 is not None, "fleet not started"
        return self._loop.time() - self._t0

    async def start(self) -> None:
        """Bind the sockets and start the simulation task."""
        if self._task is not None:
            raise RuntimeError("SitlFleet already started")
        self._loop = asyncio.get_running_loop()
        self._wake = asyncio.Event()
        self.ports = []
        try:
            for i in range(self.n):
                port = self.base_port + i if self.base_port else 0
                transport, _ = await self._loop.create_datagram_endpoint(
                    functools.partial(_UdpProtocol, self, i), local_addr=(self.options.host, port)
                )
                self._transports.append(transport)
                self.ports.append(int(transport.get_extra_info("sockname")[1]))
        except OSError:
            self._close_transports()
            raise
        if self._t0 is None:
            self._t0 = self._loop.time()  # a restarted fleet keeps its clock (the sims catch up)
        self._task = asyncio.create_task(self._run(), name="sitl-fleet")

    async def stop(self) -> None:
        """Stop the task and close the sockets (idempotent)."""
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass
        self._close_transports()

    def _close_transports(self) -> None:
        for transport in self._transports:
            transport.close()
        self._transports = []

    async def __aenter__(self) -> SitlFleet:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()

    async def run(self, duration_s: float | None = None) -> None:
        """Start, run for ``duration_s`` wall seconds (forever if ``None``), stop."""
        await self.start()
        try:
            if duration_s is None:
                await asyncio.Event().wait()
            else:
                await asyncio.sleep(duration_s)
        finally:
            await self.stop()

    def _on_datagram(self, index: int, data: bytes, addr: Address) -> None:
        self.endpoints[index].receive_datagram(data, addr, self.now_s())
        self._wake.set()

    async def _run(self) -> None:
        slow = self.options.slow_until_auto
        spins = 0
        while True:
            now = self.now_s()
            if slow and all(ep.sim.mode == FlightMode.AUTO for ep in self.endpoints):
                for ep in self.endpoints:
                    ep.set_rate(now, self.options.speedup)
                slow = False
            wake = now + _MAX_SLEEP_S
            for endpoint, transport in zip(self.endpoints, self._transports, strict=True):
                try:
                    endpoint.advance(now)
                    for packet, addr in endpoint.datagrams_due(now):
                        try:
                            transport.sendto(packet, addr)
                        except OSError as exc:
                            _LOG.debug("sysid %d: send to %s failed: %s", endpoint.system_id, addr, exc)
                    wake = min(wake, endpoint.next_wakeup_s(now))
                except Exception:  # never let one vehicle stop the fleet
                    _LOG.exception("sysid %d: endpoint error", endpoint.system_id)
            delay = wake - self.now_s()
            if delay <= 0.0 and spins < _MAX_SPINS:
                spins += 1
                await asyncio.sleep(0)
                continue
            if delay <= 0.0:  # something is due but does not fire: let time move (a simulated clock would not)
                _LOG.debug("sitl fleet: a wake-up stays due at %.6f s; sleeping one physics wake-up", now)
                delay = _MIN_PHYSICS_WAKE_S
            spins = 0
            self._wake.clear()
            # asyncio.timeout (not wait_for): on 3.11 wait_for can swallow a cancel that arrives in
            # the same iteration as the wake-up, and stop() would then wait forever
            try:
                async with asyncio.timeout(delay):
                    await self._wake.wait()
            except TimeoutError:
                pass
