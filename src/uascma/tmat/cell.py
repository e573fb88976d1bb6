"""Transition-matrix evaluation of one policy cell: the paper's metrics of its runs.

A *cell* is (policy, P_o, battery health): ``runs`` runs of at most ``steps`` decisions from
``N|NF|MM1|<battery>|RM1`` (or the config's initial distribution), summarised as the paper's
metrics (:func:`summarise`). ``uascma tmat run`` evaluates one cell here; ``uascma tmat sweep``
runs a grid of cells as a campaign (:mod:`uascma.campaign.tmat_sweep`), whose runs are the same
(every run draws from the master seed and its own index, :mod:`uascma.tmat.simulator`: the
policies of a (P_o, battery) pair meet the same random draws run for run).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from uascma.errors import UascmaError
from uascma.metrics import mean_with_sem, reading_rates, wilson_interval
from uascma.model.config import ModelConfig, load_model_config
from uascma.model.pomdp import build_cma_pomdp
from uascma.policies import POLICY_NAMES, PolicySettings, make_policy
from uascma.progress import ProgressCallback, report
from uascma.tmat.simulator import RunRecords, TransitionMatrixSimulator
from uascma.validate import check_p_obs, check_size

PAPER_P_OBS: tuple[float, ...] = (1.0, 0.9, 0.8, 0.7, 0.6)
BATTERIES: tuple[str, ...] = ("G", "M", "P")


def validate_cell_arguments(policy: str, p_obs: float, battery: str, runs: int, steps: int,
                            *, allow_unknown: bool = False) -> None:
    """Raise :class:`UascmaError` naming the first bad argument of a cell (``allow_unknown``:
    the battery health may also be ``unknown``, the config's prior, as for ``tmat run``)."""
    if policy not in POLICY_NAMES:
        raise UascmaError(f"unknown policy {policy!r} (expected one of {', '.join(POLICY_NAMES)})")
    check_p_obs(p_obs)
    allowed = (*BATTERIES, "unknown") if allow_unknown else BATTERIES
    if battery not in allowed:
        raise UascmaError(f"battery health must be one of {', '.join(allowed)}, not {battery!r}")
    if runs <= 0:
        raise UascmaError(f"runs must be > 0, got {runs}")
    if steps <= 0:
        raise UascmaError(f"steps must be > 0, got {steps}")


def summarise(records: RunRecords, *, policy: str, p_obs: float, battery: str, steps: int,
              elapsed_s: float) -> dict:
    """The paper's metrics of a cell, as the JSON ``uascma tmat run --json`` prints."""
    n = len(records)
    completion = wilson_interval(int(records.completed_original.sum()), n)
    reward = mean_with_sem(records.reward)
    pmm = records.p_minmax
    return {
        "policy": policy,
        "p_obs": p_obs,
        "battery": battery,
        "runs": n,
        "steps": steps,
        "completion_rate": completion.rate,
        "completion_ci": completion.as_list(),
        **reading_rates({"safe": int(records.safe.sum()),
                         "no_failure": int(records.no_failure.sum())}, n),
        "mean_reward": reward.mean,
        "reward_sem": reward.sem,
        "p_minmax": {"mean": float(pmm.mean()), "std": float(pmm.std(ddof=1)) if n > 1 else 0.0,
                     "min": float(pmm.min())},
        "elapsed_s": elapsed_s,
        "emergency_landing_rate": float(records.landed_emergency.mean()),
        "termination_rate": float(records.terminated.mean()),
        "failure_rate": float(records.failed.mean()),
        "mean_steps": float(records.steps.mean()),
        "belief_fallbacks": int(records.belief_fallbacks),
    }


@dataclass(frozen=True)
class CellSpec:
    """One (policy, P_o, battery) cell."""

    policy: str
    p_obs: float
    battery: str

    @property
    def name(self) -> str:
        return f"{self.policy}_po{self.p_obs:.3f}_{self.battery}"


def run_cell(cell: CellSpec, *, runs: int, steps: int, seed: int,
             config: ModelConfig | None = None, settings: PolicySettings | None = None,
             batch_size: int | None = 20_000,
             progress: ProgressCallback | None = None) -> tuple[dict, RunRecords | None]:
    """Simulate one cell; returns its summary and the per-run records (``None`` above
    :data:`STREAM_ABOVE_RUNS` runs, whose statistics are accumulated batch by batch, calling
    ``progress`` (:mod:`uascma.progress`: step ``tmat cell``, runs done of all) after each
    batch)."""
    validate_cell_arguments(cell.policy, cell.p_obs, cell.battery, runs, steps,
                            allow_unknown=True)
    config = load_model_config() if config is None else config
    policy = make_policy(cell.policy, p_obs=cell.p_obs, battery=cell.battery, config=config,
                         settings=settings)
    pomdp = build_cma_pomdp(config, p_obs=cell.p_obs, battery=cell.battery)
    sim = TransitionMatrixSimulator(pomdp)
    start = time.perf_counter()
    if runs > STREAM_ABOVE_RUNS:  # too many to keep: fold each batch into running statistics
        batch = min(batch_size or 20_000, runs)
        check_size(f"a batch of {batch:,} runs", batch, RUN_BYTES)
        stats = RunningSummary()
        for lo in range(0, runs, batch):
            stats.add(sim.simulate(policy, runs=min(batch, runs - lo), steps=steps, seed=seed,
                                   first_run=lo))
            report(progress, "tmat cell", min(lo + batch, runs), runs, "run")
        return stats.summary(policy=cell.policy, p_obs=cell.p_obs, battery=cell.battery,
                             steps=steps, elapsed_s=time.perf_counter() - start), None
    check_size(f"{runs:,} runs kept in memory", runs, RUN_BYTES)
    records = sim.simulate(policy, runs=runs, steps=steps, seed=seed, batch_size=batch_size)
    elapsed = time.perf_counter() - start
    return summarise(records, policy=cell.policy, p_obs=cell.p_obs, battery=cell.battery,
                     steps=steps, elapsed_s=elapsed), records


#: Above this many runs, :func:`run_cell` keeps running statistics instead of every run's record
#: (a record takes :data:`RUN_BYTES`); below it the summary is the one of the kept records.
STREAM_ABOVE_RUNS = 1_000_000
#: Bytes one run's record and its share of the simulator's working arrays take (measured order).
RUN_BYTES = 200


class RunningSummary:
    """The statistics :func:`summarise` reports, accumulated batch by batch (counts exactly;
    means and variances merged with Chan et al.'s pairwise update)."""

    def __init__(self) -> None:
        self.n = 0
        self.counts = {"completed": 0, "safe": 0, "no_failure": 0, "landed": 0, "terminated": 0,
                       "failed": 0}
        self.steps_total = 0
        self.fallbacks = 0
        self.reward = (0, 0.0, 0.0)  # n, mean, M2
        self.pmm = (0, 0.0, 0.0)
        self.pmm_min = float("inf")

    @staticmethod
    def _merge(acc: tuple[int, float, float], x: np.ndarray) -> tuple[int, float, float]:
        n_a, mean_a, m2_a = acc
        n_b = len(x)
        mean_b = float(x.mean())
        m2_b = float(((x - mean_b) ** 2).sum())
        n = n_a + n_b
        delta = mean_b - mean_a
        return n, mean_a + delta * n_b / n, m2_a + m2_b + delta * delta * n_a * n_b / n

    def add(self, records: RunRecords) -> None:
        """Fold one batch of runs into the statistics."""
        self.n += len(records)
        for key, column in (("completed", records.completed_original), ("safe", records.safe),
                            ("no_failure", records.no_failure),
                            ("landed", records.landed_emergency),
                            ("terminated", records.terminated), ("failed", records.failed)):
            self.counts[key] += int(column.sum())
        self.steps_total += int(records.steps.sum())
        self.fallbacks += int(records.belief_fallbacks)
        self.reward = self._merge(self.reward, records.reward)
        self.pmm = self._merge(self.pmm, records.p_minmax)
        self.pmm_min = min(self.pmm_min, float(records.p_minmax.min()))

    def summary(self, *, policy: str, p_obs: float, battery: str, steps: int,
                elapsed_s: float) -> dict:
        """The cell's summary, with the keys of :func:`summarise`."""
        n = self.n
        completion = wilson_interval(self.counts["completed"], n)
        reward_std = (self.reward[2] / (n - 1)) ** 0.5 if n > 1 else 0.0
        return {
            "policy": policy, "p_obs": p_obs, "battery": battery, "runs": n, "steps": steps,
            "completion_rate": completion.rate, "completion_ci": completion.as_list(),
            **reading_rates(self.counts, n),
            "mean_reward": self.reward[1], "reward_sem": reward_std / n**0.5,
            "p_minmax": {"mean": self.pmm[1],
                         "std": (self.pmm[2] / (n - 1)) ** 0.5 if n > 1 else 0.0,
                         "min": self.pmm_min},
            "elapsed_s": elapsed_s,
            "emergency_landing_rate": self.counts["landed"] / n,
            "termination_rate": self.counts["terminated"] / n,
            "failure_rate": self.counts["failed"] / n,
            "mean_steps": self.steps_total / n,
            "belief_fallbacks": self.fallbacks,
        }
