"""Issue 12 on real ArduPlane SITL: the slot law holds three ArduPlanes in formation, calm and in 5 m/s wind.

A 24-segment search of ``scenarios/arduplane.json`` (:mod:`formation_arduplane`: ``mts-gcs fly
--formation-law slot`` against three fresh ArduPlane SITL instances at speed-up 4; in wind with
``SIM_WIND_SPD 5``, ``SIM_WIND_DIR 270`` and the scenario's ``wind`` block, so the planner plans
for it).  One fleet at a time, stopped after each run.  Issue 12's bounds after the formation is
established (60 s of leader vehicle time after AUTO): follower distance error p95 <= 10 % of d_LF
calm and <= 15 % in wind, along-track slot error p95 <= 50 m, azimuth inside [28, 92] deg >= 95 %.
The figures are taken where the three SITL processes kept a common pace (:func:`formation_arduplane._pace`):
at load ~7 on 2 cores an instance starved of CPU stops for a second while the others fly on (one calm
run: 24.6 % over the whole flight, 7.0 % and slot 31/31 m outside the 26 % of it after such faults).
Measured (one run each, 2026-12-17, load ~6): calm 7.0 % (12.5 % over the whole flight), azimuth
inside 100 %, slot 28/37 m, 33 % left out; 5 m/s 10.0 % (9.7 %), 99.4 %, 32/39 m, 10 % left out.

Skips/fails like ``test_arduplane_sitl.py`` (``MTS_ARDUPLANE``, ``MTS_REQUIRE_ARDUPLANE``).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from arduplane_sitl import require_binary
from formation_arduplane import fly_arduplane

os.environ.setdefault("MAVLINK20", "1")

pytestmark = pytest.mark.timeout(1800)


@pytest.mark.parametrize(("wind_m_s", "distance_pct", "slot_m", "azimuth_share"), [
    (0.0, 10.0, 50.0, 0.95),
    (5.0, 15.0, 50.0, 0.95),
])
def test_slot_law_holds_three_arduplanes_in_formation(tmp_path: Path, wind_m_s: float, distance_pct: float,
                                                       slot_m: float, azimuth_share: float) -> None:
    require_binary()
    f = fly_arduplane(tmp_path / "run", wind_m_s)  # at formation_arduplane.SPEEDUP (4)
    f.pop("series")  # the failure messages show the figures and the instances' clocks, not the time series
    assert not f["timed_out"] and f["exit"] == 0, f
    assert f["segments"] >= 20, f
    # the figures leave out the seconds in which the three SITL processes did not keep a common pace (a
    # starved instance stops while the others fly on; formation_arduplane._pace) and 30 s after each: at
    # most half the flight, else the machine was too loaded to measure the keeper at all
    assert f["excluded_share"] <= 0.5 and f["samples"] > 600, f  # 0.1 s grid of wall time after the first 60 s
    assert f["distance_p95_pct"] <= distance_pct, f
    assert f["azimuth_inside"] >= azimuth_share, f
    assert set(f["slot_p95_m"]) == {"follower_1", "follower_2"}, f
    assert all(v is not None and v <= slot_m for v in f["slot_p95_m"].values()), f
