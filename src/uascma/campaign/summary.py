"""Per-cell metrics of a stored campaign, in the form of ``uascma tmat run``'s summary."""

from __future__ import annotations

import numpy as np

from uascma.campaign.store import ResultStore
from uascma.metrics import mean_with_sem, reading_rates, wilson_interval
from uascma.readings import NAMES


def cell_summaries(store: ResultStore) -> list[dict]:
    """One summary per cell with the paper's metrics over the runs that finished without error.

    The cells are read one at a time, so that memory holds one cell's rows, not the campaign's
    (BENCHMARKS.md, "The store at scale": 1.1 GB for 10^6 runs read at once)."""
    out = []
    for cell in sorted(store.counts()):
        runs = store.rows("WHERE cell = ?", (cell,))
        ok = [r for r in runs if r["status"] == "ok"]
        first = runs[0]
        summary = {"cell": cell, "policy": first["policy"], "p_obs": first["p_obs"],
                   "battery": first["battery"], "runs": len(ok),
                   "errors": len(runs) - len(ok)}
        if ok:
            n = len(ok)
            completion = wilson_interval(sum(r["completed_original"] for r in ok), n)
            reward = mean_with_sem(np.array([r["reward"] for r in ok]))
            pmm = np.array([r["p_minmax"] for r in ok])
            summary.update({
                "completion_rate": completion.rate, "completion_ci": completion.as_list(),
                **reading_rates({k: sum(r[k] for r in ok) for k in NAMES}, n),
                "mean_reward": reward.mean, "reward_sem": reward.sem,
                "p_minmax": {"mean": float(pmm.mean()),
                             "std": float(pmm.std(ddof=1)) if n > 1 else 0.0,
                             "min": float(pmm.min())},
                "emergency_landing_rate": float(np.mean([r["landed_emergency"] for r in ok])),
                "termination_rate": float(np.mean([r["terminated"] for r in ok])),
                "failure_rate": float(np.mean([r["failed"] for r in ok])),
            })
        out.append(summary)
    return out
