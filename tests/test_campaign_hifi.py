"""High-fidelity campaigns: the [hifi] spec, scenario draws, same table for any executor, the
abstract transitions stored with each flight, a flight that raises recorded."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from uascma.campaign import ResultStore, load_spec, parse_spec, run_campaign
from uascma.campaign import runner as runner_module
from uascma.cma.scenarios import ScenarioDistribution, draw_scenario
from uascma.errors import ConfigError
from uascma.hifi.diagnosis.faults import load_fault_config
from uascma.model.states import ACTION_INDEX, STATE_INDEX, STATE_NAMES
from uascma.streams import named

SPEC = """
name = "hifi-test"
simulator = "hifi"
policies = ["true-mdp", "obs-mdp", "noop", "constrained-mdp"]
p_obs = [0.9]
batteries = ["M"]
runs_per_cell = 2
master_seed = 11

[hifi]
wind_speed_m_s = [2.0, 8.0]
wind_from_deg = [0.0, 360.0]
medium_fades = ["capacity", "power"]
runs_per_task = 1
"""


@pytest.fixture
def spec_path(tmp_path, uascma_cache, monkeypatch):
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(uascma_cache))
    path = tmp_path / "hifi.toml"
    path.write_text(SPEC)
    return path


def table(folder):
    with ResultStore(folder) as store:
        return store.rows(), store.transitions()


@pytest.mark.parametrize(
    "edit, key, problem",
    [
        ({"wind_speed_m_s": [8.0, 2.0]}, "hifi.wind_speed_m_s", "min > max"),
        ({"wind_speed_m_s": [2.0]}, "hifi.wind_speed_m_s", "a list of 2 items"),
        ({"wind_from_deg": [0, 400]}, "hifi.wind_from_deg[1]", "in [0, 360], got 400"),
        ({"spall_probability": 1.5}, "hifi.spall_probability", "in [0, 1], got 1.5"),
        ({"spall_probability": float("nan")}, "hifi.spall_probability", "got nan"),
        ({"medium_fades": ["both"]}, "hifi.medium_fades[0]", "must be one of"),
        ({"runs_per_task": 0}, "hifi.runs_per_task", "integer in [1, "),
        ({"config": 3}, "hifi.config", "a string"),
        ({"wind": 3}, "hifi.wind", "unknown key"),
        ({"plans": "some"}, "hifi.plans", "must be 'all' or a list"),
        ({"plans": []}, "hifi.plans", "must be 'all' or a list"),
        ({"plans": ["a", "a"]}, "hifi.plans[1]", "lists 'a' twice"),
        ({"plans": [3]}, "hifi.plans[0]", "a non-empty string"),
        ({"low_voltage_probability": 1.5}, "hifi.low_voltage_probability", "in [0, 1], got 1.5"),
        ({"profile": "bogus"}, "hifi.profile", "one of 'uascma', 'paper'"),
        ({"profile": ""}, "hifi.profile", "one of 'uascma', 'paper'"),
    ],
)
def test_hifi_spec_validation_names_the_key(edit, key, problem):
    data = tomllib.loads(SPEC)
    data["hifi"].update(edit)
    with pytest.raises(ConfigError) as info:
        parse_spec(data, path="s.toml")
    assert f": {key}: " in str(info.value) and problem in str(info.value)


def test_hifi_spec_round_trips_and_the_paper_campaign_loads():
    from pathlib import Path

    spec = parse_spec(tomllib.loads(SPEC))
    assert parse_spec(spec.to_mapping()).digest == spec.digest
    paper = load_spec(Path(__file__).resolve().parents[1] / "configs" / "paper-hifi.toml")
    # the paper's campaign: 35 runs x 5 policies x P_o {1.0, 0.9, 0.8, 0.6} x G, M, P
    assert paper.runs_per_cell == 35 and len(paper.policies) == 5
    assert paper.p_obs == (1.0, 0.9, 0.8, 0.6) and paper.batteries == ("G", "M", "P")
    assert paper.hifi.spall_probability == 0.5
    assert paper.hifi.profile == "paper"  # the paper's GNC/diagnosis (docs/faults.md)
    assert len(runner_module.campaign_tasks(paper)) * paper.task_size == 2100


def test_the_plan_and_event_keys_round_trip_and_leave_other_specs_digests_alone():
    data = tomllib.loads(SPEC)
    plain = parse_spec(data)
    data["hifi"].update(plans=["union-square-kips-bay"], low_voltage_probability=0.2)
    spec = parse_spec(data)
    assert spec.hifi.plans == ("union-square-kips-bay",)
    assert spec.hifi.low_voltage_probability == 0.2
    assert parse_spec(spec.to_mapping()).digest == spec.digest != plain.digest
    data["hifi"]["plans"] = "all"
    assert parse_spec(parse_spec(data).to_mapping()).hifi.plans == "all"
    # a spec without the keys digests as it did before they existed
    assert "plans" not in plain.as_dict()["hifi"]
    assert "low_voltage_probability" not in plain.as_dict()["hifi"]
    paper = load_spec(Path(__file__).resolve().parents[1] / "configs" / "paper-hifi.toml")
    assert paper.hifi.plans == "all" and paper.hifi.low_voltage_probability == 0.15


def test_a_bad_plan_name_is_one_error_naming_it(spec_path, tmp_path, cli_error):
    spec_path.write_text(SPEC.replace("runs_per_task = 1", 'runs_per_task = 1\n'
                                      'plans = ["chelsea-midtown-east", "nowhere"]'))
    out = tmp_path / "out"
    line = cli_error(["campaign", "run", str(spec_path), "--out", str(out), "--workers", "1"],
                     "hifi.plans: unknown flight plan 'nowhere'")
    assert "chelsea-midtown-east" in line  # the plans there are
    assert not out.exists() or not any(out.iterdir())
def test_the_hifi_profile_key_is_in_the_spec_its_digest_and_the_flights(spec_path, tmp_path):
    """``[hifi] profile``: parsed, round-tripped, part of the digest (absent, the digest is the
    one specs without the key always had), and applied to the configs every flight of the
    campaign is built from."""
    from uascma.cma.scenarios import CampaignFlights, check_campaign_configs

    plain = parse_spec(tomllib.loads(SPEC))
    assert plain.hifi.profile is None and "profile" not in plain.as_dict()["hifi"]
    assert "profile" not in plain.to_mapping()["hifi"]
    digests = {}
    for name in ("paper", "uascma"):
        data = tomllib.loads(SPEC)
        data["hifi"]["profile"] = name
        spec = parse_spec(data)
        assert spec.hifi.profile == name and spec.to_mapping()["hifi"]["profile"] == name
        assert parse_spec(spec.to_mapping()) == spec
        digests[name] = spec.digest
    assert len({plain.digest, *digests.values()}) == 3
    path = tmp_path / "paper.toml"
    path.write_text(SPEC + 'profile = "paper"\n')  # [hifi] is the last table
    spec = load_spec(path)
    assert spec.digest == digests["paper"]
    check_campaign_configs(spec.hifi)
    flights = CampaignFlights.load(spec.hifi)
    assert flights.config.gains.rotor_speed_feedback is False
    assert flights.fault_config.imm.rate_hz == 10.0 and flights.config.profile == "paper"
    own = CampaignFlights.load(plain.hifi)
    assert own.config.gains.rotor_speed_feedback is True and own.fault_config.imm.rate_hz == 20.0


@pytest.mark.slow
def test_the_store_records_the_profile(spec_path, tmp_path):
    """A campaign with ``[hifi] profile`` stores it in its metadata's spec and digest."""
    path = tmp_path / "paper.toml"
    path.write_text(SPEC + 'profile = "paper"\n')
    small = parse_spec({**tomllib.loads(path.read_text()), "policies": ["noop"],
                        "runs_per_cell": 1}, path=str(path))
    run_campaign(small, tmp_path / "store", workers=1)
    with ResultStore(tmp_path / "store") as store:
        meta = store.meta()
    assert meta["spec"]["hifi"]["profile"] == "paper" and meta["spec_digest"] == small.digest


