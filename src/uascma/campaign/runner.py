"""Running a campaign: tasks, workers (local process pool or Dask), resume, progress.

The campaign is cut into *tasks*, each a run range of one cell (``runs_per_task`` runs). The
cut depends only on the spec, and every run draws its randomness from the master seed and its own
index (``uascma.tmat.simulator``; for the high-fidelity simulator, :func:`run_stream`), so the
table is the same whether the tasks run in one process, in a pool of any size, on a Dask cluster,
or across a kill and a resume.

The coordinating process writes each finished task to the store in one transaction; a rerun skips
the tasks already stored. A task that raises is stored with its traceback (status ``error``)
and the campaign goes on.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Generator, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from uascma import __version__, numerics
from uascma.campaign.spec import CampaignSpec
from uascma.campaign.store import ResultStore, cell_name, runs_within, spec_cells
from uascma.configio import packaged_config_path, read_toml_bytes
from uascma.errors import UascmaError, one_line
from uascma.lock import FolderLock
from uascma.model.config import load_model_config
from uascma.model.observations import load_observation_model
from uascma.model.pomdp import build_cma_pomdp
from uascma.names import (
    DEFAULT_CONNECT_TIMEOUT_S,
    DEFAULT_NO_WORKER_TIMEOUT_S,
    POLICY_SETTINGS,
    policies_taking,
)
from uascma.policies import Policy, PolicySettings, make_policy
from uascma.policies.build import default_cache_dir
from uascma.pomdp.tabular import TabularPOMDP
from uascma.progress import ProgressCallback, report
from uascma.streams import REVISION as STREAMS_REVISION
from uascma.streams import Stream, named
from uascma.tmat.simulator import TransitionMatrixSimulator
from uascma.validate import check_size

logger = logging.getLogger(__name__)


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
        return cell_name(self.policy, self.p_obs, self.battery)

    @property
    def run_range(self) -> range:
        """The run indices of the task."""
        return range(self.first_run, self.first_run + self.runs)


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
    policy, sim = _cell(spec, folder, task, TransitionMatrixSimulator)
    r = sim.simulate(policy, runs=task.runs, steps=spec.steps, seed=spec.master_seed,
                     first_run=task.first_run)
    return [{"run": int(r.run[i]), "policy": task.policy, "p_obs": task.p_obs,
             "battery": task.battery, "status": "ok",
             "completed_original": int(r.completed_original[i]),
             "landed_emergency": int(r.landed_emergency[i]), "terminated": int(r.terminated[i]),
             "failed": int(r.failed[i]), "safe": int(r.safe[i]), "no_failure": int(r.no_failure[i]),
             "steps": int(r.steps[i]),
             "reward": float(r.reward[i]), "p_minmax": float(r.p_minmax[i]), "error": None}
            for i in range(len(r))]


def run_stream(spec: CampaignSpec, run: int) -> Stream:
    """The stream a high-fidelity run draws its scenario from, the named stream ``(master seed,
    "campaign", "run", run)`` (:mod:`uascma.streams`): a function of the master seed and the
    run index only, so that every policy, P_o and battery health flies run ``run`` in the same
    wind, with the same fault draw (common random numbers)."""
    return named(spec.master_seed, "campaign", "run", int(run))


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
    policy, pomdp = _cell(spec, folder, task, lambda pomdp: pomdp)
    rows = []
    for run in range(task.first_run, task.first_run + task.runs):
        scenario = flights.draw(task.battery, run_stream(spec, run))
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


def _cell(spec: CampaignSpec, folder: Path, task: Task, simulator: Callable[[TabularPOMDP], Any]
          ) -> tuple[Policy, Any]:
    """The cell's policy and ``simulator`` of the POMDP it was made for (the POMDP itself for
    ``lambda pomdp: pomdp``): a worker builds each cell's model and policy once."""

    key = (spec.simulator, spec.digest, task.policy, task.p_obs, task.battery)
    if key not in _CACHE:
        if len(_CACHE) >= _CACHE_CELLS:
            _CACHE.pop(next(iter(_CACHE)))
        config = load_model_config(spec.model_config)
        om = _observation_model(spec)
        policy = make_policy(task.policy, p_obs=task.p_obs, battery=task.battery, config=config,
                             settings=_policy_settings(spec, folder), observation_model=om)
        _CACHE[key] = (policy, simulator(build_cma_pomdp(config, p_obs=task.p_obs,
                                                         battery=task.battery,
                                                         observation_model=om)))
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
    solved = policies_taking("sarsop", spec.policies)
    if not solved:
        return
    config = load_model_config(spec.model_config)
    cells = [(b, p) for b in spec.batteries for p in spec.p_obs]
    for i, (battery, p) in enumerate(cells, 1):
        log(f"POMDP policy {i}/{len(cells)}: SARSOP at P_o {p:g}, battery {battery} (solved "
            f"once, cached in {folder / 'policies'})")
        for name in solved:
            make_policy(name, p_obs=p, battery=battery, config=config,
                        settings=_policy_settings(spec, folder),
                        observation_model=_observation_model(spec))


