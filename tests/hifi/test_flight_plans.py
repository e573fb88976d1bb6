"""The named delivery flight plans of ``hifi.toml [plans]`` and a campaign's per-flight draws of
the plan and of the sudden low-voltage event (docs/hifi.md, "Flight plans")."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from uascma.cma.scenarios import (
    CampaignFlights,
    ScenarioDistribution,
    campaign_plans,
    draw_scenario,
    scenario_config,
    scenario_fault_config,
)
from uascma.errors import ConfigError
from uascma.hifi import mission as mission_module
from uascma.hifi.config import default_config_path, load_config
from uascma.hifi.contingency.config import load_landing_config
from uascma.hifi.diagnosis.faults import load_fault_config
from uascma.hifi.mission import build_mission
from uascma.hifi.mission_cache import mission_sites
from uascma.streams import named

CONFIGS = Path(default_config_path()).parent


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def test_the_default_config_still_flies_its_route(cfg):
    # the simulator's own default is [route], 2.4 kg, a full pack: the other tests pin its numbers
    assert cfg.plan is None and cfg.with_plan(None) is cfg
    r = cfg.route
    assert (r.start_lon_deg, r.start_lat_deg, r.destination_lon_deg, r.destination_lat_deg) == (
        -74.00209, 40.741562, -73.979252, 40.756367)
    assert cfg.airframe.mass_kg == 2.4 and all(p.soc_initial == 1.0 for p in cfg.packs)
    # the set holds the route itself, which is then the very same mission
    same = cfg.with_plan("chelsea-midtown-east")
    assert same.route == cfg.route and same.packs == cfg.packs
    assert build_mission(same) is build_mission(cfg)
    assert len(cfg.plans) >= 4 and len(set(cfg.plan_names)) == len(cfg.plans)


def test_a_plan_sets_its_route_payload_and_charge_and_keeps_the_rest(cfg):
    for p in cfg.plans:
        c = cfg.with_plan(p.name).with_overrides(battery="P")
        assert c.plan == p.name and c.route == p.route
        assert c.airframe.mass_kg == pytest.approx(2.4 + p.payload_kg)
        assert all(pk.soc_initial == p.soc_initial for pk in c.packs)
        # the health's fades are applied to the plan's pack, as to the default's
        assert c.packs[0].capacity_scale == cfg.with_overrides(battery="P").packs[0].capacity_scale
        assert c.wind == cfg.wind and c.planner == cfg.planner and c.gains == cfg.gains
    assert {p.payload_kg for p in cfg.plans} != {0.0}
    assert {p.soc_initial for p in cfg.plans} != {1.0}


def test_an_unknown_plan_is_one_error_naming_it(cfg):
    with pytest.raises(ConfigError, match=r"plans: unknown flight plan 'nowhere' \(the config's "
                                          r"plans: chelsea-midtown-east, "):
        cfg.with_plan("nowhere")


@pytest.mark.parametrize("edit, key", [
    (("[plans.union-square-kips-bay]", "[plans.Union_Square]"), "plans.Union_Square"),
    (("soc_initial = 0.6", "soc_initial = 0.0"), "plans.union-square-kips-bay.soc_initial"),
    (("payload_kg = 0.35", "payload_kg = -1.0"), "plans.chelsea-piers-tudor-city.payload_kg"),
    (("payload_kg = 0.35\n", ""), "plans.chelsea-piers-tudor-city.payload_kg"),
])
def test_a_bad_plan_in_the_config_names_its_key(tmp_path, edit, key):
    text = (CONFIGS / "hifi.toml").read_text()
    assert text.count(edit[0]) == 1
    path = tmp_path / "hifi.toml"
    path.write_text(text.replace(*edit))
    (tmp_path / "hexacopter.toml").write_text((CONFIGS / "hexacopter.toml").read_text())
    with pytest.raises(ConfigError, match=rf"{re.escape(str(path))}: {re.escape(key)}: "):
        load_config(path)


def test_a_config_without_plans_loads_with_none(tmp_path):
    text = (CONFIGS / "hifi.toml").read_text()
    start, end = text.index("[plans."), text.index("[planner]")
    path = tmp_path / "hifi.toml"
    path.write_text(text[:start] + text[end:])
    (tmp_path / "hexacopter.toml").write_text((CONFIGS / "hexacopter.toml").read_text())
    c = load_config(path)
    assert c.plans == () and c.route == load_config().route


def test_every_declared_plan_is_flyable_and_cached(cfg, monkeypatch):
    lc = load_landing_config()
    missions = {}
    for p in cfg.plans:
        m = build_mission(cfg.with_plan(p.name))
        missions[p.name] = m
        pos = m.plan.positions
        # planned from its start to its destination, inside the ceiling, clear of the fences
        assert np.allclose(pos[0], m.start_m, atol=1e-6) and np.allclose(pos[-1],
                                                                         m.destination_m,
                                                                         atol=1e-6)
        assert pos[:, 2].max() <= cfg.planner.ceiling_m + 1e-6
        assert len(m.city.geofence_violations(pos, 0.0, 0.0)) == 0, p.name
        # the ends lie on the map (its footprints around both), and the plan's flight lasts
        # what a delivery of this vehicle can: between 2 and 8 minutes
        for lon, lat in ((p.route.start_lon_deg, p.route.start_lat_deg),
                         (p.route.destination_lon_deg, p.route.destination_lat_deg)):
            x, y = m.frame.to_local(lon, lat)
            near = [q for q in m.city.polygons if q.distance(_point(x, y)) < 200.0]
            assert len(near) >= 5, (p.name, lon, lat)
        assert 120.0 < m.plan.duration_s < 480.0, (p.name, m.plan.duration_s)
        # landing sites along the whole plan: one within 600 m of every second of it, and the
        # city planner reaches the nearest one from the middle of the plan
        sites = mission_sites(m, lc, cfg.planner.clearance_m, cfg.planner.vertical_clearance_m)
        xy = np.array([[s.x_m, s.y_m] for s in sites])
        every_s = pos[:: max(1, int(1.0 / m.plan.dt_s)), :2]
        gaps = np.min(np.linalg.norm(every_s[:, None, :] - xy[None, :, :], axis=2), axis=1)
        assert gaps.max() < 600.0, (p.name, gaps.max())
        mid = pos[len(pos) // 2]
        site = sites[int(np.argmin(np.linalg.norm(xy - mid[:2], axis=1)))]
        exempt = () if site.building is None else (site.building,)
        landing = m.city_planner.plan(mid, site.position_m, exempt_buildings=exempt,
                                      kind="emergency")
        assert np.linalg.norm(landing.positions[-1] - site.position_m) < 1.0
    # durations differ: the set is not one plan under several names
    durations = sorted(m.plan.duration_s for m in missions.values())
    assert durations[-1] - durations[0] > 120.0
    # every mission is now in the on-disk cache: a new process plans none of them
    mission_module._mission_cached.cache_clear()

    def no_planning(*args, **kwargs):
        raise AssertionError("planned again")

    monkeypatch.setattr(mission_module, "_plan_mission", no_planning)
    for p in cfg.plans:
        m = build_mission(cfg.with_plan(p.name))
        assert m.cache_key is not None
        assert np.array_equal(m.plan.samples, missions[p.name].plan.samples)


def _point(x, y):
    import shapely

    return shapely.Point(float(x), float(y))


def test_a_campaigns_flights_plan_each_mission_once(cfg, monkeypatch):
    # the process that prepares the campaign plans (or loads) every plan's mission; a worker
    # loading the same [hifi] table then finds them in the mission cache
    hifi = _Hifi(plans="all")
    flights = CampaignFlights.load(hifi)
    assert list(flights.missions) == list(cfg.plan_names)
    mission_module._mission_cached.cache_clear()
    calls = []
    real = mission_module._plan_mission
    monkeypatch.setattr(mission_module, "_plan_mission",
                        lambda *a: calls.append(a) or real(*a))
    worker = CampaignFlights.load(hifi)
    assert calls == [] and list(worker.missions) == list(cfg.plan_names)


@dataclasses.dataclass
class _Hifi:
    plans: object = None
    low_voltage_probability: float | None = None
    config: str | None = None
    fault_config: str | None = None
    landing_config: str | None = None
    wind_speed_m_s: tuple = (2.0, 8.0)
    wind_from_deg: tuple = (0.0, 360.0)
    spall_probability: float | None = 0.5
    spall_onset_fraction: tuple | None = None
    medium_fades: tuple = ("capacity", "power")
    observation: str | None = None


def test_campaign_plans_resolve_and_name_a_bad_one(cfg):
    assert campaign_plans(_Hifi(), cfg) == ()
    assert campaign_plans(_Hifi(plans="all"), cfg) == cfg.plan_names
    assert campaign_plans(_Hifi(plans=("union-square-kips-bay",)), cfg) == (
        "union-square-kips-bay",)
    with pytest.raises(ConfigError, match=r"^hifi.plans: unknown flight plan 'nowhere'; the "
                                          r"simulator config \(.*hifi.toml\) has chelsea-"):
        campaign_plans(_Hifi(plans=("union-square-kips-bay", "nowhere")), cfg)
    bare = dataclasses.replace(cfg, plans=())
    with pytest.raises(ConfigError, match=r"hifi.plans: 'all' of a simulator config without"):
        campaign_plans(_Hifi(plans="all"), bare)


DURATIONS = {"a": 200.0, "b": 300.0, "c": 400.0}


def _draw(dist, battery, seed, plans=DURATIONS):
    return draw_scenario(dist, battery, named(seed), plan_duration_s=plans,
                         n_rotors=6, fault_config=load_fault_config(), n_packs=2)


def test_the_plan_and_event_draws_depend_on_the_runs_generator_only():
    dist = ScenarioDistribution(spall_probability=0.5, low_voltage_probability=0.4)
    for seed in range(40):
        g, m, p = (_draw(dist, b, seed) for b in "GMP")
        # the same run: the same plan and event for every battery health (and so every policy
        # and P_o, which the draw is not given)
        assert g.plan == m.plan == p.plan
        assert g.low_voltage_time_s == m.low_voltage_time_s == p.low_voltage_time_s
        assert g.low_voltage_pack == m.low_voltage_pack == p.low_voltage_pack
        assert _draw(dist, "G", seed) == g  # the stream's draw, nothing global
    # the draws before them are those of a campaign with one route and no event: a spec without
    # the new keys flies the runs it always did
    old = ScenarioDistribution(spall_probability=0.5)
    for seed in range(40):
        new = _draw(dist, "M", seed)
        before = draw_scenario(old, "M", named(seed),
                               plan_duration_s=DURATIONS[new.plan], n_rotors=6,
                               fault_config=load_fault_config())
        assert (before.plan, before.low_voltage_time_s) == (None, None)
        assert dataclasses.replace(new, plan=None, low_voltage_time_s=None,
                                   low_voltage_pack=None) == before
        assert "plan" not in before.as_dict() and "low_voltage_time_s" not in before.as_dict()


def test_the_plan_and_event_draws_follow_their_distributions():
    dist = ScenarioDistribution(spall_probability=0.5, low_voltage_probability=0.3)
    lv = load_fault_config().low_voltage
    n = 3000
    draws = [draw_scenario(dist, "G", named(11, i), plan_duration_s=DURATIONS, n_rotors=6,
                           fault_config=load_fault_config(), n_packs=2) for i in range(n)]
    for name in DURATIONS:  # uniform over the plans: binomial 4-sigma bands
        k = sum(d.plan == name for d in draws)
        assert abs(k / n - 1 / 3) < 4 * np.sqrt(2 / 9 / n), (name, k)
    events = [d for d in draws if d.low_voltage_time_s is not None]
    assert abs(len(events) / n - 0.3) < 4 * np.sqrt(0.21 / n)
    for d in events:  # in the config's window of the drawn plan's own duration
        t = DURATIONS[d.plan]
        assert lv.onset_min_fraction * t - 1e-3 <= d.low_voltage_time_s
        assert d.low_voltage_time_s <= lv.onset_max_fraction * t + 1e-3
    assert {d.low_voltage_pack for d in events} == {1, 2}
    assert all(d.low_voltage_pack is None for d in draws if d.low_voltage_time_s is None)
    for d in draws:  # the spall's onset window is a fraction of the drawn plan, too
        if d.spall_time_s is not None:
            assert 0.15 * DURATIONS[d.plan] - 1e-3 <= d.spall_time_s
            assert d.spall_time_s <= 0.65 * DURATIONS[d.plan] + 1e-3
    none = [_draw(ScenarioDistribution(), "G", s) for s in range(200)]
    assert all(d.low_voltage_time_s is None for d in none)


def test_a_scenario_flies_its_plan_and_its_event(cfg):
    fc = load_fault_config()
    sc = _draw(ScenarioDistribution(low_voltage_probability=1.0), "G", 3,
               plans={n: 300.0 for n in cfg.plan_names})
    flight_cfg = scenario_config(cfg, sc)
    assert flight_cfg.plan == sc.plan and flight_cfg.wind.speed_m_s == sc.wind_speed_m_s
    f = scenario_fault_config(fc, sc)
    assert f.low_voltage.enabled and f.low_voltage.time_s == sc.low_voltage_time_s
    assert f.low_voltage.pack == sc.low_voltage_pack
    assert f.low_voltage.resistance_scale == fc.low_voltage.resistance_scale
    quiet = dataclasses.replace(sc, low_voltage_time_s=None, low_voltage_pack=None)
    assert scenario_fault_config(fc, quiet) is fc
