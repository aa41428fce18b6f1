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
