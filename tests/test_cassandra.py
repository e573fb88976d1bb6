"""Tests of the Cassandra ``.pomdp`` reader and writer: benchmark files, grammar, errors."""

from __future__ import annotations

import functools
import gzip
import os
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import sparse

from benchfiles import (
    NOT_VENDORED,
    REPO,
    VENDORED,
    benchmark_path,
    missing_reason,
    require_benchmark,
    shared_path,
)
from uascma.errors import ModelConsistencyError, ModelFileError
from uascma.pomdp.cassandra import (
    ROUNDING_TOLERANCE,
    ModelFileWarning,
    format_pomdp,
    parse_pomdp,
    read_pomdp,
    write_pomdp,
)
from uascma.pomdp.tabular import TabularPOMDP, check_pomdp


def _table(sources_md: Path) -> dict[str, tuple[int, int, int, float]]:
    """``file -> (|S|, |A|, |O|, gamma)`` from the benchmark table of a SOURCES.md."""
    rows = {}
    for line in sources_md.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 7 and re.fullmatch(r"\d+", cells[2]):
            rows[cells[0]] = (int(cells[2]), int(cells[3]), int(cells[4]), float(cells[5]))
    return rows


#: the shared benchmark set's SOURCES.md, when the shared folder is there
SHARED_SOURCES = shared_path("benchmarks/pomdp/SOURCES.md")
#: every benchmark file the tests can read: the repository's, and the shared set's if present
SOURCES = {**(_table(SHARED_SOURCES) if SHARED_SOURCES else {}), **_table(VENDORED / "SOURCES.md")}
FILES = sorted(SOURCES)


@functools.cache
def _read(name: str) -> TabularPOMDP:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelFileWarning)
        return read_pomdp(benchmark_path(name))


def assert_same_model(a: TabularPOMDP, b: TabularPOMDP) -> None:
    """Exact equality of every array, name and number the format carries."""
    assert a.states == b.states
    assert a.actions == b.actions
    assert a.observation_names == b.observation_names
    assert a.discount == b.discount
    assert np.array_equal(a.initial_belief, b.initial_belief)
    assert np.array_equal(a.rewards, b.rewards)
    pairs = (("T", a.transitions, b.transitions), ("O", a.observations, b.observations))
    for name, xs, ys in pairs:
        assert len(xs) == len(ys)
        for k, (x, y) in enumerate(zip(xs, ys, strict=True)):
            assert x.shape == y.shape, (name, k)
            assert (sparse.csr_array(x) != sparse.csr_array(y)).nnz == 0, (name, k)


# ---- benchmark files ---------------------------------------------------------------------------


def _first_cells(sources_md: Path) -> set[str]:
    """The first cell of every table row of a SOURCES.md (a file name)."""
    return {line.split("|")[1].strip() for line in sources_md.read_text().splitlines()
            if line.startswith("| ") and not line.startswith("| file ")}


def test_sources_table_lists_every_file():
    """tests/data/SOURCES.md names every file of tests/data (with its origin and licence), and
    every row names a file that is there."""
    on_disk = {p.relative_to(VENDORED).as_posix() for p in VENDORED.rglob("*")
               if p.is_file() and p.name != "SOURCES.md"}
    assert on_disk == _first_cells(VENDORED / "SOURCES.md")
    benchmark_files = {n for n in on_disk if n.lower().endswith((".pomdp", ".pomdp.gz"))}
    assert benchmark_files == set(_table(VENDORED / "SOURCES.md"))


def test_files_not_vendored_are_named_with_their_reason():
    text = (VENDORED / "SOURCES.md").read_text()
    for name in NOT_VENDORED:
        assert f"`{name}`" in text, name
        assert not (VENDORED / name).exists(), name


def test_shared_sources_table_lists_every_shared_file():
    if SHARED_SOURCES is None:
        pytest.skip(missing_reason("benchmarks/pomdp/SOURCES.md", "the shared set's own index, "
                                   "which also describes the GPL files not vendored"))
    folder = SHARED_SOURCES.parent
    on_disk = {p.name for p in folder.iterdir() if p.name != "SOURCES.md" and p.is_file()}
    assert on_disk == set(_table(SHARED_SOURCES))
    vendored = {p.name for p in VENDORED.iterdir()}
    for name in on_disk - set(NOT_VENDORED):  # vendored as it is, or gzipped (NAME.gz)
        assert name in vendored or f"{name}.gz" in vendored, name


