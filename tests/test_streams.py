"""Named random streams (:mod:`uascma.streams`) and the package's one SplitMix64.

A stream is a function of its master seed and its name path only: taking a new named stream
(a new consumer) leaves every other stream's draws as they were, wherever the consumers are
(the campaign's scenario draws, the flight's streams, the transition-matrix simulator's keys).
SplitMix64 is checked against published reference outputs of Vigna's ``splitmix64.c``.
"""

from __future__ import annotations

import numpy as np
import pytest

from uascma import streams
from uascma.errors import UascmaError
from uascma.streams import Stream, named, splitmix64_outputs, stream, stream_word

#: SplitMix64's first ten outputs for the seed 1477776061723855037, produced with Vigna's
#: reference C code (https://prng.di.unimi.it/splitmix64.c), as the ``reference`` test of the
#: rand_xoshiro crate records them (rust-random/rngs, ``rand_xoshiro/src/splitmix64.rs``).
REFERENCE_SEED = 1477776061723855037
REFERENCE_OUTPUTS = [
    1985237415132408290, 2979275885539914483, 13511426838097143398, 8488337342461049707,
    15141737807933549159, 17093170987380407015, 16389528042912955399, 13177319091862933652,
    10841969400225389492, 17094824097954834098,
]
#: and the first five for the seed 1234567, as the Rosetta Code task "Pseudo-random numbers/
#: Splitmix64" publishes them
ROSETTA_SEED = 1234567
ROSETTA_OUTPUTS = [6457827717110365317, 3203168211198807973, 9817491932198370423,
                   4593380528125082431, 16408922859458223821]


def test_splitmix64_gives_the_published_reference_outputs():
    assert splitmix64_outputs(REFERENCE_SEED, 10).tolist() == REFERENCE_OUTPUTS
    assert splitmix64_outputs(ROSETTA_SEED, 5).tolist() == ROSETTA_OUTPUTS


def test_compiled_splitmix64_is_the_same_function():
    step = streams.compiled()["splitmix64_next"]
    state = np.array([REFERENCE_SEED], dtype=np.uint64)
    assert [int(step(state)) for _ in range(10)] == REFERENCE_OUTPUTS
    to_unit = streams.compiled()["unit_double"]
    z = np.uint64(REFERENCE_OUTPUTS[0])
    assert to_unit(z) == streams.unit_double(z) == (REFERENCE_OUTPUTS[0] >> 11) / 2.0**53


def test_the_kernels_draw_from_the_one_splitmix64():
    # POMCP's generator: the reference sequence's outputs, as uniforms
    from uascma.pomdp.pomcp_kernel import COMPILED, next_uniform

    for draw in (next_uniform, COMPILED["next_uniform"]):
        state = np.array([REFERENCE_SEED], dtype=np.uint64)
        with np.errstate(over="ignore"):
            got = [draw(state) for _ in range(5)]
        assert got == [(z >> 11) / 2.0**53 for z in REFERENCE_OUTPUTS[:5]]
    # the transition-matrix simulator's counter hash: two SplitMix64 steps from the counter
    # state, the array path and the compiled one alike
    from uascma.tmat import simulator

    keys = simulator.run_keys(3)
    runs = np.array([0, 5, 2**20])
    state = ((runs.astype(np.uint64) << np.uint64(32)) + np.uint64(7)) ^ keys[1]
    expected = []
    for s in state.tolist():
        first = int(splitmix64_outputs(s, 1)[0])  # one step from the state
        expected.append((int(splitmix64_outputs(first, 1)[0]) >> 11) / 2.0**53)
    assert simulator.uniforms(keys, runs, 7, 1).tolist() == expected
    assert [simulator._uniform_one(keys, int(r), 7, 1) for r in runs] == expected


def test_a_stream_is_its_seed_and_name_path():
    a = stream(7, "flight", "wind").random(5)
    assert np.array_equal(a, stream(7, "flight", "wind").random(5))
    assert np.array_equal(a, Stream(7).child("flight").child("wind").generator().random(5))
    assert np.array_equal(a, named(7, "flight").child("wind").generator().random(5))
    for other in (stream(8, "flight", "wind"), stream(7, "flight", "gusts"),
                  stream(7, "wind", "flight"), stream(7, "flight"), stream(7, "flight", "wind",
                                                                          0)):
        assert not np.array_equal(a, other.random(5))
    # a name's type is part of it: the string "17" is not the integer 17
    assert stream_word(1, "run", 17) != stream_word(1, "run", "17")
    assert stream_word(1, "run", 17) == stream_word(1, "run", np.int64(17))
    assert 0 <= stream_word(1, "x") < 2**64
    assert 0 <= named(1, "x").integer(32) < 2**32
    assert str(named(1, "run", 17)) == "1/run/17"


def test_the_construction_is_the_documented_one():
    # spawn key: two 32-bit words per name (BLAKE2b-64 of the typed encoding, low word first)
    import hashlib

    def words(data: bytes) -> tuple[int, int]:
        w = int.from_bytes(hashlib.blake2b(data, digest_size=8,
                                           person=b"uascma.streams").digest(), "little")
        return w & 0xFFFFFFFF, w >> 32

    ss = named(2023, "campaign", "run", 17).seed_sequence()
    assert ss.entropy == 2023
    assert ss.spawn_key == (*words(b"scampaign"), *words(b"srun"), *words(b"i17"))
    ref = np.random.Generator(np.random.PCG64(np.random.SeedSequence(2023,
                                                                     spawn_key=ss.spawn_key)))
    assert np.array_equal(named(2023, "campaign", "run", 17).generator().random(3),
                          ref.random(3))