def open_campaign(spec: CampaignSpec, folder: str | Path, *, force_new: bool = False
                  ) -> ResultStore:
    """Open (or create) the campaign folder; refuse a changed spec unless ``force_new``.

    The store's integrity is checked first and its rows against the spec
    (:meth:`ResultStore.check_rows`): a damaged store is refused untouched (``force_new``
    discards it). What a resume must find unchanged is one metadata key each
    (:func:`_resume_keys`); a new key is a new entry there.
    """

    store = ResultStore(folder, discard_damaged=force_new)
    try:
        expected = _resume_keys(spec)
        if force_new:
            store.clear()
        elif store.meta():
            stored = store.meta()
            for key in store.meta_mismatches(expected):
                if key == "numerics" and stored.get("numerics") is None:
                    continue  # a store from before fingerprints were recorded: record ours
                if key == "spec_digest":
                    what = (f"holds a campaign with a different spec "
                            f"({stored.get('spec', {}).get('name', '?')!r})")
                elif key == "streams":
                    what = ("its runs were drawn from random streams derived another way "
                            f"({stored.get('streams') or 'by position, before named streams'}; "
                            f"this version: {STREAMS_REVISION}), and a table mixing the two "
                            "would mix draws (CHANGELOG.md)")
                elif key == "numerics":
                    diff = numerics.describe_difference(stored["numerics"], expected["numerics"])
                    what = ("its runs were computed under other numerics than this process's "
                            f"({diff}), and a table mixing them would not be bit for bit "
                            "reproducible (docs/reproducibility.md); resume it where it was "
                            "started")
                else:
                    what = (f"{_RESUME_CHANGES.get(key, key)} changed since the campaign "
                            "started")
                raise UascmaError(f"{folder}: {what}; use --force-new to discard it and start "
                                  "again, or another --out folder")
            store.check_rows(runs_per_cell=spec.runs_per_cell, cells=spec_cells(spec))
        meta_new = {"spec": spec.to_mapping(), "version": __version__, **expected}
        if meta_new.get("observation_model_sha256") is None:
            meta_new.pop("observation_model_sha256", None)
        store.set_meta(meta_new)
    except BaseException:
        store.close()
        raise
    return store


#: What a changed resume key means, as its refusal says it.
_RESUME_CHANGES = {
    "config_sha256": "the model config",
    "simulator_configs_sha256": "the simulator's configs (hifi, faults, landing)",
    "observation_model_sha256": "the observation model",
}


def _resume_keys(spec: CampaignSpec) -> dict[str, Any]:
    """The metadata a resumed campaign must find as stored: the spec's digest, the hashes of
    the configs and files its runs read (an absent one is ``None``), and the numerics
    fingerprint of the process (:mod:`uascma.numerics`: the same inputs give the same bits only
    under the same fingerprint) and the derivation of the random streams
    (:data:`uascma.streams.REVISION`: a store drawn under another, or written before streams
    were named, is not resumed)."""
    config = load_model_config(spec.model_config)
    return {"spec_digest": spec.digest, "config_sha256": config.sha256,
            "simulator_configs_sha256": _simulator_configs_sha256(spec),
            "observation_model_sha256": _observation_model_sha256(spec),
            "numerics": numerics.fingerprint(), "streams": STREAMS_REVISION}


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
    from uascma.persist import hasher

    if spec.hifi is None:
        return None
    h = hasher()
    for path, default in ((spec.hifi.config, "hifi.toml"), (spec.hifi.fault_config, "faults.toml"),
                          (spec.hifi.landing_config, "landing.toml")):
        h.update(read_toml_bytes(path or packaged_config_path(default))[1])
    return h.hexdigest()


