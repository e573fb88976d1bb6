"""No function in src/ takes more than 12 positional parameters (``self`` / ``cls`` not
counted): a kernel takes its state in named records (uascma.hifi.records, the records of
uascma.pomdp and uascma.tmat), a Python function its settings by keyword. No exceptions."""

from __future__ import annotations

import ast
from pathlib import Path

LIMIT = 12
SRC = Path(__file__).resolve().parents[1] / "src"


def positional_parameters(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> list[str]:
    names = [a.arg for a in (*fn.args.posonlyargs, *fn.args.args)]
    return names[1:] if names[:1] in (["self"], ["cls"]) else names


def test_the_counter_counts_what_a_caller_can_pass_by_position():
    tree = ast.parse("def f(self, a, /, b, *c, d, e=1, **k): pass\n"
                     "def g(a, b): pass\n")
    f, g = tree.body
    assert positional_parameters(f) == ["a", "b"]
    assert positional_parameters(g) == ["a", "b"]


def test_no_function_in_src_takes_more_than_12_positional_parameters():
    files = sorted(SRC.rglob("*.py"))
    assert len(files) > 50  # the package is there
    over = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = len(positional_parameters(node))
                if n > LIMIT:
                    over.append(f"{path.relative_to(SRC)}:{node.lineno} {node.name} ({n})")
    assert not over, "more than 12 positional parameters: " + ", ".join(over)
