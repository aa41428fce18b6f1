"""Vehicle side of the mission protocol: :class:`MissionServer` (sans-IO).

One server per simulated vehicle holds one list per mission type and
answers the GCS:

* **Upload** (``MISSION_COUNT`` -> requests -> ``MISSION_ACK``): the server
  requests each item with ``MISSION_REQUEST_INT`` (or legacy
  ``MISSION_REQUEST`` with ``use_legacy_request=True``, as older ArduPlane
  does), re-sending a request every ``item_timeout_s`` at most ``retries``
  times, then gives up with ``MISSION_ACK(OPERATION_CANCELLED)``.  Items are
  collected in a buffer and the list is replaced **atomically** when the
  last one arrives, so a failed, cancelled or timed-out upload leaves the
  old mission untouched.  The final ``MISSION_ACK(ACCEPTED)`` carries the
  new opaque id (CRC32 of the items).  If the GCS re-sends the last item
  after the ACK (it did not get the ACK), the ACK is sent again.
* **Download**: ``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT``; each
  ``MISSION_REQUEST_INT`` -> ``MISSION_ITEM_INT``; a legacy
  ``MISSION_REQUEST`` is answered with a legacy ``MISSION_ITEM``.  Downloads
  are stateless and always serve the committed list.
* **Clear**: ``MISSION_CLEAR_ALL`` -> ``MISSION_ACK`` (``DENIED`` while an
  upload runs); ``MAV_MISSION_TYPE_ALL`` clears every list.
* **Set current**: ``MISSION_SET_CURRENT`` -> ``MISSION_CURRENT``.

Only one upload runs at a time; a ``MISSION_COUNT`` from another GCS or
for another mission type meanwhile is answered with ``MISSION_ACK(DENIED)``,
while a new ``MISSION_COUNT`` from the uploading GCS restarts the upload
at item 0 (as ArduPilot does).
Each accepted change is reported as a :class:`MissionChanged` event.

Note: for ArduPilot the MISSION item 0 is the home position; the server
stores whatever the GCS sends and leaves that meaning to the flight sim.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping, Sequence
from enum import Enum
from typing import ClassVar

from gcs.protocol.base import TableMachine, TransitionTable
from gcs.protocol.items import MissionItemInt, MissionType
from gcs.protocol.messages import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_DENIED,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_NO_SPACE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_UNSUPPORTED,
    MSG_ID_MISSION_ACK,
    MSG_ID_MISSION_CLEAR_ALL,
    MSG_ID_MISSION_COUNT,
    MSG_ID_MISSION_ITEM,
    MSG_ID_MISSION_ITEM_INT,
    MSG_ID_MISSION_REQUEST,
    MSG_ID_MISSION_REQUEST_INT,
    MSG_ID_MISSION_REQUEST_LIST,
    MSG_ID_MISSION_SET_CURRENT,
    MavMessage,
    int_field,
    item_from_message,
    item_to_legacy_message,
    item_to_message,
    mission_ack,
    mission_count,
    mission_current,
    mission_request,
    mission_request_int,
    msg_id,
    source_of,
)
from gcs.protocol.mission_lists import MissionChanged, mission_opaque_id
from gcs.protocol.result import TransferConfig
from gcs.protocol.validate import check_items

__all__ = [
    "SERVER_TRANSITIONS",
    "MissionServer",
    "ServerEvent",
    "ServerState",
]

_MISSION_TYPE_ALL = 255
_MISSION_STATE_NO_MISSION = 1
_MISSION_STATE_NOT_STARTED = 2


class ServerState(Enum):
    """States of :class:`MissionServer`."""

    IDLE = "idle"
    RECEIVING = "receiving"  # an upload is in progress


class ServerEvent(Enum):
    """Inputs of :class:`MissionServer`, after classification."""

    COUNT_START = "count_start"
    COUNT_EMPTY = "count_empty"
    COUNT_REFUSED = "count_refused"  # unsupported type / no space
    COUNT_BUSY = "count_busy"  # another GCS or mission type while receiving
    ITEM_NEXT = "item_next"
    ITEM_FINAL = "item_final"
    ITEM_AFTER_ACCEPT = "item_after_accept"  # last item again after our ACK
    ACK_FROM_PARTNER = "ack_from_partner"  # the uploading GCS aborted
    REQUEST_LIST = "request_list"
    REQUEST_ITEM = "request_item"
    CLEAR = "clear"
    SET_CURRENT = "set_current"
    TIMER_RETRY = "timer_retry"
    TIMER_EXHAUSTED = "timer_exhausted"


_S = ServerState
_E = ServerEvent

#: The whole server state machine, ``{(state, event): (next_state, action)}``.
SERVER_TRANSITIONS: TransitionTable = {
    (_S.IDLE, _E.COUNT_START): (_S.RECEIVING, "begin_upload"),
    (_S.IDLE, _E.COUNT_EMPTY): (_S.IDLE, "accept_empty"),
    (_S.IDLE, _E.COUNT_REFUSED): (_S.IDLE, "refuse_count"),
    (_S.IDLE, _E.ITEM_AFTER_ACCEPT): (_S.IDLE, "resend_accept"),
    (_S.IDLE, _E.REQUEST_LIST): (_S.IDLE, "send_count"),
    (_S.IDLE, _E.REQUEST_ITEM): (_S.IDLE, "send_item"),
    (_S.IDLE, _E.CLEAR): (_S.IDLE, "clear"),
    (_S.IDLE, _E.SET_CURRENT): (_S.IDLE, "set_current"),
    (_S.RECEIVING, _E.COUNT_START): (_S.RECEIVING, "begin_upload"),
    (_S.RECEIVING, _E.COUNT_EMPTY): (_S.IDLE, "accept_empty"),
    (_S.RECEIVING, _E.COUNT_REFUSED): (_S.IDLE, "refuse_count"),
    (_S.RECEIVING, _E.COUNT_BUSY): (_S.RECEIVING, "deny"),
    (_S.RECEIVING, _E.ITEM_NEXT): (_S.RECEIVING, "store_and_request_next"),
    (_S.RECEIVING, _E.ITEM_FINAL): (_S.IDLE, "store_and_commit"),
    (_S.RECEIVING, _E.ACK_FROM_PARTNER): (_S.IDLE, "abort"),
    (_S.RECEIVING, _E.REQUEST_LIST): (_S.RECEIVING, "send_count"),
    (_S.RECEIVING, _E.REQUEST_ITEM): (_S.RECEIVING, "send_item"),
    (_S.RECEIVING, _E.CLEAR): (_S.RECEIVING, "deny"),
    (_S.RECEIVING, _E.SET_CURRENT): (_S.RECEIVING, "set_current"),
    (_S.RECEIVING, _E.TIMER_RETRY): (_S.RECEIVING, "request_again"),
    (_S.RECEIVING, _E.TIMER_EXHAUSTED): (_S.IDLE, "give_up"),
}


class MissionServer(TableMachine):
    """Mission lists of one vehicle and the protocol that serves them.

    Parameters
    ----------
    system_id, component_id
        Address of this vehicle; messages targeted elsewhere are ignored
        (target 0 is accepted as broadcast).
    config
        Timings and retries of the upload requests.
    use_legacy_request
        Request upload items with ``MISSION_REQUEST`` (40) instead of
        ``MISSION_REQUEST_INT`` (51).
    no_space_until
        Answer every ``MISSION_COUNT`` with ``MAV_MISSION_NO_SPACE`` while
        ``now`` is before this time (``None``: never).
    max_items
        Largest accepted count per list (``None``: 65535).
    supported_types
        Mission types served; others get ``MAV_MISSION_UNSUPPORTED``.
    missions
        Initial lists, ``{mission_type: items}``.
    on_change
        Optional callback called with each :class:`MissionChanged`.

    Examples
    --------
    >>> server = MissionServer(system_id=1, component_id=1)
    >>> server.mission(0)
    ()
    """

    TRANSITIONS: ClassVar[TransitionTable] = SERVER_TRANSITIONS
    STATES: ClassVar[type[Enum]] = ServerState
    EVENTS: ClassVar[type[Enum]] = ServerEvent
    _state: ServerState

    def __init__(
        self,
        *,
        system_id: int = 1,
        component_id: int = 1,
        config: TransferConfig | None = None,
        use_legacy_request: bool = False,
        no_space_until: float | None = None,
        max_items: int | None = None,
        supported_types: Collection[int] = (MissionType.MISSION, MissionType.FENCE, MissionType.RALLY),
        missions: Mapping[int, Sequence[MissionItemInt]] | None = None,
        on_change: Callable[[MissionChanged], None] | None = None,
    ) -> None:
        if max_items is not None and (isinstance(max_items, bool) or not 0 <= max_items <= 65535):
            raise ValueError(f"max_items must be None or an int in [0, 65535], got {max_items!r}")
        self.system_id = system_id
        self.component_id = component_id
        self.config = config if config is not None else TransferConfig()
        self.use_legacy_request = use_legacy_request
        self.no_space_until = no_space_until
        self.max_items = 65535 if max_items is None else max_items
        self.supported_types = frozenset(int(t) for t in supported_types)
        self._on_change = on_change
        self._lists: dict[int, tuple[MissionItemInt, ...]] = {t: () for t in self.supported_types}
        self._ids: dict[int, int] = {t: mission_opaque_id(t, ()) for t in self.supported_types}
        for mission_type, items in (missions or {}).items():
            problem = check_items(items, mission_type)
            if problem is not None:
                raise ValueError(f"missions[{mission_type}]: {problem.message}")
            self._lists[int(mission_type)] = tuple(items)
            self._ids[int(mission_type)] = mission_opaque_id(mission_type, items)
        self.current_seq = 0
        self.events: list[MissionChanged] = []
        self._state = ServerState.IDLE
        self._deadline: float | None = None
        # Upload in progress.
        self._partner: tuple[int, int] = (0, 0)
        self._rx_type = 0
        self._rx_count = 0
        self._rx_items: list[MissionItemInt] = []
        self._sends = 0
        # Last accepted upload, to re-send its ACK: (partner, type, last seq).
        self._last_accept: tuple[tuple[int, int], int, int] | None = None
        # Scratch values set by classification for the action.
        self._src: tuple[int, int] = (0, 0)
        self._nack = MAV_MISSION_ACCEPTED
        self._item: MissionItemInt | None = None

    # ----------------------------------------------------------- inspection
    @property
    def state(self) -> ServerState:
        """``IDLE`` or ``RECEIVING``."""
        return self._state

    @property
    def receiving(self) -> bool:
        """``True`` while an upload is in progress."""
        return self._state is ServerState.RECEIVING

    @property
    def missions(self) -> Mapping[int, tuple[MissionItemInt, ...]]:
        """Committed lists, ``{mission_type: items}`` (a copy)."""
        return dict(self._lists)

    def mission(self, mission_type: int = MissionType.MISSION) -> tuple[MissionItemInt, ...]:
        """Committed list of ``mission_type`` (empty if unsupported)."""
        return self._lists.get(int(mission_type), ())

    def opaque_id(self, mission_type: int = MissionType.MISSION) -> int:
        """Current opaque id of the ``mission_type`` list."""
        return self._ids.get(int(mission_type), 0)

    def pop_events(self) -> list[MissionChanged]:
        """Return and forget the :class:`MissionChanged` events so far."""
        events, self.events = self.events, []
        return events

    def next_deadline(self) -> float | None:
        """Absolute time at which :meth:`on_timer` must be called, or ``None``."""
        return self._deadline if self._state is ServerState.RECEIVING else None

    def set_current_seq(self, seq: int) -> bool:
        """Set the current MISSION item (e.g. the sim reached a waypoint); ``False`` if out of range."""
        if not 0 <= seq < len(self.mission(MissionType.MISSION)):
            return False
        self.current_seq = seq
        return True

    def mission_current_message(self, mission_state: int | None = None) -> MavMessage:
        """``MISSION_CURRENT`` for the periodic broadcast of the flight sim."""
        total = len(self.mission(MissionType.MISSION))
        if mission_state is None:
            mission_state = _MISSION_STATE_NOT_STARTED if total else _MISSION_STATE_NO_MISSION
        return mission_current(self.current_seq, total, mission_state)

    # ---------------------------------------------------------------- input
    def on_message(self, msg: MavMessage, now: float) -> list[MavMessage]:
        """Feed one received message; returns the replies to send."""
        event = self._classify(msg, now)
        if event is None:
            return []
        return self._fire(event, now, msg)

    # -------------------------------------------------------- classification
    def _for_me(self, msg: MavMessage) -> bool:
        system = int_field(msg, "target_system")
        component = int_field(msg, "target_component")
        return system in (self.system_id, 0) and component in (self.component_id, 0)

    def _classify(self, msg: MavMessage, now: float) -> ServerEvent | None:
        kind = msg_id(msg)
        src = source_of(msg)
        if kind is None or src is None or not self._for_me(msg):
            return None
        self._src = src
        receiving = self._state is ServerState.RECEIVING
        if kind == MSG_ID_MISSION_SET_CURRENT:
            return ServerEvent.SET_CURRENT if int_field(msg, "seq") is not None else None
        mission_type = int_field(msg, "mission_type")
        if mission_type is None:
            return None
        if kind == MSG_ID_MISSION_CLEAR_ALL:
            return ServerEvent.CLEAR
        if kind == MSG_ID_MISSION_COUNT:
            return self._classify_count(msg, src, mission_type, now)
        if kind in (MSG_ID_MISSION_ITEM_INT, MSG_ID_MISSION_ITEM):
            return self._classify_item(msg, src, mission_type)
        if kind == MSG_ID_MISSION_ACK:
            if receiving and src == self._partner and mission_type == self._rx_type:
                return ServerEvent.ACK_FROM_PARTNER
            return None
        if kind == MSG_ID_MISSION_REQUEST_LIST:
            return ServerEvent.REQUEST_LIST
        if kind in (MSG_ID_MISSION_REQUEST_INT, MSG_ID_MISSION_REQUEST):
            return ServerEvent.REQUEST_ITEM if int_field(msg, "seq") is not None else None
        return None

    def _classify_count(
        self, msg: MavMessage, src: tuple[int, int], mission_type: int, now: float
    ) -> ServerEvent | None:
        count = int_field(msg, "count")
        if count is None or count < 0:
            return None
        if self._state is ServerState.RECEIVING:
            if src != self._partner or mission_type != self._rx_type:
                self._nack = MAV_MISSION_DENIED
                return ServerEvent.COUNT_BUSY
            # Same GCS again (it missed our request, or restarted): start over
            # from item 0, as ArduPilot does.
        if mission_type not in self.supported_types:
            self._nack = MAV_MISSION_UNSUPPORTED
            return ServerEvent.COUNT_REFUSED
        if (self.no_space_until is not None and now < self.no_space_until) or count > self.max_items:
            self._nack = MAV_MISSION_NO_SPACE
            return ServerEvent.COUNT_REFUSED
        return ServerEvent.COUNT_EMPTY if count == 0 else ServerEvent.COUNT_START

    def _classify_item(self, msg: MavMessage, src: tuple[int, int], mission_type: int) -> ServerEvent | None:
        item = item_from_message(msg)
        if item is None:
            return None
        if self._state is ServerState.IDLE:
            if self._last_accept == (src, mission_type, item.seq):
                return ServerEvent.ITEM_AFTER_ACCEPT
            return None
        if src != self._partner or mission_type != self._rx_type or item.seq != len(self._rx_items):
            return None
        self._item = item
        return ServerEvent.ITEM_FINAL if item.seq == self._rx_count - 1 else ServerEvent.ITEM_NEXT

    # --------------------------------------------------------------- actions
    def _reply_ack(self, code: int, mission_type: int, opaque_id: int = 0) -> MavMessage:
        return mission_ack(self._src[0], self._src[1], code, mission_type, opaque_id)

    def _request(self, now: float) -> list[MavMessage]:
        build = mission_request if self.use_legacy_request else mission_request_int
        request = build(self._partner[0], self._partner[1], len(self._rx_items), self._rx_type)
        return self._send_counted(now, self.config.item_timeout_s, request)

    def _commit(
        self, mission_type: int, items: tuple[MissionItemInt, ...], now: float, partner: tuple[int, int]
    ) -> int:
        self._lists[mission_type] = items
        opaque = mission_opaque_id(mission_type, items)
        self._ids[mission_type] = opaque
        if mission_type == MissionType.MISSION:
            flagged = [i for i, it in enumerate(items) if it.current]
            if flagged:
                self.current_seq = flagged[0]
            elif self.current_seq >= len(items):
                self.current_seq = 0
        event = MissionChanged(mission_type, items, opaque, now, not items, partner)
        self.events.append(event)
        if self._on_change is not None:
            self._on_change(event)
        return opaque

    def _act_begin_upload(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._partner = self._src
        self._rx_type = int_field(msg, "mission_type") or 0
        self._rx_count = int_field(msg, "count") or 0
        self._rx_items = []
        self._sends = 0
        self._last_accept = None
        return self._request(now)

    def _act_accept_empty(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        mission_type = int_field(msg, "mission_type") or 0
        opaque = self._commit(mission_type, (), now, self._src)
        self._deadline = None
        return [self._reply_ack(MAV_MISSION_ACCEPTED, mission_type, opaque)]

    def _act_refuse_count(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._deadline = None
        return [self._reply_ack(self._nack, int_field(msg, "mission_type") or 0)]

    def _act_deny(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        return [self._reply_ack(MAV_MISSION_DENIED, int_field(msg, "mission_type") or 0)]

    def _act_request_again(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        return self._request(now)

    def _act_store_and_request_next(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        assert self._item is not None
        self._rx_items.append(self._item)
        self._sends = 0
        return self._request(now)

    def _act_store_and_commit(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        assert self._item is not None
        self._rx_items.append(self._item)
        items = tuple(self._rx_items)
        self._rx_items = []
        self._deadline = None
        opaque = self._commit(self._rx_type, items, now, self._partner)
        self._last_accept = (self._partner, self._rx_type, len(items) - 1)
        return [mission_ack(self._partner[0], self._partner[1], MAV_MISSION_ACCEPTED, self._rx_type, opaque)]

    def _act_resend_accept(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        mission_type = int_field(msg, "mission_type") or 0
        return [self._reply_ack(MAV_MISSION_ACCEPTED, mission_type, self.opaque_id(mission_type))]

    def _act_abort(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._rx_items = []
        self._deadline = None
        return []

    def _act_give_up(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._rx_items = []
        self._deadline = None
        return [mission_ack(self._partner[0], self._partner[1], MAV_MISSION_OPERATION_CANCELLED, self._rx_type)]

    def _act_send_count(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        mission_type = int_field(msg, "mission_type") or 0
        if mission_type not in self.supported_types:
            return [self._reply_ack(MAV_MISSION_UNSUPPORTED, mission_type)]
        items = self._lists[mission_type]
        return [mission_count(self._src[0], self._src[1], len(items), mission_type, self._ids[mission_type])]

    def _act_send_item(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        mission_type = int_field(msg, "mission_type") or 0
        seq = int_field(msg, "seq")
        if mission_type not in self.supported_types:
            return [self._reply_ack(MAV_MISSION_UNSUPPORTED, mission_type)]
        items = self._lists[mission_type]
        if seq is None or not 0 <= seq < len(items):
            return [self._reply_ack(MAV_MISSION_INVALID_SEQUENCE, mission_type)]
        if msg_id(msg) == MSG_ID_MISSION_REQUEST:
            return [item_to_legacy_message(items[seq], self._src[0], self._src[1])]
        return [item_to_message(items[seq], self._src[0], self._src[1])]

    def _act_clear(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        mission_type = int_field(msg, "mission_type") or 0
        if mission_type != _MISSION_TYPE_ALL and mission_type not in self.supported_types:
            return [self._reply_ack(MAV_MISSION_UNSUPPORTED, mission_type)]
        targets = sorted(self.supported_types) if mission_type == _MISSION_TYPE_ALL else [mission_type]
        for t in targets:
            self._commit(t, (), now, self._src)
        self._last_accept = None
        return [self._reply_ack(MAV_MISSION_ACCEPTED, mission_type)]

    def _act_set_current(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        seq = int_field(msg, "seq")
        if seq is not None:
            self.set_current_seq(seq)
        return [self.mission_current_message()]
