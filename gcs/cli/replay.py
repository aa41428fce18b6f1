"""``mts-gcs replay RUN_DIR [--out DIR] [--upload URL,URL,URL]``: figures and report again from a run's record.

The figures are recomputed from the tlogs (:mod:`gcs.study.replay`) into ``RUN_DIR/replay`` (or
``--out``; an existing folder gets ``-2``, ``-3``...: nothing of the record is overwritten).
``--upload`` sends each vehicle's last accepted mission (``missions/VEHICLE_upload_N.plan`` with the
highest N, fence included) to the vehicles again and verifies them, as ``mts-gcs upload`` does.
"""

from __future__ import annotations

import argparse
import asyncio
import re
import sys
from pathlib import Path
from typing import Any

from gcs.cli import argtypes
from gcs.cli.argtypes import CliError
from gcs.cli.signing import add_signing_argument

__all__ = ["add_replay_parser", "cmd_replay", "last_uploads"]


def add_replay_parser(subparsers: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "replay", help="re-render a run directory's figures and report from its tlogs (and re-upload its missions)")
    p.add_argument("run_dir", help="a run directory written by mts-gcs demo or fly")
    p.add_argument("--out", default=None, help="folder for the figures and report (default RUN_DIR/replay)")
    p.add_argument("--upload", type=argtypes.link_urls, default=None, metavar="URL,URL,URL",
                   help="upload each vehicle's last mission again (leader, follower 1, follower 2) and verify it")
    p.add_argument("--heartbeat-timeout-s", type=argtypes.positive_float, default=10.0,
                   help="with --upload: wait this long for each vehicle's heartbeat (default 10)")
    p.add_argument("--retries", type=argtypes.integer(0, 20), default=5, help="with --upload: retries per vehicle")
    p.add_argument("--ignore-home", action="store_true", help="with --upload: never compare item 0 (the home)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_signing_argument(p)
    p.set_defaults(func=cmd_replay)
    return p


def _fresh(path: Path) -> Path:
    p, k = path, 1
    while p.exists():
        k += 1
        p = path.with_name(f"{path.name}-{k}")
    return p


def last_uploads(run_dir: Path) -> dict[str, Path]:
    """Per vehicle, the ``.plan`` of its last accepted upload (highest N)."""
    from planner.search import VEHICLES

    out: dict[str, Path] = {}
    for name in VEHICLES:
        numbered = []
        for p in (run_dir / "missions").glob(f"{name}_upload_*.plan"):
            m = re.fullmatch(rf"{name}_upload_(\d+)\.plan", p.name)
            if m:
                numbered.append((int(m.group(1)), p))
        if not numbered:
            raise CliError(f"--upload: {run_dir / 'missions'} holds no {name}_upload_N.plan (nothing was sent)")
        out[name] = max(numbered)[1]
    return out


def _reupload(args: argparse.Namespace, run_dir: Path) -> int:
    from gcs.cli.mission import _upload
    from gcs.files.qgc_plan_read import read_qgc_plan

    plans = last_uploads(run_dir)
    if len(args.upload) != len(plans):
        raise CliError(f"--upload: expected {len(plans)} URLs (leader, follower 1, follower 2), got {len(args.upload)}")
    names = list(plans)
    try:
        read = [read_qgc_plan(plans[n]) for n in names]
    except ValueError as exc:
        raise CliError(str(exc)) from None
    missions = [list(r.mission_items) for r in read]
    fences = [list(r.fence_items) for r in read] if any(r.fence_items for r in read) else None
    ns = argparse.Namespace(vehicles=args.upload, quiet=args.quiet, retries=args.retries,
                            ignore_home=args.ignore_home, heartbeat_timeout_s=args.heartbeat_timeout_s,
                            signing_key=args.signing_key)
    result = asyncio.run(_upload(ns, names, missions, fences, None))
    for v in result.vehicles:
        print(f"{v.name} ({v.url}, {plans[v.name].name}): {v.summary()}")
    good = sum(v.ok for v in result.vehicles)
    print(f"{good}/{len(result.vehicles)} vehicles hold the run's last missions")
    return 0 if result.ok else 1


def cmd_replay(args: argparse.Namespace) -> int:
    from gcs.cli.mission import _UsageError
    from gcs.study.replay import ReplayError, replay_run

    run_dir = Path(args.run_dir)
    out = _fresh(Path(args.out) if args.out else run_dir / "replay")
    try:
        _, files = replay_run(run_dir, out)
    except ReplayError as exc:
        raise CliError(f"run_dir: {exc}") from None
    print(f"wrote {len(files)} files in {out}")
    print((out / "report.txt").read_text(encoding="utf-8"), end="", file=sys.stdout)
    if args.upload is None:
        return 0
    try:
        return _reupload(args, run_dir)
    except _UsageError as exc:
        raise CliError(str(exc)) from None
