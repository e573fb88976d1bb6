"""docs/cma/termination_trace.py (docs/terminations.md) traces a short flight with its columns,
and its model tables agree with the solved MDP and the observation model."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "cma" / "termination_trace.py"


def load():
    spec = importlib.util.spec_from_file_location("termination_trace", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["termination_trace"] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def cma_cache(tmp_path_factory):
    """The LandPract database folder the CMA tests share (built once per session)."""
    return tmp_path_factory.getbasetemp() / "cma_cache"


def test_trace_of_the_documented_obs_mdp_flight(cma_cache, capsys):
    tt = load()
    out = tt.main(["fly", "--policy", "obs-mdp", "--p-obs", "0.6", "--battery", "G",
                   "--seed", "5", "--cache-dir", str(cma_cache)])
    text = capsys.readouterr().out
    assert "| " + " | ".join(tt.COLUMNS) + " |" in text
    assert out["exit_status"] == "terminated" and out["map_mismatches"] == 0
    esc = [r for r in out["rows"] if r["executed"] != "NoOp"]
    assert [r["executed"] for r in esc] == ["LandPract", "LandASAP", "Terminate"]
    assert [r["FS"] for r in esc] == ["N", "ELPract", "ELASAP"]
    last = esc[-1]
    # the Obs MDP acts on the state rebuilt from the observation, not on the true state
    assert last["acted_state"] == "ELASAP|SF|MM0|G|RM0" != last["true state"]
    assert out["trigger_visited"] is False
    # the values printed are the solved MDP's Q-values of that state, available actions only
    mdp = tt.solved_mdp()
    q = mdp.q_values[tt.STATE_INDEX[last["acted_state"]]]
    assert last["available"] == "NoOp/Terminate"
    assert last["values"] == (f"NoOp {q[tt.ACTION_INDEX['NoOp']]:.4f}, "
                              f"Terminate {q[tt.ACTION_INDEX['Terminate']]:.4f}")
    # every decision is a row; the misreadings counted are those of the logged observations
    assert len(out["rows"]) == out["decisions"] and 0 < out["motor_wrong"] < out["decisions"]


def test_states_table_matches_the_mdp_and_the_observation_model(capsys):
    tt = load()
    out = tt.main(["states", "--p-obs", "0.6"])
    mdp = tt.solved_mdp()
    expected = [s for i, s in enumerate(tt.STATE_NAMES[:-4])
                if tt.ACTIONS[mdp.actions[i]] == "Terminate"]
    assert out["terminate_states"] == expected and "ELASAP|SF|MM0|G|RM0" in expected
    odds = out["obs_mdp_odds"]
    # in ELASAP with a good battery the Obs MDP terminates when both readings are wrong at once
    assert odds[("ELASAP", "G")][tt.ACTION_INDEX["Terminate"]] == pytest.approx(0.4 * 0.4)
    # with a poor battery a wrong RM reading alone is enough
    assert odds[("ELASAP", "P")][tt.ACTION_INDEX["Terminate"]] == pytest.approx(0.4)
    assert all(np.isclose(p.sum(), 1.0) for p in odds.values())
    assert "| state | Terminate |" in capsys.readouterr().out


def test_no_jam_terminate_states_of_the_configs_and_the_robustness_sample(tmp_path, capsys):
    tt = load()
    packaged = Path(__file__).resolve().parents[1] / "configs" / "robustness.toml"
    small = tmp_path / "ranges.toml"  # the packaged ranges, a smaller Saltelli design
    small.write_text(packaged.read_text().replace("sobol_base_samples = 8",
                                                  "sobol_base_samples = 1"))
    out = tt.main(["no-jam", "--config", "paper", "--ranges", str(small)])
    mdp = tt.solved_mdp()
    # the paper's: the Terminate states of `states` outside nominal flight and without a jam
    expected = [s for i, s in enumerate(tt.STATE_NAMES[:-4])
                if tt.ACTIONS[mdp.actions[i]] == "Terminate"
                and s.split("|")[0] != "N" and s.split("|")[1] != "JF"]
    found = out["configs"]["paper"]
    assert [s for s, _ in found] == expected and "ELASAP|SF|MM0|G|RM0" in expected
    for s, gap in found:  # the gap is Terminate's Q-value over the best other available action
        q = mdp.q_values[tt.STATE_INDEX[s]]
        others = [q[tt.ACTION_INDEX[a]] for a in tt.AVAILABLE_ACTIONS[s.split("|")[0]]
                  if a != "Terminate"]
        assert gap == pytest.approx(q[tt.ACTION_INDEX["Terminate"]] - max(others)) and gap > 0
    from uascma.analysis.robustness import load_robustness_spec

    spec = load_robustness_spec(small)
    assert out["models"] == spec.models == len(out["per_model"])
    assert out["elasap_models"] == sum(any(s.startswith("ELASAP|") for s, _ in m)
                                       for m in out["per_model"])
    assert "models with a no-jam ELASAP state choosing Terminate" in capsys.readouterr().out
