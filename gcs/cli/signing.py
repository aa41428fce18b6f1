"""``mts-gcs keygen``, ``mts-gcs sign-vehicle`` and the ``--signing-key FILE`` flag of the MAVLink commands.

Why here: the signing key is read and checked once, when the command line is parsed, so a key
file that group/others can read, a missing one or one of the wrong size is refused in one line
(``argument --signing-key: ...``, exit 2) before any socket is opened.  The commands that talk
to vehicles (``upload``, ``download``, ``fly``, ``demo``, ``sitl``, ``serve``) take the
:class:`~gcs.link.signing.SigningConfig` the flag parsed into.

``sign-vehicle`` provisions a vehicle: it sends ``SETUP_SIGNING`` (the key and the current
timestamp) over a link that is trusted already (USB, ArduPilot's SERIAL0 / SITL ``tcp:5760``, a
loopback stub), then proves the key works: a second link that signs and accepts only signed
frames must hear the vehicle's heartbeat and get ``AUTOPILOT_VERSION`` answered.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from collections.abc import Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.cli import argtypes
from gcs.link.signing import SigningConfig, SigningError, keygen, link_security, signing_timestamp

__all__ = ["add_signing_argument", "add_signing_parsers", "security_lines", "signing_key"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def signing_key(text: str) -> SigningConfig:
    """argparse type of ``--signing-key``: the key file, loaded and checked (one line on error)."""
    try:
        return SigningConfig.from_file(text)
    except SigningError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_signing_argument(p: argparse.ArgumentParser) -> None:
    """Add ``--signing-key FILE`` to a command that talks MAVLink."""
    p.add_argument("--signing-key", type=signing_key, default=None, metavar="FILE",
                   help="MAVLink 2 signing key (from 'mts-gcs keygen'; mode 0600): sign every frame, accept "
                        "only frames signed with it")  # fmt: skip


def security_lines(links: Sequence[Any]) -> list[str]:
    """One line per link for a command's output (what was dropped and why)."""
    lines = []
    for name, r in link_security(links).items():
        lines.append(f"{name}: {'signed' if r['signed'] else 'unsigned link'}; dropped {r['unsigned']} unsigned, "
                     f"{r['bad_signature']} badly signed, {r['foreign']} from strangers, {r['bad_packets']} broken")
    return lines


# --------------------------------------------------------------------------- keygen


def cmd_keygen(args: argparse.Namespace) -> int:
    """Write a new key; refuse to overwrite."""
    try:
        path = keygen(args.file)
    except SigningError as exc:
        print(f"mts-gcs: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {path}: a {32}-byte MAVLink 2 signing key, mode 0600 (give it to the vehicle with "
          f"'mts-gcs sign-vehicle --vehicle URL --signing-key {path}')")
    return EXIT_OK


# --------------------------------------------------------------------------- sign-vehicle


async def _sign_vehicle(url: str, config: SigningConfig, timeout_s: float) -> str | None:
    from gcs.link.connection import LinkError, MavLink

    async with MavLink(url, name="trusted") as link:
        try:
            hb = await link.wait_heartbeat(timeout_s)
        except LinkError as exc:
            return str(exc)
        msg = mavlink2.MAVLink_setup_signing_message(hb.system_id, link.target_component, list(config.key),
                                                     signing_timestamp(time.time()))  # fmt: skip
        for _ in range(3):  # unacknowledged by design: send a few times
            link.send(msg)
            await asyncio.sleep(0.1)
    async with MavLink(url, name="signed", signing=config, target_system=hb.system_id) as signed:
        try:
            await signed.wait_heartbeat(timeout_s)
        except LinkError:
            return f"{url}: no signed heartbeat within {timeout_s} s after SETUP_SIGNING (key not taken?)"
        answer = await signed.send_command_long(mavlink2.MAV_CMD_REQUEST_MESSAGE,
                                                [float(mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)], timeout_s=1.0)
        if not answer.accepted:
            return f"{url}: a signed REQUEST_MESSAGE was not accepted ({answer.result_name})"
    return None


def cmd_sign_vehicle(args: argparse.Namespace) -> int:
    """Provision a vehicle over a trusted link and check it answers signed frames."""
    try:
        error = asyncio.run(_sign_vehicle(str(args.vehicle), args.signing_key, args.heartbeat_timeout_s))
    except OSError as exc:
        print(f"mts-gcs: error: --vehicle: {exc}", file=sys.stderr)
        return EXIT_FAILED
    if error is not None:
        print(f"mts-gcs: error: {error}", file=sys.stderr)
        return EXIT_FAILED
    print(f"{args.vehicle}: signing set up; signed frames answered")
    return EXIT_OK


def add_signing_parsers(subparsers: Any) -> None:
    """Add ``keygen`` and ``sign-vehicle`` to ``subparsers``."""
    kg = subparsers.add_parser("keygen", help="create a 32-byte MAVLink 2 signing key file (mode 0600)")
    kg.add_argument("file", help="key file to create (never overwritten)")
    kg.set_defaults(func=cmd_keygen)
    sv = subparsers.add_parser("sign-vehicle", help="give a vehicle the signing key over an already trusted link")
    sv.add_argument("--vehicle", type=argtypes.link_url, required=True, metavar="URL",
                    help="a trusted link to the vehicle (USB, ArduPilot SERIAL0 = SITL tcp:127.0.0.1:5760)")
    sv.add_argument("--signing-key", type=signing_key, required=True, metavar="FILE", help="the key to install")
    sv.add_argument("--heartbeat-timeout-s", type=argtypes.positive_float, default=10.0,
                    help="wait this long for the vehicle's heartbeat (default 10)")  # fmt: skip
    sv.set_defaults(func=cmd_sign_vehicle)
