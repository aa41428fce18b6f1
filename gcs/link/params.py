"""Checks of the numbers a :class:`gcs.link.connection.MavLink` is built with (one line naming the field).

Apart from the link module only to keep it under the 500-line limit.
"""

from __future__ import annotations

import math

__all__ = ["check_link_numbers"]


def check_link_numbers(
    system_id: int,
    component_id: int,
    target_component: int,
    target_system: int | None,
    heartbeat_period_s: float,
    lost_after_s: float,
) -> None:
    """Raise ``ValueError`` naming the first field out of range (ids in [0|1, 255], periods > 0)."""
    for field, value, low in (
        ("system_id", system_id, 1),
        ("component_id", component_id, 0),
        ("target_component", target_component, 0),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= 255:
            raise ValueError(f"{field}: expected an int in [{low}, 255], got {value!r}")
    if target_system is not None and (
        isinstance(target_system, bool) or not isinstance(target_system, int) or not 1 <= target_system <= 255
    ):
        raise ValueError(f"target_system: expected None or an int in [1, 255], got {target_system!r}")
    for field, period in (("heartbeat_period_s", heartbeat_period_s), ("lost_after_s", lost_after_s)):
        if isinstance(period, bool) or not isinstance(period, int | float) or not math.isfinite(period):
            raise ValueError(f"{field}: expected a finite number of seconds > 0, got {period!r}")
        if period <= 0:
            raise ValueError(f"{field}: expected a finite number of seconds > 0, got {period!r}")
