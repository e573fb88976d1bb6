"""The docs site builds without a warning, its generated parts are complete, and the Python on
the getting-started page runs."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"


def load_hooks():
    spec = importlib.util.spec_from_file_location("mkdocs_hooks", REPO / "mkdocs_hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """``mkdocs build --strict`` into a temporary folder; the built site's path."""
    out = tmp_path_factory.mktemp("site")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1",
               PYTHONPATH=os.pathsep.join([str(REPO / "src"), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                           str(out), "--config-file", str(REPO / "mkdocs.yml")],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    log = proc.stdout + proc.stderr
    warnings = [line for line in log.splitlines() if re.match(r"\s*(WARNING|ERROR)\b", line)]
    assert proc.returncode == 0 and not warnings, "mkdocs build --strict failed:\n" + log
    return out


def test_docs_build_strict(site):
    for page in ("index.html", "getting-started/index.html", "model/index.html",
                 "cli/index.html", "envs/index.html", "api/index.html", "api/hifi/index.html"):
        assert (site / page).stat().st_size > 1000, page
    # the existing pages keep their figures
    for figure in sorted((DOCS / "figures").glob("*.png")):
        assert (site / "figures" / figure.name).exists(), figure.name


def test_cli_reference_documents_every_subcommand(site):
    from uascma.cli import build_parser

    html = (site / "cli" / "index.html").read_text()
    commands = [" ".join(("uascma", *path)) for path, _ in load_hooks().subcommands(
        build_parser())]
    assert len(commands) > 10
    missing = [c for c in commands if f"<code>{c}</code>" not in html]
    assert not missing, f"not in the CLI reference: {missing}"
    assert "--spall-time" in html and "--p-obs" in html


def test_api_page_lists_every_export(site):
    import uascma

    html = (site / "api" / "index.html").read_text()
    for name, module in uascma._EXPORTS.items():
        assert f"<code>uascma.{name}</code>" in html, name
        # linked to its documentation
        assert re.search(rf'href="[^"]*#{re.escape(module)}[.\w]*\.{name}"', html), name


def test_every_example_has_a_page_with_its_source(site):
    for example in sorted((REPO / "examples").glob("*.py")):
        page = site / "examples" / example.stem / "index.html"
        assert page.exists(), example.name
        assert f"examples/{example.name}" in page.read_text()


def python_blocks(page: Path) -> list[str]:
    """The ```python blocks of a Markdown page, in order."""
    return re.findall(r"^```python\n(.*?)^```", page.read_text(), re.S | re.M)


@pytest.fixture
def docs_scratch(tmp_path, tmp_path_factory, monkeypatch):
    """Run page code in a scratch folder, with the LandPract database the CMA tests share."""
    cache = tmp_path_factory.getbasetemp() / "cma_cache"
    cache.mkdir(exist_ok=True)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(cache))
    (tmp_path / "cache").symlink_to(cache, target_is_directory=True)
    return tmp_path


def run_page(name: str) -> dict:
    blocks = python_blocks(DOCS / name)
    assert blocks, name
    namespace: dict = {}
    exec(compile("\n".join(blocks), name, "exec"), namespace)
    return namespace


def test_getting_started_python_runs(docs_scratch, capsys):
    """The getting-started page's Python, as one script (small sizes are the page's own)."""
    namespace = run_page("getting-started.md")
    out = capsys.readouterr().out
    assert "LandPract" in out and "alpha vectors" in out and "completed" in out
    assert namespace["counts"]["run"] > 0
    assert namespace["record"].exit_status.value in ("landed", "completed")


def test_envs_page_python_runs(docs_scratch, capsys):
    namespace = run_page("envs.md")
    assert namespace["terminated"] or namespace["truncated"]
    assert namespace["info"]["outcome"] in ("C", "T", "FL")


def test_online_page_python_runs(docs_scratch, capsys):
    namespace = run_page("online.md")
    assert namespace["result"].action == 0  # Tiger's b0: listen
    assert namespace["result"].lower <= namespace["result"].upper
    assert namespace["episode"].steps > 0


def test_the_claim_count_the_docs_give_is_the_ledgers():
    from uascma.claims.hifi import HIFI_CLAIMS
    from uascma.claims.ledger import OTHER_CLAIMS
    from uascma.claims.tmat import TMAT_CLAIMS

    n = len(TMAT_CLAIMS) + len(HIFI_CLAIMS) + len(OTHER_CLAIMS)
    for page in ("claims-api.md", "campaigns.md"):
        counts = re.findall(r"\((\d+) claims\b", (DOCS / page).read_text(encoding="utf-8"))
        assert counts, f"docs/{page} gives no claim count"
        assert {int(c) for c in counts} == {n}, f"docs/{page}: {counts} claims, the ledger {n}"
