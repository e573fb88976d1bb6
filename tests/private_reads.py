"""Find reads of another module's private attributes (``x._name``) in the package's source.

A module owns the private names it defines: the ``_name`` methods, fields and class attributes of
its classes, the attributes its methods set on ``self`` or ``cls`` (``self._name = ...``,
``object.__setattr__(self, "_name", ...)``) and its module-level ``_name`` functions, classes and
variables. ``x._name`` with ``x`` not ``self`` or ``cls`` is a *private reach* when the module
does not own ``_name``: it reads the inside of an object (or module) defined elsewhere.

A line may keep such a read when it says why, with a trailing comment
``# private-read: <the reason>`` (the allow-list is the set of these lines).

Run as a script to print the list: ``python tests/private_reads.py [src/uascma]``.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

#: the public API of named tuples, which happens to start with an underscore
NAMEDTUPLE_API = frozenset({"_asdict", "_replace", "_fields", "_make", "_field_defaults"})
#: private names of the standard library a module may use, and why
STDLIB_ALLOWED = {
    # the type argparse's add_subparsers returns, which has no public name
    "argparse._SubParsersAction": "the only name of the subparsers' type",
    # the documented exit of a forked child that must skip the parent's cleanup handlers
    "os._exit": "documented in the os module, underscore and all",
}
#: the marker of a justified read, followed by its reason
ALLOW_MARKER = "# private-read:"


@dataclass(frozen=True, order=True)
class PrivateRead:
    """One read of another module's private attribute."""

    path: str
    line: int
    expression: str

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.expression}"


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _is_setattr(func: ast.expr) -> bool:
    """``setattr(...)`` or ``object.__setattr__(...)``: the attribute is named by a string."""
    return ((isinstance(func, ast.Name) and func.id == "setattr")
            or (isinstance(func, ast.Attribute) and func.attr == "__setattr__"))


def owned_names(tree: ast.Module) -> set[str]:
    """The private names a module defines (see the module docstring)."""
    owned: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            owned.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            owned.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
                owned.add(node.attr)
        elif isinstance(node, ast.Call) and _is_setattr(node.func):
            for arg in node.args[1:2]:
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    owned.add(arg.value)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            owned.add(node.target.id)
    return {name for name in owned if _is_private(name)}


def module_private_reads(path: Path, root: Path) -> list[PrivateRead]:
    """The private reaches of one source file (lines marked with :data:`ALLOW_MARKER` and a
    reason are left out)."""
    source = path.read_text(encoding="utf-8")
    tree = ast.parse(source, filename=str(path))
    lines = source.splitlines()
    owned = owned_names(tree)
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute) or not _is_private(node.attr):
            continue
        if node.attr in owned or node.attr in NAMEDTUPLE_API:
            continue
        if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
            continue
        if ast.unparse(node) in STDLIB_ALLOWED:
            continue
        line = lines[node.lineno - 1]
        marker = line.find(ALLOW_MARKER)
        if marker >= 0 and line[marker + len(ALLOW_MARKER):].strip():
            continue
        found.append(PrivateRead(path.relative_to(root).as_posix(), node.lineno,
                                 ast.unparse(node)))
    return sorted(found)


def private_reads(package: Path) -> list[PrivateRead]:
    """Every private reach under ``package`` (a folder of Python sources), sorted."""
    root = package.parent
    return sorted(read for path in sorted(package.rglob("*.py"))
                  for read in module_private_reads(path, root))


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else (
        Path(__file__).resolve().parents[1] / "src" / "uascma")
    reads = private_reads(target)
    for read in reads:
        print(read)
    print(f"{len(reads)} private reads", file=sys.stderr)
