"""No module in ``gcs/`` over 500 lines: a big module is split by operation into small ones.

Every ``.py`` file under ``gcs/`` counts, sub-packages included (``gcs/search/`` too), with no
allowlist: a module that grows past the limit is split (shapely style: one module per
operation, its docstring saying what it owns and why), not exempted.  Lines are counted as
``wc -l`` does for a file ending in a newline (docstrings and comments included, they are
part of what a reader has to hold).
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Largest number of lines a module of ``gcs/`` may have.
MAX_LINES = 500


def module_lines(root: Path) -> dict[str, int]:
    """Line count of every ``.py`` file under ``root``, keyed by its path relative to the repository."""
    return {
        str(path.relative_to(ROOT)): len(path.read_text(encoding="utf-8").splitlines())
        for path in sorted(root.rglob("*.py"))
        if "__pycache__" not in path.parts
    }


def test_module_lines_counts_every_module_of_gcs_including_sub_packages() -> None:
    counts = module_lines(ROOT / "gcs")
    assert "gcs/__init__.py" in counts and "gcs/link/connection.py" in counts
    assert all(count >= 0 for count in counts.values())
    assert counts["gcs/link/connection.py"] == (ROOT / "gcs/link/connection.py").read_text().count("\n")


def test_no_module_in_gcs_is_over_500_lines() -> None:
    offenders = {path: count for path, count in module_lines(ROOT / "gcs").items() if count > MAX_LINES}
    listing = "\n".join(f"  {path}: {count} lines" for path, count in sorted(offenders.items(), key=lambda kv: -kv[1]))
    assert not offenders, f"modules over {MAX_LINES} lines (split them by operation):\n{listing}"
