"""`uascma tmat run` and `uascma tmat sweep`: JSON, the sweep as a resumable campaign, figures,
exit codes."""

import json

import pytest

from uascma.campaign import ResultStore
from uascma.campaign.tmat_sweep import read_table
from uascma.cli import main


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(tmp_path / "cache"))


def test_tmat_run_json(capsys):
    code = main(["tmat", "run", "--policy", "map-mdp", "--p-obs", "0.8", "--battery", "P",
                 "--runs", "500", "--steps", "50", "--seed", "3", "--json"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert {"policy", "p_obs", "battery", "runs", "steps", "completion_rate", "completion_ci",
            "safe_rate", "safe_ci", "no_failure_rate", "no_failure_ci", "mean_reward",
            "reward_sem", "p_minmax", "elapsed_s"} <= set(data)
    assert data["runs"] == 500 and data["policy"] == "map-mdp" and data["battery"] == "P"
    lo, hi = data["completion_ci"]
    assert lo <= data["completion_rate"] <= hi
    assert set(data["p_minmax"]) == {"mean", "std", "min"}
    # same seed, same numbers
    main(["tmat", "run", "--policy", "map-mdp", "--p-obs", "0.8", "--battery", "P",
          "--runs", "500", "--steps", "50", "--seed", "3", "--json"])
    again = json.loads(capsys.readouterr().out)
    assert again["mean_reward"] == data["mean_reward"]


def test_tmat_run_pomdp_uses_the_cache(capsys, tmp_path):
    args = ["tmat", "run", "--policy", "pomdp", "--p-obs", "0.9", "--battery", "G", "--runs",
            "200", "--steps", "30", "--json", "--sarsop-precision", "0.01", "--sarsop-timeout",
            "20"]
    assert main(args) == 0
    first = json.loads(capsys.readouterr().out)
    cached = list((tmp_path / "cache" / "policies").glob("sarsop-*.npz"))
    assert len(cached) == 1
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["mean_reward"] == first["mean_reward"]


def test_tmat_sweep_writes_table_figures_and_resumes(capsys, cli_error, tmp_path):
    out = tmp_path / "sweep"
    args = ["tmat", "sweep", "--out", str(out), "--runs", "300", "--steps", "40",
            "--policies", "map-mdp,noop,obs-mdp", "--p-obs", "0.9,0.6", "--battery", "P"]
    assert main(args) == 0
    assert "P_MinMax" in capsys.readouterr().out
    rows = read_table(out / "results.csv")
    assert len(rows) == 6 and {r["policy"] for r in rows} == {"map-mdp", "noop", "obs-mdp"}
    for name in ("completion_vs_safety_P.png", "reward_vs_pobs_P.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    # a cell's numbers are those of `tmat run` on the cell with the same seed
    assert main(["tmat", "run", "--policy", "map-mdp", "--p-obs", "0.6", "--battery", "P",
                 "--runs", "300", "--steps", "40", "--json"]) == 0
    single = json.loads(capsys.readouterr().out)
    (row,) = [r for r in rows if r["policy"] == "map-mdp" and r["p_obs"] == 0.6]
    for key in ("completion_rate", "safe_rate", "no_failure_rate", "mean_reward", "reward_sem",
                "mean_steps", "emergency_landing_rate", "termination_rate", "failure_rate"):
        assert row[key] == single[key], key
    assert row["p_minmax_std"] == single["p_minmax"]["std"]
    # the folder is a campaign store: a rerun resumes it (nothing left to run)
    with ResultStore(out) as store:
        assert len(store.rows()) == 6 * 300
    assert main(args) == 0
    assert read_table(out / "results.csv") == rows
    # a changed setting is refused (the stored runs kept) unless --force-new
    capsys.readouterr()
    cli_error([*args[:5], "400", *args[6:]], "--force-new")
    assert read_table(out / "results.csv") == rows
    assert main([*args[:5], "400", *args[6:], "--force-new"]) == 0
    assert read_table(out / "results.csv")[0]["runs"] == 400


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["tmat", "run", "--policy", "greedy", "--p-obs", "0.9"], "unknown policy"),
        (["tmat", "run", "--policy", "noop", "--p-obs", "0.5"], "(0.5, 1]"),
        (["tmat", "run", "--policy", "noop", "--p-obs", "1.1"], "(0.5, 1]"),
        (["tmat", "run", "--policy", "noop", "--p-obs", "0.9", "--runs", "0"], "--runs: 0"),
        (["tmat", "run", "--policy", "noop", "--p-obs", "0.9", "--steps", "-3"], "--steps: -3"),
        (["tmat", "run", "--policy", "noop", "--p-obs", "0.9", "--battery", "X"], "battery"),
        (["tmat", "run", "--policy", "noop", "--p-obs", "abc"], "is not a number"),
        (["tmat", "sweep", "--out", "x", "--policies", "noop,foo"], "unknown policy"),
        (["tmat", "sweep", "--out", "x", "--p-obs", "0.9,0.3"], "(0.5, 1]"),
    ],
)
def test_bad_arguments_exit_2(cli_error, args, fragment):
    cli_error(args, fragment)
