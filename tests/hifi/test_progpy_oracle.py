"""Cross-check of the battery kernels against NASA ProgPy (in the test extra; ``uascma[oracle]``).

The kernels carry a second cell model with the equations of ProgPy's BatteryCircuit
(:class:`uascma.hifi.vehicle.battery.CircuitPackParams`); under the same constant-power load,
ProgPy's own
model and ours must give the same voltage curve and the same end-of-discharge time. The LiPo
model used in flights shares the state-space shape and the EOD machinery (``predict_eod``).
progpy supports Python < 3.15: on a newer Python this skips with the reason (tests/oracles.py),
and under CI's UASCMA_REQUIRE_ORACLES it fails instead.
"""

from __future__ import annotations

import numpy as np
import pytest

from oracles import oracle
from uascma.hifi.vehicle import kernels as K
from uascma.hifi.vehicle.battery import Battery, CircuitPackParams

POWER_W = 12.0  # about 3 A from one 18650-size cell: EOD after roughly 40 minutes


def _progpy_run(dt_s: float):
    m = oracle("progpy.models", "the battery cross-check against ProgPy").BatteryCircuit()

    def load(t, x=None):
        v = 4.0 if x is None else float(m.output(x)["v"])
        return m.InputContainer({"i": POWER_W / v})

    res = m.simulate_to_threshold(load, dt=dt_s, save_freq=10.0, events=["EOD"])
    t = np.asarray(res.times, dtype=float)
    v = np.array([float(o["v"]) for o in res.outputs])
    return t, v


def _ours(dt_s: float):
    bat = Battery([CircuitPackParams()])
    t, ts, vs = 0.0, [], []
    next_save = 0.0
    while True:
        if t >= next_save - 1e-9:
            ts.append(t)
            vs.append(K.circuit_cell_voltages(bat.params, bat.state, 0)[0])
            next_save += 10.0
        bat.step(POWER_W, dt_s)
        t += dt_s
        if bat.out[K.BO_V] < bat.cutoff_v:
            return t, np.array(ts), np.array(vs), Battery([CircuitPackParams()])


def test_circuit_model_matches_progpy_under_constant_power():
    t_p, v_p = _progpy_run(0.1)
    t_eod, ts, vs, fresh = _ours(0.1)
    assert t_eod == pytest.approx(t_p[-1], rel=0.001)  # measured 5e-5
    n = min(len(ts), len(t_p)) - 2
    np.testing.assert_allclose(vs[:n], np.interp(ts[:n], t_p, v_p), atol=0.004)  # 2 mV
    # the 1 s EOD prediction of the kernels (where ProgPy's Euler step is unstable at >= 2 s)
    t_pred = fresh.time_to_eod_s(np.array([POWER_W]), 1.0, 1.0, 20000.0)
    assert t_pred == pytest.approx(t_p[-1], rel=0.005)  # measured 8e-4
