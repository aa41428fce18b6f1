"""A closed-loop search in simulated time is a function of its seed (issue 11, "What must be shown").

The same demo (scenario II, 10 % loss each way, a 5 s cut of follower_2's link) runs once in this
process through :func:`gcs.search.demo.run_demo` and once as ``mts-gcs demo --headless --sim-time``
in a subprocess (another PYTHONHASHSEED, another set of free ports, another planner process): the
two ``summary.json`` files are equal except for the fields that are wall-clock records by
definition.  A third run with another loss seed must differ, so the equality is not vacuous.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from gcs.files.scenario import load_scenario  # noqa: E402
from gcs.search.demo import DemoOptions, run_demo  # noqa: E402
from gcs.search.runner import RunOptions  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "scenario-2.json"
#: wall-clock records, never used for a decision: the planner's CPU seconds and the tlog window's UNIX stamps
WALL_FIELDS = ("planning_time_s", "time_base.window_unix_s", "provenance")  # provenance: when, where, which command


def _without_wall_fields(summary: dict[str, Any]) -> dict[str, Any]:
    out = json.loads(json.dumps(summary))
    for dotted in WALL_FIELDS:
        *parents, leaf = dotted.split(".")
        node = out
        for p in parents:
            node = node[p]
        assert leaf in node, f"{dotted} is no longer in summary.json: update WALL_FIELDS"
        del node[leaf]
    return out


def _demo_options(seed: int) -> DemoOptions:
    return DemoOptions(speedup=50.0, seed=seed, loss=0.10, cut_vehicle=2, cut_at_wall_s=0.2, cut_duration_s=5.0)


def _cli_run(run_dir: Path, seed: int) -> dict[str, Any]:
    env = dict(os.environ, MAVLINK20="1", PYTHONPATH=str(REPO), PYTHONHASHSEED="12345")
    r = subprocess.run(
        [sys.executable, "-m", "gcs.cli.main", "demo", "--headless", "--sim-time", "--scenario", str(SCENARIO),
         "--speedup", "50", "--seed", str(seed), "--loss", "0.1", "--cut-vehicle", "2", "--cut-at-s", "0.2",
         "--cut-duration-s", "5", "--run-dir", str(run_dir)],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600,  # hang guard only
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "simulated run time" in r.stdout, r.stdout
    return dict(json.loads((run_dir / "summary.json").read_text()))


def test_two_runs_with_the_same_seed_give_identical_summaries_and_another_seed_does_not(tmp_path: Path) -> None:
    sc = load_scenario(SCENARIO)
    _, first = run_demo(sc, tmp_path / "a", RunOptions(seed=2), _demo_options(2), sim_time=True, sim_limit_s=1200.0)
    on_disk = json.loads((tmp_path / "a" / "summary.json").read_text())
    second = _cli_run(tmp_path / "b", 2)
    assert on_disk["clock"] == second["clock"] == "simulated"
    assert on_disk["found"] and on_disk["flight_time_s"] > 100.0  # a real search, lost packets and all
    assert any(e["kind"] == "link_lost" for e in on_disk["link_events"])
    a, b = _without_wall_fields(on_disk), _without_wall_fields(second)
    differing = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
    assert differing == [], {k: (a.get(k), b.get(k)) for k in differing}
    assert len(first["planning_time_s"]) == len(second["planning_time_s"])  # the same plans, timed differently
    # the segments planned (files of their own) are the same too
    for seg in sorted((tmp_path / "a" / "segments").glob("segment_*.json")):
        assert seg.read_text() == (tmp_path / "b" / "segments" / seg.name).read_text(), seg.name
    # another seed (loss pattern and planner draws) is another run
    run_demo(sc, tmp_path / "c", RunOptions(seed=5), _demo_options(5), sim_time=True, sim_limit_s=1200.0)
    third = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert _without_wall_fields(third) != a
