"""Stall detection for the receding-horizon loop, and where to go when it fires (issue 10).

A myopic planner can circle over searched ground while probability stays
unsearched far away.  :class:`StallDetector` watches the remaining mass after
each segment: when it has not dropped by more than ``min_drop_fraction`` of
its value ``window_segments`` segments ago, the loop is stalled and the next
segment is planned toward :func:`heaviest_cluster` (the heaviest of a few
mass-weighted k-means clusters of the remaining belief), recorded in
``plan.json`` as ``stall_recovery_goal_m``.  Pure: no I/O, no global state;
the closed-loop runner can feed it the same masses.

Examples
--------
>>> det = StallDetector(window_segments=2, min_drop_fraction=0.05)
>>> [det.update(m) for m in (1.0, 0.7, 0.5, 0.49, 0.48)]
[False, False, False, False, True]
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from planner.belief import BeliefGrid
from planner.geodesic import weighted_kmeans
from planner.scenario import Scenario

FloatArray = NDArray[np.float64]
STALL_WINDOW_SEGMENTS = 3
STALL_MIN_DROP_FRACTION = 0.02
STALL_CLUSTERS = 8


@dataclass
class StallDetector:
    """Fires when the remaining mass fell by at most ``min_drop_fraction`` over ``window_segments`` segments.

    Feed :meth:`update` the remaining mass after every segment (the first
    call: the prior's mass before any segment); it returns whether the next
    segment should be a stall recovery.
    """

    window_segments: int = STALL_WINDOW_SEGMENTS
    min_drop_fraction: float = STALL_MIN_DROP_FRACTION
    history: list[float] = field(default_factory=list)
    armed: bool = False  # the mass has dropped by more than the fraction since the first record

    def __post_init__(self) -> None:
        if self.window_segments < 1:
            raise ValueError(f"window_segments: expected >= 1, got {self.window_segments}")
        if not 0.0 <= self.min_drop_fraction < 1.0:
            raise ValueError(f"min_drop_fraction: expected in [0, 1), got {self.min_drop_fraction}")

    def update(self, remaining_mass: float) -> bool:
        """Record the mass after a segment; ``True`` when the loop is stalled."""
        self.history.append(float(remaining_mass))
        first = self.history[0]
        self.armed = self.armed or first - float(remaining_mass) > self.min_drop_fraction * first
        return self.stalled

    @property
    def stalled(self) -> bool:
        """Armed once the mass has dropped by more than the fraction since the first record.

        A transit to distant mass (scenario II's first segments) is not a stall.
        """
        n = self.window_segments
        if len(self.history) <= n:
            return False
        if not self.armed:
            return False
        before, now = self.history[-1 - n], self.history[-1]
        return before > 0 and before - now <= self.min_drop_fraction * before


def heaviest_cluster(belief: BeliefGrid, k: int = STALL_CLUSTERS) -> tuple[float, float] | None:
    """Mass-weighted centre of the heaviest of ``k`` weighted k-means clusters of ``belief`` (``None``: empty).

    The centre of the heaviest cluster (not of the whole belief, which for a
    ring lies in its searched middle) is where the most unsearched mass is.

    Examples
    --------
    >>> cells = np.zeros((10, 10)); cells[1, 1] = 0.2; cells[8, 8] = 0.8
    >>> heaviest_cluster(BeliefGrid.from_cells(cells, 1000, 1000, 1), k=2)
    (850.0, 850.0)
    """
    cells = belief.cells()
    if not cells.max(initial=0.0) > 0:
        return None
    ny, nx = cells.shape
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * belief.width_m / nx, (np.arange(ny) + 0.5) * belief.height_m / ny)
    keep = cells > cells.max() * 1e-6
    xy = np.stack([gx[keep], gy[keep]], axis=1)
    centres, mass, _ = weighted_kmeans(xy, cells[keep], min(k, int(keep.sum())))
    j = int(np.argmax(mass))
    return float(centres[j, 0]), float(centres[j, 1])


@dataclass
class StallRecovery:
    """The stall detector plus the goal it sets: what a receding-horizon loop asks before each segment.

    Once the detector fires, the goal (:func:`heaviest_cluster`) is kept until
    the leader is within ``arrive_m`` of it or ``max_segments`` recovery
    segments were planned, so a recovery is not undone by the next ordinary
    segment.  Call :meth:`goal_for_next_segment` before planning a segment and
    :meth:`segment_done` with the remaining mass after it.

    Examples
    --------
    >>> rec = StallRecovery(StallDetector(window_segments=1, min_drop_fraction=0.1), arrive_m=100.0)
    >>> rec.segment_done(1.0); rec.segment_done(0.5)
    >>> cells = np.zeros((4, 4)); cells[3, 3] = 1.0
    >>> b = BeliefGrid.from_cells(cells, 400, 400, 1)
    >>> rec.goal_for_next_segment(b, (50.0, 50.0)) is None
    True
    >>> rec.segment_done(0.49)
    >>> rec.goal_for_next_segment(b, (50.0, 50.0))
    (350.0, 350.0)
    """

    detector: StallDetector = field(default_factory=StallDetector)
    arrive_m: float = 3000.0
    max_segments: int = 6
    goal_m: tuple[float, float] | None = None
    _used: int = 0

    def segment_done(self, remaining_mass: float) -> None:
        """Record the remaining mass after a segment (the first call: before any segment)."""
        self.detector.update(remaining_mass)

    def goal_for_next_segment(self, belief: BeliefGrid, leader_xy_m: tuple[float, float]) -> tuple[float, float] | None:
        """Where the next segment should be drawn to, or ``None`` for an ordinary segment."""
        if self.goal_m is not None:
            far = float(np.hypot(leader_xy_m[0] - self.goal_m[0], leader_xy_m[1] - self.goal_m[1])) > self.arrive_m
            if far and self._used < self.max_segments:
                self._used += 1
                return self.goal_m
            self.goal_m = None
            self.detector.history.clear()  # judge the next stall from here on
        if self.detector.stalled:
            self.goal_m = heaviest_cluster(belief)
            self._used = 1 if self.goal_m is not None else 0
        return self.goal_m


def stall_recovery_for(scenario: Scenario, arrive_m: float) -> StallRecovery | None:
    """The scenario's stall recovery (``planning.stall_*``), ``None`` when switched off (window 0).

    What a closed loop should do (as :func:`planner.search.plan_mission` does)::

        rec = stall_recovery_for(scenario, ctx.waypoint_max_m)
        rec.segment_done(belief0.mass)                 # once, before the first segment
        goal = rec.goal_for_next_segment(belief, (x, y)) if rec else None
        step = plan_segment(..., goal_m=goal)
        rec.segment_done(step.belief.mass)             # after every segment
    """
    pl = scenario.planning
    if pl.stall_window_segments <= 0:
        return None
    return StallRecovery(StallDetector(pl.stall_window_segments, pl.stall_min_drop_fraction), arrive_m=arrive_m)
