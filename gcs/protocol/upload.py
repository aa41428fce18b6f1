"""GCS side of a mission upload (``MISSION_COUNT`` ... ``MISSION_ACK``).

Sequence (MAVLink mission protocol, MAVSDK ``UploadWorkItem``)::

    GCS                                   vehicle
    MISSION_COUNT(n)            ->
                                <-        MISSION_REQUEST_INT(0)  (or legacy MISSION_REQUEST)
    MISSION_ITEM_INT(0)         ->
    ...
                                <-        MISSION_REQUEST_INT(n-1)
    MISSION_ITEM_INT(n-1)       ->
                                <-        MISSION_ACK(ACCEPTED)

Retry policy:

* ``MISSION_COUNT`` is re-sent every ``timeout_s`` until the first request
  arrives, at most ``retries`` times, then :attr:`Result.TIMEOUT`.
* Items are sent when requested.  A request for an item already sent
  (the vehicle lost ours, a stale request, or the vehicle restarted the
  transfer) is answered again, at most ``retries`` times per item; one more
  ends with :attr:`Result.TIMEOUT`, saying how often the vehicle asked.  A
  *duplicate* request - one arriving within half a round trip of our answer
  to an earlier request for the same item (a push is no answer;
  ``RttEstimator.duplicate_window_s``, 5 ms without an estimate), so sent
  before our answer can have arrived - is neither
  answered nor counted against that budget: a vehicle or link that repeats
  requests cannot exhaust it.  Once items flow, each ``timeout_s`` of
  silence uses one retry; after ``retries`` the upload ends with
  :attr:`Result.TIMEOUT`.
* Round trips (``config.rtt``): COUNT -> first request, item ``i`` -> request
  ``i + 1``, last item -> ``MISSION_ACK``, each only when the item was sent
  once (Karn's rule).  The count and final-ACK timers are the RTO; the
  silence timer while the vehicle drives the transfer stays ``timeout_s``.
* Push (``config.upload_push`` with ``config.rtt``; off by default): while
  items flow the vehicle's own re-request timer (0.25 s in the spec, 1 s
  on ArduPilot) decides what a lost packet costs.  So when the request
  following our item ``i`` has not come within an RTO, ``i`` and ``i + 1``
  are sent again unrequested: a lost item ``i`` is then stored and ``i + 1``
  after it; a lost request for ``i + 1`` is answered by the pushed ``i + 1``
  (ArduPilot's ``MissionItemProtocol::handle_mission_item`` stores any
  item whose ``seq`` is the one it waits for and answers a duplicate with
  ``MISSION_ACK(INVALID_SEQUENCE)``, ignored below).  The push repeats
  every RTO (not backed off: loss does not grow with pushing), at most
  ``retries`` times per request, and never sends the last item, whose
  re-send has its own timer; pushed items are no RTT samples (Karn) and
  use no resend budget.
* The only item sent on a timer is the last one: while the final
  ``MISSION_ACK`` is awaited, each timer of silence re-sends it.  A
  vehicle that lost it stores it now; one that already accepted the upload
  (and whose ACK was lost) answers with its ``MISSION_ACK(ACCEPTED)`` again
  (:class:`~gcs.protocol.server.MissionServer`), so a lost final ACK costs
  one ``timeout_s`` instead of ``retries + 1`` of them.  ArduPilot, which
  is no longer receiving then, answers ``MISSION_ACK(MAV_MISSION_ERROR)``
  (``INVALID_SEQUENCE`` in older versions): such an answer to a re-sent
  last item ends the upload with :attr:`Result.TIMEOUT` (``all_items_sent``
  stays ``True``, so a download can settle it) rather than a failure.
* A request for ``seq >= count`` ends the upload with
  :attr:`Result.PROTOCOL_ERROR` and tells the vehicle with
  ``MISSION_ACK(MAV_MISSION_INVALID_SEQUENCE)``.  A request that skips
  items never sent is ignored (as MAVSDK does).
* ``MISSION_ACK(MAV_MISSION_INVALID_SEQUENCE)`` once an item was sent twice
  is ignored: ArduPilot answers so to the duplicate of an item it already
  stored (it re-requests an item while ours is in flight, we answer both)
  and keeps requesting the next items (seen on ArduPlane SITL, a 383-item
  upload in flight).  A vehicle that really gave up is caught by the timer.
* ``MISSION_ACK(ACCEPTED)`` before every item was sent is a
  :attr:`Result.PROTOCOL_ERROR`; an ACK with an error code ends the upload
  with the mapped result at any time.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import Enum
from typing import ClassVar, Unpack

from gcs.protocol.base import Operation, OperationOptions, TransitionTable
from gcs.protocol.items import MissionItemInt
from gcs.protocol.messages import (
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID_SEQUENCE,
    MSG_ID_MISSION_ACK,
    MSG_ID_MISSION_REQUEST,
    MSG_ID_MISSION_REQUEST_INT,
    MavMessage,
    int_field,
    item_to_message,
    mission_count,
    msg_id,
    opaque_id_of,
)
from gcs.protocol.result import Result
from gcs.protocol.validate import ItemProblem, check_items

__all__ = ["UPLOAD_TRANSITIONS", "MissionUpload", "UploadEvent", "UploadState"]

# What a vehicle that is no longer receiving answers to a stray MISSION_ITEM_INT
# (ArduPilot's GCS_MAVLINK::handle_mission_item; INVALID_SEQUENCE in older versions).
_NOT_RECEIVING_CODES = frozenset({MAV_MISSION_ERROR, MAV_MISSION_INVALID_SEQUENCE})


class UploadState(Enum):
    """States of :class:`MissionUpload`."""

    IDLE = "idle"
    SEND_COUNT = "send_count"  # COUNT sent, waiting for the first request
    SEND_ITEMS = "send_items"  # items flowing
    WAIT_ACK = "wait_ack"  # last item sent, waiting for MISSION_ACK
    DONE = "done"


class UploadEvent(Enum):
    """Inputs of :class:`MissionUpload`, after classification."""

    START = "start"
    START_INVALID = "start_invalid"  # items failed validation
    REQUEST_ITEM = "request_item"  # request for a sent or the next new item, not the last
    REQUEST_FINAL_ITEM = "request_final_item"  # same, for the last item
    REQUEST_EXHAUSTED = "request_exhausted"  # item re-requested beyond its retry budget
    REQUEST_AHEAD = "request_ahead"  # skips items never sent: ignored
    REQUEST_DUPLICATE = "request_duplicate"  # repeats a request our answer to which is still in flight
    REQUEST_OUT_OF_RANGE = "request_out_of_range"  # seq >= count
    ACK_COMPLETE = "ack_complete"  # ACCEPTED after every item was sent
    ACK_EARLY = "ack_early"  # ACCEPTED before every item was sent
    ACK_ERROR = "ack_error"  # any error code
    ACK_NOT_RECEIVING = "ack_not_receiving"  # ERROR / INVALID_SEQUENCE answering our timer re-send
    PUSH_TIMER = "push_timer"  # no request within an RTO of our item: push it and the next
    TIMER_RETRY = "timer_retry"
    TIMER_EXHAUSTED = "timer_exhausted"
    CANCEL = "cancel"


_S = UploadState
_E = UploadEvent

#: The whole upload state machine, ``{(state, event): (next_state, action)}``.
UPLOAD_TRANSITIONS: TransitionTable = {
    (_S.IDLE, _E.START): (_S.SEND_COUNT, "send_count"),
    (_S.IDLE, _E.START_INVALID): (_S.DONE, "refuse"),
    (_S.IDLE, _E.CANCEL): (_S.DONE, "cancel_unstarted"),
    (_S.SEND_COUNT, _E.REQUEST_ITEM): (_S.SEND_ITEMS, "send_item"),
    (_S.SEND_COUNT, _E.REQUEST_FINAL_ITEM): (_S.WAIT_ACK, "send_item"),
    (_S.SEND_COUNT, _E.REQUEST_OUT_OF_RANGE): (_S.DONE, "reject_sequence"),
    (_S.SEND_COUNT, _E.ACK_COMPLETE): (_S.DONE, "succeed"),
    (_S.SEND_COUNT, _E.ACK_EARLY): (_S.DONE, "ack_too_early"),
    (_S.SEND_COUNT, _E.ACK_ERROR): (_S.DONE, "fail_from_ack"),
    (_S.SEND_COUNT, _E.TIMER_RETRY): (_S.SEND_COUNT, "send_count"),
    (_S.SEND_COUNT, _E.TIMER_EXHAUSTED): (_S.DONE, "time_out"),
    (_S.SEND_COUNT, _E.CANCEL): (_S.DONE, "send_cancel"),
    (_S.SEND_ITEMS, _E.REQUEST_DUPLICATE): (_S.SEND_ITEMS, "count_duplicate"),
    (_S.WAIT_ACK, _E.REQUEST_DUPLICATE): (_S.WAIT_ACK, "count_duplicate"),
    (_S.SEND_ITEMS, _E.REQUEST_ITEM): (_S.SEND_ITEMS, "send_item"),
    (_S.SEND_ITEMS, _E.REQUEST_FINAL_ITEM): (_S.WAIT_ACK, "send_item"),
    (_S.SEND_ITEMS, _E.REQUEST_EXHAUSTED): (_S.DONE, "give_up_item"),
    (_S.SEND_ITEMS, _E.REQUEST_OUT_OF_RANGE): (_S.DONE, "reject_sequence"),
    (_S.SEND_ITEMS, _E.ACK_COMPLETE): (_S.DONE, "succeed"),
    (_S.SEND_ITEMS, _E.ACK_EARLY): (_S.DONE, "ack_too_early"),
    (_S.SEND_ITEMS, _E.ACK_ERROR): (_S.DONE, "fail_from_ack"),
    (_S.SEND_ITEMS, _E.TIMER_RETRY): (_S.SEND_ITEMS, "wait_more"),
    (_S.SEND_ITEMS, _E.PUSH_TIMER): (_S.SEND_ITEMS, "push_items"),
    (_S.SEND_ITEMS, _E.TIMER_EXHAUSTED): (_S.DONE, "time_out"),
    (_S.SEND_ITEMS, _E.CANCEL): (_S.DONE, "send_cancel"),
    (_S.WAIT_ACK, _E.REQUEST_ITEM): (_S.SEND_ITEMS, "send_item"),
    (_S.WAIT_ACK, _E.REQUEST_FINAL_ITEM): (_S.WAIT_ACK, "send_item"),
    (_S.WAIT_ACK, _E.REQUEST_EXHAUSTED): (_S.DONE, "give_up_item"),
    (_S.WAIT_ACK, _E.REQUEST_OUT_OF_RANGE): (_S.DONE, "reject_sequence"),
    (_S.WAIT_ACK, _E.ACK_COMPLETE): (_S.DONE, "succeed"),
    (_S.WAIT_ACK, _E.ACK_ERROR): (_S.DONE, "fail_from_ack"),
    (_S.WAIT_ACK, _E.ACK_NOT_RECEIVING): (_S.DONE, "final_ack_lost"),
    (_S.WAIT_ACK, _E.TIMER_RETRY): (_S.WAIT_ACK, "resend_final_item"),
    (_S.WAIT_ACK, _E.TIMER_EXHAUSTED): (_S.DONE, "time_out"),
    (_S.WAIT_ACK, _E.CANCEL): (_S.DONE, "send_cancel"),
}


class MissionUpload(Operation):
    """Upload ``items`` to one vehicle (sans-IO).

    Parameters
    ----------
    items
        The mission; validated by :func:`~gcs.protocol.validate.check_items`
        at :meth:`start`.  An empty list is allowed (``MISSION_COUNT(0)``
        clears the vehicle's list).
    target_system, target_component, mission_type, config, own_system, own_component, on_progress
        See :class:`~gcs.protocol.base.Operation`.

    Examples
    --------
    >>> from gcs.protocol.items import MissionItemInt
    >>> up = MissionUpload([MissionItemInt(seq=0, frame=2, command=16, current=1)],
    ...                    target_system=1, target_component=1)
    >>> [m.get_type() for m in up.start(now=0.0)]
    ['MISSION_COUNT']
    >>> up.next_deadline()
    1.5
    """

    TRANSITIONS: ClassVar[TransitionTable] = UPLOAD_TRANSITIONS
    STATES: ClassVar[type[Enum]] = UploadState
    EVENTS: ClassVar[type[Enum]] = UploadEvent

    def __init__(self, items: Sequence[MissionItemInt], **options: Unpack[OperationOptions]) -> None:
        super().__init__(**options)
        self.items: tuple[MissionItemInt, ...] = tuple(items)
        self._problem: ItemProblem | None = None
        self._highest_sent = -1  # items 0..highest_sent have been sent at least once
        self._resends: dict[int, int] = {}  # seq -> times re-sent
        self._silent = 0  # expired deadlines since the last valid request
        self._final_resent = False  # last item re-sent on a timer, no request since
        self._sent_at_s: dict[int, float] = {}  # seq -> latest send (bounded by count)
        self._answered_at_s: dict[int, float] = {}  # seq -> latest answer to a request (duplicate window)
        self._requested: dict[int, int] = {}  # seq -> requests seen (for the give-up message)
        self._duplicates: dict[int, int] = {}  # seq -> duplicate requests neither answered nor counted
        self._final_first_s = 0.0  # first send of the last item (give-up budget in WAIT_ACK)
        self._push_at: float | None = None  # when to push (SEND_ITEMS with upload_push only)
        self._pushes = 0  # pushes since the last request
        self._pushed: set[int] = set()  # items ever pushed: no RTT sample from them
        self._last_request = -1  # seq of the latest answered request
        self.pushes_sent = 0  # items sent unrequested, in all

    @property
    def count(self) -> int:
        """Number of items announced in ``MISSION_COUNT``."""
        return len(self.items)

    @property
    def all_items_sent(self) -> bool:
        """``True`` once every item was sent at least once.

        After a :attr:`Result.TIMEOUT` this means only the final ``MISSION_ACK``
        went missing: the vehicle may well hold the new mission, which a
        download (or its opaque id) can confirm.
        """
        return self._highest_sent == self.count - 1

    def _outcome_items(self) -> tuple[MissionItemInt, ...]:
        return self.items

    # ------------------------------------------------------------ classify
    def _start_event(self) -> Enum:
        self._problem = check_items(self.items, self.mission_type)
        return UploadEvent.START if self._problem is None else UploadEvent.START_INVALID

    def _classify(self, msg: MavMessage) -> Enum | None:
        kind = msg_id(msg)
        if kind in (MSG_ID_MISSION_REQUEST_INT, MSG_ID_MISSION_REQUEST):
            seq = int_field(msg, "seq")
            if seq is None or seq < 0:
                return None
            if seq >= self.count:
                return UploadEvent.REQUEST_OUT_OF_RANGE
            if seq > self._highest_sent + 1:
                return UploadEvent.REQUEST_AHEAD
            self._requested[seq] = self._requested.get(seq, 0) + 1
            if seq <= self._highest_sent:
                window = 0.005 if self.config.rtt is None else self.config.rtt.duplicate_window_s()
                if self._now - self._answered_at_s.get(seq, -float("inf")) < window:
                    return UploadEvent.REQUEST_DUPLICATE
                if self._resends.get(seq, 0) >= self.config.retries:
                    return UploadEvent.REQUEST_EXHAUSTED
            return UploadEvent.REQUEST_FINAL_ITEM if seq == self.count - 1 else UploadEvent.REQUEST_ITEM
        if kind == MSG_ID_MISSION_ACK:
            if ((self._resends or self._pushed) and not self._final_resent
                    and int_field(msg, "type") == MAV_MISSION_INVALID_SEQUENCE):
                return None  # ArduPilot's answer to a duplicate item; it keeps receiving
            if self._final_resent and int_field(msg, "type") in _NOT_RECEIVING_CODES:
                return UploadEvent.ACK_NOT_RECEIVING
            complete = UploadEvent.ACK_COMPLETE if self.all_items_sent else UploadEvent.ACK_EARLY
            return self._classify_ack(msg, complete)
        return None

    def _timer_event(self, now: float) -> Enum:
        if self._state is UploadState.SEND_COUNT:
            return super()._timer_event(now)  # counts MISSION_COUNT sends
        exhausted = self._silent >= self.config.retries
        if self._state is UploadState.WAIT_ACK:
            exhausted = exhausted and self._budget_spent(now, self._final_first_s)
        return UploadEvent.TIMER_EXHAUSTED if exhausted else UploadEvent.TIMER_RETRY

    def _arm_for_state(self, now: float) -> None:
        """WAIT_ACK waits for our answer (an RTO); SEND_ITEMS for the vehicle's own timer (fixed)."""
        if self._state is UploadState.WAIT_ACK:
            self._ceiling_s = self.config.timeout_s
            self._arm(now, self.config.timer_s(self.config.timeout_s))
            self._adaptive = self.config.rtt is not None
        else:
            self._arm(now, self.config.timeout_s)

    def _sample_item(self, now: float, seq: int) -> None:
        """Round trip from item ``seq``'s send to the answer it caused, if it was sent once (Karn)."""
        rtt = self.config.rtt
        if rtt is None:
            return
        if seq < 0:
            self._sample_answer(now)  # MISSION_COUNT -> first request
        elif seq in self._sent_at_s and seq not in self._resends and seq not in self._pushed:
            rtt.sample(now - self._sent_at_s[seq])

    def next_deadline(self) -> float | None:
        deadline = super().next_deadline()
        if self._push_at is None or deadline is None:
            return deadline
        return min(deadline, self._push_at)

    def on_timer(self, now: float) -> list[MavMessage]:
        if self._push_at is not None and now >= self._push_at and not self.done:
            # No backoff: a push is a guess about loss (which does not grow with pushing), bounded by
            # ``retries`` per request; backing the link's RTO off here drove it to the ceiling at 20 % loss.
            return self._fire(UploadEvent.PUSH_TIMER, now, None)
        return super().on_timer(now)

    def _arm_push(self, now: float) -> None:
        rtt = self.config.rtt
        can_push = (self.config.upload_push and rtt is not None and self._state is UploadState.SEND_ITEMS
                    and self._pushes < self.config.retries)  # fmt: skip
        self._push_at = now + rtt.rto_s(self.config.item_timeout_s) if can_push and rtt is not None else None

    # ------------------------------------------------------------- actions
    def _act_refuse(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        assert self._problem is not None
        self._finish(self._problem.result, self._problem.message)
        return []

    def _act_send_count(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        count = mission_count(self.target_system, self.target_component, self.count, self.mission_type)
        return self._send_counted(now, self.config.timeout_s, count)

    def _act_send_item(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        seq = int_field(msg, "seq")
        assert seq is not None
        # Any already-sent item may be asked for again (lost item, stale or
        # duplicated request, vehicle restarting at 0); each has its own
        # budget of ``retries`` re-sends, so reordering cannot wedge us.
        if seq > self._highest_sent:
            if seq == self._highest_sent + 1 and self._requested.get(seq, 0) == 1:
                self._sample_item(now, seq - 1)
            self._highest_sent = seq
        else:
            self._resends[seq] = self._resends.get(seq, 0) + 1
        self._sent_at_s[seq] = self._answered_at_s[seq] = now
        if seq == self.count - 1 and seq not in self._resends:
            self._final_first_s = now
        self._silent = 0
        self._final_resent = False
        self._last_request = seq
        self._pushes = 0
        self._arm_for_state(now)
        self._arm_push(now)
        # One step is kept for the final ACK.
        self._advance_progress((self._highest_sent + 1) / (self.count + 1))
        return [item_to_message(self.items[seq], self.target_system, self.target_component)]

    def _act_wait_more(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._silent += 1
        self._arm_for_state(now)
        return []

    def _act_resend_final_item(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._act_wait_more(now, msg)
        self._final_resent = True
        self._sent_at_s[self.count - 1] = now
        return [item_to_message(self.items[-1], self.target_system, self.target_component)]

    def _act_push_items(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        seqs = [self._last_request] + ([self._last_request + 1] if self._last_request + 1 < self.count - 1 else [])
        self._pushes += 1
        for seq in seqs:
            self._pushed.add(seq)
            self._sent_at_s[seq] = now
        self._highest_sent = max(self._highest_sent, seqs[-1])
        self.pushes_sent += len(seqs)
        self._arm_push(now)
        return [item_to_message(self.items[seq], self.target_system, self.target_component) for seq in seqs]

    def _act_count_duplicate(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        seq = int_field(msg, "seq")
        assert seq is not None
        self._duplicates[seq] = self._duplicates.get(seq, 0) + 1
        return []

    def _act_give_up_item(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        seq = int_field(msg, "seq")
        assert seq is not None
        asked = self._requested.get(seq, 0)
        dups = self._duplicates.get(seq, 0)
        note = f" ({dups} duplicates, not answered)" if dups else ""
        self._finish(Result.TIMEOUT, f"vehicle requested item {seq} {asked} times{note}; no answer accepted after "
                                     f"{self._resends.get(seq, 0)} resends")  # fmt: skip
        return []

    def _act_final_ack_lost(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        code = int_field(msg, "type")
        self._finish(
            Result.TIMEOUT,
            f"final MISSION_ACK lost: the vehicle answered the re-sent last item with MISSION_ACK type {code}"
            " (no upload in progress, so it probably holds the new mission)",
        )
        return []

    def _act_succeed(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        if not self._final_resent:
            self._sample_item(now, self.count - 1)
        self._finish(Result.SUCCESS, opaque_id=opaque_id_of(msg))
        return []

    def _act_ack_too_early(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        sent = f"after {self._highest_sent + 1} of {self.count} items"
        self._finish(Result.PROTOCOL_ERROR, f"MISSION_ACK(ACCEPTED) {sent}", opaque_id=opaque_id_of(msg))
        return []

    def _act_reject_sequence(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        seq = int_field(msg, "seq")
        self._finish(Result.PROTOCOL_ERROR, f"vehicle requested item {seq} of a {self.count}-item mission")
        return [self._ack(MAV_MISSION_INVALID_SEQUENCE)]
