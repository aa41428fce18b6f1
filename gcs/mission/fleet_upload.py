"""Upload the missions (and fences) of a fleet concurrently, then verify them by download.

:func:`upload_and_verify` runs one :func:`upload_vehicle` per link with
``asyncio.gather``.  Per vehicle:

1. wait for the vehicle's heartbeat (``heartbeat_timeout_s``);
2. upload the MISSION list, then the FENCE list if given.  A failed attempt
   whose :class:`~gcs.protocol.Result` is transient (``NO_SPACE`` - ArduPlane
   answers ``MISSION_COUNT`` so while its storage boots -, ``TIMEOUT``,
   ``DENIED``, ``CANCELLED``, ``ERROR``, ``BUSY``, ``PROTOCOL_ERROR``) is
   retried after an exponential backoff (:class:`RetryPolicy`); a
   ``TIMEOUT`` after every item was sent (only the final ``MISSION_ACK`` went
   missing: pymavlink 2.4.50 has no ``opaque_id`` to check) is settled by a
   download first;
3. download every list again and compare it item by item with what was sent
   (:func:`gcs.mission.compare.compare_items`: the float32-rounded value sent
   or the form an autopilot stores it in - ArduPilot's frame, centimetre and
   integer-parameter normalisations, table in that module).  ``current`` is
   not compared by default (ArduPilot reports its own current item); item 0
   is the vehicle's own home on ArduPilot, so by default (``compare_home=None``)
   its position is compared only when the heartbeat is not ArduPilot's.

Each vehicle gets an explicit :class:`VehicleUploadResult` (status, why,
attempts with their results and backoffs, mismatches, timings); the fleet a
:class:`FleetUploadResult`.  Progress goes to an optional callback as
:class:`UploadProgress` events.  Those records and :class:`RetryPolicy` live in
:mod:`gcs.mission.upload_report`; this module is the asyncio driver that fills them.

Examples
--------
>>> from gcs.protocol import MissionItemInt, quantize_item
>>> sent = [MissionItemInt(seq=0, frame=6, command=16, param2=0.1, x=-353632620, y=1491652370, z=100.0)]
>>> compare_items(sent, [quantize_item(sent[0])])
()
>>> RetryPolicy(initial_backoff_s=1.0).backoff_s(2)
4.0
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Sequence

from gcs.link.connection import LinkError, MavLink
from gcs.link.state import LinkState
from gcs.mission.compare import ItemMismatch, compare_items
from gcs.mission.transfer import client_for, link_rtt, run_operation
from gcs.mission.upload_report import (
    FleetUploadResult,
    ProgressHandler,
    RetryPolicy,
    TransferAttempt,
    UploadProgress,
    VehicleStatus,
    VehicleUploadResult,
)
from gcs.protocol import (
    MissionItemInt,
    MissionType,
    MissionUpload,
    Result,
    TransferConfig,
    TransferOutcome,
)

__all__ = [
    "DEFAULT_DOWNLOAD_CONFIG",
    "upload_and_verify",
    "upload_vehicle",
]

#: Downloads re-request an item up to 10 times (the spec's 5 fail a 200-item
#: download about one time in three at 20 % loss each way).
DEFAULT_DOWNLOAD_CONFIG = TransferConfig(timeout_s=1.5, item_timeout_s=0.25, retries=10)

_RETRYABLE = frozenset(
    {
        Result.NO_SPACE,
        Result.TIMEOUT,
        Result.DENIED,
        Result.CANCELLED,
        Result.ERROR,
        Result.BUSY,
        Result.PROTOCOL_ERROR,
    }
)
_MAX_MISMATCHES = 20
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
_TYPE_NAMES = {
    int(MissionType.MISSION): "mission",
    int(MissionType.FENCE): "fence",
    int(MissionType.RALLY): "rally",
}




# --------------------------------------------------------------------------- one vehicle


class _VehicleRun:
    """State of one vehicle's upload-and-verify run."""

    def __init__(
        self,
        link: MavLink,
        index: int,
        name: str,
        lists: list[tuple[int, tuple[MissionItemInt, ...]]],
        upload_config: TransferConfig | None,
        download_config: TransferConfig,
        retry: RetryPolicy,
        compare_current: bool,
        compare_home: bool | None,
        heartbeat_timeout_s: float,
        on_progress: ProgressHandler | None,
    ) -> None:
        self.link = link
        self.index = index
        self.name = name
        self.lists = lists
        self.upload_config = upload_config
        self.download_config = download_config
        self.retry = retry
        self.compare_current = compare_current
        self.compare_home = compare_home
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.on_progress = on_progress
        self.attempts: list[TransferAttempt] = []
        self.downloaded: dict[int, tuple[MissionItemInt, ...]] = {}
        self.loop = asyncio.get_running_loop()
        self.notes: list[str] = []
        self.no_space_final_above: int | None = None
        self.t0 = self.loop.time()
        self.t_link: float | None = None
        self.t_upload: float | None = None
        # Progress weights: each list is uploaded and downloaded once (+1 so empty lists count).
        self._weights = {t: len(items) + 1 for t, items in lists}
        self._total = 2.0 * sum(self._weights.values())
        self._done_weight = 0.0
        self._rtt_text, self._rtt_at = "", -math.inf

    # ------------------------------------------------------------- progress
    def report(self, phase: str, fraction_of_step: float = 0.0, step_weight: float = 0.0) -> None:
        if self.on_progress is None:
            return
        fraction = min(1.0, (self._done_weight + fraction_of_step * step_weight) / self._total)
        try:
            self.on_progress(UploadProgress(self.index, self.name, phase, fraction, self.rtt_summary()))
        except Exception:  # a broken progress bar must not break the upload
            pass

    def rtt_summary(self) -> str:
        """The link's round-trip estimate, when the transfers use it (formatted at most every 0.5 s)."""
        now = self.loop.time()
        if now >= self._rtt_at or not self._rtt_text.startswith("srtt"):
            adaptive = any(c.adaptive_timers for c in (self.upload_config or TransferConfig(), self.download_config))
            self._rtt_text = link_rtt(self.link).summary() if adaptive else ""
            self._rtt_at = now + 0.5
        return self._rtt_text

    def _final_rtt(self) -> str:
        self._rtt_at = -math.inf
        return self.rtt_summary()

    def step_reporter(self, phase: str, weight: float) -> Callable[[float], None]:
        def report(progress: float) -> None:
            self.report(phase, progress, weight)

        return report

    def step_done(self, weight: float) -> None:
        self._done_weight += weight

    # -------------------------------------------------------------- results
    def result(
        self, status: VehicleStatus, detail: str, mismatches: Sequence[ItemMismatch] = (), verified: bool = False
    ) -> VehicleUploadResult:
        now = self.loop.time()
        t_link = self.t_link if self.t_link is not None else now
        t_upload = self.t_upload if self.t_upload is not None else now
        counts = {t: len(items) for t, items in self.lists}
        return VehicleUploadResult(
            index=self.index,
            name=self.name,
            url=str(self.link.url),
            system_id=self.link.target_system,
            status=status,
            detail=detail,
            mission_count=counts.get(int(MissionType.MISSION), 0),
            fence_count=counts.get(int(MissionType.FENCE), 0),
            attempts=tuple(self.attempts),
            mismatches=tuple(mismatches),
            notes=tuple(self.notes),
            downloaded_mission=self.downloaded.get(int(MissionType.MISSION), ()),
            downloaded_fence=self.downloaded.get(int(MissionType.FENCE), ()),
            link_wait_s=t_link - self.t0,
            upload_s=t_upload - t_link,
            verify_s=now - t_upload if self.t_upload is not None else 0.0,
            total_s=now - self.t0,
            verified=verified,
            rtt=self._final_rtt(),
        )

    # ---------------------------------------------------------------- steps
    async def ensure_link(self) -> str | None:
        """``None`` when the vehicle is heard, else why not."""
        if self.link.is_up and self.link.target_system is not None:
            return None
        try:
            await self.link.wait_heartbeat(self.heartbeat_timeout_s)
        except LinkError:
            state = self.link.state
            what = "lost" if state is LinkState.LOST else "never heard"
            return f"vehicle heartbeat {what}: none within {self.heartbeat_timeout_s:g} s on {self.link.url}"
        return None

    async def backoff(self, attempt: TransferAttempt, retry_index: int) -> float:
        wait = self.retry.backoff_s(retry_index)
        self.attempts[-1] = TransferAttempt(
            attempt.phase, attempt.mission_type, attempt.attempt, attempt.result, attempt.detail,
            attempt.duration_s, wait,
        )  # fmt: skip
        self.report(f"retry in {wait:g} s ({attempt.result.value})")
        await asyncio.sleep(wait)
        return wait

    async def download(self, mission_type: int) -> tuple[TransferOutcome, str]:
        """Download with retries; ``(outcome, reason)``, reason empty on success."""
        weight = self._weights[mission_type]
        phase = f"download {_TYPE_NAMES.get(mission_type, str(mission_type))}"
        outcome: TransferOutcome | None = None
        for k in range(self.retry.max_attempts):
            why = await self.ensure_link()
            if why is not None:
                return TransferOutcome(Result.TIMEOUT, mission_type, detail=why), why
            op = client_for(self.link, self.download_config).download(mission_type=mission_type)
            start = self.loop.time()
            self.report(phase, 0.0, weight)
            outcome = await run_operation(self.link, op, on_progress=self.step_reporter(phase, weight))
            detail = "" if outcome.ok else self.explain(outcome, None)
            self.attempts.append(
                TransferAttempt("download", mission_type, k + 1, outcome.result, detail, self.loop.time() - start)
            )
            if outcome.ok:
                return outcome, ""
            if outcome.result not in _RETRYABLE or k + 1 == self.retry.max_attempts:
                return outcome, detail
            await self.backoff(self.attempts[-1], k)
        assert outcome is not None
        return outcome, self.explain(outcome, None)

    async def upload(self, mission_type: int, items: tuple[MissionItemInt, ...]) -> tuple[Result, str]:
        """Upload with retries; ``(result, reason)``."""
        weight = self._weights[mission_type]
        phase = f"upload {_TYPE_NAMES.get(mission_type, str(mission_type))}"
        result, detail = Result.TIMEOUT, ""
        for k in range(self.retry.max_attempts):
            why = await self.ensure_link()
            if why is not None:
                return Result.TIMEOUT, why
            op = client_for(self.link, self.upload_config).upload(items, mission_type=mission_type)
            start = self.loop.time()
            self.report(phase, 0.0, weight)
            outcome = await run_operation(self.link, op, on_progress=self.step_reporter(phase, weight))
            result = outcome.result
            detail = "" if outcome.ok else self.explain(outcome, op)
            self.attempts.append(
                TransferAttempt("upload", mission_type, k + 1, result, detail, self.loop.time() - start)
            )
            if outcome.ok:
                return Result.SUCCESS, ""
            if result is Result.TIMEOUT and op.all_items_sent:
                # Only the final MISSION_ACK is missing: the vehicle may hold the new list.
                got, why = await self.download(mission_type)
                if got.ok and not self.mismatches(mission_type, items, got.items):
                    self.downloaded[mission_type] = got.items
                    what = _TYPE_NAMES.get(mission_type, str(mission_type))
                    self.notes.append(f"final MISSION_ACK of the {what} lost; the download matches")
                    return Result.SUCCESS, ""
            if (
                result is Result.NO_SPACE
                and mission_type == int(MissionType.MISSION)
                and self.no_space_final_above is not None
                and len(items) > self.no_space_final_above
            ):
                return result, (f"{detail}; {self.no_space_final_above} items were accepted before, so "
                                f"{len(items)} is over the vehicle's capacity (not retried)")
            if result not in _RETRYABLE or k + 1 == self.retry.max_attempts:
                return result, detail
            await self.backoff(self.attempts[-1], k)
        return result, detail

    def mismatches(
        self, mission_type: int, sent: Sequence[MissionItemInt], got: Sequence[MissionItemInt]
    ) -> tuple[ItemMismatch, ...]:
        if not sent and not got:
            return ()
        compare_home = self.compare_home
        if compare_home is None:  # ArduPilot reports its own home as item 0
            hb = self.link.heartbeat
            compare_home = hb is None or hb.autopilot != MAV_AUTOPILOT_ARDUPILOTMEGA
        found = compare_items(sent, got, compare_current=self.compare_current, compare_home=compare_home)
        if found and found[0].field == "count":
            return (ItemMismatch(mission_type, None, "count", found[0].expected, found[0].got),)
        return found

    def explain(self, outcome: TransferOutcome, op: MissionUpload | None) -> str:
        """Human-readable reason of a failed attempt."""
        reasons = [outcome.detail] if outcome.detail else []
        if outcome.result is Result.TIMEOUT:
            if self.link.state is LinkState.LOST:
                reasons.append("vehicle heartbeat lost")
            if op is not None:
                if op.progress <= 0.0:
                    reasons.append("the vehicle never requested an item after MISSION_COUNT")
                elif op.all_items_sent:
                    reasons.append("every item was sent but the final MISSION_ACK never came")
                else:
                    sent = round(op.progress * (op.count + 1))
                    reasons.append(f"transfer stalled after {sent} of {op.count} items")
        elif outcome.result is Result.NO_SPACE:
            reasons.append("vehicle refused MISSION_COUNT with NO_SPACE (storage not ready, or list too long)")
        return "; ".join(reasons) if reasons else outcome.result.value


