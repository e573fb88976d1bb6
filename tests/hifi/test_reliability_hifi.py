"""A flight whose physics produce a NaN or an infinity ends as an error (docs/reliability.md)."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from hifi_helpers import gnc, hover_plan, make_battery

from uascma.hifi.vehicle.flight import ExitStatus, FlightSim


def test_a_flight_whose_physics_go_non_finite_is_an_error(airframe):
    sim = FlightSim(airframe, make_battery(), hover_plan(duration_s=4.0), **gnc())
    sim.battery.state[:] = np.nan  # what a NaN capacity or resistance leads to
    rec = sim.run()
    assert rec.exit_status is ExitStatus.ERROR_NON_FINITE
    assert "battery state" in rec.reason
    assert rec.flight_time_s <= 1.0  # stopped after the first chunk, not flown on


def test_montecarlo_stores_a_non_finite_flight_as_an_error(monkeypatch):
    """fly_scenario raises on such a flight, so the campaign runner stores an error row."""
    from uascma.cma import scenarios as montecarlo

    class Rec:
        exit_status = ExitStatus.ERROR_NON_FINITE
        flight_time_s = 1.25
        reason = "non-finite value in the simulation (battery state)"

    monkeypatch.setattr(montecarlo, "fly_with_cma",
                        lambda *a, **k: (Rec(), None, None, None))
    monkeypatch.setattr(montecarlo, "scenario_config", lambda config, scenario: config)
    with pytest.raises(RuntimeError, match=r"t = 1.250 s: non-finite value"):
        montecarlo.fly_scenario(None, None, montecarlo.Scenario(0, 5.0, 0.0, None, None, "none"),
                                p_obs=1.0, config=type("C", (), {"with_plan": lambda s, p: s})(),
                                fault_config=None, landing_config=None, cache_dir=None)


def _one_building_city():
    import shapely

    from uascma.hifi.world.city import City, LocalFrame

    return City([shapely.box(0.0, 0.0, 20.0, 20.0)], np.array([30.0]), ["b"],
                LocalFrame(40.75, -73.99))


def test_a_raster_or_lattice_too_big_is_refused_before_allocating():
    import dataclasses

    from uascma.hifi.config import default_config
    from uascma.hifi.world.planner import CityPlanner
    from uascma.validate import SizeLimitError

    city = _one_building_city()
    # 1 cm over 10 km: 10^12 raster cells
    with pytest.raises(SizeLimitError, match=r"height raster of 1,000,000 x 1,000,000 cells"):
        city.raster((0.0, 0.0, 10_000.0, 10_000.0), 0.01, 0.0, 0.0)
    # a 1 cm lattice spacing (the planner config under test)
    fine = dataclasses.replace(default_config().planner, grid_m=0.01)
    with pytest.raises(SizeLimitError, match=r"planner lattice of .* nodes \(grid_m 0.01 m"):
        CityPlanner(city, fine, bbox_m=(0.0, 0.0, 3000.0, 3000.0))
    # the default spacing over the same area is fine
    planner = CityPlanner(city, default_config().planner, bbox_m=(0.0, 0.0, 300.0, 300.0))
    assert planner.shape[0] == 30


def test_a_corrupt_landpract_database_is_rebuilt(tmp_path, monkeypatch, caplog, airframe):
    """load_or_build reports a corrupt cached database in one warning line and builds it again
    (the build itself is replaced by a stand-in: it takes ~16 s and is tested elsewhere)."""
    from uascma.hifi.config import default_config
    from uascma.hifi.contingency import landpract
    from uascma.hifi.contingency.config import default_landing_config

    plan = hover_plan()
    landing = default_landing_config()
    key = landpract.database_key(plan, [], landing.landpract, landing.sites,
                                 default_config().planner, airframe)
    cached = tmp_path / f"landpract-{key[:16]}.npz"
    cached.write_bytes(b"PK\x03\x04 truncated")
    built = []

    class Stand:
        def save(self, path):
            built.append(path)

    class Planner:
        settings = default_config().planner

    monkeypatch.setattr(landpract, "build_landpract", lambda *a, **k: Stand())
    db = landpract.load_or_build(tmp_path, plan, [], Planner, airframe, landing.landpract,
                                 landing.sites, default_config().planner)
    assert isinstance(db, Stand) and built == [cached]
    (record,) = caplog.records
    assert record.levelno == logging.WARNING and record.getMessage().startswith(str(cached))
    assert record.getMessage().endswith("; building the database again")


@pytest.mark.parametrize("monitor_as_hook", [False, True])
def test_a_non_finite_delivery_is_an_error_on_both_fault_layer_paths(monitor_as_hook):
    """The fault layer inside the compiled loop (uascma.hifi.diagnosis) ends such a flight as an
    error too, like its reference path: never as completed."""
    from uascma.hifi.fault_flights import prepare_fault_flight

    ff = prepare_fault_flight(battery="G", seed=1, monitor_as_hook=monitor_as_hook)
    ff.sim.battery.state[:] = np.nan
    rec = ff.sim.run(max_time_s=3.0)
    assert rec.exit_status is ExitStatus.ERROR_NON_FINITE
    assert "non-finite value" in rec.reason
