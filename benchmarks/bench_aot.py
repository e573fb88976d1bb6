"""The cost of the compiled kernels' argument check (uascma.aot), against a loop of per-argument
checks in the same process.

    python benchmarks/bench_aot.py [--calls 20000]

Every call of a compiled entry first checks that numba would type its arguments exactly as the
entry's signature (``uascma.aot._accepts``); the flight's fault layer (``fault_segment``, 77
values in 10 arguments, most of them records) is called once per segment, in a campaign
flight about once per simulated second.
The check is generated as one expression; the baseline here is the obvious loop over one check
function per argument. Prints microseconds per call of each and their ratio, with the load.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from uascma import aot
from uascma.hifi.compiled_flight import ENTRIES


def per_argument(sig: str):
    """The baseline: one check function per argument, applied in a loop."""
    def scalar(py, np_type):
        return lambda v: type(v) is py or type(v) is np_type

    def array(dtype, ndim):
        want = np.dtype(dtype)

        def ok(a):
            if type(a) is not np.ndarray or a.dtype != want or a.ndim != ndim:
                return False
            f = a.flags
            return f.c_contiguous and f.writeable and f.aligned
        return ok

    def one(d, n):
        return scalar(float if d == "float64" else int, getattr(np, d)) if n == 0 \
            else array(d, n)

    def record(name, fields):
        cls, field_checks = aot.record_class(name), [one(*f) for f in fields]
        return lambda r: type(r) is cls and all(
            ok(v) for ok, v in zip(field_checks, r, strict=True))

    checks = [one(d, n) if isinstance(n, int) else record(d, n)
              for d, n in aot.parse_signature(sig)[1]]
    return lambda *args: all(ok(a) for ok, a in zip(checks, args, strict=True))


def _value(d, n):
    if isinstance(n, int):
        return (1.5 if d == "float64" else 3) if n == 0 else np.zeros((3,) * n, dtype=d)
    return aot.record_class(d)(*(_value(*f) for f in n))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    args = parser.parse_args()
    sig = ENTRIES[("uascma.hifi.diagnosis.loop", "fault_segment")]
    values = [_value(d, n) for d, n in aot.parse_signature(sig)[1]]
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    results = {}
    for name, check in (("generated expression (uascma.aot)", aot._accepts(sig)),
                        ("loop of per-argument checks", per_argument(sig))):
        assert check(*values)
        best = float("inf")
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(args.calls):
                check(*values)
            best = min(best, (time.perf_counter() - start) / args.calls)
        results[name] = best
        print(f"{name:<40} {best * 1e6:8.2f} us per call ({len(values)} arguments, best of 5)")
    gen, loop = results.values()
    print(f"ratio loop / generated: {loop / gen:.2f}x")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