@pytest.mark.parametrize("name", FILES)
def test_benchmark_file_parses_with_header_sizes(name):
    model = _read(name)
    n_s, n_a, n_o, gamma = SOURCES[name]
    assert (model.n_states, model.n_actions, model.n_observations) == (n_s, n_a, n_o)
    assert model.discount == pytest.approx(gamma)
    report = check_pomdp(model)
    assert report.ok, report.problems


@pytest.mark.parametrize("name", FILES)
def test_benchmark_file_round_trips_exactly(name):
    model = _read(name)
    text = format_pomdp(model)
    again = parse_pomdp(text, source=f"format({name})")
    assert_same_model(model, again)
    if len(text) < 5_000_000:  # writing is deterministic: the text itself round-trips
        assert format_pomdp(again) == text


def test_start_belief_off_by_rounding_warns_and_is_normalised():
    with pytest.warns(ModelFileWarning, match=r"4x4\.95\.POMDP:7: start belief sums to 1\.000005"):
        model = read_pomdp(benchmark_path("4x4.95.POMDP"))
    assert abs(model.initial_belief.sum() - 1.0) < 1e-12
    assert model.initial_belief[-1] == 0.0


def test_our_tiger_file_equals_hand_written_model():
    """The project's own tiger.pomdp (the README's example) is the 1998 paper's Tiger."""
    ours = VENDORED / "tiger.pomdp"
    assert (REPO / "examples" / "tiger.pomdp").read_bytes() == ours.read_bytes()
    assert_same_model(read_pomdp(ours), _tiger_by_hand())


def test_sarsop_tiger_file_equals_hand_written_model():
    """sarsop's Tiger.pomdp is the same model (so the tests may read ours in its place)."""
    path = shared_path("benchmarks/pomdp/Tiger.pomdp")
    if path is None:
        pytest.skip(missing_reason("benchmarks/pomdp/Tiger.pomdp", NOT_VENDORED["Tiger.pomdp"]))
    assert_same_model(read_pomdp(path), _tiger_by_hand())


def test_rocksample_7_8_is_sparse():
    model = _read(require_benchmark("RockSample_7_8.pomdp.gz").name)
    assert all(sparse.issparse(t) for t in model.transitions)
    assert max(t.nnz for t in model.transitions) <= 2 * model.n_states


# ---- Tiger, written out by hand ---------------------------------------------------------------


def _tiger_by_hand() -> TabularPOMDP:
    half = np.full((2, 2), 0.5)
    return TabularPOMDP(
        transitions=tuple(sparse.csr_array(m) for m in (np.eye(2), half, half)),
        observations=tuple(sparse.csr_array(m) for m in (
            np.array([[0.85, 0.15], [0.15, 0.85]]), half, half)),
        rewards=np.array([[-1.0, -100.0, 10.0], [-1.0, 10.0, -100.0]]),
        initial_belief=np.array([0.5, 0.5]),
        discount=0.95,
        states=("tiger-left", "tiger-right"),
        actions=("listen", "open-left", "open-right"),
        observation_names=("obs-left", "obs-right"),
    )


TIGER = """\
# Tiger, written in a different style from the published file
discount: 0.95
values: reward
states: tiger-left tiger-right
actions: listen open-left open-right
observations: obs-left obs-right
start: uniform
T: listen identity
T: open-left uniform T: open-right uniform
O: listen
  0.85 0.15
  0.15 0.85
O:open-left uniform
O : open-right : * uniform
R: listen : * : * : * -1
R: open-left : tiger-left : * : * -100
R: open-left : tiger-right : * : * 10
R: open-right : 0 : * : * 10
R: 2 : 1 : * : * -100
"""


def test_tiger_text_equals_hand_written_model():
    assert_same_model(parse_pomdp(TIGER), _tiger_by_hand())


# ---- grammar variants, each against a hand-computed expectation ---------------------------------

HEAD = """discount: 0.9
values: {values}
states: {states}
actions: {actions}
observations: {observations}
"""


def head(states="s0 s1 s2", actions="a b", observations="o0 o1", values="reward") -> str:
    return HEAD.format(states=states, actions=actions, observations=observations,
                       values=values)


