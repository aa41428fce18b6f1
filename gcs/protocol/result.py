"""Vocabulary shared by every mission-protocol state machine.

This module holds plain data only: the :class:`Result` of a transfer, the
mapping from wire ``MAV_MISSION_RESULT`` codes, the frozen
:class:`TransferConfig` with the protocol timings, and the frozen
:class:`TransferOutcome` that a finished operation exposes.  Nothing here
knows about sockets, clocks or message objects.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from gcs.protocol.items import MissionItemInt
from gcs.protocol.rtt import RttEstimator

__all__ = [
    "Result",
    "TransferConfig",
    "TransferOutcome",
    "mav_result_from_result",
    "result_from_mav_result",
]

# MAV_MISSION_RESULT wire codes (common.xml); repeated here so this module
# does not need to import a dialect.
_MAV_MISSION_ACCEPTED = 0
_MAV_MISSION_ERROR = 1
_MAV_MISSION_UNSUPPORTED_FRAME = 2
_MAV_MISSION_UNSUPPORTED = 3
_MAV_MISSION_NO_SPACE = 4
_MAV_MISSION_INVALID = 5
_MAV_MISSION_INVALID_PARAM1 = 6
_MAV_MISSION_INVALID_PARAM2 = 7
_MAV_MISSION_INVALID_PARAM3 = 8
_MAV_MISSION_INVALID_PARAM4 = 9
_MAV_MISSION_INVALID_PARAM5_X = 10
_MAV_MISSION_INVALID_PARAM6_Y = 11
_MAV_MISSION_INVALID_PARAM7 = 12
_MAV_MISSION_INVALID_SEQUENCE = 13
_MAV_MISSION_DENIED = 14
_MAV_MISSION_OPERATION_CANCELLED = 15


class Result(Enum):
    """Outcome of one mission operation.

    The first members mirror ``MAV_MISSION_RESULT`` (``SUCCESS`` is
    ``MAV_MISSION_ACCEPTED``); the others are local outcomes that never
    travel on the wire.
    """

    SUCCESS = "success"
    ERROR = "error"
    UNSUPPORTED_FRAME = "unsupported_frame"
    UNSUPPORTED = "unsupported"
    NO_SPACE = "no_space"
    INVALID = "invalid"
    INVALID_PARAM1 = "invalid_param1"
    INVALID_PARAM2 = "invalid_param2"
    INVALID_PARAM3 = "invalid_param3"
    INVALID_PARAM4 = "invalid_param4"
    INVALID_PARAM5_X = "invalid_param5_x"
    INVALID_PARAM6_Y = "invalid_param6_y"
    INVALID_PARAM7 = "invalid_param7"
    INVALID_SEQUENCE = "invalid_sequence"
    DENIED = "denied"
    CANCELLED = "cancelled"
    # Local outcomes.
    TIMEOUT = "timeout"
    PROTOCOL_ERROR = "protocol_error"
    BUSY = "busy"
    CURRENT_INVALID = "current_invalid"
    MISSION_TYPE_MISMATCH = "mission_type_mismatch"

    @property
    def is_success(self) -> bool:
        """``True`` only for :attr:`SUCCESS`."""
        return self is Result.SUCCESS

    @property
    def is_invalid_param(self) -> bool:
        """``True`` for ``INVALID`` and every ``INVALID_PARAM*`` member."""
        return self in _INVALID_FAMILY


_INVALID_FAMILY = frozenset(
    {
        Result.INVALID,
        Result.INVALID_PARAM1,
        Result.INVALID_PARAM2,
        Result.INVALID_PARAM3,
        Result.INVALID_PARAM4,
        Result.INVALID_PARAM5_X,
        Result.INVALID_PARAM6_Y,
        Result.INVALID_PARAM7,
    }
)

_FROM_MAV: dict[int, Result] = {
    _MAV_MISSION_ACCEPTED: Result.SUCCESS,
    _MAV_MISSION_ERROR: Result.ERROR,
    _MAV_MISSION_UNSUPPORTED_FRAME: Result.UNSUPPORTED_FRAME,
    _MAV_MISSION_UNSUPPORTED: Result.UNSUPPORTED,
    _MAV_MISSION_NO_SPACE: Result.NO_SPACE,
    _MAV_MISSION_INVALID: Result.INVALID,
    _MAV_MISSION_INVALID_PARAM1: Result.INVALID_PARAM1,
    _MAV_MISSION_INVALID_PARAM2: Result.INVALID_PARAM2,
    _MAV_MISSION_INVALID_PARAM3: Result.INVALID_PARAM3,
    _MAV_MISSION_INVALID_PARAM4: Result.INVALID_PARAM4,
    _MAV_MISSION_INVALID_PARAM5_X: Result.INVALID_PARAM5_X,
    _MAV_MISSION_INVALID_PARAM6_Y: Result.INVALID_PARAM6_Y,
    _MAV_MISSION_INVALID_PARAM7: Result.INVALID_PARAM7,
    _MAV_MISSION_INVALID_SEQUENCE: Result.INVALID_SEQUENCE,
    _MAV_MISSION_DENIED: Result.DENIED,
    _MAV_MISSION_OPERATION_CANCELLED: Result.CANCELLED,
}

_TO_MAV: dict[Result, int] = {result: code for code, result in _FROM_MAV.items()}


def result_from_mav_result(code: int) -> Result:
    """Map a ``MAV_MISSION_RESULT`` wire code to a :class:`Result`.

    Unknown codes (from a newer dialect or a corrupted message) map to
    :attr:`Result.ERROR` so the caller never has to handle an exception.

    Examples
    --------
    >>> result_from_mav_result(0)
    <Result.SUCCESS: 'success'>
    >>> result_from_mav_result(4)
    <Result.NO_SPACE: 'no_space'>
    >>> result_from_mav_result(200)
    <Result.ERROR: 'error'>
    """
    return _FROM_MAV.get(code, Result.ERROR)


def mav_result_from_result(result: Result) -> int:
    """Map a :class:`Result` back to its ``MAV_MISSION_RESULT`` wire code.

    Local outcomes with no wire equivalent (``TIMEOUT``, ``BUSY``, ...) map to
    ``MAV_MISSION_ERROR`` (1).

    Examples
    --------
    >>> mav_result_from_result(Result.CANCELLED)
    15
    >>> mav_result_from_result(Result.TIMEOUT)
    1
    """
    return _TO_MAV.get(result, _MAV_MISSION_ERROR)


@dataclass(frozen=True, slots=True)
class TransferConfig:
    """Timings and retry budget of the mission protocol.

    Parameters
    ----------
    timeout_s
        How long to wait for the answer that opens or closes a transfer:
        the first request after ``MISSION_COUNT``, the ``MISSION_COUNT``
        after ``MISSION_REQUEST_LIST``, the final ``MISSION_ACK``, the
        ``MISSION_ACK`` after ``MISSION_CLEAR_ALL`` and the
        ``MISSION_CURRENT`` after ``MISSION_SET_CURRENT``.  Spec default 1.5 s.
    item_timeout_s
        How long to wait for a requested item before the request is sent
        again (download on the GCS side, upload on the vehicle side).
        Spec default 0.25 s.
    retries
        How many times a message is sent *again* before the operation gives
        up with :attr:`Result.TIMEOUT` (so ``retries + 1`` sends in total).
        With :attr:`rtt` the re-sends come sooner (and may be more), but the
        operation still gives up only after ``retries + 1`` fixed timers'
        worth of silence, so adapting never gives up earlier than the spec.
    rtt
        Round-trip estimate of the link (one per link, shared by every
        operation on it), or ``None`` for the spec's fixed timers.  With it,
        each timer is ``rtt.rto_s(fixed timer)``: Jacobson/Karels RTO clamped
        to the fixed value as ceiling.
    download_window
        How many ``MISSION_REQUEST_INT`` a download keeps outstanding (5, as
        MAVProxy); 1 is the classic one-at-a-time download.
    upload_push
        With :attr:`rtt`: when the request for the next item does not come
        within an RTO of our item ``i``, send ``i`` and ``i + 1`` again
        unrequested (see :mod:`gcs.protocol.upload`).  Only for vehicles
        that take an unrequested item whose ``seq`` is the one they wait for
        (ArduPilot, the stub); :func:`gcs.mission.transfer.client_for` turns
        it on for ArduPilot heartbeats.
    adaptive_timers
        For the drivers (:func:`gcs.mission.transfer.client_for`): ``True``
        attaches the link's own :class:`~gcs.protocol.rtt.RttEstimator` when
        :attr:`rtt` is ``None``; ``False`` keeps the spec's fixed timers (the
        switch to compare against).  The machines themselves only look at
        :attr:`rtt`.

    Examples
    --------
    >>> TransferConfig().retries
    5
    >>> TransferConfig(timeout_s=0.0)
    Traceback (most recent call last):
    ...
    ValueError: timeout_s must be a finite number > 0, got 0.0
    """

    timeout_s: float = 1.5
    item_timeout_s: float = 0.25
    retries: int = 5
    rtt: RttEstimator | None = field(default=None, compare=False, repr=False)
    download_window: int = 5
    upload_push: bool = False
    adaptive_timers: bool = True

    def __post_init__(self) -> None:
        for name in ("timeout_s", "item_timeout_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number of seconds, got {value!r}")
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) or self.retries < 0:
            raise ValueError(f"retries must be an int >= 0, got {self.retries!r}")
        if self.rtt is not None and not isinstance(self.rtt, RttEstimator):
            raise ValueError(f"rtt must be an RttEstimator or None, got {type(self.rtt)!r}")
        window = self.download_window
        if isinstance(window, bool) or not isinstance(window, int) or not 1 <= window <= 64:
            raise ValueError(f"download_window must be an int in [1, 64], got {window!r}")

    def timer_s(self, ceiling_s: float) -> float:
        """Timer for a request whose spec timer is ``ceiling_s``: the RTO with :attr:`rtt`, else the spec value."""
        return ceiling_s if self.rtt is None else self.rtt.rto_s(ceiling_s)


@dataclass(frozen=True, slots=True)
class TransferOutcome:
    """What a finished operation produced.

    Parameters
    ----------
    result
        The :class:`Result`.
    mission_type
        ``MAV_MISSION_TYPE`` of the operation.
    items
        Downloaded items (download) or the items that were sent (upload);
        empty for clear and set-current.
    opaque_id
        Mission id reported by the vehicle (``MISSION_ACK.opaque_id`` for an
        upload, ``MISSION_COUNT.opaque_id`` for a download), or ``None`` when
        the vehicle or the dialect did not provide one.
    detail
        Short human-readable reason, e.g. ``"ack before all items were
        requested"``; empty on success.
    """

    result: Result
    mission_type: int
    items: tuple[MissionItemInt, ...] = ()
    opaque_id: int | None = None
    detail: str = ""

    @property
    def ok(self) -> bool:
        """``True`` when :attr:`result` is :attr:`Result.SUCCESS`."""
        return self.result is Result.SUCCESS
