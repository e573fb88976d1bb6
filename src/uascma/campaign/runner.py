"""Running a campaign: tasks, workers (local process pool or Dask), resume, progress.

The campaign is cut into *tasks*, each a run range of one cell (``runs_per_task`` runs). The
cut depends only on the spec, and every run draws its randomness from the master seed and its own
index (``uascma.tmat.simulator``; for the high-fidelity simulator, :func:`run_generator`), so the
table is the same whether the tasks run in one process, in a pool of any size, on a Dask cluster,
or across a kill and a resume.

The coordinating process writes each finished task to the store in one transaction; a rerun skips
the tasks already stored. A task that raises is stored with its traceback (status ``error``)
and the campaign goes on.
"""

from __future__ import annotations

import os
import sys
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from uascma import __version__
from uascma.campaign.spec import CampaignSpec
from uascma.campaign.store import ResultStore
from uascma.configio import packaged_config_path, read_toml_bytes
from uascma.errors import UascmaError
from uascma.lock import FolderLock
from uascma.model.config import load_model_config
from uascma.model.observations import load_observation_model
from uascma.model.pomdp import build_cma_pomdp
from uascma.policies import PolicySettings, make_policy
from uascma.policies.build import default_cache_dir
from uascma.tmat.simulator import TransitionMatrixSimulator
from uascma.validate import check_size


@dataclass(frozen=True)
class Task:
    """A run range of one cell."""

    policy: str
    p_obs: float
    battery: str
    first_run: int
    runs: int

    @property
    def cell(self) -> str:
        return f"{self.policy}|{self.p_obs:g}|{self.battery}"


def campaign_tasks(spec: CampaignSpec) -> list[Task]:
    """Every task of the campaign, in a fixed order."""
    tasks = []
    for battery in spec.batteries:
        for p in spec.p_obs:
            for policy in spec.policies:
                for lo in range(0, spec.runs_per_cell, spec.task_size):
                    tasks.append(Task(policy, p, battery, lo,
                                      min(spec.task_size, spec.runs_per_cell - lo)))
    return tasks


def _policy_settings(spec: CampaignSpec, folder: Path):
    """How the campaign's POMDP policies are solved; ``folder`` keeps them (``policies/``)."""

    pomcp = {} if spec.pomcp is None else spec.pomcp.policy_settings()
    return PolicySettings(sarsop_precision=spec.sarsop_precision,
                          sarsop_timeout=spec.sarsop_timeout_s, cache_dir=folder, **pomcp)


def run_task(spec: CampaignSpec, folder: str, task: Task) -> list[dict[str, Any]]:
    """Simulate one task; returns one row per run (status ``error`` rows if it raised).

    ``folder``: where the solved policies are kept (the campaign folder, or the folder given as
    ``policy_cache`` to :func:`run_campaign`).
    """
    from threadpoolctl import threadpool_limits

    try:
        # One BLAS thread: a worker is one core's worth of work, and OpenBLAS's threads on the
        # simulators' small matrices cost more than they give (BENCHMARKS.md, campaigns).
        with threadpool_limits(limits=1, user_api="blas"):
            if spec.simulator == "hifi":
                return _simulate_hifi(spec, Path(folder), task)
            return _simulate_tmat(spec, Path(folder), task)
    except Exception:  # a run that raises is recorded, and the campaign goes on
        tb = traceback.format_exc()
        return [{"run": task.first_run + i, "policy": task.policy, "p_obs": task.p_obs,
                 "battery": task.battery, "status": "error", "error": tb}
                for i in range(task.runs)]


_CACHE: dict[tuple, tuple] = {}
#: cells a worker keeps built (a cell's arrays take about 0.5 MB)
_CACHE_CELLS = 128


