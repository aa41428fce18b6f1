"""The ArduPlane SITL harness itself (tests/arduplane_sitl.py), without an ArduPlane binary.

The skip/fail rule of the binary look-up, free-port probing, and the
independent tlog re-computation on synthetic tlogs with known answers (boot
clocks 40 s apart, so only wall-time pairing gets them right).
"""

from __future__ import annotations

import math
import socket
import struct
from pathlib import Path

import numpy as np
import pytest
from arduplane_sitl import free_base_port, offset_deg, require_binary, tlog_figures, to_local
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

ORIGIN = (-35.38, 149.14, 584.0)


def test_missing_binary_skips_with_one_line_naming_the_variable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MTS_ARDUPLANE", "/nonexistent/arduplane")
    monkeypatch.delenv("MTS_REQUIRE_ARDUPLANE", raising=False)
    with pytest.raises(pytest.skip.Exception) as info:
        require_binary()
    msg = str(info.value)
    assert "MTS_ARDUPLANE=/path/to/arduplane" in msg and "\n" not in msg


def test_missing_binary_is_a_failure_when_ci_requires_arduplane(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MTS_ARDUPLANE", "/nonexistent/arduplane")
    monkeypatch.setenv("MTS_REQUIRE_ARDUPLANE", "1")
    with pytest.raises(pytest.fail.Exception) as info:
        require_binary()
    assert "MTS_ARDUPLANE" in str(info.value)


def test_free_base_port_skips_a_base_whose_serial_ports_are_taken() -> None:
    base = free_base_port(3, preferred=())
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", base + 10 + 2))  # SERIAL1 of instance 1
        s.listen()
        other = free_base_port(3, preferred=(base,))
    assert other != base


def _write_tlog(path: Path, sysid: int, boot_offset_s: float, rows: list[tuple[float, float, float, int]]) -> None:
    """rows: (wall_s, x_m, y_m, custom_mode); one HEARTBEAT and one GLOBAL_POSITION_INT per row."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    with path.open("wb") as f:
        for wall, x, y, mode in rows:
            lat, lon = offset_deg(ORIGIN[0], ORIGIN[1], x, y) if (x, y) != (0.0, 0.0) else (0.0, 0.0)
            hb = mavlink2.MAVLink_heartbeat_message(1, 3, 217, mode, 4, 3)
            pos = mavlink2.MAVLink_global_position_int_message(
                int((wall - 1000.0 + boot_offset_s) * 1000), round(lat * 1e7), round(lon * 1e7), 0, 120000, 0, 0, 0, 0)
            for m in (hb, pos):
                f.write(struct.pack(">Q", int(wall * 1e6)) + m.pack(mav))


def test_tlog_figures_pair_by_wall_time_and_drop_zero_positions(tmp_path: Path) -> None:
    (tmp_path / "tlogs").mkdir()
    v = 20.0
    for sysid, name, dy, boot in ((1, "leader", 0.0, 0.0), (2, "follower_1", 300.0, 40.0), (3, "follower_2", -300.0, 80.0)):
        rows = [(1000.0, 0.0, 0.0, 0)]  # before the EKF origin: lat = lon = 0, not a position
        for k in range(1, 101):
            t = 1000.0 + k
            # follower_2 drifts in to 270 m for 20 s; AUTO from k = 5 to 95
            off = dy + (30.0 if name == "follower_2" and 40 <= k < 60 else 0.0)
            rows.append((t + 0.01 * sysid, 1000.0 + v * k, 2000.0 + off, 10 if 5 <= k < 95 else 12))
        _write_tlog(tmp_path / "tlogs" / f"{name}.tlog", sysid, boot, rows)
    f = tlog_figures(tmp_path, ORIGIN, (10000.0, 10000.0), 300.0)
    # the GCS's rules: no GPS_RAW_INT, so the first 3 vehicle seconds of positions do not count;
    # every tlog is cut where the first ends (the leader's, 0.01 s before the followers' last report)
    assert [f["reports"][n] for n in ("leader", "follower_1", "follower_2")] == [97, 96, 96]
    assert all(f["incursions"][n] == 0 for n in ("leader", "follower_1", "follower_2"))
    assert f["flown_distance_m"]["leader"] == pytest.approx(96 * v, rel=1e-3)
    assert f["flown_distance_m"]["follower_2"] == pytest.approx(93 * v + 2 * math.hypot(v, 30.0), rel=1e-3)
    assert f["window_wall_s"][0] == pytest.approx(1005.03, abs=0.01)  # the last one into AUTO
    assert f["window_wall_s"][1] == pytest.approx(1095.01, abs=0.01)  # the first one out of it
    assert f["formation_distance_error_m"]["max"] == pytest.approx(30.0, abs=0.5)
    assert f["formation_distance_error_m"]["p95"] == pytest.approx(30.0, abs=0.5)  # 20 of 180 samples-s at 30 m
    assert f["min_follower_separation_m"] == pytest.approx(570.0, abs=0.5)


def test_tlog_figures_count_points_outside_the_area_as_incursions(tmp_path: Path) -> None:
    (tmp_path / "tlogs").mkdir()
    for sysid, name, x0 in ((1, "leader", 100.0), (2, "follower_1", 100.0), (3, "follower_2", -100.0)):
        rows = [(1000.0 + k, x0 + 10.0 * k, 500.0 + 300.0 * (sysid - 1), 10) for k in range(21)]
        _write_tlog(tmp_path / "tlogs" / f"{name}.tlog", sysid, 0.0, rows)
    f = tlog_figures(tmp_path, ORIGIN, (10000.0, 10000.0), 300.0)
    assert f["incursions"]["leader"] == 0
    # follower_2 starts 100 m west of the area's edge: x = -100 .. 0 at 10 m/s, densified to 20 m
    # (the first 3 vehicle seconds of positions do not count, as in the GCS, without GPS_RAW_INT)
    assert f["incursions"]["follower_2"] == 7  # the reports at x = -70 .. -10 m


def test_offset_and_local_frame_are_inverse_on_the_ellipsoid() -> None:
    lat, lon = offset_deg(ORIGIN[0], ORIGIN[1], 12345.0, -5678.0)
    xy = to_local(np.array([lat]), np.array([lon]), ORIGIN)
    assert math.hypot(xy[0, 0] - 12345.0, xy[0, 1] + 5678.0) < 1e-6
