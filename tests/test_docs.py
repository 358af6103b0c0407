"""The documentation's code runs: every ```python block of the tutorial and of the README's
"A first look" section, in order, in one namespace per document (as a reader would paste
them into one session).

Each document runs in a fresh temporary working directory (files the docs write land
there) with matplotlib's Agg backend. Tracebacks point at the real lines of the Markdown
file.
"""

from __future__ import annotations

import re
import sys
import traceback
import types
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# An opening fence: up to 3 spaces of indent, 3+ backticks or tildes, then the info string.
_FENCE = re.compile(r"^ {0,3}(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`]*?)\s*$")
_HEADING = re.compile(r"^ {0,3}(?P<level>#{1,6})(?:\s+(?P<title>.*?))?\s*#*\s*$")


@dataclass(frozen=True)
class Block:
    number: int  # 1-based, among the python blocks of the document (or of the section)
    line: int  # 1-based line of the first code line in the Markdown file
    code: str


def python_blocks(text: str, section: str | None = None) -> list[Block]:
    """The ```python fenced blocks of a Markdown text, in order.

    With ``section``, only those under the heading with that title, up to the next heading
    of the same or a higher level. Headings inside fenced blocks (a ``# comment``) are not
    headings.
    """
    lines = text.splitlines()
    found: list[tuple[int, str]] = []
    inside = section is None
    section_level: int | None = None
    seen_section = False
    i = 0
    while i < len(lines):
        fence = _FENCE.match(lines[i])
        if fence:
            marker = fence["fence"]
            close = re.compile(rf"^ {{0,3}}{re.escape(marker[0])}{{{len(marker)},}}\s*$")
            start = i + 1
            i = start
            while i < len(lines) and not close.match(lines[i]):
                i += 1
            words = fence["info"].split()
            if inside and words and words[0].lower() in ("python", "py", "python3"):
                found.append((start + 1, "\n".join(lines[start:i]) + "\n"))
            i += 1  # past the closing fence (or the end of the text)
            continue
        heading = _HEADING.match(lines[i])
        if heading and section is not None:
            level = len(heading["level"])
            if (heading["title"] or "").strip() == section:
                inside, section_level, seen_section = True, level, True
            elif section_level is not None and level <= section_level:
                inside, section_level = False, None
        i += 1
    if section is not None and not seen_section:
        raise LookupError(f"no heading {section!r}")
    return [Block(n, line, code) for n, (line, code) in enumerate(found, start=1)]


# (document, section or None for the whole file)
DOCUMENTS = [
    ("docs/tutorial.md", None),
    ("README.md", "A first look"),
]


@pytest.mark.parametrize(("document", "section"), DOCUMENTS, ids=[d for d, _ in DOCUMENTS])
def test_documentation_code_runs(
    document: str, section: str | None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = ROOT / document
    blocks = python_blocks(path.read_text(encoding="utf-8"), section)
    where = f"{document} (section {section!r})" if section else document
    assert blocks, f"{where}: no ```python blocks found"

    matplotlib = pytest.importorskip("matplotlib")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    monkeypatch.chdir(tmp_path)
    # A real module, so that what the docs define (dataclasses, classes) finds its module.
    name = "mace_docs_" + re.sub(r"\W", "_", document)
    module = types.ModuleType(name)
    module.__file__ = str(path)
    monkeypatch.setitem(sys.modules, name, module)
    try:
        for block in blocks:
            # Padding with blank lines makes tracebacks name the Markdown file's own lines.
            code = compile("\n" * (block.line - 1) + block.code, str(path), "exec")
            failure = None
            try:
                exec(code, module.__dict__)
            except (Exception, SystemExit) as e:
                # The traceback from the block's own frame on (not this test's).
                tb = "".join(traceback.format_exception(type(e), e, e.__traceback__.tb_next))
                failure = (
                    f"{where}: python block {block.number} of {len(blocks)} (line "
                    f"{block.line}) raised {type(e).__name__}: {e}\n\n{tb}"
                )
            if failure is not None:
                pytest.fail(failure, pytrace=False)
    finally:
        plt.close("all")


def test_block_extraction() -> None:
    text = "\n".join(
        [
            "# Title",
            "```python",
            "a = 1",
            "```",
            "## A first look",
            "```bash",
            "echo no",
            "```",
            "````python",
            "# not a heading",
            "```",
            "b = 2",
            "````",
            "### Sub",
            "```py",
            "c = 3",
            "```",
            "## Next",
            "```python",
            "d = 4",
            "```",
        ]
    )
    assert [(b.number, b.line, b.code) for b in python_blocks(text)] == [
        (1, 3, "a = 1\n"),
        (2, 10, "# not a heading\n```\nb = 2\n"),
        (3, 16, "c = 3\n"),
        (4, 20, "d = 4\n"),
    ]
    section = python_blocks(text, "A first look")
    assert [b.code for b in section] == ["# not a heading\n```\nb = 2\n", "c = 3\n"]
    assert [b.number for b in section] == [1, 2]
    with pytest.raises(LookupError):
        python_blocks(text, "Missing")
