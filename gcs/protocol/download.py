"""GCS side of a mission download (``MISSION_REQUEST_LIST`` ... ``MISSION_ACK``).

Sequence (MAVLink mission protocol, MAVSDK ``DownloadWorkItem``)::

    GCS                                   vehicle
    MISSION_REQUEST_LIST        ->
                                <-        MISSION_COUNT(n)
    MISSION_REQUEST_INT(0)      ->
                                <-        MISSION_ITEM_INT(0)   (legacy MISSION_ITEM accepted too)
    ...
    MISSION_REQUEST_INT(n-1)    ->
                                <-        MISSION_ITEM_INT(n-1)
    MISSION_ACK(ACCEPTED)       ->

Pipelining: up to ``config.download_window`` (default 5, as MAVProxy)
``MISSION_REQUEST_INT`` are outstanding at once; each answer frees a slot
for the next never-requested item (window refill).  ArduPilot answers every
request on its own, in the order received (``MissionItemProtocol::
handle_mission_request_int``; the stub's :class:`~gcs.protocol.server.
MissionServer` does the same), so when the answer to item ``k`` arrives
while an item ``j < k`` requested *earlier* is still missing, that answer
was lost: ``j`` is re-requested at once (gap re-request, TCP's fast
retransmit) instead of on its timer.  Items arriving out of order are kept
aside and delivered in order: :attr:`MissionDownload.items` is always the
in-order prefix; duplicates are ignored.

Retry policy: ``MISSION_REQUEST_LIST`` is re-sent every ``timeout_s`` and
each outstanding ``MISSION_REQUEST_INT`` on its own ``item_timeout_s`` timer
(or the RTO, with ``config.rtt``), at most ``retries`` times each (with an
RTO: for at least ``retries + 1`` spec timers), then :attr:`Result.TIMEOUT`
naming the item.  A repeated ``MISSION_COUNT`` with the same count is
ignored; one with a different count (the mission changed) restarts the item
requests.  Round-trip samples: REQUEST_LIST -> COUNT and each request sent
once -> its item (Karn's rule).

After success the machine still answers the last item (or
``MISSION_COUNT(0)``) with ``MISSION_ACK(ACCEPTED)`` again: a vehicle that
re-sends it did not get the final ACK.  The driver must keep feeding the
finished machine for that (:class:`~gcs.protocol.client.MissionClient`
routes to the last finished operation until the next one starts).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import ClassVar, Unpack

from gcs.protocol.base import Operation, OperationOptions, TransitionTable
from gcs.protocol.items import MissionItemInt
from gcs.protocol.messages import (
    MAV_MISSION_ACCEPTED,
    MSG_ID_MISSION_ACK,
    MSG_ID_MISSION_COUNT,
    MSG_ID_MISSION_ITEM,
    MSG_ID_MISSION_ITEM_INT,
    MavMessage,
    int_field,
    item_from_message,
    mission_request_int,
    mission_request_list,
    msg_id,
    opaque_id_of,
)
from gcs.protocol.result import Result

__all__ = ["DOWNLOAD_TRANSITIONS", "DownloadEvent", "DownloadState", "MissionDownload"]


class DownloadState(Enum):
    """States of :class:`MissionDownload`."""

    IDLE = "idle"
    REQUEST_LIST = "request_list"  # waiting for MISSION_COUNT
    REQUEST_ITEMS = "request_items"  # waiting for the requested item
    DONE = "done"


class DownloadEvent(Enum):
    """Inputs of :class:`MissionDownload`, after classification."""

    START = "start"
    COUNT = "count"  # first MISSION_COUNT, n > 0
    COUNT_EMPTY = "count_empty"  # MISSION_COUNT(0)
    COUNT_REPEAT = "count_repeat"  # same count again: ignored
    COUNT_CHANGED = "count_changed"  # different count while items flow: restart
    ITEM_NEXT = "item_next"  # a requested item not yet held, more missing
    ITEM_FINAL = "item_final"  # the last missing item
    ITEM_OTHER = "item_other"  # duplicate / out of order: ignored
    ACK_ERROR = "ack_error"  # vehicle aborted with an error code
    TIMER_RETRY = "timer_retry"
    TIMER_EXHAUSTED = "timer_exhausted"
    CANCEL = "cancel"


_S = DownloadState
_E = DownloadEvent

#: The whole download state machine, ``{(state, event): (next_state, action)}``.
DOWNLOAD_TRANSITIONS: TransitionTable = {
    (_S.IDLE, _E.START): (_S.REQUEST_LIST, "request_list"),
    (_S.IDLE, _E.CANCEL): (_S.DONE, "cancel_unstarted"),
    (_S.REQUEST_LIST, _E.COUNT): (_S.REQUEST_ITEMS, "begin_items"),
    (_S.REQUEST_LIST, _E.COUNT_EMPTY): (_S.DONE, "accept_empty"),
    (_S.REQUEST_LIST, _E.ACK_ERROR): (_S.DONE, "fail_from_ack"),
    (_S.REQUEST_LIST, _E.TIMER_RETRY): (_S.REQUEST_LIST, "request_list"),
    (_S.REQUEST_LIST, _E.TIMER_EXHAUSTED): (_S.DONE, "time_out"),
    (_S.REQUEST_LIST, _E.CANCEL): (_S.DONE, "send_cancel"),
    (_S.REQUEST_ITEMS, _E.COUNT_CHANGED): (_S.REQUEST_ITEMS, "begin_items"),
    (_S.REQUEST_ITEMS, _E.COUNT_EMPTY): (_S.DONE, "accept_empty"),
    (_S.REQUEST_ITEMS, _E.ITEM_NEXT): (_S.REQUEST_ITEMS, "store_and_refill"),
    (_S.REQUEST_ITEMS, _E.ITEM_FINAL): (_S.DONE, "store_and_finish"),
    (_S.REQUEST_ITEMS, _E.ACK_ERROR): (_S.DONE, "fail_from_ack"),
    (_S.REQUEST_ITEMS, _E.TIMER_RETRY): (_S.REQUEST_ITEMS, "resend_expired"),
    (_S.REQUEST_ITEMS, _E.TIMER_EXHAUSTED): (_S.DONE, "time_out_item"),
    (_S.REQUEST_ITEMS, _E.CANCEL): (_S.DONE, "send_cancel"),
}


@dataclass(slots=True)
class _Request:
    """One outstanding ``MISSION_REQUEST_INT``."""

    first_s: float  # first send
    last_s: float  # latest send
    deadline_s: float  # re-send at
    order: int  # rank of the latest send among all sends of this download
    sends: int = 1


class MissionDownload(Operation):
    """Download the ``mission_type`` list of one vehicle (sans-IO), ``config.download_window`` requests in flight.

    The result's :attr:`~gcs.protocol.result.TransferOutcome.items` holds the
    items in order and its ``opaque_id`` the id from ``MISSION_COUNT``.

    Examples
    --------
    >>> down = MissionDownload(target_system=1, target_component=1)
    >>> [m.get_type() for m in down.start(now=0.0)]
    ['MISSION_REQUEST_LIST']
    >>> from gcs.protocol.messages import mission_count
    >>> count = mission_count(255, 190, 12, 0); count._header.srcSystem = count._header.srcComponent = 1
    >>> [m.seq for m in down.on_message(count, now=0.01)]
    [0, 1, 2, 3, 4]
    """

    TRANSITIONS: ClassVar[TransitionTable] = DOWNLOAD_TRANSITIONS
    STATES: ClassVar[type[Enum]] = DownloadState
    EVENTS: ClassVar[type[Enum]] = DownloadEvent

    def __init__(self, **options: Unpack[OperationOptions]) -> None:
        super().__init__(**options)
        self._items: list[MissionItemInt] = []  # in-order prefix
        self._ahead: dict[int, MissionItemInt] = {}  # received beyond the prefix
        self._out: dict[int, _Request] = {}  # outstanding requests, <= window
        self._next_seq = 0  # items below were requested at least once
        self._expected = 0
        self._pending_item: MissionItemInt | None = None
        self._expired: list[int] = []  # requests whose timer fired (set by _timer_event)
        self._order = 0  # sends so far (ranks requests sent in one batch)
        self.gap_requests = 0  # re-requests sent because a later answer overtook a lost one

    @property
    def items(self) -> tuple[MissionItemInt, ...]:
        """Items received so far, in order, without duplicates (the in-order prefix)."""
        return tuple(self._items)

    @property
    def expected_count(self) -> int:
        """Count announced by the vehicle (0 until ``MISSION_COUNT`` arrives)."""
        return self._expected

    @property
    def outstanding(self) -> tuple[int, ...]:
        """Sequence numbers requested and not answered yet, ascending."""
        return tuple(sorted(self._out))

    def _outcome_items(self) -> tuple[MissionItemInt, ...]:
        return tuple(self._items)

    def _answer_after_done(self, msg: MavMessage) -> list[MavMessage]:
        """Re-send the final ``MISSION_ACK(ACCEPTED)`` when the vehicle shows it was lost.

        A vehicle that waits for that ACK and re-sends the last item (or
        ``MISSION_COUNT(0)``) gets it again at once, instead of retrying
        until its own timeout.
        """
        if self.result is not Result.SUCCESS:
            return []
        kind = msg_id(msg)
        if kind == MSG_ID_MISSION_COUNT:
            repeated = self._expected == 0 and int_field(msg, "count") == 0
        elif kind in (MSG_ID_MISSION_ITEM_INT, MSG_ID_MISSION_ITEM):
            repeated = self._expected > 0 and int_field(msg, "seq") == self._expected - 1
        else:
            repeated = False
        return [self._ack(MAV_MISSION_ACCEPTED)] if repeated else []

    # ------------------------------------------------------------ classify
    def _classify(self, msg: MavMessage) -> Enum | None:
        kind = msg_id(msg)
        if kind == MSG_ID_MISSION_COUNT:
            count = int_field(msg, "count")
            if count is None or count < 0:
                return None
            if count == 0:
                return DownloadEvent.COUNT_EMPTY
            if self._state is DownloadState.REQUEST_LIST:
                return DownloadEvent.COUNT
            return DownloadEvent.COUNT_REPEAT if count == self._expected else DownloadEvent.COUNT_CHANGED
        if kind in (MSG_ID_MISSION_ITEM_INT, MSG_ID_MISSION_ITEM):
            item = item_from_message(msg)
            if (item is None or self._state is not DownloadState.REQUEST_ITEMS or item.seq >= self._next_seq
                    or item.seq < len(self._items) or item.seq in self._ahead):
                return DownloadEvent.ITEM_OTHER  # duplicate, never requested or late
            self._pending_item = item
            held = len(self._items) + len(self._ahead) + 1
            return DownloadEvent.ITEM_FINAL if held == self._expected else DownloadEvent.ITEM_NEXT
        if kind == MSG_ID_MISSION_ACK:
            return self._classify_ack(msg, None)  # ACCEPTED is the GCS's word, not the vehicle's
        return None

    def _timer_event(self, now: float) -> Enum:
        if self._state is not DownloadState.REQUEST_ITEMS:
            return super()._timer_event(now)
        self._expired = sorted(seq for seq, r in self._out.items() if r.deadline_s <= now)
        for seq in self._expired:
            r = self._out[seq]
            if r.sends > self.config.retries and self._budget_spent(now, r.first_s):
                self._expired = [seq]
                return DownloadEvent.TIMER_EXHAUSTED
        return DownloadEvent.TIMER_RETRY

    # ------------------------------------------------------------- window
    def _send_request(self, now: float, seq: int) -> MavMessage:
        timer = self.config.timer_s(self.config.item_timeout_s)
        r = self._out.get(seq)
        self._order += 1
        if r is None:
            self._out[seq] = _Request(now, now, now + timer, self._order)
        else:
            r.sends += 1
            r.last_s, r.deadline_s, r.order = now, now + timer, self._order
        return mission_request_int(self.target_system, self.target_component, seq, self.mission_type)

    def _refill(self, now: float) -> list[MavMessage]:
        sent = []
        while len(self._out) < self.config.download_window and self._next_seq < self._expected:
            sent.append(self._send_request(now, self._next_seq))
            self._next_seq += 1
        return sent

    def _rearm_items(self) -> None:
        self._deadline = min((r.deadline_s for r in self._out.values()), default=None)
        self._ceiling_s = self.config.item_timeout_s
        self._adaptive = self.config.rtt is not None

    # ------------------------------------------------------------- actions
    def _act_request_list(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        request = mission_request_list(self.target_system, self.target_component, self.mission_type)
        return self._send_counted(now, self.config.timeout_s, request)

    def _act_begin_items(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        count = int_field(msg, "count")
        assert count is not None
        if self._expected == 0:
            self._sample_answer(now)  # the first COUNT answers REQUEST_LIST
        self._expected = count
        self._opaque_id = opaque_id_of(msg)
        self._items.clear()
        self._ahead.clear()
        self._out.clear()
        self._next_seq = 0
        sent = self._refill(now)
        self._rearm_items()
        return sent

    def _act_accept_empty(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        if self._expected == 0:
            self._sample_answer(now)
        self._items.clear()
        self._expected = 0
        self._finish(Result.SUCCESS, items=(), opaque_id=opaque_id_of(msg))
        return [self._ack(MAV_MISSION_ACCEPTED)]

    def _store_pending(self, now: float) -> list[MavMessage]:
        """Store the item, take its round trip (Karn), re-request gaps it reveals; returns the re-requests."""
        item = self._pending_item
        assert item is not None
        self._pending_item = None
        self._ahead[item.seq] = item
        answered = self._out.pop(item.seq, None)
        gaps: list[MavMessage] = []
        if answered is not None:
            if answered.sends == 1 and self.config.rtt is not None:
                self.config.rtt.sample(now - answered.last_s)
            overtaken = bool(self._out) and min(self._out) < item.seq  # in order (the usual case): nothing to check
            earlier = (s for s, r in self._out.items() if s < item.seq and r.order < answered.order)
            for seq in sorted(earlier) if overtaken else ():
                gaps.append(self._send_request(now, seq))
                self.gap_requests += 1
        while len(self._items) in self._ahead:
            self._items.append(self._ahead.pop(len(self._items)))
        return gaps

    def _act_store_and_refill(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        sent = self._store_pending(now)
        sent += self._refill(now)
        self._rearm_items()
        self._advance_progress(len(self._items) / self._expected)
        return sent

    def _act_store_and_finish(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._store_pending(now)
        self._out.clear()
        self._finish(Result.SUCCESS, opaque_id=self._opaque_id)
        return [self._ack(MAV_MISSION_ACCEPTED)]

    def _act_resend_expired(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        sent = [self._send_request(now, seq) for seq in self._expired if seq in self._out]
        self._rearm_items()
        return sent

    def _act_time_out_item(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        seq = self._expired[0]
        r = self._out[seq]
        self._finish(Result.TIMEOUT, f"no answer to MISSION_REQUEST_INT({seq}) after {r.sends - 1} resends "
                                     f"({len(self._items)} of {self._expected} items in order)")  # fmt: skip
        return []