def run_campaign(spec: CampaignSpec, folder: str | Path, *, workers: int = 1,
                 scheduler: str | None = None, dask_local: int | None = None,
                 force_new: bool = False,
                 progress: ProgressCallback | None = None,
                 policy_cache: str | Path | None = None,
                 log: Callable[[str], None] | None = None,
                 connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S,
                 no_worker_timeout: float = DEFAULT_NO_WORKER_TIMEOUT_S,
                 cluster: ClusterSpec | None = None,
                 on_workers: Callable[[int], None] | None = None) -> dict[str, int]:
    """Run or resume a campaign; returns counts of tasks run and skipped.

    Args:
        workers: local worker processes (1: in this process).
        scheduler: address of an existing Dask scheduler (``tcp://host:port``).
        dask_local: start a Dask LocalCluster with this many workers.
        progress: called with a :class:`~uascma.progress.ProgressEvent` (step ``campaign``,
            tasks done of all) at the start and after each task.
        policy_cache: folder of solved policies (``policies/``) shared with other campaigns;
            default the campaign folder.
        log: gets a line before each slow preparation (a POMDP solve, the LandPract database)
            and a notice for each partly stored task, which is run again whole.
        connect_timeout: seconds the Dask scheduler has to answer.
        no_worker_timeout: seconds a Dask run waits while the scheduler has no worker.
        cluster: a Dask cluster to start for the run (:class:`ClusterSpec`), closed at the end.
        on_workers: on Dask, called with the number of live workers at the start and whenever
            it changes.

    Raises:
        Stopped: SIGTERM or SIGHUP arrived (in the main thread): the workers were stopped, the
            store holds every task finished before it (a rerun resumes).
    """
    folder = Path(folder)
    policy_dir = Path(policy_cache) if policy_cache is not None else folder
    check_campaign_size(spec)
    check_configs(spec)
    timeouts = (connect_timeout, no_worker_timeout)
    # one writing run per folder: held until this function returns or the process dies
    with stop_on_signals(), FolderLock(folder, what="campaign folder"):
        return _run_locked(spec, folder, policy_dir, workers, scheduler, dask_local, force_new,
                           progress, log, timeouts, cluster, on_workers)


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived while a campaign ran: handled as SIGINT is (a
    ``KeyboardInterrupt``, so that no ``except Exception`` records it as a run's error, and a
    command that does not look for it reports an interruption)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum

    @property
    def name(self) -> str:
        """The signal's name (``SIGTERM``)."""
        return signal.Signals(self.signum).name


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """While the block runs, SIGTERM and SIGHUP raise :class:`Stopped` in the main thread, as
    SIGINT raises ``KeyboardInterrupt``: the run unwinds (its workers stopped, the lock given
    back) instead of dying with its workers left running. Elsewhere than the main thread, a
    no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: object) -> None:
        raise Stopped(signum)

    previous = {sig: signal.signal(sig, stop) for sig in _STOP_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


_STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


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
    check_size(f"campaign {_short(spec.name)}: {tasks:,} tasks", tasks, 200)
    check_size(f"campaign {_short(spec.name)}: {cells} cells x {spec.runs_per_cell:,} runs",
               cells * spec.runs_per_cell, 120)
    if spec.simulator == "tmat":
        # a task keeps its runs' records and per-step working arrays: ~100 bytes a run-step
        check_size(f"campaign {_short(spec.name)}: a task of {spec.task_size:,} runs x "
                   f"{spec.steps:,} steps", spec.task_size * min(spec.steps, 1000), 100)


#: Throughput of the transition-matrix simulator on one core, in run-steps per second
#: (BENCHMARKS.md, "Transition-matrix simulator": 34 us for a 100-step MAP-MDP run).
TMAT_RUN_STEPS_PER_S = 3.0e6
#: Core-seconds of one high-fidelity flight (BENCHMARKS.md: 70.7 ms a flight on 2 workers).
HIFI_FLIGHT_S = 0.15
#: Core-seconds of one POMCP decision when the spec sets no time budget per decision.
POMCP_DECISION_S = 0.01
#: A campaign (or ``tmat run``) estimated to need more core-seconds than this, or a campaign of
#: more tasks than :data:`CONFIRM_TASKS`, runs only when confirmed (``--yes``).
CONFIRM_SECONDS = 4 * 3600.0
CONFIRM_TASKS = 100_000


def estimated_seconds(spec: CampaignSpec) -> float:
    """Core-seconds the campaign's runs take, roughly (from the throughput constants above,
    plus the SARSOP solves at their time limit), not counting what a resume skips."""
    cells = len(spec.p_obs) * len(spec.batteries)
    runs = float(spec.runs_per_cell) * cells
    seconds = 0.0
    for policy in spec.policies:
        if spec.simulator == "hifi":
            seconds += runs * HIFI_FLIGHT_S
        else:
            seconds += runs * spec.steps / TMAT_RUN_STEPS_PER_S
        if "pomcp" in POLICY_SETTINGS.get(policy, ()):  # an online planner: per decision
            per = (spec.pomcp.seconds if spec.pomcp is not None and spec.pomcp.seconds
                   else POMCP_DECISION_S)
            seconds += runs * spec.steps * per
        if "sarsop" in POLICY_SETTINGS.get(policy, ()):  # a SARSOP solve per cell
            seconds += cells * (spec.sarsop_timeout_s or 60.0)
    return seconds


def _hours(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:,.0f} h" if seconds >= 36000 else f"{seconds / 3600:.1f} h"


def check_duration(what: str, seconds: float, *, yes: bool, option: str = "--yes") -> None:
    """Refuse a job estimated at more than :data:`CONFIRM_SECONDS` core-seconds unless
    ``yes``: one :class:`~uascma.errors.UascmaError` saying how big and how long."""
    if not yes and not seconds <= CONFIRM_SECONDS:
        raise UascmaError(f"{what}: estimated {_hours(seconds)} of computing on one core, more "
                          f"than {_hours(CONFIRM_SECONDS)}; give {option} to run it anyway")


def check_campaign_duration(spec: CampaignSpec, *, yes: bool) -> None:
    """:func:`check_duration` for a campaign, and its task count against
    :data:`CONFIRM_TASKS`."""
    cells = len(spec.policies) * len(spec.p_obs) * len(spec.batteries)
    tasks = cells * -(-spec.runs_per_cell // spec.task_size)
    size = f"campaign {_short(spec.name)}: {cells:,} cells x {spec.runs_per_cell:,} runs"
    if not yes and tasks > CONFIRM_TASKS:
        raise UascmaError(f"{size} in {tasks:,} tasks, more than {CONFIRM_TASKS:,} (estimated "
                          f"{_hours(estimated_seconds(spec))} of computing on one core); give "
                          "--yes to run it anyway")
    check_duration(size, estimated_seconds(spec), yes=yes)


def _short(name: str, width: int = 40) -> str:
    """A campaign's name as a message shows it: quoted, cut to ``width`` characters."""
    return repr(name if len(name) <= width else name[:width - 3] + "...")


def _run_locked(spec, folder, policy_dir, workers, scheduler, dask_local, force_new, progress,
                log, timeouts, cluster=None, on_workers=None) -> dict[str, int]:
    log = log or (lambda line: None)
    # a Dask scheduler is reached (with a worker) before the store is opened or written
    with _executor(scheduler, dask_local, timeouts, cluster, on_workers) as dask:
        store = open_campaign(spec, folder, force_new=force_new)
        try:
            return _run_open(spec, store, policy_dir, workers, dask, progress, log)
        finally:
            store.close()


