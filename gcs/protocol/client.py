"""Clear and set-current operations, and the per-vehicle :class:`MissionClient`.

``MissionClear``: ``MISSION_CLEAR_ALL`` -> ``MISSION_ACK``, re-sent every
``timeout_s`` at most ``retries`` times.

``MissionSetCurrent``: ``MISSION_SET_CURRENT(seq)`` -> ``MISSION_CURRENT``
with that ``seq``, re-sent every ``timeout_s`` at most ``retries`` times.
A ``MISSION_CURRENT`` with another ``seq`` (the vehicle's periodic
broadcast) is ignored and the timer re-sends the request.

:class:`MissionClient` is the facade a driver holds per vehicle: it builds
operations bound to the vehicle's address and runs one at a time (as
MAVSDK's work queue does, but without queueing: starting a second
operation while one runs finishes it at once with :attr:`Result.BUSY`).
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import Enum
from typing import ClassVar, Unpack

from gcs.protocol.base import Operation, ProgressCallback, TargetOptions, TransitionTable
from gcs.protocol.download import MissionDownload
from gcs.protocol.items import MissionItemInt, MissionType
from gcs.protocol.messages import (
    MSG_ID_MISSION_ACK,
    MSG_ID_MISSION_CURRENT,
    MavMessage,
    int_field,
    mission_clear_all,
    mission_set_current,
    msg_id,
)
from gcs.protocol.result import Result, TransferConfig
from gcs.protocol.upload import MissionUpload

__all__ = [
    "CLEAR_TRANSITIONS",
    "REQUEST_TRANSITIONS",
    "SET_CURRENT_TRANSITIONS",
    "ClearEvent",
    "ClearState",
    "MissionClear",
    "MissionClient",
    "MissionSetCurrent",
    "RequestEvent",
    "RequestState",
    "SetCurrentEvent",
    "SetCurrentState",
]


class RequestState(Enum):
    """States of :class:`MissionClear` and :class:`MissionSetCurrent`."""

    IDLE = "idle"
    WAITING = "waiting"  # request sent, waiting for the answer
    DONE = "done"


class RequestEvent(Enum):
    """Inputs of :class:`MissionClear` and :class:`MissionSetCurrent`."""

    START = "start"
    START_INVALID = "start_invalid"  # set-current: seq out of range
    ANSWER = "answer"  # clear: MISSION_ACK(ACCEPTED); set-current: MISSION_CURRENT(seq)
    ACK_ERROR = "ack_error"  # clear: MISSION_ACK with an error code
    TIMER_RETRY = "timer_retry"
    TIMER_EXHAUSTED = "timer_exhausted"
    CANCEL = "cancel"


_S = RequestState
_E = RequestEvent

#: One request, one answer, re-sent every ``timeout_s``.  Both operations are
#: quick and not undoable: cancelling only stops waiting.
REQUEST_TRANSITIONS: TransitionTable = {
    (_S.IDLE, _E.START): (_S.WAITING, "send"),
    (_S.IDLE, _E.START_INVALID): (_S.DONE, "refuse"),
    (_S.IDLE, _E.CANCEL): (_S.DONE, "cancel_unstarted"),
    (_S.WAITING, _E.ANSWER): (_S.DONE, "succeed"),
    (_S.WAITING, _E.ACK_ERROR): (_S.DONE, "fail_from_ack"),
    (_S.WAITING, _E.TIMER_RETRY): (_S.WAITING, "send"),
    (_S.WAITING, _E.TIMER_EXHAUSTED): (_S.DONE, "time_out"),
    (_S.WAITING, _E.CANCEL): (_S.DONE, "cancel_unstarted"),
}

# Names of the time when each operation had its own table.
ClearState = SetCurrentState = RequestState
ClearEvent = SetCurrentEvent = RequestEvent
CLEAR_TRANSITIONS = SET_CURRENT_TRANSITIONS = REQUEST_TRANSITIONS


class _SingleRequest(Operation):
    """One request (``_request``), one expected answer, re-sent every ``timeout_s``."""

    TRANSITIONS: ClassVar[TransitionTable] = REQUEST_TRANSITIONS
    STATES: ClassVar[type[Enum]] = RequestState
    EVENTS: ClassVar[type[Enum]] = RequestEvent

    def _request(self) -> MavMessage:
        raise NotImplementedError

    def _act_send(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        return self._send_counted(now, self.config.timeout_s, self._request())

    def _act_succeed(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._finish(Result.SUCCESS)
        return []


class MissionClear(_SingleRequest):
    """Clear the ``mission_type`` list of one vehicle (sans-IO).

    Takes the keyword arguments of :class:`~gcs.protocol.base.Operation`.
    """

    def _request(self) -> MavMessage:
        return mission_clear_all(self.target_system, self.target_component, self.mission_type)

    def _classify(self, msg: MavMessage) -> Enum | None:
        return self._classify_ack(msg, RequestEvent.ANSWER) if msg_id(msg) == MSG_ID_MISSION_ACK else None


class MissionSetCurrent(_SingleRequest):
    """Make item ``seq`` the vehicle's current MISSION item (sans-IO).

    ``seq`` outside [0, 65535] finishes at once with
    :attr:`Result.CURRENT_INVALID` and sends nothing.  The other keyword
    arguments are those of :class:`~gcs.protocol.base.Operation` but
    ``mission_type`` (always MISSION).
    """

    def __init__(self, seq: int, **options: Unpack[TargetOptions]) -> None:
        super().__init__(mission_type=MissionType.MISSION, **options)
        self.seq = seq

    def _start_event(self) -> Enum:
        valid = isinstance(self.seq, int) and not isinstance(self.seq, bool) and 0 <= self.seq <= 65535
        return RequestEvent.START if valid else RequestEvent.START_INVALID

    def _request(self) -> MavMessage:
        return mission_set_current(self.target_system, self.target_component, self.seq)

    def _classify(self, msg: MavMessage) -> Enum | None:
        if msg_id(msg) == MSG_ID_MISSION_CURRENT and int_field(msg, "seq") == self.seq:
            return RequestEvent.ANSWER
        return None

    def _act_refuse(self, now: float, msg: MavMessage | None) -> list[MavMessage]:
        self._finish(Result.CURRENT_INVALID, f"seq must be an int in [0, 65535], got {self.seq!r}")
        return []


class MissionClient:
    """GCS-side mission client for one vehicle: one operation at a time.

    Parameters
    ----------
    target_system, target_component
        Address of the vehicle's autopilot.
    config
        Timings and retries used by every operation it builds.
    own_system, own_component
        Address of this GCS (optional; enables the target-field filter).

    Examples
    --------
    >>> from gcs.protocol.items import MissionItemInt
    >>> client = MissionClient(target_system=1, target_component=1)
    >>> op = client.upload([MissionItemInt(seq=0, frame=2, command=16)])
    >>> [m.get_type() for m in client.start(op, now=0.0)]
    ['MISSION_COUNT']
    >>> second = client.download()
    >>> client.start(second, now=0.1), second.result
    ([], <Result.BUSY: 'busy'>)
    """

    def __init__(
        self,
        *,
        target_system: int,
        target_component: int = 1,
        config: TransferConfig | None = None,
        own_system: int | None = None,
        own_component: int | None = None,
    ) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.config = config if config is not None else TransferConfig()
        self.own_system = own_system
        self.own_component = own_component
        self._last: Operation | None = None  # running, or finished and not yet replaced

    # ------------------------------------------------------------ builders
    def _target(self, on_progress: ProgressCallback | None = None) -> TargetOptions:
        """Address and config shared by every operation this client builds."""
        return {
            "target_system": self.target_system,
            "target_component": self.target_component,
            "config": self.config,
            "own_system": self.own_system,
            "own_component": self.own_component,
            "on_progress": on_progress,
        }

    def upload(
        self,
        items: Sequence[MissionItemInt],
        *,
        mission_type: int = MissionType.MISSION,
        on_progress: ProgressCallback | None = None,
    ) -> MissionUpload:
        """Build (not start) an upload of ``items``."""
        return MissionUpload(items, mission_type=mission_type, **self._target(on_progress))

    def download(
        self, *, mission_type: int = MissionType.MISSION, on_progress: ProgressCallback | None = None
    ) -> MissionDownload:
        """Build (not start) a download of the ``mission_type`` list."""
        return MissionDownload(mission_type=mission_type, **self._target(on_progress))

    def clear(self, *, mission_type: int = MissionType.MISSION) -> MissionClear:
        """Build (not start) a clear of the ``mission_type`` list."""
        return MissionClear(mission_type=mission_type, **self._target())

    def set_current(self, seq: int) -> MissionSetCurrent:
        """Build (not start) a set-current of MISSION item ``seq``."""
        return MissionSetCurrent(seq, **self._target())

    # ------------------------------------------------------------- running
    @property
    def active(self) -> Operation | None:
        """The running operation, or ``None`` when idle."""
        return None if self._last is None or self._last.done else self._last

    @property
    def busy(self) -> bool:
        """``True`` while an operation runs."""
        return self.active is not None

    def start(self, op: Operation, now: float) -> list[MavMessage]:
        """Start ``op``; if another operation runs, ``op`` ends with :attr:`Result.BUSY`."""
        if op.started:
            return []
        if self.busy:
            op.reject(Result.BUSY, "another mission operation is running on this vehicle")
            return []
        self._last = op
        return op.start(now)

    def on_message(self, msg: MavMessage, now: float) -> list[MavMessage]:
        """Route a received message to the running operation, or else to the last finished one.

        A finished operation only answers messages showing that the vehicle
        missed its final word (a download re-sends its final ``MISSION_ACK``).
        """
        return [] if self._last is None else self._last.on_message(msg, now)

    def on_timer(self, now: float) -> list[MavMessage]:
        """Route a timer expiry to the running operation."""
        op = self.active
        return [] if op is None else op.on_timer(now)

    def next_deadline(self) -> float | None:
        """Deadline of the running operation, or ``None``."""
        op = self.active
        return None if op is None else op.next_deadline()

    def cancel(self, now: float) -> list[MavMessage]:
        """Cancel the running operation (no-op when idle)."""
        op = self.active
        return [] if op is None else op.cancel(now)
