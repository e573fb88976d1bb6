"""The one config layer (issue 16, part 3): every config kind through :mod:`uascma.schema`.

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