EASY_O = "O: * uniform\n"
EASY_T = "T: * identity\n"


def test_counted_elements_are_named_by_index():
    m = parse_pomdp(head("3", "2", "2") + EASY_T + EASY_O)
    assert m.states == ("0", "1", "2")
    assert m.actions == ("0", "1")
    assert m.observation_names == ("0", "1")


def test_start_forms():
    body = EASY_T + EASY_O
    cases = {
        "": [1 / 3, 1 / 3, 1 / 3],
        "start: uniform\n": [1 / 3, 1 / 3, 1 / 3],
        "start: 0.2 0.3 0.5\n": [0.2, 0.3, 0.5],
        "start:\n0.2\n0.3 0.5\n": [0.2, 0.3, 0.5],
        "start: s1\n": [0, 1, 0],
        "start: 2\n": [0, 0, 1],
        "start include: s0 2\n": [0.5, 0, 0.5],
        "start include: s1 s1\n": [0, 1, 0],
        "start exclude: s1\n": [0.5, 0, 0.5],
        "start exclude: 0 1\n": [0, 0, 1],
    }
    for start, expected in cases.items():
        m = parse_pomdp(head() + start + body)
        assert np.allclose(m.initial_belief, expected, rtol=0, atol=1e-15), start


def test_start_vector_is_kept_exactly():
    m = parse_pomdp(head() + "start: 0.1 0.2 0.7\n" + EASY_T + EASY_O)
    assert m.initial_belief.tolist() == [0.1, 0.2, 0.7]  # sums to 0.9999999999999999


def test_start_within_rounding_warns_beyond_is_refused():
    with pytest.warns(ModelFileWarning, match="renormalised"):
        m = parse_pomdp(head() + "start: 0.33333 0.33333 0.33333\n" + EASY_T + EASY_O)
    assert np.allclose(m.initial_belief, 1 / 3, atol=1e-15)
    with pytest.raises(ModelFileError, match=r"<string>:6: .*sum to 0\.99"):
        parse_pomdp(head() + "start: 0.33 0.33 0.33\n" + EASY_T + EASY_O)


def test_transition_forms_and_overrides():
    text = head() + """
T: a uniform
T: a : s0
0.5 0.25 0.25
T: a : s0 : s1 0.5       # overrides the 0.25 ...
T: a : s0 : s2 0.0       # ... and this one
T: b
1 0 0
0 1 0
0 0 1
T: b : * : s0 0.0        # wildcard start state, specific end state
T: b : * : s1 1
T: b : s2 : * 0.0
T: b : s2 : s2 1.0
""" + EASY_O
    m = parse_pomdp(text)
    third = 1 / 3
    assert np.allclose(m.transitions[0].toarray(), [[0.5, 0.5, 0], [third] * 3, [third] * 3],
                       rtol=0, atol=1e-16)
    assert m.transitions[1].toarray().tolist() == [[0, 1, 0], [0, 1, 0], [0, 0, 1]]


def test_wildcard_action_and_identity():
    m = parse_pomdp(head() + "T: * : * : * 0.0\nT: * identity\nT: b : s0 : s0 0.0\n"
                    "T: b : s0 : s1 1.0\n" + EASY_O)
    assert m.transitions[0].toarray().tolist() == np.eye(3).tolist()
    assert m.transitions[1].toarray().tolist() == [[0, 1, 0], [0, 1, 0], [0, 0, 1]]


def test_observation_forms():
    text = head() + EASY_T + """
O: a
0.1 0.9
0.2 0.8
0.3 0.7
O: a : s2 uniform
O: b : * : o0 1.0
O: b : s1 : o0 0.25
O: b : s1 : o1 0.75
O: b : s0
0.0 1.0
"""
    m = parse_pomdp(text)
    assert m.observations[0].toarray().tolist() == [[0.1, 0.9], [0.2, 0.8], [0.5, 0.5]]
    assert m.observations[1].toarray().tolist() == [[0, 1], [0.25, 0.75], [1, 0]]


