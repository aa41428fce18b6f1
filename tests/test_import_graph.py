"""The import graph between the top-level packages: no circle, and a planner that needs no GCS.

Every ``import`` / ``from ... import`` of ``gcs``, ``planner``, ``sitl_stub``
and ``web`` is read statically with :mod:`ast`, wherever it stands (module
level, inside a function, under ``if TYPE_CHECKING:``): a lazy import is
still an edge, it only moves the failure from import time to call time.

Rules (the direction the layers point)
--------------------------------------
- ``planner`` is the pure planning library: it imports only the standard
  library, numpy, scipy, shapely, numba and pydantic (and itself).
- ``gcs`` builds on ``planner``; ``sitl_stub`` (a simulated vehicle that
  reuses ``gcs.protocol``) and ``web`` (the panel over the GCS) build on
  ``gcs``.  MAVLink vocabulary both sides speak, e.g. the detection report,
  lives in ``gcs.protocol`` (:mod:`gcs.protocol.detection`).
- No circle between packages: ``gcs`` never imports ``sitl_stub`` or
  ``web``, ``sitl_stub`` never imports ``web``, nothing imports back up.
- Composition roots, the one allowed exception: :data:`ENTRY_MODULES` are
  the modules that wire the packages together for a user, so they stand in
  the graph as nodes of their own rather than as part of ``gcs``:
  ``gcs.cli.main`` (the ``mts-gcs`` command, which adds the sub-commands of
  ``sitl_stub.cli`` and ``web.cli``) and ``gcs.search.demo`` (``mts-gcs demo``
  starts the stub fleet in-process).  Being nodes, they are held to the same
  no-circle rule: a module of ``gcs`` that imported one of them would close
  the circle ``gcs -> gcs.search.demo -> gcs`` and fail, and so would ``web``
  importing ``gcs.cli.main`` (``web -> gcs.cli.main -> web``).  ``web`` may use
  ``gcs.search.demo`` (which imports no ``web``).  A new root is added here, with
  its reason, never by a lazy import that hides the edge.

A failure prints each offending edge as ``file:line: importer -> imported``.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("gcs", "planner", "sitl_stub", "web")

#: Modules that wire packages together for a user: nodes of their own in the package graph (see the module docstring).
ENTRY_MODULES = {
    "gcs.cli.main": "the mts-gcs command: adds the sitl and serve sub-commands of sitl_stub.cli and web.cli",
    "gcs.search.demo": "mts-gcs demo/fly: starts the simulated fleet (sitl_stub) in-process next to the search run",
}

#: Imports shown per edge of a circle (the thin side of a circle is usually one or two lines).
MAX_SHOWN = 6

#: What the planner may import besides itself and the standard library.
PLANNER_THIRD_PARTY = frozenset({"numpy", "scipy", "shapely", "numba", "pydantic"})


@dataclass(frozen=True)
class Edge:
    """One import statement: module ``src`` (in ``path`` at ``line``) imports module ``dst``."""

    src: str
    dst: str
    path: Path
    line: int

    def __str__(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}: {self.src} -> {self.dst}"


def module_name(path: Path) -> str:
    """Dotted name of a source file under :data:`ROOT` (``gcs/protocol/__init__.py`` -> ``gcs.protocol``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> Iterator[Edge]:
    """Every module ``path`` imports, at any depth of its syntax tree, relative imports resolved."""
    src = module_name(path)
    package = src if path.name == "__init__.py" else src.rpartition(".")[0]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield Edge(src, alias.name, path, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            # ``from gcs.cli import argtypes`` imports the module gcs.cli.argtypes when there is one
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                is_module = (ROOT / Path(*sub.split("."))).with_suffix(".py").is_file() or (
                    ROOT / Path(*sub.split(".")) / "__init__.py"
                ).is_file()
                yield Edge(src, sub if is_module else target, path, node.lineno)


def all_edges(packages: Iterable[str] = PACKAGES) -> list[Edge]:
    """The import edges of every ``.py`` file of ``packages``."""
    return [edge for pkg in packages for path in sorted((ROOT / pkg).rglob("*.py")) for edge in imports_of(path)]


def node_of(module: str) -> str:
    """The graph node of a module: its entry module if it is one (or inside one), else its top-level package."""
    for entry in ENTRY_MODULES:
        if module == entry or module.startswith(entry + "."):
            return entry
    return module.partition(".")[0]


def package_graph(edges: Iterable[Edge]) -> dict[tuple[str, str], list[Edge]]:
    """Edges between distinct nodes that are both ours, grouped by ``(from node, to node)``."""
    ours = set(PACKAGES)
    graph: dict[tuple[str, str], list[Edge]] = {}
    for edge in edges:
        a, b = node_of(edge.src), node_of(edge.dst)
        if a != b and b.partition(".")[0] in ours and edge not in graph.get((a, b), []):
            graph.setdefault((a, b), []).append(edge)
    return graph


def find_cycle(pairs: Iterable[tuple[str, str]]) -> list[str] | None:
    """One cycle of the directed graph ``pairs`` as ``[n0, n1, ..., n0]``, or ``None`` if it has none.

    Examples
    --------
    >>> find_cycle([("a", "b"), ("b", "c")]) is None
    True
    >>> find_cycle([("a", "b"), ("b", "c"), ("c", "a")])
    ['a', 'b', 'c', 'a']
    """
    succ: dict[str, list[str]] = {}
    for a, b in pairs:
        succ.setdefault(a, []).append(b)
        succ.setdefault(b, [])
    state: dict[str, int] = {}  # 1 on the DFS stack, 2 done
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(succ[n]):
            if state.get(m) == 1:
                return [*stack[stack.index(m):], m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(succ):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def cycle_report(graph: dict[tuple[str, str], list[Edge]]) -> str | None:
    """The first cycle of ``graph`` with every import that makes each of its edges, or ``None``."""
    cycle = find_cycle(graph)
    if cycle is None:
        return None
    lines = [" -> ".join(cycle)]
    for a, b in zip(cycle, cycle[1:], strict=False):
        edges = sorted(graph[(a, b)], key=lambda e: (str(e.path), e.line))
        lines += [f"  {edge}" for edge in edges[:MAX_SHOWN]]
        if len(edges) > MAX_SHOWN:
            lines.append(f"  ... and {len(edges) - MAX_SHOWN} more imports {a} -> {b}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- tests


def test_walker_sees_module_level_and_function_level_imports() -> None:
    edges = all_edges()
    pairs = {(e.src, e.dst) for e in edges}
    # a module-level and a function-level import known to exist, so an empty walk cannot pass
    assert ("sitl_stub.server", "gcs.protocol") in pairs
    assert any(e.src == "gcs.cli.main" and e.dst == "web.cli" for e in edges), "gcs.cli.main adds web's serve parser lazily"
    assert len(edges) > 500


def test_cycle_finder_names_every_import_of_a_circle() -> None:
    a = Edge("gcs.search.runner", "sitl_stub.telemetry", ROOT / "gcs" / "search" / "runner.py", 80)
    b = Edge("sitl_stub.server", "gcs.protocol", ROOT / "sitl_stub" / "server.py", 87)
    report = cycle_report(package_graph([a, b]))
    assert report is not None
    assert report.splitlines()[0] in ("gcs -> sitl_stub -> gcs", "sitl_stub -> gcs -> sitl_stub")
    assert "gcs/search/runner.py:80: gcs.search.runner -> sitl_stub.telemetry" in report
    assert "sitl_stub/server.py:87: sitl_stub.server -> gcs.protocol" in report


def test_a_gcs_module_importing_an_entry_module_closes_a_circle() -> None:
    up = Edge("gcs.study.montecarlo", "gcs.search.demo", ROOT / "gcs" / "study" / "montecarlo.py", 1)
    down = Edge("gcs.search.demo", "gcs.search.runner", ROOT / "gcs" / "search" / "demo.py", 2)
    assert cycle_report(package_graph([up, down])) is not None


def test_packages_import_each_other_without_a_circle() -> None:
    report = cycle_report(package_graph(all_edges()))
    assert report is None, f"import circle between packages:\n{report}"


def test_gcs_reaches_sitl_stub_and_web_only_through_its_entry_modules() -> None:
    bad = [
        str(e) for e in all_edges(["gcs"])
        if node_of(e.src) == "gcs" and e.dst.partition(".")[0] in ("sitl_stub", "web")
    ]
    assert not bad, "gcs imports sitl_stub/web outside ENTRY_MODULES:\n" + "\n".join(bad)


def test_every_entry_module_exists_and_needs_its_exception() -> None:
    for entry, why in ENTRY_MODULES.items():
        path = ROOT / Path(*entry.split(".")).with_suffix(".py")
        assert path.is_file(), f"{entry}: listed in ENTRY_MODULES ({why}) but {path} is missing"
        reaches = {e.dst.partition(".")[0] for e in imports_of(path)}
        assert reaches & {"sitl_stub", "web"}, f"{entry} imports neither sitl_stub nor web: drop it from ENTRY_MODULES"


def test_planner_imports_only_stdlib_and_its_numeric_stack() -> None:
    allowed = PLANNER_THIRD_PARTY | {"planner", "__future__"}
    bad = [
        str(e) for e in all_edges(["planner"])
        if (top := e.dst.partition(".")[0]) not in allowed and top not in sys.stdlib_module_names
    ]
    assert not bad, "planner imports outside the stdlib, " + ", ".join(sorted(PLANNER_THIRD_PARTY)) + ":\n" + "\n".join(
        bad
    )


def test_importing_the_closed_loop_loads_no_simulator_and_the_panel_cli_no_gcs_cli() -> None:
    # the static walk misses importlib tricks; a fresh interpreter shows what an import really pulls in
    probe = (
        "import sys, gcs.search.runner, web.cli\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] == 'sitl_stub' or m == 'gcs.cli.main'))\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", f"gcs.search.runner/web.cli pulled in {out.stdout.strip()}"
