"""The house drawing: no import circle anywhere in python/mace (scripts/import_graph.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))

import import_graph  # noqa: E402


def test_the_graph_sees_lazy_relative_and_submodule_imports(tmp_path: Path) -> None:
    pkg = tmp_path / "mace"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from mace import a\n")
    (pkg / "a.py").write_text("def f():\n    from mace.sub import b\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "b.py").write_text(
        "from typing import TYPE_CHECKING\nfrom .. import c\nif TYPE_CHECKING:\n    import mace.d\n"
    )
    (pkg / "c.py").write_text("import mace.a\n")
    (pkg / "d.py").write_text("import mace.c\n")
    edges = import_graph.graph(tmp_path)
    assert edges["mace"] == {"mace.a"}
    assert edges["mace.a"] == {"mace.sub.b"}
    assert edges["mace.sub.b"] == {"mace.c"}  # the TYPE_CHECKING import never runs
    assert import_graph.circles(edges) == [["mace.a", "mace.c", "mace.sub.b"]]


def test_the_inference_engine_is_in_no_circle() -> None:
    found = import_graph.circles(import_graph.graph())
    tangled = [c for c in found for m in c if m.startswith(("mace.inference", "mace.tuning"))]
    assert not tangled, tangled
    assert not [c for c in found if "mace" in c]  # nothing imports the package back


def test_no_import_circle() -> None:
    out = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "import_graph.py")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stdout
    assert import_graph.circles(import_graph.graph()) == []
