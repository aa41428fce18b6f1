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

Retry policy: ``MISSION_REQUEST_LIST`` is re-sent every ``timeout_s`` and
each ``MISSION_REQUEST_INT`` every ``item_timeout_s``, at most ``retries``
times each, then :attr:`Result.TIMEOUT`.  Items are stored only in order:
a duplicate or out-of-order item is ignored, so the result never holds a
duplicate.  A repeated ``MISSION_COUNT`` with the same count is ignored; one
with a different count (the mission changed) restarts the item requests.

After success the machine still answers the last item (or
``MISSION_COUNT(0)``) with ``MISSION_ACK(ACCEPTED)`` again: a vehicle that
re-sends it did not get the final ACK.  The driver must keep feeding the
finished machine for that (:class:`~gcs.protocol.client.MissionClient`
routes to the last finished operation until the next one starts).
"""

from __future__ import annotations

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
    ITEM_NEXT = "item_next"  # the requested item, not the last
    ITEM_FINAL = "item_final"  # the requested item, the last one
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
    (_S.REQUEST_ITEMS, _E.ITEM_NEXT): (_S.REQUEST_ITEMS, "store_and_request_next"),
    (_S.REQUEST_ITEMS, _E.ITEM_FINAL): (_S.DONE, "store_and_finish"),
    (_S.REQUEST_ITEMS, _E.ACK_ERROR): (_S.DONE, "fail_from_ack"),
    (_S.REQUEST_ITEMS, _E.TIMER_RETRY): (_S.REQUEST_ITEMS, "resend_request"),
    (_S.REQUEST_ITEMS, _E.TIMER_EXHAUSTED): (_S.DONE, "time_out"),
    (_S.REQUEST_ITEMS, _E.CANCEL): (_S.DONE, "send_cancel"),
}


class MissionDownload(Operation):
    """Download the ``mission_type`` list of one vehicle (sans-IO).

    The result's :attr:`~gcs.protocol.result.TransferOutcome.items` holds the
    items in order and its ``opaque_id`` the id from ``MISSION_COUNT``.

    Examples
    --------
    >>> down = MissionDownload(target_system=1, target_component=1)
    >>> [m.get_type() for m in down.start(now=0.0)]
    ['MISSION_REQUEST_LIST']
    """

    TRANSITIONS: ClassVar[TransitionTable] = DOWNLOAD_TRANSITIONS
    STATES: ClassVar[type[Enum]] = DownloadState
    EVENTS: ClassVar[type[Enum]] = DownloadEvent

    def __init__(self, **options: Unpack[OperationOptions]) -> None:
        super().__init__(**options)
        self._items: list[MissionItemInt] = []
        self._expected = 0
        self._pending_item: MissionItemInt | None = None

    @property
    def items(self) -> tuple[MissionItemInt, ...]:
        """Items received so far, in order, without duplicates."""
        return tuple(self._items)

    @property
    def expected_count(self) -> int:
        """Count announced by the vehicle (0 until ``MISSION_COUNT`` arrives)."""
        return self._expected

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
            if item is None or item.seq != len(self._items) or self._state is not DownloadState.REQUEST_ITEMS:
                return DownloadEvent.ITEM_OTHER
            self._pending_item = item
            return DownloadEvent.ITEM_FINAL if item.seq == self._expected - 1 else DownloadEvent.ITEM_NEXT
        if kind == MSG_ID_MISSION_ACK:
            return self._classify_ack(msg, None)  # ACCEPTED is the GCS's word, not the vehicle's
        return None

    # ------------------------------------------------------------- actions
    def _request_item(self, now: float) -> list[MavMessage]:
        seq = len(self._items)
        request = mission_request_int(self.target_system, self.target_component, seq, self.mission_type)
        return self._send_counted(now, self.config.item_timeout_s, request)

    def _act_request_list(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        request = mission_request_list(self.target_system, self.target_component, self.mission_type)
        return self._send_counted(now, self.config.timeout_s, request)

    def _act_begin_items(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        count = int_field(msg, "count")
        assert count is not None
        self._expected = count
        self._opaque_id = opaque_id_of(msg)
        self._items.clear()
        self._sends = 0
        return self._request_item(now)

    def _act_accept_empty(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._items.clear()
        self._expected = 0
        self._finish(Result.SUCCESS, items=(), opaque_id=opaque_id_of(msg))
        return [self._ack(MAV_MISSION_ACCEPTED)]

    def _store_pending(self) -> None:
        assert self._pending_item is not None
        self._items.append(self._pending_item)
        self._pending_item = None

    def _act_store_and_request_next(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._store_pending()
        self._sends = 0
        self._advance_progress(len(self._items) / self._expected)
        return self._request_item(now)

    def _act_store_and_finish(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._store_pending()
        self._finish(Result.SUCCESS, opaque_id=self._opaque_id)
        return [self._ack(MAV_MISSION_ACCEPTED)]

    def _act_resend_request(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        return self._request_item(now)
