"""Regression guard of the one random fault draw (:meth:`FaultPlan.draw`, which
:func:`uascma.cma.scenarios.draw_scenario` calls): a seeded high-fidelity campaign's table is a
function of the draws, so the draws must stay the numbers they are.

``tests/data/fault_draws.json`` holds what they drew when the draws became named streams
(:mod:`uascma.streams`), for 200 runs or seeds each: the default scenario distribution (the
spall defaults the fault config's), a distribution overriding every field on a four-rotor
airframe, and ``uascma fly --random-faults``'s draw (the flight's ``faults`` stream). A change
here changes every seeded hifi campaign table. ``python tests/hifi/test_fault_draw.py --record``
writes the file from this code (its ``about`` key says how).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from uascma.cma.scenarios import ScenarioDistribution, draw_scenario
from uascma.hifi.diagnosis.faults import FaultPlan, load_fault_config
from uascma.hifi.mission import flight_stream
from uascma.streams import named

#: compared across code paths that may compute on different CPU code (docs/reproducibility.md)
pytestmark = pytest.mark.cross_cpu

PATH = Path(__file__).parents[1] / "data" / "fault_draws.json"
KEYS = ["seed", "wind_speed_m_s", "wind_from_deg", "spall_rotor", "spall_time_s",
        "battery_fade"]
CUSTOM = ScenarioDistribution(wind_speed_m_s=(0.5, 12.0), wind_from_deg=(90.0, 180.0),
                              spall_probability=0.8, spall_onset_fraction=(0.3, 0.4),
                              medium_fades=("power",))
CASES = {"scenario_default": (ScenarioDistribution(), 2023, 337.25, 6),
         "scenario_custom": (CUSTOM, 7, 120.0, 4)}
ABOUT = ("fault draws recorded when the draws became named streams (uascma.streams) by "
         "draw_scenario(dist, 'M', named(master_seed, 'campaign', 'run', k), ...) and "
         "FaultPlan.draw(load_fault_config(), 337.25, 6, flight_stream(k, 'faults')"
         ".generator()), k = 0..199 (python tests/hifi/test_fault_draw.py --record)")


def _scenario(dist, master, k, duration, n_rotors):
    d = draw_scenario(dist, "M", named(master, "campaign", "run", k), plan_duration_s=duration,
                      n_rotors=n_rotors, fault_config=load_fault_config()).as_dict()
    return [d[key] for key in KEYS]


def _scenarios(which: str) -> list:
    dist, master, duration, n_rotors = CASES[which]
    return [_scenario(dist, master, k, duration, n_rotors) for k in range(200)]


def _fault_plans() -> list:
    fc = load_fault_config()
    out = []
    for k in range(200):
        plan = FaultPlan.draw(fc, 337.25, 6, flight_stream(k, "faults").generator())
        out.append([plan.spall_rotor, plan.spall_onset_s])
    return out


def _record() -> dict:
    return {"about": ABOUT, "keys": KEYS, **{w: _scenarios(w) for w in CASES},
            "fault_plan": _fault_plans()}


@pytest.fixture(scope="module")
def recorded():
    return json.loads(PATH.read_text())


@pytest.mark.parametrize("which", list(CASES))
def test_campaign_scenarios_are_the_recorded_draws(which, recorded):
    assert recorded["keys"] == KEYS
    assert _scenarios(which) == recorded[which]  # exact: the same numbers, bit for bit


def test_random_faults_of_fly_are_the_recorded_draws(recorded):
    assert _fault_plans() == [[r, t] for r, t in recorded["fault_plan"]]


def test_the_draws_agree_rotor_for_rotor():
    # the campaign's scenario and fly's fault plan are one draw: 1-based in the scenario (what
    # the store's JSON shows), 0-based in the plan, the same onset up to the scenario's rounding
    fc = load_fault_config()
    for k in range(100):
        run = named(5, "campaign", "run", k)
        sc = draw_scenario(ScenarioDistribution(), "G", run, plan_duration_s=300.0, n_rotors=6,
                           fault_config=fc)
        plan = FaultPlan.draw(fc, 300.0, 6, run.child("spall").generator())
        if plan.spall_rotor is None:
            assert sc.spall_rotor is None and sc.spall_time_s is None
        else:
            assert sc.spall_rotor == plan.spall_rotor + 1
            assert sc.spall_time_s == round(plan.spall_onset_s, 3)


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python tests/hifi/test_fault_draw.py --record")
    PATH.write_text(json.dumps(_record(), separators=(",", ":")))
    print(f"wrote {PATH}")
