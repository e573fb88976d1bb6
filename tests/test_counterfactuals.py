"""Counterfactual runs (``uascma reproduce --counterfactuals``): the variant file and its
validator, the runner on a tiny base run (a variant that must flip a verdict, in a known
direction), resume after a kill without duplicates, and the error paths."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from child_progress import start_child
from uascma.campaign import load_spec, run_campaign
from uascma.configio import packaged_config_path
from uascma.errors import ConfigError, UascmaError
from uascma.report.counterfactuals import NONE_TRIED, matrix_markdown
from uascma.reproduce.counterfactuals import (
    load_variants,
    parse_variants,
    run_counterfactuals,
    select_variants,
)

TMAT = """
name = "tiny-tmat"
simulator = "tmat"
policies = ["true-mdp", "obs-mdp", "noop"]
p_obs = [1.0, 0.8]
batteries = ["P"]
runs_per_cell = 40
master_seed = 3
[tmat]
steps = 100
runs_per_task = 20
"""
#: cf.jam.N at 0.05 (paper.toml: 0.002): with a jammed rotor the nominal plan is lost so often
#: that the MDP lands in N|JF|MM0|*|RM1, which paper.toml's MDP does not (it flies on)
VARIANTS = """
[[variant]]
name = "jam-hazard"
mechanism = "a jammed rotor loses control 25 times as often on the nominal plan"
why = "the MDP then lands with a jammed motor"
open_numbers = { "cf.jam.N" = 0.05 }

[[variant]]
name = "more-runs"
mechanism = "twice the runs per cell"
why = "the sample size"
runs_per_cell = 80
campaigns = ["tmat"]

