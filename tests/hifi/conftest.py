"""Shared fixtures of the high-fidelity simulator tests."""

from __future__ import annotations

import pytest

from uascma.hifi.config import load_config
from uascma.hifi.mission import build_mission
from uascma.hifi.vehicle.airframe import load_airframe


@pytest.fixture(scope="session")
def airframe():
    return load_airframe()


@pytest.fixture(scope="session")
def cfg():
    return load_config()


@pytest.fixture(scope="session")
def mission(cfg):
    return build_mission(cfg)
