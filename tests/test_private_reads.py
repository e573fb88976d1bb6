"""No module reads another module's private attributes (``x._name``): it asks the object through
a public method or property, or the logic moves to where the data lives. The check is
:mod:`private_reads` (an AST walk of ``src/uascma``); a line may keep such a read only with a
trailing ``# private-read: <why>``."""

from __future__ import annotations

import textwrap
from pathlib import Path

from private_reads import module_private_reads, private_reads

SRC = Path(__file__).resolve().parents[1] / "src" / "uascma"


def test_no_module_reads_another_modules_private_attributes():
    reads = private_reads(SRC)
    assert len(list(SRC.rglob("*.py"))) > 100  # the whole package was read
    assert not reads, ("reads of another module's private attributes (add a public accessor, "
                       "or move the logic to the class that owns the data):\n"
                       + "\n".join(map(str, reads)))


def _module(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / "pkg" / name
    path.parent.mkdir(exist_ok=True)
    path.write_text(textwrap.dedent(text))
    return path


def test_the_check_finds_a_planted_read_and_respects_ownership(tmp_path):
    _module(tmp_path, "owner.py", """
        class Box:
            def __init__(self):
                self._items = []
                object.__setattr__(self, "_frozen", True)

            def merge(self, other):
                return self._items + other._items  # its own class's private name: fine
        """)
    reader = _module(tmp_path, "reader.py", """
        import argparse
        import os

        def peek(box, sub: argparse._SubParsersAction):
            n = len(box._items)
            f = box._frozen  # private-read: a planted read that says why
            g = box._frozen  # private-read:
            box.helper._cache = None
            os._exit(0)
            return n, f, g
        """)
    found = private_reads(tmp_path / "pkg")
    assert [(r.path, r.expression) for r in found] == [
        ("pkg/reader.py", "box._items"), ("pkg/reader.py", "box._frozen"),
        ("pkg/reader.py", "box.helper._cache")]
    assert [r.line for r in module_private_reads(reader, tmp_path)] == [6, 8, 9]