def test_scenario_draws_follow_their_distributions():
    dist = ScenarioDistribution(wind_speed_m_s=(3.0, 6.0), spall_probability=0.5,
                                spall_onset_fraction=(0.2, 0.4))
    fc = load_fault_config()
    draws = [draw_scenario(dist, "M", named(5, i), plan_duration_s=300.0, n_rotors=6,
                           fault_config=fc) for i in range(4000)]
    speeds = np.array([d.wind_speed_m_s for d in draws])
    assert speeds.min() >= 3.0 and speeds.max() <= 6.0
    assert abs(speeds.mean() - 4.5) < 4 * (3.0 / np.sqrt(12)) / np.sqrt(len(draws))
    spalls = [d for d in draws if d.spall_rotor is not None]
    # P(spall) = 0.5: binomial 4-sigma band
    assert abs(len(spalls) / len(draws) - 0.5) < 4 * np.sqrt(0.25 / len(draws))
    assert all(60.0 <= d.spall_time_s <= 120.0 for d in spalls)
    assert {d.spall_rotor for d in spalls} == set(range(1, 7))
    assert all(d.spall_time_s is None for d in draws if d.spall_rotor is None)
    assert {d.battery_fade for d in draws} == {"capacity", "power"}


def test_a_runs_scenario_is_the_same_for_every_battery_except_its_fade():
    dist = ScenarioDistribution()
    by_battery = {b: draw_scenario(dist, b, named(3), plan_duration_s=337.0,
                                   n_rotors=6, fault_config=load_fault_config())
                  for b in "GMP"}
    assert by_battery["G"].battery_fade == "none" and by_battery["P"].battery_fade == "both"
    strip = [{k: v for k, v in s.as_dict().items() if k != "battery_fade"}
             for s in by_battery.values()]
    assert strip[0] == strip[1] == strip[2]


