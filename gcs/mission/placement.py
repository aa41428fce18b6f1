"""Where the waypoints go along a planned trajectory (the placement rule), and the trajectory table.

A planned trajectory is a table of samples at a fixed time step,
``[t_s, x_m, y_m, heading_rad, speed_m_s]`` (local frame, ``x`` east, ``y``
north, heading counter-clockwise from east), checked by :func:`validate_samples`.
ArduPlane flies straight lines between waypoints, so the trajectory is approximated by a
polyline; :func:`place_waypoints` picks its vertices and the speed commands between them
(pure NumPy, no MAVLink) and :mod:`gcs.mission.build` turns them into items.

Item placement rule
-------------------
1. **Pieces.**  Each interval between two samples gets a turn rate
   ``(heading[i+1] - heading[i]) / dt`` (heading unwrapped).  An interval is
   *straight* when ``|rate| < straight_rate_threshold_deg_s``.  A *junction*
   is a sample where the interval before and the interval after differ in kind
   (straight vs turning), in turn direction, or in turn rate by more than
   ``turn_rate_tolerance_deg_s``.  Junctions cut the trajectory into pieces
   (straight legs and constant-rate arcs).  Every junction gets a waypoint.
2. **Heading steps.**  Each piece whose accumulated absolute heading change
   is ``A`` is split into ``n = ceil(A / max_heading_step_deg)`` parts of equal
   heading change ``A / n <= max_heading_step_deg``.  The split points are
   interpolated along the circular arc through the neighbouring samples, so an
   arc gets a waypoint at least every ``max_heading_step_deg`` (15 deg by
   default) even when one time step turns more than that.  A straight piece
   (``A`` about 0) keeps only its two ends.
3. **Ends.**  The first and the last sample are always waypoints.
4. **Speed.**  Walking the samples, the *commanded* speed starts at the first
   sample's speed (or at ``last_commanded_speed_m_s`` when continuing a
   previous upload).  At the first sample ``j`` whose planned speed differs
   from the commanded one by more than ``speed_tolerance_m_s``, sample
   ``j - 1`` (where the change starts) becomes a waypoint and a
   ``MAV_CMD_DO_CHANGE_SPEED`` to ``speed[j]`` follows it, i.e. sits just before
   the first waypoint flown at the new speed.  ArduPilot runs a DO command
   when the NAV item before it completes, so the leg starting at sample
   ``j - 1`` is flown at the new speed.  With ``command_initial_speed`` (the
   default) a first DO_CHANGE_SPEED to the commanded speed precedes the first
   waypoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs.mission.options import MissionOptions

__all__ = [
    "FloatArray",
    "Placement",
    "SAMPLE_COLUMNS",
    "place_waypoints",
    "validate_samples",
]

SAMPLE_COLUMNS = ("t_s", "x_m", "y_m", "heading_rad", "speed_m_s")
FloatArray = NDArray[np.float64]


def validate_samples(samples: ArrayLike, name: str = "samples") -> FloatArray:
    """Check a trajectory table and return it as a float64 ``(n, 5)`` array.

    Raises
    ------
    ValueError
        Naming ``name`` and the column/row at fault: wrong shape, fewer than
        two rows, non-finite values, times not strictly increasing, or
        speeds not positive.
    """
    try:
        arr = np.array(samples, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name}: expected an (n, 5) numeric table [t_s, x_m, y_m, heading_rad, speed_m_s]"
        ) from None
    if arr.ndim != 2 or arr.shape[1] != len(SAMPLE_COLUMNS):
        raise ValueError(
            f"{name}: expected shape (n, 5) with columns {list(SAMPLE_COLUMNS)}, got shape {arr.shape}"
        )
    if arr.shape[0] < 2:
        raise ValueError(f"{name}: expected at least 2 rows, got {arr.shape[0]}")
    bad = ~np.isfinite(arr)
    if bad.any():
        row, col = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(f"{name}: column {SAMPLE_COLUMNS[col]} row {row} is not finite ({arr[row, col]!r})")
    dt = np.diff(arr[:, 0])
    if np.any(dt <= 0):
        row = int(np.argmax(dt <= 0)) + 1
        raise ValueError(f"{name}: column t_s must strictly increase; row {row} does not")
    if np.any(arr[:, 4] <= 0):
        row = int(np.argmax(arr[:, 4] <= 0))
        raise ValueError(f"{name}: column speed_m_s must be > 0; row {row} is {arr[row, 4]!r}")
    return arr


@dataclass(frozen=True)
class Placement:
    """Waypoints chosen along a trajectory and the speed command before each (see :func:`place_waypoints`)."""

    x_m: FloatArray
    y_m: FloatArray
    speed_before: tuple[float | None, ...]  # speed command to insert before each waypoint


def _arc_points(
    x0: FloatArray, y0: FloatArray, x1: FloatArray, y1: FloatArray, turn_rad: FloatArray, frac: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Points at fraction ``frac`` of the turn along circular arcs from p0 to p1.

    The arc through p0 and p1 turning ``turn_rad`` (signed) is used; ``frac = 0``
    gives p0 and ``frac = 1`` gives p1 exactly.  Tiny turns fall back to the chord.
    """
    dx = x1 - x0
    dy = y1 - y0
    chord = np.hypot(dx, dy)
    alpha = np.arctan2(dy, dx)
    half = 0.5 * turn_rad
    small = np.abs(turn_rad) < 1e-9
    safe_half = np.where(small, 1.0, half)
    radius = chord / (2.0 * np.sin(safe_half))
    phi = frac * turn_rad
    along = np.where(small, frac * chord, radius * (np.sin(phi - half) + np.sin(half)))
    across = np.where(small, 0.0, radius * (np.cos(half) - np.cos(phi - half)))
    ca, sa = np.cos(alpha), np.sin(alpha)
    return x0 + along * ca - across * sa, y0 + along * sa + across * ca


