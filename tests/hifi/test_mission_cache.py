"""The on-disk mission cache: a cached mission is the fresh one, a changed input rebuilds it,
a damaged entry is rebuilt with one warning (a log record) and never trusted.

A small map of its own (six buildings around a 300 m route) keeps each build well under a
second.
"""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from uascma.hifi import mission as mission_module
from uascma.hifi import mission_cache
from uascma.hifi.config import default_config_path, load_config
from uascma.hifi.mission import build_mission
from uascma.hifi.world.landing_sites import LandingSite

START = (-74.0000, 40.7500)
DESTINATION = (-73.9965, 40.7510)
#: (lon, lat, height m) of the buildings' south-west corners; 40 m x 40 m footprints
BUILDINGS = [(-74.0010, 40.7490, 30.0), (-73.9960, 40.7490, 45.0), (-74.0010, 40.7515, 25.0),
             (-73.9960, 40.7515, 60.0), (-73.9985, 40.7503, 50.0), (-73.9978, 40.7497, 35.0)]
D_LON, D_LAT = 0.00047, 0.00036  # about 40 m at 40.75 N


def write_map(path: Path, buildings=BUILDINGS) -> Path:
    features = [{"type": "Feature", "properties": {"height_m": h, "name": f"b{i}"},
                 "geometry": {"type": "Polygon", "coordinates": [[
                     [lon, lat], [lon + D_LON, lat], [lon + D_LON, lat + D_LAT],
                     [lon, lat + D_LAT], [lon, lat]]]}}
                for i, (lon, lat, h) in enumerate(buildings)]
    path.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    return path


def write_config(folder: Path, map_path: Path, **replacements: str) -> Path:
    text = default_config_path().read_text()
    subs = {'map = ""': f'map = "{map_path}"',
            "start_lon_deg = -74.00209": f"start_lon_deg = {START[0]}",
            "start_lat_deg = 40.741562": f"start_lat_deg = {START[1]}",
            "destination_lon_deg = -73.979252": f"destination_lon_deg = {DESTINATION[0]}",
            "destination_lat_deg = 40.756367": f"destination_lat_deg = {DESTINATION[1]}",
            **replacements}
    for old, new in subs.items():
        assert old in text, old
        text = text.replace(old, new, 1)
    path = folder / "hifi.toml"
    path.write_text(text)
    return path


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "missions"
    monkeypatch.setenv(mission_cache.ENV, str(folder))
    mission_module._mission_cached.cache_clear()
    yield folder
    mission_module._mission_cached.cache_clear()


@pytest.fixture
def small(tmp_path):
    map_path = write_map(tmp_path / "city.geojson")
    return map_path, write_config(tmp_path, map_path)


def load_fresh(cfg):
    """The mission of ``cfg`` from a new process's point of view: the in-process cache emptied
    (the disk cache is used when there is one)."""
    mission_module._mission_cached.cache_clear()
    return build_mission(cfg)


def planned_afresh(cfg):
    """The mission computed from the inputs, with no cache at all."""
    r = cfg.route
    route = (r.start_lon_deg, r.start_lat_deg, r.start_altitude_m, r.destination_lon_deg,
             r.destination_lat_deg, r.destination_altitude_m)
    return mission_module._plan_mission(cfg.city_map, cfg.height_property, route, cfg.planner)