def _run_open(spec, store, policy_dir, workers, dask, progress, log) -> dict[str, int]:
    stored = store.run_ranges()  # ranges, not a set of runs: memory bounded as runs grow
    tasks = campaign_tasks(spec)
    todo, partial = [], set()
    for t in tasks:
        have = runs_within(stored.get(t.cell, []), t.run_range)
        if have < t.runs:
            todo.append(t)
        if 0 < have < t.runs:
            partial.add(t)
            log(f"notice: {t.cell} runs {t.first_run}-{t.first_run + t.runs - 1}: {have} of "
                f"{t.runs} stored (the rest lost or deleted); the task is run again whole")
    skipped = len(tasks) - len(todo)
    report(progress, "campaign", skipped, len(tasks))
    count = skipped
    if todo:
        _prepare(spec, policy_dir, log)
    results = _execute(spec, policy_dir, todo, workers, dask)
    try:
        for task, rows in results:
            store.add_runs(task.cell, rows, replace=task.run_range if task in partial else None)
            count += 1
            report(progress, "campaign", count, len(tasks))
    finally:
        results.close()  # a stopped run stops its workers here, before the store closes
    return {"tasks": len(tasks), "run": len(todo), "skipped": skipped}


def _execute(spec: CampaignSpec, folder: Path, tasks: list[Task], workers: int,
             dask: DaskSession | None) -> Generator[tuple[Task, list[Any]], None, None]:
    return execute_tasks(partial(run_task, spec, str(folder)), tasks, workers=workers,
                         dask=dask)


def execute_tasks(fn: Callable[[Any], Any], tasks: list, *, workers: int = 1,
                  scheduler: str | None = None, dask_local: int | None = None,
                  dask: DaskSession | None = None,
                  connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S,
                  no_worker_timeout: float = DEFAULT_NO_WORKER_TIMEOUT_S
                  ) -> Generator[tuple[Any, Any], None, None]:
    """Yield ``(task, fn(task))`` as tasks finish: in this process (``workers`` 1), in a local
    process pool, or on Dask (an open ``dask`` session, an existing ``scheduler`` or a
    LocalCluster of ``dask_local`` workers). ``fn`` must be picklable (a module-level function
    or a ``partial`` of one); any campaign-like job (the robustness sweep) runs through here.

    The pool's workers die with the process that started them, however it ends
    (:func:`_worker_init`); closing the generator early (an exception in the caller, a signal)
    terminates them at once."""
    if not tasks:
        return
    if dask is not None:
        yield from dask.run(fn, tasks)
        return
    if scheduler or dask_local:
        with _executor(scheduler, dask_local, (connect_timeout, no_worker_timeout)) as session:
            assert session is not None
            yield from session.run(fn, tasks)
        return
    workers = min(workers, len(tasks))  # never more processes than tasks
    if workers <= 1:
        for task in tasks:
            yield task, fn(task)
        return
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                               initargs=(os.getpid(),))
    finished = False
    try:
        pending: dict[Future, Any] = {}
        queue = iter(tasks)
        for task in queue:  # keep a bounded number of tasks in flight
            pending[pool.submit(fn, task)] = task
            if len(pending) >= 2 * workers:
                break
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                task = pending.pop(future)
                yield task, future.result()
                nxt = next(queue, None)
                if nxt is not None:
                    pending[pool.submit(fn, nxt)] = nxt
        finished = True
    finally:
        if not finished:
            _terminate_workers(pool)
        pool.shutdown(wait=finished, cancel_futures=True)


#: How often a pool worker checks that its parent is alive (seconds): the fallback where the
#: kernel's parent-death signal is not available (not Linux).
PARENT_POLL_S = 1.0


def _worker_init(parent: int) -> None:
    """Run in each pool worker as it starts: it dies with its parent.

    On Linux the kernel sends the worker SIGKILL when the parent dies (``prctl``
    ``PR_SET_PDEATHSIG``); the parent may have died before that was set, hence the check after
    it. A daemon thread polls the parent (every :data:`PARENT_POLL_S`) wherever that is not
    available. SIGTERM and SIGHUP get their default action back (the parent's handlers raise
    :class:`Stopped`, which a worker would send back as a result instead of ending).
    """
    for sig in _STOP_SIGNALS:
        signal.signal(sig, signal.SIG_DFL)
    ppid = os.getppid()
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1: PR_SET_PDEATHSIG
    if _parent_gone(parent, ppid):
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent, ppid), daemon=True,
                     name="uascma-parent-watch").start()


def _parent_gone(parent: int, ppid: int) -> bool:
    """Whether the worker was orphaned: its parent changed (reparented to init or a
    subreaper) or the run's process ``parent`` no longer exists."""
    if os.getppid() != ppid:
        return True
    try:
        os.kill(parent, 0)
    except ProcessLookupError:
        return True
    except OSError:
        return False
    return False


def _watch_parent(parent: int, ppid: int) -> None:
    while not _parent_gone(parent, ppid):
        time.sleep(PARENT_POLL_S)
    os.kill(os.getpid(), signal.SIGKILL)


