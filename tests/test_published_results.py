"""The published results (``docs/paper-results.md``, ``docs/results/``) are of this code: the
digest of their inputs (:mod:`uascma.report.inputs`) stamped in ``docs/results/inputs.json``
is the current one, and the digest changes with every input it lists and with nothing else.

No campaign runs here: a stale page is republished by the command the failure names.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from package_imports import uascma_imports
from uascma.report.inputs import (
    CODE_MODULES,
    NOT_HASHED,
    PUBLISH_TIME_PARTS,
    PUBLISHED_CONFIGS,
    changed_parts,
    package_root,
    published_inputs,
)
from uascma.report.results import COMMAND, PUBLISH_COMMAND

DOCS = Path(__file__).resolve().parents[1] / "docs"
REPUBLISH = f"{COMMAND} && {PUBLISH_COMMAND}"


def test_the_published_results_are_of_this_code():
    stamp_path = DOCS / "results" / "inputs.json"
    assert stamp_path.exists(), (
        f"{stamp_path} is missing: the published results record no inputs digest, so nothing "
        f"says which code made them. Republish: {REPUBLISH}")
    stamp = json.loads(stamp_path.read_text())
    now = published_inputs()
    changed = changed_parts(stamp.get("parts", {}), now.parts)
    only_ledger = bool(changed) and set(changed) <= set(PUBLISH_TIME_PARTS)
    assert not changed and stamp.get("digest") == now.digest, (
        f"the published results are stale: since they were made (commit "
        f"{stamp.get('commit', '?')}) these inputs changed: {', '.join(changed) or '?'}. "
        f"Republish: {REPUBLISH}" + (f" (only the ledger's or the table's code changed: "
                                     f"`{PUBLISH_COMMAND}` on the existing run folder is enough)"
                                     if only_ledger else ""))
    assert not stamp.get("forced"), (
        f"the published results were made by other code (published with --force). "
        f"Republish: {REPUBLISH}")
    assert stamp.get("configs") == list(PUBLISHED_CONFIGS), (
        f"the published page holds the ledgers of {stamp.get('configs')}, not of "
        f"{list(PUBLISHED_CONFIGS)}. Republish: {REPUBLISH}")
    page = (DOCS / "paper-results.md").read_text()
    assert f"Inputs digest `{now.digest[:16]}`" in page, (
        f"docs/paper-results.md does not show the digest of docs/results/inputs.json. "
        f"Republish: {REPUBLISH}")


@pytest.fixture(scope="module")
def package_copy(tmp_path_factory):
    """A copy of the installed package (its compiled files left out)."""
    root = tmp_path_factory.mktemp("package") / "uascma"
    shutil.copytree(package_root(), root, ignore=shutil.ignore_patterns("__pycache__", "*.pyc",
                                                                        "*.so"))
    return root


def test_a_copy_of_the_package_has_the_installed_digest(package_copy):
    # the digest depends on the files, not on where the package is (a checkout, a wheel)
    assert published_inputs(root=package_copy).parts == published_inputs().parts


def test_the_digest_changes_with_each_listed_input_and_names_its_part(package_copy):
    base = published_inputs(root=package_copy)
    assert len(base.parts) >= 20  # the packages, the modules, configs, specs, data
    for part, names in base.files.items():
        for name in (names[0], names[-1]):
            path = package_copy / name
            original = path.read_bytes()
            try:
                path.write_bytes(original + b"\n")
                after = published_inputs(root=package_copy)
            finally:
                path.write_bytes(original)
            assert after.digest != base.digest, f"{name} ({part}) changed nothing"
            assert changed_parts(base.parts, after.parts) == [part], name
    # a new source file in a hashed package is an input too
    extra = package_copy / "hifi" / "new_module.py"
    extra.write_text("X = 1\n")
    try:
        assert changed_parts(base.parts, published_inputs(root=package_copy).parts) == [
            "code:hifi"]
    finally:
        extra.unlink()


def test_files_outside_the_list_do_not_change_the_digest(package_copy):
    base = published_inputs(root=package_copy).digest
    touched = [package_copy / "cli" / "app.py", package_copy / "report" / "results.py",
               package_copy / "report" / "paper_figures.py", package_copy / "mavlink" /
               "__init__.py", package_copy / "analysis" / "fit.py",
               package_copy / "errors.py", package_copy / "hifi" / "world" / "data" /
               "ATTRIBUTION.md", package_copy / "configs" / "campaigns" / "quick-hifi.toml"]
    saved = {p: p.read_bytes() for p in touched}
    cache = package_copy / "model" / "__pycache__"
    try:
        for p in touched:
            p.write_bytes(saved[p] + b"\n# changed\n")
        cache.mkdir()
        (cache / "config.cpython-311.pyc").write_bytes(b"\x00compiled")
        (package_copy / "pomdp" / "stray.pyc").write_bytes(b"\x00compiled")
        assert published_inputs(root=package_copy).digest == base
    finally:
        for p, data in saved.items():
            p.write_bytes(data)
        shutil.rmtree(cache, ignore_errors=True)
        (package_copy / "pomdp" / "stray.pyc").unlink(missing_ok=True)


def test_every_module_the_pipeline_imports_is_hashed_or_named_as_not():
    root = package_root()
    files = {}
    for p in root.rglob("*.py"):
        if "__pycache__" in p.parts:
            continue
        parts = ["uascma", *p.relative_to(root).with_suffix("").parts]
        files[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    todo = ["uascma.reproduce.pipeline", "uascma.report.results", "uascma.claims.ledger"]
    seen: set[str] = set()
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        todo += uascma_imports(files[module], set(files), top_level_only=False)
        todo += [".".join(module.split(".")[:i]) for i in range(1, module.count(".") + 1)]
    hashed = {n for names in published_inputs().files.values() for n in names}
    loose = sorted(name for m in seen
                   if (name := files[m].relative_to(root).as_posix()) not in hashed
                   and name not in NOT_HASHED)
    assert not loose, (f"the pipeline imports {loose}, which the inputs digest neither hashes "
                       "nor names in NOT_HASHED (uascma.report.inputs): decide which")
    assert not set(NOT_HASHED) & hashed
    assert all((root / m).is_file() for m in (*CODE_MODULES, *NOT_HASHED))


def test_the_reproduced_share_counts_no_fit_target_and_takes_either_config():
    from types import SimpleNamespace as NS

    from uascma.report.results import reproduced_share

    def ledger(model, *claims):
        return NS(model=model, claims=[NS(id=i, verdict=v, fitted=f) for i, v, f in claims])

    paper = ledger("paper", ("a", "reproduced", False), ("b", "not reproduced", False),
                   ("c", "inconclusive", False), ("d", "not reproduced", False))
    fit = ledger("paper-fit", ("a", "not reproduced", False), ("b", "reproduced", False),
                 ("c", "reproduced", True), ("d", "not reproduced", False))
    text = reproduced_share([paper, fit])
    # paper: a of 4; paper-fit: b of the 3 that are not fit targets; either: a and b, never the
    # fitted c
    assert "`paper.toml` 1 of 4 (25 %)" in text
    assert "`paper-fit.toml` 1 of 3 (33 %)" in text
    assert "2 of 4 (50 %)" in text