def _simulate_tmat(spec: CampaignSpec, folder: Path, task: Task) -> list[dict[str, Any]]:
    key = (spec.digest, task.policy, task.p_obs, task.battery)
    if key not in _CACHE:  # a worker builds each cell's model and policy once
        if len(_CACHE) >= _CACHE_CELLS:
            _CACHE.pop(next(iter(_CACHE)))
        config = load_model_config(spec.model_config)
        om = _observation_model(spec)
        policy = make_policy(task.policy, p_obs=task.p_obs, battery=task.battery, config=config,
                             settings=_policy_settings(spec, folder), observation_model=om)
        sim = TransitionMatrixSimulator(build_cma_pomdp(config, p_obs=task.p_obs,
                                                        battery=task.battery,
                                                        observation_model=om))
        _CACHE[key] = (policy, sim)
    policy, sim = _CACHE[key]
    r = sim.simulate(policy, runs=task.runs, steps=spec.steps, seed=spec.master_seed,
                     first_run=task.first_run)
    return [{"run": int(r.run[i]), "policy": task.policy, "p_obs": task.p_obs,
             "battery": task.battery, "status": "ok",
             "completed_original": int(r.completed_original[i]),
             "landed_emergency": int(r.landed_emergency[i]), "terminated": int(r.terminated[i]),
             "failed": int(r.failed[i]), "safe": int(r.safe[i]), "steps": int(r.steps[i]),
             "reward": float(r.reward[i]), "p_minmax": float(r.p_minmax[i]), "error": None}
            for i in range(len(r))]


def run_generator(spec: CampaignSpec, run: int) -> np.random.Generator:
    """The generator a high-fidelity run draws its scenario from: a function of the master seed
    and the run index only, so that every policy, P_o and battery health flies run ``run`` in
    the same wind, with the same fault draw (common random numbers)."""
    return np.random.default_rng(np.random.SeedSequence([spec.master_seed, run]))


_HIFI: dict[tuple, Any] = {}


def _hifi_setup(spec: CampaignSpec):
    """The configs, scenario distribution and mission every flight shares
    (:class:`uascma.cma.scenarios.CampaignFlights`), loaded once per process."""
    key = (spec.digest,)
    if key not in _HIFI:
        from uascma.cma.scenarios import CampaignFlights

        _HIFI.clear()
        _HIFI[key] = CampaignFlights.load(spec.hifi)
    return _HIFI[key]


def _simulate_hifi(spec: CampaignSpec, folder: Path, task: Task) -> list[dict[str, Any]]:
    flights = _hifi_setup(spec)
    policy, pomdp = _cell_policy(spec, folder, task)
    rows = []
    for run in range(task.first_run, task.first_run + task.runs):
        scenario = flights.draw(task.battery, run_generator(spec, run))
        try:
            out = flights.fly(policy, pomdp, scenario, p_obs=task.p_obs,
                              cache_dir=_landpract_cache())
        except Exception:  # this flight raised: record it, fly the task's other runs
            out = {"status": "error", "error": traceback.format_exc(),
                   "extra": {"scenario": scenario.as_dict()}}
        rows.append({"run": run, "policy": task.policy, "p_obs": task.p_obs,
                     "battery": task.battery, "status": "ok", "error": None, **out})
    return rows


def _landpract_cache() -> Path:
    """Where LandPract databases are kept: the user's uascma cache (``$UASCMA_CACHE_DIR``). A
    database is named by the hash of everything it is built from, so campaigns share it."""

    return default_cache_dir()


def _cell_policy(spec: CampaignSpec, folder: Path, task: Task):
    """The cell's policy and the POMDP it was made for (built once per worker)."""

    key = ("hifi", spec.digest, task.policy, task.p_obs, task.battery)
    if key not in _CACHE:
        if len(_CACHE) >= _CACHE_CELLS:
            _CACHE.pop(next(iter(_CACHE)))
        config = load_model_config(spec.model_config)
        om = _observation_model(spec)
        policy = make_policy(task.policy, p_obs=task.p_obs, battery=task.battery, config=config,
                             settings=_policy_settings(spec, folder), observation_model=om)
        _CACHE[key] = (policy, build_cma_pomdp(config, p_obs=task.p_obs, battery=task.battery,
                                               observation_model=om))
    return _CACHE[key]


def _observation_model(spec: CampaignSpec):
    """The learned observation matrix of the spec's ``observation_model``, or None."""
    if spec.observation_model is None:
        return None

    return load_observation_model(spec.observation_model)


def _prepare(spec: CampaignSpec, folder: Path, log: Callable[[str], None]) -> None:
    """Solve the POMDP policies once, here, so that workers only load them from the cache; for a
    high-fidelity campaign also build the LandPract database (the first time, ~16 s)."""

    if spec.simulator == "hifi":
        log(f"LandPract database (cached in {_landpract_cache()})")
        _hifi_setup(spec).prepare(_landpract_cache())
    if "pomdp" not in spec.policies:
        return
    config = load_model_config(spec.model_config)
    cells = [(b, p) for b in spec.batteries for p in spec.p_obs]
    for i, (battery, p) in enumerate(cells, 1):
        log(f"POMDP policy {i}/{len(cells)}: SARSOP at P_o {p:g}, battery {battery} (solved "
            f"once, cached in {folder / 'policies'})")
        make_policy("pomdp", p_obs=p, battery=battery, config=config,
                    settings=_policy_settings(spec, folder),
                    observation_model=_observation_model(spec))


