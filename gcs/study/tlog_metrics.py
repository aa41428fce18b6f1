"""Formation figures recomputed from a run's ``.tlog`` files alone, by wall time (a check of ``summary.json``).

Deliberately independent of :mod:`gcs.search.runner` / :mod:`gcs.study.run_outputs`: it reads
each ``tlogs/VEHICLE.tlog`` with :func:`gcs.link.tlog.read_tlog`, keeps the
``GLOBAL_POSITION_INT`` records a GCS may trust (not ``lat = lon = 0``; once the
vehicle sent ``GPS_RAW_INT``, only while its last ``fix_type`` >= 3), places them
in metres with a local tangent-plane projection around the leader's first position
(WGS84 radii of curvature there: follower distance *errors* are small differences of
large distances, a spherical Earth would bias them by ~0.3 % of ``d_LF``),
and pairs the vehicles on the **tlog's wall stamps** over the window the summary
names (``time_base.window_unix_s``; the whole common span without one).  The
summary pairs on the GCS receive clock, stamped at the same instant as the tlog
record, so both must agree (issue 9 asks within 2 %).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.link.tlog import read_tlog

__all__ = ["positions_from_tlog", "tlog_formation"]

FloatArray = NDArray[np.float64]
_WGS84_A_M = 6_378_137.0
_WGS84_E2 = 6.69437999014e-3


def positions_from_tlog(path: str | Path) -> FloatArray:
    """Trusted positions of one tlog: ``(n, 3)`` wall stamp [UNIX s], lat, lon [deg] (vehicle messages only)."""
    rows: list[tuple[float, float, float]] = []
    fix: int | None = None
    gps_seen = False
    last_boot_ms = -1
    for rec in read_tlog(path):
        msg = rec.message
        kind = msg.get_type()
        if kind == "GPS_RAW_INT":
            gps_seen, fix = True, int(msg.fix_type)
        elif kind == "GLOBAL_POSITION_INT":
            if abs(msg.lat) < 10 and abs(msg.lon) < 10:
                continue
            if gps_seen and (fix is None or fix < 3):
                continue
            if msg.time_boot_ms == last_boot_ms:
                continue
            last_boot_ms = msg.time_boot_ms
            rows.append((rec.timestamp_s, msg.lat / 1e7, msg.lon / 1e7))
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def tlog_formation(
    tlog_dir: str | Path,
    distance_m: float,
    window_unix_s: Sequence[float] | None = None,
    step_s: float = 0.125,
    names: Sequence[str] = ("leader", "follower_1", "follower_2"),
    max_gap_s: float = 1.0,
) -> dict[str, Any]:
    """Follower distance error (p95, % of ``distance_m``) and minimum follower separation from the tlogs.

    ``max_gap_s`` (wall) leaves out grid instants farther than that from a report of any vehicle.
    """
    pos = {n: positions_from_tlog(Path(tlog_dir) / f"{n}.tlog") for n in names}
    if any(p.shape[0] < 2 for p in pos.values()):
        return {"distance_error_pct_p95": None, "min_follower_separation_m": None, "samples": 0}
    lat0, lon0 = pos[names[0]][0, 1], pos[names[0]][0, 2]
    sin2 = math.sin(math.radians(lat0)) ** 2
    n_m = _WGS84_A_M / math.sqrt(1.0 - _WGS84_E2 * sin2)  # prime vertical radius
    m_m = _WGS84_A_M * (1.0 - _WGS84_E2) / (1.0 - _WGS84_E2 * sin2) ** 1.5  # meridian radius
    k = math.cos(math.radians(lat0)) * n_m

    def metres(p: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.radians(p[:, 2] - lon0) * k, np.radians(p[:, 1] - lat0) * m_m

    lo = max(p[0, 0] for p in pos.values())
    hi = min(p[-1, 0] for p in pos.values())
    if window_unix_s is not None:
        lo, hi = max(lo, float(window_unix_s[0])), min(hi, float(window_unix_s[1]))
    grid = np.arange(lo, hi, step_s)
    ok = np.ones(grid.size, dtype=bool)
    xy: dict[str, FloatArray] = {}
    for n, p in pos.items():
        x, y = metres(p)
        xy[n] = np.column_stack([np.interp(grid, p[:, 0], x), np.interp(grid, p[:, 0], y)])
        j = np.clip(np.searchsorted(p[:, 0], grid), 1, p.shape[0] - 1)
        ok &= np.minimum(grid - p[j - 1, 0], p[j, 0] - grid) <= max_gap_s
    lead = xy[names[0]][ok]
    errs = [np.abs(np.hypot(*(xy[n][ok] - lead).T) - distance_m) for n in names[1:]]
    err = np.concatenate(errs) if errs else np.empty(0)
    sep = np.hypot(*(xy[names[1]][ok] - xy[names[2]][ok]).T) if len(names) == 3 else np.empty(0)
    return {
        "distance_error_pct_p95": float(np.percentile(100.0 * err / distance_m, 95)) if err.size else None,
        "distance_error_m_p95": float(np.percentile(err, 95)) if err.size else None,
        "min_follower_separation_m": float(sep.min()) if sep.size else None,
        "samples": int(ok.sum()),
    }