async def upload_vehicle(
    link: MavLink,
    mission: Sequence[MissionItemInt],
    fence: Sequence[MissionItemInt] | None = None,
    *,
    index: int = 0,
    name: str | None = None,
    upload_config: TransferConfig | None = None,
    download_config: TransferConfig | None = None,
    retry: RetryPolicy | None = None,
    verify: bool = True,
    compare_current: bool = False,
    compare_home: bool | None = None,
    heartbeat_timeout_s: float = 10.0,
    on_progress: ProgressHandler | None = None,
    no_space_final_above: int | None = None,
) -> VehicleUploadResult:
    """Upload (with retries) and verify one vehicle's mission and optional fence.

    Parameters
    ----------
    link : MavLink
        Open link to the vehicle.
    mission : sequence of MissionItemInt
        MISSION items (seq 0 = home for ArduPilot).
    fence : sequence of MissionItemInt, optional
        FENCE items; ``None`` leaves the vehicle's fence alone.
    index, name
        Position and label used in progress events and the result.
    upload_config, download_config : TransferConfig, optional
        Protocol timings; defaults: the spec values for uploads,
        :data:`DEFAULT_DOWNLOAD_CONFIG` for downloads.
    retry : RetryPolicy, optional
        Attempts and backoff per transfer.
    verify : bool
        Download and compare after the upload.
    compare_current : bool
        See :func:`compare_items`.
    compare_home : bool or None
        Compare MISSION item 0 (home) in full; ``None``: unless the vehicle's
        heartbeat says ArduPilot, which reports its own home there.
    heartbeat_timeout_s : float
        How long to wait for the vehicle's heartbeat before each attempt.
    on_progress : callable, optional
        Receives :class:`UploadProgress`.
    no_space_final_above : int, optional
        Most items this vehicle has accepted before.  ``NO_SPACE`` is transient while ArduPlane
        boots, so it is retried; but a MISSION list longer than this refused with ``NO_SPACE`` is
        over the vehicle's capacity: not retried (status ``NoSpace`` at once).
    """
    lists: list[tuple[int, tuple[MissionItemInt, ...]]] = [(int(MissionType.MISSION), tuple(mission))]
    if fence is not None:
        lists.append((int(MissionType.FENCE), tuple(fence)))
    run = _VehicleRun(
        link,
        index,
        name if name is not None else link.name,
        lists,
        upload_config,
        download_config if download_config is not None else DEFAULT_DOWNLOAD_CONFIG,
        retry if retry is not None else RetryPolicy(),
        compare_current,
        compare_home,
        heartbeat_timeout_s,
        on_progress,
    )
    run.no_space_final_above = no_space_final_above
    why = await run.ensure_link()
    if why is not None:
        run.report("no link")
        return run.result(VehicleStatus.NO_LINK, why)
    run.t_link = run.loop.time()
    for mission_type, items in lists:
        result, detail = await run.upload(mission_type, items)
        if result is not Result.SUCCESS:
            run.report(f"failed: {result.value}")
            return run.result(_status_of(result), detail)
        run.step_done(run._weights[mission_type])
    run.t_upload = run.loop.time()
    if not verify:
        run.report("done", 1.0, run._total)
        return run.result(VehicleStatus.SUCCESS, "")
    found: list[ItemMismatch] = []
    for mission_type, items in lists:
        got = run.downloaded.get(mission_type)
        if got is None:
            outcome, reason = await run.download(mission_type)
            if not outcome.ok:
                run.report(f"failed: {outcome.result.value}")
                return run.result(_status_of(outcome.result), f"verification download failed: {reason}")
            got = outcome.items
            run.downloaded[mission_type] = got
        run.step_done(run._weights[mission_type])
        found.extend(run.mismatches(mission_type, items, got))
    if found:
        run.report("mismatch")
        detail = f"{len(found)} differences, first: {found[0]}"
        return run.result(VehicleStatus.MISMATCH, detail, found[:_MAX_MISMATCHES])
    run.report("done", 1.0, run._total)
    return run.result(VehicleStatus.SUCCESS, "", verified=True)


