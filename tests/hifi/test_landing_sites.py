"""Landing sites: the Castagno CSV (validation, fuzzed rows), flat-roof extraction, usability."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from uascma.errors import ConfigError, ModelFileError
from uascma.hifi.contingency.config import load_landing_config
from uascma.hifi.world.city import City, LocalFrame
from uascma.hifi.world.landing_sites import (
    CASTAGNO_COLUMNS,
    CastagnoSites,
    RoofSites,
    RoofSiteSettings,
    default_castagno_path,
    load_castagno_csv,
    parse_castagno_csv,
    usable_sites,
)

# sha256 of the upstream file, from data/manhattan/SOURCE.md of the shared folder (benchfiles)
UPSTREAM_SHA256 = "2a46788b1821a4beb0025a5ed8c4800cbd21b91947b2fba4ce017c06e6b43ddc"
HEADER = ",".join(CASTAGNO_COLUMNS)


def test_packaged_csv_is_the_upstream_file_and_parses():
    data = default_castagno_path().read_bytes()
    assert hashlib.sha256(data).hexdigest() == UPSTREAM_SHA256
    rows = load_castagno_csv()
    assert len(rows) == 1828
    assert min(r.risk for r in rows) >= 0.011 - 1e-9 and max(r.risk for r in rows) <= 0.787 + 1e-9
    assert min(r.radius_m for r in rows) >= 2.0 - 1e-6 and max(r.radius_m for r in rows) < 16.3


def test_castagno_sites_in_the_map_frame(mission):
    cfg = load_landing_config()
    src = CastagnoSites(mission.frame, mission.city,
                        datum_offset_m=cfg.sites.castagno_datum_offset_m)
    sites = src.sites()
    rows = load_castagno_csv()
    assert len(sites) == len(rows)
    # round trip to lon/lat reproduces the file's coordinates
    xs = np.array([s.x_m for s in sites])
    ys = np.array([s.y_m for s in sites])
    lon, lat = mission.frame.to_lonlat(xs, ys)
    assert np.allclose(lon, [r.lon_deg for r in rows], atol=1e-9)
    assert np.allclose(lat, [r.lat_deg for r in rows], atol=1e-9)
    on_roof = [(s, r) for s, r in zip(sites, rows) if s.building is not None]
    assert len(on_roof) > 500
    for s, _ in on_roof:
        assert s.altitude_m == pytest.approx(mission.city.heights_m[s.building])
        assert shapely.Point(s.x_m, s.y_m).intersects(mission.city.polygons[s.building])
    # gps.alt is a datum altitude: it sits above the OSM roof by Midtown's ground elevation
    off = np.median([r.alt_m - s.altitude_m for s, r in on_roof])
    assert 5.0 < off < 20.0
    assert cfg.sites.castagno_datum_offset_m == pytest.approx(off, abs=0.5)


def _row(i: int) -> list[str]:
    return [str(-1000 - i), "40.750000", "-73.990000", "30.0", "0.3", "5.0"]


def _text(rows: list[list[str]]) -> str:
    return HEADER + "\n" + "\n".join(",".join(r) for r in rows) + "\n"


@settings(max_examples=60, deadline=None)
@given(lat=st.floats(-90, 90), lon=st.floats(-180, 180), alt=st.floats(-500, 10000),
       risk=st.floats(0, 1), radius=st.floats(0.01, 1000), oid=st.integers(-10**12, 10**12))
def test_valid_rows_round_trip(lat, lon, alt, risk, radius, oid):
    rows = [[str(oid), repr(lat), repr(lon), repr(alt), repr(risk), repr(radius)], _row(1)]
    if oid == -1001:
        rows[1][0] = "7"
    got = parse_castagno_csv(_text(rows))
    assert len(got) == 2
    r = got[0]
    assert (r.osm_id, r.lat_deg, r.lon_deg, r.alt_m, r.risk, r.radius_m, r.line) == (
        oid, lat, lon, alt, risk, radius, 2)


BAD_FIELDS = {
    0: ["x", "1.5", "", "nan"],
    1: ["abc", "nan", "inf", "91", "-90.5", ""],
    2: ["181", "-inf", "east", ""],
    3: ["nan", "1e9", "-1000", "?"],
    4: ["-0.01", "1.5", "nan", "risky"],
    5: ["0", "-3", "inf", "1001", "big"],
}


@settings(max_examples=80, deadline=None)
@given(n=st.integers(1, 12), data=st.data())
def test_a_malformed_row_names_its_line(n, data):
    rows = [_row(i) for i in range(n)]
    k = data.draw(st.integers(0, n - 1), label="bad row")
    how = data.draw(st.sampled_from(["field", "short", "long", "duplicate"]), label="how")
    if how == "field":
        col = data.draw(st.sampled_from(sorted(BAD_FIELDS)), label="column")
        rows[k][col] = data.draw(st.sampled_from(BAD_FIELDS[col]), label="value")
    elif how == "short":
        rows[k] = rows[k][: data.draw(st.integers(1, 5))]
    elif how == "long":
        rows[k] = [*rows[k], "1.0"]
    elif n == 1:
        rows.append(list(rows[0]))
        k = 1
    else:
        k = max(k, 1)
        rows[k][0] = rows[0][0]
    with pytest.raises(ModelFileError) as e:
        parse_castagno_csv(_text(rows), "sites.csv")
    assert e.value.line == k + 2  # header is line 1
    assert f"sites.csv:{k + 2}" in str(e.value)


def test_bad_header_and_empty_file(tmp_path):
    with pytest.raises(ModelFileError, match="header"):
        parse_castagno_csv("id,lat,lon\n1,2,3\n")
    with pytest.raises(ModelFileError) as e:
        parse_castagno_csv("")
    assert e.value.line == 1
    with pytest.raises(ModelFileError, match="no landing sites"):
        parse_castagno_csv(HEADER + "\n")
    with pytest.raises(ModelFileError, match="not found"):
        load_castagno_csv(tmp_path / "missing.csv")


FRAME = LocalFrame(40.75, -73.99)


def _geojson_city(tmp_path, buildings) -> City:
    """A city of axis-aligned boxes (x0, y0, x1, y1 m, height m, roof_shape or None)."""
    feats = []
    for x0, y0, x1, y1, h, roof in buildings:
        lon, lat = FRAME.to_lonlat(np.array([x0, x1, x1, x0, x0]), np.array([y0, y0, y1, y1, y0]))
        props = {"height_m": h}
        if roof is not None:
            props["roof_shape"] = roof
        feats.append({"type": "Feature", "properties": props, "geometry": {
            "type": "Polygon", "coordinates": [[[float(a), float(b)] for a, b in zip(lon, lat)]]}})
    p = tmp_path / "city.geojson"
    p.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return City.from_geojson(p, FRAME)


def test_roof_extraction_rule(tmp_path):
    city = _geojson_city(tmp_path, [
        (0, 0, 40, 20, 30.0, None),        # flat, 40 x 20: inscribed radius 10 m
        (100, 0, 140, 40, 30.0, "gabled"),  # pitched: out
        (200, 0, 204, 30, 30.0, "flat"),    # 4 m wide: inscribed radius 2 m < 3 m: out
        (300, 0, 340, 40, 5.0, "flat"),     # too low: out
        (400, 0, 500, 100, 50.0, "flat"),   # huge: radius capped at 16 m
    ])
    st_ = RoofSiteSettings(min_height_m=8.0, min_pad_radius_m=3.0, max_pad_radius_m=16.0,
                           risk_at_min_pad=0.6)
    sites = RoofSites(city, st_).sites()
    by_b = {s.building: s for s in sites}
    assert sorted(by_b) == [0, 4]
    s0 = by_b[0]
    assert s0.radius_m == pytest.approx(10.0, abs=0.3)
    assert (s0.y_m) == pytest.approx(10.0, abs=0.3)
    assert 10.0 - 0.3 <= s0.x_m <= 30.0 + 0.3
    assert s0.altitude_m == 30.0
    assert s0.risk == pytest.approx(0.6 * 3.0 / s0.radius_m)
    assert by_b[4].radius_m == 16.0
    assert by_b[4].risk == pytest.approx(0.6 * 3.0 / 16.0)


def test_roof_pads_lie_on_their_roofs(mission):
    cfg = load_landing_config()
    sites = RoofSites(mission.city, cfg.roof_sites).sites()
    assert len(sites) > 1000
    rng = np.random.default_rng(0)
    for i in rng.choice(len(sites), 300, replace=False):
        s = sites[i]
        poly = mission.city.polygons[s.building]
        pad = shapely.Point(s.x_m, s.y_m).buffer(0.98 * s.radius_m)
        assert poly.contains(pad)
        assert s.radius_m >= cfg.roof_sites.min_pad_radius_m
        assert s.altitude_m >= cfg.roof_sites.min_height_m
        assert 0.0 <= s.risk <= 1.0


def test_usable_sites_are_clear_of_other_geofences(mission):
    cfg = load_landing_config()
    city = mission.city
    all_sites = (CastagnoSites(mission.frame, city,
                               datum_offset_m=cfg.sites.castagno_datum_offset_m).sites()
                 + RoofSites(city, cfg.roof_sites).sites())
    ok = usable_sites(all_sites, city, cfg.sites, 5.0, 5.0)
    assert 100 < len(ok) < len(all_sites)
    for s in ok:
        assert s.risk <= cfg.sites.max_risk and s.altitude_m <= cfg.sites.max_altitude_m
        z = s.altitude_m + cfg.sites.touchdown_height_m
        bad = city.geofence_violations(np.array([[s.x_m, s.y_m, z]]), 5.0, 5.0,
                                       exempt=(s.building,))
        assert len(bad) == 0
    strict = usable_sites(all_sites, city, dataclasses.replace(cfg.sites, max_risk=0.2), 5.0, 5.0)
    assert all(s.risk <= 0.2 for s in strict) and len(strict) < len(ok)


def test_landing_config_errors_name_the_key(tmp_path):
    good = load_landing_config()
    assert good.landpract.n_segments == 10 and math.isclose(good.parachute.canopy_diameter_m, 1.5)
    text = (tmp_path / "x").parent
    src = load_landing_config().path
    base = open(src).read()
    for patch, key in ((base.replace("n_segments = 10", "n_segments = 2.5"),
                        "landpract.n_segments"),
                       (base.replace("max_risk = 0.6", "max_risk = 1.5"), "sites.max_risk"),
                       (base + "\n[parachute2]\n", "parachute2"),
                       (base.replace("canopy_diameter_m = 1.5", "canopy_diameter_m = 0"),
                        "parachute.canopy_diameter_m"),
                       (base.replace("max_speed_m_s = 9.0", "max_speed = 9.0"),
                        "footprint.max_speed")):
        p = text / "landing.toml"
        p.write_text(patch)
        with pytest.raises(ConfigError) as e:
            load_landing_config(p)
        assert e.value.key == key, str(e.value)
