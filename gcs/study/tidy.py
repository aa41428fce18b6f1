"""A study's results as a tidy table: one row per case x method x seed, written as Parquet and CSV.

Columns are given by the caller, in order; a missing value (``None``, NaN) is
an empty CSV cell and a Parquet null.  Both files are written atomically next
to each other (``STEM.parquet``, ``STEM.csv``) so pandas, polars, R's arrow or
DuckDB read the Parquet file with its column types, and a spreadsheet reads
the CSV.

Examples
--------
>>> import tempfile, pathlib, pyarrow.parquet as pq
>>> rows = [{"case": "ring2-0", "method": "mts", "seed": 0, "t_s": 512.0},
...         {"case": "ring2-0", "method": "sector", "seed": 0, "t_s": None}]
>>> with tempfile.TemporaryDirectory() as d:
...     paths = write_tidy(rows, ("case", "method", "seed", "t_s"), pathlib.Path(d) / "study")
...     table = pq.read_table(paths[0])
...     csv_text = paths[1].read_text()
>>> table.column("t_s").to_pylist(), csv_text.splitlines()[2]
([512.0, None], 'ring2-0,sector,0,')
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from gcs.files.atomic import atomic_write_bytes, atomic_write_text

__all__ = ["read_tidy_parquet", "write_tidy"]


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _csv_cell(v: Any) -> str:
    v = _clean(v)
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_tidy(rows: Sequence[Mapping[str, Any]], columns: Sequence[str], stem: Path) -> list[Path]:
    """Write ``rows`` (each with exactly ``columns``) to ``stem.parquet`` and ``stem.csv``; return both paths.

    Raises
    ------
    ValueError
        A row whose keys are not ``columns`` (names the row and the keys).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = list(columns)
    for i, r in enumerate(rows):
        if set(r) != set(cols):
            raise ValueError(f"rows[{i}]: expected keys {cols}, got {sorted(r)}")
    data = {c: [_clean(r[c]) for r in rows] for c in cols}
    table = pa.table(data) if rows else pa.table({c: pa.array([], pa.null()) for c in cols})
    pq_path = stem.with_suffix(".parquet")
    csv_path = stem.with_suffix(".csv")
    pq_path.parent.mkdir(parents=True, exist_ok=True)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    atomic_write_bytes(pq_path, sink.getvalue().to_pybytes())
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_csv_cell(r[c]) for c in cols])
    atomic_write_text(csv_path, buf.getvalue())
    return [pq_path, csv_path]


def read_tidy_parquet(path: Path) -> list[dict[str, Any]]:
    """The rows of a table written by :func:`write_tidy` (Parquet), as dicts in file order."""
    import pyarrow.parquet as pq

    return list(pq.read_table(path).to_pylist())
