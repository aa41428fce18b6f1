"""``QGC WPL 110`` plain-text mission files (``.waypoints``).

Format (MAVLink "Mission Plain-Text File Format")::

    QGC WPL 110
    <INDEX> <CURRENT WP> <COORD FRAME> <COMMAND> <PARAM1> <PARAM2> <PARAM3> <PARAM4>
        <LAT/X> <LON/Y> <ALT/Z> <AUTOCONTINUE>

one item per line, the 12 fields separated by tabs.

Line 0 is the home position (ArduPilot convention, as in Mission Planner),
so the file holds the items exactly as uploaded, seq for seq.

* Frames are written as float-item frames (``GLOBAL_RELATIVE_ALT_INT`` (6) ->
  ``GLOBAL_RELATIVE_ALT`` (3)) and read back as INT frames, like ``.plan``
  files (see :func:`gcs.mission.mav_codes.to_file_frame`).
* Numbers are written with Python's shortest round-trip ``repr``; NaN is
  written as ``nan``.  Latitude/longitude read back to the same 1e-7 degree
  integers.
* Reading accepts tabs or runs of spaces between fields, blank lines and
  ``\\r\\n`` line ends.

All writes are atomic (:mod:`gcs.files.atomic`).

Examples
--------
>>> from gcs.protocol.items import MissionItemInt
>>> home = MissionItemInt(seq=0, frame=0, command=16, x=473977419, y=85455940, z=488.0)
>>> wpl_text([home]).splitlines()[1].split("\\t")
['0', '0', '0', '16', '0.0', '0.0', '0.0', '0.0', '47.3977419', '8.545594', '488.0', '1']
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

from gcs.files.atomic import atomic_write_text
from gcs.mission.mav_codes import from_file_frame, to_file_frame, xy_scale
from gcs.protocol.items import MissionItemInt, MissionType

__all__ = ["WPL_HEADER", "parse_wpl", "read_wpl", "wpl_text", "write_wpl"]

WPL_HEADER = "QGC WPL 110"
_FIELDS = (
    "INDEX",
    "CURRENT_WP",
    "COORD_FRAME",
    "COMMAND",
    "PARAM1",
    "PARAM2",
    "PARAM3",
    "PARAM4",
    "LAT",
    "LON",
    "ALT",
    "AUTOCONTINUE",
)


def _fmt(value: float, where: str) -> str:
    v = float(value)
    if math.isinf(v):
        raise ValueError(f"{where}: expected a finite number or NaN, got {v!r}")
    return "nan" if math.isnan(v) else repr(v)


def wpl_text(items: Sequence[MissionItemInt]) -> str:
    """Render items (seq 0 = home) as ``QGC WPL 110`` text.

    Raises
    ------
    ValueError
        If an item is out of sequence or has an infinite parameter.
    """
    lines = [WPL_HEADER]
    for k, item in enumerate(items):
        where = f"items[{k}]"
        if not isinstance(item, MissionItemInt):
            raise ValueError(f"{where}: expected a MissionItemInt, got {type(item).__name__}")
        if item.seq != k:
            raise ValueError(f"{where}: expected seq {k}, got {item.seq}")
        scale = xy_scale(item.frame)
        fields = [
            str(k),
            str(int(item.current)),
            str(to_file_frame(int(item.frame))),
            str(int(item.command)),
            _fmt(item.param1, f"{where}.param1"),
            _fmt(item.param2, f"{where}.param2"),
            _fmt(item.param3, f"{where}.param3"),
            _fmt(item.param4, f"{where}.param4"),
            repr(item.x / scale),
            repr(item.y / scale),
            _fmt(item.z, f"{where}.z"),
            str(int(item.autocontinue)),
        ]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def write_wpl(path: str | os.PathLike[str], items: Sequence[MissionItemInt]) -> None:
    """Write items (seq 0 = home) to a ``.waypoints`` file atomically."""
    atomic_write_text(path, wpl_text(items))


def parse_wpl(
    text: str, source: str = "<waypoints>", mission_type: int = MissionType.MISSION
) -> list[MissionItemInt]:
    """Parse ``QGC WPL 110`` text; ``source`` names it in error messages.

    Parameters
    ----------
    text : str
        File content.
    source : str
        Name used in errors (usually the file path).
    mission_type : int
        ``mission_type`` given to every item (the format does not store it).

    Returns
    -------
    list of MissionItemInt
        Items with seq = line index (line 0 = home).

    Raises
    ------
    ValueError
        ``"<source>: line <n>: <FIELD>: expected ..., got ..."`` for a bad
        header, a wrong field count, a non-number, an index out of sequence,
        or a current/autocontinue flag other than 0/1.
    """
    lines = text.splitlines()
    k = 0
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k == len(lines):
        raise ValueError(f"{source}: line 1: expected the header '{WPL_HEADER}', got an empty file")
    header = " ".join(lines[k].split())
    if header != WPL_HEADER:
        raise ValueError(f"{source}: line {k + 1}: expected the header '{WPL_HEADER}', got {lines[k]!r}")
    items: list[MissionItemInt] = []
    for lineno, line in enumerate(lines[k + 1 :], start=k + 2):
        if not line.strip():
            continue
        fields = line.split()
        if len(fields) != len(_FIELDS):
            raise ValueError(
                f"{source}: line {lineno}: expected {len(_FIELDS)} tab-separated fields "
                f"({' '.join(_FIELDS)}), got {len(fields)}"
            )

        def integer(i: int, fields: list[str] = fields, lineno: int = lineno) -> int:
            try:
                return int(fields[i])
            except ValueError:
                raise ValueError(
                    f"{source}: line {lineno}: {_FIELDS[i]}: expected an integer, got {fields[i]!r}"
                ) from None

        def number(i: int, fields: list[str] = fields, lineno: int = lineno) -> float:
            try:
                value = float(fields[i])
            except ValueError:
                raise ValueError(
                    f"{source}: line {lineno}: {_FIELDS[i]}: expected a number, got {fields[i]!r}"
                ) from None
            if math.isinf(value):
                raise ValueError(
                    f"{source}: line {lineno}: {_FIELDS[i]}: expected a finite number, got {value}"
                )
            return value

        index = integer(0)
        if index != len(items):
            raise ValueError(f"{source}: line {lineno}: INDEX: expected {len(items)}, got {index}")
        current = integer(1)
        autocontinue = integer(11)
        for name, flag in (("CURRENT_WP", current), ("AUTOCONTINUE", autocontinue)):
            if flag not in (0, 1):
                raise ValueError(f"{source}: line {lineno}: {name}: expected 0 or 1, got {flag}")
        frame = from_file_frame(integer(2))
        scale = xy_scale(frame)
        lat, lon = number(8), number(9)
        items.append(
            MissionItemInt(
                seq=index,
                frame=frame,
                command=integer(3),
                current=current,
                autocontinue=autocontinue,
                param1=number(4),
                param2=number(5),
                param3=number(6),
                param4=number(7),
                x=0 if math.isnan(lat) else round(lat * scale),
                y=0 if math.isnan(lon) else round(lon * scale),
                z=number(10),
                mission_type=mission_type,
            )
        )
    return items


def read_wpl(path: str | os.PathLike[str], mission_type: int = MissionType.MISSION) -> list[MissionItemInt]:
    """Read a ``.waypoints`` file (see :func:`parse_wpl`).

    Raises
    ------
    ValueError
        Naming the file, the line, the field and what was expected.
    OSError
        If the file cannot be read.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{p}: expected UTF-8 text ({exc.reason} at byte {exc.start})") from None
    return parse_wpl(text, source=str(p), mission_type=mission_type)
