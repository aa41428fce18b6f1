"""Ctrl-C of ``mts-gcs demo --headless``: SIGINT to the whole process group, as a terminal sends it.

The planner worker ignores SIGINT (its parent ends it), so no ``KeyboardInterrupt`` traceback
from inside a numba kernel reaches the terminal; the run directory keeps its record
(``summary.json`` with ``found: false``) and the figures are left to ``mts-gcs replay``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ctrl_c_of_demo_exits_130_within_2_s_without_traceback_and_keeps_the_summary(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "gcs.cli.main", "demo", "--headless", "--run-dir", str(run_dir)],
                         cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)  # its own process group, like a shell job
    seen: list[str] = []
    try:
        assert p.stderr is not None
        for line in p.stderr:  # the fleet flies and the worker plans ahead once a segment is planned
            seen.append(line)
            if " planned " in line and "segment 1:" in line:
                break
        assert any("segment 1:" in s for s in seen), "".join(seen)
        sent = time.monotonic()
        os.killpg(p.pid, signal.SIGINT)
        out, rest = p.communicate(timeout=30)
        took_s = time.monotonic() - sent
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    err = "".join(seen) + rest
    assert p.returncode == 130, err[-2000:]
    assert took_s < 2.0, f"exit took {took_s:.2f} s"
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
    assert "interrupted; vehicles told to loiter" in rest
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["found"] is False and summary["verdict"] == "cancelled"
    assert summary["provenance"]["ended_utc"] >= summary["provenance"]["started_utc"]


def test_ctrl_c_ends_a_run_that_swallowed_the_first_cancellation() -> None:
    """A single cancel() can be lost (3.11's wait_for); the run is cancelled again until it has ended."""
    import asyncio

    import pytest

    from gcs.cli.interrupt import run_interruptible

    swallowed: list[bool] = []

    async def stubborn_run() -> str:
        for _ in range(100):
            try:
                await asyncio.sleep(0.05)
            except asyncio.CancelledError:
                if not swallowed:
                    swallowed.append(True)  # as a racing wait_for returns its result instead
                    continue
                raise
        return "flew to the end"

    async def main() -> str:
        asyncio.get_running_loop().call_later(0.1, os.kill, os.getpid(), signal.SIGINT)
        return await run_interruptible(stubborn_run())

    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        asyncio.run(main())
    assert swallowed == [True] and time.monotonic() - t0 < 1.0


def test_a_run_winding_down_after_ctrl_c_is_not_cancelled_again() -> None:
    import asyncio

    import pytest

    from gcs.cli.interrupt import run_interruptible

    cancels: list[int] = []

    async def cleanup_taking_half_a_second() -> None:
        try:
            await asyncio.sleep(10)
        except asyncio.CancelledError:
            cancels.append(1)
            await asyncio.sleep(0.5)  # loiter commands, the record: must not be cut short
            cancels.append(2)
            raise

    async def main() -> None:
        asyncio.get_running_loop().call_later(0.05, os.kill, os.getpid(), signal.SIGINT)
        await run_interruptible(cleanup_taking_half_a_second(), stopping=lambda: bool(cancels))

    with pytest.raises(KeyboardInterrupt):
        asyncio.run(main())
    assert cancels == [1, 2]