def test_rewards_are_expected_over_next_state_and_observation():
    text = head(states="s0 s1", actions="a", observations="o0 o1") + """
T: a
0.25 0.75
0 1
O: a
0.5 0.5
0.1 0.9
R: a : * : * : * 1.0
R: a : s0 : s1 : o1 10.0   # overrides one element
R: a : s1 : s1
2.0 4.0
"""
    m = parse_pomdp(text)
    # s0: 0.25*(1) + 0.75*(0.1*1 + 0.9*10); s1: 1*(0.1*2 + 0.9*4)
    assert m.rewards[:, 0] == pytest.approx([0.25 + 0.75 * (0.1 + 9.0), 0.2 + 3.6], abs=1e-14)


def test_reward_matrix_form_and_outside_support():
    text = head(states="s0 s1", actions="a", observations="o0 o1") + """
T: a identity
O: a : * : o0 1.0
R: a : s0
1 2
3 4
R: a : s1 : s0 : * 100   # s1 never reaches s0: no effect
R: a : s1 : s1 : o0 7
"""
    m = parse_pomdp(text)
    assert m.rewards[:, 0].tolist() == [1.0, 7.0]


def test_reward_constant_over_support_is_exact():
    text = head(states="s0 s1 s2", actions="a", observations="o0 o1") + """
T: a
0.1 0.2 0.7
0.1 0.2 0.7
0.1 0.2 0.7
O: a uniform
R: a : s0 : * : * 0.3
R: a : s0 : s1 : o0 0.3
R: * : s1 : s0 : * 0.7
"""
    m = parse_pomdp(text)
    assert m.rewards[0, 0] == 0.3  # not 0.3 * 0.9999999999999999
    assert m.rewards[1, 0] == pytest.approx(0.07, abs=1e-16)


def test_cost_values_are_negated():
    text = head(values="cost") + EASY_T + EASY_O + "R: a : * : * : * 2.5\nR: b : s1 : * : * -1\n"
    m = parse_pomdp(text)
    assert m.rewards.tolist() == [[-2.5, 0.0], [-2.5, 1.0], [-2.5, 0.0]]
    assert not np.any(np.signbit(m.rewards[m.rewards == 0]))  # no -0.0


def test_number_syntaxes():
    text = head(states="s0 s1") + ("T: * : * \n 5e-1 +.5\nO: a : * \n 1 0\nO: b : *\n1. 0.\n"
                                   "R: a : * : * : * -1E+2\nR: b : s1 : * : * 25.e-1\n")
    m = parse_pomdp(text)
    assert m.transitions[0].toarray().tolist() == [[0.5, 0.5], [0.5, 0.5]]
    assert m.rewards.tolist() == [[-100.0, 0.0], [-100.0, 2.5]]


def test_free_form_layout_comments_and_crlf():
    text = ("discount:0.9#comment\r\nvalues:reward\r\nstates:\r\ns0\r\ns1\r\n"
            "actions: a observations: o\r\n"
            "T:a:s0:s1 1.0 T:a:s1:s1\r\n1.0 O:a:*:o 1.0   # the only observation\r\n"
            "R:a:s0:*:*\r\n  3.0\r\n")
    m = parse_pomdp(text)
    assert m.states == ("s0", "s1")
    assert m.transitions[0].toarray().tolist() == [[0, 1], [0, 1]]
    assert m.rewards.tolist() == [[3.0], [0.0]]


def test_header_in_any_order():
    text = ("observations: o\nstates: 2\ndiscount: 0.5\nactions: 1\nvalues: reward\n"
            "T: 0 identity O: 0 uniform\n")
    m = parse_pomdp(text + "R: 0 : 1 : * : * 4\n")
    assert m.rewards.tolist() == [[0.0], [4.0]]
    assert m.discount == 0.5


def test_transition_row_within_rounding_is_renormalised_silently():
    text = head(states="s0 s1 s2") + "T: * : *\n0.333333 0.333333 0.333333\n" + EASY_O
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = parse_pomdp(text)
    assert check_pomdp(m).ok
    assert np.allclose(m.transitions[0].toarray(), 1 / 3, atol=1e-16)
    assert ROUNDING_TOLERANCE == 1e-4
    parse_pomdp(head() + "T: * : *\n0.3333 0.3333 0.3333\n" + EASY_O)  # off by 1e-4: tolerated


def test_gzip_read_and_write(tmp_path):
    model = parse_pomdp(TIGER)
    path = tmp_path / "tiger.pomdp.gz"
    write_pomdp(model, path)
    assert gzip.decompress(path.read_bytes()).startswith(b"# POMDP")
    assert_same_model(read_pomdp(path), model)
    plain = tmp_path / "tiger-no-suffix"
    plain.write_bytes(gzip.compress(TIGER.encode()))
    assert_same_model(read_pomdp(plain), model)


