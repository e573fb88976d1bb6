"""LandPract: equal-length checkpoints, the pre-flight database (geofence clearance, energy),
the query (nearest checkpoint, largest RM) and the on-disk cache."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from uascma.errors import ModelFileError
from uascma.hifi.contingency.config import LandPractSettings, load_landing_config
from uascma.hifi.contingency.landpract import (
    LandPractDatabase,
    build_landpract,
    checkpoints,
    load_or_build,
    trajectory_energy_wh,
)
from uascma.hifi.vehicle.trajectory import Trajectory, time_parametrize
from uascma.hifi.world.landing_sites import CastagnoSites, RoofSites, usable_sites

SMALL = LandPractSettings(n_segments=4, max_site_distance_m=400.0, sites_per_checkpoint=2)


@pytest.fixture(scope="module")
def sites(mission):
    lc = load_landing_config()
    city = mission.city
    off = lc.sites.castagno_datum_offset_m
    return usable_sites(CastagnoSites(mission.frame, city, datum_offset_m=off).sites()
                        + RoofSites(city, lc.roof_sites).sites(), city, lc.sites, 5.0, 5.0)


@pytest.fixture(scope="module")
def db(mission, sites, cfg):
    return build_landpract(mission.plan, sites, mission.city_planner, cfg.airframe, SMALL,
                           load_landing_config().sites)


def test_checkpoints_divide_a_straight_plan_into_equal_segments():
    pts = np.array([[0.0, 0.0, 50.0], [300.0, 0.0, 50.0], [300.0, 400.0, 50.0]])
    plan = time_parametrize(pts, 9.0, 3.0, 2.0, 2.0, 3.0, smooth_m=0.0)
    cps = checkpoints(plan, 7)
    length = plan.length_m
    line = shapely.LineString(plan.positions)
    assert [c.index for c in cps] == list(range(7))
    for c in cps:
        assert c.distance_m == pytest.approx(length * c.index / 7)
        # on the path, at that arc length from the start
        assert line.distance(shapely.Point(c.position_m[:2])) < 1e-6
        assert line.project(shapely.Point(c.position_m[:2])) == pytest.approx(c.distance_m,
                                                                            abs=1e-6)
        assert np.allclose(plan.at(c.plan_time_s)[0:3], c.position_m, atol=1e-9)


def test_checkpoints_on_the_mission_are_equally_spaced(mission):
    cps = checkpoints(mission.plan, 10)
    d = np.diff([c.distance_m for c in cps])
    assert np.allclose(d, mission.plan.length_m / 10)
    assert cps[0].plan_time_s == 0.0 and cps[-1].plan_time_s < mission.plan.duration_s


def test_hover_energy_is_momentum_theory(airframe):
    """A 10 s hover costs the ideal induced power over the figure of merit and efficiency."""
    s = np.zeros((201, 10))
    s[:, 2] = 30.0
    hover = Trajectory(s, 0.05)
    af = airframe
    for n in (6, 4):
        t = af.mass_kg * af.gravity_m_s2 / n
        area = math.pi * af.rotor_radius_m**2
        p = n * t**1.5 / math.sqrt(2 * af.air_density_kg_m3 * area) / af.figure_of_merit
        p = p / af.motor_esc_efficiency + af.avionics_power_w
        assert trajectory_energy_wh(hover, af, n) == pytest.approx(p * 10.0 / 3600.0, rel=1e-9)
    # docs/hifi.md: 227 W on six rotors, 275 W on four
    assert trajectory_energy_wh(hover, af) * 360.0 == pytest.approx(227.0, abs=1.0)
    assert trajectory_energy_wh(hover, af, 4) * 360.0 == pytest.approx(275.0, abs=1.0)


def test_every_stored_trajectory_clears_the_geofences(db, mission, cfg):
    st = cfg.planner
    assert len(db.entries) >= 4
    touchdown = load_landing_config().sites.touchdown_height_m
    for e in db.entries:
        tr = e.trajectory
        cp = db.checkpoints[e.checkpoint]
        viol = mission.city.geofence_violations(tr.positions, st.clearance_m,
                                                st.vertical_clearance_m,
                                                exempt=(e.site.building,))
        assert len(viol) == 0, e.site.id
        assert np.allclose(tr.positions[0], cp.position_m)
        assert np.allclose(tr.positions[-1], e.site.position_m + np.array([0, 0, touchdown]))
        assert e.flight_time_s == tr.duration_s
        h = np.hypot(*(e.site.position_m[:2] - cp.position_m[:2]))
        assert h <= SMALL.max_site_distance_m
        # energy: between hover power x time and the 1 Hz load profile's sum; quadrotor costs more
        assert e.energy_wh[1] > e.energy_wh[0] > 0
        assert e.load_w[0].sum() / 3600.0 == pytest.approx(e.energy_wh[0], rel=0.05)
    per_cp = {}
    for e in db.entries:
        per_cp.setdefault(e.checkpoint, []).append(e)
    assert all(len(v) <= SMALL.sites_per_checkpoint for v in per_cp.values())


def test_query_takes_the_nearest_checkpoint_and_the_largest_rm(db):
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = db.checkpoints[rng.integers(len(db.checkpoints))].position_m + rng.normal(0, 20, 3)
        d = [np.linalg.norm(c.position_m - p) for c in db.checkpoints]
        k = int(np.argmin(d))
        t_eod = float(rng.uniform(30, 200))
        ch = db.query(p, t_eod)
        mine = db.entries_from(k)
        if not mine:
            assert ch is None
            continue
        assert ch.checkpoint.index == k
        best = max(1 - e.flight_time_s / t_eod for e in mine)
        assert ch.reachability_margin == pytest.approx(best)
        assert ch.distance_to_checkpoint_m == pytest.approx(d[k])
    # per-entry EOD: an entry made cheap wins although it is not the shortest
    k = next(e.checkpoint for e in db.entries if len(db.entries_from(e.checkpoint)) > 1)
    mine = db.entries_from(k)
    longest = max(mine, key=lambda e: e.flight_time_s)
    ch = db.query(db.checkpoints[k].position_m,
                  lambda e: 1e4 if e is longest else e.flight_time_s)
    assert ch.entry is longest and ch.t_eod_s == 1e4
    # just past a checkpoint: the nearest is behind; with the plan time, the next one ahead
    c1 = db.checkpoints[1]
    p = c1.position_m + c1.velocity_m_s * 2.0
    assert db.nearest_checkpoint(p).index == 1
    assert db.nearest_checkpoint(p, c1.plan_time_s + 2.0).index == 2
    last = db.checkpoints[-1]
    assert db.nearest_checkpoint(last.position_m, last.plan_time_s + 99.0).index == last.index


def test_database_round_trips_and_is_cached(db, mission, sites, cfg, tmp_path):
    path = db.save(tmp_path / "db.npz")
    back = LandPractDatabase.load(path, expected_key=db.key)
    assert len(back.entries) == len(db.entries) and back.key == db.key
    for a, b in zip(db.entries, back.entries):
        assert np.array_equal(a.trajectory.samples, b.trajectory.samples)
        assert a.site == b.site and a.flight_time_s == b.flight_time_s
        assert np.array_equal(a.energy_wh, b.energy_wh) and np.array_equal(a.load_w, b.load_w)
    for a, b in zip(db.checkpoints, back.checkpoints):
        assert np.array_equal(a.position_m, b.position_m) and a.plan_time_s == b.plan_time_s
    with pytest.raises(ModelFileError, match="stale"):
        LandPractDatabase.load(path, expected_key="0" * 64)
    # the cache: built once, then loaded without planning
    calls = []

    def factory():
        calls.append(1)
        return mission.city_planner

    lc = load_landing_config()
    small = LandPractSettings(n_segments=2, max_site_distance_m=300.0, sites_per_checkpoint=1)
    a = load_or_build(tmp_path / "cache", mission.plan, sites, factory, cfg.airframe, small,
                      lc.sites, cfg.planner)
    b = load_or_build(tmp_path / "cache", mission.plan, sites, factory, cfg.airframe, small,
                      lc.sites, cfg.planner)
    assert calls == [1] and a.key == b.key and len(a.entries) == len(b.entries)
    files = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert files == [f"landpract-{a.key[:16]}.npz"]  # no temporary files left
    # a different site list is a different database
    c = load_or_build(tmp_path / "cache", mission.plan, sites[:-1], factory, cfg.airframe, small,
                      lc.sites, cfg.planner)
    assert c.key != a.key and calls == [1, 1]


def test_corrupt_database_is_a_model_file_error(tmp_path):
    p = tmp_path / "bad.npz"
    p.write_bytes(b"not a zip file")
    with pytest.raises(ModelFileError) as e:
        LandPractDatabase.load(p)
    assert str(p) in str(e.value)
    with pytest.raises(ModelFileError, match="not found"):
        LandPractDatabase.load(tmp_path / "none.npz")


def test_a_stored_landing_is_flown_onto_its_roof(db, mission, cfg):
    """In a 1 Hz decision hook, 15 s before a checkpoint: the query's landing, spliced onto the
    rest of the nominal plan, is swapped in; the flight ends LANDED on that site's roof."""
    from uascma.hifi.contingency.landpract import splice
    from uascma.hifi.mission import build_flight
    from uascma.hifi.vehicle.flight import ExitStatus

    cp = next(c for c in db.checkpoints[1:] if db.entries_from(c.index))
    t_switch = float(math.floor(cp.plan_time_s) - 15.0)
    got = {}

    def decide(sim, t_s):
        if abs(t_s - t_switch) < 1e-9:
            ch = db.query(mission.plan.at(cp.plan_time_s)[0:3], 300.0)
            tr = splice(sim.plan, sim.plan_time_s, ch)
            assert tr is not None
            got.update(choice=ch, plan=tr)
            sim.set_plan(tr)

    sim = build_flight(cfg.with_overrides(wind_speed_m_s=0.0), mission, decision=decide)
    rec = sim.run()
    assert rec.exit_status is ExitStatus.LANDED, rec.reason
    site = got["choice"].entry.site
    end = rec.log[-1, 1:4]
    assert np.hypot(end[0] - site.x_m, end[1] - site.y_m) < min(site.radius_m, 2.0)
    assert mission.city.building_at(end[0], end[1], end[2] - 2.0) == site.building
    assert rec.max_tracking_error_m < 1.5
    # the splice joins the nominal plan and the stored landing without a jump
    steps = np.linalg.norm(np.diff(got["plan"].positions, axis=0), axis=1)
    assert steps.max() < 9.0 * mission.plan.dt_s * 1.5
    late = splice(mission.plan, cp.plan_time_s + 5.0, got["choice"])
    assert late is None
    # the stored energy model against the simulated battery power over the stored landing
    from uascma.hifi.contingency.landpract import load_profile_w

    stored = got["choice"].entry.trajectory
    t0 = t_switch + (len(got["plan"].samples) - len(stored.samples)) * stored.dt_s
    t = rec.column("t_s")
    seg = (t >= t0) & (t <= rec.flight_time_s)
    sim_wh = np.trapezoid(rec.column("power_w")[seg], t[seg]) / 3600.0
    k = int((rec.flight_time_s - t0) / stored.dt_s)
    model = load_profile_w(stored, cfg.airframe)[: k + 1]
    model_wh = np.trapezoid(model, dx=stored.dt_s) / 3600.0
    assert model_wh == pytest.approx(sim_wh, rel=0.05)


