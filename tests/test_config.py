"""The model config: the paper's numbers load, bad configs fail with one message naming the key."""

import re
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uascma.cli import main
from uascma.errors import ConfigError
from uascma.model.config import default_config_path, load_model_config, parse_model_config

PAPER_TEXT = default_config_path().read_text()


def write_variant(tmp_path, old, new, count=1):
    assert PAPER_TEXT.count(old) >= 1, old
    text = PAPER_TEXT.replace(old, new, count)
    path = tmp_path / "variant.toml"
    path.write_text(text)
    return path


def test_paper_tables_are_verbatim(paper_config):
    mh = paper_config.factors["motor_health"]
    assert list(mh.lookup(MH="NF")) == [0.9999525, 0.0000475, 0.0]
    assert list(mh.lookup(MH="SF")) == [0.0, 0.997191, 0.002809]
    assert list(mh.lookup(MH="JF")) == [0.0, 0.0, 1.0]
    mm = paper_config.factors["motor_margin"]
    table1 = {("MM0", "NF"): 0.0, ("MM0", "SF"): 0.995, ("MM0", "JF"): 1.0,
              ("MM1", "NF"): 0.0, ("MM1", "SF"): 0.002809, ("MM1", "JF"): 1.0}
    for (mm_t, mh_t), p_mm0 in table1.items():
        row = mm.lookup(A="NoOp", MH=mh_t, MM=mm_t)
        assert row[0] == p_mm0 and row[1] == pytest.approx(1 - p_mm0, abs=1e-15)
    r = paper_config.reward
    assert r.w_S == {"FS": 0.0, "MH": 0.0, "MM": 0.082, "BH": 0.041, "RM": 0.163}
    assert r.w_A == {"NoOp": 0.082, "Terminate": 0.0, "LandASAP": 0.02, "LandPract": 0.041}
    assert r.w_E == {"C": 0.163, "FL": 0.408, "T": 0.0, "E": 0.0}
    assert r.f_E == {"C": 1.0, "T": -0.1, "FL": -1.0, "E": 0.0}
    assert r.f_A == {"NoOp": 1.0, "Terminate": -1.0, "LandASAP": -0.5, "LandPract": 0.5}


def test_every_section_has_a_source(paper_config):
    for key, source in paper_config.sources.items():
        assert re.match(r"(paper|assumption)", source.strip()), key


@pytest.mark.parametrize(
    "old, new, key_fragment, problem",
    [
        ("[discount]\nvalue = 0.95", "[discount]\nvalue = 0.95\nvalu = 1", "discount.valu",
         "unknown key"),
        ('SF = { NF = 0.0, SF = 0.997191, JF = 0.002809 }',
         'SF = { NF = 0.0, SF = 0.997191, JF = 1.2 }', "factors.motor_health.rows.SF.JF",
         "must be a finite number in [0, 1], got 1.2"),
        ('SF = { NF = 0.0, SF = 0.997191, JF = 0.002809 }',
         'SF = { NF = 0.0, SF = 0.997191, JF = 0.003 }', "factors.motor_health.rows",
         "sums to"),
        ('JF = { NF = 0.0, SF = 0.0, JF = 1.0 }\n', "", "factors.motor_health.rows",
         "no row covers 'JF'"),
        ("value = 0.95", "value = 1.0", "discount.value", "[0, 1)"),
        ("value = 0.95", 'value = "high"', "discount.value", "must be a finite number"),
        ("MM = 0.082", "", "reward.w_S.MM", "missing"),
        ('parents = ["MH"]', 'parents = ["MM"]', "factors.motor_health.parents",
         "parents must be"),
        ('"N|RM0" = 0.0102', '"N|RM0" = -0.1', 'factors.energy_failure.rows."N|RM0"',
         "got -0.1"),
        ('"NoOp|SF|MM0" = { MM0 = 0.995, MM1 = 0.005 }',
         '"NoOp|SF|MM9" = { MM0 = 0.995, MM1 = 0.005 }', "factors.motor_margin.rows",
         "MM must be one of"),
        ("unavailable_action_penalty = 1.0", "unavailable_action_penalty = 0.0",
         "reward.unavailable_action_penalty", "> 0"),
        ('state = "N|NF|MM1|*|RM1"', 'state = "N|NF|MM1|G|RM1"', "initial.state", "must be '*'"),
    ],
)
def test_bad_config_names_the_key(tmp_path, capsys, old, new, key_fragment, problem):
    path = write_variant(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        load_model_config(path)
    message = str(info.value)
    assert str(path) in message and key_fragment in message and problem in message
    # the CLI prints exactly one line and exits 2
    assert main(["model", "info", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uascma: error:") and key_fragment in err[0]


def test_unreadable_and_non_toml(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_model_config(tmp_path / "absent.toml")
    with pytest.raises(ConfigError, match="cannot read"):
        load_model_config(tmp_path)  # a folder
    bad = tmp_path / "bad.toml"
    bad.write_text("[discount\nvalue = 0.9")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_model_config(bad)


number = re.compile(r"(?<![\w.])(\d+\.\d+(?:e-?\d+)?)")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_perturbed_numbers_load_or_fail_cleanly(data):
    """Any number of the config replaced by any float: a valid config or one ConfigError."""
    matches = list(number.finditer(PAPER_TEXT))
    m = data.draw(st.sampled_from(matches))
    value = data.draw(st.floats(allow_nan=False, allow_infinity=False, width=32))
    text = PAPER_TEXT[: m.start()] + repr(float(value)) + PAPER_TEXT[m.end():]
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    try:
        parse_model_config(raw)
    except ConfigError as exc:
        assert str(exc)
