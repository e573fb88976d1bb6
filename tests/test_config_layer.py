"""The one config layer: every config kind through :mod:`uascma.schema`.

* every shipped config loads to exactly what the loaders before the layer produced
  (``tests/data/config_snapshot.json``, written by ``tests/config_snapshot.py`` on the commit
  before the change);
* random mutations of each kind's shipped file give a valid load or one ``ConfigError`` naming a
  dotted key of the file, never another exception (hypothesis);
* ``uascma fly`` / ``campaign run`` / ``model info`` / ``robustness`` with a NaN, an unknown key
  or a negative probability in any config kind they read: one line naming the key, exit 2,
  nothing written in ``--out``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from config_snapshot import plain, snapshot

DATA = Path(__file__).parent / "data"


def test_every_shipped_config_loads_to_what_the_old_loaders_gave():
    before = json.loads((DATA / "config_snapshot.json").read_text())
    after = json.loads(json.dumps(snapshot(), sort_keys=True))
    assert sorted(after) == sorted(before)
    for name in before:
        assert after[name] == before[name], name


def test_plain_keeps_types_apart():
    # the snapshot tells an int from a float and a tuple's items from a dict's
    assert plain({"a": (1, 2.0)}) == {"a": [1, 2.0]}
    assert json.dumps(plain(1)) != json.dumps(plain(1.0))


# ---- a small TOML writer for the mutated files --------------------------------------------------

import math  # noqa: E402
import re  # noqa: E402
import tempfile  # noqa: E402
import tomllib  # noqa: E402

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from uascma import schema  # noqa: E402
from uascma.errors import ConfigError  # noqa: E402

CONFIGS = Path(__file__).parents[1] / "src" / "uascma" / "configs"


def _key(k: str) -> str:
    return k if re.match(r"^[A-Za-z0-9_-]+$", k) else json.dumps(k)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def dumps(data: dict, where: str = "") -> str:
    """TOML text of ``data`` (tables as [headers], everything else inline)."""
    lines = [f"{_key(k)} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    out = "\n".join(lines) + "\n"
    for k, v in data.items():
        if isinstance(v, dict):
            name = f"{where}.{_key(k)}" if where else _key(k)
            out += f"\n[{name}]\n" + dumps(v, name)
    return out


def key_paths(data, where: str = "") -> set[str]:
    """Every dotted key of a parsed file (tables, values and list items), as
    :func:`uascma.schema.join` writes them."""
    out = set()
    items = data.items() if isinstance(data, dict) else enumerate(data)
    for k, v in items:
        name = schema.join(where, k)
        out.add(name)
        if isinstance(v, dict | list):
            out |= key_paths(v, name)
    return out


def mutations(data, where=()):
    """Every single mutation of a parsed file: (path of keys, kind, replacement)."""
    items = data.items() if isinstance(data, dict) else enumerate(data)
    for k, v in items:
        path = (*where, k)
        if isinstance(v, dict):
            yield path, "remove", None
            yield from mutations(v, path)
        elif isinstance(v, list):
            yield from mutations(v, path)
        elif isinstance(v, int | float) and not isinstance(v, bool):
            for bad in (math.nan, math.inf, -math.inf, -abs(v) - 1.0, "x", True):
                yield path, "replace", bad
        elif isinstance(v, str):
            yield path, "replace", 3.0
        if isinstance(k, str):
            yield path, "rename", k + "_x"


def mutate(data, path, kind, new):
    import copy

    data = copy.deepcopy(data)
    parent = data
    for k in path[:-1]:
        parent = parent[k]
    last = path[-1]
    if kind == "remove":
        del parent[last]
    elif kind == "replace":
        parent[last] = new
    else:
        parent[new] = parent.pop(last)
    return data


def _load(kind: str):
    from uascma.analysis.robustness import load_robustness_spec
    from uascma.campaign.spec import load_spec
    from uascma.hifi.config import load_config
    from uascma.hifi.contingency.config import load_landing_config
    from uascma.hifi.diagnosis.faults import load_fault_config
    from uascma.hifi.vehicle.airframe import load_airframe
    from uascma.model.config import load_model_config

    return {"hifi.toml": load_config, "faults.toml": load_fault_config,
            "landing.toml": load_landing_config, "hexacopter.toml": load_airframe,
            "paper.toml": load_model_config, "campaigns/paper-hifi.toml": load_spec,
            "campaigns/quick.toml": load_spec,
            "campaigns/robustness.toml": load_robustness_spec}[kind]


KINDS = ["hifi.toml", "faults.toml", "landing.toml", "hexacopter.toml", "paper.toml",
         "campaigns/paper-hifi.toml", "campaigns/quick.toml", "campaigns/robustness.toml"]


def test_the_toml_writer_round_trips_every_shipped_config():
    for kind in KINDS:
        data = tomllib.loads((CONFIGS / kind).read_text())
        assert tomllib.loads(dumps(data)) == data, kind


@pytest.mark.parametrize("kind", KINDS)
def test_a_mutated_config_loads_or_names_a_key_of_the_file(kind):
    """A number made NaN, infinite, negative, a string or a bool; a key renamed; a table
    removed: either a valid load, or one ConfigError naming the file and a dotted key that is
    in the mutated file (or the original, for what the mutation removed). Never another
    exception."""
    original = tomllib.loads((CONFIGS / kind).read_text())
    cases = list(mutations(original))
    load = _load(kind)

    @settings(max_examples=60, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow])
    @given(st.sampled_from(cases))
    def check(case):
        data = mutate(original, *case)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / Path(kind).name
            path.write_text(dumps(data))
            if kind == "hifi.toml":  # its airframe file, next to it
                (Path(tmp) / "hexacopter.toml").write_text(
                    (CONFIGS / "hexacopter.toml").read_text())
            try:
                load(path)
            except ConfigError as exc:
                assert exc.path == str(path), exc
                assert exc.key is not None, exc
                known = key_paths(data) | key_paths(original)
                assert exc.key in known, (case, str(exc))
                assert str(exc).startswith(f"{path}: {exc.key}: "), exc
                assert "\n" not in str(exc)

    check()


# ---- the must-show: every config kind the commands read, three defects, one line, exit 2 -------

def _edit(text: str, key: str, value: str) -> str:
    """``text`` with the first line ``key = ...`` set to ``key = value`` (comment kept)."""
    pattern = re.compile(rf"^({re.escape(key)}\s*=\s*)([^#\n]*?)(\s*(#.*)?)$", re.M)
    new, n = pattern.subn(lambda m: m.group(1) + value + m.group(3), text, count=1)
    assert n == 1, key
    return new


def _add(text: str, table: str, line: str) -> str:
    """``text`` with ``line`` added at the start of ``[table]``."""
    header = f"[{table}]\n"
    assert header in text, table
    return text.replace(header, header + line + "\n", 1)


#: kind -> (file, the three defects as (edit, dotted key))
DEFECTS = {
    "hifi.toml": [
        (lambda t: _edit(t, "cell_capacity_ah", "nan"), "battery.cell_capacity_ah"),
        (lambda t: _add(t, "battery", "cell_capacity_mah = 1200"), "battery.cell_capacity_mah"),
        (lambda t: _edit(t, "soc_initial", "-0.5"), "battery.soc_initial"),
    ],
    "hexacopter.toml": [
        (lambda t: _edit(t, "mass_kg", "nan"), "airframe.mass_kg"),
        (lambda t: _add(t, "airframe", "propellers = 6"), "airframe.propellers"),
        (lambda t: _edit(t, "figure_of_merit", "-0.6"), "airframe.figure_of_merit"),
    ],
    "faults.toml": [
        (lambda t: _edit(t, "paris_m", "nan"), "bearing.paris_m"),
        (lambda t: _add(t, "spall", "probability = 0.5"), "spall.probability"),
        (lambda t: _edit(t, "probability_per_flight", "-0.5"), "spall.probability_per_flight"),
    ],
    "landing.toml": [
        (lambda t: _edit(t, "canopy_diameter_m", "nan"), "parachute.canopy_diameter_m"),
        (lambda t: _add(t, "sites", "max_slope_deg = 5.0"), "sites.max_slope_deg"),
        (lambda t: _edit(t, "max_risk", "-0.1"), "sites.max_risk"),
    ],
    "paper.toml": [
        (lambda t: _edit(t, "C", "nan"), "reward.f_E.C"),
        (lambda t: _add(t, "discount", "horizon = 20"), "discount.horizon"),
        (lambda t: _edit(t, '"N|RM0"', "-0.0102"), 'factors.energy_failure.rows."N|RM0"'),
    ],
    "campaigns/quick-hifi.toml": [
        (lambda t: _edit(t, "spall_probability", "nan"), "hifi.spall_probability"),
        (lambda t: _add(t, "hifi", "wind_gusts = true"), "hifi.wind_gusts"),
        (lambda t: _edit(t, "spall_probability", "-0.5"), "hifi.spall_probability"),
    ],
    "campaigns/quick.toml": [
        (lambda t: _edit(t, "sarsop_precision", "nan"), "solver.sarsop_precision"),
        (lambda t: _add(t, "tmat", "horizon = 100"), "tmat.horizon"),
        (lambda t: _edit(t, "p_obs", "[1.0, -0.8]"), "p_obs[1]"),
    ],
    "campaigns/robustness.toml": [
        (lambda t: _edit(t, "sarsop_timeout_s", "nan"), "evaluation.sarsop_timeout_s"),
        (lambda t: _add(t, "evaluation", "workers = 2"), "evaluation.workers"),
        (lambda t: _edit(t, "p_obs", "[1.0, -0.8]"), "evaluation.p_obs[1]"),
    ],
}

_HIFI_SPEC = (CONFIGS / "campaigns" / "quick-hifi.toml").read_text()


def _commands(kind: str, bad: Path, out: Path) -> list[list[str]]:
    """The commands that read a config of this kind, given the bad file."""
    folder = bad.parent

    def hifi_spec(key: str) -> str:
        spec = folder / f"spec-{key}.toml"
        spec.write_text(_add(_HIFI_SPEC, "hifi", f'{key} = "{bad.name}"'))
        return str(spec)

    if kind == "hifi.toml":
        return [["fly", "--config", str(bad), "--json", "--out", str(out)],
                ["campaign", "run", hifi_spec("config"), "--out", str(out)]]
    if kind == "hexacopter.toml":
        hifi = folder / "hifi-with-bad-airframe.toml"
        hifi.write_text(_edit((CONFIGS / "hifi.toml").read_text(), "file", f'"{bad.name}"'))
        return [["fly", "--config", str(hifi), "--json", "--out", str(out)]]
    if kind == "faults.toml":
        return [["fly", "--faults-config", str(bad), "--random-faults", "--json", "--out",
                 str(out)],
                ["campaign", "run", hifi_spec("fault_config"), "--out", str(out)]]
    if kind == "landing.toml":
        return [["campaign", "run", hifi_spec("landing_config"), "--out", str(out)]]
    if kind == "paper.toml":
        spec = folder / "spec-model.toml"
        spec.write_text(f'model_config = "{bad.name}"\n'
                        + (CONFIGS / "campaigns" / "quick.toml").read_text())
        return [["model", "info", "--config", str(bad)],
                ["campaign", "run", str(spec), "--out", str(out)]]
    if kind == "campaigns/robustness.toml":
        return [["robustness", str(bad), "--out", str(out)]]
    return [["campaign", "run", str(bad), "--out", str(out)]]


@pytest.mark.parametrize("kind,which", [(k, i) for k in DEFECTS for i in range(3)],
                         ids=lambda v: str(v))
def test_a_bad_config_of_any_kind_is_one_line_naming_the_key_and_exit_2(tmp_path, capsys,
                                                                       kind, which):
    from uascma.cli.app import main

    edit, key = DEFECTS[kind][which]
    bad = tmp_path / ("bad-" + Path(kind).name)
    bad.write_text(edit((CONFIGS / kind).read_text()))
    out = tmp_path / "out"
    for argv in _commands(kind, bad, out):
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("uascma: error: "), (argv, err)
        assert f"{bad}: {key}: " in err, (argv, err)
        assert not out.exists() or not any(out.iterdir()), (argv, sorted(out.iterdir()))


def _schemas():
    from uascma.analysis.robustness import SCHEMA as ranges
    from uascma.campaign.spec import SCHEMA as campaign
    from uascma.hifi.config import SCHEMA as hifi
    from uascma.hifi.contingency.config import SCHEMA as landing
    from uascma.hifi.diagnosis.faults import SCHEMA as faults
    from uascma.hifi.vehicle.airframe import SCHEMA as airframe
    from uascma.model.config import SCHEMA as model

    return {"hifi": hifi, "airframe": airframe, "faults": faults, "landing": landing,
            "model": model, "campaign": campaign, "ranges": ranges}


@pytest.mark.parametrize("name", ["hifi", "airframe", "faults", "landing", "campaign"])
def test_every_number_of_a_schema_has_a_unit_and_a_doc(name):
    rows = schema.reference(_schemas()[name])
    assert rows
    for key, what, unit, doc in rows:
        assert doc, key
        if "number" in what or "integer" in what:
            assert unit or key.endswith("seed"), key


def test_the_schemas_hold_no_number():
    """The rule of docs/reliability.md "Configuration": no field of a schema has a default (the
    fields have none to give); an optional field reads as None when absent."""
    import dataclasses

    for kind in (schema.Num, schema.Int, schema.Bool, schema.Str, schema.List, schema.Table,
                 schema.Map):
        assert "default" not in {f.name for f in dataclasses.fields(kind)}, kind
    table = schema.Table(fields={"a": schema.Num(optional=True), "b": schema.Num()})
    assert schema.check(table, {"b": 1}, "f") == {"a": None, "b": 1.0}
    with pytest.raises(ConfigError, match=r"^f: b: missing"):
        schema.check(table, {"a": 1}, "f")


@pytest.mark.parametrize("value, message", [
    (math.nan, "must be a finite number in (0, 1], got nan"),
    (math.inf, "got inf"), (0, "got 0"), (True, "got True"), ("1", "got '1'"),
    ({"x": 1}, "got a table"), (10**400, "must be a finite number"),
])
def test_a_number_field_refuses_with_one_message(value, message):
    with pytest.raises(ConfigError) as info:
        schema.check(schema.Table(fields={"t": schema.Table(fields={
            "p": schema.Num(gt=0.0, le=1.0)})}), {"t": {"p": value}}, "c.toml")
    assert str(info.value).startswith("c.toml: t.p: ") and message in str(info.value)
