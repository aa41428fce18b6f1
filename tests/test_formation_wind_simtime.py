"""The slot law holds the formation of ArduPlane-like stub aircraft, calm and in wind (issue 12).

A 20-segment closed-loop search of scenario II in simulated time (:mod:`formation_simtime`: stub
ArduPlane profile, :func:`sitl_stub.arduplane.arduplane_dynamics` with its 6 s speed lag, wind from
250 deg in the scenario's ``wind`` block, so the planner plans for it (:mod:`planner.wind`), seed 1),
so the figures are the same at any machine speed.  Issue 12's bounds, all asserted after the first
60 s: follower distance error p95 <= 10 % of d_LF calm, <= 15 % in wind; along-track slot error p95
<= 50 m; azimuth inside [28, 92] deg >= 95 % of the time.

Measured (deterministic): calm 3.5 %, slot 29/28 m, azimuth 99.5 %; 5 m/s 4.1 %, 29/29 m, 99.7 %;
8 m/s 3.8 %, 34/33 m, 99.4 %.  Before the airspeed schedule, the per-report keeper, the plan-progress
fix and planning in wind: 4.8 %, 67/60 m, 96 % calm; 6.0 %, 95/137 m, 88 % at 5 m/s; 8 m/s ended
after 16 segments ("no feasible segment").
"""

from __future__ import annotations

from pathlib import Path

import pytest
from formation_simtime import fly_simtime


@pytest.mark.parametrize(("wind_m_s", "distance_bound_pct"), [(0.0, 10.0), (5.0, 15.0), (8.0, 15.0)])
def test_slot_law_meets_the_issue_bounds_on_arduplane_like_stub_aircraft_calm_and_in_wind(
        tmp_path: Path, wind_m_s: float, distance_bound_pct: float) -> None:
    f = fly_simtime(tmp_path / "run", wind_m_s, "slot")
    assert f["segments"] == 20, f
    assert f["samples"] > 1000, f  # ~26 min of flight paired at 1 s, after the first 60 s
    assert f["distance_p95_pct"] <= distance_bound_pct, f
    assert f["azimuth_inside"] >= 0.95, f
    assert set(f["slot_p95_m"]) == {"follower_1", "follower_2"}, f
    assert all(v is not None and v <= 50.0 for v in f["slot_p95_m"].values()), f
