"""High-fidelity flight simulator: a multirotor delivering a package over a city.

Layers (no back-edges; nothing here knows of MDPs or solvers):

- :mod:`~uascma.hifi.vehicle.airframe` airframe params and control allocation over working rotors;
- :mod:`~uascma.hifi.vehicle.control` GNC gains; :mod:`~uascma.hifi.vehicle.kernels` the 200 Hz loop
  (rigid body, motors, geometric control, allocation, battery), compiled by numba, with the
  plain-Python path of the same source in :mod:`~uascma.hifi.vehicle.kernel_paths`;
- :mod:`~uascma.hifi.vehicle.battery` LiPo packs, EOD prediction, reachability margin;
- :mod:`~uascma.hifi.vehicle.wind` steady wind, Dryden turbulence, discrete gusts;
- :mod:`~uascma.hifi.world.city` buildings, local frame, geofences;
  :mod:`~uascma.hifi.world.planner`
  3-D graph search and smoothing; :mod:`~uascma.hifi.vehicle.trajectory` reference trajectories;
- :mod:`~uascma.hifi.vehicle.flight` the multi-rate loop, hooks, exit status and flight record;
- :mod:`~uascma.hifi.config` the validated config; :mod:`~uascma.hifi.mission` config to
  flight (``fly``). The figures of a flight are drawn above this package, by
  :mod:`uascma.report.flight` and :mod:`uascma.report.faults`.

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
