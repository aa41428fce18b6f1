"""The parts of a link that need no socket: which heartbeats are the vehicle's, the link state, the parser.

:mod:`gcs.link.heartbeat`, :mod:`gcs.link.state` and :mod:`gcs.link.transport`'s framing
tested alone; ``tests/test_link.py`` tests them joined in a :class:`~gcs.link.connection.MavLink`
over real sockets.
"""

from __future__ import annotations

import asyncio
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link.heartbeat import gcs_heartbeat, vehicle_heartbeat
from gcs.link.state import LinkState, StateTracker
from gcs.link.transport import Transport
from gcs.link.url import LinkUrl


def heartbeat_from(system: int, component: int = 1, *, kind: int = mavlink2.MAV_TYPE_FIXED_WING,
                   autopilot: int = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode: int = 10) -> Any:
    """A parsed HEARTBEAT as the link receives it (packed by ``system``/``component``, then decoded)."""
    sender = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    packet = mavlink2.MAVLink_heartbeat_message(kind, autopilot, mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, custom_mode,
                                                mavlink2.MAV_STATE_ACTIVE, 3).pack(sender)
    return mavlink2.MAVLink(None).parse_buffer(packet)[0]


def test_first_autopilot_heartbeat_is_the_vehicle_when_no_system_is_given() -> None:
    hb = vehicle_heartbeat(heartbeat_from(7), None, 1, now=12.5)
    assert hb is not None
    assert (hb.system_id, hb.component_id, hb.received_s) == (7, 1, 12.5)
    assert hb.armed and hb.mode_name == "AUTO"


def test_heartbeats_of_a_gcs_another_system_or_another_component_are_not_the_vehicle() -> None:
    gcs = heartbeat_from(7, kind=mavlink2.MAV_TYPE_GCS, autopilot=mavlink2.MAV_AUTOPILOT_INVALID)
    assert vehicle_heartbeat(gcs, None, 1, now=0.0) is None
    assert vehicle_heartbeat(heartbeat_from(8), 7, 1, now=0.0) is None
    assert vehicle_heartbeat(heartbeat_from(7, component=2), 7, 1, now=0.0) is None
    assert vehicle_heartbeat(heartbeat_from(7), 7, 1, now=0.0) is not None


def test_gcs_heartbeat_is_one_a_vehicle_link_would_ignore() -> None:
    msg = gcs_heartbeat()
    assert (msg.type, msg.autopilot) == (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID)


def test_state_change_calls_listeners_once_and_counts_a_failing_one() -> None:
    tracker = StateTracker("leader")
    seen: list[tuple[LinkState, LinkState]] = []

    def broken(old: LinkState, new: LinkState) -> None:
        raise RuntimeError("observer bug")

    tracker.add_listener(lambda old, new: seen.append((old, new)))
    remove = tracker.add_listener(broken)
    tracker.set(LinkState.CONNECTING)
    tracker.set(LinkState.CONNECTING)  # no change, no call
    remove()
    tracker.set(LinkState.UP)
    assert seen == [(LinkState.CLOSED, LinkState.CONNECTING), (LinkState.CONNECTING, LinkState.UP)]
    assert tracker.listener_errors == 1 and tracker.state is LinkState.UP


def test_wait_returns_when_the_state_is_reached_and_false_on_timeout() -> None:
    async def scenario() -> tuple[bool, bool, bool]:
        tracker = StateTracker("leader")
        before_start = await tracker.wait(LinkState.UP, 0.01)
        tracker.start()
        waiter = asyncio.create_task(tracker.wait(LinkState.UP, 5.0))
        await asyncio.sleep(0)
        tracker.set(LinkState.UP)
        reached = await waiter
        timed_out = await tracker.wait(LinkState.LOST, 0.01)
        return before_start, reached, timed_out

    assert asyncio.run(scenario()) == (False, True, False)


def test_a_truncated_datagram_is_counted_broken_and_never_joins_the_next() -> None:
    chunks: list[tuple[list[str], int, object]] = []
    transport = Transport(LinkUrl.parse("udpin:127.0.0.1:9"), "leader",
                          lambda msgs, broken, sender: chunks.append(([m.get_type() for m in msgs], broken, sender)))
    packet = gcs_heartbeat().pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=1))
    transport._on_datagram(packet[:-3], ("127.0.0.1", 9))
    transport.adopt_peer(("127.0.0.1", 9))
    transport._on_datagram(packet, ("127.0.0.1", 9))
    # before the link adopted the vehicle's address its datagrams come tagged with it, after untagged
    assert chunks == [([], 1, ("127.0.0.1", 9)), (["HEARTBEAT"], 0, None)]


def test_a_udp_link_drops_datagrams_from_any_address_but_the_vehicles() -> None:
    chunks: list[list[str]] = []
    transport = Transport(LinkUrl.parse("udp:127.0.0.1:9"), "leader",
                          lambda msgs, broken, sender: chunks.append([m.get_type() for m in msgs]))
    transport._peer = ("127.0.0.1", 9)  # what open() resolves
    packet = gcs_heartbeat().pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=1))
    transport._on_datagram(packet, ("127.0.0.1", 10))
    transport._on_datagram(packet, ("127.0.0.2", 9))
    transport._on_datagram(packet, ("127.0.0.1", 9))
    assert chunks == [["HEARTBEAT"]] and transport.foreign_datagrams == 2


def test_transmit_without_a_socket_reports_nowhere_to_send() -> None:
    transport = Transport(LinkUrl.parse("udp:127.0.0.1:9"), "leader", lambda msgs, broken, sender: None)
    assert transport.transmit(b"\xfd") is False
