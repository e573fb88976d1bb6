"""Campaigns: spec validation, resume after SIGKILL, same table for any executor, errors kept."""

import os
import signal
import subprocess

import pytest

from child_progress import CLI, start_child
from uascma.campaign import ResultStore, load_spec, parse_spec, run_campaign
from uascma.campaign import runner as runner_module
from uascma.errors import ConfigError, UascmaError

SPEC = """
name = "test"
simulator = "tmat"
policies = ["map-mdp", "noop", "obs-mdp"]
p_obs = [0.9, 0.6]
batteries = ["P"]
runs_per_cell = {runs}
master_seed = 7

[tmat]
steps = 60
runs_per_task = {per_task}
"""


def write_spec(tmp_path, runs=300, per_task=50, name="spec.toml"):
    path = tmp_path / name
    path.write_text(SPEC.format(runs=runs, per_task=per_task))
    return path


def table(folder):
    with ResultStore(folder) as store:
        return [{k: v for k, v in r.items()} for r in store.rows()]


@pytest.mark.parametrize(
    "edit, key, problem",
    [
        ({"wrong": 1}, "wrong", "unknown key"),
        ({"p_obs": [0.9, 1.2]}, "p_obs[1]", "(0.5, 1]"),
        ({"runs_per_cell": 0}, "runs_per_cell", "integer in [1, "),
        ({"policies": ["map-mdp", "greedy"]}, "policies[1]", "must be one of"),
        ({"simulator": "hifi"}, "tmat", "a 'hifi' campaign has no [tmat] table"),
        ({"hifi": {"runs_per_task": 2}}, "hifi", "a 'tmat' campaign has no [hifi] table"),
        ({"simulator": "gazebo"}, "simulator", "must be one of"),
        ({"tmat": {"steps": -1, "runs_per_task": 5}}, "tmat.steps", "got -1"),
        ({"tmat": {"steps": 5}}, "tmat.runs_per_task", "missing"),
        ({"master_seed": "x"}, "master_seed", "integer"),
    ],
)
def test_spec_validation_names_the_key(tmp_path, edit, key, problem):
    import tomllib

    base = tomllib.loads(SPEC.format(runs=10, per_task=5))
    base.update(edit)
    with pytest.raises(ConfigError) as info:
        parse_spec(base, path="s.toml")
    assert f": {key}: " in str(info.value) and problem in str(info.value)


