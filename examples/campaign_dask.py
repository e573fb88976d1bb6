"""Run a small transition-matrix campaign on a Dask LocalCluster and print its cells.

    python examples/campaign_dask.py [--out campaign-dask] [--runs 500]

The same campaign with ``workers=1`` gives the same table: the runs draw their randomness from
the master seed and their own index, not from the worker that ran them.
"""

from __future__ import annotations

import argparse

from uascma.campaign import ResultStore, cell_summaries, parse_spec, run_campaign


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="campaign-dask")
    parser.add_argument("--runs", type=int, default=500)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    spec = parse_spec({"name": "dask-example", "simulator": "tmat",
                       "policies": ["map-mdp", "obs-mdp", "noop"], "p_obs": [0.9, 0.6],
                       "batteries": ["P"], "runs_per_cell": args.runs, "master_seed": 1,
                       "tmat": {"steps": 100, "runs_per_task": 250}})
    run_campaign(spec, args.out, dask_local=args.workers)
    with ResultStore(args.out) as store:
        cells = cell_summaries(store)
    for c in cells:
        print(f"{c['cell']:<16} completion {c['completion_rate']:.3f}  safe {c['safe_rate']:.3f}"
              f"  no failure {c['no_failure_rate']:.3f}"
              f"  reward {c['mean_reward']:.2f}")
    return cells


if __name__ == "__main__":
    main()
