"""tlog_figures applies summary.json's rules (join, gap, pairing) at a SITL speed-up, on a synthetic tlog.

Under load the stub went 25-30+ simulated seconds without a report, under 2 wall seconds at
speed-up 16: a wall-second gap rule interpolated across what the summary leaves out, and the
unjoined step across the gap counted as flown (4 % flown, 6.7 m distance-error p95 apart).
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import pytest
from arduplane_sitl import offset_deg, tlog_figures
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

ORIGIN = (-35.38, 149.14, 584.0)
SPEEDUP = 16.0
V_M_S = 20.0


def _write(path: Path, sysid: int, rows: list[tuple[float, float, float]]) -> None:
    """rows: (vehicle_s, x_m, y_m); wall = 1000 + vehicle_s / SPEEDUP; HEARTBEAT (AUTO) + position each."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    with path.open("wb") as f:
        for t_v, x, y in rows:
            wall = 1000.0 + t_v / SPEEDUP
            lat, lon = offset_deg(ORIGIN[0], ORIGIN[1], x, y)
            hb = mavlink2.MAVLink_heartbeat_message(1, 3, 217, 10, 4, 3)
            pos = mavlink2.MAVLink_global_position_int_message(
                int(round(t_v * 1000)), round(lat * 1e7), round(lon * 1e7), 0, 120000, 0, 0, 0, 0)
            for m in (hb, pos):
                f.write(struct.pack(">Q", int(round(wall * 1e6))) + m.pack(mav))


def test_a_35_s_vehicle_gap_is_neither_flown_nor_interpolated_at_speed_up_16(tmp_path: Path) -> None:
    (tmp_path / "tlogs").mkdir()
    times = [0.2 * k for k in range(0, 1176)]  # 0 .. 235 vehicle s at 5 Hz
    lead = [(t, 1000.0 + V_M_S * t, 1000.0) for t in times]
    # follower_1: no report in (100, 135) vehicle s (2.2 wall s), then 60 m too far out
    f1 = [(t, 1000.0 + V_M_S * t, 1300.0 + (60.0 if t >= 135.0 else 0.0)) for t in times
          if not 100.0 < t < 135.0]
    f2 = [(t, 1000.0 + V_M_S * t, 700.0) for t in times]
    for sysid, name, rows in ((1, "leader", lead), (2, "follower_1", f1), (3, "follower_2", f2)):
        _write(tmp_path / "tlogs" / f"{name}.tlog", sysid, rows)
    f = tlog_figures(tmp_path, ORIGIN, (20000.0, 20000.0), 300.0, max_speed_m_s=84.0)
    assert f["vehicle_s_per_wall_s"] == pytest.approx(SPEEDUP, rel=1e-3)
    # the first 3 vehicle seconds do not count (no GPS_RAW_INT: the GCS's grace), the gap is not flown
    assert f["flown_distance_m"]["leader"] == pytest.approx(V_M_S * 232.0, rel=1e-4)
    assert f["flown_distance_m"]["follower_1"] == pytest.approx(V_M_S * (97.0 + 100.0), rel=1e-4)
    # 1 s leader-second grid from 3 s: follower_1 has 98 samples at 0 m before the gap, none inside
    # it, 100 at 60 m after it; follower_2 232 at 0 m (interpolating the gap would add 34 ramp samples)
    assert f["formation_distance_error_m"]["mean"] == pytest.approx(60.0 * 100 / (98 + 100 + 232), abs=0.3)
    assert f["formation_distance_error_m"]["max"] == pytest.approx(60.0, abs=0.1)
    assert math.isfinite(f["min_follower_separation_m"])
