"""Transition-matrix evaluation of one policy cell, and the sweep over policies x P_o x battery.

A *cell* is (policy, P_o, battery health): ``runs`` runs of at most ``steps`` decisions from
``N|NF|MM1|<battery>|RM1`` (or the config's initial distribution), summarised as the paper's
metrics. Every cell of a sweep uses the same master seed, so the policies of a (P_o, battery)
pair meet the same random draws run for run (common random numbers: differences between
policies are not blurred by different luck).

The sweep writes each finished cell atomically to ``DIR/cells/<cell>.json`` with its settings; a
rerun skips the cells already there with the same settings, so a killed sweep resumes without
losing or repeating work. The table ``DIR/results.csv`` and the figures are rebuilt from the
cells at the end.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uascma import __version__
from uascma.errors import UascmaError
from uascma.io import atomic_write_json, atomic_write_text
from uascma.lock import FolderLock
from uascma.metrics import mean_with_sem, wilson_interval
from uascma.model.config import ModelConfig, load_model_config
from uascma.model.pomdp import build_cma_pomdp
from uascma.policies import POLICY_NAMES, PolicySettings, make_policy
from uascma.policies.build import settings_dict
from uascma.tmat.simulator import RunRecords, TransitionMatrixSimulator
from uascma.validate import check_size

PAPER_P_OBS: tuple[float, ...] = (1.0, 0.9, 0.8, 0.7, 0.6)
BATTERIES: tuple[str, ...] = ("G", "M", "P")


def validate_cell_arguments(policy: str, p_obs: float, battery: str, runs: int, steps: int,
                            *, allow_unknown: bool = False) -> None:
    """Raise :class:`UascmaError` naming the first bad argument of a cell (``allow_unknown``:
    the battery health may also be ``unknown``, the config's prior, as for ``tmat run``)."""
    if policy not in POLICY_NAMES:
        raise UascmaError(f"unknown policy {policy!r} (expected one of {', '.join(POLICY_NAMES)})")
    if not 0.5 < p_obs <= 1.0:
        raise UascmaError(f"P_o = {p_obs} is outside (0.5, 1]")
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
    safety = wilson_interval(int(records.safe.sum()), n)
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
        "safety_rate": safety.rate,
        "safety_ci": safety.as_list(),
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
    """One (policy, P_o, battery) cell of a sweep."""

    policy: str
    p_obs: float
    battery: str

    @property
    def name(self) -> str:
        return f"{self.policy}_po{self.p_obs:.3f}_{self.battery}"


def run_cell(cell: CellSpec, *, runs: int, steps: int, seed: int,
             config: ModelConfig | None = None, settings: PolicySettings | None = None,
             batch_size: int | None = 20_000,
             progress: Callable[[int, int], None] | None = None) -> tuple[dict, RunRecords | None]:
    """Simulate one cell; returns its summary and the per-run records (``None`` above
    :data:`STREAM_ABOVE_RUNS` runs, whose statistics are accumulated batch by batch, calling
    ``progress(runs_done, runs)`` after each batch)."""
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
            if progress is not None:
                progress(min(lo + batch, runs), runs)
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
        self.counts = {"completed": 0, "safe": 0, "landed": 0, "terminated": 0, "failed": 0}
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
        safety = wilson_interval(self.counts["safe"], n)
        reward_std = (self.reward[2] / (n - 1)) ** 0.5 if n > 1 else 0.0
        return {
            "policy": policy, "p_obs": p_obs, "battery": battery, "runs": n, "steps": steps,
            "completion_rate": completion.rate, "completion_ci": completion.as_list(),
            "safety_rate": safety.rate, "safety_ci": safety.as_list(),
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


#: the sweep's default policies: all but the online planner ``pomcp`` (a search per run and
#: decision; ask for it with ``--policies``)
SWEEP_POLICIES: tuple[str, ...] = tuple(p for p in POLICY_NAMES if p != "pomcp")


def sweep_cells(policies: Sequence[str] = SWEEP_POLICIES, p_obs: Sequence[float] = PAPER_P_OBS,
                batteries: Sequence[str] = BATTERIES) -> list[CellSpec]:
    """Every cell of the sweep, batteries outermost, then P_o, then policies."""
    return [CellSpec(pol, float(p), bh) for bh in batteries for p in p_obs for pol in policies]


TABLE_COLUMNS = ("policy", "p_obs", "battery", "runs", "steps", "completion_rate",
                 "completion_lo", "completion_hi", "safety_rate", "safety_lo", "safety_hi",
                 "mean_reward", "reward_sem", "p_minmax_mean", "p_minmax_std", "p_minmax_min",
                 "emergency_landing_rate", "termination_rate", "failure_rate", "mean_steps",
                 "elapsed_s")


def _row(summary: dict) -> dict:
    return {
        **{k: summary[k] for k in ("policy", "p_obs", "battery", "runs", "steps",
                                   "completion_rate", "safety_rate", "mean_reward",
                                   "reward_sem", "emergency_landing_rate", "termination_rate",
                                   "failure_rate", "mean_steps", "elapsed_s")},
        "completion_lo": summary["completion_ci"][0], "completion_hi": summary["completion_ci"][1],
        "safety_lo": summary["safety_ci"][0], "safety_hi": summary["safety_ci"][1],
        "p_minmax_mean": summary["p_minmax"]["mean"], "p_minmax_std": summary["p_minmax"]["std"],
        "p_minmax_min": summary["p_minmax"]["min"],
    }


def run_sweep(out_dir: str | Path, *, runs: int = 5000, steps: int = 100, seed: int = 0,
              cells: Sequence[CellSpec] | None = None, config: ModelConfig | None = None,
              settings: PolicySettings | None = None,
              progress: Callable[[CellSpec, bool], None] | None = None) -> list[dict]:
    """Run (or resume) a sweep into ``out_dir``; returns the summaries in cell order.

    ``progress(cell, skipped)`` is called after each cell.
    """
    config = load_model_config() if config is None else config
    cells = sweep_cells() if cells is None else list(cells)
    settings = PolicySettings(cache_dir=Path(out_dir)) if settings is None else settings
    for cell in cells:
        validate_cell_arguments(cell.policy, cell.p_obs, cell.battery, runs, steps)
    out = Path(out_dir)
    (out / "cells").mkdir(parents=True, exist_ok=True)
    with FolderLock(out, what="sweep folder"):  # one writing sweep per folder
        return _run_sweep_locked(out, runs, steps, seed, cells, config, settings, progress)


def _read_cell(path: Path) -> dict:
    """A stored cell file, or :class:`UascmaError` naming it if it is not one."""
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise UascmaError(f"{path}: corrupt sweep cell file ({exc}); delete it to run the "
                          "cell again") from None
    if not isinstance(stored, dict) or not isinstance(stored.get("summary"), dict):
        raise UascmaError(f"{path}: not a sweep cell file (no summary); delete it to run the "
                          "cell again")
    return stored


def _run_sweep_locked(out: Path, runs: int, steps: int, seed: int, cells: list[CellSpec],
                      config: ModelConfig, settings: PolicySettings,
                      progress: Callable[[CellSpec, bool], None] | None) -> list[dict]:
    meta = {"runs": runs, "steps": steps, "seed": seed, "config_sha256": config.sha256,
            "config": config.path, "version": __version__, "policy_settings":
            {k: v for k, v in settings_dict(settings).items() if k != "cache_dir"}}
    summaries = []
    for cell in cells:
        path = out / "cells" / f"{cell.name}.json"
        if path.exists():
            stored = _read_cell(path)
            if stored.get("settings") == meta:
                summaries.append(stored["summary"])
                if progress:
                    progress(cell, True)
                continue
        summary, _ = run_cell(cell, runs=runs, steps=steps, seed=seed, config=config,
                              settings=settings)
        atomic_write_json(path, {"settings": meta, "summary": summary})
        summaries.append(summary)
        if progress:
            progress(cell, False)
    write_table(out / "results.csv", summaries)
    atomic_write_text(out / "results.md", markdown_table(summaries))
    atomic_write_json(out / "sweep.json", meta)
    return summaries


def markdown_table(summaries: Sequence[dict]) -> str:
    """The sweep as a Markdown table, with the pooled MAP-MDP P_MinMax below it."""
    lines = ["| battery | policy | P_o | completion [95 %] | safe flights [95 %] | emergency "
             "landings | terminations | mean reward (2 SEM) | P_MinMax mean |",
             "|---|---|---:|---|---|---:|---:|---|---:|"]
    for s in summaries:
        lines.append(
            f"| {s['battery']} | {s['policy']} | {s['p_obs']:g} | {s['completion_rate']:.3f} "
            f"[{s['completion_ci'][0]:.3f}, {s['completion_ci'][1]:.3f}] | "
            f"{s['safety_rate']:.3f} [{s['safety_ci'][0]:.3f}, {s['safety_ci'][1]:.3f}] | "
            f"{s['emergency_landing_rate']:.3f} | {s['termination_rate']:.3f} | "
            f"{s['mean_reward']:.2f} ({2 * s['reward_sem']:.2f}) | {s['p_minmax']['mean']:.3f} |")
    if any(s["policy"] == "map-mdp" for s in summaries):
        lines.append("")
        pooled = pooled_p_minmax(summaries)
        lines.append(f"map-mdp P_MinMax over all {pooled['runs']} runs: mean {pooled['mean']:.4f}, "
                     f"std {pooled['std']:.4f}, min {pooled['min']:.4f}.")
        paper = [s for s in summaries if s["p_obs"] in (1.0, 0.9, 0.8, 0.6)]
        if any(s["policy"] == "map-mdp" for s in paper):
            pooled = pooled_p_minmax(paper)
            lines.append(f"Over the paper's cells (P_o in 1.0, 0.9, 0.8, 0.6; {pooled['runs']} "
                         f"runs): mean {pooled['mean']:.4f}, std {pooled['std']:.4f}, "
                         f"min {pooled['min']:.4f} (paper: 0.991, 0.031, 0.5073).")
    return "\n".join(lines) + "\n"


def write_table(path: Path, summaries: Sequence[dict]) -> None:
    """The summaries as a CSV table (one row per cell), written atomically."""
    import io

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=TABLE_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for s in summaries:
        writer.writerow(_row(s))
    atomic_write_text(path, buffer.getvalue())


def read_table(path: str | Path) -> list[dict]:
    """Read a sweep's ``results.csv`` back (numbers as floats)."""
    with Path(path).open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:
        for key, value in row.items():
            if key not in ("policy", "battery"):
                row[key] = float(value)
    return rows


def pooled_p_minmax(summaries: Sequence[dict], policy: str = "map-mdp") -> dict:
    """P_MinMax pooled over every cell of ``policy`` (the paper's 60 000-run statistic)."""
    cells = [s for s in summaries if s["policy"] == policy]
    if not cells:
        raise UascmaError(f"no cells of policy {policy!r}")
    n = np.array([s["runs"] for s in cells], dtype=float)
    mean = np.array([s["p_minmax"]["mean"] for s in cells])
    std = np.array([s["p_minmax"]["std"] for s in cells])
    total = n.sum()
    pooled_mean = float((n * mean).sum() / total)
    # pooled variance from the cells' means and variances
    pooled_var = float(((n - 1) * std**2 + n * (mean - pooled_mean) ** 2).sum() / (total - 1))
    return {"runs": int(total), "mean": pooled_mean, "std": pooled_var**0.5,
            "min": float(min(s["p_minmax"]["min"] for s in cells))}
