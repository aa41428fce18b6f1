"""A bounded mission on the vehicle: a rolling window re-based while the vehicle flies it.

Why this scheme (ArduPilot, read in ``AP_Mission.cpp``, ``MissionItemProtocol.cpp``,
``MissionItemProtocol_Waypoints.cpp``, ``GCS_Common.cpp`` and ArduPlane's ``commands_logic.cpp``)
------------------------------------------------------------------------------------------------
* An upload is written **into the live mission, item by item, as it arrives**: ``MISSION_COUNT``
  truncates the stored list to the new count at once (``AP_Mission::truncate``), then every
  ``MISSION_ITEM_INT`` replaces (``replace_cmd``) or appends (``add_cmd``) its slot.  There is no
  staging area and no atomic swap.
* The command being flown is **cached in RAM** (``_nav_cmd``): replacing its slot "will have no
  effect until the command is restarted"; the index is kept.  Only when that command completes
  does ``advance_current_nav_cmd`` read the *next slot from storage* - an old item, a new one, or,
  if the list was truncated below it, nothing: the mission completes and ArduPlane's
  ``exit_mission_callback`` switches to **RTL** ("Mission complete, changing mode to RTL").
* ``MISSION_SET_CURRENT`` (``set_current_cmd``) starts that item now, and ArduPlane's override
  clears ``next_wp_crosstrack``: the aircraft flies from where it is straight to the item.
* ``MISSION_WRITE_PARTIAL_LIST`` exists for waypoints, but it only *replaces* a range
  (``end_index <= count``): it never shortens the list, so it cannot bound it.

So re-basing in one upload (drop the flown items, current item moves from ``c`` to ``c'``) is
unsafe on ArduPlane: if the vehicle finishes its leg during the upload it reads slot ``c + 1``,
which may already hold an item ``c - c'`` further along (a skip), or lie beyond the truncated
count (RTL).  The scheme used here needs two uploads, each of which leaves every slot the vehicle
can reach during it unchanged:

1. **bridge**: the list on the vehicle, same length (nothing truncated), with the *rest* of its
   mission (from the NAV item before the current one, so the current leg keeps its start) copied
   over already flown slots ``1 .. prefix_end - 1``.  Every slot from the current one on is
   re-sent unchanged, so whatever the vehicle does during the upload it continues its plan.
   Possible only when the rest fits in the flown part (``prefix_end <= current seq``).
2. ``MISSION_SET_CURRENT`` to the copy of the item the vehicle is flying (old seq minus
   ``dropped``); the GCS waits until the vehicle is not about to reach that item, so it is not
   sent back to a waypoint it has just passed.
3. **window**: home + the rest + the new segment + final loiter.  Its first ``prefix_end - 1``
   slots equal the bridge's, so the vehicle (flying there now) again sees no change; the
   truncation only removes slots beyond ``prefix_end`` it cannot reach before the upload ends
   (the rest ends with the old final loiter, which it can only leave by ``MISSION_SET_CURRENT``).

Between the bridge and the end of the window upload, a reported seq below ``prefix_end`` is in the
new numbering and one at or above it in the old one (:class:`SeqMap`), so progress along the plan
(the *absolute* index, ``seq + items dropped so far``) never goes back because of a re-base.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from gcs.protocol.items import MissionItemInt

__all__ = ["Roll", "SeqMap", "fit", "is_nav", "plan_roll", "renumber"]

#: MAV_CMD ids below this are NAV commands (ArduPilot's ``is_nav_cmd``: ``id <= MAV_CMD_NAV_LAST``).
_MAV_CMD_NAV_LAST = 95


def is_nav(item: MissionItemInt) -> bool:
    """``True`` for NAV commands (waypoint, loiter, takeoff ...), which the vehicle flies one at a time."""
    return int(item.command) <= _MAV_CMD_NAV_LAST


def renumber(items: Sequence[MissionItemInt], first: int = 0) -> list[MissionItemInt]:
    """``items`` with ``seq`` set to ``first``, ``first + 1``, ..."""
    return [it if it.seq == first + k else replace(it, seq=first + k) for k, it in enumerate(items)]


@dataclass(frozen=True)
class Roll:
    """How to replace a mission by a shorter one while it is flown (see the module docstring).

    Attributes
    ----------
    bridge : tuple of MissionItemInt
        Step 1: as long as the list on the vehicle; slots ``>= prefix_end`` unchanged.
    window : tuple of MissionItemInt
        Step 3: the bounded list (home, the rest of the mission, the new items).
    dropped : int
        Items removed in front: a vehicle seq ``s >= prefix_end`` becomes ``s - dropped``.
    prefix_end : int
        The rest of the mission sits in slots ``1 .. prefix_end - 1`` of both lists.
    """

    bridge: tuple[MissionItemInt, ...]
    window: tuple[MissionItemInt, ...]
    dropped: int
    prefix_end: int

    def new_seq(self, old_seq: int) -> int:
        """The window seq of what is at ``old_seq`` on the vehicle before the roll.

        Examples
        --------
        >>> Roll((), (), dropped=7, prefix_end=5).new_seq(9)
        2
        """
        if old_seq < self.dropped + 1:
            raise ValueError(f"old_seq: expected >= {self.dropped + 1} (the kept rest), got {old_seq}")
        return old_seq - self.dropped


def plan_roll(
    onboard: Sequence[MissionItemInt],
    wanted: Sequence[MissionItemInt],
    current_seq: int,
    capacity: int,
) -> Roll | str:
    """A :class:`Roll` that puts ``wanted`` on the vehicle within ``capacity`` items, or why not.

    Parameters
    ----------
    onboard : sequence of MissionItemInt
        The list the vehicle holds (seq = index; item 0 home, the last its final loiter).
    wanted : sequence of MissionItemInt
        The list it should hold in the same numbering: ``onboard`` without its last item, then the
        new items (the appended segment and a new final loiter), possibly longer than ``capacity``.
    current_seq : int
        The vehicle's current item (``MISSION_CURRENT``), a NAV item of ``onboard``.
    capacity : int
        Most items the vehicle may hold (>= 3).

    Returns
    -------
    Roll or str
        The roll (its window cut by :func:`fit` when the rest plus the new items exceed
        ``capacity``), or one line saying why none is possible now (the vehicle has not flown far
        enough for the bridge, or the rest alone fills the capacity).

    Examples
    --------
    >>> wp = [MissionItemInt(seq=k, frame=6, command=16, x=k) for k in range(10)]
    >>> r = plan_roll(wp, wp + [MissionItemInt(seq=10, frame=6, command=16, x=10)], current_seq=7, capacity=8)
    >>> [it.x for it in r.window], r.dropped, r.prefix_end, r.new_seq(7)
    ([0, 6, 7, 8, 9, 10], 5, 5, 2)
    >>> [it.x for it in r.bridge]
    [0, 6, 7, 8, 9, 5, 6, 7, 8, 9]
    """
    if capacity < 3:
        raise ValueError(f"capacity: expected >= 3 items, got {capacity}")
    n_on = len(onboard)
    if not 1 <= current_seq < n_on:
        return f"current item {current_seq} is not in the {n_on}-item mission on the vehicle"
    if list(wanted[: n_on - 1]) != list(onboard[: n_on - 1]):
        raise ValueError("wanted: expected the onboard mission (without its final item) followed by new items")
    # keep from the NAV item before the current one: the leg being flown keeps its start
    p = next((k for k in range(current_seq - 1, 0, -1) if is_nav(onboard[k])), 0)
    if p <= 1:
        return f"nothing flown to drop yet (current item {current_seq})"
    dropped = p - 1
    prefix_end = 1 + n_on - p
    if prefix_end > capacity - 1:
        return (f"the rest of the mission alone needs {prefix_end} items, more than the capacity of {capacity} "
                "leaves room for")
    window = fit(renumber([wanted[0], *wanted[p:]]), capacity)
    if prefix_end > current_seq:
        return (f"the rest of the mission ({n_on - p} items) does not fit in the {current_seq - 1} "
                "flown slots yet")
    bridge = [onboard[0], *renumber(onboard[p:], 1), *onboard[prefix_end:]]
    return Roll(tuple(bridge), tuple(window), dropped, prefix_end)


def fit(items: Sequence[MissionItemInt], capacity: int) -> list[MissionItemInt]:
    """``items`` cut to at most ``capacity`` items: up to the last NAV item that fits, then a copy of the
    final item (the mission's ``NAV_LOITER_UNLIM``) moved onto it, where the vehicle would hold.

    The rest is sent once the window can roll on; a vehicle normally never reaches that loiter.

    Examples
    --------
    >>> wp = [MissionItemInt(seq=k, frame=6, command=16 if k % 3 else 178, x=k) for k in range(9)]
    >>> loiter = MissionItemInt(seq=9, frame=6, command=17, x=9)
    >>> [(it.command, it.x) for it in fit([*wp, loiter], 6)]
    [(178, 0), (16, 1), (16, 2), (178, 3), (16, 4), (17, 4)]
    """
    if len(items) <= capacity:
        return list(items)
    cut = list(items[: capacity - 1])
    last = next((k for k in range(len(cut) - 1, 0, -1) if is_nav(cut[k])), None)
    if last is None:
        raise ValueError(f"capacity: {capacity} items hold no NAV item after home")
    hold = replace(items[-1], seq=last + 1, x=cut[last].x, y=cut[last].y)
    return [*cut[: last + 1], hold]


@dataclass
class SeqMap:
    """Vehicle seq <-> absolute index along the plan across re-bases.

    ``absolute = seq + base`` for ``seq >= 1``; while a roll is under way (:meth:`begin` ..
    :meth:`commit`), a seq below ``prefix_end`` is in the new numbering.

    Examples
    --------
    >>> m = SeqMap()
    >>> m.begin(dropped=5, prefix_end=5); m.absolute(7), m.absolute(2)
    (7, 7)
    >>> m.commit(); m.absolute(2), m.base
    (7, 5)
    """

    base: int = 0
    pending_base: int | None = None
    prefix_end: int = 0

    def absolute(self, seq: int) -> int:
        """Index along the plan of vehicle item ``seq`` (home stays 0)."""
        if seq <= 0:
            return 0
        if self.pending_base is not None and seq < self.prefix_end:
            return seq + self.pending_base
        return seq + self.base

    def to_seq(self, absolute: int) -> int:
        """Vehicle seq (current numbering) of plan index ``absolute``."""
        return absolute - self.base

    def begin(self, dropped: int, prefix_end: int) -> None:
        """A bridge is being uploaded: seqs below ``prefix_end`` will be in the new numbering."""
        self.pending_base = self.base + dropped
        self.prefix_end = prefix_end

    def commit(self) -> None:
        """The window is on the vehicle: the new numbering holds everywhere."""
        if self.pending_base is not None:
            self.base = self.pending_base
        self.pending_base = None

    def abort(self) -> None:
        """The roll did not happen (the vehicle still flies the old numbering)."""
        self.pending_base = None
