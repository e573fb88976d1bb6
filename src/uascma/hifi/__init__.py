"""High-fidelity flight simulator: a multirotor delivering a package over a city.

Layers (no back-edges; nothing here knows of MDPs or solvers):

- :mod:`~uascma.hifi.airframe` airframe params and control allocation over working rotors;
- :mod:`~uascma.hifi.control` GNC gains; :mod:`~uascma.hifi._kernels` the 200 Hz loop
  (rigid body, motors, geometric control, allocation, battery), compiled by numba, with the
  plain-Python path of the same source in :mod:`~uascma.hifi.kernels`;
- :mod:`~uascma.hifi.battery` LiPo packs, EOD prediction, reachability margin;
- :mod:`~uascma.hifi.wind` steady wind, Dryden turbulence, discrete gusts;
- :mod:`~uascma.hifi.city` buildings, local frame, geofences; :mod:`~uascma.hifi.planner`
  3-D graph search and smoothing; :mod:`~uascma.hifi.trajectory` reference trajectories;
- :mod:`~uascma.hifi.flight` the multi-rate loop, hooks, exit status and flight record;
- :mod:`~uascma.hifi.config` the validated config; :mod:`~uascma.hifi.mission` config to
  flight (``fly``); :mod:`~uascma.hifi.figures` figures.

See ``docs/hifi.md``.
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> module that defines it (imported on first use, so that ``import
#: uascma.hifi.cli_fly`` while the command line builds its parser costs no numba compilation)
_EXPORTS = {
    "Airframe": "uascma.hifi.airframe",
    "load_airframe": "uascma.hifi.airframe",
    "Battery": "uascma.hifi.battery",
    "PackParams": "uascma.hifi.battery",
    "reachability_margin": "uascma.hifi.battery",
    "ControlGains": "uascma.hifi.control",
    "ExitStatus": "uascma.hifi.flight",
    "FlightRecord": "uascma.hifi.flight",
    "FlightSettings": "uascma.hifi.flight",
    "FlightSim": "uascma.hifi.flight",
    "HeightMap": "uascma.hifi.flight",
    "Hook": "uascma.hifi.flight",
    "PeriodicHook": "uascma.hifi.flight",
    "Trajectory": "uascma.hifi.trajectory",
    "time_parametrize": "uascma.hifi.trajectory",
    "WindParams": "uascma.hifi.wind",
    "generate_wind": "uascma.hifi.wind",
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
