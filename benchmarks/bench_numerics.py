"""What the portable numerics mode costs: the same work under ``UASCMA_NUMERICS=portable`` (the
default: NumPy's dispatch capped at x86-64-v3, OpenBLAS's Haswell kernels) and ``native``.

    python benchmarks/bench_numerics.py [--repeat 7] [--quick]

The mode is fixed when NumPy is imported, so every measurement is a fresh process; the two modes
alternate run by run, so that a change of load hits both. Rows:

* ``numpy math``: ``np.cbrt``, ``x ** 0.37``, ``np.exp``, ``np.log``, ``np.sin`` over 2 million
  values, in-process time of the loop only (where NumPy's AVX-512 code is fastest);
* ``fly``: the whole command ``uascma fly --battery G --seed 1 --json`` (warm);
* ``reference flight``: the case-study flight on the interpreted reference path (the fault monitor
  as a Python hook), in-process time, the most NumPy-heavy flight we have;
* ``tmat run``: ``uascma tmat run --policy map-mdp --p-obs 0.8 --battery G --runs 20000``.

Prints the median wall and CPU time of each mode and the ratio portable / native, the fingerprint
digest of each mode (they must differ on a CPU with AVX-512, and be equal on one without), and
the load average before and after. ``--quick`` runs each row twice (the test suite's check that
the script works; no timing is asserted).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

MATH = """
import time, numpy as np
x = np.random.default_rng(0).uniform(0.1, 20.0, 2_000_000)
t = time.perf_counter()
for _ in range(5):
    np.cbrt(x); x ** 0.37; np.exp(-x); np.log(x); np.sin(x)
print(time.perf_counter() - t)
"""

REFERENCE_FLIGHT = """
import time
from uascma.hifi.config import load_config
from uascma.hifi.fault_flights import fly_with_faults
hc = load_config()
fly_with_faults(hc, monitor_as_hook=True, spall_time_s=161.0, spall_rotor=2)  # warm
t = time.perf_counter()
fly_with_faults(hc, monitor_as_hook=True, spall_time_s=161.0, spall_rotor=2)
print(time.perf_counter() - t)
"""

DIGEST = "from uascma import numerics; print(numerics.fingerprint_digest())"


def uascma_command() -> list[str]:
    """The ``uascma`` console script of this interpreter's environment, else ``-m uascma.cli``."""
    script = Path(sys.executable).with_name("uascma")
    return [str(script)] if script.exists() else [sys.executable, "-m", "uascma.cli"]


def run(cmd: list[str], mode: str) -> tuple[float, float, str]:
    """(wall s, CPU s, stdout) of one fresh process in numerics ``mode``."""
    env = dict(os.environ, UASCMA_NUMERICS=mode)
    for key in ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE"):
        env.pop(key, None)  # let the mode decide
    before = os.times()
    start = time.perf_counter()
    out = subprocess.run(cmd, check=True, env=env, capture_output=True, text=True).stdout
    elapsed = time.perf_counter() - start
    after = os.times()
    cpu = (after.children_user - before.children_user
           + after.children_system - before.children_system)
    return elapsed, cpu, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--quick", action="store_true", help="each row twice (a smoke test)")
    args = parser.parse_args()
    repeat = 2 if args.quick else args.repeat
    py = [sys.executable, "-c"]
    rows = [
        ("numpy math (in-process)", [*py, MATH], True),
        ("fly (whole process)", [*uascma_command(), "fly", "--battery", "G", "--seed", "1",
                                 "--json"], False),
        ("reference flight (in-process)", [*py, REFERENCE_FLIGHT], True),
        ("tmat run 20000 (whole process)", [*uascma_command(), "tmat", "run", "--policy",
                                            "map-mdp", "--p-obs", "0.8", "--battery", "G",
                                            "--runs", "20000", "--json"], False),
    ]
    if args.quick:
        rows = [rows[0], rows[1]]
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    digests = {m: run([*py, DIGEST], m)[2].strip() for m in ("portable", "native")}
    same = len(set(digests.values())) == 1
    print(f"fingerprint digest: portable {digests['portable']}, native {digests['native']}"
          + (" (equal: this CPU has nothing above the portable level)" if same else ""))
    for cmd_name, cmd, inner in rows:
        run(cmd, "portable")  # warm caches (kernels, mission) outside the timing
        times: dict[str, list[tuple[float, float]]] = {"portable": [], "native": []}
        for _ in range(repeat):
            for mode in ("portable", "native"):
                wall, cpu, out = run(cmd, mode)
                if inner:
                    wall = cpu = float(out.strip().splitlines()[-1])
                times[mode].append((wall, cpu))
        med = {m: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v))
               for m, v in times.items()}
        ratio = med["portable"][0] / med["native"][0]
        print(f"{cmd_name:32s} portable {med['portable'][0]:8.3f} s (CPU {med['portable'][1]:.3f})"
              f"  native {med['native'][0]:8.3f} s (CPU {med['native'][1]:.3f})"
              f"  portable/native {ratio:.3f}")
        print(json.dumps({"row": cmd_name, "portable_s": med["portable"][0],
                          "native_s": med["native"][0], "ratio": ratio}))
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