def assert_same_mission(a, b):
    assert a.frame == b.frame and a.planner == b.planner
    assert len(a.city.polygons) == len(b.city.polygons)
    assert all(p.equals_exact(q, 0.0) for p, q in zip(a.city.polygons, b.city.polygons))
    assert all(np.array_equal(p.exterior.coords, q.exterior.coords)
               for p, q in zip(a.city.polygons, b.city.polygons))
    np.testing.assert_array_equal(a.city.heights_m, b.city.heights_m)
    assert a.city.names == b.city.names and a.city.map_bounds_m == b.city.map_bounds_m
    assert a.city.source == b.city.source
    np.testing.assert_array_equal(a.plan.samples, b.plan.samples)
    assert a.plan.dt_s == b.plan.dt_s and a.plan.kind == b.plan.kind
    assert a.plan.meta.keys() == b.plan.meta.keys()
    for k, v in a.plan.meta.items():
        if isinstance(v, np.ndarray):
            np.testing.assert_array_equal(v, b.plan.meta[k])
        else:
            assert v == b.plan.meta[k] and type(v) is type(b.plan.meta[k]), k
    np.testing.assert_array_equal(a.heightmap.heights_m, b.heightmap.heights_m)
    assert (a.heightmap.x0_m, a.heightmap.y0_m, a.heightmap.res_m) == (
        b.heightmap.x0_m, b.heightmap.y0_m, b.heightmap.res_m)
    np.testing.assert_array_equal(a.start_m, b.start_m)
    np.testing.assert_array_equal(a.destination_m, b.destination_m)


def entries(folder: Path, kind: str = "mission") -> list[Path]:
    return sorted(folder.glob(f"{kind}-*.npz"))


def test_cached_mission_is_the_fresh_mission(cache, small, capsys):
    cfg = load_config(small[1])
    first = build_mission(cfg)
    assert len(entries(cache)) == 1 and first.cache_key is not None
    loaded = load_fresh(cfg)
    assert loaded is not first  # read back from the disk, not the process's cache
    assert loaded.cache_key == first.cache_key
    assert_same_mission(loaded, planned_afresh(cfg))
    assert capsys.readouterr().err == ""
    # the planner built over the cached mission sees the same geofences as one built afresh
    fence = loaded.city_planner.fence
    assert len(entries(cache, "fence")) == 1
    again = load_fresh(cfg).city_planner.fence
    direct = planned_afresh(cfg).city_planner.fence  # no key: rasterised, not cached
    for f in (again, direct):
        np.testing.assert_array_equal(f.heights_m, fence.heights_m)
        assert (f.x0_m, f.y0_m, f.res_m) == (fence.x0_m, fence.y0_m, fence.res_m)


def test_changed_map_rebuilds(cache, small):
    map_path, config_path = small
    cfg = load_config(config_path)
    before = build_mission(cfg)
    taller = [(lon, lat, h + 10.0 if i == 4 else h) for i, (lon, lat, h) in enumerate(BUILDINGS)]
    write_map(map_path, taller)
    after = load_fresh(cfg)
    assert after.cache_key != before.cache_key and len(entries(cache)) == 2
    assert after.city.heights_m[4] == before.city.heights_m[4] + 10.0
    assert_same_mission(after, planned_afresh(cfg))


@pytest.mark.parametrize("old, new", [
    ("cruise_speed_m_s = 9.0", "cruise_speed_m_s = 7.0"),
    (f"destination_lat_deg = {DESTINATION[1]}", "destination_lat_deg = 40.7512"),
    ('height_property = "height_m"', 'height_property = "height"'),
])
def test_changed_config_rebuilds(cache, small, tmp_path, old, new):
    map_path, config_path = small
    cfg = load_config(config_path)
    before = build_mission(cfg)
    if "height_property" in old:  # the other property must exist in the map
        doc = json.loads(map_path.read_text())
        for f in doc["features"]:
            f["properties"]["height"] = f["properties"]["height_m"]
        map_path.write_text(json.dumps(doc))
        mission_module._mission_cached.cache_clear()
        before = build_mission(cfg)
    text = config_path.read_text()
    assert old in text
    changed = tmp_path / "changed.toml"
    changed.write_text(text.replace(old, new, 1))
    after = load_fresh(load_config(changed))
    assert after.cache_key != before.cache_key
    assert_same_mission(after, planned_afresh(load_config(changed)))


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "other key"])
def test_damaged_entry_is_rebuilt_with_a_notice(cache, small, caplog, damage):
    cfg = load_config(small[1])
    build_mission(cfg)
    (path,) = entries(cache)
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(data[:1000] + bytes(len(data) - 2000) + data[-1000:])
    elif damage == "empty":
        path.write_bytes(b"")
    else:  # a well-formed entry of another mission under this name
        other = write_config(small[1].parent, small[0],
                             **{"cruise_speed_m_s = 9.0": "cruise_speed_m_s = 8.0"})
        load_fresh(load_config(other))
        (other_path,) = [p for p in entries(cache) if p != path]
        path.write_bytes(other_path.read_bytes())
    caplog.clear()
    rebuilt = load_fresh(cfg)
    err = [r.getMessage() for r in caplog.records]
    assert len(err) == 1, err
    assert caplog.records[0].levelno == logging.WARNING
    assert err[0].startswith(f"mission cache entry {path} is damaged (")
    assert err[0].endswith("); rebuilding it")
    assert_same_mission(rebuilt, planned_afresh(cfg))
    # the entry was rewritten whole: the next process reads it silently
    caplog.clear()
    load_fresh(cfg)
    assert not caplog.records
    assert not list(cache.glob(".*.tmp"))


