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


def _publish(args: list[str], capsys) -> tuple[int, list[str]]:
    from uascma.report.results import main as publish_main

    code = publish_main(args)
    return code, capsys.readouterr().err.strip().splitlines()


def test_the_run_records_the_digest_of_its_inputs(reproduced):
    from uascma.report.inputs import read_run_inputs, run_inputs

    out = reproduced[0]
    rec = read_run_inputs(out)
    base = out.parent
    now = run_inputs(["paper"], {"tmat": base / "tmat.toml", "hifi": base / "hifi.toml"})
    assert rec["digest"] == now.digest and rec["parts"] == now.parts
    assert rec["configs"] == ["paper"]
    assert rec["specs"] == {"tmat": str((base / "tmat.toml").resolve()),
                            "hifi": str((base / "hifi.toml").resolve())}
    assert "resumed_with" not in rec  # the rerun by the same code is the same run
    assert json.loads((out / "steps.json").read_text())["config"] == "paper"


def test_publish_stamps_the_runs_digest_on_the_page(reproduced, tmp_path, capsys):
    from uascma.report.inputs import read_run_inputs

    out = reproduced[0]
    code, err = _publish([str(out), str(tmp_path / "docs")], capsys)
    assert code == 0, err
    digest = read_run_inputs(out)["digest"]
    stamp = json.loads((tmp_path / "docs" / "results" / "inputs.json").read_text())
    assert stamp["digest"] == digest and stamp["runs"] == {"paper": digest}
    assert stamp["parts"] == read_run_inputs(out)["parts"] and stamp["forced"] is False
    page = (tmp_path / "docs" / "paper-results.md").read_text()
    assert f"Inputs digest `{digest[:16]}`" in page
    assert "## Claims ledger under `paper.toml`" in page


def test_publish_writes_the_counterfactuals_matrix_under_the_pages_digest(reproduced, tmp_path,
                                                                          capsys):
    from uascma.reproduce.counterfactuals import parse_variants, run_counterfactuals

    out = tmp_path / "run"
    shutil.copytree(reproduced[0], out, symlinks=True)
    variants = parse_variants({"variant": [{
        "name": "seed", "mechanism": "other draws", "why": "the sample's luck",
        "tmat_spec": {"master_seed": 4}}]}, path="v.toml")
    run_counterfactuals(out, variants, log=lambda line: None)
    # only the changed campaign ran; the others are the base run's
    assert (out / "counterfactuals" / "seed" / "hifi").is_symlink()
    assert (out / "counterfactuals" / "seed" / "case-study").is_symlink()
    assert not (out / "counterfactuals" / "seed" / "tmat").is_symlink()
    code, err = _publish([str(out), str(tmp_path / "docs")], capsys)
    assert code == 0, err
    results = tmp_path / "docs" / "results"
    stamp = json.loads((results / "inputs.json").read_text())
    matrix = json.loads((results / "counterfactuals.json").read_text())
    assert matrix["inputs"]["digest"] == stamp["digest"]
    assert [v["name"] for v in matrix["variants"]] == ["seed"]
    assert f"Inputs digest `{stamp['digest'][:16]}`" in (results / "counterfactuals.md"
                                                          ).read_text()
    page = (tmp_path / "docs" / "paper-results.md").read_text()
    assert "## Counterfactuals" in page and "(results/counterfactuals.md)" in page
    # a counterfactual run made by other code is not published with the base
    rec = json.loads((out / "counterfactuals" / "seed" / "inputs.json").read_text())
    rec["parts"]["code:hifi"] = "0" * 64
    (out / "counterfactuals" / "seed" / "inputs.json").write_text(json.dumps(rec))
    code, err = _publish([str(out), str(tmp_path / "docs2")], capsys)
    assert code == 2 and len(err) == 1 and "other code than its base run" in err[0], err
    assert "(changed: code:hifi)" in err[0] and not (tmp_path / "docs2").exists()


def _altered(folder: Path, part: str = "code:hifi"):
    from uascma.report.inputs import Inputs, read_run_inputs

    rec = read_run_inputs(folder)
    return Inputs({**rec["parts"], part: "0" * 64}, tuple(rec["configs"]), rec["specs"])


def test_publish_refuses_a_run_made_by_other_code_unless_forced(reproduced, tmp_path, capsys):
    from uascma.io import atomic_write_json

    copy = tmp_path / "copy"
    shutil.copytree(reproduced[0], copy)
    other = _altered(copy)
    atomic_write_json(copy / "inputs.json", other.as_json())  # as if another code had run it
    code, err = _publish([str(copy), str(tmp_path / "docs")], capsys)
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("uascma: error: ") and "changed since: code:hifi" in err[0]
    assert "--force" in err[0]
    assert not (tmp_path / "docs").exists()  # nothing half-written
    code, err = _publish([str(copy), str(tmp_path / "docs"), "--force"], capsys)
    assert code == 0, err
    stamp = json.loads((tmp_path / "docs" / "results" / "inputs.json").read_text())
    assert stamp["forced"] is True and stamp["digest"] == other.digest  # the run's, not the code's
    assert "Published with `--force`" in (tmp_path / "docs" / "paper-results.md").read_text()
    # the ledger's code runs when publishing: a run made before it changed is still this code's
    from uascma.report.inputs import digest_of, read_run_inputs

    rec = read_run_inputs(reproduced[0])
    atomic_write_json(copy / "inputs.json", _altered(reproduced[0], "code:claims").as_json())
    code, err = _publish([str(copy), str(tmp_path / "docs3")], capsys)
    assert code == 0, err
    stamp = json.loads((tmp_path / "docs3" / "results" / "inputs.json").read_text())
    assert stamp["parts"] == rec["parts"] and stamp["digest"] == digest_of(rec["parts"])
    (copy / "inputs.json").unlink()  # a run from before the record: nothing says what made it
    code, err = _publish([str(copy), str(tmp_path / "docs2")], capsys)
    assert code == 2 and len(err) == 1 and "no inputs.json" in err[0], err


