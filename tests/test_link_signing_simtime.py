"""A closed-loop search with a signing key on both sides (issue 14), in simulated time.

The same demo as ``tests/test_simtime_e2e.py`` (scenario II, seed 2) with ``signing``: the stub
fleet signs and obeys only frames signed with the key, the GCS links sign and drop anything
else.  On a simulated clock the outcome does not depend on the machine's speed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

from gcs.files.scenario import load_scenario  # noqa: E402
from gcs.link.signing import SigningConfig, keygen  # noqa: E402
from gcs.search.demo import DemoOptions, run_demo  # noqa: E402
from gcs.search.runner import RunOptions  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.timeout(900)


def test_a_signed_closed_loop_search_finds_the_survivor_and_drops_nothing_of_its_own(tmp_path: Path) -> None:
    key = keygen(tmp_path / "fleet.key")
    sc = load_scenario(REPO / "scenarios" / "scenario-2.json")
    dopts = DemoOptions(speedup=50.0, seed=2, signing=SigningConfig.from_file(key))
    run_demo(sc, tmp_path / "run", RunOptions(seed=2), dopts, sim_time=True, sim_limit_s=1200.0)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["clock"] == "simulated" and summary["found"]
    security = summary["link_security"]
    assert sorted(security) == ["follower_1", "follower_2", "leader"]
    for name, report in security.items():
        assert report["signed"], name
        assert report["unsigned"] == report["bad_signature"] == report["foreign"] == 0, (name, report)
    assert json.loads(Path(str(key) + ".timestamp").read_text())["timestamp"] > 0
