"""The house's layering, read from the code's own imports (every ``import`` statement, also
those inside functions): no import cycle between modules, and the numerical core (``team``,
``slam``, ``align``, ``merge``, ``planning`` and below) never imports ``io``, ``net``,
``experiments``, ``viz`` or the CLI."""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "mrslam"
#: the numerical core and what it may not import
CORE = ("team", "slam", "align", "merge", "planning", "maps", "motion", "sim", "scoring",
        "events", "geometry", "config", "errors")
OUTER = ("io", "net", "experiments", "viz", "cli", "cli_common", "cli_mrclam", "cli_net",
         "cli_reproduce", "config_reference")


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The mrslam modules ``name`` imports (a ``from package import name`` that names a
    module counts as importing that module)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("mrslam")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                mod = ".".join([*base, node.module] if node.module else base)
            else:
                mod = node.module or ""
            if not mod.startswith("mrslam"):
                continue
            subs = {f"{mod}.{a.name}" for a in node.names} & known
            out |= subs or {mod}
    return {m for m in out if m in known and m != name}


def import_graph() -> nx.DiGraph:
    mods = _modules()
    g = nx.DiGraph()
    for name, path in mods.items():
        g.add_node(name)
        for dep in _imports(name, path, set(mods)):
            # a package's __init__ re-exporting its own modules is not a dependency on them
            if not (path.name == "__init__.py" and dep.startswith(name + ".")):
                g.add_edge(name, dep)
    return g


def _area(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "mrslam"


def test_no_import_cycle_between_modules() -> None:
    g = import_graph()
    # a module importing its own package's __init__ (for a sibling) is not a cycle of concepts
    h = nx.DiGraph((a, b) for a, b in g.edges if not a.startswith(b + "."))
    cycles = [sorted(c) for c in nx.strongly_connected_components(h) if len(c) > 1]
    assert not cycles, f"import cycles: {cycles}"


def test_the_core_never_imports_io_net_experiments_viz_or_the_cli() -> None:
    g = import_graph()
    bad = sorted((a, b) for a, b in g.edges
                 if _area(a) in CORE and _area(b) in OUTER)
    assert not bad, "the core imports an outer layer: " + ", ".join(f"{a} -> {b}" for a, b in bad)
