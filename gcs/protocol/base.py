"""Shared core of the mission state machines (GCS operations and vehicle server).

Rules of this module (in the spirit of h11's ``_state.py``):

1. A machine is fed its input - :meth:`Operation.start`,
   ``on_message(msg, now)``, ``on_timer(now)`` and :meth:`Operation.cancel` -
   and each call returns the list of pymavlink messages the driver must
   send; nothing else happens: no sockets, no clock, no logging.  ``now`` is
   any monotonic time in seconds chosen by the driver.
2. Each input becomes one *event* of the machine's ``EVENTS`` enum; what the
   event does is looked up in its ``TRANSITIONS`` table,
   ``{(state, event): (next_state, action)}``, and runs ``_act_<action>``.
   An event that has no entry for the current state is ignored, so
   unexpected or foreign input never raises.
3. Re-sending is counted in one place (:meth:`TableMachine._send_counted`):
   a request sent more than ``retries + 1`` times turns the next expired
   deadline into ``TIMER_EXHAUSTED`` instead of ``TIMER_RETRY``.  With a
   round-trip estimate (``config.rtt``) the timer is its RTO (ceiling: the
   spec's value), an expiry backs it off, an answer to a request sent once
   is a sample (Karn's rule, :meth:`TableMachine._sample_answer`), and the
   machine gives up only once ``retries + 1`` spec timers have passed too.
4. The filter in :meth:`Operation.accepts` drops messages from another
   system/component, addressed to someone else, or for another mission
   type, before classification.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from enum import Enum
from typing import ClassVar, Required, TypedDict

from gcs.protocol.items import MissionItemInt, MissionType
from gcs.protocol.messages import (
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_OPERATION_CANCELLED,
    MavMessage,
    int_field,
    mission_ack,
    source_of,
)
from gcs.protocol.result import Result, TransferConfig, TransferOutcome, result_from_mav_result

__all__ = [
    "Operation",
    "OperationOptions",
    "ProgressCallback",
    "TableMachine",
    "TargetOptions",
    "TransitionTable",
]

_ABSENT = object()  # a message without the field (``getattr`` default)

#: Called with the new progress value (in [0, 1]) each time it increases.
ProgressCallback = Callable[[float], None]

#: ``{(state, event): (next_state, action_name)}``.
TransitionTable = Mapping[tuple[Enum, Enum], tuple[Enum, str]]


class TargetOptions(TypedDict, total=False):
    """Keyword arguments of every GCS operation (see :class:`Operation`)."""

    target_system: Required[int]
    target_component: Required[int]
    config: TransferConfig | None
    own_system: int | None
    own_component: int | None
    on_progress: ProgressCallback | None


class OperationOptions(TargetOptions, total=False):
    """:class:`TargetOptions` plus the ``mission_type`` of the list."""

    mission_type: int


def _require_members(owner: type, attr: str, names: tuple[str, ...]) -> None:
    enum: type[Enum] | None = owner.__dict__.get(attr)
    if enum is None:
        return
    missing = [name for name in names if name not in enum.__members__]
    if missing:
        raise TypeError(f"{owner.__name__}.{attr} ({enum.__name__}) lacks member(s) {', '.join(missing)}")


class TableMachine:
    """Table-driven core of :class:`Operation` and :class:`~gcs.protocol.server.MissionServer`.

    A subclass sets ``STATES`` / ``EVENTS`` (its enums; ``EVENTS`` must have
    ``TIMER_RETRY`` and ``TIMER_EXHAUSTED``), ``TRANSITIONS`` and
    ``_act_<action>(now, msg)`` methods, and keeps ``config``, ``_state``,
    ``_sends`` and ``_deadline``.
    """

    TRANSITIONS: ClassVar[TransitionTable] = {}
    STATES: ClassVar[type[Enum]]
    EVENTS: ClassVar[type[Enum]]
    _REQUIRED_STATES: ClassVar[tuple[str, ...]] = ("IDLE",)
    _REQUIRED_EVENTS: ClassVar[tuple[str, ...]] = ("TIMER_RETRY", "TIMER_EXHAUSTED")

    config: TransferConfig
    _state: Enum
    _sends: int  # sends of the request now awaiting an answer
    _deadline: float | None
    _sent_at: float = 0.0  # latest send of the awaited request
    _first_sent_at: float = 0.0  # first send of the awaited request
    _ceiling_s: float = 0.0  # spec timer of the awaited request
    _adaptive: bool = False  # the armed deadline is an RTO (its expiry backs the estimate off)

    def __init_subclass__(cls) -> None:
        super().__init_subclass__()
        _require_members(cls, "STATES", cls._REQUIRED_STATES)
        _require_members(cls, "EVENTS", cls._REQUIRED_EVENTS)

    def next_deadline(self) -> float | None:
        """Absolute time (``now`` units) at which :meth:`on_timer` must be called, or ``None``."""
        raise NotImplementedError

    def on_timer(self, now: float) -> list[MavMessage]:
        """Call when ``now >= next_deadline()``; earlier calls do nothing."""
        deadline = self.next_deadline()
        if deadline is None or now < deadline:
            return []
        if self._adaptive and self.config.rtt is not None:
            self.config.rtt.on_timeout()
        return self._fire(self._timer_event(now), now, None)

    def _timer_event(self, now: float) -> Enum:
        """Event for an expired deadline: retry, or give up after ``retries`` re-sends."""
        exhausted = self._sends > self.config.retries and self._budget_spent(now, self._first_sent_at)
        return self.EVENTS["TIMER_EXHAUSTED" if exhausted else "TIMER_RETRY"]

    def _budget_spent(self, now: float, since: float) -> bool:
        """``True`` once the spec's fixed timers would have given up (always, without ``config.rtt``).

        Adaptive timers re-send sooner, never give up sooner.
        """
        return self.config.rtt is None or now - since >= (self.config.retries + 1) * self._ceiling_s - 1e-9

    def _sample_answer(self, now: float) -> None:
        """The awaited request was answered: a round-trip sample if it was sent once (Karn's rule)."""
        if self.config.rtt is not None and self._sends == 1:
            self.config.rtt.sample(now - self._sent_at)

    def _fire(self, event: Enum, now: float, msg: MavMessage | None) -> list[MavMessage]:
        entry = self.TRANSITIONS.get((self._state, event))
        if entry is None:
            return []
        self._state, action = entry
        handler: Callable[[float, MavMessage | None], list[MavMessage]] = getattr(self, "_act_" + action)
        return handler(now, msg)

    def _arm(self, now: float, timeout_s: float) -> None:
        self._deadline = now + timeout_s
        self._adaptive = False

    def _send_counted(self, now: float, timeout_s: float, message: MavMessage) -> list[MavMessage]:
        """Send ``message`` (a request awaiting an answer), count it and arm the deadline.

        ``timeout_s`` is the spec's timer; with ``config.rtt`` the deadline is
        the RTO with that value as ceiling.
        """
        self._sends += 1
        if self._sends == 1:
            self._first_sent_at = now
        self._sent_at = now
        self._ceiling_s = timeout_s
        self._arm(now, self.config.timer_s(timeout_s))
        self._adaptive = self.config.rtt is not None
        return [message]


class Operation(TableMachine):
    """Base class of :class:`MissionUpload`, :class:`MissionDownload`, ...

    Subclasses define ``STATES`` (with ``IDLE`` and ``DONE``) and ``EVENTS``
    (with ``START``, ``CANCEL``, ``TIMER_RETRY``, ``TIMER_EXHAUSTED``) enums,
    a ``TRANSITIONS`` table and ``_act_<action>(now, msg)`` methods
    returning the messages to send.

    Parameters
    ----------
    target_system, target_component
        MAVLink address of the vehicle (autopilot component, usually 1).
    mission_type
        ``MAV_MISSION_TYPE`` of the operation.
    config
        Timings and retries; defaults to the spec values.
    own_system, own_component
        Address of this GCS.  When given, incoming messages whose
        ``target_system``/``target_component`` is neither this address nor 0
        (broadcast) are ignored.
    on_progress
        Optional callback, called with the new progress each time it grows.
    """

    _REQUIRED_STATES: ClassVar[tuple[str, ...]] = ("IDLE", "DONE")
    _REQUIRED_EVENTS: ClassVar[tuple[str, ...]] = ("START", "CANCEL", "TIMER_RETRY", "TIMER_EXHAUSTED")

    def __init__(
        self,
        *,
        target_system: int,
        target_component: int,
        mission_type: int = MissionType.MISSION,
        config: TransferConfig | None = None,
        own_system: int | None = None,
        own_component: int | None = None,
        on_progress: ProgressCallback | None = None,
    ) -> None:
        for name, value in (("target_system", target_system), ("target_component", target_component)):
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
                raise ValueError(f"{name} must be an int in [0, 255], got {value!r}")
        if config is not None and not isinstance(config, TransferConfig):
            raise ValueError(f"config must be a TransferConfig, got {type(config)!r}")
        self.target_system = target_system
        self.target_component = target_component
        self.mission_type = int(mission_type)
        self.config = config if config is not None else TransferConfig()
        self.own_system = own_system
        self.own_component = own_component
        self._on_progress = on_progress
        self._state = self.STATES["IDLE"]
        self._outcome: TransferOutcome | None = None
        self._progress = 0.0
        self._deadline = None
        self._sends = 0
        self._started = False
        self._opaque_id: int | None = None  # mission id reported with an error ACK
        self._now = 0.0  # ``now`` of the message being classified

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> Enum:
        """Current state (a member of the subclass's ``STATES`` enum)."""
        return self._state

    @property
    def started(self) -> bool:
        """``True`` once :meth:`start` has been called."""
        return self._started

    @property
    def done(self) -> bool:
        """``True`` once the operation has a :attr:`result`."""
        return self._outcome is not None

    @property
    def result(self) -> Result | None:
        """Final :class:`Result`, or ``None`` while running."""
        return None if self._outcome is None else self._outcome.result

    @property
    def outcome(self) -> TransferOutcome | None:
        """Final :class:`TransferOutcome` (result, items, opaque id, detail)."""
        return self._outcome

    @property
    def progress(self) -> float:
        """Progress in [0, 1]; never decreases; 1.0 on success."""
        return self._progress

    def next_deadline(self) -> float | None:
        """Absolute time (``now`` units) at which :meth:`on_timer` must be called."""
        return None if self.done else self._deadline

    # ------------------------------------------------------------------ input
    def start(self, now: float) -> list[MavMessage]:
        """Begin the operation; returns the first message(s) to send."""
        if self._started:
            return []
        self._started = True
        return self._fire(self._start_event(), now, None)

    def on_message(self, msg: MavMessage, now: float) -> list[MavMessage]:
        """Feed one received message; returns the messages to send in reply.

        A finished operation still answers messages showing that the vehicle
        missed its last word (a finished :class:`MissionDownload` re-sends its
        final ``MISSION_ACK`` when the last item comes again).
        """
        if not self._started or not self.accepts(msg):
            return []
        if self.done:
            return self._answer_after_done(msg)
        self._now = now  # for classifiers that look at timing (a duplicate request)
        event = self._classify(msg)
        if event is None:
            return []
        return self._fire(event, now, msg)

    def cancel(self, now: float) -> list[MavMessage]:
        """Abort the operation with :attr:`Result.CANCELLED`."""
        if self.done:
            return []
        self._started = True
        return self._fire(self.EVENTS["CANCEL"], now, None)

    def reject(self, result: Result, detail: str = "") -> None:
        """Finish an operation that was never started, sending nothing.

        Used by :class:`~gcs.protocol.client.MissionClient` for
        :attr:`Result.BUSY`.  Does nothing if the operation already started.
        """
        if self._started:
            return
        self._started = True
        self._finish(result, detail)

    def accepts(self, msg: MavMessage) -> bool:
        """``True`` if ``msg`` comes from the target and concerns this operation."""
        if source_of(msg) != (self.target_system, self.target_component):
            return False
        for field, own in (("target_system", self.own_system), ("target_component", self.own_component)):
            if own is None:
                continue
            value = getattr(msg, field, None)
            if type(value) is not int:  # the parser's fields are plain ints; anything else as int_field reads it
                value = int_field(msg, field)
            if value is not None and value != own and value != 0:
                return False
        kind = getattr(msg, "mission_type", _ABSENT)
        if kind is _ABSENT:
            return True
        return (kind if type(kind) is int else int_field(msg, "mission_type")) == self.mission_type

    # ------------------------------------------------------------ machinery
    def _start_event(self) -> Enum:
        return self.EVENTS["START"]

    def _classify(self, msg: MavMessage) -> Enum | None:
        """Turn an accepted message into an event (``None``: ignore it)."""
        raise NotImplementedError

    def _answer_after_done(self, msg: MavMessage) -> list[MavMessage]:
        """Reply of a finished operation to an accepted message (default: none)."""
        return []

    def _classify_ack(self, msg: MavMessage, accepted: Enum | None) -> Enum | None:
        """``accepted`` for ``MISSION_ACK(ACCEPTED)``, ``EVENTS.ACK_ERROR`` for an error code."""
        code = int_field(msg, "type")
        if code is None:
            return None
        return accepted if code == MAV_MISSION_ACCEPTED else self.EVENTS["ACK_ERROR"]

    def _advance_progress(self, value: float) -> None:
        value = min(1.0, max(0.0, value))
        if value > self._progress:
            self._progress = value
            if self._on_progress is not None:
                self._on_progress(value)

    def _finish(
        self,
        result: Result,
        detail: str = "",
        *,
        items: tuple[MissionItemInt, ...] | None = None,
        opaque_id: int | None = None,
    ) -> None:
        if items is None:
            items = self._outcome_items()
        self._state = self.STATES["DONE"]
        self._deadline = None
        if result is Result.SUCCESS:
            self._advance_progress(1.0)
        self._outcome = TransferOutcome(
            result=result, mission_type=self.mission_type, items=items, opaque_id=opaque_id, detail=detail
        )

    def _outcome_items(self) -> tuple[MissionItemInt, ...]:
        """Items reported when an operation ends without naming them (timeout, cancel, error)."""
        return ()

    def _ack(self, mav_result: int) -> MavMessage:
        """``MISSION_ACK(mav_result)`` to the vehicle for this mission type."""
        return mission_ack(self.target_system, self.target_component, mav_result, self.mission_type)

    # Common actions.
    def _act_cancel_unstarted(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._finish(Result.CANCELLED, "cancelled before start")
        return []

    def _act_send_cancel(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._finish(Result.CANCELLED, "cancelled by the GCS")
        return [self._ack(MAV_MISSION_OPERATION_CANCELLED)]

    def _act_time_out(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._finish(Result.TIMEOUT, f"no answer after {self.config.retries} retries")
        return []

    def _act_fail_from_ack(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        code = int_field(msg, "type")
        assert code is not None
        self._finish(
            result_from_mav_result(code), f"vehicle answered MISSION_ACK type {code}", opaque_id=self._opaque_id
        )
        return []