def place_waypoints(
    samples: FloatArray, opts: MissionOptions, last_commanded_speed_m_s: float | None
) -> Placement:
    """Apply the placement rule (module docstring) to validated ``samples``.

    ``last_commanded_speed_m_s`` is the speed already commanded before this stretch (``None``:
    a fresh mission); see :func:`gcs.mission.build.build_segment_items`.
    """
    t = samples[:, 0]
    x = samples[:, 1]
    y = samples[:, 2]
    heading = np.unwrap(samples[:, 3])
    speed = samples[:, 4]
    n = samples.shape[0]

    # 1. junctions
    dh = np.diff(heading)
    rate_deg_s = np.degrees(dh / np.diff(t))
    straight = np.abs(rate_deg_s) < opts.straight_rate_threshold_deg_s
    kind_change = straight[1:] != straight[:-1]
    turning_both = ~straight[1:] & ~straight[:-1]
    sign_change = np.sign(rate_deg_s[1:]) != np.sign(rate_deg_s[:-1])
    rate_jump = np.abs(rate_deg_s[1:] - rate_deg_s[:-1]) > opts.turn_rate_tolerance_deg_s
    junction = kind_change | (turning_both & (sign_change | rate_jump))
    breaks = np.concatenate(([0], np.flatnonzero(junction) + 1, [n - 1]))

    # 2. equal heading steps inside each piece (on accumulated |heading change|)
    cum = np.concatenate(([0.0], np.cumsum(np.abs(dh))))
    step_rad = math.radians(opts.max_heading_step_deg)
    totals = cum[breaks[1:]] - cum[breaks[:-1]]
    parts = np.maximum(1, np.ceil(totals / step_rad - 1e-9)).astype(np.int64)
    interior = parts - 1
    piece = np.repeat(np.arange(parts.size), interior)
    k = np.arange(piece.size) - np.repeat(np.cumsum(interior) - interior, interior) + 1
    targets = cum[breaks[:-1]][piece] + k * totals[piece] / parts[piece]
    idx = np.clip(np.searchsorted(cum, targets, side="left"), 1, n - 1)
    j = idx - 1  # interval holding each target
    seg = cum[j + 1] - cum[j]
    frac = np.where(seg > 0, (targets - cum[j]) / np.where(seg > 0, seg, 1.0), 0.0)

    # 3./4. integer waypoints: ends, junctions, speed-change starts
    speed_cmd: dict[int, float] = {}
    commanded = float(speed[0]) if last_commanded_speed_m_s is None else float(last_commanded_speed_m_s)
    initial: float | None = None
    if last_commanded_speed_m_s is not None:
        if abs(speed[0] - commanded) > opts.speed_tolerance_m_s:
            initial = float(speed[0])
            commanded = float(speed[0])
    elif opts.command_initial_speed:
        initial = float(speed[0])
    tol = opts.speed_tolerance_m_s
    for jj, value in enumerate(speed.tolist()):
        if jj > 0 and abs(value - commanded) > tol:
            speed_cmd[jj - 1] = value
            commanded = value

    if opts.speed_waypoints:
        fixed = np.unique(np.concatenate((breaks, np.fromiter(speed_cmd, dtype=np.int64, count=len(speed_cmd)))))
    else:
        fixed = np.unique(breaks)

    # merge: a fractional point that coincides with a sample becomes that sample
    u_frac = j + frac
    near = np.isclose(frac, 0.0, atol=1e-9) | np.isclose(frac, 1.0, atol=1e-9)
    snapped = np.rint(u_frac[near]).astype(np.int64)
    fixed = np.unique(np.concatenate((fixed, snapped)))
    keep_frac = ~near
    u_all = np.concatenate((fixed.astype(np.float64), u_frac[keep_frac]))
    order = np.argsort(u_all, kind="stable")
    u_sorted = u_all[order]
    # drop fractional points that land on a fixed sample index
    dup = np.concatenate(([False], np.diff(u_sorted) < 1e-12))
    u_sorted = u_sorted[~dup]

    wx = np.empty(u_sorted.size)
    wy = np.empty(u_sorted.size)
    is_int = np.isclose(u_sorted, np.rint(u_sorted), atol=1e-12)
    ii = np.rint(u_sorted[is_int]).astype(np.int64)
    wx[is_int] = x[ii]
    wy[is_int] = y[ii]
    if (~is_int).any():
        uf = u_sorted[~is_int]
        jf = np.floor(uf).astype(np.int64)
        ff = uf - jf
        px, py = _arc_points(x[jf], y[jf], x[jf + 1], y[jf + 1], dh[jf], ff)
        wx[~is_int] = px
        wy[~is_int] = py

    speed_before: list[float | None] = [None] * u_sorted.size
    if initial is not None:
        speed_before[0] = initial
    if opts.speed_waypoints:
        positions = {int(u): pos for pos, u in zip(np.flatnonzero(is_int), ii, strict=True)}
        for sample, value in speed_cmd.items():
            pos = positions[sample]
            speed_before[pos + 1] = value
    else:
        # before the waypoint ending the leg where the change starts; the last change wins (one per NAV item)
        for sample, value in speed_cmd.items():
            after = int(np.searchsorted(u_sorted, sample, side="right"))
            if after < u_sorted.size:
                speed_before[after] = value
    return Placement(x_m=wx, y_m=wy, speed_before=tuple(speed_before))


