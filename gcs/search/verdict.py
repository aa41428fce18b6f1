"""A truthful verdict for a closed-loop run, and the exit status ``fly`` / ``demo`` return for it.

A search that ends at its planned end while a vehicle circled at its last loiter, could not get
its uploads through, or was out of contact for long is not a completed mission: it is
``degraded``, whatever the leader found, and the command exits non-zero so that scripts notice.

=============  =====  ==========================================================================
verdict        exit   meaning
=============  =====  ==========================================================================
``found``      0      the target was detected and nothing degraded the run
``completed``  0      no target given: the N planned segments flown, not degraded
``not_found``  1      the search ended (time cap, no feasible segment) without a detection
``degraded``   3      any vehicle held at its final loiter before the end, had >= K consecutive
                      failed uploads, or lost its link longer than the limit (reasons listed)
``aborted``    1      the operator aborted (RTL)
``cancelled``  130    Ctrl-C / cancellation (vehicles told to loiter)
``failed``     1      the run could not start or continue (no feasible first segment ...)
=============  =====  ==========================================================================

Bad input keeps exit 2 (before any run).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

__all__ = ["EXIT_CODES", "VehicleHealth", "exit_code", "run_verdict"]

EXIT_CODES: Mapping[str, int] = {
    "found": 0,
    "completed": 0,
    "not_found": 1,
    "aborted": 1,
    "failed": 1,
    "degraded": 3,
    "cancelled": 130,
}


@dataclass(frozen=True)
class VehicleHealth:
    """What degrades a run, per vehicle."""

    name: str
    held_at_final_loiter: bool = False
    max_consecutive_upload_failures: int = 0
    link_lost_max_s: float = 0.0


def run_verdict(
    *,
    found: bool,
    end_reason: str,
    has_target: bool,
    vehicles: list[VehicleHealth],
    upload_failure_limit: int,
    link_loss_limit_s: float,
) -> tuple[str, list[str]]:
    """The verdict of a run and the reasons it is degraded (empty unless ``degraded``).

    Examples
    --------
    >>> run_verdict(found=True, end_reason="target detected", has_target=True, vehicles=[
    ...     VehicleHealth("follower_1", link_lost_max_s=42.0)], upload_failure_limit=3, link_loss_limit_s=30.0)
    ('degraded', ['follower_1: link lost for 42 s (limit 30 s)'])
    >>> run_verdict(found=False, end_reason="5 segments flown", has_target=False, vehicles=[],
    ...             upload_failure_limit=3, link_loss_limit_s=30.0)
    ('completed', [])
    """
    reason = end_reason.lower()
    if reason.startswith("cancelled"):
        return "cancelled", []
    if reason.startswith("aborted"):
        return "aborted", []
    reasons: list[str] = []
    for v in vehicles:
        if v.held_at_final_loiter:
            reasons.append(f"{v.name}: held at its final loiter before the end of the run")
        if v.max_consecutive_upload_failures >= upload_failure_limit:
            reasons.append(f"{v.name}: {v.max_consecutive_upload_failures} consecutive failed uploads "
                           f"(limit {upload_failure_limit})")
        if v.link_lost_max_s > link_loss_limit_s:
            reasons.append(f"{v.name}: link lost for {v.link_lost_max_s:.0f} s (limit {link_loss_limit_s:g} s)")
    if reasons:
        return "degraded", reasons
    if found:
        return "found", []
    if reason.startswith("no feasible first") or not reason:
        return "failed", []
    if not has_target and reason.endswith("segments flown"):
        return "completed", []
    return "not_found", []


def exit_code(verdict: str) -> int:
    """Exit status for ``verdict`` (see the module table); 1 for anything unknown."""
    return EXIT_CODES.get(verdict, 1)
