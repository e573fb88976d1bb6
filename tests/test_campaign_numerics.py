"""A campaign's store records the numerics fingerprint of the runs it holds and refuses to mix
runs computed under another one: on a resume, and from a Dask worker (docs/reproducibility.md)."""

from __future__ import annotations

import json
import os
import platform
import sqlite3
import subprocess
import sys

import pytest

from uascma import numerics
from uascma.campaign import ResultStore, load_spec, run_campaign
from uascma.errors import UascmaError

#: generous bound on starting a worker (only to never hang the suite)
PATIENCE_S = 120.0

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
        tmp_path, spec):
    distributed = pytest.importorskip("distributed")

    # a worker whose BLAS runs other kernels (SSE3's, which every x86-64 CPU has): its results
    # could differ in the last bits, and its fingerprint says so. The variable must be in the
    # worker process's environment before it imports NumPy (a nanny's pre-spawn environment
    # does not replace a value the parent already has), so the worker is a `dask worker`
    # process of its own
    env = dict(os.environ, OPENBLAS_CORETYPE="Prescott")
    with distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp://",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        worker = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", cluster.scheduler_address,
             "--no-nanny", "--nthreads", "1", "--host", "127.0.0.1",
             "--dashboard-address", "127.0.0.1:0"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            with distributed.Client(cluster.scheduler_address, timeout=PATIENCE_S) as client:
                client.wait_for_workers(1, timeout=PATIENCE_S)
            with pytest.raises(UascmaError) as err:
                run_campaign(spec, tmp_path / "c", scheduler=cluster.scheduler_address)
        finally:
            worker.kill()
            worker.wait(PATIENCE_S)
    message = str(err.value)
    assert "Dask worker" in message and "blas_core" in message
    assert _rows(tmp_path / "c") == []