@pytest.mark.slow
def test_the_docs_example_runs(tmp_path, monkeypatch):
    """docs/landing.md's Python example (builds the full database: ~20 s)."""
    import re
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "landing.md").read_text()
    code = re.search(r"```python\n(.*?)```", doc, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    ns: dict = {}
    exec(compile(code, "docs/landing.md", "exec"), ns)
    assert ns["rec"].exit_status.value == "landed"
    assert any(p.name.startswith("landpract-") for p in (tmp_path / "cache").iterdir())


def test_mission_map_figure_is_written(db, mission, sites, tmp_path):
    from uascma.report.landing import figure_landpract_map

    p = figure_landpract_map(tmp_path / "map.png", mission.city, mission.plan.positions[:, :2],
                             sites, db)
    assert p.stat().st_size > 20_000


def test_truncated_or_inconsistent_database_files_are_model_file_errors(db, tmp_path):
    good = db.save(tmp_path / "db.npz").read_bytes()
    rng = np.random.default_rng(2)
    for cut in [10, 100, len(good) // 2, len(good) - 30, *rng.integers(1, len(good) - 1, 6)]:
        p = tmp_path / f"cut{cut}.npz"
        p.write_bytes(good[:cut])
        with pytest.raises(ModelFileError):
            LandPractDatabase.load(p)
    with np.load(tmp_path / "db.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["sample_offsets"] = arrays["sample_offsets"][:-1]
    bad = tmp_path / "shapes.npz"
    np.savez(bad, **arrays)
    with pytest.raises(ModelFileError, match="inconsistent"):
        LandPractDatabase.load(bad)
    del arrays["loads"]
    np.savez(bad, **arrays)
    with pytest.raises(ModelFileError, match="missing array 'loads'"):
        LandPractDatabase.load(bad)
