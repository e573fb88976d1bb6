"""The observation accuracy P_o has one valid range, (0.5, 1] (uascma.validate.P_OBS_RANGE), and
every place that takes it refuses the same values with the same words: the library's checks
(the POMDP builder, the transition-matrix cell, the flight with faults), the command line, and
the campaign-spec and fault-config schemas."""

from __future__ import annotations

import math
import tomllib

import pytest

from uascma.cli import main
from uascma.errors import ConfigError, UascmaError
from uascma.validate import (
    P_OBS_HIGH,
    P_OBS_LOW,
    P_OBS_RANGE,
    check_p_obs,
    p_obs_message,
    p_obs_valid,
)

#: the words every refusal outside the schemas shares
PHRASE = f"is outside {P_OBS_RANGE}, the range of the observation accuracy P_o"

JUST_ABOVE_LOW = math.nextafter(P_OBS_LOW, 1.0)
JUST_ABOVE_HIGH = math.nextafter(P_OBS_HIGH, 2.0)
VALID = [JUST_ABOVE_LOW, 0.6, 0.9, P_OBS_HIGH, 1]
INVALID = [P_OBS_LOW, 0.4, 0.0, -1.0, JUST_ABOVE_HIGH, 1.5, math.nan, math.inf, True]


def test_the_range_is_open_at_one_half_and_closed_at_one():
    assert (P_OBS_LOW, P_OBS_HIGH, P_OBS_RANGE) == (0.5, 1.0, "(0.5, 1]")
    assert p_obs_message("P_o = 0.5").startswith(f"P_o = 0.5 {PHRASE}")


@pytest.mark.parametrize("p", VALID)
def test_valid_accuracies_are_taken(p):
    assert p_obs_valid(p) and check_p_obs(p) == float(p)


@pytest.mark.parametrize("p", INVALID)
def test_invalid_accuracies_are_refused_with_the_one_message(p):
    assert not p_obs_valid(p)
    with pytest.raises(UascmaError, match=PHRASE.replace("(", r"\(").replace("]", r"\]")):
        check_p_obs(p)
    with pytest.raises(ValueError, match=r"^p_obs = "):  # the Gymnasium envs' error type
        check_p_obs(p, "p_obs =", error=ValueError)


def test_the_pomdp_builder_checks_the_range():
    from uascma.model.pomdp import build_cma_pomdp, observation_matrix

    assert observation_matrix(JUST_ABOVE_LOW).shape == (112, 18)
    for bad in (P_OBS_LOW, JUST_ABOVE_HIGH):
        with pytest.raises(UascmaError, match="the range of the observation accuracy"):
            observation_matrix(bad)
        with pytest.raises(UascmaError, match="the range of the observation accuracy"):
            build_cma_pomdp(p_obs=bad)


def test_the_transition_matrix_cell_checks_the_range():
    from uascma.tmat.cell import validate_cell_arguments

    validate_cell_arguments("noop", JUST_ABOVE_LOW, "G", 10, 10)
    with pytest.raises(UascmaError, match="the range of the observation accuracy"):
        validate_cell_arguments("noop", P_OBS_LOW, "G", 10, 10)


def test_a_flight_with_faults_checks_the_range():
    from uascma.hifi.fault_flights import prepare_fault_flight

    with pytest.raises(UascmaError, match=r"^--p-obs 0\.5 is outside"):
        prepare_fault_flight(p_obs=0.5)


@pytest.mark.parametrize("argv", [
    ["tmat", "run", "--policy", "noop", "--p-obs", "0.5"],
    ["tmat", "run", "--policy", "noop", "--p-obs", "1.0000001"],
    ["tmat", "sweep", "--out", "x", "--p-obs", "0.9,0.5"],
    ["solve", "pomdp", "--p-obs", "0.5"],
    ["export", "pomdp", "--p-obs", "0.5", "--out", "x.pomdp"],
    ["verify", "--policy", "obs-mdp", "--p-obs", "0.5"],
    ["fly", "--policy", "noop", "--p-obs", "0.5"],
    ["fly", "--p-obs", "0.5"],
])
def test_the_command_line_refuses_one_half_in_one_line(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and PHRASE in err[0], err
    assert not any(tmp_path.iterdir())  # nothing written


SPEC = """
name = "range"
simulator = "tmat"
policies = ["noop"]
p_obs = [0.9]
batteries = ["G"]
runs_per_cell = 10
master_seed = 1

[tmat]
steps = 10
runs_per_task = 10
"""


@pytest.mark.parametrize(("p", "ok"), [(JUST_ABOVE_LOW, True), (1.0, True), (0.5, False),
                                       (JUST_ABOVE_HIGH, False)])
def test_a_campaign_spec_takes_the_same_range(p, ok):
    from uascma.campaign.spec import parse_spec

    doc = tomllib.loads(SPEC)
    doc["p_obs"] = [p]
    if ok:
        assert parse_spec(doc, path="s.toml").p_obs == (p,)
    else:
        with pytest.raises(ConfigError, match=r"p_obs\[0\]: .*in \(0\.5, 1\]"):
            parse_spec(doc, path="s.toml")


@pytest.mark.parametrize(("value", "ok"), [("0.5000001", True), ("1.0", True), ("0.5", False),
                                           ("0.0", False)])
def test_a_fault_config_takes_the_same_range(tmp_path, value, ok):
    from uascma.hifi.diagnosis.faults import default_fault_config_path, load_fault_config

    text = default_fault_config_path().read_text()
    assert "p_obs = 1.0" in text
    path = tmp_path / "faults.toml"
    path.write_text(text.replace("p_obs = 1.0", f"p_obs = {value}", 1))
    if ok:
        assert load_fault_config(path).p_obs == float(value)
    else:
        with pytest.raises(ConfigError, match=r"in \(0\.5, 1\]") as info:
            load_fault_config(path)
        assert info.value.key == "abstraction.p_obs"
