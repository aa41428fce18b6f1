"""The default ``slot`` law on ``mts-gcs demo``'s plain stub airframe (1 s speed lag, instant roll; issue 12).

The slot law's airspeed schedule is solved for the airframe's own speed lag, which the demo passes
(``RunOptions.speed_time_constant_s``, :func:`gcs.search.demo.sim_run_options`).  Solved for
ArduPlane's 6 s on this 1 s airframe it led every speed step by seconds (``demo --sim-time``,
speed-up 1: formation p95 5.1 % of d_LF against the old law's 1.4 %).  The same 20-segment run as
``tests/test_formation_wind_simtime.py`` (:mod:`formation_simtime`, simulated time, seed 1), calm.

Measured (deterministic): distance p95 3.1 % of d_LF, azimuth inside [28, 92] deg 99.9 %, slot error
p95 10/11 m; the ``lag`` law on the same run 3.3 %, 92.1 % (``benchmarks/formation_keeping.py --plain``).
"""

from __future__ import annotations

from pathlib import Path

from formation_simtime import fly_simtime


def test_slot_law_holds_the_plain_stub_formation_told_its_own_speed_lag(tmp_path: Path) -> None:
    f = fly_simtime(tmp_path / "run", 0.0, "slot", arduplane_dynamics=False)
    assert f["segments"] == 20 and f["samples"] > 1000, f
    assert f["distance_p95_pct"] <= 5.0, f
    assert f["azimuth_inside"] >= 0.95, f
    assert set(f["slot_p95_m"]) == {"follower_1", "follower_2"}, f
    assert all(v is not None and v <= 20.0 for v in f["slot_p95_m"].values()), f
