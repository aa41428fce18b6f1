"""``argparse`` argument types shared by the ``mts-gcs`` sub-commands.

Each callable takes the flag's text and returns the parsed value, or raises
:class:`argparse.ArgumentTypeError` saying what was expected and what was
given.  ``argparse`` puts the flag's name in front of the message and exits
with status 2, e.g. ``mts-gcs demo: error: argument --speedup: expected a
finite number > 0, got '0'``.

Numbers and integers are made by the factories :func:`number` and
:func:`integer`; the common ones are named below (:data:`positive_float`,
:data:`probability`, :data:`seed`, :data:`port`...).  Parsers that raise
``ValueError`` (``GeoOrigin.parse``, ``LinkUrl.parse``) become argument types
with :func:`argument_type`.

Examples
--------
>>> probability("0.25"), positive_int("3"), port("14550")
(0.25, 3, 14550)
>>> probability("1.5")
Traceback (most recent call last):
...
argparse.ArgumentTypeError: expected a number in [0, 1], got '1.5'
>>> number(positive=True, maximum=1000.0)("2000")
Traceback (most recent call last):
...
argparse.ArgumentTypeError: expected a number in (0, 1000], got '2000'
"""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from typing import Any, NoReturn, TypeVar

from gcs.geo.local_frame import GeoOrigin
from gcs.link.url import LinkUrl

__all__ = [
    "ArgumentParser",
    "CliError",
    "argument_type",
    "host_port",
    "integer",
    "link_url",
    "link_urls",
    "listen_port",
    "non_negative_float",
    "number",
    "numbers",
    "origin",
    "parse_link_urls",
    "port",
    "positive_float",
    "positive_int",
    "probability",
    "seed",
    "speedup",
]

T = TypeVar("T")

#: What ``argparse`` takes for a negative number rather than a flag: its own
#: ``-5`` / ``-.5`` / ``-3.25`` plus comma-separated lists that start with a
#: negative number (``-35.36,149.16,584``, ``-500,200``, ``-1e3,2``).
_NEGATIVE_VALUE = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(,[-+]?[\d.eE+-]*)*$")


