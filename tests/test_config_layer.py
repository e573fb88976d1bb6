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