# ---- writer ----------------------------------------------------------------------------------


def test_written_floats_have_a_decimal_point():
    model = parse_pomdp(head(states="s0 s1") + "T: * uniform O: * uniform\n"
                        "R: a : s0 : * : * 0.00001\nR: b : s1 : * : * 1e22\n")
    text = format_pomdp(model)
    assert "1.0e-05" in text and "1.0e+22" in text
    assert_same_model(parse_pomdp(text), model)


def test_write_is_atomic(tmp_path, monkeypatch):
    model = parse_pomdp(TIGER)
    path = tmp_path / "model.pomdp"
    path.write_text("old contents")

    def fail(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(ModelFileError, match="No space left"):
        write_pomdp(model, path)
    assert path.read_text() == "old contents"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.pomdp"]
    monkeypatch.undo()
    write_pomdp(model, path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.pomdp"]
    assert_same_model(read_pomdp(path), model)


def test_writer_refuses_names_it_cannot_write():
    model = parse_pomdp(TIGER)
    bad = TabularPOMDP(model.transitions, model.observations, model.rewards,
                       model.initial_belief, model.discount, ("tiger left", "tiger-right"),
                       model.actions, model.observation_names)
    with pytest.raises(ModelConsistencyError, match="tiger left"):
        format_pomdp(bad)


def test_read_missing_file_is_a_model_file_error(tmp_path):
    with pytest.raises(ModelFileError, match="cannot read"):
        read_pomdp(tmp_path / "nope.pomdp")


# ---- malformed input: ModelFileError with the right line -----------------------------------

GOOD_TAIL = "T: * identity\nO: * uniform\n"
H = head()  # 5 lines: discount, values, states, actions, observations

MALFORMED = [
    # (text, line, fragment of the message)
    ("", 1, "missing header: no discount"),
    ("states: 2\nactions: 1\nobservations: 1\nT: 0 identity\n", 4, "discount"),
    ("discount: 0.9\nactions: 1\nobservations: 1\nT: 0 identity\n", 4, "states: declaration"),
    (H.replace("values: reward\n", "") + GOOD_TAIL, 5, "comes before a values: line"),
    (H.replace("values: reward\n", ""), 4, "missing header: no values: line"),
    (H.replace("discount: 0.9", "discount: 1.0"), 1, "not in [0, 1)"),
    (H.replace("discount: 0.9", "discount: fast"), 1, "expected the discount factor"),
    (H.replace("values: reward", "values: rewards"), 2, "'reward' or 'cost'"),
    (H.replace("states: s0 s1 s2", "states: s0 s1 s0"), 3, "listed twice"),
    (H.replace("states: s0 s1 s2", "states: s0 1s s2"), 3, "is not a name"),
    (H.replace("states: s0 s1 s2", "states: s0 uniform"), 3, "reserved word"),
    (H.replace("states: s0 s1 s2", "states: 0"), 3, "at least one"),
    (H + "discount: 0.5\n", 6, "given twice (first at line 1)"),
    (H + GOOD_TAIL + "values: cost\n", 8, "must come in the preamble"),
    (H + GOOD_TAIL + "start: uniform\n", 8, "must come before T:/O:/R:"),
    (H + "start: s3\n" + GOOD_TAIL, 6, "unknown state name 's3'"),
    (H + "start: 7\n" + GOOD_TAIL, 6, "index 7 is out of range"),
    (H + "start: 0.5 0.5\n" + GOOD_TAIL, 6, "expected 3 start probabilities"),
    (H + "start: 0.5 1.5 -1\n" + GOOD_TAIL, 6, "outside [0, 1]"),
    (H + "start: 0.5 0.6 0.1\n" + GOOD_TAIL, 6, "sum to 1.2"),
    (H + "start include: *\n" + GOOD_TAIL, 6, "'*' is not allowed"),
    (H + "start exclude: s0 s1 s2\n" + GOOD_TAIL, 6, "no state to start in"),
    (H + "start include s0\n" + GOOD_TAIL, 6, "expected ':' after start include"),
    (H + "T: c identity\n" + GOOD_TAIL, 6, "unknown action name 'c'"),
    (H + "T: a : s9 : s0 1.0\n" + GOOD_TAIL, 6, "unknown state name 's9'"),
    (H + "T: a : s0 : s0 1.5\n" + GOOD_TAIL, 6, "outside [0, 1]"),
    (H + "T: a : s0 : s0 -0.5\n" + GOOD_TAIL, 6, "outside [0, 1]"),
    (H + "T: a : s0 : s0 1.0 0.0\n" + GOOD_TAIL, 6, "extra token '0.0'"),
    (H + "T: a : s0 : s0\n" + GOOD_TAIL, 6, "expected a probability, found end of entry"),
    (H + "T: a : s0\n0.5 0.5\n" + GOOD_TAIL, 6, "expected 3 probabilities (a row"),
    (H + "T: a : s0\n0.5 0.5 0.0 0.0\n" + GOOD_TAIL, 7, "found 4 tokens"),
    (H + "T: a\n1 0 0\n0 1 0\n0 0\n" + GOOD_TAIL, 6, "expected 9 probabilities (a 3x3"),
    (H + "T: a\n1 0 0\n0 1 0\n0 0 1 0\n" + GOOD_TAIL, 9, "found 10 tokens"),
    (H + "T: a : s0 : s1 : s2 1.0\n" + GOOD_TAIL, 6, "too many ':'"),
    (H + "T: a : : s1 1.0\n" + GOOD_TAIL, 6, "found ':'"),
    (H + "T a identity\n" + GOOD_TAIL, 6, "expected ':' after T"),
    (H + "T: a identity\nO: a identity\n" + GOOD_TAIL, 7, "'identity' is not allowed"),
    (H + "T: a uniform 0.5\n" + GOOD_TAIL, 6, "unexpected token '0.5'"),
    (H + "T: a : s0\n0.5 0.5 zero\n" + GOOD_TAIL, 7, "expected a number, found 'zero'"),
    (H + "T: a : s0\n0.5 0.5 nan\n" + GOOD_TAIL, 7, "found 'nan'"),
    (H + "T: a : s0 : s0 inf\n" + GOOD_TAIL, 6, "expected a probability"),
    (H + "T: a : s0 : s0 1_0\n" + GOOD_TAIL, 6, "expected a probability"),
    (H + GOOD_TAIL + "T: a : s0 : s0 0.5\n", 8, "sum to 0.5"),
    (H + "T: * identity\nT: b : s1\n0.5 0.4 0.0\nO: * uniform\n", 7,
     "action 'b', from state 's1' sum to 0.9"),
    (H + "T: * : s0 identity\n", 6, "identity"),
    (H + "T: a identity\nO: * uniform\n", 7, "no T entry sets the row of action 'b', from "
                                              "state 's0'"),
    (H + "T: * identity\nO: * : s0 uniform\n", 7, "no O entry sets the row of action 'a', "
                                                  "reaching state 's1'"),
    (H + "T: * identity\nO: * : * : o0 0.7\n", 7, "O probabilities of action 'a', reaching "
                                                   "state 's0' sum to 0.7"),
    (H + GOOD_TAIL + "R: a 1.0\n", 8, "at least an action and a start state"),
    (H + GOOD_TAIL + "R: a : s0 : s0 : o2 1.0\n", 8, "unknown observation name 'o2'"),
    (H + GOOD_TAIL + "R: a : s0 : s0 : 5 1.0\n", 8, "observation index 5 is out of range"),
    (H + GOOD_TAIL + "R: a : s0 : s0\n1.0\n", 8, "expected 2 rewards"),
    (H + GOOD_TAIL + "R: a : s0\n1 2 3 4 5 6 7\n", 9, "found 7 tokens"),
    (H + GOOD_TAIL + "R: a : s0 : * : * 1e400\n", 8, "out of range"),
    (H + GOOD_TAIL + "R: a : s0 : * : * 1.0 2.0\n", 8, "extra token '2.0'"),
    (H + GOOD_TAIL + "R: a : s0 : * : * uniform\n", 8, "expected a reward"),
    (H + GOOD_TAIL + "E: s0\n", 8, "unexpected token 'E' after 'uniform'"),
    ("garbage\n" + H, 1, "expected a keyword"),
    (H + GOOD_TAIL + "R: a : s0 : * : * 1.0 garbage\n", 8, "extra token 'garbage'"),
    (H + GOOD_TAIL + "R: a : s0 : * : *\n\n  1.0 garbage\n", 10, "extra token 'garbage'"),
    (H.replace("observations: o0 o1\n", ""), 4, "missing header: no observations"),
    (H, 5, "no T:, O: or R: entries"),
    (H.replace("states: s0 s1 s2", "states: 99999999"), 3, "more than the supported"),
]


@pytest.mark.parametrize(("text", "line", "fragment"), MALFORMED,
                         ids=[f"{i}-{m[2][:30]}" for i, m in enumerate(MALFORMED)])
def test_malformed_input_names_the_line(text, line, fragment):
    with pytest.raises(ModelFileError) as info:
        parse_pomdp(text, source="bad.pomdp")
    message = str(info.value)
    assert info.value.line == line, message
    assert message.startswith(f"bad.pomdp:{line}: "), message
    assert fragment in message, message


def test_non_ascii_and_binary_bytes_are_refused(tmp_path):
    path = tmp_path / "bad.pomdp"
    path.write_bytes(TIGER.replace("tiger-right", "tigér").encode("utf-8"))
    with pytest.raises(ModelFileError, match=r"bad\.pomdp:4: states: 'tigÃ©r'"):
        read_pomdp(path)
    path.write_bytes(b"\x1f\x8b\x08garbage")
    with pytest.raises(ModelFileError, match="corrupt gzip"):
        read_pomdp(path)


# ---- property tests ----------------------------------------------------------------------------

_RESERVED_WORDS = {"discount", "values", "states", "actions", "observations", "start", "T", "O",
                   "R", "uniform", "identity", "reward", "cost", "include", "exclude", "reset"}
_names_strategy = st.from_regex(r"[A-Za-z][A-Za-z0-9_\-]{0,5}", fullmatch=True).filter(
    lambda n: n not in _RESERVED_WORDS)


@st.composite
def _names(draw, n: int) -> tuple[str, ...]:
    if draw(st.booleans()):
        return tuple(str(i) for i in range(n))
    return tuple(draw(st.lists(_names_strategy, min_size=n, max_size=n, unique=True)))


@st.composite
def _distribution(draw, n: int) -> np.ndarray:
    support = draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=n, unique=True))
    weights = draw(st.lists(st.floats(1e-6, 1.0), min_size=len(support), max_size=len(support)))
    row = np.zeros(n)
    row[support] = weights
    return row / row.sum()