def _terminate_workers(pool: ProcessPoolExecutor) -> None:
    """Stop the pool's workers now (SIGTERM, then SIGKILL for any still alive after 5 s)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for p in processes:
        with contextlib.suppress(OSError, ValueError):
            p.terminate()
    deadline = time.monotonic() + 5.0
    for p in processes:
        with contextlib.suppress(OSError, ValueError, AssertionError):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(5.0)


class DaskError(UascmaError):
    """A Dask scheduler cannot be reached, is not one, or has no worker to run the tasks."""


#: Largest ``scale`` of a cluster spec (workers).
MAX_CLUSTER_SCALE = 100_000

#: The keys of a cluster spec file.
_CLUSTER_KEYS = ("class", "kwargs", "scale")

#: Where the cluster classes of the documented deployments come from (for the hint of a
#: missing one).
_CLUSTER_PACKAGES = {"dask_jobqueue": "dask-jobqueue", "dask_kubernetes": "dask-kubernetes",
                     "dask_gateway": "dask-gateway", "dask_cloudprovider": "dask-cloudprovider"}

_CLASS_PATH = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)+")


@dataclass(frozen=True)
class ClusterSpec:
    """A Dask cluster the campaign starts, runs on and closes: a cluster class by its path
    (``dask_jobqueue.SLURMCluster``, ``dask_kubernetes.operator.KubeCluster``,
    ``distributed.LocalCluster``), the keyword arguments it is constructed with, and the number
    of workers to scale it to (None: as constructed; dask-jobqueue submits the jobs that hold
    them).

    ``origin`` is how the user gave it (``--cluster X``), for the messages."""

    class_path: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    scale: int | None = None
    origin: str = "--cluster"

    def resolve(self) -> type:
        """The cluster class: imported, and a subclass of ``distributed.deploy.Cluster``.

        Raises:
            DaskError: the module cannot be imported (with the package to install for the
                documented ones), has no such class, or it is not a Dask cluster class.
        """
        import importlib

        from distributed.deploy import Cluster

        module_name, _, name = self.class_path.rpartition(".")
        try:
            module = importlib.import_module(module_name)
        except ImportError as exc:
            package = _CLUSTER_PACKAGES.get(module_name.split(".")[0])
            hint = f": pip install {package}" if package else ""
            raise DaskError(f"{self.origin}: cannot import {module_name} ({exc}){hint}"
                            ) from None
        except Exception as exc:  # the module itself raised on import
            raise DaskError(f"{self.origin}: importing {module_name} failed "
                            f"({type(exc).__name__}: {one_line(exc)})") from None
        cls = getattr(module, name, None)
        if cls is None:
            raise DaskError(f"{self.origin}: {module_name} has no {name}")
        if not (isinstance(cls, type) and issubclass(cls, Cluster)):
            raise DaskError(f"{self.origin}: {self.class_path} is not a Dask cluster class (a "
                            "subclass of distributed.deploy.Cluster, such as "
                            "distributed.LocalCluster or dask_jobqueue.SLURMCluster)")
        return cls

    def construct(self) -> Any:
        """The cluster, constructed with the spec's keywords but not scaled (for a
        LocalCluster, its scheduler and dashboard on 127.0.0.1 unless the keywords say
        otherwise)."""
        from distributed import LocalCluster

        cls = self.resolve()
        kwargs = dict(self.kwargs)
        if issubclass(cls, LocalCluster):  # nothing listens beyond loopback unless asked
            kwargs.setdefault("host", "127.0.0.1")
            kwargs.setdefault("dashboard_address", "127.0.0.1:0")
        try:
            return cls(**kwargs)
        except Exception as exc:
            raise DaskError(f"{self.origin}: {self.class_path}(**{_short_json(self.kwargs)}) "
                            f"failed: {type(exc).__name__}: {one_line(exc)}") from None

    def start(self) -> Any:
        """The cluster, constructed and scaled to :attr:`scale` (closed again if scaling
        fails)."""
        cluster = self.construct()
        if self.scale is not None:
            try:
                cluster.scale(self.scale)
            except Exception as exc:
                with contextlib.suppress(Exception):
                    cluster.close()
                raise DaskError(f"{self.origin}: scaling {self.class_path} to {self.scale} "
                                f"failed: {type(exc).__name__}: {one_line(exc)}") from None
        return cluster


def parse_cluster_spec(value: str, kwargs_json: str | None = None,
                       scale: int | None = None) -> ClusterSpec:
    """The :class:`ClusterSpec` of ``--cluster VALUE [--cluster-kwargs JSON]
    [--cluster-scale N]``, checked for its form only (nothing is imported).

    ``value`` is a class path (``module.Class``) or a TOML file (``FILE.toml``) with the keys
    ``class`` (the path), ``scale`` and a ``[kwargs]`` table. ``kwargs_json`` (a JSON object)
    is merged over the file's keywords, and ``scale`` replaces the file's.

    Raises:
        UascmaError: a value that is neither, a file that cannot be read or holds other keys
            or values of the wrong kind, keywords that are not a JSON object, a bad scale.
    """
    from uascma.errors import ConfigError

    origin = f"--cluster {value}"
    kwargs: dict[str, Any] = {}
    file_scale = None
    if value.lower().endswith(".toml"):
        from uascma.configio import read_toml

        data = read_toml(value)
        unknown = sorted(set(data) - set(_CLUSTER_KEYS))
        if unknown:
            raise ConfigError(f"unknown key {unknown[0]!r} (a cluster spec has "
                              f"{', '.join(_CLUSTER_KEYS)})", path=value)
        class_path = data.get("class")
        if not isinstance(class_path, str):
            raise ConfigError("class: the cluster class's path, a string such as "
                              "\"dask_jobqueue.SLURMCluster\", is required", path=value)
        if not isinstance(data.get("kwargs", {}), dict):
            raise ConfigError("kwargs: a table of the class's keyword arguments", path=value)
        kwargs = dict(data.get("kwargs", {}))
        file_scale = data.get("scale")
        if file_scale is not None:
            _check_scale(file_scale, f"{value}: scale")
        origin = f"--cluster {value} (class {class_path})"
    else:
        class_path = value
    if not _CLASS_PATH.fullmatch(class_path):
        raise UascmaError(f"{origin}: expected a cluster class as module.Class (e.g. "
                          "dask_jobqueue.SLURMCluster) or a spec file FILE.toml")
    if kwargs_json is not None:
        try:
            extra = json.loads(kwargs_json)
        except ValueError as exc:
            raise UascmaError(f"--cluster-kwargs: not valid JSON ({exc})") from None
        if not isinstance(extra, dict):
            raise UascmaError("--cluster-kwargs: expected a JSON object of keyword arguments, "
                              f"such as '{{\"cores\": 8}}', got {type(extra).__name__}")
        kwargs.update(extra)
    if scale is not None:
        _check_scale(scale, "--cluster-scale")
    return ClusterSpec(class_path, kwargs, scale if scale is not None else file_scale, origin)


def _check_scale(scale: Any, what: str) -> None:
    if isinstance(scale, bool) or not isinstance(scale, int) or not (
            1 <= scale <= MAX_CLUSTER_SCALE):
        raise UascmaError(f"{what}: the number of workers to start, a whole number "
                          f"in 1-{MAX_CLUSTER_SCALE:,}, got {scale!r}")


def _short_json(value: Any, width: int = 200) -> str:
    text = json.dumps(value, sort_keys=True, default=str)
    return text if len(text) <= width else text[:width - 3] + "..."


@contextlib.contextmanager
def _executor(scheduler: str | None, dask_local: int | None, timeouts: tuple[float, float],
              cluster: ClusterSpec | None = None,
              on_workers: Callable[[int], None] | None = None) -> Iterator[DaskSession | None]:
    """A connected :class:`DaskSession` for ``scheduler``, ``dask_local`` or ``cluster`` (None
    for the local pool), closed at the end."""
    if not (scheduler or dask_local or cluster):
        yield None
        return
    session = DaskSession.open(scheduler, dask_local, connect_timeout=timeouts[0],
                               no_worker_timeout=timeouts[1], cluster=cluster,
                               on_workers=on_workers)
    try:
        yield session
    finally:
        session.close()


def _execute_dask(fn, tasks, scheduler, dask_local, *,
                  connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S,
                  no_worker_timeout: float = DEFAULT_NO_WORKER_TIMEOUT_S,
                  cluster: ClusterSpec | None = None):
    with _executor(scheduler, dask_local, (connect_timeout, no_worker_timeout),
                   cluster) as session:
        assert session is not None
        yield from session.run(fn, tasks)


@dataclass
class DaskSession:
    """A Dask client (to an existing scheduler, or to a cluster it started: a LocalCluster or
    a :class:`ClusterSpec`'s) that fails fast: connecting is given ``connect_timeout`` seconds,
    a run with no worker for ``no_worker_timeout`` seconds (at the start, or after the last
    worker left with tasks pending) stops with a :class:`DaskError` naming the scheduler, and so
    does losing the scheduler itself."""

    client: Any
    cluster: Any
    address: str
    no_worker_timeout: float
    #: called with the number of live workers at the start and whenever it changes
    on_workers: Callable[[int], None] | None = None
    #: when the scheduler last had a worker (``time.monotonic()``)
    _last_worker: float = field(default=0.0, init=False)
    #: the worker count last given to ``on_workers``
    _shown_workers: int | None = field(default=None, init=False)
    #: the levels of Dask's loggers before the session quietened them
    _log_levels: dict[str, int] = field(default_factory=dict, init=False)

    @classmethod
    def open(cls, scheduler: str | None, dask_local: int | None, *, connect_timeout: float,
             no_worker_timeout: float, cluster: ClusterSpec | None = None,
             on_workers: Callable[[int], None] | None = None) -> DaskSession:
        try:
            import dask
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise UascmaError("Dask is not installed: pip install 'uascma[dask]'") from None
        if scheduler:
            _probe_scheduler(scheduler, connect_timeout)
            with dask.config.set({"distributed.comm.timeouts.connect": f"{connect_timeout}s"}):
                try:
                    client = Client(scheduler, timeout=f"{connect_timeout}s")
                except (OSError, TimeoutError) as exc:
                    raise DaskError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
            session = cls(client, None, scheduler, no_worker_timeout, on_workers)
        else:
            if cluster is not None:
                started = cluster.start()
            else:
                started = LocalCluster(n_workers=dask_local, threads_per_worker=1,
                                       host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                       processes=True)
            try:
                client = Client(started, timeout=f"{connect_timeout}s")
            except BaseException as exc:
                with contextlib.suppress(Exception):
                    started.close()
                if isinstance(exc, (OSError, TimeoutError)):
                    raise DaskError(f"{cluster.origin if cluster else '--dask-local'}: cannot "
                                    f"connect to its scheduler ({exc})") from None
                raise
            session = cls(client, started, str(started.scheduler_address), no_worker_timeout,
                          on_workers)
        session._quieten_dask()
        try:
            session._show_dashboard()
            session.wait_for_workers()
        except BaseException:
            session.close()
            raise
        return session

    def _show_dashboard(self) -> None:
        """Print the scheduler's dashboard link, if it serves one and listens on a loopback
        address (a link to another machine's port is not printed: it may not be reachable
        from here, and it is not ours to advertise)."""
        if not is_loopback(self.address):
            return
        try:
            services = self.client.scheduler_info().get("services", {})
            link = self.client.dashboard_link if "dashboard" in services else None
        except Exception:  # no dashboard to show is no reason to stop
            return
        if link:
            logger.info("Dask dashboard: %s", link)

    def _quieten_dask(self) -> None:
        """Keep Dask's client from logging tracebacks on stderr while the session lasts (losing
        the scheduler is reported once, as a :class:`DaskError`)."""
        for name in _DASK_LOGGERS:
            dask_logger = logging.getLogger(name)
            self._log_levels[name] = dask_logger.level
            dask_logger.setLevel(logging.CRITICAL)

    def _workers(self) -> int:
        count = len(self.client.nthreads())
        if self.on_workers is not None and count != self._shown_workers:
            self._shown_workers = count
            with contextlib.suppress(Exception):  # a display cannot fail the run
                self.on_workers(count)
        return count

    def wait_for_workers(self) -> None:
        """Return once the scheduler has a worker; :class:`DaskError` after
        ``no_worker_timeout`` seconds without one."""
        deadline = time.monotonic() + self.no_worker_timeout
        while self._workers() == 0:
            if time.monotonic() >= deadline:
                raise self._no_worker("has no worker")
            time.sleep(min(0.2, self.no_worker_timeout))

    def _no_worker(self, what: str) -> DaskError:
        return DaskError(f"the Dask scheduler {self.address} {what} (none for "
                         f"{self.no_worker_timeout:g} s, --no-worker-timeout); start workers "
                         f"(dask worker {self.address}) and run the same command again: it "
                         "resumes")

    def run(self, fn: Callable[[Any], Any], tasks: list) -> Iterator[tuple[Any, Any]]:
        """Yield ``(task, fn(task))`` as the cluster finishes them.

        Every result comes with the identity of the worker that computed it (the uascma
        version and the numerics fingerprint, :func:`worker_identity`): a worker whose identity
        differs from this process's stops the run before any of its results is yielded."""
        from distributed import wait as dask_wait

        ours = worker_identity()
        futures = {self.client.submit(_with_fingerprint, fn, t, ours, pure=False): t
                   for t in tasks}
        pending = set(futures)
        self._last_worker = time.monotonic()
        poll = min(1.0, self.no_worker_timeout)
        try:
            while pending:
                try:
                    done, pending = dask_wait(pending, timeout=poll,
                                              return_when="FIRST_COMPLETED")
                except TimeoutError:
                    done = set()
                for future in done:
                    # a result held by a worker that died is computed again: wait for it
                    # under the same watch
                    theirs, worker, result = self._result(future, futures[future],
                                                          len(pending) + 1)
                    refusal = _identity_refusal(ours, theirs, worker)
                    if refusal is not None:
                        raise DaskError(refusal)
                    yield futures[future], result
                if pending:
                    self._check_workers(len(pending))
        except BaseException as exc:
            if self._scheduler_lost(exc):
                raise DaskError(f"lost the connection to the Dask scheduler {self.address} "
                                f"with {len(pending)} of {len(futures)} tasks left (it stopped "
                                "or cannot be reached); the tasks finished before are stored: "
                                "start a scheduler and its workers and run the same command "
                                "again: it resumes") from None
            raise
        finally:
            for future in pending:
                with contextlib.suppress(Exception):
                    future.cancel()

    def _scheduler_lost(self, exc: BaseException) -> bool:
        """Whether ``exc`` says the scheduler went away (the client lost its connection),
        rather than a task's own failure or an interruption."""
        import asyncio

        from distributed.comm.core import CommClosedError
        from distributed.utils import CancelledError

        if isinstance(exc, (KeyboardInterrupt, SystemExit, GeneratorExit, DaskError)):
            return False
        # cancelled futures (one, or a group as ``wait`` raises) say why
        reasons = {getattr(exc, "reason", None)}
        reasons.update(getattr(g, "reason", None) for g in getattr(exc, "error_groups", ()))
        if "scheduler-connection-lost" in reasons or isinstance(exc, CommClosedError):
            return True
        return (isinstance(exc, (OSError, CancelledError, asyncio.CancelledError))
                and getattr(self.client, "status", "running") != "running")

    def _check_workers(self, left: int) -> None:
        """:class:`DaskError` when the scheduler has had no worker for ``no_worker_timeout``
        seconds while ``left`` tasks remain."""
        now = time.monotonic()
        if self._workers():
            self._last_worker = now
        elif now - self._last_worker > self.no_worker_timeout:
            raise self._no_worker(f"lost its last worker with {left} tasks left")

    def _result(self, future: Any, task: Any, left: int) -> Any:
        while True:
            try:
                return future.result(timeout=min(1.0, self.no_worker_timeout))
            except TimeoutError:
                self._check_workers(left)
            except Exception as exc:
                if type(exc).__name__ == "KilledWorker":  # the task's workers died under it
                    raise DaskError(f"the Dask scheduler {self.address}: the workers running "
                                    f"{task} died each time ({exc}); a rerun resumes") from None
                raise

    def close(self) -> None:
        """Close the client (and the cluster it started), whatever state they are in."""
        with contextlib.suppress(Exception):
            self.client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()
        for name, level in self._log_levels.items():
            logging.getLogger(name).setLevel(level)
        self._log_levels.clear()


