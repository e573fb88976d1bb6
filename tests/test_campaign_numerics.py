"""A campaign's store records the numerics fingerprint of the runs it holds and refuses to mix
runs computed under another one: on a resume, and from a Dask worker (docs/reproducibility.md)."""

from __future__ import annotations

import json
import platform
import sqlite3

import pytest

from uascma import numerics
from uascma.campaign import ResultStore, load_spec, run_campaign
from uascma.errors import UascmaError

SPEC = """
name = "numerics"
simulator = "tmat"
policies = ["noop", "true-mdp"]
p_obs = [0.9]
batteries = ["P"]
runs_per_cell = 40
master_seed = 3

[tmat]
steps = 30
runs_per_task = 20
"""


@pytest.fixture
def spec(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(SPEC)
    return load_spec(path)


def _rows(folder):
    with ResultStore(folder) as store:
        return list(store.rows())


def _set_stored_numerics(folder, value):
    db = sqlite3.connect(folder / "results.sqlite")
    with db:
        if value is None:
            db.execute("DELETE FROM meta WHERE key = 'numerics'")
        else:
            db.execute("UPDATE meta SET value = ? WHERE key = 'numerics'", (json.dumps(value),))
    db.close()


def test_the_store_records_the_fingerprint_and_a_resume_under_it_adds_nothing(tmp_path, spec):
    run_campaign(spec, tmp_path / "c")
    with ResultStore(tmp_path / "c") as store:
        assert store.meta()["numerics"] == numerics.fingerprint()
    before = _rows(tmp_path / "c")
    run_campaign(spec, tmp_path / "c")  # the same fingerprint: resumes (nothing left to run)
    assert _rows(tmp_path / "c") == before


def test_a_resume_under_other_numerics_is_refused_naming_the_difference(tmp_path, spec):
    run_campaign(spec, tmp_path / "c")
    before = _rows(tmp_path / "c")
    other = dict(numerics.fingerprint(), numpy_dispatch=["X86_V3", "X86_V4"], numba="0.1")
    _set_stored_numerics(tmp_path / "c", other)
    with pytest.raises(UascmaError) as err:
        run_campaign(spec, tmp_path / "c")
    message = str(err.value)
    assert "other numerics" in message and "numpy_dispatch" in message and "numba" in message
    assert "\n" not in message
    assert _rows(tmp_path / "c") == before  # nothing added, nothing removed


def test_a_store_from_before_fingerprints_resumes_and_records_ours(tmp_path, spec):
    run_campaign(spec, tmp_path / "c")
    _set_stored_numerics(tmp_path / "c", None)
    run_campaign(spec, tmp_path / "c")
    with ResultStore(tmp_path / "c") as store:
        assert store.meta()["numerics"] == numerics.fingerprint()


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"),
                    reason="forces OpenBLAS's x86 kernel set Prescott on the worker")
def test_a_dask_worker_under_other_numerics_is_refused_before_its_results_are_stored(
        tmp_path, spec, monkeypatch):
    pytest.importorskip("distributed")
    from dask.distributed import LocalCluster

    # a worker whose BLAS runs other kernels (SSE3's, which every x86-64 CPU has): its results
    # could differ in the last bits, and its fingerprint says so. This process's fingerprint is
    # fixed already (its NumPy is loaded); the worker processes, started fresh, inherit the
    # variable and load their NumPy under it
    assert numerics.fingerprint()["blas_core"] != "Katmai"
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Prescott")  # reported by OpenBLAS as Katmai
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        with pytest.raises(UascmaError) as err:
            run_campaign(spec, tmp_path / "c", scheduler=cluster.scheduler_address)
    message = str(err.value)
    assert "Dask worker" in message and "blas_core" in message and "Katmai" in message
    assert _rows(tmp_path / "c") == []
