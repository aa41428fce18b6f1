"""Batched, pure-numpy Dubins shortest paths.

A Dubins path joins two planar poses ``(x_m, y_m, heading_rad)`` with the shortest
curve of bounded curvature ``|k| <= 1 / R`` that moves forward only.  The optimum is
always one of six *words* of three pieces each (L = counter-clockwise arc, R =
clockwise arc, S = straight): ``LSL, LSR, RSL, RSR, RLR, LRL``.

Every function here is vectorised over ``n`` start/goal pairs (and over the samples
of each path); there is no Python loop over pairs.  The turn radius may differ per
pair.

Conventions: local metres, x east, y north; heading is the math angle from +x,
counter-clockwise positive.  Lengths are metres, curvature is signed (``+1/R`` for a
left turn, ``-1/R`` for a right turn, ``0`` on a straight).

Numerical guards
----------------
* Angles are reduced modulo ``2*pi`` into ``[0, 2*pi)``; a reduced value within
  ``1e-9`` of ``2*pi`` (a tiny negative angle from rounding) becomes exactly ``0``.
* Any piece shorter than ``1e-9 * R`` is set to exactly ``0``.
* When the start and goal turning circles of an ``LSL``/``RSR`` word coincide (goal on
  the start turning circle with that circle's heading, or goal equal to start) the
  tangent direction is undefined; the word is then the single arc ``t = turn, p = q = 0``
  so no spurious full loop appears.
* Several words often describe the same curve (some pieces empty).  The reported word
  is the first in :data:`WORDS` whose length is within ``1e-10 * R`` of the minimum,
  so the choice does not depend on rounding noise or on the batch a pair is in.
* Consequently a goal within about ``1e-9 * R`` (position) and ``1e-9`` rad (heading)
  of a degenerate configuration counts as reached by the snapped path: e.g. a goal
  ``1e-10 * R`` beside the start with the same heading gives length 0, not a loop.

References for the geometry: L. E. Dubins (1957), A. M. Shkel and V. Lumelsky (2001),
S. M. LaValle, *Planning Algorithms* (2006), section 15.3.1.  The formulas below were
derived again in world coordinates for this module.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "WORDS",
    "DubinsPaths",
    "DubinsSamples",
    "pose_at",
    "sample",
    "shortest_paths",
    "wrap_angle_rad",
]

WORDS: tuple[str, ...] = ("LSL", "LSR", "RSL", "RSR", "RLR", "LRL")

_TWO_PI: Final[float] = 2.0 * np.pi
_ANGLE_TOL: Final[float] = 1e-9
"""Normalised tolerance (radians, or lengths in units of R) for snapping to zero."""
_FEAS_TOL: Final[float] = 1e-9
"""Tolerance on the feasibility tests of LSR/RSL (``p**2 >= 0``) and CCC (``|cos| <= 1``)."""
_TIE_TOL: Final[float] = 1e-10
"""Normalised length difference under which two words count as equally short."""
_CHUNK: Final[int] = 1 << 13
"""Pairs solved per inner block: keeps the temporaries in cache."""
_SAMPLE_SNAP: Final[float] = 1e-9
"""Relative tolerance (of ``step_m``) under which the end pose is not a separate sample."""

# Signed unit curvature of each piece of each word: +1 left, -1 right, 0 straight.
_PIECE_SIGN: Final[NDArray[np.float64]] = np.array(
    [[1.0 if c == "L" else -1.0 if c == "R" else 0.0 for c in w] for w in WORDS], dtype=np.float64
)
_PIECE_SIGN.setflags(write=False)


def wrap_angle_rad(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to ``(-pi, pi]``.

    Parameters
    ----------
    angle_rad : array_like
        Angles in radians, any shape.

    Returns
    -------
    numpy.ndarray
        Same shape, float64, in ``(-pi, pi]``.

    Examples
    --------
    >>> float(wrap_angle_rad(3 * np.pi))
    3.141592653589793
    >>> float(wrap_angle_rad(-np.pi))
    3.141592653589793
    """
    a = np.asarray(angle_rad, dtype=np.float64)
    w = np.pi - np.mod(np.pi - a, _TWO_PI)
    return np.where(w <= -np.pi, w + _TWO_PI, w)


