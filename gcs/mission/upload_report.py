"""What a mission upload reports, and how patiently it retries.

:class:`VehicleUploadResult` (per vehicle: status, why, every attempt with its result and
backoff, mismatches, timings) and :class:`FleetUploadResult` are what
:func:`gcs.mission.fleet_upload.upload_and_verify` and
:func:`~gcs.mission.fleet_upload.upload_vehicle` return; :class:`UploadProgress` is what
they stream while running; :class:`RetryPolicy` says how often they retry.  Plain frozen
records with no I/O, apart from the asyncio driver, so the CLI, the web panel and the
closed loop read and print them without importing the transfer machinery.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from gcs.mission.compare import ItemMismatch
from gcs.protocol import MissionItemInt, Result

__all__ = [
    "FleetUploadResult",
    "ProgressHandler",
    "RetryPolicy",
    "TransferAttempt",
    "UploadProgress",
    "VehicleStatus",
    "VehicleUploadResult",
]


class VehicleStatus(Enum):
    """Final status of one vehicle (the value is what the CLI prints)."""

    SUCCESS = "Success"
    NO_SPACE = "NoSpace"
    TIMEOUT = "Timeout"
    MISMATCH = "Mismatch"
    REJECTED = "Rejected"
    NO_LINK = "NoLink"


@dataclass(frozen=True)
class RetryPolicy:
    """How often and how patiently a transfer is retried.

    Parameters
    ----------
    max_attempts : int
        Attempts per transfer, first included (>= 1).
    initial_backoff_s : float
        Wait before the first retry (>= 0).
    backoff_factor : float
        Each further wait is this many times longer (>= 1).
    max_backoff_s : float
        Upper bound of a wait (>= ``initial_backoff_s``).

    Examples
    --------
    >>> [RetryPolicy().backoff_s(k) for k in range(6)]
    [0.5, 1.0, 2.0, 4.0, 8.0, 8.0]
    """

    max_attempts: int = 6
    initial_backoff_s: float = 0.5
    backoff_factor: float = 2.0
    max_backoff_s: float = 8.0

    def __post_init__(self) -> None:
        if isinstance(self.max_attempts, bool) or not isinstance(self.max_attempts, int) or self.max_attempts < 1:
            raise ValueError(f"max_attempts: expected an int >= 1, got {self.max_attempts!r}")
        for name, low in (("initial_backoff_s", 0.0), ("backoff_factor", 1.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite number >= {low:g}, got {value!r}")
            if value < low:
                raise ValueError(f"{name}: expected a finite number >= {low:g}, got {value!r}")
        value = self.max_backoff_s
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ValueError(f"max_backoff_s: expected a finite number >= initial_backoff_s, got {value!r}")
        if value < self.initial_backoff_s:
            raise ValueError(f"max_backoff_s: expected a finite number >= initial_backoff_s, got {value!r}")

    def backoff_s(self, retry_index: int) -> float:
        """Wait before retry number ``retry_index + 1`` (``retry_index`` from 0)."""
        return float(min(self.max_backoff_s, self.initial_backoff_s * self.backoff_factor**retry_index))


@dataclass(frozen=True)
class TransferAttempt:
    """One upload or download attempt.

    Attributes
    ----------
    phase : str
        ``"upload"`` or ``"download"``.
    mission_type : int
        ``MAV_MISSION_TYPE``.
    attempt : int
        1 for the first attempt of this transfer.
    result : Result
        Outcome of the attempt.
    detail : str
        Why it failed (empty on success).
    duration_s : float
        How long the attempt took.
    backoff_s : float
        Wait before the next attempt (0 when none followed).
    """

    phase: str
    mission_type: int
    attempt: int
    result: Result
    detail: str
    duration_s: float
    backoff_s: float = 0.0


@dataclass(frozen=True)
class UploadProgress:
    """Progress event of one vehicle.

    Attributes
    ----------
    index : int
        Position of the vehicle in the fleet.
    name : str
        Vehicle label.
    phase : str
        ``"upload mission"``, ``"download fence"``, ``"retry in 1.0 s (no_space)"``, ``"done"`` ...
    fraction : float
        Overall progress of this vehicle in [0, 1] (may step back on a retry).
    rtt : str
        The link's round-trip estimate (``RttEstimator.summary``, e.g.
        ``"srtt 3.1 ms, rttvar 0.9 ms, rto 20.0 ms ..."``), empty with fixed timers.
    """

    index: int
    name: str
    phase: str
    fraction: float
    rtt: str = ""


#: Receives :class:`UploadProgress` events.
ProgressHandler = Callable[[UploadProgress], None]


@dataclass(frozen=True)
class VehicleUploadResult:
    """What happened to one vehicle.

    Attributes
    ----------
    index, name, url : int, str, str
        Which vehicle.
    system_id : int or None
        Its MAVLink system id (``None`` if it never answered).
    status : VehicleStatus
        Final status.
    detail : str
        Why, for anything but success.
    mission_count, fence_count : int
        Items sent per list (``fence_count`` 0 without fence).
    attempts : tuple of TransferAttempt
        Every upload/download attempt, in order.
    mismatches : tuple of ItemMismatch
        First differences found by the verification (at most 20).
    notes : tuple of str
        Remarks on a success, e.g. a lost final ``MISSION_ACK`` settled by download.
    downloaded_mission, downloaded_fence : tuple of MissionItemInt
        Lists read back from the vehicle (empty if not verified).
    link_wait_s, upload_s, verify_s, total_s : float
        Wall time spent waiting for the first heartbeat, uploading (retries,
        backoffs and a download settling a lost final ACK included),
        verifying, and in all.
    rtt : str
        The link's round-trip estimate at the end (empty with fixed timers).
    """

    index: int
    name: str
    url: str
    system_id: int | None
    status: VehicleStatus
    detail: str
    mission_count: int
    fence_count: int
    attempts: tuple[TransferAttempt, ...] = ()
    mismatches: tuple[ItemMismatch, ...] = ()
    notes: tuple[str, ...] = ()
    downloaded_mission: tuple[MissionItemInt, ...] = ()
    downloaded_fence: tuple[MissionItemInt, ...] = ()
    link_wait_s: float = 0.0
    upload_s: float = 0.0
    verify_s: float = 0.0
    total_s: float = 0.0
    verified: bool = False
    rtt: str = ""

    @property
    def ok(self) -> bool:
        """``True`` when uploaded and verified."""
        return self.status is VehicleStatus.SUCCESS

    @property
    def upload_retries(self) -> int:
        """Upload attempts beyond the first, over all lists."""
        return sum(1 for a in self.attempts if a.phase == "upload" and a.attempt > 1)

    def summary(self) -> str:
        """One line, e.g. ``"NoSpace after 5 retries: vehicle answered MISSION_ACK type 4"``."""
        retries = self.upload_retries
        if self.ok:
            lists = f"{self.mission_count} mission items"
            if self.fence_count:
                lists += f" + {self.fence_count} fence items"
            extra = []
            if retries:
                causes = [a.result.value for a in self.attempts if a.phase == "upload" and a.backoff_s > 0.0]
                word = "retry" if retries == 1 else "retries"
                extra.append(f"{retries} {word}" + (f" after {', '.join(causes)}" if causes else ""))
            extra.extend(self.notes)
            tail = f" ({'; '.join(extra)})" if extra else ""
            done = "uploaded and verified" if self.verified else "uploaded (not read back)"
            return f"Success: {lists} {done}{tail}"
        head = self.status.value
        if retries:
            head += f" after {retries} {'retry' if retries == 1 else 'retries'}"
        return f"{head}: {self.detail}" if self.detail else head


@dataclass(frozen=True)
class FleetUploadResult:
    """Results of :func:`upload_and_verify`.

    Attributes
    ----------
    vehicles : tuple of VehicleUploadResult
        In link order.
    elapsed_s : float
        Wall time of the whole fleet upload.
    """

    vehicles: tuple[VehicleUploadResult, ...]
    elapsed_s: float

    @property
    def ok(self) -> bool:
        """``True`` when every vehicle succeeded."""
        return all(v.ok for v in self.vehicles)

    @property
    def failed(self) -> tuple[VehicleUploadResult, ...]:
        """The vehicles that did not succeed."""
        return tuple(v for v in self.vehicles if not v.ok)
