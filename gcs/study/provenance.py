"""Where a result came from: package version, git commit, command line, UTC times.

A run directory or a plan that cannot say which code made it cannot be reproduced; ``summary.json``
carries :func:`provenance` and ``mts-gcs --version`` prints :func:`version_text`.  The git commit is
read only when the package runs from a git working tree (a source checkout); an installed wheel has
none and says so (``null``).
"""

from __future__ import annotations

import datetime as _dt
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["git_commit", "package_version", "provenance", "utc_now", "version_text"]

#: The source tree the ``gcs`` package was imported from (a git working tree in a checkout).
SOURCE_ROOT = Path(__file__).resolve().parents[2]


def package_version() -> str:
    """The installed ``mts-gcs`` distribution's version, else ``pyproject.toml``'s, else ``"unknown"``."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mts-gcs")
    except PackageNotFoundError:
        pass
    pyproject = SOURCE_ROOT / "pyproject.toml"
    try:
        import tomllib

        return str(tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["version"])
    except (OSError, KeyError, ValueError):
        return "unknown"


def git_commit(root: Path = SOURCE_ROOT) -> str | None:
    """``HEAD``'s commit of the working tree at ``root`` (``+dirty`` with uncommitted changes), or ``None``.

    ``None`` when ``root`` is no git working tree or git is missing: a wheel install has no commit.
    """
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5.0, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5.0, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{head}+dirty" if dirty else head or None


def version_text() -> str:
    """``mts-gcs 0.1.0 (git 0613f3c)`` or ``mts-gcs 0.1.0 (no git commit)``."""
    commit = git_commit()
    where = f"git {commit[:7]}{'+dirty' if commit.endswith('+dirty') else ''}" if commit else "no git commit"
    return f"mts-gcs {package_version()} ({where})"


def utc_now() -> str:
    """The current UTC time as ISO 8601 with a ``Z`` (``2026-12-16T21:03:04Z``)."""
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def provenance(argv: Sequence[str] | None = None, **extra: Any) -> dict[str, Any]:
    """The ``provenance`` block of ``summary.json``: version, commit, command line, plus ``extra``.

    ``argv`` defaults to :data:`sys.argv` (``mts-gcs demo --seed 3 ...``); its first word is shown as
    ``mts-gcs`` whatever path the script had.
    """
    words = list(sys.argv if argv is None else argv)
    if words and (words[0].endswith("mts-gcs") or words[0].endswith("main.py") or words[0] == "-m"):
        words[0] = "mts-gcs"
    return {"version": package_version(), "git_commit": git_commit(), "command_line": words, **extra}
