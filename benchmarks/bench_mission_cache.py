"""The mission cache: a flight's and a campaign worker's set-up, cold (planned) and warm (loaded).

    python benchmarks/bench_mission_cache.py [--repeat 5] [--spec configs/paper-hifi.toml]

In one process, with an empty mission cache in a temporary folder (``$UASCMA_MISSION_CACHE``):

- the default mission (map, route, collision raster): planned, then loaded from the cache;
- the landing context a CMA flight needs (landing sites, the city planner's fence raster,
  the LandPract database from the user's cache): computed, then loaded;

the two are checked equal. Then, in fresh processes (``--repeat`` times, against
``python -c pass`` in the same run), the set-up of a campaign worker with the cache warm:
import the campaign runner and the simulator, ``_hifi_setup`` (configs and mission),
``_cell_policy`` (map-mdp) and the landing context, as the worker's first task does. The
LandPract database must exist in the user's cache (``uascma campaign run`` builds it, ~16 s);
the script builds it once if it does not. Prints the load average before and after.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

WORKER = """
import sys, time
t0 = time.perf_counter()
from uascma.campaign.runner import Task, _cell_policy, _hifi_setup, _landpract_cache
from uascma.campaign.spec import load_spec
spec = load_spec(sys.argv[1])
flights = _hifi_setup(spec)
_cell_policy(spec, None, Task("map-mdp", spec.p_obs[0], spec.batteries[0], 0, 1))
flights.prepare(_landpract_cache())
print(time.perf_counter() - t0)
"""


def timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def in_process() -> None:
    from uascma.cma.executive import landing_context
    from uascma.hifi import mission as mission_module
    from uascma.hifi.config import load_config
    from uascma.hifi.contingency.config import load_landing_config
    from uascma.io import default_cache_dir

    cfg = load_config()
    lc = load_landing_config()
    cold, t_cold = timed(lambda: mission_module.build_mission(cfg))
    ctx_cold, t_ctx_cold = timed(lambda: landing_context(cfg, cold, default_cache_dir(), lc))
    mission_module._mission_cached.cache_clear()
    warm, t_warm = timed(lambda: mission_module.build_mission(cfg))
    ctx_warm, t_ctx_warm = timed(lambda: landing_context(cfg, warm, default_cache_dir(), lc))
    assert warm is not cold and warm.cache_key == cold.cache_key
    assert np.array_equal(warm.plan.samples, cold.plan.samples)
    assert np.array_equal(warm.heightmap.heights_m, cold.heightmap.heights_m)
    assert all(p.equals_exact(q, 0.0) for p, q in zip(warm.city.polygons, cold.city.polygons,
                                                      strict=True))
    assert ctx_warm.sites == ctx_cold.sites
    assert np.array_equal(ctx_warm.planner.fence.heights_m, ctx_cold.planner.fence.heights_m)
    print("in one process (cold: an empty mission cache; warm: loaded from it)")
    print(f"  {'':<44}{'cold':>8}{'warm':>8}{'ratio':>8}")
    print(f"  {'mission (map, route, collision raster)':<44}{t_cold:8.3f}{t_warm:8.3f}"
          f"{t_cold / t_warm:8.1f}")
    print(f"  {'landing context (sites, fence, LandPract)':<44}{t_ctx_cold:8.3f}"
          f"{t_ctx_warm:8.3f}{t_ctx_cold / t_ctx_warm:8.1f}")
    print("  (cached and fresh missions, sites and fences are equal)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--spec", default=str(REPO / "configs" / "paper-hifi.toml"))
    args = parser.parse_args()
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    user_cache = os.environ.get("UASCMA_MISSION_CACHE")
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["UASCMA_MISSION_CACHE"] = tmp
        in_process()
    if user_cache is None:
        os.environ.pop("UASCMA_MISSION_CACHE")
    else:
        os.environ["UASCMA_MISSION_CACHE"] = user_cache
    worker = [sys.executable, "-c", WORKER, args.spec]
    subprocess.run(worker, check=True, stdout=subprocess.DEVNULL)  # warm the user's cache
    setup, whole, base = [], [], []
    for _ in range(args.repeat):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        base.append(time.perf_counter() - start)
        start = time.perf_counter()
        out = subprocess.run(worker, check=True, capture_output=True, text=True).stdout
        whole.append(time.perf_counter() - start)
        setup.append(float(out.split()[-1]))
    print(f"a campaign worker's set-up in a fresh process, warm cache ({args.repeat} runs, "
          f"median [min, max] s)")
    for name, ts in (("python -c pass", base), ("worker process, whole", whole),
                     ("  of which imports + set-up", setup)):
        print(f"  {name:<44}{statistics.median(ts):8.3f}  [{min(ts):.3f}, {max(ts):.3f}]")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