def open_campaign(spec: CampaignSpec, folder: str | Path, *, force_new: bool = False
                  ) -> ResultStore:
    """Open (or create) the campaign folder; refuse a changed spec unless ``force_new``."""

    store = ResultStore(folder)
    meta = store.meta()
    config = load_model_config(spec.model_config)
    if meta and not force_new and meta.get("spec_digest") != spec.digest:
        store.close()
        raise UascmaError(f"{folder} holds a campaign with a different spec "
                          f"({meta.get('spec', {}).get('name', '?')!r}); use --force-new to "
                          "discard it and start again, or another --out folder")
    if meta and not force_new and meta.get("config_sha256") != config.sha256:
        store.close()
        raise UascmaError(f"{folder}: the model config changed since the campaign started; "
                          "use --force-new to start again")
    simulator_sha = _simulator_configs_sha256(spec)
    if meta and not force_new and meta.get("simulator_configs_sha256") != simulator_sha:
        store.close()
        raise UascmaError(f"{folder}: the simulator's configs (hifi, faults, landing) changed "
                          "since the campaign started; use --force-new to start again")
    om_sha = _observation_model_sha256(spec)
    if meta and not force_new and meta.get("observation_model_sha256") != om_sha:
        store.close()
        raise UascmaError(f"{folder}: the observation model {spec.observation_model} changed "
                          "since the campaign started; use --force-new to start again")
    if force_new:
        store.clear()
    meta_new = {"spec": spec.to_mapping(), "spec_digest": spec.digest, "version": __version__,
                "config_sha256": config.sha256, "simulator_configs_sha256": simulator_sha}
    if om_sha is not None:
        meta_new["observation_model_sha256"] = om_sha
    store.set_meta(meta_new)
    return store


def _observation_model_sha256(spec: CampaignSpec) -> str | None:
    """SHA-256 of the spec's observation model file (None without one), read a chunk at a
    time; a FIFO, device or folder is refused (:func:`uascma.io.file_sha256`)."""
    from uascma.errors import ModelFileError
    from uascma.io import file_sha256

    if spec.observation_model is None:
        return None
    return file_sha256(spec.observation_model, what="observation model", error=ModelFileError)


def _simulator_configs_sha256(spec: CampaignSpec) -> str | None:
    """SHA-256 over the bytes of the high-fidelity simulator's three configs (None for tmat)."""
    import hashlib


    if spec.hifi is None:
        return None
    h = hashlib.sha256()
    for path, default in ((spec.hifi.config, "hifi.toml"), (spec.hifi.fault_config, "faults.toml"),
                          (spec.hifi.landing_config, "landing.toml")):
        h.update(read_toml_bytes(path or packaged_config_path(default))[1])
    return h.hexdigest()


def run_campaign(spec: CampaignSpec, folder: str | Path, *, workers: int = 1,
                 scheduler: str | None = None, dask_local: int | None = None,
                 force_new: bool = False,
                 progress: Callable[[int, int], None] | None = None,
                 policy_cache: str | Path | None = None,
                 log: Callable[[str], None] | None = None) -> dict[str, int]:
    """Run or resume a campaign; returns counts of tasks run and skipped.

    Args:
        workers: local worker processes (1: in this process).
        scheduler: address of an existing Dask scheduler (``tcp://host:port``).
        dask_local: start a Dask LocalCluster with this many workers.
        progress: called as ``progress(done_tasks, total_tasks)`` after each task.
        policy_cache: folder of solved policies (``policies/``) shared with other campaigns;
            default the campaign folder.
        log: gets a line before each slow preparation (a POMDP solve, the LandPract database).
    """
    folder = Path(folder)
    policy_dir = Path(policy_cache) if policy_cache is not None else folder
    check_campaign_size(spec)
    check_configs(spec)
    # one writing run per folder: held until this function returns or the process dies
    with FolderLock(folder, what="campaign folder"):
        return _run_locked(spec, folder, policy_dir, workers, scheduler, dask_local, force_new,
                           progress, log)