def test_spec_round_trips_through_its_mapping(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    assert parse_spec(spec.to_mapping()).digest == spec.digest


def test_one_worker_two_workers_and_dask_give_the_same_table(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    run_campaign(spec, tmp_path / "one", workers=1)
    run_campaign(spec, tmp_path / "two", workers=2)
    reference = table(tmp_path / "one")
    assert len(reference) == 6 * 300
    assert table(tmp_path / "two") == reference
    run_campaign(spec, tmp_path / "dask", dask_local=2)
    assert table(tmp_path / "dask") == reference


def test_killed_campaign_resumes_without_loss_or_duplicates(tmp_path):
    spec_path = write_spec(tmp_path, runs=3000, per_task=100)
    reference_dir = tmp_path / "reference"
    run_campaign(load_spec(spec_path), reference_dir, workers=1)
    reference = table(reference_dir)

    folder = tmp_path / "killed"
    child = start_child(CLI, ["campaign", "run", str(spec_path), "--out", str(folder),
                              "--workers", "2"],
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                        start_new_session=True)
    try:
        child.wait_for_stored(3)  # some, not all, of the 180 tasks (100 runs each)
    finally:
        os.killpg(child.proc.pid, signal.SIGKILL)
        child.proc.wait()
        child.close()
    partial = len(table(folder))
    assert 0 < partial < len(reference), "the campaign was not killed mid-run"
    run_campaign(load_spec(spec_path), folder, workers=2)
    assert table(folder) == reference


def test_changed_spec_is_refused_unless_forced(tmp_path):
    folder = tmp_path / "c"
    run_campaign(load_spec(write_spec(tmp_path, runs=100)), folder)
    changed = load_spec(write_spec(tmp_path, runs=200, name="changed.toml"))
    with pytest.raises(UascmaError, match="different spec"):
        run_campaign(changed, folder)
    run_campaign(changed, folder, force_new=True)
    assert len(table(folder)) == 6 * 200


def test_a_task_that_raises_is_recorded_and_the_campaign_goes_on(tmp_path, monkeypatch):
    real = runner_module._simulate_tmat

    def flaky(spec, folder, task):
        if task.policy == "noop" and task.first_run == 50:
            raise RuntimeError("simulated crash")
        return real(spec, folder, task)

    monkeypatch.setattr(runner_module, "_simulate_tmat", flaky)
    folder = tmp_path / "c"
    run_campaign(load_spec(write_spec(tmp_path)), folder)
    rows = table(folder)
    errors = [r for r in rows if r["status"] == "error"]
    assert len(errors) == 2 * 50  # one task per P_o
    assert all("simulated crash" in r["error"] for r in errors)
    assert len(rows) == 6 * 300


def test_cli_run_and_status(tmp_path, capsys, cli_error):
    import json

    from uascma.cli import main

    spec = write_spec(tmp_path, runs=100)
    assert main(["campaign", "run", str(spec), "--out", str(tmp_path / "c")]) == 0
    capsys.readouterr()
    assert main(["campaign", "status", str(tmp_path / "c"), "--json"]) == 0
    status = json.loads(capsys.readouterr().out)
    assert status["runs"] == status["of"] == 600 and len(status["cells"]) == 6
    cli_error(["campaign", "status", str(tmp_path)], "not a campaign folder")
    cli_error(["campaign", "run", str(tmp_path / "absent.toml"), "--out", str(tmp_path)],
              "config file not found")
    cli_error(["campaign", "run", str(spec), "--out", str(tmp_path / "d"), "--workers", "0"],
              "--workers")


def test_report_embeds_every_figure(tmp_path):
    import base64
    import re

    from uascma.report.campaign import make_report

    folder = tmp_path / "c"
    run_campaign(load_spec(write_spec(tmp_path, runs=100)), folder)
    page = make_report(folder).read_text()
    images = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", page)
    # one battery: completion-vs-safety and reward figures, and rates at P_o 0.6
    assert len(images) == 3
    assert all(base64.b64decode(i)[:8] == b"\x89PNG\r\n\x1a\n" for i in images)
    assert page.count("<tr>") == 1 + 6  # header + one row per cell
    summary = (folder / "report" / "summary.md").read_text()
    assert "| P | map-mdp | 0.9 | 100 | 0 |" in summary


def test_compare_puts_two_campaigns_side_by_side(tmp_path, capsys, cli_error):
    import json

    from uascma.cli import main

    run_campaign(load_spec(write_spec(tmp_path, runs=100)), tmp_path / "a")
    changed = write_spec(tmp_path, runs=100, name="b.toml")
    changed.write_text(changed.read_text().replace("master_seed = 7", "master_seed = 8"))
    run_campaign(load_spec(changed), tmp_path / "b")
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["gaps"]["cells"] == 6 and len(doc["cells"]) == 6
    with ResultStore(tmp_path / "a") as a, ResultStore(tmp_path / "b") as b:
        ra = {(r["cell"], r["run"]): r for r in a.rows()}
        rb = {(r["cell"], r["run"]): r for r in b.rows()}
    cell = doc["cells"][0]
    key = f"{cell['policy']}|{cell['p_obs']:g}|{cell['battery']}"
    for side, runs in (("a", ra), ("b", rb)):
        done = [r["completed_original"] for (c, _), r in runs.items() if c == key]
        assert cell[f"{side}_completion"] == pytest.approx(sum(done) / len(done))
    assert cell["completion_gap"] == pytest.approx(cell["b_completion"] - cell["a_completion"])
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--labels", "x,y",
                 "--out", str(tmp_path / "t.md")]) == 0
    assert "completion, x" in (tmp_path / "t.md").read_text()
    capsys.readouterr()
    cli_error(["compare", str(tmp_path / "a"), str(tmp_path / "nowhere")], "not a campaign folder")
    cli_error(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--labels", "x"],
              "expected two names")