@st.composite
def random_models(draw) -> TabularPOMDP:
    n_s, n_a, n_o = draw(st.integers(1, 6)), draw(st.integers(1, 4)), draw(st.integers(1, 4))
    transitions = tuple(
        sparse.csr_array(np.array([draw(_distribution(n_s)) for _ in range(n_s)]))
        for _ in range(n_a))
    observations = tuple(
        sparse.csr_array(np.array([draw(_distribution(n_o)) for _ in range(n_s)]))
        for _ in range(n_a))
    reward_values = st.one_of(st.just(0.0), st.floats(-1e6, 1e6),
                              st.floats(allow_nan=False, allow_infinity=False))
    rewards = np.array(draw(st.lists(reward_values, min_size=n_s * n_a,
                                     max_size=n_s * n_a))).reshape(n_s, n_a) + 0.0
    return TabularPOMDP(
        transitions=transitions,
        observations=observations,
        rewards=rewards,
        initial_belief=draw(_distribution(n_s)),
        discount=draw(st.floats(0.0, 1.0, exclude_max=True)),
        states=draw(_names(n_s)),
        actions=draw(_names(n_a)),
        observation_names=draw(_names(n_o)),
    )


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_models())
def test_random_models_round_trip_exactly(model):
    text = format_pomdp(model)
    again = parse_pomdp(text)
    assert_same_model(model, again)
    assert check_pomdp(again).ok