def test_a_run_resumed_by_other_code_is_not_published(reproduced, tmp_path, capsys):
    from uascma.report.inputs import read_run_inputs, record_run_inputs

    copy = tmp_path / "copy"
    shutil.copytree(reproduced[0], copy)
    start = read_run_inputs(copy)["digest"]
    assert record_run_inputs(copy, _altered(copy, "model-config:paper")) == [
        "model-config:paper"]
    rec = read_run_inputs(copy)
    assert rec["digest"] == start and rec["resumed_with"][0]["changed"] == ["model-config:paper"]
    code, err = _publish([str(copy), str(tmp_path / "docs")], capsys)
    assert code == 2 and len(err) == 1 and "resumed by other code" in err[0], err


def test_configs_do_not_mix_with_a_one_config_folder(reproduced, tmp_path, cli_error):
    copy = tmp_path / "copy"
    shutil.copytree(reproduced[0], copy)
    specs = ["--tmat-spec", str(reproduced[0].parent / "tmat.toml"),
             "--hifi-spec", str(reproduced[0].parent / "hifi.toml")]
    cli_error(["reproduce", "--quick", "--out", str(copy), "--configs", "paper,paper-fit",
               *specs], "holds a reproduction of one config")
    cli_error(["reproduce", "--quick", "--out", str(copy), "--configs", "paper-fit", *specs],
              "holds a reproduction under paper")
    cli_error(["reproduce", "--quick", "--out", str(tmp_path / "o"), "--configs",
               "paper,paper", *specs], "two have the name of one folder")
    cli_error(["reproduce", "--quick", "--out", str(tmp_path / "o"), "--configs",
               "paper,", *specs], "comma-separated list")
    assert not (tmp_path / "o").exists()


@pytest.fixture(scope="module")
def reproduced_configs(reproduced, uascma_cache, tmp_path_factory):
    """``uascma reproduce --configs paper,paper-fit`` with the tiny campaigns."""
    from uascma.cli import main

    base = reproduced[0].parent
    out = tmp_path_factory.mktemp("configs") / "run"
    old = os.environ.get("UASCMA_CACHE_DIR")
    os.environ["UASCMA_CACHE_DIR"] = str(uascma_cache)
    try:
        assert main(["reproduce", "--quick", "--out", str(out), "--configs", "paper,paper-fit",
                     "--tmat-spec", str(base / "tmat.toml"),
                     "--hifi-spec", str(base / "hifi.toml")]) == 0
    finally:
        if old is None:
            os.environ.pop("UASCMA_CACHE_DIR")
        else:
            os.environ["UASCMA_CACHE_DIR"] = old
    return out


def test_configs_run_every_step_under_each_config_and_publish_both_ledgers(
        reproduced_configs, reproduced, tmp_path, capsys):
    from uascma.report.inputs import run_inputs

    out = reproduced_configs
    assert json.loads((out / "configs.json").read_text()) == {"configs": ["paper", "paper-fit"]}
    tiny = {"tmat": str((reproduced[0].parent / "tmat.toml").resolve()),
            "hifi": str((reproduced[0].parent / "hifi.toml").resolve())}
    for name in ("paper", "paper-fit"):
        assert json.loads((out / name / "steps.json").read_text())["config"] == name
        assert json.loads((out / name / "inputs.json").read_text())["specs"] == tiny
        assert json.loads((out / name / "claims.json").read_text())["model"] == name
    fit_mdp = json.loads((out / "paper-fit" / "mdp" / "policy.json").read_text())
    assert fit_mdp != json.loads((out / "paper" / "mdp" / "policy.json").read_text())
    code, err = _publish([str(out), str(tmp_path / "docs")], capsys)
    assert code == 0, err
    results = tmp_path / "docs" / "results"
    for name in ("paper", "paper-fit"):
        assert json.loads((results / f"claims-{name}.json").read_text())["model"] == name
    stamp = json.loads((results / "inputs.json").read_text())
    rec = json.loads((out / "paper" / "inputs.json").read_text())
    both = run_inputs(["paper", "paper-fit"], {sim: Path(p) for sim, p in rec["specs"].items()})
    assert stamp["configs"] == ["paper", "paper-fit"] and stamp["parts"] == both.parts
    assert stamp["digest"] == both.digest and set(stamp["runs"]) == {"paper", "paper-fit"}
    page = (tmp_path / "docs" / "paper-results.md").read_text()
    assert "## Claims ledgers: `paper.toml` " in page and "; `paper-fit.toml` " in page
    assert "### Claims ledger under `paper-fit.toml`" in page
    assert "--configs paper,paper-fit" in page
