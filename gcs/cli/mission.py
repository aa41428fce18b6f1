"""``mts-gcs upload`` and ``mts-gcs download``: missions to and from vehicles over MAVLink 2.

``gcs/cli/main.py`` calls :func:`add_upload_parser` and :func:`add_download_parser`
with its sub-parsers; each sets ``func`` (returning the exit status)::

    mts-gcs upload plan.json --vehicles udp:127.0.0.1:14550,udp:127.0.0.1:14551,udp:127.0.0.1:14552
        [--origin LAT,LON,ALT (only when the plan records none)] [--fence] [--altitude-m 120] [--tlog-dir DIR] ...
    mts-gcs download --vehicle udp:127.0.0.1:14550 --out leader.plan [--fence]

``upload`` builds one mission per plan vehicle (``leader``, ``follower_1``,
``follower_2``, in that order = the order of the URLs), uploads them
concurrently with one progress bar per vehicle, downloads each list again
and compares it item by item, and prints one result line per vehicle.  Exit
status: 0 when every vehicle holds exactly its mission, 1 otherwise, 2 for
bad input (a flag, the plan file, a missing or conflicting origin), which names the flag or field.

``download`` writes a QGroundControl ``.plan`` (mission and, with
``--fence``, the fence) or a ``QGC WPL 110`` ``.waypoints`` file (mission
only), chosen by the extension, atomically.

Examples
--------
>>> import argparse
>>> parser = argtypes.ArgumentParser(prog="mts-gcs")
>>> sub = parser.add_subparsers(dest="command")
>>> _ = add_upload_parser(sub)
>>> args = parser.parse_args(["upload", "plan.json", "--vehicles", "udp:127.0.0.1:14550,tcp:10.0.0.5:5760"])
>>> [str(u) for u in args.vehicles], args.altitude_m
(['udp:127.0.0.1:14550', 'tcp:10.0.0.5:5760'], 120.0)
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gcs.cli import argtypes
from gcs.cli.errors import connect_error
from gcs.cli.signing import add_signing_argument, security_lines
from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.link.connection import LinkError, MavLink
from gcs.mission.fleet_upload import DEFAULT_DOWNLOAD_CONFIG, upload_and_verify
from gcs.mission.transfer import download
from gcs.mission.upload_report import FleetUploadResult, RetryPolicy, UploadProgress
from gcs.protocol import MissionItemInt, MissionType, Result, TransferOutcome

__all__ = ["DEFAULT_ORIGIN", "add_download_parser", "add_upload_parser", "main"]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2

#: ArduPilot SITL's default home (CMAC, Canberra), the default of ``mts-gcs sitl``; never a default here.
DEFAULT_ORIGIN = GeoOrigin(-35.363262, 149.165237, 584.0)

_RETRYABLE_DOWNLOAD = frozenset({Result.TIMEOUT, Result.DENIED, Result.CANCELLED, Result.ERROR, Result.BUSY})


class _UsageError(Exception):
    """Bad input: printed as one line, exit status 2."""


# --------------------------------------------------------------------------- argument types

_retries = argtypes.integer(0, 20)


# --------------------------------------------------------------------------- parsers


def add_upload_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``upload`` sub-command to ``subparsers`` (from ``add_subparsers()``)."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "upload",
        help="upload the plan's missions to the vehicles and verify them by download",
        description=(
            "Build one ArduPilot mission per plan vehicle (leader, follower_1, follower_2 = the order of "
            "--vehicles), upload them concurrently, download each again and compare item by item. "
            "Exit 0 only if every vehicle holds exactly its mission."
        ),
    )
    p.add_argument("plan", help="plan.json written by 'mts-gcs plan'")
    p.add_argument("--vehicles", type=argtypes.link_urls, required=True, metavar="URL,URL,...",
                   help="one link URL per plan vehicle: udp:HOST:PORT (send to the vehicle), "
                        "udpin:HOST:PORT (listen) or tcp:HOST:PORT")  # fmt: skip
    p.add_argument("--origin", type=argtypes.origin, default=None, metavar="LAT,LON,ALT",
                   help="geodetic origin of the plan's local frame (ALT = home altitude AMSL) when the plan "
                        "records none; must agree with the plan's when it does (no default)")  # fmt: skip
    p.add_argument("--fence", action="store_true", help="also upload the geofence (area + grown obstacles)")
    p.add_argument("--altitude-m", type=argtypes.positive_float, default=120.0,
                   help="cruise altitude above home (default 120)")  # fmt: skip
    p.add_argument("--tlog-dir", metavar="DIR", help="write one NAME.tlog per vehicle into DIR")
    p.add_argument("--heartbeat-timeout-s", type=argtypes.positive_float, default=10.0,
                   help="wait this long for each vehicle's heartbeat (default 10)")  # fmt: skip
    p.add_argument("--retries", type=_retries, default=5,
                   help="retries per transfer on NO_SPACE, TIMEOUT, ... with backoff (default 5)")  # fmt: skip
    p.add_argument("--ignore-home", action="store_true",
                   help="never compare item 0 (home) in full (automatic when the heartbeat says ArduPilot, "
                        "which reports its own home there)")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_signing_argument(p)
    p.set_defaults(func=cmd_upload)
    return p


def add_download_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``download`` sub-command to ``subparsers``."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "download",
        help="download a vehicle's mission into a .plan or .waypoints file",
        description="Download the mission (and with --fence the geofence) of one vehicle; the file type "
        "follows the extension of --out (.plan: QGroundControl, .waypoints: QGC WPL 110).",
    )
    p.add_argument("--vehicle", type=argtypes.link_url, required=True, metavar="URL",
                   help="udp:HOST:PORT, udpin:... or tcp:...")  # fmt: skip
    p.add_argument("--out", required=True, metavar="FILE", help="file.plan or file.waypoints (written atomically)")
    p.add_argument("--fence", action="store_true", help="also download the geofence (.plan only)")
    p.add_argument("--heartbeat-timeout-s", type=argtypes.positive_float, default=10.0,
                   help="wait this long for the vehicle's heartbeat (default 10)")  # fmt: skip
    p.add_argument("--retries", type=_retries, default=3, help="retries of a failed download (default 3)")
    p.add_argument("--tlog", metavar="FILE", help="write the exchange to this .tlog")
    add_signing_argument(p)
    p.set_defaults(func=cmd_download)
    return p


# --------------------------------------------------------------------------- upload


def _error(message: str) -> int:
    print(f"mts-gcs: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def _build_missions(
    args: argparse.Namespace,
) -> tuple[list[str], list[list[MissionItemInt]], list[list[MissionItemInt]] | None]:
    from gcs.files.plan import read_plan
    from gcs.mission.from_plan import fence_from_plan, missions_from_plan
    from gcs.mission.options import MissionOptions

    try:
        plan = read_plan(args.plan)
    except ValueError as exc:
        raise _UsageError(f"plan: {exc}") from None
    except OSError as exc:
        raise _UsageError(f"plan: {args.plan}: {exc.strerror or exc}") from None
    from gcs.files.plan import plan_origin
    from gcs.geo.origin import resolve_origin

    if len(args.vehicles) != len(plan["vehicles"]):
        raise _UsageError(f"--vehicles: expected {len(plan['vehicles'])} URLs (one per plan vehicle: "
                          f"{', '.join(plan['vehicles'])}), got {len(args.vehicles)}")
    try:
        frame = LocalFrame(resolve_origin(plan_origin(plan, str(args.plan)), args.origin, str(args.plan)))
    except ValueError as exc:
        raise _UsageError(str(exc)) from None
    try:
        missions = missions_from_plan(plan, frame, MissionOptions(altitude_m=args.altitude_m))
        fence = fence_from_plan(plan, frame) if args.fence else None
    except ValueError as exc:
        raise _UsageError(str(exc)) from None
    names = list(missions)
    if len(args.vehicles) != len(names):
        raise _UsageError(
            f"--vehicles: expected {len(names)} URLs (one per plan vehicle: {', '.join(names)}), "
            f"got {len(args.vehicles)}"
        )
    fences = None if fence is None else [list(fence) for _ in names]
    return names, [missions[n] for n in names], fences


def _tlog_dir(args: argparse.Namespace) -> Path | None:
    if not args.tlog_dir:
        return None
    folder = Path(args.tlog_dir)
    if folder.exists() and not folder.is_dir():
        raise _UsageError(f"--tlog-dir: {folder} exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _UsageError(f"--tlog-dir: cannot create {folder}: {exc.strerror or exc}") from None
    return folder


class _Bars:
    """One tqdm bar per vehicle (progress in per mille), or nothing when quiet."""

    def __init__(self, names: Sequence[str], quiet: bool) -> None:
        self._bars: list[Any] = []
        if quiet:
            return
        from tqdm import tqdm

        width = max(len(n) for n in names)
        self._bars = [
            tqdm(
                total=1000,
                desc=n.ljust(width),
                position=i,
                leave=True,
                file=sys.stderr,
                bar_format="{desc} {bar} {percentage:3.0f}%{postfix}",
            )  # fmt: skip
            for i, n in enumerate(names)
        ]

    def update(self, event: UploadProgress) -> None:
        if not self._bars:
            return
        bar = self._bars[event.index]
        bar.n = round(1000 * event.fraction)
        srtt = event.rtt.split(",")[0] if event.rtt.startswith("srtt") else ""  # round-trip estimate
        bar.set_postfix_str(f"{event.phase} ({srtt})" if srtt else event.phase, refresh=False)
        bar.refresh()

    def close(self) -> None:
        for bar in self._bars:
            bar.close()


async def _upload(
    args: argparse.Namespace,
    names: list[str],
    missions: list[list[MissionItemInt]],
    fences: list[list[MissionItemInt]] | None,
    tlog_dir: Path | None,
) -> FleetUploadResult:
    links = [
        MavLink(url, name=name, tlog=None if tlog_dir is None else tlog_dir / f"{name}.tlog", signing=args.signing_key)
        for name, url in zip(names, args.vehicles, strict=True)
    ]
    args.links = links  # for the security lines of the output
    bars = _Bars(names, args.quiet)
    try:
        for link in links:
            try:
                await link.open()
            except OSError as exc:
                raise _UsageError(f"--vehicles: {connect_error(link.url, exc)}") from None
        return await upload_and_verify(
            links,
            missions,
            fences,
            names=names,
            retry=RetryPolicy(max_attempts=args.retries + 1),
            compare_home=False if args.ignore_home else None,
            heartbeat_timeout_s=args.heartbeat_timeout_s,
            on_progress=bars.update,
        )
    finally:
        bars.close()
        for link in links:
            await link.close()


def cmd_upload(args: argparse.Namespace) -> int:
    """Run ``mts-gcs upload``; returns the exit status."""
    try:
        names, missions, fences = _build_missions(args)
        tlog_dir = _tlog_dir(args)
    except _UsageError as exc:
        return _error(str(exc))
    try:
        result = asyncio.run(_upload(args, names, missions, fences, tlog_dir))
    except _UsageError as exc:  # refused, a URL that does not resolve, a port already in use (udpin)
        return _error(str(exc))
    for v in result.vehicles:
        sysid = f"sysid {v.system_id}" if v.system_id is not None else "no sysid"
        print(f"{v.name} ({v.url}, {sysid}): {v.summary()} [{v.total_s:.1f} s]")
    good = sum(v.ok for v in result.vehicles)
    print(f"{good}/{len(result.vehicles)} vehicles verified in {result.elapsed_s:.1f} s")
    for line in security_lines(args.links):
        print(line)
    return EXIT_OK if result.ok else EXIT_FAILED


# --------------------------------------------------------------------------- download


def _out_kind(args: argparse.Namespace) -> str:
    out = Path(args.out)
    kind = out.suffix.lower()
    if kind not in (".plan", ".waypoints"):
        raise _UsageError(f"--out: expected a file name ending in .plan or .waypoints, got {args.out!r}")
    if args.fence and kind != ".plan":
        raise _UsageError("--fence: a .waypoints file holds the mission only; use --out FILE.plan")
    if out.is_dir():
        raise _UsageError(f"--out: {out} is a folder, expected a file path")
    if not out.parent.exists():
        raise _UsageError(f"--out: folder {out.parent} does not exist")
    return kind


async def _download_list(link: MavLink, mission_type: int, retries: int) -> TransferOutcome:
    policy = RetryPolicy(max_attempts=retries + 1)
    outcome = TransferOutcome(Result.TIMEOUT, mission_type)
    for k in range(retries + 1):
        outcome = await download(link, mission_type=mission_type, config=DEFAULT_DOWNLOAD_CONFIG)
        if outcome.ok or outcome.result not in _RETRYABLE_DOWNLOAD or k == retries:
            break
        await asyncio.sleep(policy.backoff_s(k))
    return outcome


async def _download(args: argparse.Namespace) -> tuple[TransferOutcome, TransferOutcome | None]:
    async with MavLink(args.vehicle, tlog=args.tlog, signing=args.signing_key) as link:
        args.links = [link]
        await link.wait_heartbeat(args.heartbeat_timeout_s)
        mission = await _download_list(link, MissionType.MISSION, args.retries)
        fence = None
        if mission.ok and args.fence:
            fence = await _download_list(link, MissionType.FENCE, args.retries)
        return mission, fence


def cmd_download(args: argparse.Namespace) -> int:
    """Run ``mts-gcs download``; returns the exit status."""
    try:
        kind = _out_kind(args)
    except _UsageError as exc:
        return _error(str(exc))
    try:
        mission, fence = asyncio.run(_download(args))
    except LinkError as exc:
        print(f"mts-gcs: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:  # refused, a URL that does not resolve, a port already in use (udpin)
        return _error(f"--vehicle: {connect_error(args.vehicle, exc)}")
    for what, outcome in (("mission", mission), ("fence", fence)):
        if outcome is not None and not outcome.ok:
            detail = f": {outcome.detail}" if outcome.detail else ""
            print(f"mts-gcs: error: {what} download failed ({outcome.result.value}){detail}", file=sys.stderr)
            return EXIT_FAILED
    items = list(mission.items)
    fence_items = list(fence.items) if fence is not None else []
    try:
        if kind == ".plan":
            from gcs.files.qgc_plan_write import write_qgc_plan

            if not items:
                print("mts-gcs: error: the vehicle holds no mission (a .plan needs the home item)", file=sys.stderr)
                return EXIT_FAILED
            write_qgc_plan(args.out, items, fence_items)
        else:
            from gcs.files.wpl import write_wpl

            write_wpl(args.out, items)
    except ValueError as exc:
        print(f"mts-gcs: error: cannot write {args.out}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    extra = f" and {len(fence_items)} fence items" if fence is not None else ""
    print(f"wrote {args.out}: {len(items)} mission items{extra} from {args.vehicle}")
    for line in security_lines(args.links):
        print(line)
    return EXIT_OK


# --------------------------------------------------------------------------- standalone


def main(argv: Sequence[str] | None = None) -> int:
    """``upload``/``download`` without the rest of ``mts-gcs`` (tests, debugging)."""
    parser = argtypes.ArgumentParser(prog="mts-gcs")
    sub = parser.add_subparsers(dest="command", required=True)
    add_upload_parser(sub)
    add_download_parser(sub)
    args = parser.parse_args(argv)
    try:
        status: int = args.func(args)
    except KeyboardInterrupt:
        print("mts-gcs: interrupted", file=sys.stderr)
        return 130
    return status


if __name__ == "__main__":
    sys.exit(main())