def _write_in_random_forms(model: TabularPOMDP, draw) -> str:
    """Text of ``model`` using a randomly chosen grammar form for every block."""
    n_s, n_o = model.n_states, model.n_observations
    s, a, o = model.states, model.actions, model.observation_names

    def ref(names: tuple[str, ...], i: int) -> str:
        return str(i) if draw(st.booleans()) else names[i]

    def nums(values) -> str:
        return " ".join(repr(float(v)) for v in values)

    lines = [f"discount: {float(model.discount)!r}", "values: cost",
             f"states: {' '.join(s) if s[0] != '0' else n_s}",
             f"actions: {' '.join(a) if a[0] != '0' else len(a)}",
             f"observations: {' '.join(o) if o[0] != '0' else n_o}",
             "start:", nums(model.initial_belief)]
    for key, mats, n_cols, cols in (("T", model.transitions, n_s, s),
                                    ("O", model.observations, n_o, o)):
        for ai, m in enumerate(mats):
            dense = m.toarray()
            form = draw(st.sampled_from(["matrix", "rows", "entries", "overwrite"]))
            if form == "matrix":
                lines.append(f"{key}: {ref(a, ai)}")
                lines.extend(nums(r) for r in dense)
            elif form == "rows":
                for si in range(n_s):
                    lines.append(f"{key}: {ref(a, ai)} : {ref(s, si)}\n{nums(dense[si])}")
            else:
                if form == "overwrite":  # garbage first, which later entries must replace
                    lines.append(f"{key}: {ref(a, ai)} uniform")
                    lines.append(f"{key}: {ref(a, ai)} : * : * 0.0")
                for si in range(n_s):
                    for ci in range(n_cols):
                        if dense[si, ci] != 0 or form == "overwrite":
                            lines.append(f"{key}: {ref(a, ai)} : {ref(s, si)} : "
                                         f"{ref(cols, ci)} {float(dense[si, ci])!r}")
    for ai in range(len(a)):
        for si in range(n_s):
            cost = float(-model.rewards[si, ai])
            lines.append(f"R: {ref(a, ai)} : {ref(s, si)} : * : * {cost!r}")
    return "\n".join(lines) + "\n"


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_models(), st.data())
def test_every_grammar_form_reads_the_same_model(model, data):
    text = _write_in_random_forms(model, data.draw)
    assert_same_model(parse_pomdp(text), model)


