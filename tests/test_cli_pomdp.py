"""`uascma export pomdp` and `uascma solve pomdp`."""

import json
from pathlib import Path

import numpy as np
import pytest

from uascma.cli import main
from uascma.model.pomdp import build_cma_pomdp
from uascma.pomdp.cassandra import read_pomdp


def test_export_pomdp_round_trips(capsys, tmp_path):
    path = tmp_path / "cma.pomdp"
    assert main(["export", "pomdp", "--p-obs", "0.7", "--battery", "M", "--out", str(path)]) == 0
    back = read_pomdp(path)
    built = build_cma_pomdp(p_obs=0.7, battery="M")
    assert np.array_equal(back.dense_transitions(), built.dense_transitions())
    assert np.array_equal(back.dense_observations(), built.dense_observations())
    assert np.array_equal(back.rewards, built.rewards)
    assert np.array_equal(back.initial_belief, built.initial_belief)
    assert back.discount == built.discount
    assert back.states[0] == "N_NF_MM0_G_RM0" and back.states[-4:] == (
        "Complete", "Terminated", "Failure", "End")


def test_solve_cma_pomdp_json(capsys, tmp_path):
    out = tmp_path / "policy.npz"
    code = main(["solve", "pomdp", "--p-obs", "1.0", "--battery", "P", "--json", "--quiet",
                 "--out", str(out)])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) >= {"lower", "upper", "gap", "time_s", "alpha_vectors", "beliefs",
                         "stopped_by"}
    assert data["stopped_by"] == "precision" and data["gap"] <= 1e-3
    assert data["lower"] <= data["upper"] and out.exists()


def test_solve_with_a_cpu_time_limit(capsys):
    code = main(["solve", "pomdp", "--p-obs", "0.6", "--battery", "P", "--json", "--quiet",
                 "--precision", "1e-9", "--timeout", "0.5", "--timeout-clock", "cpu"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["stopped_by"] == "timeout" and data["lower"] <= data["upper"]


def test_solve_file(capsys):
    tiger = Path(__file__).resolve().parents[1] / "examples" / "tiger.pomdp"  # the README's file
    assert main(["solve", "pomdp", str(tiger), "--json", "--quiet"]) == 0
    data = json.loads(capsys.readouterr().out)
    # APPL pomdpsol: 19.3711 / 19.3721 (measured on this machine)
    assert data["lower"] <= 19.3721 + 1e-9 and data["upper"] >= 19.3711 - 1e-9
    assert main(["solve", "pomdp", str(tiger), "--solver", "qmdp", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["upper"] >= data["upper"] - 1e-9
    # Tiger's optimal value at b0, 19.3714 (exact value iteration: [19.371353, 19.371451]), lies
    # within SARSOP's bounds and under FIB's upper bound, itself under QMDP's
    assert data["lower"] <= 19.371451 and data["upper"] >= 19.371353
    assert main(["solve", "pomdp", str(tiger), "--solver", "fib", "--json"]) == 0
    fib = json.loads(capsys.readouterr().out)
    assert fib["lower"] <= 19.371353 and 19.371451 <= fib["upper"] <= 10.0 / 0.05 - 11.0


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["solve", "pomdp"], "either FILE.pomdp or --p-obs"),
        (["solve", "pomdp", "x.pomdp", "--p-obs", "0.9"], "either FILE.pomdp or --p-obs"),
        (["solve", "pomdp", "--p-obs", "0.4"], "(0.5, 1]"),
        (["solve", "pomdp", "--p-obs", "0.9", "--precision", "0"], "--precision"),
        (["solve", "pomdp", "--p-obs", "0.9", "--timeout", "-1"], "--timeout"),
        (["solve", "pomdp", "--p-obs", "0.9", "--solver", "pbvi"], "invalid choice"),
        (["solve", "pomdp", "--p-obs", "0.9", "--timeout-clock", "tsc"], "invalid choice"),
        (["solve", "pomdp", "--p-obs", "0.9", "--solver", "qmdp", "--timeout-clock", "cpu"],
         "only --solver sarsop takes it"),
        (["solve", "pomdp", "/nonexistent.pomdp"], "nonexistent"),
        (["export", "pomdp", "--out", "x.pomdp"], "--p-obs"),
        (["export", "pomdp", "--p-obs", "1.5", "--out", "x.pomdp"], "(0.5, 1]"),
    ],
)
def test_bad_arguments(cli_error, args, fragment):
    cli_error(args, fragment)
