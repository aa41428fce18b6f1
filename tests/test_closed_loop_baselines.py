"""IAMSAR baselines flown closed-loop: runner + 3 simulated ArduPlanes over real UDP on 127.0.0.1 (issue 10).

In simulated time (:mod:`gcs.search.simtime`): the same outcome for the seed at any machine load.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from gcs.files.scenario import load_scenario  # noqa: E402
from gcs.search.demo import DemoOptions, run_demo  # noqa: E402
from gcs.search.runner import RunOptions  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["expanding-square", "sector"])
def test_demo_flies_an_iamsar_baseline_segment_by_segment_and_finds_scenario2s_target(tmp_path: Path,
                                                                                       name: str) -> None:
    sc = load_scenario(ROOT / "scenarios" / "scenario-2.json")
    record, summary = run_demo(sc, tmp_path, RunOptions(optimizer=name, seed=1), DemoOptions(speedup=50.0, seed=1),
                               sim_time=True, sim_limit_s=1200.0)
    # both patterns start at the prior's datum, where scenario II's target lies (planned: found at ~220 s)
    assert summary["found"], summary["end_reason"]
    assert sum(summary["obstacle_or_geofence_incursions"].values()) == 0
    assert all(v == 0 for v in summary["mission_current_regressions"].values())
    assert summary["segments"] >= 2
    segs = [json.loads(p.read_text()) for p in sorted((tmp_path / "segments").glob("segment_*.json"))]
    assert len(segs) == len(record.segments) and {s["origin"] for s in segs} == {name}
    assert all(s["stall_recovery_goal_m"] is None for s in segs)  # the detector never steers a fixed pattern
    assert not [e for e in record.events if e.kind == "stall"]
