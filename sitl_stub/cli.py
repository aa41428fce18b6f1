"""``mts-gcs sitl``: run a fleet of simulated ArduPlanes on UDP.

``gcs/cli/main.py`` calls :func:`add_sitl_parser` with its sub-parsers and
dispatches to :func:`run_sitl` (also set as the sub-parser's ``func``
default)::

    mts-gcs sitl --vehicles 3 --base-port 14550 [--speedup X] [--loss P]
        [--latency-ms L] [--duplicate P] [--target X_M,Y_M ...]
        [--origin LAT,LON,ALT] [--seed S] [--rate-hz R] [--arduplane] ...

``--arduplane`` turns on :class:`sitl_stub.arduplane.ArduPlaneBehaviour`
(ArduPlane's numbers; it then sets the legacy request, arming delay and
boot NO_SPACE itself, and ``--rate-hz`` is unused).

Bad values exit with status 2 and a message naming the flag.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import sys
from dataclasses import replace
from typing import Any

from gcs.cli import argtypes
from gcs.cli.errors import bind_error
from gcs.cli.signing import signing_key
from gcs.link.signing import RADIO_IDS
from sitl_stub.arduplane import ArduPlaneBehaviour, arduplane_dynamics
from sitl_stub.dynamics import WindField
from sitl_stub.server import SitlFleet, SitlOptions
from sitl_stub.vehicle import DEFAULT_ORIGIN, AirframeParams, MissionEndAction, StartState

__all__ = ["add_sitl_parser", "options_from_args", "run_sitl"]

EXIT_USAGE = 2


_vehicles = argtypes.integer(1, 255)
_target = argtypes.numbers(("X_M", "Y_M"))
_start = argtypes.numbers(("X_M", "Y_M", "HEADING_DEG"))
_direction = argtypes.number(minimum=-360.0, maximum=360.0)


def add_wind_arguments(p: argparse.ArgumentParser) -> None:
    """``--wind-m-s``, ``--wind-from-deg``, ``--gust-m-s`` (``mts-gcs sitl`` and ``mts-gcs demo``)."""
    p.add_argument("--wind-m-s", type=argtypes.non_negative_float, default=0.0,
                   help="constant wind speed, m/s (default 0: calm)")
    p.add_argument("--wind-from-deg", type=_direction, default=0.0,
                   help="direction the wind blows from, degrees clockwise from north (default 0)")
    p.add_argument("--gust-m-s", type=argtypes.non_negative_float, default=0.0,
                   help="RMS of the gusts per axis on top of the constant wind, m/s (default 0)")


def wind_from_args(args: argparse.Namespace) -> WindField:
    """The :class:`WindField` of :func:`add_wind_arguments`' flags (gust phases seeded by ``--seed``)."""
    return WindField(speed_m_s=args.wind_m_s, from_deg=args.wind_from_deg, gust_m_s=args.gust_m_s,
                     seed=args.seed or 0)


def add_sitl_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``sitl`` sub-command to ``subparsers`` (from ``add_subparsers()``)."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "sitl",
        help="run simulated fixed-wing ArduPlanes speaking MAVLink 2 over UDP",
        description=(
            "Simulated ArduPlane fleet: vehicle i (system id i+1) listens on UDP HOST:BASE_PORT+i and "
            "answers the address it last heard from (like udpin)."
        ),
    )
    p.add_argument("--vehicles", type=_vehicles, default=3, help="number of vehicles (default 3)")
    p.add_argument("--base-port", type=argtypes.port, default=14550, help="UDP port of vehicle 1 (default 14550)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--gcs-address", type=argtypes.host_port, default=None, metavar="HOST:PORT",
                   help="also send to this GCS address from the start (like udpout)")  # fmt: skip
    p.add_argument("--speedup", type=argtypes.speedup, default=1.0,
                   help="simulated seconds per wall second, in (0, 1000] (default 1)")
    p.add_argument("--rate-hz", type=argtypes.positive_float, default=10.0, help="GLOBAL_POSITION_INT/ATTITUDE rate")
    p.add_argument("--loss", type=argtypes.probability, default=0.0, help="packet loss probability per direction")
    p.add_argument("--latency-ms", type=argtypes.non_negative_float, default=0.0,
                   help="one-way latency in milliseconds")  # fmt: skip
    p.add_argument("--duplicate", type=argtypes.probability, default=0.0, help="packet duplication probability")
    p.add_argument("--target", type=_target, action="append", default=[], metavar="X_M,Y_M",
                   help="hidden target in local metres east,north of the origin (repeatable)")  # fmt: skip
    p.add_argument("--origin", type=argtypes.origin, default=DEFAULT_ORIGIN, metavar="LAT,LON,ALT",
                   help="geodetic origin of the local frame, home altitude (default: CMAC)")  # fmt: skip
    p.add_argument("--start", type=_start, default=None, metavar="X_M,Y_M,HEADING_DEG",
                   help="start of vehicle 1, heading CCW from east (default 0,0,0)")  # fmt: skip
    p.add_argument("--spacing-m", type=argtypes.non_negative_float, default=50.0,
                   help="lateral spacing of the start points (default 50)")  # fmt: skip
    p.add_argument("--airborne-alt-m", type=argtypes.positive_float, default=None,
                   help="start airborne, armed and loitering at this altitude above home")  # fmt: skip
    p.add_argument(
        "--sensor-radius-m", type=argtypes.positive_float, default=250.0, help="detection disk radius (default 250)"
    )
    p.add_argument("--mission-end", choices=[a.value for a in MissionEndAction], default="rtl",
                   help="what to do after the last mission item (ArduPlane: rtl)")  # fmt: skip
    p.add_argument("--seed", type=argtypes.seed, default=None, help="seed of the fault randomness")
    p.add_argument("--legacy-mission-request", action="store_true",
                   help="request upload items with legacy MISSION_REQUEST (not _INT)")  # fmt: skip
    p.add_argument("--boot-no-space-s", type=argtypes.non_negative_float, default=0.0,
                   help="answer MISSION_COUNT with NO_SPACE during the first seconds after boot")  # fmt: skip
    p.add_argument("--arm-ready-s", type=argtypes.non_negative_float, default=0.0,
                   help="refuse arming (PreArm) during the first seconds after boot")  # fmt: skip
    p.add_argument("--arduplane", action="store_true",
                   help="behave like ArduPlane SITL: 1 Hz streams until asked, no fix for 9 s, own boot clocks, "
                        "prearm refusals for 20 s, 655-item capacity, normalised downloads")  # fmt: skip
    add_wind_arguments(p)
    p.add_argument("--signing-key", type=signing_key, default=None, metavar="FILE",
                   help="MAVLink 2 signing key (mode 0600): sign every frame, obey only frames signed with it")
    p.add_argument("--duration-s", type=argtypes.positive_float, default=None, help="stop after this many wall seconds")
    p.set_defaults(func=run_sitl)
    return p


