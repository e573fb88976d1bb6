"""The robustness sweep: the ranges spec, its validation, one model's claims, the Sobol indices
(against the closed form of an additive model) and the resumable campaign."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from uascma.analysis.robustness import (
    load_robustness_spec,
    parse_robustness_spec,
    sobol_indices,
)
from uascma.claims.decide import VERDICTS
from uascma.claims.tmat import TMAT_CLAIMS
from uascma.configio import packaged_config_path, read_toml
from uascma.errors import ConfigError
from uascma.model.open_params import OPEN_PARAMETERS, parameter_values

REPO = Path(__file__).resolve().parents[1]
SPEC = REPO / "configs" / "robustness.toml"
TINY = REPO / "tests" / "data" / "robustness-tiny.toml"
SPEC_TEXT = SPEC.read_text()


def test_spec_declares_every_open_parameter_with_a_reason():
    spec = load_robustness_spec(SPEC)
    assert [r.name for r in spec.ranges] == [p.name for p in OPEN_PARAMETERS]
    assert all(len(r.reason) > 20 for r in spec.ranges)
    assert spec.models >= 256


@pytest.mark.parametrize("config", ["paper.toml", "paper-fit.toml"])
def test_both_configs_lie_inside_every_range(config):
    # the spec's header says so: the sweep spans our choices and the fitted ones
    values = parameter_values(read_toml(packaged_config_path(config)))
    for r in load_robustness_spec(SPEC).ranges:
        assert r.lo <= values[r.name] <= r.hi, r.name


def test_samples_cover_the_ranges_and_respect_log_scales():
    spec = load_robustness_spec(TINY)
    z = spec.samples()
    assert z.shape == (spec.models, len(spec.ranges))
    for k in range(len(z)):
        values = spec.values(z[k])
        for r in spec.ranges:
            assert r.lo <= values[r.name] <= r.hi
    # a log range spreads over decades: its median sample is near the geometric mean
    r = next(r for r in spec.ranges if r.name == "cf.healthy")
    spec8 = load_robustness_spec(SPEC)
    med = np.median([spec8.values(row)[r.name] for row in spec8.samples()])
    assert math.log10(med) == pytest.approx(0.5 * (math.log10(r.lo) + math.log10(r.hi)),
                                            abs=0.5)


def _variant(tmp_path, old, new):
    assert old in SPEC_TEXT, old
    path = tmp_path / "spec.toml"
    path.write_text(SPEC_TEXT.replace(old, new, 1))
    return path


@pytest.mark.parametrize("old, new, fragment", [
    ('"rm.landpract.regain.G" = { lo = 0.7, hi = 0.99',
     '"rm.landpract.regain.G" = { lo = 0.7, hi = 1.2', "outside the parameter's domain"),
    ('"cf.jam.N" = { lo = 1e-4,', '"cf.jam.N" = { lo = -1e-3,', "outside the parameter's domain"),
    ('"discount" = { lo = 0.9, hi = 0.99', '"discount" = { lo = 0.9, hi = 1.0',
     "outside the parameter's domain"),
    ('"ef.N" = { lo = 0.005, hi = 0.03', '"ef.N" = { lo = 0.05, hi = 0.03', "is above hi"),
    ('"completion.N" =', '"completion.X" =', "unknown open parameter"),
    ("sobol_base_samples = 8", "sobol_base_samples = 6", "power of 2"),
    ('p_obs = [1.0, 0.8, 0.6]', 'p_obs = [0.8, 0.6]', "must include 1.0"),
])
def test_bad_spec_is_one_line_error_exit_2(tmp_path, cli_error, old, new, fragment):
    path = _variant(tmp_path, old, new)
    out = tmp_path / "out"
    line = cli_error(["robustness", str(path), "--out", str(out)], fragment)
    assert str(path) in line
    assert not out.exists()  # nothing half-written


def test_missing_parameter_is_named(tmp_path):
    text = re.sub(r'^"mm\.landasap\.sf_loss" = .*\n', "", SPEC_TEXT, flags=re.M)
    with pytest.raises(ConfigError, match=r'ranges\."mm\.landasap\.sf_loss": missing'):
        parse_robustness_spec(__import__("tomllib").loads(text))


def test_sobol_indices_match_the_closed_form_of_an_additive_model():
    # y = 2 z_a + z_b with z uniform on [lo, hi]: S1 = ST = a_i^2 var_i / sum_j a_j^2 var_j
    data = read_toml(SPEC)
    data["sobol_base_samples"] = 512
    spec = parse_robustness_spec(data)
    z = spec.samples()
    names = [r.name for r in spec.ranges]
    ia, ib = names.index("discount"), names.index("mm.landpract.sf_regain")
    y = 2.0 * z[:, ia] + z[:, ib]
    models = {i: {"outputs": {"completion": y[i], "safety": y[i], "reward_gap": y[i],
                              "p_minmax": y[i]}, "claims": {}} for i in range(len(y))}
    res = sobol_indices(spec, models, [])["indices"]["output.completion"]
    bounds = spec.problem()["bounds"]
    var = [(hi - lo) ** 2 / 12 for lo, hi in bounds]
    total = 4 * var[ia] + var[ib]
    assert res["S1"][ia] == pytest.approx(4 * var[ia] / total, abs=0.05)
    assert res["ST"][ia] == pytest.approx(4 * var[ia] / total, abs=0.05)
    assert res["S1"][ib] == pytest.approx(var[ib] / total, abs=0.05)
    others = [j for j in range(len(names)) if j not in (ia, ib)]
    assert max(abs(res["ST"][j]) for j in others) < 0.02


def test_one_model_evaluates_every_tmat_claim():
    from uascma.analysis.robustness import _base_data, evaluate_model

    spec = load_robustness_spec(TINY)
    base = _base_data(spec)
    out = evaluate_model(spec, base, parameter_values(base))
    assert set(out["claims"]) == set(TMAT_CLAIMS)
    assert set(out["claims"].values()) <= set(VERDICTS)
    assert all(0.0 <= out["outputs"][k] <= 1.0 for k in ("completion", "safety", "p_minmax"))
    assert [s["p_obs"] for s in out["sarsop"]] == list(spec.p_obs)
    assert all(s["upper"] >= s["lower"] - 1e-9 for s in out["sarsop"])
    # at full observability the MAP MDP acts on the true state but for the hidden spall: its
    # completion is the exact True MDP completion within the cell's sampling error
    exact = next(c for c in out["exact"] if c["policy"] == "true-mdp")
    sim = next(c for c in out["cells"] if c["policy"] == "map-mdp" and c["p_obs"] == 1.0)
    lo, hi = sim["completion_ci"]
    assert lo - 0.05 <= exact["completion"] <= hi + 0.05


@pytest.mark.slow
def test_tiny_sweep_runs_resumes_and_reports(tmp_path):
    from uascma.cli import main

    out = tmp_path / "rob"
    assert main(["robustness", str(TINY), "--out", str(out), "--workers", "1"]) == 0
    doc = __import__("json").loads((out / "robustness.json").read_text())
    assert doc["models_done"] == doc["models_expected"] == 36
    assert (out / "heatmap.png").stat().st_size > 10_000
    for f in doc["claims"].values():
        assert f["reproduced"] + f["not_reproduced"] + f["inconclusive"] == 36
        assert f["ci95"][0] <= f["fraction"] <= f["ci95"][1]
    # a rerun evaluates nothing again
    from uascma.analysis.robustness import run_robustness

    counts = run_robustness(load_robustness_spec(TINY), out, workers=1)
    assert counts == {"models": 36, "run": 0, "skipped": 36}


def test_alpha_policy_flies_noop_when_every_vector_is_unavailable(paper_mdp):
    # a budgeted SARSOP's lower bound can hold only vectors whose actions are unavailable at a
    # belief it never explored (the sweep met one: LandPract vectors during an ELPract landing)
    from uascma.model.states import ACTION_INDEX, STATE_INDEX
    from uascma.policies.policies import AlphaVectorBeliefPolicy
    from uascma.pomdp.policy import AlphaVectorPolicy

    n = paper_mdp.n_states
    alpha = AlphaVectorPolicy(np.ones((2, n)), np.array([ACTION_INDEX["LandPract"]] * 2))
    policy = AlphaVectorBeliefPolicy(alpha, paper_mdp.available)
    beliefs = np.zeros((2, n))
    beliefs[0, STATE_INDEX["ELPract|NF|MM1|P|RM1"]] = 1.0  # LandPract unavailable here
    beliefs[1, STATE_INDEX["N|NF|MM1|P|RM1"]] = 1.0         # available here
    got = policy.actions(np.zeros(2, dtype=np.int64), beliefs, None)
    assert list(got) == [ACTION_INDEX["NoOp"], ACTION_INDEX["LandPract"]]
