"""How a kernel's many arguments are best passed to numba: positional, as named records
(``typing.NamedTuple`` of arrays and scalars), as plain tuples, or as a jitclass, in one
process.

    python benchmarks/bench_records.py [--calls 20000] [--steps 200000]

A representative kernel (the shape of the flight's closed loop: 30 state arguments, 22 arrays
and 8 scalars, a loop that reads a few of them every step) is compiled once per way of passing
its state. Two figures each, best of five:

- *call*: microseconds per call from Python with a one-step loop, i.e. the dispatcher's cost of
  typing the arguments (the fault layer is called from Python about once per simulated second;
  the transition-matrix run loop and the POMCP search once per batch or decision);
- *loop*: nanoseconds per step of a long loop in compiled code (the kernel body's cost once the
  record is unpacked: the same machine code is the aim).

Prints a table and the load average.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import NamedTuple

import numpy as np

N_ARRAYS = 22
N_SCALARS = 8


class State(NamedTuple):
    x: np.ndarray
    a01: np.ndarray
    a02: np.ndarray
    a03: np.ndarray
    a04: np.ndarray
    a05: np.ndarray
    a06: np.ndarray
    a07: np.ndarray
    a08: np.ndarray
    a09: np.ndarray
    a10: np.ndarray
    a11: np.ndarray
    a12: np.ndarray
    a13: np.ndarray
    a14: np.ndarray
    a15: np.ndarray
    a16: np.ndarray
    a17: np.ndarray
    a18: np.ndarray
    a19: np.ndarray
    a20: np.ndarray
    out: np.ndarray
    dt: float
    s1: float
    s2: float
    s3: float
    s4: float
    s5: float
    s6: float
    k: int


def _body(n, x, a01, out, dt, s1, k):
    acc = 0.0
    for i in range(n):
        j = i % x.shape[0]
        acc += x[j] * dt + a01[j] * s1
        out[j] = acc / (k + i + 1)
    return acc


def positional(n, x, a01, a02, a03, a04, a05, a06, a07, a08, a09, a10, a11, a12, a13, a14,
               a15, a16, a17, a18, a19, a20, out, dt, s1, s2, s3, s4, s5, s6, k):
    return _body_jit(n, x, a01, out, dt, s1, k)


def record(n, st):
    return _body_jit(n, st.x, st.a01, st.out, st.dt, st.s1, st.k)


def plain_tuple(n, st):
    x, a01, out, dt, s1, k = st[0], st[1], st[21], st[22], st[23], st[29]
    return _body_jit(n, x, a01, out, dt, s1, k)


def main() -> None:
    import numba
    from numba.experimental import jitclass

    global _body_jit
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--steps", type=int, default=200000)
    args = parser.parse_args()
    _body_jit = numba.njit(_body)
    arrays = [np.linspace(0.0, 1.0, 16) for _ in range(N_ARRAYS)]
    scalars = [0.01, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0]
    values = [*arrays, *scalars, 3]
    st = State(*values)

    spec = [(f, numba.float64[::1]) for f in State._fields[:N_ARRAYS]]
    spec += [(f, numba.float64) for f in State._fields[N_ARRAYS:-1]] + [("k", numba.int64)]

    @jitclass(spec)
    class JState:
        def __init__(self):  # filled field by field below
            pass

    def jit_state():
        js = JState()
        for f, v in zip(State._fields, values, strict=True):
            setattr(js, f, v)
        return js

    ways = {
        "positional (30 arguments)": (numba.njit(positional), lambda: values),
        "NamedTuple record": (numba.njit(record), lambda: [st]),
        "plain tuple": (numba.njit(plain_tuple), lambda: [tuple(values)]),
        "jitclass": (numba.njit(record), lambda: [jit_state()]),
    }
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    rows = []
    reference = None
    for name, (fn, make) in ways.items():
        argv = make()
        got = fn(args.steps, *argv)
        reference = got if reference is None else reference
        assert got == reference, (name, got, reference)  # the same numbers, bit for bit
        call = loop = float("inf")
        for _ in range(5):
            start = time.perf_counter()
            for _ in range(args.calls):
                fn(1, *argv)
            call = min(call, (time.perf_counter() - start) / args.calls * 1e6)
            start = time.perf_counter()
            fn(args.steps, *argv)
            loop = min(loop, (time.perf_counter() - start) / args.steps * 1e9)
        rows.append((name, call, loop))
    print(f"{'way':28s} {'call (us)':>10s} {'loop (ns/step)':>15s}")
    for name, call, loop in rows:
        print(f"{name:28s} {call:10.2f} {loop:15.2f}")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
