"""``mts-gcs serve`` (the REST API and panel) and the panel side of ``mts-gcs demo``.

``add_serve_parser(subparsers)`` is called by :func:`gcs.cli.main.build_parser`.
Bad flags exit with status 2 and one line naming the flag (``gcs.cli.argtypes.CliError``).
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import sys
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from gcs.cli import argtypes
from gcs.cli.argtypes import CliError
from gcs.cli.signing import add_signing_argument
from web.settings import Settings, is_loopback


def _cli_error(message: str) -> Exception:
    return CliError(message)


TOKEN_ENV = "MTS_GCS_TOKEN"
"""Environment variable with the server's token (used when neither --token nor --token-file is given)."""

#: Simulated-time speed-up of the in-process fleet, in (0, 1000].
_speedup = argtypes.number(positive=True, maximum=1000.0)


def add_serve_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``serve`` to the ``mts-gcs`` sub-commands."""
    sv = subparsers.add_parser("serve", help="REST API and operator web panel (FastAPI + uvicorn)")
    sv.add_argument("--host", default="127.0.0.1", help="listen address (non-loopback needs --token)")
    sv.add_argument("--port", type=argtypes.listen_port, default=8000, help="listen port (0: any free port, printed)")
    src = sv.add_mutually_exclusive_group()
    src.add_argument("--vehicles", metavar="URLS", help="URL1,URL2,URL3 of leader, follower 1, follower 2")
    src.add_argument("--sitl", type=int, metavar="N", help="simulate N=3 ArduPlanes in-process (default)")
    tok = sv.add_mutually_exclusive_group()
    tok.add_argument("--token", help="require 'Authorization: Bearer TOKEN' on commands and on GETs that reveal the "
                                     "target, paths or run (visible in ps: prefer --token-file or MTS_GCS_TOKEN)")
    tok.add_argument("--token-file", metavar="FILE",
                     help="read the token from FILE (its first line; the file must not be readable by group or "
                          f"others); default: the {TOKEN_ENV} environment variable, if set")
    add_signing_argument(sv)
    sv.add_argument("--speedup", type=_speedup, default=20.0, help="simulated-time speed-up with --sitl")
    sv.add_argument("--origin", help="LAT,LON,ALT of the local frame's origin with --vehicles for scenarios without "
                         "geo.origin (must agree with it when they have one; no default)")
    sv.add_argument("--tiles", metavar="URL",
                    help="map tiles under the panel's layers, a URL template with {z}/{x}/{y} (default: none, a "
                         "plain lat/lon graticule; the panel then needs no network)")
    sv.add_argument("--runs-dir", default="runs", help="where run directories are written (default runs/)")
    sv.add_argument("--allowed-origin", action="append", default=[], metavar="URL",
                    help="another site (scheme://host[:port]) whose pages may send commands and open /live; "
                         "repeatable (default: only this server's own pages)")
    sv.add_argument("--allowed-host", action="append", default=[], metavar="NAME",
                    help="another Host name (NAME or NAME:PORT) the server answers besides 127.0.0.1, localhost and "
                         "[::1]; repeatable (every other Host is refused: DNS rebinding)")
    sv.add_argument("--plan-cpu-s", type=argtypes.number(positive=True, maximum=86_400.0), default=600.0,
                    metavar="S", help="CPU seconds one planning job may use before it is stopped (default 600)")
    sv.add_argument("--docs", action="store_true",
                    help="serve Swagger UI at /docs (vendored assets, no network; default: off)")
    sv.set_defaults(func=cmd_serve)
    parser: argparse.ArgumentParser = sv
    return parser


def _bind(host: str, port: int) -> socket.socket:
    try:
        family, kind, proto, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    except socket.gaierror as exc:
        raise _cli_error(f"--host: cannot resolve {host!r} ({exc.strerror})") from None
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        raise _cli_error(f"--port: cannot listen on {host}:{port} ({exc.strerror})") from None
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


def _url(sock: socket.socket) -> str:
    host, port = sock.getsockname()[:2]
    return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"


def _make_settings(**kw: Any) -> Settings:
    try:
        return Settings(**kw)
    except ValidationError as err:
        e = err.errors()[0]
        loc = ".".join(str(p) for p in e["loc"])
        flags = {"allowed_origins": "allowed-origin", "allowed_hosts": "allowed-host", "tiles_url": "tiles"}
        flag = flags.get(loc.split(".")[0], loc.replace("_", "-"))
        raise _cli_error(f"--{flag}: {e['msg'].removeprefix('Value error, ')}"
                         if loc else e["msg"].removeprefix("Value error, ")) from None


def read_token_file(path: Path) -> str:
    """The token in ``path`` (first line, stripped); :class:`CliError` when unreadable, empty or too open.

    A token file readable by group or others is refused (like ssh's private keys):
    anyone on the machine could read it and command the vehicles.
    """
    try:
        st = path.stat()
        if not path.is_file():
            raise _cli_error(f"--token-file: {path} is not a regular file")
        if st.st_mode & 0o077:
            raise _cli_error(f"--token-file: {path} is readable or writable by group/others (mode "
                             f"{st.st_mode & 0o777:o}); expected mode 600 (chmod 600 {path})")
        if st.st_size > 4096:
            raise _cli_error(f"--token-file: {path} has {st.st_size} bytes, expected a token of at most 4096")
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise _cli_error(f"--token-file: cannot read {path} ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise _cli_error(f"--token-file: {path} is not UTF-8 text") from None
    lines = text.splitlines()
    token = lines[0].strip() if lines else ""
    if not token:
        raise _cli_error(f"--token-file: {path} is empty; expected the token on its first line")
    return token


def server_token(args: argparse.Namespace) -> str | None:
    """``--token``, else ``--token-file``, else ``$MTS_GCS_TOKEN`` (empty: none), else ``None``."""
    if args.token is not None:
        return str(args.token)
    if args.token_file is not None:
        return read_token_file(Path(args.token_file))
    env = os.environ.get(TOKEN_ENV, "").strip()
    return env or None


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from gcs.geo.local_frame import GeoOrigin
    from web.app import create_app
    from web.fleet import FleetProvider, SitlFleetProvider, UrlFleet

    token = server_token(args)
    if not is_loopback(args.host) and not token:
        raise _cli_error(f"--host: {args.host!r} is not a loopback address; serving it needs a token "
                         f"(--token-file FILE or {TOKEN_ENV})")
    fleet: FleetProvider
    if args.vehicles:
        origin = None  # each scenario's geo.origin; --origin for scenarios without one (no default)
        if args.origin:
            try:
                origin = GeoOrigin.parse(args.origin)
            except ValueError as exc:
                raise _cli_error(f"--origin: {exc}") from None
        try:
            fleet = UrlFleet(args.vehicles.split(","), origin)
        except ValueError as exc:
            raise _cli_error(f"--{exc}") from None
    else:
        if args.sitl not in (None, 3):
            raise _cli_error(f"--sitl: expected 3 (leader and two followers), got {args.sitl}")
        fleet = SitlFleetProvider(speedup=args.speedup)
    if args.signing_key is not None:  # the key is loaded and checked by the flag's type (gcs.cli.signing)
        fleet.signing = args.signing_key  # the panel's links sign; a simulated fleet enforces the key too
    settings = _make_settings(host=args.host, port=args.port, token=token, runs_dir=Path(args.runs_dir),
                              allowed_origins=tuple(args.allowed_origin), tiles_url=args.tiles,
                              allowed_hosts=tuple(args.allowed_host), docs=args.docs,
                              plan_cpu_limit_s=args.plan_cpu_s)
    sock = _bind(args.host, args.port)
    app = create_app(settings, fleet)
    docs = f" (docs at {_url(sock)}docs)" if args.docs else ""
    print(f"mts-gcs serve: panel and API at {_url(sock)}{docs}, {fleet.kind} fleet"
          + (", token required" if token else ""), flush=True)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on", ws="auto"))
    server.run(sockets=[sock])
    return 0


def serve_demo(scenario: Any, run_dir: Path, speedup: float, optimizer: str, seed: int, loss: float = 0.0,
               host: str = "127.0.0.1", port: int = 8000, cut_vehicle: int | None = None, cut_at_s: float = 3.0,
               cut_duration_s: float = 5.0, stub_profile: str = "arduplane") -> int:
    """``mts-gcs demo`` with the panel: serve it, start the run, print the URL and the result.

    The panel stays up after the run until Ctrl-C when standard input is a terminal; otherwise the
    command ends with the run.  Exit status 0 when the target was found, 1 when not.
    """
    import uvicorn

    from web.app import create_app
    from web.fleet import LinkCut, SitlFleetProvider
    from web.records import RUN_OPTIMIZERS

    if optimizer not in RUN_OPTIMIZERS:
        raise _cli_error(f"--optimizer: the closed-loop run with the panel takes {' or '.join(RUN_OPTIMIZERS)}, "
                         f"got {optimizer!r}")
    cut = LinkCut(cut_vehicle, cut_at_s, cut_duration_s) if cut_vehicle is not None else None  # flags checked
    fleet = SitlFleetProvider(speedup=speedup, seed=seed, loss=loss, cut=cut, stub_profile=stub_profile)
    settings = Settings(host=host, port=port, runs_dir=run_dir.parent)
    try:
        sock = _bind(host, port)
    except Exception:  # noqa: BLE001 - port taken: any free one
        sock = _bind(host, 0)
    app = create_app(settings, fleet)
    service = app.state.service
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on", ws="auto"))
    result: dict[str, Any] = {}

    async def main() -> None:
        serving = asyncio.ensure_future(server.serve(sockets=[sock]))
        while not server.started and not serving.done():
            await asyncio.sleep(0.05)
        if serving.done():
            return
        print(f"mts-gcs demo: panel at {_url(sock)}", file=sys.stderr, flush=True)
        entry = service.register(scenario)
        service.start_run(entry.id, optimizer, seed, run_dir=run_dir)
        while service.run_phase() not in ("done", "failed"):
            await asyncio.sleep(0.2)
        result.update(service.run_state())
        print(f"{entry.id}: " + (f"FOUND by {result['detection']['vehicle']}" if result["found"] and result["detection"]
                                 else f"not found ({result['end_reason'] or result['error']})")
              + f"; run directory: {run_dir}", flush=True)
        if sys.stdin is not None and sys.stdin.isatty():
            print(f"mts-gcs demo: the panel stays up at {_url(sock)} (Ctrl-C to quit)", file=sys.stderr, flush=True)
            await serving
        else:
            server.should_exit = True
            await serving

    asyncio.run(main())
    return 0 if result.get("found") else 1
