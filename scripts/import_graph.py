"""The import graph of python/mace and its circles.

Walks every module of the package with :mod:`ast` (nothing is imported or run) and adds an
edge A → B for every import of a mace module B in A: module-level imports and the ones inside
functions (a lazy import still closes a circle), absolute and relative. ``from mace.x import
y`` counts as an import of ``mace.x.y`` when ``y`` is a submodule, of ``mace.x`` otherwise.
Importing ``mace.x.y`` runs the package ``mace.x`` first, but that is not counted as an edge:
a package's ``__init__`` only gathers its modules' names. Imports under ``if TYPE_CHECKING:``
are skipped (they never run).

Prints the strongly connected components of more than one module (the circles) and exits 1
when there is one. ``--svg FILE`` also draws the graph with graphviz's ``dot`` (when it is
installed), circles in red.

    python scripts/import_graph.py            # the circles, exit 1 if any
    python scripts/import_graph.py --svg house.svg
"""

from __future__ import annotations

import argparse
import ast
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "python"
PACKAGE = "mace"


def modules(root: Path = ROOT, package: str = PACKAGE) -> dict[str, Path]:
    """``{dotted name: file}`` of every module of ``package`` (packages by their
    ``__init__``)."""
    out: dict[str, Path] = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def extensions(root: Path = ROOT, package: str = PACKAGE) -> set[str]:
    """The dotted names of the compiled modules (``_core.cpython-….so`` or its ``.pyi``
    stub): leaves of the graph, they import nothing of mace."""
    out: set[str] = set()
    for pattern in ("*.so", "*.pyd", "*.pyi"):
        for path in (root / package).rglob(pattern):
            parts = list(path.relative_to(root).parts)
            parts[-1] = parts[-1].split(".")[0]
            out.add(".".join(parts))
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement, outside ``if TYPE_CHECKING:`` blocks."""
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def _resolve(name: str, known: dict[str, Path | None]) -> str | None:
    """``name`` or its longest prefix that is a known module."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in known:
            return candidate
        parts.pop()
    return None


def graph(root: Path = ROOT, package: str = PACKAGE) -> dict[str, set[str]]:
    """``{module: the mace modules it imports}``."""
    sources = modules(root, package)
    known: dict[str, Path | None] = {**dict.fromkeys(extensions(root, package)), **sources}
    edges: dict[str, set[str]] = {name: set() for name in known}
    for name, path in sources.items():
        is_package = path.name == "__init__.py"
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in _imports(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                if node.level:
                    base = name.split(".") if is_package else name.split(".")[:-1]
                    base = base[: len(base) - (node.level - 1)]
                    stem = ".".join([*base, node.module] if node.module else base)
                else:
                    stem = node.module or ""
                for alias in node.names:
                    full = f"{stem}.{alias.name}"
                    targets.append(full if full in known else stem)
            for target in targets:
                if target != package and not target.startswith(package + "."):
                    continue
                hit = _resolve(target, known)
                if hit is not None and hit != name:
                    edges[name].add(hit)
    return edges


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted,
    largest first."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))

    def connect(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            connect(v)
    return sorted(out, key=lambda c: (-len(c), c))


def draw(edges: dict[str, set[str]], found: list[list[str]], svg: Path) -> bool:
    """Draw the graph to ``svg`` with graphviz (False when ``dot`` is not installed)."""
    dot = shutil.which("dot")
    if dot is None:
        return False
    in_circle = {m for c in found for m in c}
    lines = ["digraph mace {", "  rankdir=LR; node [shape=box, fontsize=10];"]
    for v in sorted(edges):
        colour = ", color=red, fontcolor=red" if v in in_circle else ""
        lines.append(f'  "{v}" [label="{v}"{colour}];')
    for v in sorted(edges):
        for w in sorted(edges[v]):
            red = v in in_circle and w in in_circle and any(v in c and w in c for c in found)
            lines.append(f'  "{v}" -> "{w}"' + (" [color=red];" if red else ";"))
    lines.append("}")
    subprocess.run([dot, "-Tsvg", "-o", str(svg)], input="\n".join(lines), text=True, check=True)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--svg", type=Path, help="draw the graph to this file (needs dot)")
    parser.add_argument("--root", type=Path, default=ROOT, help="the folder holding mace/")
    args = parser.parse_args(argv)
    edges = graph(args.root)
    found = circles(edges)
    n_edges = sum(len(e) for e in edges.values())
    print(f"{len(edges)} modules, {n_edges} imports, {len(found)} circle(s)")
    for comp in found:
        print(f"  circle of {len(comp)}: " + " <-> ".join(comp))
    if args.svg is not None:
        if draw(edges, found, args.svg):
            print(f"drew {args.svg}")
        else:
            print("graphviz's dot is not installed: no drawing", file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
