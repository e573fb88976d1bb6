"""``uascma tmat sweep``: every policy x P_o x battery health on the transition matrix, as a
campaign.

:func:`sweep_spec` turns the sweep's settings into a transition-matrix campaign spec and
:func:`run_sweep` runs it with :func:`uascma.campaign.run_campaign` into the sweep's folder, which
is then a campaign folder like any other: its runs in ``results.sqlite`` (resumed after a kill
without losing or repeating a task, a changed spec refused; ``uascma campaign status``,
``uascma claims`` and ``uascma report`` read it). The table ``results.csv``, ``results.md`` and
the pooled P_MinMax are rebuilt from the store at the end.

A cell's numbers are those of ``uascma tmat run`` on the same cell and seed
(:func:`uascma.tmat.cell.run_cell`): every run draws its randomness from the master seed and its
own index, so how the cell is cut into tasks does not matter, and every cell of a sweep uses the
same master seed (common random numbers).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from uascma.campaign.runner import campaign_tasks, run_campaign
from uascma.campaign.spec import CampaignSpec, parse_spec
from uascma.campaign.store import ResultStore
from uascma.campaign.summary import cell_summaries
from uascma.errors import ModelFileError, UascmaError
from uascma.io import MAX_DOCUMENT_BYTES, atomic_write_text, read_text
from uascma.names import ONLINE_POLICIES, POLICY_NAMES
from uascma.progress import ProgressCallback
from uascma.tmat.cell import BATTERIES, PAPER_P_OBS

#: the sweep's default policies: all but the online planners (a search per run and decision;
#: ask for them with ``--policies``)
SWEEP_POLICIES: tuple[str, ...] = tuple(p for p in POLICY_NAMES if p not in ONLINE_POLICIES)
#: runs per task of a sweep's campaign (what a kill may lose; the numbers do not depend on it)
RUNS_PER_TASK = 1000


def sweep_spec(*, runs: int, steps: int, seed: int,
               policies: Sequence[str] = SWEEP_POLICIES,
               p_obs: Sequence[float] = PAPER_P_OBS, batteries: Sequence[str] = BATTERIES,
               model_config: str | None = None, sarsop_precision: float = 1e-3,
               sarsop_timeout_s: float | None = 60.0,
               pomcp: dict | None = None) -> CampaignSpec:
    """The transition-matrix campaign spec of a sweep (validated as a spec file is).

    ``model_config``: path of the model config (``None``: the paper's); ``pomcp``: the spec's
    ``[pomcp]`` table (``None``: the planner's defaults).
    """
    data: dict = {"name": "tmat-sweep", "simulator": "tmat", "policies": list(policies),
                  "p_obs": [float(p) for p in p_obs], "batteries": list(batteries),
                  "runs_per_cell": runs, "master_seed": seed,
                  "tmat": {"steps": steps, "runs_per_task": min(runs, RUNS_PER_TASK)},
                  "solver": {"sarsop_precision": sarsop_precision,
                             "sarsop_timeout_s": sarsop_timeout_s}}
    if model_config is not None:
        data["model_config"] = str(Path(model_config).resolve())
    if pomcp:
        data["pomcp"] = dict(pomcp)
    spec = parse_spec(data, path="<tmat sweep>")
    return spec


def run_sweep(spec: CampaignSpec, out_dir: str | Path, *, force_new: bool = False,
              progress: ProgressCallback | None = None,
              log: Callable[[str], None] | None = None) -> list[dict]:
    """Run (or resume) the sweep ``spec`` into ``out_dir``; write ``results.csv`` and
    ``results.md``; return the cells' summaries in the spec's cell order (batteries outermost,
    then P_o, then policies). ``progress`` as :func:`~uascma.campaign.run_campaign`'s; ``log``
    gets a line before each POMDP solve."""
    if spec.simulator != "tmat":
        raise UascmaError(f"a sweep is a transition-matrix campaign, not a {spec.simulator!r} one")
    out = Path(out_dir)
    run_campaign(spec, out, workers=1, force_new=force_new, progress=progress, log=log)
    with ResultStore(out) as store:
        summaries = sweep_summaries(store, spec)
    write_table(out / "results.csv", summaries)
    atomic_write_text(out / "results.md", markdown_table(summaries))
    return summaries


def sweep_summaries(store: ResultStore, spec: CampaignSpec) -> list[dict]:
    """The cells' summaries (:func:`uascma.campaign.summary.cell_summaries`, with the sweep's
    ``steps`` per run and ``mean_steps`` taken) in the spec's cell order."""
    by_cell = {s["cell"]: s for s in cell_summaries(store)}
    steps: dict[str, list[int]] = {}
    for row in store.rows("WHERE status = 'ok'"):
        steps.setdefault(row["cell"], []).append(row["steps"])
    out = []
    for task in campaign_tasks(spec):
        if task.first_run != 0:
            continue
        s = by_cell.get(task.cell)
        if s is None or not s["runs"]:
            raise UascmaError(f"{store.path}: no finished run of cell {task.cell} (see "
                              f"uascma campaign status {store.folder})")
        out.append({**s, "steps": spec.steps,
                    "mean_steps": float(np.mean(steps[task.cell]))})
    return out


TABLE_COLUMNS = ("policy", "p_obs", "battery", "runs", "steps", "completion_rate",
                 "completion_lo", "completion_hi", "safe_rate", "safe_lo", "safe_hi",
                 "no_failure_rate", "no_failure_lo", "no_failure_hi",
                 "mean_reward", "reward_sem", "p_minmax_mean", "p_minmax_std", "p_minmax_min",
                 "emergency_landing_rate", "termination_rate", "failure_rate", "mean_steps")


def _row(summary: dict) -> dict:
    return {
        **{k: summary[k] for k in ("policy", "p_obs", "battery", "runs", "steps",
                                   "completion_rate", "safe_rate", "no_failure_rate", "mean_reward",
                                   "reward_sem", "emergency_landing_rate", "termination_rate",
                                   "failure_rate", "mean_steps")},
        "completion_lo": summary["completion_ci"][0], "completion_hi": summary["completion_ci"][1],
        "safe_lo": summary["safe_ci"][0], "safe_hi": summary["safe_ci"][1],
        "no_failure_lo": summary["no_failure_ci"][0], "no_failure_hi": summary["no_failure_ci"][1],
        "p_minmax_mean": summary["p_minmax"]["mean"], "p_minmax_std": summary["p_minmax"]["std"],
        "p_minmax_min": summary["p_minmax"]["min"],
    }


def markdown_table(summaries: Sequence[dict]) -> str:
    """The sweep as a Markdown table, with the pooled MAP-MDP P_MinMax below it."""
    lines = ["| battery | policy | P_o | completion [95 %] | safe, the paper's (no Terminate) "
             "[95 %] | no failure [95 %] | emergency landings | terminations | mean reward "
             "(2 SEM) | P_MinMax mean |",
             "|---|---|---:|---|---|---|---:|---:|---|---:|"]
    for s in summaries:
        lines.append(
            f"| {s['battery']} | {s['policy']} | {s['p_obs']:g} | {s['completion_rate']:.3f} "
            f"[{s['completion_ci'][0]:.3f}, {s['completion_ci'][1]:.3f}] | "
            f"{s['safe_rate']:.3f} [{s['safe_ci'][0]:.3f}, {s['safe_ci'][1]:.3f}] | "
            f"{s['no_failure_rate']:.3f} [{s['no_failure_ci'][0]:.3f}, "
            f"{s['no_failure_ci'][1]:.3f}] | "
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
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=TABLE_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for s in summaries:
        writer.writerow(_row(s))
    atomic_write_text(path, buffer.getvalue())


def read_table(path: str | Path) -> list[dict]:
    """Read a sweep's ``results.csv`` back (numbers as floats)."""
    text = read_text(path, max_bytes=MAX_DOCUMENT_BYTES, what="sweep table",
                     error=ModelFileError)  # a regular file, bounded (uascma.io)
    rows = list(csv.DictReader(io.StringIO(text, newline="")))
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
