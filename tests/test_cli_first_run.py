"""The first run says that numba is compiling (instead of ~20 s of silence), later runs say nothing."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from gcs.cli.first_run import announce_compile, kernels_cached


def test_an_empty_numba_cache_is_announced_once_filled_it_is_not(tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    err = io.StringIO()
    assert not kernels_cached() and announce_compile(err)
    assert err.getvalue() == "mts-gcs: compiling planner kernels (first run only, 20-40 s; cached afterwards)...\n"
    cache = tmp_path / "work" / "planner"  # numba mirrors the source path under NUMBA_CACHE_DIR
    cache.mkdir(parents=True)
    (cache / "kernels.rollout_kernel-12.py311.nbi").write_bytes(b"")
    quiet = io.StringIO()
    assert kernels_cached() and not announce_compile(quiet)
    assert quiet.getvalue() == ""


def test_without_numba_cache_dir_the_planner_pycache_is_looked_at(tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert not kernels_cached(tmp_path)
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "cost._mass_curve_kernel-115.py311.nbi").write_bytes(b"")
    assert not kernels_cached(tmp_path)  # another module's cache: the kernels still compile
    (tmp_path / "__pycache__" / "kernels.et_kernel-40.py311.nbi").write_bytes(b"")
    assert kernels_cached(tmp_path)


def test_a_closed_loop_run_compiles_the_kernels_before_any_vehicle_flies(tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """``demo``/``fly`` compile in their own process first (a worker compiling in flight broke the formation)."""
    import gcs.study.warm as warm
    from gcs.cli.first_run import compile_first

    calls: list[int] = []
    monkeypatch.setattr(warm, "warm_planner_kernels", lambda: calls.append(1) or 3.2)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    err = io.StringIO()
    assert compile_first(err) and calls == [1]
    assert err.getvalue().splitlines() == [
        "mts-gcs: compiling planner kernels (first run only, 20-40 s; cached afterwards)...",
        "mts-gcs: planner kernels compiled in 3 s",
    ]
    (tmp_path / "kernels.rollout_kernel-12.py311.nbi").write_bytes(b"")
    quiet = io.StringIO()
    assert not compile_first(quiet) and calls == [1] and quiet.getvalue() == ""


def _signatures() -> dict[str, int]:
    import sys

    import numba

    out = {}
    for mod_name, mod in list(sys.modules.items()):
        if mod_name.startswith("planner") and mod is not None:
            for name, f in vars(mod).items():
                if isinstance(f, numba.core.registry.CPUDispatcher):
                    out[f"{f.__module__}.{name}"] = len(f.signatures)
    return out


def test_the_warm_up_reaches_every_kernel_a_closed_loop_run_uses() -> None:
    """After the warm-up, a demo segment with hand-over and a pattern compile nothing new (numba's dispatchers)."""
    import json

    import numpy as np

    from gcs.study.warm import warm_planner_kernels
    from planner.lawnmower import plan_lawnmower
    from planner.scenario import Scenario
    from planner.search import plan_mission

    warm_planner_kernels()
    before = _signatures()
    d = json.loads((Path(__file__).resolve().parents[1] / "scenarios" / "scenario-2.json").read_text())
    d["stop"] = {"mode": "segments", "segments": 2}
    sc = Scenario.model_validate(d)
    plan_mission(sc, "acor", np.random.default_rng(1), seed=1)
    plan_lawnmower(sc)
    after = _signatures()
    grown = {k: (before.get(k, 0), v) for k, v in after.items() if v > before.get(k, 0)}
    assert not grown, grown
    assert before.get("planner.kernels.simulate_kernel", 0) >= 1 and before.get("planner.kernels.rollout_kernel", 0) >= 1
