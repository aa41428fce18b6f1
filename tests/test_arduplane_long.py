"""A search of more than 3600 s of vehicle time on real ArduPlane SITL without NO_SPACE (issue 9).

``scenarios/arduplane-long.json`` (arduplane.json's airframe over 30 km x 30 km,
time cap 4000 s of plan, ~35 s segments) flown by ``mts-gcs fly --max-mission-items 600``
on three ArduPlane SITL instances at speed-up 12: ~6 minutes wall on this 2-core
machine, inside CI's budget.  600, not the default 300: a follower's 300 s
look-ahead is ~230 items, and the rolling window re-bases only when the rest of
the mission fits in the slots already flown (rest <= capacity / 2), so with 300 a
follower's window could not roll and it ended at its last loiter.
Every uploaded mission must fit ArduPlane's capacity (655 items in SITL): no
``MISSION_ACK(NO_SPACE)`` once flying, no vehicle left holding at its last
loiter, every vehicle in AUTO to the end, and the verdict of a search ended by
its time cap without a target: ``not_found`` with no degradation (exit 1, see
:mod:`gcs.search.verdict`), never ``degraded``.  The homes are the formation's start
slots (the take-off run is left out of the missions).  Skips/fails like
``test_arduplane_sitl.py`` (``MTS_ARDUPLANE``, ``MTS_REQUIRE_ARDUPLANE``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from arduplane_sitl import arduplane_fleet, formation_homes, mission_answers, origin_for, require_binary, run_cli

os.environ.setdefault("MAVLINK20", "1")

pytestmark = pytest.mark.timeout(3600)

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "scenarios" / "arduplane-long.json"
SPEEDUP = 12.0
#: the GCS's rolling-window limit for this flight (ArduPlane SITL holds 655)
MAX_ITEMS = 600
AUTO = 10
RTL = 11


def test_fly_more_than_3600_s_of_search_on_arduplane_without_no_space(tmp_path: Path) -> None:
    require_binary()
    scenario = json.loads(SCENARIO.read_text())
    origin = origin_for(scenario)
    run_dir = tmp_path / "run"
    with arduplane_fleet(formation_homes(scenario, origin), speedup=SPEEDUP) as fleet:
        # ~6 min wall expected; the guard (SIGINT, run directory still written) only catches a hang
        r = run_cli(["fly", str(SCENARIO), "--vehicles", ",".join(fleet.urls),
                     "--origin", f"{origin[0]:.9f},{origin[1]:.9f},{origin[2]:g}", "--run-dir", str(run_dir),
                     "--max-mission-items", str(MAX_ITEMS)],
                    timeout_s=1500)
    tail = r.tail
    summary = json.loads((run_dir / "summary.json").read_text())
    assert not r.timed_out, f"no end after 1500 s wall ({summary['flight_time_s']:.0f} s of flight): {tail}"
    assert summary["flight_time_s"] >= 3600.0, tail
    for name in ("leader", "follower_1", "follower_2"):
        no_space, largest, modes = mission_answers(run_dir / "tlogs" / f"{name}.tlog")
        assert no_space == 0, f"{name}: {no_space} NO_SPACE answers in flight (largest upload {largest} items)"
        assert largest <= MAX_ITEMS, f"{name}: an upload of {largest} items (limit {MAX_ITEMS}; ArduPlane SITL holds 655)"
        assert summary["upload_failures"][name] == 0, f"{name}: {summary['upload_failures'][name]} failed uploads"
        assert not summary["loitered_before_end"][name], f"{name} held at its last loiter"
        assert modes[:1] == [AUTO] and RTL not in modes, f"{name}: modes in flight {modes}"
    # ended by the time cap with the leader on its plan (not "... the leader was behind its plan")
    assert summary["end_reason"] == "time cap reached", tail
    # no target, ended by the time cap: not_found (exit 1), with nothing that makes it degraded (exit 3)
    assert (summary["verdict"], summary["verdict_reasons"]) == ("not_found", []), summary["verdict_reasons"]
    assert r.returncode == 1, tail