@pytest.mark.parametrize("bad", [-1, "7", 1.5, True])
def test_a_bad_seed_is_refused(bad):
    with pytest.raises((UascmaError, TypeError)):
        named(bad, "x")


@pytest.mark.parametrize("bad", [-3, 2.0, None, b"x", False])
def test_a_bad_name_is_refused(bad):
    with pytest.raises((UascmaError, TypeError)):
        named(1, "x", bad)


def test_adding_a_consumer_changes_no_other_draws():
    # the consumers of a run, drawn alone, then with a new consumer taken first and between
    names = ["flight-seed", "wind", "spall", "fade", "plan", "low-voltage"]
    run = named(2023, "campaign", "run", 41)

    def draws(order):
        return {n: run.child(n).generator().random(4).tolist() for n in order}

    alone = draws(names)
    with_new = draws(["a-new-consumer", *names[:3], "another-new-one", *names[3:]])
    assert all(with_new[n] == alone[n] for n in names)


def test_a_new_scenario_stream_leaves_the_scenario_as_it_was():
    # the campaign's scenario of a run, drawn as it is, and with one more consumer of the run's
    # stream drawing first: the same scenario
    from uascma.cma.scenarios import ScenarioDistribution, draw_scenario
    from uascma.hifi.diagnosis.faults import load_fault_config

    fc = load_fault_config()
    dist = ScenarioDistribution(low_voltage_probability=0.5)
    for run in range(20):
        s = named(5, "campaign", "run", run)
        first = draw_scenario(dist, "M", s, plan_duration_s={"a": 300.0, "b": 200.0},
                              n_rotors=6, fault_config=fc)
        s.child("a-new-consumer").generator().random(100)
        again = draw_scenario(dist, "M", s, plan_duration_s={"a": 300.0, "b": 200.0},
                              n_rotors=6, fault_config=fc)
        assert again == first
        # and one variable's distribution does not move another's draw
        other = draw_scenario(ScenarioDistribution(wind_speed_m_s=(0.1, 0.2),
                                                   low_voltage_probability=0.5), "M", s,
                              plan_duration_s={"a": 300.0, "b": 200.0}, n_rotors=6,
                              fault_config=fc)
        assert (other.seed, other.spall_rotor, other.spall_time_s, other.plan,
                other.low_voltage_time_s) == (first.seed, first.spall_rotor,
                                              first.spall_time_s, first.plan,
                                              first.low_voltage_time_s)


def test_the_simulators_purposes_are_named_streams():
    from uascma.tmat import simulator

    keys = simulator.run_keys(11)
    assert keys.tolist() == [named(11, "tmat", p).word() for p in simulator.PURPOSES]
    assert len(set(keys.tolist())) == len(simulator.PURPOSES)


def test_the_flight_streams_are_named():
    from uascma.hifi.diagnosis.faults import FaultMonitor, FaultPlan, load_fault_config
    from uascma.hifi.mission import FLIGHT_STREAMS, flight_stream

    assert flight_stream(9, "wind") == named(9, "flight", "wind")
    with pytest.raises(ValueError):
        flight_stream(9, "sensor")
    assert len({flight_stream(9, n).word() for n in FLIGHT_STREAMS}) == len(FLIGHT_STREAMS)
    mon = FaultMonitor(load_fault_config(), FaultPlan(), seed=flight_stream(9, "monitor"))
    assert mon.observation_seed == named(9, "flight", "monitor", "observations")
    assert np.array_equal(mon._rng_sensor.random(3),
                          stream(9, "flight", "monitor", "sensors").random(3))


CAMPAIGN = """
name = "streams"
simulator = "tmat"
policies = ["noop"]
p_obs = [0.9]
batteries = ["P"]
runs_per_cell = 40
master_seed = 3

[tmat]
steps = 20
runs_per_task = 20
"""


def _set_stored_streams(folder, value):
    import json
    import sqlite3

    db = sqlite3.connect(folder / "results.sqlite")
    with db:
        if value is None:
            db.execute("DELETE FROM meta WHERE key = 'streams'")
        else:
            db.execute("UPDATE meta SET value = ? WHERE key = 'streams'", (json.dumps(value),))
    db.close()


@pytest.mark.parametrize("stored", [None, "positional-0"])
def test_a_store_drawn_before_named_streams_is_refused_in_one_line(tmp_path, capsys, stored):
    from uascma.campaign import ResultStore
    from uascma.cli import main

    spec = tmp_path / "spec.toml"
    spec.write_text(CAMPAIGN)
    folder = tmp_path / "c"
    assert main(["campaign", "run", str(spec), "--out", str(folder)]) == 0
    with ResultStore(folder) as store:
        assert store.meta()["streams"] == streams.REVISION
        before = store.rows()
    _set_stored_streams(folder, stored)  # a store of before (no key), or of another derivation
    capsys.readouterr()
    assert main(["campaign", "run", str(spec), "--out", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("uascma: error: ") and "\n" not in err
    assert "random streams derived another way" in err and streams.REVISION in err
    assert "--force-new" in err
    with ResultStore(folder) as store:
        assert store.rows() == before  # nothing added, nothing removed
    # --force-new starts it again under named streams
    assert main(["campaign", "run", str(spec), "--out", str(folder), "--force-new"]) == 0
    with ResultStore(folder) as store:
        assert store.meta()["streams"] == streams.REVISION
