"""A flight whose physics produce a NaN or an infinity ends as an error (docs/reliability.md)."""

from __future__ import annotations

import numpy as np
import pytest
from hifi_helpers import hover_plan, make_battery

from uascma.hifi.flight import ExitStatus, FlightSim


def test_a_flight_whose_physics_go_non_finite_is_an_error(airframe):
    sim = FlightSim(airframe, make_battery(), hover_plan(duration_s=4.0))
    sim.battery.state[:] = np.nan  # what a NaN capacity or resistance leads to
    rec = sim.run()
    assert rec.exit_status is ExitStatus.ERROR_NON_FINITE
    assert "battery state" in rec.reason
    assert rec.flight_time_s <= 1.0  # stopped after the first chunk, not flown on


def test_montecarlo_stores_a_non_finite_flight_as_an_error(monkeypatch):
    """fly_scenario raises on such a flight, so the campaign runner stores an error row."""
    from uascma.hifi import montecarlo

    class Rec:
        exit_status = ExitStatus.ERROR_NON_FINITE
        flight_time_s = 1.25
        reason = "non-finite value in the simulation (battery state)"

    monkeypatch.setattr("uascma.hifi.cma.fly_with_cma", lambda *a, **k: (Rec(), None, None, None))
    monkeypatch.setattr(montecarlo, "scenario_config", lambda config, scenario: config)
    with pytest.raises(RuntimeError, match=r"t = 1.250 s: non-finite value"):
        montecarlo.fly_scenario(None, None, type("S", (), {"seed": 0, "battery_fade": None,
                                                           "spall_time_s": None,
                                                           "spall_rotor": 0})(),
                                p_obs=1.0, config=None, fault_config=None, landing_config=None,
                                cache_dir=None)
