"""The sweep hand-over flown closed-loop: runner + 3 simulated ArduPlanes over real UDP, simulated time (issue 10).

The benchmark measures ``plan_mission``, which hands the remaining belief over to a sweep; the loop
must fly the same rule (:mod:`gcs.search.handover`).  A wide ring (r50 4 km, r95 12.8 km) around the
IPP, the formation starting 1 km south of it: the rule arms after the first MTS segment and hands
over to lanes across the ring; the hidden target lies at 0.78 r95 from the IPP, on a lane the sweep
flies early (that lane order belongs to ACO_R's first segment: the start grid, which changes it, is
off here as in the tails-alone tests).  In simulated time (:mod:`gcs.search.simtime`), so the outcome is the seed's at any load.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from test_search_handover import RING4, _scenario

os.environ.setdefault("MAVLINK20", "1")

from gcs.search.demo import DemoOptions, run_demo  # noqa: E402
from gcs.search.runner import RunOptions  # noqa: E402

TARGET = (5000.0, 15200.0)


def test_a_wide_ring_is_handed_over_to_a_sweep_in_the_loop_and_the_sweep_finds_the_target(tmp_path: Path) -> None:
    sc = _scenario(RING4, {"x_m": 15000.0, "y_m": 14000.0, "heading_deg": 0.0}, cap_s=4000.0, target=TARGET,
                   start_grid=False)
    record, summary = run_demo(sc, tmp_path, RunOptions(seed=1), DemoOptions(speedup=50.0, seed=1),
                               sim_time=True, sim_limit_s=900.0)
    assert summary["found"], summary["end_reason"]
    r = RING4["rings"]
    assert math.dist(TARGET, (RING4["ipp_x_m"], RING4["ipp_y_m"])) >= 0.75 * r["r95_m"]  # type: ignore[index]
    origins = [s.origin for s in record.segments]
    assert origins[0] == "optimizer" and "sweep" in origins
    first_sweep = next(s for s in record.segments if s.origin == "sweep")
    det = record.detection
    assert det is not None and det["search_time_s"] > first_sweep.t_start_s  # found while sweeping
    handovers = [e for e in record.events if e.kind == "handover"]
    assert len(handovers) == 1 and handovers[0].data["segment"] == first_sweep.index
    # the run's segment files record the origin; each continues where the previous one ended
    segs = [json.loads(p.read_text()) for p in sorted((tmp_path / "segments").glob("segment_*.json"))]
    assert [s["origin"] for s in segs] == origins
    for a, b in zip(record.segments[:-1], record.segments[1:], strict=True):
        assert a.t_end_s == b.t_start_s
    assert sum(summary["obstacle_or_geofence_incursions"].values()) == 0
    assert all(v == 0 for v in summary["mission_current_regressions"].values())
    assert summary["verdict"] == "found"