def test_cache_off_writes_nothing(tmp_path, small, monkeypatch):
    monkeypatch.setenv(mission_cache.ENV, "off")
    mission_module._mission_cached.cache_clear()
    try:
        m = build_mission(load_config(small[1]))
    finally:
        mission_module._mission_cached.cache_clear()
    assert m.cache_key is None and not list(tmp_path.rglob("*.npz"))


def test_sites_round_trip(cache, small):
    m = build_mission(load_config(small[1]))
    sites = [LandingSite("roof:3", 1.5, -2.25, 60.0, 4.0, 0.125, 3, "roofs"),
             LandingSite("castagno:17", 1e-9, 3.0, 12.5, 2.0, 1.0, None, "castagno")]
    calls = []

    def build():
        calls.append(1)
        return list(sites)

    rules = {"max_risk": 0.5}
    assert mission_cache.cached_sites(m, rules, build) == sites
    assert mission_cache.cached_sites(m, rules, build) == sites and len(calls) == 1
    assert mission_cache.cached_sites(m, {"max_risk": 0.4}, build) == sites and len(calls) == 2
    assert mission_cache.cached_sites(replace(m, cache_key=None), rules, build) == sites
    assert len(calls) == 3  # no key, no cache
    assert mission_cache.cached_sites(m, {"none": 1}, lambda: []) == []
    assert mission_cache.cached_sites(m, {"none": 1}, build) == []


def test_wind_filters_from_the_cache_are_scipys_bit_for_bit(cache, monkeypatch, caplog):
    """The Dryden state filters loaded from the cache are the computed arrays to the last bit, so
    the wind is the same; a damaged entry is rebuilt with one line."""
    from uascma.hifi.vehicle import wind

    params = load_config().wind
    keys = wind.state_filter_keys(params, 0.05)
    assert len(keys) == 3
    computed = {k: wind._compute_state_filter(*k) for k in keys}
    monkeypatch.setattr(wind, "_FILTERS", {})
    mission_cache.cached_wind_filters(params, 0.05)  # computes and stores
    (entry,) = cache.glob("wind-*.npz")
    monkeypatch.setattr(wind, "_FILTERS", {})
    mission_cache.cached_wind_filters(params, 0.05)  # loads
    for k in keys:
        for got, want in zip(wind._FILTERS[k], computed[k], strict=True):
            assert got.tobytes() == want.tobytes() and got.shape == want.shape
    w1 = wind.generate_wind(params, 30.0, 0.05, np.random.default_rng(4))
    monkeypatch.setattr(wind, "_FILTERS", {})
    w2 = wind.generate_wind(params, 30.0, 0.05, np.random.default_rng(4))  # computed anew
    assert w1.tobytes() == w2.tobytes()
    entry.write_bytes(entry.read_bytes()[:100])
    monkeypatch.setattr(wind, "_FILTERS", {})
    caplog.clear()
    mission_cache.cached_wind_filters(params, 0.05)
    assert caplog.text.count("damaged") == 1
    assert wind._FILTERS[keys[0]][0].tobytes() == computed[keys[0]][0].tobytes()
    calm = replace(params, turbulence=False)
    assert wind.state_filter_keys(calm, 0.05) == []