def _status_of(result: Result) -> VehicleStatus:
    if result is Result.NO_SPACE:
        return VehicleStatus.NO_SPACE
    if result in (Result.TIMEOUT, Result.CANCELLED, Result.BUSY):
        return VehicleStatus.TIMEOUT
    return VehicleStatus.REJECTED


async def upload_and_verify(
    links: Sequence[MavLink],
    missions: Sequence[Sequence[MissionItemInt]],
    fences: Sequence[Sequence[MissionItemInt] | None] | None = None,
    *,
    names: Sequence[str] | None = None,
    upload_config: TransferConfig | None = None,
    download_config: TransferConfig | None = None,
    retry: RetryPolicy | None = None,
    verify: bool = True,
    compare_current: bool = False,
    compare_home: bool | None = None,
    heartbeat_timeout_s: float = 10.0,
    on_progress: ProgressHandler | None = None,
) -> FleetUploadResult:
    """Upload ``missions[i]`` (and ``fences[i]``) to ``links[i]`` concurrently and verify them.

    Parameters are those of :func:`upload_vehicle`, one entry per vehicle for
    ``missions``, ``fences`` and ``names``.

    Raises
    ------
    ValueError
        If ``missions``, ``fences`` or ``names`` does not have one entry per link.
    """
    n = len(links)
    if len(missions) != n:
        raise ValueError(f"missions: expected {n} lists (one per link), got {len(missions)}")
    if fences is not None and len(fences) != n:
        raise ValueError(f"fences: expected {n} lists (one per link), got {len(fences)}")
    if names is not None and len(names) != n:
        raise ValueError(f"names: expected {n} names (one per link), got {len(names)}")
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    results = await asyncio.gather(
        *(
            upload_vehicle(
                link,
                missions[i],
                None if fences is None else fences[i],
                index=i,
                name=None if names is None else names[i],
                upload_config=upload_config,
                download_config=download_config,
                retry=retry,
                verify=verify,
                compare_current=compare_current,
                compare_home=compare_home,
                heartbeat_timeout_s=heartbeat_timeout_s,
                on_progress=on_progress,
            )
            for i, link in enumerate(links)
        )
    )
    return FleetUploadResult(tuple(results), loop.time() - t0)