#: The loggers through which Dask's client reports a lost scheduler, with tracebacks.
_DASK_LOGGERS = ("distributed.client", "distributed.utils", "distributed.core",
                 "distributed.batched")


def is_loopback(address: str) -> bool:
    """Whether a Dask address (``tcp://HOST:PORT``) is on this machine's loopback interface
    (``localhost``, 127.0.0.0/8, ``::1``); a host name other than ``localhost`` is not."""
    import ipaddress
    from urllib.parse import urlsplit

    try:
        host = urlsplit(address).hostname
    except ValueError:
        return False
    if host is None:
        return False
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def worker_identity() -> dict[str, Any]:
    """What a Dask worker's results are accepted on: this process's uascma version (read
    when called: what the process runs, not what the module saw at import) and its numerics
    fingerprint (:mod:`uascma.numerics`), each of which must be the campaign's."""
    import uascma

    return {"uascma": str(uascma.__version__), "numerics": numerics.fingerprint()}


def _identity_refusal(ours: dict[str, Any], theirs: Any, worker: str) -> str | None:
    """Why a worker's results cannot be stored (None if they can): another uascma version,
    or other numerics (docs/reproducibility.md)."""
    if not isinstance(theirs, dict) or "uascma" not in theirs:  # an older uascma's answer
        return (f"the Dask worker {worker} runs another uascma version than this process "
                f"({ours['uascma']}) and none of its results was stored; install uascma "
                f"{ours['uascma']} on every worker and run again: it resumes")
    if theirs["uascma"] != ours["uascma"]:
        extra = ""
        if theirs.get("numerics") != ours["numerics"]:
            diff = numerics.describe_difference(ours["numerics"], theirs.get("numerics") or {})
            extra = f", and other numerics ({diff})"
        return (f"the Dask worker {worker} runs uascma {theirs['uascma']} and this process "
                f"uascma {ours['uascma']}{extra}: a table mixing their results could mix two "
                "versions' behaviour, so none of its results was stored. Install the same "
                f"uascma on every worker (pip install 'uascma=={ours['uascma']}', or the same "
                "commit; docs/cluster.md) and run again: it resumes")
    if theirs.get("numerics") != ours["numerics"]:
        diff = numerics.describe_difference(ours["numerics"], theirs.get("numerics") or {})
        return (f"the Dask worker {worker} computes with other numerics than this process "
                f"({diff}), so its results could differ in the last bits; none of its results "
                "was stored. Start the workers with the same versions and the portable "
                "numerics settings (eval \"$(uascma numerics --env)\" before dask worker; "
                "docs/reproducibility.md) and run again: it resumes")
    return None