def test_lexer_quirks_star_without_spaces_leading_zeros_single_state_start():
    text = ("discount: 0.5\nvalues: reward\nstates: only\nactions: a b\nobservations: o\n"
            "start: only\n"
            "T:*:*:*1.0\nO:*:*:*1.0\nR:a:*:*:*-1\nR: 01 : 000 : * : * 2\n")
    m = parse_pomdp(text)
    assert m.initial_belief.tolist() == [1.0]
    assert m.rewards.tolist() == [[-1.0, 2.0]]
    assert parse_pomdp(text.replace("start: only", "start: 1")).initial_belief.tolist() == [1.0]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_models(), st.data())
def test_reward_reduction_matches_the_expectation_formula(model, data):
    n_s, n_a, n_o = model.n_states, model.n_actions, model.n_observations
    full = np.array(data.draw(st.lists(st.integers(-9, 9), min_size=n_a * n_s * n_s * n_o,
                                       max_size=n_a * n_s * n_s * n_o)), dtype=float)
    full = full.reshape(n_a, n_s, n_s, n_o)
    zero = TabularPOMDP(model.transitions, model.observations, np.zeros((n_s, n_a)),
                        model.initial_belief, model.discount, model.states, model.actions,
                        model.observation_names)
    lines = [format_pomdp(zero)]
    for a, s, sp, o in np.ndindex(full.shape):
        lines.append(f"R: {a} : {s} : {sp} : {o} {float(full[a, s, sp, o])!r}")
    parsed = parse_pomdp("\n".join(lines) + "\n")
    t, z = model.dense_transitions(), model.dense_observations()
    expected = np.einsum("ast,ato,asto->sa", t, z, full)
    assert np.allclose(parsed.rewards, expected, rtol=1e-12, atol=1e-12)


def test_mask_and_terminal_states_are_noted_but_not_written():
    model = parse_pomdp(TIGER)
    available = np.ones((2, 3), dtype=bool)
    available[0, 1] = False
    masked = TabularPOMDP(model.transitions, model.observations, model.rewards,
                          model.initial_belief, model.discount, model.states, model.actions,
                          model.observation_names, available=available)
    text = format_pomdp(masked)
    assert "action mask is not representable" in text
    again = parse_pomdp(text)
    assert again.available.all()
    assert_same_model(again, model)