def test_one_worker_two_workers_and_dask_fly_the_same_table(spec_path, tmp_path):
    spec = load_spec(spec_path)
    run_campaign(spec, tmp_path / "one", workers=1)
    reference = table(tmp_path / "one")
    rows, _ = reference
    assert len(rows) == 4 * 2 and all(r["status"] == "ok" for r in rows), rows
    run_campaign(spec, tmp_path / "two", workers=2)
    assert table(tmp_path / "two") == reference
    run_campaign(spec, tmp_path / "dask", dask_local=2)
    assert table(tmp_path / "dask") == reference


def test_every_flight_stores_its_abstract_path(spec_path, tmp_path):
    """The stored transitions of a flight are one path: one transition per decision, from the
    initial state, ending in the state its outcome flags say; the wind is the run's, not the
    policy's, and the reward is the model's reward along the path."""
    from uascma.model.config import load_model_config
    from uascma.model.pomdp import build_cma_pomdp

    spec = load_spec(spec_path)
    run_campaign(spec, tmp_path / "c", workers=1)
    rows, counts = table(tmp_path / "c")
    pomdp = build_cma_pomdp(load_model_config(), p_obs=0.9, battery="M")
    start = STATE_INDEX[STATE_NAMES[int(np.argmax(pomdp.initial_belief))]]
    for r in rows:
        mine = [(s, a, s2, n) for cell, run, s, a, s2, n in counts
                if (cell, run) == (r["cell"], r["run"])]
        assert sum(n for *_, n in mine) == r["steps"]
        out_deg: dict[int, int] = {}
        in_deg: dict[int, int] = {}
        for s, _, s2, n in mine:
            out_deg[s] = out_deg.get(s, 0) + n
            in_deg[s2] = in_deg.get(s2, 0) + n
        # a path: every state is left as often as entered, but the start (left once more) and
        # the end (entered once more)
        ends = {s for s in in_deg if in_deg[s] - out_deg.get(s, 0) == 1}
        assert all(out_deg[s] - in_deg.get(s, 0) == (s == start) for s in out_deg
                   if s not in ends)
        (end,) = ends
        expected = {"completed": "C", "landed": "C", "terminated": "T"}.get(
            r["extra"]["exit_status"], "FL")
        assert STATE_NAMES[end] == expected
        assert r["completed_original"] == (r["extra"]["exit_status"] == "completed")
        reward = sum(n * pomdp.rewards[s, a] for s, a, _, n in mine) + pomdp.rewards[end, 0]
        assert r["reward"] == pytest.approx(reward)
        if r["extra"]["action_counts"].get("NoOp") == r["steps"]:
            assert all(a == ACTION_INDEX["NoOp"] for _, a, _, _ in mine)
    by_run = {}
    for r in rows:
        by_run.setdefault(r["run"], []).append(r["extra"]["scenario"])
    assert all(s == v[0] for v in by_run.values() for s in v)  # common random numbers
    with ResultStore(tmp_path / "c") as store:
        n = store.transition_counts(len(STATE_NAMES), 4, policy="noop")
        assert n.sum() == sum(r["steps"] for r in rows if r["policy"] == "noop")
        assert n[[a for a in range(4) if a != ACTION_INDEX["NoOp"]]].sum() == 0


