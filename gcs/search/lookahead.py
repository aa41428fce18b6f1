"""How much plan to keep uploaded ahead of the leader, and how fast vehicle time runs against the GCS clock.

Pure: fed the leader's reports ``(GCS receive time, vehicle time)`` and the plan + upload time of
each segment (GCS clock), it answers in vehicle seconds.  Why a margin that grows: with uploads of
a growing mission and a loaded CPU (or a high speed-up) a fixed margin can run dry, and a vehicle
then holds at its final loiter.

Examples
--------
>>> la = LookaheadSizer(lookahead_s=300.0, cycles=3.0)
>>> la.lookahead_s()
300.0
>>> for k in range(20):
...     la.leader_report(100.0 + 0.1 * k, 6.0 * k)   # 60 vehicle seconds per GCS second
>>> la.cycle_done(2.5); round(la.lookahead_s(), 6)
450.0
"""

from __future__ import annotations

import collections

__all__ = ["LookaheadSizer"]


class LookaheadSizer:
    """At least ``lookahead_s``, and at least ``cycles`` times the longest recent plan + upload time in vehicle time."""

    def __init__(self, lookahead_s: float, cycles: float, history: int = 5) -> None:
        self.min_s = lookahead_s
        self.cycles = cycles
        self.clock: collections.deque[tuple[float, float]] = collections.deque(maxlen=512)  # (GCS rx, leader time)
        self.cycle_s: collections.deque[float] = collections.deque(maxlen=history)  # plan + upload per segment

    def leader_report(self, rx_s: float, vehicle_s: float) -> None:
        self.clock.append((rx_s, vehicle_s))

    def cycle_done(self, gcs_s: float) -> None:
        self.cycle_s.append(gcs_s)

    def vehicle_time_rate(self) -> float:
        """Vehicle seconds per GCS second, from the leader's recent reports (1 until known)."""
        if len(self.clock) < 2:
            return 1.0
        (w0, t0), (w1, t1) = self.clock[0], self.clock[-1]
        return (t1 - t0) / (w1 - w0) if w1 - w0 > 0.5 and t1 > t0 else 1.0

    def lookahead_s(self) -> float:
        """Plan time to keep uploaded ahead of the leader (vehicle seconds)."""
        cycle = max(self.cycle_s, default=0.0)
        return max(self.min_s, self.cycles * cycle * self.vehicle_time_rate())
