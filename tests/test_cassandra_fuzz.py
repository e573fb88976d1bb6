"""Fuzz the ``.pomdp`` parser with mutated real files: it accepts a valid model or says why not.

Every mutated input must either parse into a model that passes ``check_pomdp`` (and survives a
write/read round trip unchanged) or raise :class:`ModelFileError`; any other exception, or a
warning other than :class:`ModelFileWarning`, is a bug. ``benchmarks/fuzz_cassandra.py`` runs the
same oracle for minutes instead of a few hundred examples.
"""

from __future__ import annotations

import gzip
import re
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from benchfiles import benchmark_path
from uascma.errors import ModelFileError
from uascma.pomdp.cassandra import ModelFileWarning, format_pomdp, parse_pomdp, read_pomdp
from uascma.pomdp.tabular import TabularPOMDP, check_pomdp

# A seed that exercises every grammar form, so the fuzz runs even without the benchmark files.
SEED = """\
# every form once
discount: 0.95
values: cost
states: s0 s1 s2
actions: a b
observations: 2
start include: s0 2
T: a identity
T: b : * uniform
T: b : s1
0.2 0.3 0.5
T: b : s1 : s1 0.3
T: * : s2 : * 0.0
T: * : s2 : s0 1.0
O: a
0.5 0.5
1.0 0.0
0 1
O: b uniform
O: b : s0 : 0 0.9
O: b : s0 : 1 0.1
R: * : * : * : * 1.0
R: a : s0 : s1
2.0 -3.5e-1
R: b : s1
1 2
3 4
5 6
"""

#: small benchmark files (each parses in milliseconds), by name
SMALL_FILES = ("Tiger.pomdp", "1d.pomdp", "paint.95.POMDP", "network.POMDP", "parr95.95.pomdp",
               "shuttle.95.POMDP", "4x3.95.POMDP", "cheese.95.POMDP", "mini-hall2.pomdp",
               "4x4.95.POMDP", "milos-aaai97.POMDP", "tiger-grid.pomdp")


def _corpus() -> list[str]:
    texts = [SEED]
    for name in SMALL_FILES:
        path = benchmark_path(name)  # the repository's copy first (tests/data), then shared
        if path.is_file():
            texts.append(path.read_bytes().decode("latin-1"))
    return texts


CORPUS = _corpus()
VOCABULARY = ("discount", "values", "states", "actions", "observations", "start", "include",
              "exclude", "T", "O", "R", "uniform", "identity", "reward", "cost", "reset", ":",
              "*", "#", "0", "1", "2", "-1", "0.5", "1.0", "1e-3", "1e400", "nan", "inf", "-0",
              "99999999", "s0", "tiger-left", "listen", "\n", "\x00", "é", "1.000001", "0.9999")


def _tokens(text: str) -> list[tuple[int, int]]:
    return [(m.start(), m.end()) for m in re.finditer(r"\S+", text)]


@st.composite
def mutated(draw) -> str:
    """A corpus text with one to three random mutations."""
    text = draw(st.sampled_from(CORPUS))
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["flip", "delete", "duplicate", "truncate", "insert",
                                     "replace"]))
        spans = _tokens(text)
        if not text or not spans:
            break
        if kind == "flip":
            at = draw(st.integers(0, len(text) - 1))
            text = text[:at] + chr(draw(st.integers(0, 255))) + text[at + 1:]
        elif kind == "truncate":
            text = text[:draw(st.integers(0, len(text)))]
        else:
            start, end = spans[draw(st.integers(0, len(spans) - 1))]
            if kind == "delete":
                text = text[:start] + text[end:]
            elif kind == "duplicate":
                text = text[:end] + " " + text[start:end] + text[end:]
            else:
                word = draw(st.one_of(st.sampled_from(VOCABULARY),
                                      st.floats(allow_nan=True).map(repr),
                                      st.integers(-5, 10**9).map(str),
                                      st.text(max_size=4)))
                if kind == "insert":
                    text = text[:start] + word + " " + text[start:]
                else:
                    text = text[:start] + word + text[end:]
    return text


def _same(a: TabularPOMDP, b: TabularPOMDP) -> bool:
    return (a.states == b.states and a.actions == b.actions
            and a.observation_names == b.observation_names and a.discount == b.discount
            and np.array_equal(a.rewards, b.rewards)
            and np.array_equal(a.initial_belief, b.initial_belief)
            and all((x != y).nnz == 0 for x, y in zip(a.transitions, b.transitions, strict=True))
            and all((x != y).nnz == 0 for x, y in zip(a.observations, b.observations,
                                                       strict=True)))


def check_parser_on(text: str) -> str:
    """Run the oracle on ``text``; returns ``"accepted"`` or ``"rejected"``, raises otherwise."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", ModelFileWarning)
        try:
            model = parse_pomdp(text, source="fuzz.pomdp")
        except ModelFileError as exc:
            assert exc.line is not None and exc.line >= 1, str(exc)
            return "rejected"
        report = check_pomdp(model)
        assert report.ok, report.problems
        assert _same(parse_pomdp(format_pomdp(model)), model)
        return "accepted"


def test_corpus_itself_is_accepted():
    for text in CORPUS:
        assert check_parser_on(text) == "accepted"


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_files_are_accepted_or_rejected_cleanly(text):
    check_parser_on(text)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10**6), st.integers(0, 255), st.integers(0, 10**6))
def test_corrupt_gzip_is_a_model_file_error(tmp_path_factory, at, byte, cut):
    packed = bytearray(gzip.compress(SEED.encode()))
    packed[at % len(packed)] = byte
    path = tmp_path_factory.mktemp("gz") / "fuzz.pomdp.gz"
    path.write_bytes(bytes(packed[: max(2, cut % (len(packed) + 1))]))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ModelFileWarning)
            model = read_pomdp(path)
    except ModelFileError:
        return
    assert check_pomdp(model).ok


@pytest.mark.parametrize("text", [SEED[:n] for n in range(0, len(SEED), 7)])
def test_every_truncation_of_the_seed(text):
    check_parser_on(text)
