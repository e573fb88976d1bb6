"""The observation model learned from flights: ``uascma calibrate --observations``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uascma.campaign.store import ResultStore
from uascma.model.observations import (
    MOTOR_CONDITIONS,
    ObservationModel,
    ObservationModelError,
    factor_counts,
    load_observation_model,
    paper_matrix_check,
)
from uascma.model.pomdp import OBSERVATION_NAMES, build_cma_pomdp, observation_matrix
from uascma.model.states import END_STATES, STATE_NAMES

TRANSIENT = [s for s, n in enumerate(STATE_NAMES) if n not in END_STATES]

#: a known, asymmetric truth: the motor reading misses a spall more often than it false-alarms,
#: RM is read optimistically more often than pessimistically
TRUE_MOTOR = np.array([[0.02, 0.98, 0.0],   # NF: false alarm 2 %
                       [0.75, 0.25, 0.0],   # SF|MM0: missed 25 %
                       [0.10, 0.90, 0.0],   # SF|MM1
                       [0.0, 0.0, 1.0]])    # JF
TRUE_RM = np.array([[0.80, 0.20],            # RM0 read RM1 20 %
                    [0.03, 0.97]])


def _truth_matrix() -> np.ndarray:
    from uascma.model.observations import _matrix

    return _matrix(TRUE_MOTOR, TRUE_RM)


def _draw_counts(n_per_state: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    obs = _truth_matrix()
    counts = np.zeros((len(STATE_NAMES), len(OBSERVATION_NAMES)), dtype=np.int64)
    for s in TRANSIENT:
        counts[s] = rng.multinomial(n_per_state, obs[s])
    return counts


def test_the_assembly_is_the_papers_matrix():
    for p in (1.0, 0.9, 0.7, 0.6):
        np.testing.assert_allclose(paper_matrix_check(p), observation_matrix(p), atol=1e-15)


def test_learned_model_recovers_a_known_matrix_within_its_intervals():
    counts = _draw_counts(40)
    model = ObservationModel.from_counts(counts, prior_strength=2.0, prior_p_obs=0.9)
    for est, truth in ((model.motor, TRUE_MOTOR), (model.rm, TRUE_RM)):
        lo, hi = est.credible_interval(0.999)
        assert np.all((lo - 1e-12 <= truth) & (truth <= hi + 1e-12)), est.name
        # and the intervals are informative at this sample size
        assert np.max(hi - lo) < 0.15
    np.testing.assert_allclose(model.matrix(), _truth_matrix(), atol=0.05)
    acc = model.effective_accuracies()
    assert acc["MotorObs|SF|MM0"]["p_right"] == pytest.approx(0.75, abs=0.05)
    assert acc["MotorObs|NF"]["readings"]["MM0"] == pytest.approx(0.02, abs=0.02)


def test_95_percent_intervals_cover_about_95_percent():
    """Coverage over repeated draws: the central 95 % intervals of the Beta marginals hold the
    true entry in about 95 % of the data sets (wide tolerance: 60 sets x 10 entries)."""
    hits, total = 0, 0
    for seed in range(60):
        model = ObservationModel.from_counts(_draw_counts(3, seed), prior_strength=0.5)
        for est, truth in ((model.motor, TRUE_MOTOR[:3, :2]), (model.rm, TRUE_RM)):
            lo, hi = est.credible_interval(0.95)
            lo, hi = lo[: truth.shape[0], : truth.shape[1]], hi[: truth.shape[0], : truth.shape[1]]
            hits += int(np.sum((lo <= truth) & (truth <= hi)))
            total += truth.size
    assert 0.88 <= hits / total <= 0.99


def test_factor_counts_marginalise_the_joint():
    counts = _draw_counts(5)
    motor, rm, fs = factor_counts(counts)
    assert motor.sum() == rm.sum() == fs.sum() == counts.sum()
    assert np.all(fs == np.diag(np.diag(fs)))  # FS is exact in the data drawn
    assert motor[MOTOR_CONDITIONS.index("JF"), :2].sum() == 0


def test_file_round_trip_and_pomdp(tmp_path):
    model = ObservationModel.from_counts(_draw_counts(10))
    path = model.save(tmp_path / "obs.npz")
    obs = load_observation_model(path)
    np.testing.assert_array_equal(obs, model.matrix())
    pomdp = build_cma_pomdp(p_obs=1.0, observation_model=obs)
    np.testing.assert_allclose(pomdp.observations[0].toarray(), obs)
    # the paper's own matrix through this door is the paper's POMDP
    a = build_cma_pomdp(p_obs=0.8)
    b = build_cma_pomdp(p_obs=1.0, observation_model=observation_matrix(0.8))
    np.testing.assert_array_equal(a.observations[2].toarray(), b.observations[2].toarray())


def test_bad_files_are_one_error(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ObservationModelError, match=r"bad\.npz"):
        load_observation_model(bad)
    other = tmp_path / "other.npz"
    np.savez(other, format=np.array("uascma-observation-model-1"),
             matrix=np.full((112, 18), 0.5))
    with pytest.raises(ObservationModelError, match="not a distribution"):
        load_observation_model(other)


def _store_with_observations(folder, counts) -> None:
    rows = []
    nz = np.argwhere(counts > 0)
    obs = [(int(s), int(o), int(counts[s, o])) for s, o in nz]
    half = len(obs) // 2
    for run, part in enumerate((obs[:half], obs[half:])):
        rows.append({"run": run, "policy": "noop", "p_obs": 1.0, "battery": "G",
                     "status": "ok", "observations": part})
    with ResultStore(folder) as store:
        store.set_meta({"spec": {"name": "t"}})
        store.add_runs("noop|1|G", rows)
        np.testing.assert_array_equal(store.observation_counts(112, 18), counts)
        store.remove_runs("noop|1|G", [1])
        assert store.observation_counts(112, 18).sum() == sum(n for *_, n in obs[:half])
        store.add_runs("noop|1|G", rows[1:])


def test_cli_calibrate_observations_then_solve(tmp_path, capsys):
    from uascma.cli import main

    counts = _draw_counts(30)
    _store_with_observations(tmp_path / "camp", counts)
    out = tmp_path / "obs.npz"
    assert main(["calibrate", "--observations", str(tmp_path / "camp"), "--out", str(out),
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["observations"] == int(counts.sum())
    # the CLI writes and reports what the library estimates from the same counts
    lib = ObservationModel.from_counts(counts, prior_strength=2.0, prior_p_obs=0.9)
    assert doc["factors"] == json.loads(json.dumps(lib.effective_accuracies()))
    np.testing.assert_array_equal(load_observation_model(out), lib.matrix())
    assert main(["solve", "pomdp", "--observation-model", str(out), "--solver", "qmdp",
                 "--json"]) == 0
    assert "lower" in json.loads(capsys.readouterr().out)


def test_cli_calibrate_observations_errors(tmp_path, capsys):
    from uascma.cli import main

    with ResultStore(tmp_path / "empty") as store:
        store.set_meta({"spec": {"name": "t"}})
    assert main(["calibrate", "--observations", str(tmp_path / "empty"), "--out",
                 str(tmp_path / "o.npz")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no observations" in err[0]
    assert not (tmp_path / "o.npz").exists()
    assert main(["calibrate", "--observations", str(tmp_path / "empty"), "--out",
                 str(tmp_path / "o.toml")]) == 2
    assert ".npz" in capsys.readouterr().err


def test_campaign_spec_observation_keys(tmp_path):
    from uascma.campaign.spec import load_spec, parse_spec
    from uascma.configio import packaged_config_path
    from uascma.errors import ConfigError

    hifi = {"wind_speed_m_s": [2.0, 8.0], "wind_from_deg": [0.0, 360.0],
            "medium_fades": ["capacity", "power"], "runs_per_task": 1}
    base = {"simulator": "hifi", "policies": ["noop"], "p_obs": [1.0], "batteries": ["G"],
            "runs_per_cell": 1, "master_seed": 1, "hifi": hifi}
    plain = parse_spec(base)
    # absent: the fault config's [abstraction] observation (synthetic in the packaged one)
    assert plain.hifi.observation is None and plain.observation_model is None
    # a spec without the new keys keeps its digest: the keys are absent from its content
    assert "observation" not in plain.as_dict()["hifi"]
    assert "observation_model" not in plain.as_dict()
    est = parse_spec({**base, "policies": ["map-mdp"],
                      "hifi": {**hifi, "observation": "estimated"},
                      "observation_model": "m.npz"}, path=str(tmp_path / "s.toml"))
    assert est.hifi.observation == "estimated"
    assert est.observation_model == str(tmp_path / "m.npz")
    assert est.digest != plain.digest
    assert parse_spec(est.to_mapping(), path=str(tmp_path / "s.toml")) == est
    for bad, key in (({"hifi": {**hifi, "observation": "noisy"}}, "hifi.observation"),
                     ({"observation_model": 3}, "observation_model")):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            parse_spec({**base, **bad})
    for name in ("observations-synthetic", "observations-learned", "observations-calibration"):
        spec = load_spec(packaged_config_path(f"campaigns/{name}.toml"))
        assert spec.hifi.observation == "estimated"