class CliError(Exception):
    """A user error: printed as one line, exit status 2.

    Here rather than in :mod:`gcs.cli.main` so that every sub-command's module
    (``web.cli``, ``sitl_stub.cli``) can raise it without importing the
    ``mts-gcs`` entry point that imports them (no import circle).
    """


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` that reads ``--origin -35.3,149.1,584`` as a value.

    Plain ``argparse`` only recognises a lone negative number as a value, so a
    southern-hemisphere origin or a western longitude after a flag was refused
    with ``expected one argument``.  Sub-parsers made by
    :meth:`add_subparsers` are of this class too.

    Examples
    --------
    >>> p = ArgumentParser(prog="x")
    >>> _ = p.add_argument("--origin")
    >>> p.parse_args(["--origin", "-35.363261,149.165230,584"]).origin
    '-35.363261,149.165230,584'
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_VALUE

    def error(self, message: str) -> NoReturn:
        """One line ``PROG: error: MESSAGE`` and exit status 2, without the usage dump.

        ``argparse`` prints 4-13 lines of usage before the reason; the reason is
        what a user needs (``--help`` still shows the usage).
        """
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def _bound(value: float) -> str:
    return f"{value:g}"


def _range_text(kind: str, minimum: float | None, maximum: float | None, positive: bool) -> str:
    """``"a number in [0, 1]"``, ``"an integer >= 1"``, ``"a finite number > 0"``..."""
    article = "an" if kind[0] in "aeiou" else "a"
    if positive and (minimum is None or minimum <= 0):
        bracket, relation, low = "(", ">", "0"
    elif minimum is not None:
        bracket, relation, low = "[", ">=", _bound(minimum)
    else:
        bracket = relation = low = ""
    if low and maximum is not None:
        return f"{article} {kind} in {bracket}{low}, {_bound(maximum)}]"
    if low:
        return f"{article} {kind} {relation} {low}"
    if maximum is not None:
        return f"{article} {kind} <= {_bound(maximum)}"
    return f"{article} {kind}"


def number(
    *, minimum: float | None = None, maximum: float | None = None, positive: bool = False
) -> Callable[[str], float]:
    """A finite float type, optionally ``>= minimum``, ``<= maximum`` and ``> 0`` (``positive``).

    Examples
    --------
    >>> number(minimum=0.0)("2.5")
    2.5
    >>> number(minimum=0.0)("-1")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: expected a finite number >= 0, got '-1'
    """
    kind = "finite number" if maximum is None else "number"
    expected = _range_text(kind, minimum, maximum, positive)

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if (
            not math.isfinite(value)
            or (positive and value <= 0.0)
            or (minimum is not None and value < minimum)
            or (maximum is not None and value > maximum)
        ):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


def integer(minimum: int | None = None, maximum: int | None = None, *, kind: str = "integer") -> Callable[[str], int]:
    """An integer type in ``[minimum, maximum]`` (either bound may be ``None``).

    ``kind`` names the value in the message (``"port number"``).

    Examples
    --------
    >>> integer(0, 20)("20")
    20
    >>> integer(0, 20)("21")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: expected an integer in [0, 20], got '21'
    """
    expected = _range_text(kind, minimum, maximum, positive=False)

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
        if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    parse.__name__ = kind.replace(" ", "_")
    return parse


def numbers(names: tuple[str, ...]) -> Callable[[str], tuple[float, ...]]:
    """A type for ``len(names)`` comma-separated finite numbers, e.g. ``X_M,Y_M``.

    Examples
    --------
    >>> numbers(("X_M", "Y_M"))("100,-20.5")
    (100.0, -20.5)
    >>> numbers(("X_M", "Y_M"))("100,y")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: Y_M: expected a finite number, got 'y'
    """
    one = number()

    def parse(text: str) -> tuple[float, ...]:
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != len(names):
            raise argparse.ArgumentTypeError(
                f"expected {','.join(names)} ({len(names)} comma-separated numbers), got {text!r}"
            )
        values = []
        for name, part in zip(names, parts, strict=True):
            try:
                values.append(one(part))
            except argparse.ArgumentTypeError as exc:
                raise argparse.ArgumentTypeError(f"{name}: {exc}") from None
        return tuple(values)

    parse.__name__ = "numbers"
    return parse


def argument_type(parse: Callable[[str], T], name: str | None = None) -> Callable[[str], T]:
    """Wrap a parser that raises ``ValueError`` into an argparse type (same message).

    Examples
    --------
    >>> argument_type(GeoOrigin.parse)("95,0,0")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: lat_deg: expected a latitude in [-90, 90] degrees, got 95.0
    """

    def wrapped(text: str) -> T:
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    wrapped.__name__ = name if name is not None else str(getattr(parse, "__name__", "value"))
    return wrapped


def parse_link_urls(text: str) -> list[LinkUrl]:
    """Comma-separated, distinct link URLs (``udp:HOST:PORT``, ``udpin:HOST:PORT``, ``tcp:HOST:PORT``).

    Raises
    ------
    ValueError
        For an empty entry, a malformed URL (naming it) or a repeated URL.

    Examples
    --------
    >>> [u.port for u in parse_link_urls("udp:127.0.0.1:14550, udp:127.0.0.1:14551")]
    [14550, 14551]
    """
    parts = [p.strip() for p in text.split(",")]
    if any(not p for p in parts):
        raise ValueError(f"expected a comma-separated list of URLs like udp:HOST:PORT, got {text!r}")
    urls = [LinkUrl.parse(part) for part in parts]
    if len(set(urls)) != len(urls):
        raise ValueError(f"expected distinct URLs, got {text!r}")
    return urls


def _host_port(text: str) -> tuple[str, int]:
    host, sep, port_text = text.rpartition(":")
    if not sep or not host:
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    try:
        return (host, port(port_text))
    except argparse.ArgumentTypeError as exc:
        raise ValueError(f"port: {exc}") from None


#: A finite float > 0.
positive_float = number(positive=True)
#: A finite float >= 0.
non_negative_float = number(minimum=0.0)
#: A float in [0, 1].
probability = number(minimum=0.0, maximum=1.0)
#: An integer >= 1.
positive_int = integer(1)
#: A simulated-time speed-up in (0, 1000] (``demo`` and ``serve`` accept the same range).
speedup = number(positive=True, maximum=1000.0)
#: A random seed: an integer >= 0.
seed = integer(0)
#: A UDP/TCP port in [1, 65535].
port = integer(1, 65535, kind="port number")
#: A port to listen on in [0, 65535] (0: any free port).
listen_port = integer(0, 65535, kind="port number")
#: ``LAT,LON[,ALT]`` (:meth:`gcs.geo.local_frame.GeoOrigin.parse`).
origin = argument_type(GeoOrigin.parse, "origin")
#: One link URL (:meth:`gcs.link.url.LinkUrl.parse`).
link_url = argument_type(LinkUrl.parse, "link_url")
#: Comma-separated distinct link URLs (:func:`parse_link_urls`).
link_urls = argument_type(parse_link_urls, "link_urls")
#: ``HOST:PORT``.
host_port = argument_type(_host_port, "host_port")
