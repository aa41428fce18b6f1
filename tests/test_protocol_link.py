"""Fake MAVLink link for the protocol tests (like h11's ConnectionPair), and its own tests.

Other ``test_protocol_*`` files import the helpers from here.  Messages are
packed with a per-side ``MAVLink`` instance and parsed back, so every test
also checks that what the state machines emit really packs (right field
types, target ids) and carries the sender's address in its header.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.protocol import MissionItemInt, MissionServer, MissionType

GCS = (255, 190)
VEHICLE = (1, 1)


class Endpoint(Protocol):
    def on_message(self, msg: Any, now: float) -> list[Any]: ...

    def on_timer(self, now: float) -> list[Any]: ...

    def next_deadline(self) -> float | None: ...


def wire(msg: Any, src: tuple[int, int] = VEHICLE) -> Any:
    """Pack ``msg`` as sent by ``src`` and parse it back (a real MAVLink 2 round trip)."""
    tx = mavlink2.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    rx = mavlink2.MAVLink(None)
    out = rx.parse_buffer(msg.pack(tx))
    assert out is not None and len(out) == 1, "message did not survive pack/parse"
    return out[0]


def stamp(msg: Any, src: tuple[int, int] = VEHICLE) -> Any:
    """Give an in-memory ``msg`` the header of ``src`` without a round trip (keeps extra attributes)."""
    msg.pack(mavlink2.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))
    return msg


def types(msgs: list[Any]) -> list[str]:
    return [m.get_type() for m in msgs]


def make_items(n: int, mission_type: int = MissionType.MISSION) -> list[MissionItemInt]:
    """``n`` waypoints with float32-exact params (so wire round trips compare equal)."""
    return [
        MissionItemInt(
            seq=i,
            frame=mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            command=mavlink2.MAV_CMD_NAV_WAYPOINT if mission_type == MissionType.MISSION else 5001,
            current=1 if (i == 0 and mission_type == MissionType.MISSION) else 0,
            param1=float(i) * 0.5,
            param2=2.0,
            x=473977000 + 1000 * i,
            y=85456000 - 700 * i,
            z=50.0 + i,
            mission_type=mission_type,
        )
        for i in range(n)
    ]


@dataclass
class FakeLink:
    """Zero-latency link between a GCS endpoint and a vehicle endpoint.

    ``loss``, ``duplicate`` and ``reorder`` are per-message probabilities
    drawn from ``rng``; ``keep_objects`` passes the (header-stamped) message
    objects instead of parsed copies, so attributes the dialect lacks
    (``opaque_id``) survive.  ``drop(direction, msg)`` returning ``True``
    loses that one message on purpose (it still shows in ``log``, and in
    ``dropped``).
    """

    gcs: Endpoint
    vehicle: Endpoint
    rng: np.random.Generator | None = None
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    keep_objects: bool = False
    lossless_types: frozenset[str] = frozenset()
    drop: Callable[[str, Any], bool] | None = None
    dropped: list[tuple[str, Any]] = field(default_factory=list)
    to_vehicle: list[Any] = field(default_factory=list)
    to_gcs: list[Any] = field(default_factory=list)
    log: list[tuple[str, str]] = field(default_factory=list)

    def _carry(self, msg: Any, src: tuple[int, int]) -> Any:
        return stamp(msg, src) if self.keep_objects else wire(msg, src)

    def _enqueue(self, queue: list[Any], msgs: list[Any], src: tuple[int, int], direction: str) -> None:
        for msg in msgs:
            self.log.append((direction, msg.get_type()))
            carried = self._carry(msg, src)
            if self.drop is not None and self.drop(direction, carried):
                self.dropped.append((direction, carried))
                continue
            rng = self.rng
            if rng is not None and msg.get_type() not in self.lossless_types:
                if rng.random() < self.loss:
                    continue
                copies = 2 if rng.random() < self.duplicate else 1
                for _ in range(copies):
                    if queue and rng.random() < self.reorder:
                        queue.insert(len(queue) - 1, carried)
                    else:
                        queue.append(carried)
            else:
                queue.append(carried)

    def send_to_vehicle(self, msgs: list[Any]) -> None:
        self._enqueue(self.to_vehicle, msgs, GCS, "gcs->vehicle")

    def send_to_gcs(self, msgs: list[Any]) -> None:
        self._enqueue(self.to_gcs, msgs, VEHICLE, "vehicle->gcs")

    def step(self, now: float) -> bool:
        """Deliver one queued message (vehicle-bound first); ``False`` if both queues are empty."""
        if self.to_vehicle:
            self.send_to_gcs(self.vehicle.on_message(self.to_vehicle.pop(0), now))
        elif self.to_gcs:
            self.send_to_vehicle(self.gcs.on_message(self.to_gcs.pop(0), now))
        else:
            return False
        return True

    def pump(self, now: float, max_messages: int = 100_000) -> None:
        """Deliver queued messages (and the replies they cause) until both queues are empty."""
        for _ in range(max_messages):
            if not self.step(now):
                return
        raise AssertionError("link did not go quiet")

    def run(self, now: float, *, done: Any, until: float = 120.0) -> float:
        """Alternate delivery and timers until ``done()`` or nothing is scheduled; returns ``now``."""
        while True:
            self.pump(now)
            if done():
                return now
            deadlines = [d for d in (self.gcs.next_deadline(), self.vehicle.next_deadline()) if d is not None]
            if not deadlines or now >= until:
                return now
            now = max(now, min(deadlines))
            self.send_to_vehicle(self.gcs.on_timer(now))
            self.send_to_gcs(self.vehicle.on_timer(now))


def drop_first(direction: str, kind: str, times: int = 1, **fields: int) -> Callable[[str, Any], bool]:
    """A ``FakeLink.drop`` that loses the first ``times`` messages of ``kind`` with ``fields``."""
    left = [times]

    def drop(d: str, msg: Any) -> bool:
        if d != direction or msg.get_type() != kind or left[0] == 0:
            return False
        if any(getattr(msg, name, None) != value for name, value in fields.items()):
            return False
        left[0] -= 1
        return True

    return drop


def sent(link: FakeLink, direction: str, kind: str) -> int:
    """How many ``kind`` messages were sent in ``direction`` (delivered or not)."""
    return link.log.count((direction, kind))


def expire_timers(op: Endpoint, now: float = 0.0) -> tuple[list[Any], float]:
    """Call ``on_timer`` at each deadline until none is left; returns what it sent and the last ``now``."""
    out: list[Any] = []
    while (deadline := op.next_deadline()) is not None:
        now = deadline
        out += op.on_timer(now)
    return out, now


def test_wire_round_trip_sets_source_address_and_keeps_fields() -> None:
    msg = wire(mavlink2.MAVLink_mission_count_message(1, 1, 7, 1), src=GCS)
    assert (msg.get_srcSystem(), msg.get_srcComponent()) == GCS
    assert (msg.target_system, msg.count, msg.mission_type) == (1, 7, 1)


def test_fake_link_without_loss_delivers_everything_in_order() -> None:
    class Echo:
        def __init__(self) -> None:
            self.seen: list[int] = []

        def on_message(self, msg: Any, now: float) -> list[Any]:
            self.seen.append(msg.seq)
            return []

        def on_timer(self, now: float) -> list[Any]:
            return []

        def next_deadline(self) -> float | None:
            return None

    echo = Echo()
    link = FakeLink(gcs=echo, vehicle=MissionServer())
    link.send_to_gcs([mavlink2.MAVLink_mission_request_int_message(255, 190, i, 0) for i in range(5)])
    link.pump(0.0)
    assert echo.seen == [0, 1, 2, 3, 4]


def test_fake_link_drop_loses_only_the_chosen_messages() -> None:
    server = MissionServer()
    link = FakeLink(gcs=server, vehicle=server, drop=drop_first("gcs->vehicle", "MISSION_REQUEST_LIST", times=2))
    link.send_to_vehicle([mavlink2.MAVLink_mission_request_list_message(1, 1, t) for t in (0, 0, 1, 0)])
    assert [m.mission_type for m in link.to_vehicle] == [1, 0]
    assert len(link.dropped) == 2
    assert sent(link, "gcs->vehicle", "MISSION_REQUEST_LIST") == 4


def test_fake_link_loss_is_reproducible_for_a_seed() -> None:
    def survivors(seed: int) -> int:
        server = MissionServer()
        link = FakeLink(gcs=server, vehicle=server, rng=np.random.default_rng(seed), loss=0.5)
        link.send_to_vehicle([mavlink2.MAVLink_mission_request_list_message(1, 1, 0) for _ in range(40)])
        return len(link.to_vehicle)

    assert survivors(3) == survivors(3)
    assert 0 < survivors(3) < 40
