"""``uascma reproduce``: every step into one folder, the index of the paper's figures, resume,
and the HTML report rendered by headless Chromium (every image loads, no console error)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from uascma.report.paper_figures import PAPER_FIGURES, missing_figures
from uascma.reproduce import SPECS, campaign_spec_path, reproduce

TMAT = """
name = "tiny-tmat"
simulator = "tmat"
policies = ["true-mdp", "obs-mdp", "noop"]
p_obs = [1.0, 0.8, 0.6]
batteries = ["G", "M", "P"]
runs_per_cell = 60
master_seed = 3
[tmat]
steps = 100
runs_per_task = 60
"""
HIFI = """
name = "tiny-hifi"
simulator = "hifi"
policies = ["true-mdp", "noop"]
p_obs = [1.0, 0.8, 0.6]
batteries = ["G", "M", "P"]
runs_per_cell = 1
master_seed = 3
[hifi]
wind_speed_m_s = [2.0, 8.0]
wind_from_deg = [0.0, 360.0]
medium_fades = ["capacity", "power"]
runs_per_task = 1
"""
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory, uascma_cache):
    """A reproduction with tiny campaigns (every step, the real case study)."""
    base = tmp_path_factory.mktemp("reproduce")
    (base / "tmat.toml").write_text(TMAT)
    (base / "hifi.toml").write_text(HIFI)
    old = os.environ.get("UASCMA_CACHE_DIR")
    os.environ["UASCMA_CACHE_DIR"] = str(uascma_cache)
    lines: list[str] = []
    try:
        specs = {"tmat": base / "tmat.toml", "hifi": base / "hifi.toml"}
        page = reproduce(base / "out", quick=True, workers=1, specs=specs, log=lines.append)
        again: list[str] = []
        reproduce(base / "out", quick=True, workers=1, specs=specs, log=again.append)
    finally:
        if old is None:
            os.environ.pop("UASCMA_CACHE_DIR")
        else:
            os.environ["UASCMA_CACHE_DIR"] = old
    return base / "out", page, lines, again


def test_the_packaged_campaign_specs_load():
    from uascma.campaign import load_spec

    for mode in SPECS.values():
        for step, name in mode.items():
            assert load_spec(campaign_spec_path(name)).simulator == step


def test_every_step_writes_its_results(reproduced):
    out, page, lines, _ = reproduced
    steps = json.loads((out / "steps.json").read_text())
    assert list(steps["steps"]) == ["mdp", "tmat", "hifi", "case-study", "report"]
    assert steps["mode"] == "quick"
    assert missing_figures(out) == []
    policy = json.loads((out / "mdp" / "policy.json").read_text())
    assert policy["policy"]["N|NF|MM0|G|RM0"] == "LandPract"  # the README's --explain answer
    assert json.loads((out / "case-study" / "flight.json").read_text())["exit_status"] == "landed"
    summary = (out / "summary.md").read_text()
    for label, _, _ in PAPER_FIGURES:
        assert label in summary
    # the matrix-vs-hifi table: one row per cell the two campaigns share (2 policies x 3 x 3)
    table = summary.split("## Transition matrix vs high fidelity", 1)[1].split("##", 1)[0]
    assert sum(1 for ln in table.splitlines() if ln.startswith("| ") and "|---" not in ln) \
        == 1 + 18
    assert page == out / "report.html" and "fig:FvsSP" in page.read_text()
    assert any("[1/5] mdp" in ln for ln in lines)


def test_a_rerun_resumes_instead_of_redoing(reproduced):
    again = reproduced[3]
    assert not any("solving the CMA MDP" in ln or "case-study: the paper" in ln for ln in again)
    assert any("[5/5] report" in ln for ln in again)


def test_index_marks_figures_a_campaign_did_not_produce(reproduced, tmp_path):
    from uascma.reproduce.index import write_index

    copy = tmp_path / "copy"
    shutil.copytree(reproduced[0], copy)
    (copy / "hifi" / "report" / "rates_by_battery_po0.6.png").unlink()
    write_index(copy, quick=True)
    assert "`hifi/report/rates_by_battery_po0.6.png` (missing)" in (copy / "summary.md").read_text()


def test_a_spec_of_the_wrong_simulator_is_one_error(tmp_path, cli_error):
    (tmp_path / "t.toml").write_text(TMAT)
    cli_error(["reproduce", "--quick", "--out", str(tmp_path / "o"), "--hifi-spec",
               str(tmp_path / "t.toml")], "needs a 'hifi' campaign spec")


def test_quick_and_full_do_not_mix_in_one_folder(reproduced, tmp_path, cli_error):
    copy = tmp_path / "copy"
    shutil.copytree(reproduced[0], copy)
    cli_error(["reproduce", "--out", str(copy)], "holds a quick reproduction")


def render(report: Path, shot: Path) -> tuple[list[str], list]:
    """Open ``report`` in headless Chromium; returns the console errors and, per image, its alt
    text and whether it decoded; writes a full-page screenshot to ``shot``."""
    from playwright import sync_api
    errors: list[str] = []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=CHROMIUM,
            args=["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update",
                  "--disable-sync"])
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(report.resolve().as_uri(), wait_until="load")
            images = page.evaluate("Array.from(document.images).map(i => "
                                   "[i.alt, i.complete && i.naturalWidth > 0])")
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    return errors, images


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (`apt-get "
                    "install chromium`; .ci/run installs it): the report is not rendered")
@pytest.mark.parametrize("which", ["index", "hifi", "tmat"])
def test_report_renders_in_headless_chromium(reproduced, tmp_path, which):
    """The page loads with no console error, every image decodes, a screenshot is taken."""
    out, index, _, _ = reproduced
    report = index if which == "index" else out / which / "report" / "report.html"
    errors, images = render(report, tmp_path / "shot.png")
    assert errors == [], errors
    expected = report.read_text().count("<img ")
    assert len(images) == expected > 0
    assert all(ok for _, ok in images), [alt for alt, ok in images if not ok]
    assert (tmp_path / "shot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    if which == "index":  # every figure file of the paper's list is on the page
        files = {f for _, _, fs in PAPER_FIGURES for f in fs}
        assert {alt for alt, _ in images} == files


def test_the_index_holds_the_claims_ledger_and_the_structure_figures(reproduced):
    out, page, _, _ = reproduced
    doc = json.loads((out / "claims.json").read_text())
    assert len(doc["claims"]) >= 15
    assert {c["verdict"] for c in doc["claims"]} <= {"reproduced", "not reproduced",
                                                      "inconclusive"}
    assert "## Claims ledger" in (out / "summary.md").read_text()
    assert "id='claims'" in page.read_text()
    for name in ("bayes_net.png", "ddn.png", "system_diagram.png"):
        assert (out / "model" / name).exists()