def _mod2pi(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Reduce to ``[0, 2*pi)``, snapping values within ``_ANGLE_TOL`` of 0 or 2*pi to 0."""
    r = x - _TWO_PI * np.floor(x * (1.0 / _TWO_PI))
    r[(r < _ANGLE_TOL) | (r > _TWO_PI - _ANGLE_TOL)] = 0.0
    return r


# --------------------------------------------------------------------------------------
# Result types
# --------------------------------------------------------------------------------------


def _check_pose_array(name: str, arr: NDArray[np.float64], n: int) -> None:
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {arr.shape}")


@dataclass(frozen=True)
class DubinsPaths:
    """A batch of ``n`` Dubins paths.

    Attributes
    ----------
    start : numpy.ndarray, shape (n, 3)
        Start poses ``x_m, y_m, heading_rad``.
    goal : numpy.ndarray, shape (n, 3)
        Goal poses ``x_m, y_m, heading_rad``.
    radius_m : numpy.ndarray, shape (n,)
        Minimum turn radius of each path in metres (> 0).
    word : numpy.ndarray of int64, shape (n,)
        Index into :data:`WORDS` of each path's word.
    lengths_m : numpy.ndarray, shape (n, 3)
        Lengths in metres of the three pieces (arc, straight or arc, arc).  Arc pieces
        lie in ``[0, 2*pi*R)``; pieces shorter than ``1e-9 * R`` are exactly 0.

    Examples
    --------
    >>> p = shortest_paths([0.0, 0.0, 0.0], [40.0, 0.0, 0.0], 10.0)
    >>> len(p), WORDS[int(p.word[0])], float(p.total_length_m[0])
    (1, 'LSL', 40.0)
    """

    start: NDArray[np.float64]
    goal: NDArray[np.float64]
    radius_m: NDArray[np.float64]
    word: NDArray[np.int64]
    lengths_m: NDArray[np.float64]

    def __post_init__(self) -> None:
        n = self.radius_m.shape[0] if self.radius_m.ndim == 1 else -1
        if self.radius_m.ndim != 1:
            raise ValueError(f"radius_m must have shape (n,), got {self.radius_m.shape}")
        _check_pose_array("start", self.start, n)
        _check_pose_array("goal", self.goal, n)
        if self.word.shape != (n,):
            raise ValueError(f"word must have shape ({n},), got {self.word.shape}")
        if self.lengths_m.shape != (n, 3):
            raise ValueError(f"lengths_m must have shape ({n}, 3), got {self.lengths_m.shape}")

    @property
    def total_length_m(self) -> NDArray[np.float64]:
        """Total path length in metres, shape ``(n,)``."""
        total: NDArray[np.float64] = self.lengths_m.sum(axis=1)
        return total

    @property
    def curvature_per_m(self) -> NDArray[np.float64]:
        """Signed curvature of each of the three pieces, shape ``(n, 3)``."""
        k: NDArray[np.float64] = _PIECE_SIGN[self.word] / self.radius_m[:, None]
        return k

    def __len__(self) -> int:
        return int(self.radius_m.shape[0])


@dataclass(frozen=True)
class DubinsSamples:
    """Poses sampled along a batch of Dubins paths.

    Attributes
    ----------
    pose : numpy.ndarray, shape (n, m, 3)
        ``x_m, y_m, heading_rad`` with heading wrapped to ``(-pi, pi]``.
    arclength_m : numpy.ndarray, shape (n, m)
        Arclength of each sample from the path start.
    curvature_per_m : numpy.ndarray, shape (n, m)
        Signed curvature of the piece the sample lies on (``+1/R`` left, ``-1/R`` right,
        ``0`` straight).  A sample on a piece boundary belongs to the following non-empty
        piece; the end sample belongs to the last non-empty piece.
    valid : numpy.ndarray of bool, shape (n, m)
        True for real samples; padding after the end is False.
    count : numpy.ndarray of int64, shape (n,)
        Number of valid samples of each path (always >= 1).
    """

    pose: NDArray[np.float64]
    arclength_m: NDArray[np.float64]
    curvature_per_m: NDArray[np.float64]
    valid: NDArray[np.bool_]
    count: NDArray[np.int64]


# --------------------------------------------------------------------------------------
# Input validation
# --------------------------------------------------------------------------------------


def _as_poses(name: str, value: ArrayLike) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array of shape (n, 3) or (3,)") from exc
    if arr.ndim == 1 and arr.shape[0] == 3:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3) or (3,) [x_m, y_m, heading_rad], got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must contain only finite values (no NaN or inf)")
    return arr


def _as_radius(value: ArrayLike) -> NDArray[np.float64]:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError("radius_m must be a positive float or an array of shape (n,)") from exc
    if arr.ndim == 0:
        arr = arr[None]
    if arr.ndim != 1:
        raise ValueError(f"radius_m must be a positive float or an array of shape (n,), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError("radius_m must contain only finite values (no NaN or inf)")
    if not (arr > 0.0).all():
        raise ValueError("radius_m must be > 0")
    return arr


def _broadcast_n(**sizes: int) -> int:
    distinct = {v for v in sizes.values() if v != 1}
    if len(distinct) > 1:
        desc = ", ".join(f"{k}: {v}" for k, v in sizes.items())
        raise ValueError(f"start, goal and radius_m must have the same number of pairs n (or 1); got {desc}")
    return distinct.pop() if distinct else 1


# --------------------------------------------------------------------------------------
# Solver
# --------------------------------------------------------------------------------------


def _solve_block(
    start: NDArray[np.float64], goal: NDArray[np.float64], radius: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Solve one block; returns the word index and normalised piece lengths (units of R)."""
    inv_r = 1.0 / radius
    gx = (goal[:, 0] - start[:, 0]) * inv_r
    gy = (goal[:, 1] - start[:, 1]) * inv_r
    h0 = _mod2pi(start[:, 2].copy())
    h1 = _mod2pi(goal[:, 2].copy())
    s0, c0 = np.sin(h0), np.cos(h0)
    s1, c1 = np.sin(h1), np.cos(h1)
    n = h0.shape[0]
    inf = np.inf

    t_all = np.empty((6, n))
    p_all = np.empty((6, n))
    q_all = np.empty((6, n))

    # Frame: start at the origin, unit radius.  Turning-circle centres:
    #   start left (-s0, c0), start right (s0, -c0),
    #   goal left (gx - s1, gy + c1), goal right (gx + s1, gy - c1).

    # LSL: start-left -> goal-left, outer tangent, heading phi = direction of centres.
    vx = gx - s1 + s0
    vy = gy + c1 - c0
    d2_ll = vx * vx + vy * vy
    p = np.sqrt(d2_ll)
    phi_ll = np.arctan2(vy, vx)
    t = _mod2pi(phi_ll - h0)
    q = _mod2pi(h1 - phi_ll)
    same = p < _ANGLE_TOL  # circles coincide: one arc, no loop
    if same.any():
        t[same] = _mod2pi(h1[same] - h0[same])
        q[same] = 0.0
        p[same] = 0.0
    t_all[0], p_all[0], q_all[0] = t, p, q

    # RSR: start-right -> goal-right, outer tangent.
    vx = gx + s1 - s0
    vy = gy - c1 + c0
    d2_rr = vx * vx + vy * vy
    p = np.sqrt(d2_rr)
    phi_rr = np.arctan2(vy, vx)
    t = _mod2pi(h0 - phi_rr)
    q = _mod2pi(phi_rr - h1)
    same = p < _ANGLE_TOL
    if same.any():
        t[same] = _mod2pi(h0[same] - h1[same])
        q[same] = 0.0
        p[same] = 0.0
    t_all[3], p_all[3], q_all[3] = t, p, q

    # LSR: start-left -> goal-right, inner tangent.  With v = centre difference,
    # v = p*(cos phi, sin phi) + 2*(sin phi, -cos phi), so phi = angle(v) + atan2(2, p).
    vx = gx + s1 + s0
    vy = gy - c1 - c0
    p2 = vx * vx + vy * vy - 4.0
    ok = p2 >= -_FEAS_TOL
    p = np.sqrt(np.maximum(p2, 0.0))
    phi = np.arctan2(2.0 * vx + p * vy, p * vx - 2.0 * vy)
    t_all[1] = np.where(ok, _mod2pi(phi - h0), inf)
    p_all[1] = p
    q_all[1] = _mod2pi(phi - h1)

    # RSL: start-right -> goal-left, inner tangent; phi = angle(v) - atan2(2, p).
    vx = gx - s1 - s0
    vy = gy + c1 + c0
    p2 = vx * vx + vy * vy - 4.0
    ok = p2 >= -_FEAS_TOL
    p = np.sqrt(np.maximum(p2, 0.0))
    phi = np.arctan2(p * vy - 2.0 * vx, p * vx + 2.0 * vy)
    t_all[2] = np.where(ok, _mod2pi(h0 - phi), inf)
    p_all[2] = p
    q_all[2] = _mod2pi(h1 - phi)

    # RLR: middle left circle touching start-right and goal-right (same centres as RSR).
    # Isosceles triangle of sides 2, 2, D: middle arc p = 2*pi - acos(1 - D^2/8) >= pi.
    cos_g = 1.0 - d2_rr * 0.125
    ok = cos_g >= -1.0 - _FEAS_TOL
    p = _TWO_PI - np.arccos(np.clip(cos_g, -1.0, 1.0))
    t = _mod2pi(h0 - phi_rr + 0.5 * p)
    q = _mod2pi(h0 - h1 - t + p)
    t_all[4] = np.where(ok, t, inf)
    p_all[4] = p
    q_all[4] = q

    # LRL: middle right circle touching start-left and goal-left (same centres as LSL).
    cos_g = 1.0 - d2_ll * 0.125
    ok = cos_g >= -1.0 - _FEAS_TOL
    p = _TWO_PI - np.arccos(np.clip(cos_g, -1.0, 1.0))
    t = _mod2pi(phi_ll - h0 + 0.5 * p)
    q = _mod2pi(h1 - h0 - t + p)
    t_all[5] = np.where(ok, t, inf)
    p_all[5] = p
    q_all[5] = q

    p_all[p_all < _ANGLE_TOL] = 0.0
    total = t_all + p_all + q_all
    # First word (in WORDS order) within _TIE_TOL of the minimum: several words often
    # describe the same curve (empty pieces), this keeps the choice stable under rounding.
    best = total.min(axis=0)
    word = np.argmax(total <= best + _TIE_TOL, axis=0)
    cols = np.arange(n)
    out = np.empty((n, 3))
    out[:, 0] = t_all[word, cols]
    out[:, 1] = p_all[word, cols]
    out[:, 2] = q_all[word, cols]
    return word.astype(np.int64), out


def shortest_paths(start: ArrayLike, goal: ArrayLike, radius_m: ArrayLike) -> DubinsPaths:
    """Shortest Dubins paths for ``n`` start/goal pairs.

    Parameters
    ----------
    start, goal : array_like, shape (n, 3) or (3,)
        Poses ``x_m, y_m, heading_rad``.  A single pose is broadcast to all pairs.
        Headings need not be wrapped.
    radius_m : float or array_like, shape (n,)
        Minimum turn radius in metres, > 0; may differ per pair.

    Returns
    -------
    DubinsPaths
        The ``n`` shortest paths (read-only arrays).

    Raises
    ------
    ValueError
        On wrong shapes, non-finite values, mismatched ``n`` or non-positive
        ``radius_m``; the message names the argument.

    Examples
    --------
    Half circle to the left:

    >>> p = shortest_paths([0, 0, 0], [0, 20, np.pi], 10.0)
    >>> WORDS[int(p.word[0])], p.lengths_m[0].round(9).tolist()
    ('LSL', [31.415926536, 0.0, 0.0])
    """
    s, g, r = checked_pairs(start, goal, radius_m)
    n = r.shape[0]
    word = np.empty(n, dtype=np.int64)
    lengths = np.empty((n, 3), dtype=np.float64)
    for lo in range(0, n, _CHUNK):  # blocks of pairs (cache locality), not a per-pair loop
        hi = min(lo + _CHUNK, n)
        w, tpq = _solve_block(s[lo:hi], g[lo:hi], r[lo:hi])
        word[lo:hi] = w
        lengths[lo:hi] = tpq * r[lo:hi, None]

    return frozen_paths(s, g, r, word, lengths)


def checked_pairs(
    start: ArrayLike, goal: ArrayLike, radius_m: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Validated, broadcast, contiguous ``start (n, 3)``, ``goal (n, 3)``, ``radius_m (n,)``."""
    s = _as_poses("start", start)
    g = _as_poses("goal", goal)
    r = _as_radius(radius_m)
    n = _broadcast_n(start=s.shape[0], goal=g.shape[0], radius_m=r.shape[0])
    s = np.ascontiguousarray(np.broadcast_to(s, (n, 3)), dtype=np.float64)
    g = np.ascontiguousarray(np.broadcast_to(g, (n, 3)), dtype=np.float64)
    r = np.ascontiguousarray(np.broadcast_to(r, (n,)), dtype=np.float64)
    return s, g, r


def frozen_paths(
    start: NDArray[np.float64], goal: NDArray[np.float64], radius_m: NDArray[np.float64],
    word: NDArray[np.int64], lengths_m: NDArray[np.float64],
) -> DubinsPaths:
    """A :class:`DubinsPaths` over read-only arrays."""
    for arr in (start, goal, radius_m, word, lengths_m):
        arr.setflags(write=False)
    return DubinsPaths(start=start, goal=goal, radius_m=radius_m, word=word, lengths_m=lengths_m)


# --------------------------------------------------------------------------------------
# Evaluation and sampling
# --------------------------------------------------------------------------------------


def _advance(
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    h: NDArray[np.float64],
    k: NDArray[np.float64],
    ds: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Move along constant curvature ``k`` for arclength ``ds`` (exact, also for k == 0).

    Uses the chord: length ``ds * sin(dh/2)/(dh/2)`` at heading ``h + dh/2``.
    """
    half = 0.5 * k * ds
    ratio = np.divide(np.sin(half), half, out=np.ones_like(half), where=half != 0.0)
    chord = ds * ratio
    mid = h + half
    return x + chord * np.cos(mid), y + chord * np.sin(mid), mid + half


@dataclass(frozen=True)
class _PieceStarts:
    """Pose, arclength and curvature at the start of each of the three pieces, (n, 3) each."""

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    h: NDArray[np.float64]
    s: NDArray[np.float64]
    k: NDArray[np.float64]
    last: NDArray[np.int64]  # (n,) index of the last non-empty piece (0 if all empty)


def _piece_starts(paths: DubinsPaths) -> _PieceStarts:
    n = len(paths)
    lengths = paths.lengths_m
    bx = np.empty((n, 3))
    by = np.empty((n, 3))
    bh = np.empty((n, 3))
    bs = np.empty((n, 3))
    bx[:, 0], by[:, 0], bh[:, 0] = paths.start[:, 0], paths.start[:, 1], paths.start[:, 2]
    bs[:, 0] = 0.0
    kap = np.ascontiguousarray(paths.curvature_per_m)
    for j in (1, 2):  # the three pieces of a word, not a loop over paths
        bx[:, j], by[:, j], bh[:, j] = _advance(
            bx[:, j - 1], by[:, j - 1], bh[:, j - 1], kap[:, j - 1], lengths[:, j - 1]
        )
        bs[:, j] = bs[:, j - 1] + lengths[:, j - 1]
    last = np.where(lengths[:, 2] > 0.0, 2, np.where(lengths[:, 1] > 0.0, 1, 0)).astype(np.int64)
    return _PieceStarts(x=bx, y=by, h=bh, s=bs, k=kap, last=last)


_BLOCK_SAMPLES: Final[int] = 1 << 15
"""Samples evaluated per inner block (cache locality)."""


def _evaluate(
    starts: _PieceStarts, path_idx: NDArray[np.int64], s_m: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Poses ``(N, 3)`` (heading wrapped) and curvature ``(N,)`` of N flat samples.

    Sample ``i`` lies on path ``path_idx[i]`` at arclength ``s_m[i]``, which must already
    be clamped to ``[0, total]``.  A sample on a piece boundary belongs to the following
    piece, except that the end belongs to the last non-empty piece.
    """
    count = s_m.shape[0]
    pose = np.empty((count, 3))
    curv = np.empty(count)
    tab_x, tab_y, tab_h = starts.x.ravel(), starts.y.ravel(), starts.h.ravel()
    tab_s, tab_k = starts.s.ravel(), starts.k.ravel()
    for lo in range(0, count, _BLOCK_SAMPLES):  # blocks of samples, not a per-path loop
        hi = min(lo + _BLOCK_SAMPLES, count)
        rows = path_idx[lo:hi]
        s = s_m[lo:hi]
        base = 3 * rows
        piece = (s >= np.take(tab_s, base + 1)).astype(np.int64)
        piece += s >= np.take(tab_s, base + 2)
        np.minimum(piece, np.take(starts.last, rows), out=piece)
        piece += base  # flat index into the (n, 3) tables
        kk = np.take(tab_k, piece)
        x, y, h = _advance(
            np.take(tab_x, piece), np.take(tab_y, piece), np.take(tab_h, piece), kk, s - np.take(tab_s, piece)
        )
        pose[lo:hi, 0] = x
        pose[lo:hi, 1] = y
        pose[lo:hi, 2] = wrap_angle_rad(h)
        curv[lo:hi] = kk
    return pose, curv


def pose_at(paths: DubinsPaths, s_m: ArrayLike) -> NDArray[np.float64]:
    """Poses at given arclengths along each path.

    Parameters
    ----------
    paths : DubinsPaths
        ``n`` paths.
    s_m : array_like, shape (n, k) or (k,)
        Arclengths in metres; a 1-D array is used for every path.  Values are clamped
        to ``[0, total_length_m]`` of their path.

    Returns
    -------
    numpy.ndarray, shape (n, k, 3)
        ``x_m, y_m, heading_rad`` with heading wrapped to ``(-pi, pi]``.

    Examples
    --------
    >>> p = shortest_paths([0, 0, 0], [0, 20, np.pi], 10.0)
    >>> pose_at(p, [[0.0, 5 * np.pi, 1e9]]).round(9).tolist()
    [[[0.0, 0.0, 0.0], [10.0, 10.0, 1.570796327], [0.0, 20.0, 3.141592654]]]
    """
    n = len(paths)
    try:
        s = np.asarray(s_m, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError("s_m must be a numeric array of shape (n, k) or (k,)") from exc
    if s.ndim == 1:
        s = np.broadcast_to(s, (n, s.shape[0]))
    if s.ndim != 2 or s.shape[0] != n:
        raise ValueError(f"s_m must have shape ({n}, k) or (k,), got {s.shape}")
    if not np.isfinite(s).all():
        raise ValueError("s_m must contain only finite values (no NaN or inf)")
    s = np.clip(s, 0.0, paths.total_length_m[:, None])
    k = s.shape[1]
    path_idx = np.repeat(np.arange(n, dtype=np.int64), k)
    pose, _ = _evaluate(_piece_starts(paths), path_idx, s.ravel())
    return pose.reshape(n, k, 3)


def sample(paths: DubinsPaths, step_m: float, max_samples: int | None = None) -> DubinsSamples:
    """Sample every path at ``s = 0, step_m, 2*step_m, ...`` plus the exact end pose.

    The last valid sample of each path is its goal pose (heading wrapped).  If the
    total length is a multiple of ``step_m`` (within ``1e-9 * step_m``) the end is not
    duplicated; otherwise the last interval is shorter than ``step_m``.  Rows are padded
    to a common width ``m`` with ``valid == False`` entries that repeat the end pose,
    its arclength and curvature.

    Parameters
    ----------
    paths : DubinsPaths
        ``n`` paths.
    step_m : float
        Sample spacing in metres, > 0.
    max_samples : int, optional
        Width ``m`` of the output.  ``None`` uses the largest count.  A path needing more
        samples than ``max_samples`` raises ``ValueError`` (the end pose is never dropped).

    Returns
    -------
    DubinsSamples

    Examples
    --------
    >>> p = shortest_paths([0, 0, 0], [25, 0, 0], 10.0)
    >>> smp = sample(p, 10.0)
    >>> smp.count.tolist(), smp.arclength_m.tolist()
    ([4], [[0.0, 10.0, 20.0, 25.0]])
    """
    step = float(step_m)
    if not np.isfinite(step) or step <= 0.0:
        raise ValueError(f"step_m must be a finite float > 0, got {step_m!r}")
    total = paths.total_length_m
    intervals = np.ceil(total / step - _SAMPLE_SNAP)
    intervals = np.maximum(intervals, 0.0)
    count = intervals.astype(np.int64) + 1
    need = int(count.max()) if count.size else 1
    if max_samples is None:
        m = need
    else:
        if isinstance(max_samples, bool) or not isinstance(max_samples, int | np.integer) or max_samples < 1:
            raise ValueError(f"max_samples must be a positive int or None, got {max_samples!r}")
        if need > max_samples:
            raise ValueError(
                f"max_samples={max_samples} is too small: a path needs {need} samples at step_m={step}"
            )
        m = int(max_samples)

    n = len(paths)
    valid = np.arange(m, dtype=np.int64)[None, :] < count[:, None]
    # Flat list of the valid samples only (row-major, as boolean indexing orders them).
    n_valid = int(count.sum())
    path_idx = np.repeat(np.arange(n, dtype=np.int64), count)
    first = np.cumsum(count) - count  # flat index of each path's first sample
    j = np.arange(n_valid, dtype=np.int64) - np.repeat(first, count)
    s_flat = np.minimum(j * step, np.take(total, path_idx))
    end_flat = first + count - 1
    s_flat[end_flat] = total
    pose_flat, curv_flat = _evaluate(_piece_starts(paths), path_idx, s_flat)
    goal = paths.goal.copy()
    goal[:, 2] = wrap_angle_rad(goal[:, 2])
    pose_flat[end_flat] = goal  # the exact end pose

    pad = m - count
    arclength = np.empty((n, m))
    arclength[valid] = s_flat
    arclength[~valid] = np.repeat(total, pad)
    curvature = np.empty((n, m))
    curvature[valid] = curv_flat
    curvature[~valid] = np.repeat(curv_flat[end_flat], pad)
    pose = np.empty((n, m, 3))
    pose[valid] = pose_flat
    pose[~valid] = np.repeat(goal, pad, axis=0)
    return DubinsSamples(
        pose=pose, arclength_m=arclength, curvature_per_m=curvature, valid=valid, count=count
    )
