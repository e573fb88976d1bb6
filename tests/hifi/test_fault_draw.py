"""Regression guard of the one random fault draw (:meth:`FaultPlan.draw`, which
:func:`uascma.cma.scenarios.draw_scenario` calls): a seeded high-fidelity campaign's table is a
function of the draws, so the draw must consume the same random numbers in the same order as the
two draws it replaced (``draw_scenario``'s own and ``FaultPlan.draw`` of commit 47d94c1).

``tests/data/fault_draws.json`` holds what those two drew on 47d94c1, for 200 seeds each: the
default scenario distribution (spall defaults then copied by hand, now the fault config's), a
distribution overriding every field on a four-rotor airframe, and ``uascma fly
--random-faults``'s draw. A change here changes every seeded hifi campaign table.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from uascma.cma.scenarios import ScenarioDistribution, draw_scenario
from uascma.hifi.diagnosis.faults import FaultPlan, load_fault_config

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu

RECORDED = json.loads((Path(__file__).parents[1] / "data" / "fault_draws.json").read_text())
CUSTOM = ScenarioDistribution(wind_speed_m_s=(0.5, 12.0), wind_from_deg=(90.0, 180.0),
                              spall_probability=0.8, spall_onset_fraction=(0.3, 0.4),
                              medium_fades=("power",))


def _scenario(dist, seed, duration, n_rotors):
    d = draw_scenario(dist, "M", np.random.default_rng(seed), plan_duration_s=duration,
                      n_rotors=n_rotors, fault_config=load_fault_config()).as_dict()
    return [d[k] for k in RECORDED["keys"]]


@pytest.mark.parametrize("which, dist, master, duration, n_rotors", [
    ("scenario_default", ScenarioDistribution(), 2023, 337.25, 6),
    ("scenario_custom", CUSTOM, 7, 120.0, 4),
])
def test_campaign_scenarios_are_the_recorded_draws(which, dist, master, duration, n_rotors):
    got = [_scenario(dist, [master, k], duration, n_rotors) for k in range(200)]
    assert got == RECORDED[which]  # exact: the same numbers, bit for bit


def test_random_faults_of_fly_are_the_recorded_draws():
    fc = load_fault_config()
    got = []
    for k in range(200):
        plan = FaultPlan.draw(fc, 337.25, 6,
                              np.random.default_rng(np.random.SeedSequence(k).spawn(3)[1]))
        got.append([plan.spall_rotor, plan.spall_onset_s])
    assert got == [[r, t] for r, t in RECORDED["fault_plan"]]


def test_the_draws_agree_rotor_for_rotor():
    # the campaign's scenario and fly's fault plan are one draw: 1-based in the scenario (what
    # the store's JSON shows), 0-based in the plan, the same onset up to the scenario's rounding
    fc = load_fault_config()
    for k in range(100):
        rng = np.random.default_rng([5, k])
        sc = draw_scenario(ScenarioDistribution(), "G", rng, plan_duration_s=300.0, n_rotors=6,
                           fault_config=fc)
        rng = np.random.default_rng([5, k])
        rng.integers(2**31 - 1), rng.uniform(2.0, 8.0), rng.uniform(0.0, 360.0)
        plan = FaultPlan.draw(fc, 300.0, 6, rng)
        if plan.spall_rotor is None:
            assert sc.spall_rotor is None and sc.spall_time_s is None
        else:
            assert sc.spall_rotor == plan.spall_rotor + 1
            assert sc.spall_time_s == round(plan.spall_onset_s, 3)