def check_configs(spec: CampaignSpec) -> None:
    """Load every config the campaign's runs read (the model config; for a high-fidelity
    campaign the simulator, fault and landing configs), so that a bad one is one
    :class:`~uascma.errors.ConfigError` before anything is written in the campaign folder."""

    load_model_config(spec.model_config)
    if spec.hifi is not None:
        from uascma.cma.scenarios import check_campaign_configs

        check_campaign_configs(spec.hifi)


def check_campaign_size(spec: CampaignSpec) -> None:
    """Refuse a campaign whose bookkeeping cannot fit the memory budget: its task list (about
    200 bytes a task) and the set of stored runs a resume reads (about 120 bytes a run)."""
    cells = len(spec.policies) * len(spec.p_obs) * len(spec.batteries)
    tasks = cells * -(-spec.runs_per_cell // spec.task_size)
    check_size(f"campaign {spec.name!r}: {tasks:,} tasks", tasks, 200)
    check_size(f"campaign {spec.name!r}: {cells} cells x {spec.runs_per_cell:,} runs",
               cells * spec.runs_per_cell, 120)
    if spec.simulator == "tmat":
        # a task keeps its runs' records and per-step working arrays: ~100 bytes a run-step
        check_size(f"campaign {spec.name!r}: a task of {spec.task_size:,} runs x "
                   f"{spec.steps:,} steps", spec.task_size * min(spec.steps, 1000), 100)


def _run_locked(spec, folder, policy_dir, workers, scheduler, dask_local, force_new, progress,
                log) -> dict[str, int]:
    store = open_campaign(spec, folder, force_new=force_new)
    try:
        done = store.done_runs()
        tasks = campaign_tasks(spec)
        todo = [t for t in tasks if (t.cell, t.first_run) not in done]
        skipped = len(tasks) - len(todo)
        if progress:
            progress(skipped, len(tasks))
        if todo:
            _prepare(spec, policy_dir, log or (lambda line: None))
        count = skipped
        for task, rows in _execute(spec, policy_dir, todo, workers, scheduler, dask_local):
            store.add_runs(task.cell, rows)
            count += 1
            if progress:
                progress(count, len(tasks))
        return {"tasks": len(tasks), "run": len(todo), "skipped": skipped}
    finally:
        store.close()


def _execute(spec: CampaignSpec, folder: Path, tasks: list[Task], workers: int,
             scheduler: str | None, dask_local: int | None) -> Iterator[tuple[Task, list]]:
    yield from execute_tasks(partial(run_task, spec, str(folder)), tasks, workers=workers,
                             scheduler=scheduler, dask_local=dask_local)


def execute_tasks(fn: Callable[[Any], Any], tasks: list, *, workers: int = 1,
                  scheduler: str | None = None, dask_local: int | None = None
                  ) -> Iterator[tuple[Any, Any]]:
    """Yield ``(task, fn(task))`` as tasks finish: in this process (``workers`` 1), in a local
    process pool, or on Dask (an existing ``scheduler`` or a LocalCluster of ``dask_local``
    workers). ``fn`` must be picklable (a module-level function or a ``partial`` of one); any
    campaign-like job (the robustness sweep) runs through here."""
    if not tasks:
        return
    if scheduler or dask_local:
        yield from _execute_dask(fn, tasks, scheduler, dask_local)
        return
    workers = min(workers, len(tasks))  # never more processes than tasks
    if workers <= 1:
        for task in tasks:
            yield task, fn(task)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            pending: dict[Future, Any] = {}
            queue = iter(tasks)
            for task in queue:  # keep a bounded number of tasks in flight
                pending[pool.submit(fn, task)] = task
                if len(pending) >= 2 * workers:
                    break
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    task = pending.pop(future)
                    yield task, future.result()
                    nxt = next(queue, None)
                    if nxt is not None:
                        pending[pool.submit(fn, nxt)] = nxt


def _execute_dask(fn, tasks, scheduler, dask_local):
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise UascmaError("Dask is not installed: pip install 'uascma[dask]'") from None
    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="10s")
    else:
        cluster = LocalCluster(n_workers=dask_local, threads_per_worker=1,
                               host="127.0.0.1", dashboard_address="127.0.0.1:0",
                               processes=True)
        client = Client(cluster)
        print(f"Dask dashboard: {client.dashboard_link}", file=sys.stderr)
    try:
        futures = {client.submit(fn, t, pure=False): t for t in tasks}
        for future in as_completed(futures):
            yield futures[future], future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def default_workers() -> int:
    """The local worker count by default: the machine's cores."""
    return max(1, os.cpu_count() or 1)
