"""The type checker: mypy with pyproject.toml's [tool.mypy] finds no error in the package, the
core packages are held to the strict flags, and every ``type: ignore`` names its error code and
says why on the same line.

The whole-package run takes some 13 s from a cold cache (50 s when four jobs share two cores)
and under a second from a warm one (mypy keeps ``.mypy_cache/`` in the repository root), so it
is in the default suite; .ci/run runs the same check again after ruff (from the warm cache).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "pyproject.toml"

pytest.importorskip("mypy", reason="mypy is in the test extra: pip install -e '.[test]'")


def _mypy(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mypy", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=1800)


def test_the_package_type_checks():
    out = _mypy(cwd=ROOT)  # the files and flags of pyproject.toml's [tool.mypy]
    assert out.returncode == 0, out.stdout + out.stderr
    assert "Success: no issues found" in out.stdout


def _plant(root: Path, package: str, text: str) -> Path:
    """``root/uascma/<package>/planted.py`` (with the packages' ``__init__.py``)."""
    folder = root.joinpath("uascma", *package.split("."))
    folder.mkdir(parents=True, exist_ok=True)
    for parent in [folder, *folder.parents]:
        if parent == root:
            break
        (parent / "__init__.py").touch()
    path = folder / "planted.py"
    path.write_text(text)
    return path


PLANTED = '''
def untyped(x):
    return x


def returns_any(d: dict[str, object]) -> int:
    value: int = d["n"]  # type: ignore
    return value
'''


def test_strict_flags_hold_in_the_core_packages_only(tmp_path):
    core = _plant(tmp_path, "model", PLANTED)
    other = _plant(tmp_path, "hifi", PLANTED)
    out = _mypy("--config-file", str(CONFIG), "--cache-dir", str(tmp_path / "cache"),
                str(core.relative_to(tmp_path)), str(other.relative_to(tmp_path)), cwd=tmp_path)
    errors = [line for line in out.stdout.splitlines() if ": error:" in line]
    core_errors = [e for e in errors if e.startswith(str(Path("uascma", "model")))]
    other_errors = [e for e in errors if e.startswith(str(Path("uascma", "hifi")))]
    assert any("[no-untyped-def]" in e for e in core_errors), out.stdout
    assert not any("[no-untyped-def]" in e for e in other_errors), out.stdout
    # everywhere: an ignore names the error it silences
    assert any("[ignore-without-code]" in e for e in core_errors), out.stdout
    assert any("[ignore-without-code]" in e for e in other_errors), out.stdout


#: ``# type: ignore[code, ...]`` followed on the same line by ``# <reason>``
_JUSTIFIED = re.compile(r"#\s*type:\s*ignore\[[a-z-]+(,\s*[a-z-]+)*\]\s+#\s*\S")


def test_every_type_ignore_names_its_code_and_reason():
    bare = []
    for path in sorted((ROOT / "src").rglob("*.py")):
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if re.search(r"#\s*type:\s*ignore", line) and not _JUSTIFIED.search(line):
                bare.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not bare, "type: ignore without a code and a reason:\n" + "\n".join(bare)