[[variant]]
name = "seed"
mechanism = "another master seed"
why = "other draws"
tmat_spec.master_seed = 4
"""
HEAD = 'name = "v"\nmechanism = "m"\nwhy = "w"\n'


def _parse(text: str):
    return parse_variants(tomllib.loads(text), path="v.toml")


def _rows(folder: Path) -> tuple[int, int, dict[str, int]]:
    """Rows of a campaign store, distinct (cell, run) pairs, runs per cell."""
    with sqlite3.connect(folder / "results.sqlite") as db:
        n, distinct = db.execute("SELECT COUNT(*), COUNT(DISTINCT cell || '#' || run) "
                                 "FROM runs").fetchone()
        per = dict(db.execute("SELECT cell, COUNT(*) FROM runs GROUP BY cell").fetchall())
    return n, distinct, per


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """A base run holding one finished tiny transition-matrix campaign (no SARSOP policy)."""
    root = tmp_path_factory.mktemp("cf")
    (root / "tmat.toml").write_text(TMAT)
    (root / "variants.toml").write_text(VARIANTS)
    run_campaign(load_spec(root / "tmat.toml"), root / "run" / "tmat")
    return root


@pytest.fixture(scope="module")
def decided(base):
    lines: list[str] = []
    matrix = run_counterfactuals(base / "run", base / "variants.toml", log=lines.append)
    return matrix, lines


# -- the variant file ------------------------------------------------------------------------------

def test_the_packaged_variant_file_names_each_mechanism_once():
    variants = load_variants()
    names = [v.name for v in variants]
    assert names == ["gnc-profile", "spall-process", "flight-plans", "no-low-voltage",
                     "landing-commit", "observation-hold", "open-numbers", "sample-size"]
    kinds = {v.name: v.kind for v in variants}
    assert kinds["open-numbers"] == "config" and kinds["sample-size"] == "sample-size"
    assert {v.specs["hifi"]["hifi"].popitem()[0] for v in variants if v.kind == "campaign"} == {
        "profile", "spall_process", "plans", "low_voltage_probability", "landing",
        "observation_hold_s"}
    sample = next(v for v in variants if v.kind == "sample-size")
    assert sample.runs_per_cell == 140 and sample.campaigns == ("hifi",)
    assert all(v.mechanism and v.why and "\n" not in v.mechanism for v in variants)


@pytest.mark.parametrize("body, fragment", [
    ('config = "paper-fit"\nruns_per_cell = 9\ncampaigns = ["hifi"]\n', "exactly one kind"),
    ("", "exactly one kind"),
    ("runs_per_cell = 9\n", "campaigns goes with runs_per_cell"),
    ('config = "paper-fit"\ncampaigns = ["tmat"]\n', "campaigns goes with runs_per_cell"),
    ('hifi_spec.hifi.profle = "uascma"\n', "variant[0].hifi_spec.hifi.profle: unknown key"),
    ('hifi_spec.hifi.profile = "ours"\n', "variant[0].hifi_spec.hifi.profile: must be one of"),
    ('hifi_spec.runs_per_cell = 140\n', "variant[0].hifi_spec.runs_per_cell: unknown key"),
    ('tmat_spec.hifi.profile = "paper"\n', "variant[0].tmat_spec.hifi: unknown key"),
    ('open_numbers = { "cf.jam.X" = 0.1 }\n', 'open_numbers."cf.jam.X": unknown open parameter'),
    ('open_numbers = { "cf.jam.N" = 1.5 }\n', "must be in its domain [0, 1]"),
    ('config = "no-such-config"\n', "no-such-config"),
    ("hifi_spec = {}\n", "an empty table changes nothing"),
])
def test_a_bad_variant_is_one_error_naming_its_key(body, fragment):
    with pytest.raises(UascmaError) as err:
        _parse(f"[[variant]]\n{HEAD}{body}")
    assert fragment in str(err.value) and str(err.value).startswith("v.toml: ")


def test_names_are_folders_and_unique():
    with pytest.raises(ConfigError, match="is its folder"):
        _parse('[[variant]]\nname = "../x"\nmechanism = "m"\nwhy = "w"\nconfig = "paper"\n')
    one = f'[[variant]]\n{HEAD}config = "paper-fit"\n'
    with pytest.raises(ConfigError, match=r"variant\[1\].name: 'v' is the name of an earlier"):
        _parse(one + one)
    with pytest.raises(ConfigError, match="variant: missing"):
        _parse("")
    with pytest.raises(UascmaError, match="--only nope: no such variant"):
        select_variants(_parse(one), ["nope"])


def test_paths_in_a_variant_are_relative_to_its_file(tmp_path):
    (tmp_path / "mine.toml").write_bytes(packaged_config_path("paper-fit.toml").read_bytes())
    path = tmp_path / "v.toml"
    path.write_text(f'[[variant]]\n{HEAD}config = "mine.toml"\n')
    assert load_variants(path)[0].config == str((tmp_path / "mine.toml").resolve())
    path.write_text(f'[[variant]]\n{HEAD}hifi_spec.hifi.fault_config = "f.toml"\n')
    assert load_variants(path)[0].specs["hifi"]["hifi"]["fault_config"] == str(
        (tmp_path / "f.toml").resolve())


_KEYS = st.sampled_from(["config", "open_numbers", "tmat_spec", "hifi_spec", "runs_per_cell",
                         "campaigns", "mechanism", "why", "name", "colour"])
_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 500), st.floats(allow_nan=True),
    st.sampled_from(["paper-fit", "paper", "", "x\ny", "uascma", "hifi", "tmat"]),
    st.lists(st.sampled_from(["hifi", "tmat", "G", 3]), max_size=3),
    st.dictionaries(st.sampled_from(["cf.jam.N", "discount", "nope", "hifi", "master_seed",
                                     "profile", "steps"]),
                    st.one_of(st.floats(-1, 2), st.integers(0, 9), st.sampled_from(
                        ["uascma", "paper"]), st.dictionaries(st.sampled_from(
                            ["profile", "spall_process", "runs_per_task", "typo"]),
                            st.sampled_from(["uascma", "random", 3, 0.5]), max_size=2)),
                    max_size=3))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.dictionaries(_KEYS, _VALUES, max_size=6), max_size=3))
def test_the_validator_accepts_or_names_the_problem(variants):
    data = {"variant": [{k: v for k, v in d.items() if v is not None} for d in variants]}
    try:
        out = parse_variants(data, path="v.toml")
    except ConfigError as exc:  # every problem: one error naming the file and the key
        assert str(exc).startswith("v.toml: ")
        return
    # accepted: each variant has exactly one kind, and what it changes round-trips
    assert len(out) == len(data["variant"]) >= 1
    for v, raw in zip(out, data["variant"], strict=True):
        assert v.name == raw["name"] and v.kind in ("config", "campaign", "sample-size")
        given_ = {k for k in ("config", "open_numbers", "tmat_spec", "hifi_spec",
                              "runs_per_cell") if k in raw}
        assert len(given_) == 1 or given_ == {"tmat_spec", "hifi_spec"}


# -- the runner ----------------------------------------------------------------------------------

def test_a_variant_flips_the_verdict_it_changes_and_names_its_mechanism(decided):
    matrix, lines = decided
    assert [v["name"] for v in matrix["variants"]] == ["jam-hazard", "more-runs", "seed"]
    rows = {r["id"]: r for r in matrix["claims"]}
    lost = rows["mdp.land-when-motor-lost"]
    assert lost["base"]["verdict"] == "not reproduced"
    assert lost["variants"]["jam-hazard"]["verdict"] == "reproduced"
    assert lost["variants"]["seed"]["verdict"] == "not reproduced"
    assert lost["reproduced_by"] == {"safe": ["jam-hazard"], "no_failure": ["jam-hazard"]}
    worked = rows["mdp.worked-example"]
    assert worked["base"]["verdict"] == "reproduced" and not worked["open"]
    # a claim no variant reproduces says so
    hifi = rows["hifi.map-outperforms-obs"]
    assert hifi["open"] and all(by == [] for by in hifi["reproduced_by"].values())
    md = matrix_markdown(matrix)
    assert "| `mdp.land-when-motor-lost` | no | yes | no | no |" in md
    assert f"- `hifi.map-outperforms-obs`: inconclusive in both readings: {NONE_TRIED}" in md
    assert "`jam-hazard` (a jammed rotor loses control 25 times" in md
    assert any(line.startswith("variant 1/3 jam-hazard (config)") for line in lines)
    assert any("jam-hazard/tmat: done in" in line for line in lines)


def test_each_variant_runs_only_what_it_changes(decided, base):
    root = base / "run" / "counterfactuals"
    assert (root / "matrix.md").exists() and json.loads((root / "matrix.json").read_text())
    n, distinct, per = _rows(root / "more-runs" / "tmat")
    assert n == distinct == 6 * 80 and set(per.values()) == {80}
    assert load_spec(root / "seed" / "tmat-spec.toml").master_seed == 4
    # the campaign variants share the base's solved policies; the config variant has its own
    for name in ("more-runs", "seed"):
        assert (root / name / "policies").is_symlink()
        assert (root / name / "policies").resolve() == (base / "run" / "policies").resolve()
    jam = root / "jam-hazard"
    assert not (jam / "policies").is_symlink() and (jam / "config.toml").exists()
    assert "cf.jam.N" not in (jam / "config.toml").read_text()  # rows, not names
    assert json.loads((jam / "claims.json").read_text())["model"] == "jam-hazard"
    assert json.loads((jam / "inputs.json").read_text())["configs"] == ["config"]


def test_a_rerun_resumes_and_a_changed_definition_is_refused(decided, base, tmp_path):
    before = _rows(base / "run" / "counterfactuals" / "more-runs" / "tmat")
    lines: list[str] = []
    run_counterfactuals(base / "run", base / "variants.toml", only=["more-runs"],
                        log=lines.append)
    assert _rows(base / "run" / "counterfactuals" / "more-runs" / "tmat") == before
    changed = tmp_path / "v.toml"
    changed.write_text(VARIANTS.replace("runs_per_cell = 80", "runs_per_cell = 90"))
    with pytest.raises(UascmaError, match="another definition of the variant 'more-runs'"):
        run_counterfactuals(base / "run", changed, only=["more-runs"])


def test_a_variant_that_changes_nothing_or_a_missing_campaign_is_refused(base):
    same = _parse(f"[[variant]]\n{HEAD}tmat_spec.master_seed = 3\n")
    with pytest.raises(UascmaError, match="would change nothing"):
        run_counterfactuals(base / "run", same)
    hifi = _parse(f'[[variant]]\n{HEAD}hifi_spec.hifi.profile = "uascma"\n')
    with pytest.raises(UascmaError, match="changes the hifi campaign, which the base run"):
        run_counterfactuals(base / "run", hifi)
    bad = _parse(f'[[variant]]\n{HEAD}tmat_spec.observation_model = "m.txt"\n')
    with pytest.raises(UascmaError,
                       match=r"variant 'v': .*observation_model: '.*m\.txt': an observation"):
        run_counterfactuals(base / "run", bad)
    assert not (base / "run" / "counterfactuals" / "v").exists()


def test_the_command_line_refuses_a_bad_file_before_anything_runs(tmp_path, cli_error):
    bad = tmp_path / "v.toml"
    bad.write_text(f'[[variant]]\n{HEAD}hifi_spec.hifi.profle = "uascma"\n')
    out = tmp_path / "run"
    cli_error(["reproduce", "--quick", "--out", str(out), "--counterfactuals", str(bad)],
              "hifi_spec.hifi.profle: unknown key")
    cli_error(["reproduce", "--quick", "--out", str(out), "--counterfactuals", "--only", "x"],
              "--only x: no such variant")
    cli_error(["reproduce", "--quick", "--out", str(out), "--only", "x"],
              "--only names variants of --counterfactuals")
    assert not out.exists()


def test_a_base_run_without_campaigns_is_one_error(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(UascmaError, match="holds no campaign"):
        run_counterfactuals(tmp_path / "empty", _parse(f'[[variant]]\n{HEAD}config = "paper"\n'))


@pytest.mark.slow
def test_a_killed_run_resumes_without_losing_or_duplicating_runs(base, tmp_path):
    """SIGTERM in the middle of a variant's campaign, then the same command again: every run
    of the variant is stored exactly once."""
    run = tmp_path / "run"
    run_campaign(load_spec(base / "tmat.toml"), run / "tmat")
    variants = tmp_path / "v.toml"
    variants.write_text(f"[[variant]]\n{HEAD}tmat_spec.master_seed = 11\n"
                        "tmat_spec.tmat.runs_per_task = 2\n")
    code = ("from uascma.reproduce.counterfactuals import run_counterfactuals\n"
            "run_counterfactuals(sys.argv[1], sys.argv[2])\n")
    child = start_child(code, [str(run), str(variants)], stdout=subprocess.PIPE,
                        stderr=subprocess.PIPE, text=True,
                        env={**os.environ, "PYTHONUNBUFFERED": "1"})
    proc = child.proc
    store = run / "counterfactuals" / "v" / "tmat" / "results.sqlite"
    try:
        child.wait_for_stored(1)  # the variant's first task (its only campaign) is stored
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=300)  # only against hanging forever
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        child.close()
    assert proc.returncode != 0
    n, _, _ = _rows(store.parent)
    assert 0 < n < 6 * 40
    matrix = run_counterfactuals(run, variants)
    n, distinct, per = _rows(store.parent)
    assert n == distinct == 6 * 40 and set(per.values()) == {40}
    assert [v["name"] for v in matrix["variants"]] == ["v"]
