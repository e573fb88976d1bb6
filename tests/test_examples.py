"""Every example runs (small sizes) and shows what it claims."""

import importlib.util
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_solve_mdp(capsys):
    policy = load("solve_mdp").main()
    assert policy["N|NF|MM0|G|RM0"] == "LandPract"
    assert "Battery health G" in capsys.readouterr().out


def test_compare_policies(capsys):
    rewards = load("compare_policies").main(["--runs", "300", "--sarsop-timeout", "5"])
    assert list(rewards) == ["true-mdp", "obs-mdp", "map-mdp", "pomdp", "qmdp", "noop"]
    assert rewards["obs-mdp"] < rewards["map-mdp"]  # the paper's finding at P_o 0.8


def test_compare_policies_refuses_an_unknown_policy(capsys):
    with pytest.raises(SystemExit) as exit_info:
        load("compare_policies").main(["--policies", "map-mdp,magic"])
    assert exit_info.value.code == 2 and "magic" in capsys.readouterr().err


def test_compare_policies_flies_an_online_planner_on_request(capsys):
    rewards = load("compare_policies").main(["--runs", "20", "--policies", "noop,pomcp"])
    assert list(rewards) == ["noop", "pomcp"] and "pomcp" in capsys.readouterr().out


def test_q_learning_agrees_with_value_iteration():
    assert load("q_learning").main(["--episodes", "800"]) >= 0.95


def test_campaign_on_dask(tmp_path):
    cells = load("campaign_dask").main(["--out", str(tmp_path / "c"), "--runs", "100"])
    assert len(cells) == 6 and all(c["runs"] == 100 for c in cells)


@pytest.fixture(scope="session")
def cma_cache(tmp_path_factory):
    """The LandPract database folder the CMA tests share (built once per session)."""
    return tmp_path_factory.getbasetemp() / "cma_cache"


def test_case_study(tmp_path, cma_cache, monkeypatch, capsys):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    out = tmp_path / "case"
    result = load("case_study").main(["--out", str(out), "--cache-dir", str(cma_cache)])
    assert result["exit_status"] == "landed" and result["safe"] is True
    first = next(a for a in result["actions"] if a != "NoOp")
    assert first == "LandPract"  # the paper's answer to the jam
    assert (out / "flight.json").exists() and "cma_actions.png" in result["figures"]
    text = capsys.readouterr().out
    assert "IMM declared rotor 2" in text and "LandPract" in text and "landed at" in text
