"""Every package says in one sentence what it owns.

Rule: each directory of ``gcs``, ``planner``, ``sitl_stub`` and ``web`` that holds Python
modules is a package (it has an ``__init__.py``: no namespace package without a docstring),
and the first paragraph of that ``__init__.py``'s docstring is exactly one sentence, ending
with a full stop.  Later paragraphs may explain more (``gcs.protocol`` describes its sans-IO
contract), but the first one is what ``help()`` and the layout overview show.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOP_LEVEL = ("gcs", "planner", "sitl_stub", "web")

#: A sentence ends at ``.``, ``!`` or ``?`` followed by a space and a capital letter or a backquote.
_SENTENCE_BREAK = re.compile(r"[.!?]\s+[A-Z`]")
#: Abbreviations whose full stop does not end a sentence.
_ABBREVIATIONS = ("e.g.", "i.e.", "etc.", "vs.", "cf.")


def package_dirs() -> list[Path]:
    """Every directory under the top-level packages that holds a ``.py`` file."""
    dirs = {
        path.parent
        for top in TOP_LEVEL
        for path in (ROOT / top).rglob("*.py")
        if "__pycache__" not in path.parts
    }
    return sorted(dirs)


def summary(docstring: str) -> str:
    """First paragraph of a docstring, on one line."""
    return " ".join(docstring.strip().split("\n\n", 1)[0].split())


def sentence_count(text: str) -> int:
    """Sentences in ``text`` (abbreviations such as ``e.g.`` do not end one)."""
    for abbreviation in _ABBREVIATIONS:
        text = text.replace(abbreviation, abbreviation.replace(".", ""))
    return len(_SENTENCE_BREAK.findall(text)) + 1


def test_sentence_count_tells_one_sentence_from_two() -> None:
    assert sentence_count("Links to vehicles: the connection, e.g. UDP, and .tlog logs.") == 1
    assert sentence_count("Links to vehicles. Also the logs.") == 2
    assert summary("One line.\nstill the first paragraph.\n\nSecond paragraph.") == (
        "One line. still the first paragraph."
    )


def test_package_dirs_finds_the_gcs_sub_packages() -> None:
    names = {str(path.relative_to(ROOT)) for path in package_dirs()}
    assert {"gcs", "gcs/link", "gcs/mission", "gcs/protocol", "planner", "sitl_stub", "web"} <= names


@pytest.mark.parametrize("package", package_dirs(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_package_has_a_one_sentence_docstring(package: Path) -> None:
    init = package / "__init__.py"
    where = init.relative_to(ROOT)
    assert init.is_file(), f"{package.relative_to(ROOT)}: holds modules but has no __init__.py (and no docstring)"
    docstring = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8")))
    assert docstring, f"{where}: no docstring saying what the package owns"
    first = summary(docstring)
    assert first.endswith("."), f"{where}: the first paragraph should be one sentence ending with '.': {first!r}"
    assert sentence_count(first) == 1, f"{where}: the first paragraph should be one sentence, got {first!r}"
