"""High-fidelity flight simulator: a multirotor delivering a package over a city (physics only).

Subpackages, bottom to top (``docs/architecture.md``; nothing here knows of MDPs or solvers):

- :mod:`~uascma.hifi.vehicle` airframe, GNC, the 200 Hz loop's kernels, battery, motor, wind,
  trajectories, the flight loop;
- :mod:`~uascma.hifi.world` the city map, the planner, the landing sites, the data;
- :mod:`~uascma.hifi.contingency` LandPract, the LandASAP footprint, the parachute;
- :mod:`~uascma.hifi.diagnosis` the fault monitor, the IMM, prognosis, the estimators, the
  compiled fault layer;
- :mod:`~uascma.hifi.config` the validated config, :mod:`~uascma.hifi.mission` config to flight
  (``fly``), :mod:`~uascma.hifi.mission_cache` the planned mission on disk,
  :mod:`~uascma.hifi.fault_flights` a flight with the fault layer (``fly_with_faults``).

See ``docs/hifi.md``.
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> module that defines it (imported on first use, so that ``import
#: uascma.cli.fly`` while the command line builds its parser costs no numba compilation)
_EXPORTS = {
    "Airframe": "uascma.hifi.vehicle.airframe",
    "load_airframe": "uascma.hifi.vehicle.airframe",
    "Battery": "uascma.hifi.vehicle.battery",
    "PackParams": "uascma.hifi.vehicle.battery",
    "reachability_margin": "uascma.hifi.vehicle.battery",
    "ControlGains": "uascma.hifi.vehicle.control",
    "ExitStatus": "uascma.hifi.vehicle.flight",
    "FlightRecord": "uascma.hifi.vehicle.flight",
    "FlightSettings": "uascma.hifi.vehicle.flight",
    "FlightSim": "uascma.hifi.vehicle.flight",
    "HeightMap": "uascma.hifi.vehicle.flight",
    "Hook": "uascma.hifi.vehicle.flight",
    "PeriodicHook": "uascma.hifi.vehicle.flight",
    "Trajectory": "uascma.hifi.vehicle.trajectory",
    "time_parametrize": "uascma.hifi.vehicle.trajectory",
    "WindParams": "uascma.hifi.vehicle.wind",
    "generate_wind": "uascma.hifi.vehicle.wind",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'uascma.hifi' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "Airframe",
    "Battery",
    "ControlGains",
    "ExitStatus",
    "FlightRecord",
    "FlightSettings",
    "FlightSim",
    "HeightMap",
    "Hook",
    "PackParams",
    "PeriodicHook",
    "Trajectory",
    "WindParams",
    "generate_wind",
    "load_airframe",
    "reachability_margin",
    "time_parametrize",
]