def _with_fingerprint(fn: Callable[[Any], Any], task: Any,
                      expected: dict[str, Any] | None = None) -> tuple[dict, str, Any]:
    """``(identity, worker address, fn(task))`` on a Dask worker (:func:`worker_identity`):
    the campaign refuses a result computed under another identity than its own. A worker
    whose identity is not ``expected`` (the client's) does not compute the task at all and
    returns None in place of its result."""
    try:
        from distributed import get_worker

        where = str(get_worker().address)
    except Exception:  # not on a worker (a test calling it directly)
        where = "(not a Dask worker)"
    identity = worker_identity()
    if expected is not None and identity != expected:
        return identity, where, None
    return identity, where, fn(task)


def _probe_scheduler(address: str, timeout: float) -> None:
    """Connect to ``address`` and ask who it is, all within ``timeout`` seconds: a refused
    connection, a server that says nothing, or one that speaks another protocol (an HTTP
    server) is a :class:`DaskError` then, not a wait without end."""
    import asyncio

    from distributed.comm import connect
    from distributed.security import Security

    async def identity() -> Any:
        args = Security().get_connection_args("client") if address.startswith("tls") else {}
        comm = await connect(address, timeout=timeout, **args)
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    try:
        reply = asyncio.run(asyncio.wait_for(identity(), timeout))
    except TimeoutError:
        raise DaskError(f"--scheduler {address}: no Dask scheduler answered within "
                        f"{timeout:g} s (--connect-timeout); check the address and that the "
                        "scheduler runs") from None
    except Exception as exc:  # a closed connection, a protocol error, a refusal
        raise DaskError(f"--scheduler {address}: not a Dask scheduler, or it cannot be reached "
                        f"({type(exc).__name__}: {' '.join(str(exc).split()) or 'no reply'})"
                        ) from None
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        raise DaskError(f"--scheduler {address}: the server there is not a Dask scheduler "
                        "(it answered, but not as one)")


def default_workers() -> int:
    """The local worker count by default: the machine's cores."""
    return max(1, os.cpu_count() or 1)
