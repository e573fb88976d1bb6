"""Config validation (one clear message naming the culprit) and the wind model's statistics."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from uascma.errors import ConfigError
from uascma.hifi.config import default_config_path, load_config
from uascma.hifi.mission import fly
from uascma.hifi.vehicle.wind import (
    WindParams,
    dryden_filter,
    dryden_sigmas_lengths,
    generate_wind,
    stationary_std,
)


def _write(tmp_path: Path, old: str, new: str) -> Path:
    text = default_config_path().read_text()
    assert old in text
    p = tmp_path / "hifi.toml"
    p.write_text(text.replace(old, new, 1))
    return p


def test_default_config_loads():
    cfg = load_config()
    assert cfg.airframe.n_rotors == 6
    assert len(cfg.packs) == 2
    assert cfg.settings.gnc_rate_hz == 200.0


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("seed = 0 ", "seed = 0\nbogus_key = 1 ", "simulation.bogus_key"),
        ('health = "G"', 'health = "X"', "battery.health"),
        ("speed_m_s = 5.0", "speed_m_s = -1.0", "wind.speed_m_s"),
        ("cell_capacity_ah = 1.2", "cell_capacity_ah = 0.0", "battery.cell_capacity_ah"),
        ("gnc_rate_hz = 200.0", "gnc_rate_hz = 205.5", "simulation.eod_rate_hz"),
        ("ceiling_m = 120.0", 'ceiling_m = "high"', "planner.ceiling_m"),
    ],
)
def test_bad_config_names_the_key(tmp_path, old, new, key):
    p = _write(tmp_path, old, new)
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.key == key
    assert key in str(e.value) and str(p) in str(e.value)


def test_overrides_are_validated():
    cfg = load_config()
    with pytest.raises(ConfigError, match="battery health"):
        cfg.with_overrides(battery="Q")
    with pytest.raises(ConfigError, match=r"wind\.speed_m_s: must be a finite number in \[0, 60\], "
                                          r"got -2\.0"):
        cfg.with_overrides(wind_speed_m_s=-2.0)


def test_start_inside_a_building_is_rejected(tmp_path):
    # the Empire State Building's footprint
    p = _write(tmp_path, "start_lon_deg = -74.00209\nstart_lat_deg = 40.741562",
               "start_lon_deg = -73.98566\nstart_lat_deg = 40.74844")
    with pytest.raises(ConfigError, match="inside building 'Empire State Building'") as e:
        fly(p)
    assert e.value.key == "route.start"


def test_unreachable_destination_is_rejected(tmp_path):
    # a ceiling of 30 m leaves no free lattice path through Midtown
    p = _write(tmp_path, "ceiling_m = 120.0", "ceiling_m = 30.0")
    with pytest.raises(ConfigError) as e:
        fly(p)
    assert e.value.key in ("route.start", "route.destination")
    assert "ceiling" in str(e.value)


@pytest.mark.parametrize("dt", [0.01, 0.05, 0.2])
@pytest.mark.parametrize("axis", [0, 2])
def test_dryden_variance_does_not_depend_on_the_step(dt, axis):
    sig, ln = dryden_sigmas_lengths(5.0, 80.0)
    order = 1 if axis == 0 else 2
    phi, lq, c = dryden_filter(sig[axis], ln[axis], 9.0, order, dt)
    assert stationary_std(phi, lq, c) == pytest.approx(sig[axis], rel=1e-6)


@pytest.mark.parametrize("order", [1, 2])
def test_the_dryden_state_filter_is_shared_across_intensities(order):
    """The wind speed scales the filter's output only (H is proportional to sigma): winds of two
    speeds share Phi and chol(Qd), which a worker therefore discretises once; and what a caller
    does to the returned arrays does not reach the next flight's filter."""
    phi1, lq1, c1 = dryden_filter(0.7, 120.0, 9.0, order, 0.05)
    phi1[:] = 0.0
    lq1[:] = 0.0
    phi2, lq2, c2 = dryden_filter(2.1, 120.0, 9.0, order, 0.05)
    phi3, lq3, _ = dryden_filter(0.7, 120.0, 9.0, order, 0.05)
    assert np.array_equal(phi2, phi3) and np.array_equal(lq2, lq3)
    assert np.abs(phi2).max() > 0.5 and np.abs(lq2).max() > 0.0
    np.testing.assert_allclose(c2, 3.0 * c1, rtol=1e-15)


def test_dryden_low_altitude_numbers():
    """MIL-F-8785C at h = 100 ft: L_w = 100 ft, L_u = 100 / (0.177 + 0.0823)^1.2 ft,
    sigma_w = 0.1 W20."""
    sig, ln = dryden_sigmas_lengths(10.0, 100 * 0.3048)
    assert ln[2] == pytest.approx(30.48)
    assert ln[0] == pytest.approx(100 / (0.177 + 0.0823) ** 1.2 * 0.3048)
    assert sig[2] == pytest.approx(1.0)
    assert sig[0] == pytest.approx(1.0 / (0.177 + 0.0823) ** 0.4)


#: steady wind and Dryden turbulence only (no gusts); the tests set the rest
TURBULENT = WindParams(speed_m_s=6.0, from_deg=270.0, turbulence=True, turbulence_altitude_m=80.0,
                       turbulence_airspeed_m_s=9.0, gust_rate_per_min=0.0,
                       gust_amplitude_m_s=0.0, gust_length_m=30.0)


def test_generated_wind_statistics():
    wp = TURBULENT
    w = generate_wind(wp, 20000.0, 0.1, np.random.default_rng(0))
    mean = w.mean(axis=0)
    assert mean[0] == pytest.approx(6.0, abs=0.3)  # from the west: blowing east
    assert abs(mean[1]) < 0.3
    sig, _ = dryden_sigmas_lengths(6.0, 80.0)
    assert np.std(w[:, 2]) == pytest.approx(sig[2], rel=0.1)
    calm = generate_wind(dataclasses.replace(wp, speed_m_s=0.0), 10.0, 0.05,
                         np.random.default_rng(0))
    assert np.all(calm == 0.0)


def test_gusts_are_one_minus_cosine():
    wp = dataclasses.replace(TURBULENT, speed_m_s=0.0, turbulence=False, gust_rate_per_min=6.0,
                             gust_amplitude_m_s=4.0, gust_length_m=30.0,
                             turbulence_airspeed_m_s=10.0)
    w = generate_wind(wp, 600.0, 0.05, np.random.default_rng(2))
    sp = np.linalg.norm(w, axis=1)
    assert 2.0 <= sp.max() <= 8.0 + 1e-9
    assert np.all(w[:, 2] == 0.0)
    assert (sp > 0).mean() < 0.9 and (sp > 0).mean() > 0.1


def test_destination_outside_the_map_is_rejected(tmp_path):
    p = _write(tmp_path, "destination_lat_deg = 40.756367", "destination_lat_deg = 40.7700")
    with pytest.raises(ConfigError, match="outside the map's coverage") as e:
        fly(p)
    assert e.value.key == "route.destination"


def test_map_without_heights_is_rejected(tmp_path):
    m = tmp_path / "map.geojson"
    m.write_text('{"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": '
                 '{"type": "Polygon", "coordinates": [[[-73.99, 40.75], [-73.989, 40.75], '
                 '[-73.989, 40.751], [-73.99, 40.75]]]}, "properties": {}}]}')
    p = _write(tmp_path, 'map = ""', f'map = "{m}"')
    with pytest.raises(ConfigError, match="no building footprints") as e:
        fly(p)
    assert e.value.key == "city.map"
