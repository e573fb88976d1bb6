"""Helpers of the high-fidelity simulator tests."""

from __future__ import annotations

import numpy as np

from uascma.hifi.config import default_config
from uascma.hifi.vehicle.battery import Battery
from uascma.hifi.vehicle.trajectory import Trajectory, time_parametrize


def make_battery(cfg=None) -> Battery:
    """The packs of ``cfg`` (default: the packaged hifi.toml's, battery health G)."""
    return Battery(list((cfg or default_config()).packs))


def gnc(cfg=None) -> dict:
    """``settings=`` and ``gains=`` of a FlightSim: ``cfg``'s (default: the packaged config's)."""
    c = cfg or default_config()
    return {"settings": c.settings, "gains": c.gains}


def hover_plan(z_m: float = 20.0, duration_s: float = 10.0, dt_s: float = 0.05) -> Trajectory:
    n = int(duration_s / dt_s) + 1
    s = np.zeros((n, 10))
    s[:, 2] = z_m
    return Trajectory(s, dt_s, kind="hover")


def square_plan(side_m: float = 150.0, z_m: float = 40.0) -> Trajectory:
    pts = np.array([[0, 0, 1.0], [0, 0, z_m], [side_m, 0, z_m], [side_m, side_m, z_m],
                    [0, side_m, z_m], [0, side_m, 1.0]])
    return time_parametrize(pts, 9.0, 3.0, 2.0, 2.0, 3.0)