def test_a_flight_that_raises_is_recorded_and_the_others_fly(spec_path, tmp_path, monkeypatch):
    import uascma.cma.scenarios as mc

    real = mc.fly_scenario

    def flaky(policy, pomdp, scenario, **kw):
        if policy.name == "obs-mdp":
            raise RuntimeError("simulated crash in flight")
        return real(policy, pomdp, scenario, **kw)

    monkeypatch.setattr(mc, "fly_scenario", flaky)
    run_campaign(load_spec(spec_path), tmp_path / "c", workers=1)
    rows, counts = table(tmp_path / "c")
    errors = [r for r in rows if r["status"] == "error"]
    assert {r["policy"] for r in errors} == {"obs-mdp"} and len(errors) == 2
    assert all("simulated crash in flight" in r["error"] for r in errors)
    assert all(r["extra"]["scenario"]["seed"] >= 0 for r in errors)
    assert {r["policy"] for r in rows if r["status"] == "ok"} == {"true-mdp", "noop",
                                                                    "constrained-mdp"}
    assert {c for c, *_ in counts} == {"true-mdp|0.9|M", "noop|0.9|M", "constrained-mdp|0.9|M"}


def test_killed_hifi_campaign_resumes_with_every_flight_and_transition_once(
        spec_path, tmp_path, uascma_cache):
    """SIGKILL to the whole process group mid-campaign, then resume: the runs and the stored
    transitions are exactly those of an uninterrupted campaign."""
    import os
    import signal
    import subprocess

    from child_progress import CLI, start_child

    spec = tomllib.loads(SPEC)
    spec_path.write_text(SPEC.replace(f"policies = {json.dumps(spec['policies'])}",
                                      'policies = ["true-mdp", "noop"]')
                         .replace("runs_per_cell = 2", "runs_per_cell = 4"))
    run_campaign(load_spec(spec_path), tmp_path / "reference", workers=1)
    reference = table(tmp_path / "reference")
    folder = tmp_path / "killed"
    env = dict(os.environ, UASCMA_CACHE_DIR=str(uascma_cache))
    child = start_child(CLI, ["campaign", "run", str(spec_path), "--out", str(folder),
                              "--workers", "2"],
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                        start_new_session=True, env=env)
    try:
        child.wait_for_stored(2)  # some, not all, of the 8 flights (one a task) stored
    finally:
        os.killpg(child.proc.pid, signal.SIGKILL)
        child.proc.wait()
        child.close()
    partial = table(folder)
    assert 0 < len(partial[0]) < len(reference[0]), "the campaign was not killed mid-run"
    run_campaign(load_spec(spec_path), folder, workers=2)
    assert table(folder) == reference