def options_from_args(args: argparse.Namespace) -> SitlOptions:
    """Build :class:`SitlOptions` from parsed arguments.

    Raises
    ------
    ValueError
        Naming the flag, for combinations the parser cannot check alone.
    """
    if args.base_port + args.vehicles - 1 > 65535:
        raise ValueError(
            f"--base-port: {args.vehicles} vehicles from port {args.base_port} go past 65535; "
            f"use a base port <= {65536 - args.vehicles}"
        )
    x_m, y_m, heading_deg = args.start if args.start is not None else (0.0, 0.0, 0.0)
    airborne = args.airborne_alt_m is not None
    start = StartState(
        x_m=x_m,
        y_m=y_m,
        heading_rad=math.radians(heading_deg),
        airborne=airborne,
        altitude_m=args.airborne_alt_m if airborne else 0.0,
    )
    wind = wind_from_args(args)
    params = AirframeParams(
        sensor_radius_m=args.sensor_radius_m, mission_end=MissionEndAction(args.mission_end), wind=wind
    )
    if args.arduplane:  # ArduPlane's speed and roll response (measured; sitl_stub.dynamics)
        params = arduplane_dynamics(params)
    return SitlOptions(
        host=args.host,
        speedup=args.speedup,
        rate_hz=args.rate_hz,
        loss=args.loss,
        latency_s=args.latency_ms / 1000.0,
        duplicate=args.duplicate,
        boot_no_space_s=args.boot_no_space_s,
        arm_ready_s=args.arm_ready_s,
        legacy_mission_request=args.legacy_mission_request,
        targets=tuple(args.target),
        origin=args.origin,
        seed=args.seed,
        gcs_address=args.gcs_address,
        start=start,
        spacing_m=args.spacing_m,
        params=params,
        arduplane=ArduPlaneBehaviour() if args.arduplane else None,
        signing=replace(args.signing_key, allow_unsigned=RADIO_IDS) if args.signing_key is not None else None,
    )


async def _serve(fleet: SitlFleet, duration_s: float | None) -> None:
    await fleet.start()
    try:
        for endpoint, port in zip(fleet.endpoints, fleet.ports, strict=True):
            signed = ", signed" if fleet.options.signing is not None else ""
            print(f"sitl: vehicle sysid {endpoint.system_id} on udp {fleet.options.host}:{port}{signed}", flush=True)
        if duration_s is None:
            await asyncio.Event().wait()
        else:
            await asyncio.sleep(duration_s)
    finally:
        await fleet.stop()


def run_sitl(args: argparse.Namespace) -> int:
    """Run the fleet until interrupted (or ``--duration-s``); return the exit status."""
    try:
        options = options_from_args(args)
        fleet = SitlFleet(n=args.vehicles, base_port=args.base_port, options=options)
    except ValueError as exc:
        print(f"mts-gcs sitl: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        with contextlib.suppress(KeyboardInterrupt):
            asyncio.run(_serve(fleet, args.duration_s))
    except OSError as exc:  # a port already in use: name it (exit 2, one line)
        port = _busy_port(args.host, args.base_port, args.vehicles)
        print(f"mts-gcs sitl: error: --base-port: {bind_error('udp', args.host, port, exc)}", file=sys.stderr)
        return EXIT_USAGE
    return 0


def _busy_port(host: str, base_port: int, n: int) -> int:
    """The first of ``base_port .. base_port + n - 1`` that cannot be bound now (else ``base_port``)."""
    import socket

    for port in range(base_port, base_port + n):
        with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                return port
    return base_port


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point (``python -m sitl_stub.cli``)."""
    parser = argtypes.ArgumentParser(prog="mts-gcs")
    add_sitl_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
