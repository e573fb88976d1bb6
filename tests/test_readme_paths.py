"""Every repository path that README.md and docs/*.md name exists.

A path counts when it is a Markdown link's target or a backticked span that looks like a path in
this repository: it starts with a top-level entry (``src/``, ``docs/``, ``tests/``, ``configs/``,
...), or, for a module or folder named the way the docs name them (``hifi/vehicle/flight.py``,
``cma/``), with a subpackage of ``src/uascma``. Outputs of commands (``quick/report/...``,
``DIR/...``) and patterns (``*``, ``{P,M,G}``) are not repository paths and are left out.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "src" / "uascma"
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
TOP = {p.name for p in REPO.iterdir() if not p.name.startswith(".") or p.name == ".ci"} - {
    ".venv", "site"}
SUBPACKAGES = {p.name for p in PACKAGE.iterdir() if p.is_dir() and not p.name.startswith("_")}
#: command outputs the pages name, which share a name with a source folder
OUTPUTS = re.compile(r"^(reproduce|report|fit|robustness|calibration|results|model)/.*"
                     r"\.(html|md|png|csv|json|toml|sqlite)$")


def _candidates(text: str) -> list[tuple[str, bool]]:
    """``(path, is_link)`` for every link target and every backticked path-like span."""
    found = [(m.group(1), True) for m in re.finditer(r"\]\(([^)\s]+)\)", text)]
    for m in re.finditer(r"`([^`\n]+)`", text):
        span = m.group(1).strip()
        if (" " not in span and "/" in span) or re.fullmatch(r"[\w.-]+\.(md|toml|py|txt)", span):
            found.append((span, False))
    return found


def _unresolved(page: Path) -> list[str]:
    bad = []
    for raw, is_link in _candidates(page.read_text()):
        path = raw.split("#", 1)[0].split("::", 1)[0].rstrip(".,;:)")
        if (not path or "://" in path or path.startswith(("mailto:", "/", "~", "$"))
                or re.search(r"[*{}<>|$=@\[\]'\"]", path) or path.startswith("-")):
            continue
        path = re.sub(r":\d+$", "", path)
        first = path.split("/", 1)[0]
        if is_link:
            if not (page.parent / path).exists():
                bad.append(raw)
        elif first == "uascma" and path.split("/")[1] in SUBPACKAGES | {"configs"}:  # in src/
            if not (REPO / "src" / path).exists():
                bad.append(raw)
        elif first in TOP and not OUTPUTS.match(path):
            # a subpackage's name can also be a top-level output folder (``reproduce/`` once the
            # README's main command has run): either place will do
            if not (REPO / path).exists() and not (first in SUBPACKAGES
                                                   and (PACKAGE / path).exists()):
                bad.append(raw)
        elif first in SUBPACKAGES and not OUTPUTS.match(path) and "/" in path:
            if not (PACKAGE / path).exists():
                bad.append(raw)
        elif "/" not in path and path.endswith((".md", ".py", ".toml")) and page.parent == REPO:
            if not (REPO / path).exists() and not any(PACKAGE.rglob(path)):
                bad.append(raw)
    return bad


@pytest.mark.parametrize("page", PAGES, ids=[p.relative_to(REPO).as_posix() for p in PAGES])
def test_every_repository_path_named_exists(page):
    assert _unresolved(page) == []
