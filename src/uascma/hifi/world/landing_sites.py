"""Emergency landing sites behind one interface: Castagno & Atkins rooftops and flat roofs.

A :class:`LandingSite` is a touchdown pad in the local metric frame of the city map
(:class:`uascma.hifi.world.city.LocalFrame`): horizontal position (m east, m north), altitude of the
pad above ground (m), radius (m) and a risk in [0, 1]; ``building`` is the index of the city
building it sits on (its geofence is exempt when a landing is planned onto it), or None.

Two sources implement :class:`LandingSiteSource` (``.name``, ``.sites()``):

- :class:`CastagnoSites`: the rooftop landing sites of Castagno & Atkins ("Map-Based Planning
  for Small UAS Rooftop Landing"), packaged as ``data/landing_sites_midtown_castagno.csv`` (MIT,
  pymultiastar; ``data/ATTRIBUTION.md``). The file's ``gps.alt`` is the roof's altitude above the
  datum, about 11.7 m above the OSM roof height below it (Midtown's ground elevation): a site on
  a mapped roof takes that roof's height, others ``gps.alt`` minus ``castagno_datum_offset_m``.
- :class:`RoofSites`: flat roofs extracted from the building polygons (rule in
  :class:`RoofSites`).

:func:`usable_sites` keeps the sites a landing can be planned to (risk, altitude, and the pad
outside every other building's geofence).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Protocol

import numpy as np
import shapely

from uascma.errors import ModelFileError
from uascma.hifi.world.city import City, LocalFrame, read_map
from uascma.io import read_text


@dataclass(frozen=True)
class SiteSettings:
    """Which landing sites are usable (``[sites]`` of ``configs/landing.toml``, loaded by
    :func:`uascma.hifi.contingency.config.load_landing_config`)."""

    max_risk: float
    max_altitude_m: float
    castagno_datum_offset_m: float
    touchdown_height_m: float


@dataclass(frozen=True)
class RoofSiteSettings:
    """The flat-roof extraction rule (``[roof_sites]`` of ``configs/landing.toml``)."""

    min_height_m: float
    min_pad_radius_m: float
    max_pad_radius_m: float
    risk_at_min_pad: float


CASTAGNO_COLUMNS = ("osm_id", "gps.lat", "gps.lon", "gps.alt", "landing_site_risk", "radius")


def default_castagno_path() -> Path:
    """Path of the packaged Castagno & Atkins rooftop landing-site CSV."""
    return Path(str(resources.files("uascma") / "hifi" / "world" / "data"
                    / "landing_sites_midtown_castagno.csv"))


@dataclass(frozen=True)
class LandingSite:
    """A touchdown pad: ``x_m``, ``y_m`` local frame (m), ``altitude_m`` above ground (m),
    ``radius_m`` (m), ``risk`` in [0, 1], ``building`` (city index or None), ``source``."""

    id: str
    x_m: float
    y_m: float
    altitude_m: float
    radius_m: float
    risk: float
    building: int | None = None
    source: str = ""

    @property
    def position_m(self) -> np.ndarray:
        """(3,) m: x, y, altitude of the pad."""
        return np.array([self.x_m, self.y_m, self.altitude_m])


class LandingSiteSource(Protocol):
    """Anything that lists landing sites in the city's local frame."""

    name: str

    def sites(self) -> list[LandingSite]:
        """Every landing site of the source, in the city's local metric frame."""
        ...


@dataclass(frozen=True)
class CastagnoRow:
    """One validated row of the Castagno CSV (degrees, m, -)."""

    line: int
    osm_id: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    risk: float
    radius_m: float


def _field(v: str, name: str, line: int, path: str, lo: float, hi: float) -> float:
    try:
        x = float(v)
    except ValueError:
        raise ModelFileError(f"column {name!r}: {v!r} is not a number", path=path,
                             line=line) from None
    if not math.isfinite(x) or not lo <= x <= hi:
        raise ModelFileError(f"column {name!r}: {v} is outside [{lo}, {hi}]", path=path,
                             line=line)
    return x


def parse_castagno_csv(text: str, path: str = "<string>") -> list[CastagnoRow]:
    """Parse and validate the Castagno CSV text; ModelFileError naming the line if malformed.

    Header: exactly :data:`CASTAGNO_COLUMNS`. Each row: six fields; integer ``osm_id`` (unique);
    lat in [-90, 90], lon in [-180, 180], altitude in [-500, 10000] m, risk in [0, 1], radius in
    (0, 1000] m, all finite.
    """
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise ModelFileError("empty file: expected a header "
                             f"{','.join(CASTAGNO_COLUMNS)}", path=path, line=1) from None
    except csv.Error as e:
        raise ModelFileError(f"unreadable CSV: {e}", path=path, line=1) from None
    if tuple(h.strip() for h in header) != CASTAGNO_COLUMNS:
        raise ModelFileError(f"header must be {','.join(CASTAGNO_COLUMNS)}, got "
                             f"{','.join(header)!r}", path=path, line=1)
    rows: list[CastagnoRow] = []
    seen: dict[int, int] = {}
    while True:
        try:
            rec = next(reader)
        except StopIteration:
            break
        except csv.Error as e:
            raise ModelFileError(f"unreadable CSV: {e}", path=path,
                                 line=reader.line_num) from None
        line = reader.line_num
        if not rec or all(not f.strip() for f in rec):
            continue
        if len(rec) != len(CASTAGNO_COLUMNS):
            raise ModelFileError(f"expected {len(CASTAGNO_COLUMNS)} fields, got {len(rec)}",
                                 path=path, line=line)
        try:
            oid = int(rec[0].strip())
        except ValueError:
            raise ModelFileError(f"column 'osm_id': {rec[0]!r} is not an integer", path=path,
                                 line=line) from None
        if oid in seen:
            raise ModelFileError(f"osm_id {oid} repeats line {seen[oid]}", path=path, line=line)
        seen[oid] = line
        rows.append(CastagnoRow(
            line=line, osm_id=oid,
            lat_deg=_field(rec[1], "gps.lat", line, path, -90.0, 90.0),
            lon_deg=_field(rec[2], "gps.lon", line, path, -180.0, 180.0),
            alt_m=_field(rec[3], "gps.alt", line, path, -500.0, 10000.0),
            risk=_field(rec[4], "landing_site_risk", line, path, 0.0, 1.0),
            radius_m=_field(rec[5], "radius", line, path, 1e-9, 1000.0),
        ))
    if not rows:
        raise ModelFileError("no landing sites after the header", path=path, line=2)
    return rows


def load_castagno_csv(path: str | Path | None = None) -> list[CastagnoRow]:
    """Read and validate a Castagno-format CSV (default: the packaged file)."""
    p = Path(path) if path is not None else default_castagno_path()
    text = read_text(p, max_bytes=MAX_SITES_BYTES, what="landing-site", error=ModelFileError)
    return parse_castagno_csv(text, str(p))


#: Largest landing-site file read (the packaged one is 108 kB); the memory budget may set a
#: lower limit
MAX_SITES_BYTES = 64 * 2**20


class CastagnoSites:
    """The Castagno & Atkins rooftop sites in ``frame``.

    With ``city``, a site inside a mapped footprint takes that building's roof height and index
    (so the pad agrees with the obstacles the planner and the collision check use); a site on no
    mapped roof takes ``gps.alt - datum_offset_m`` and ``building=None``.
    """

    name = "castagno"

    def __init__(self, frame: LocalFrame, city: City | None = None,
                 path: str | Path | None = None, *, datum_offset_m: float):
        self.frame = frame
        self.city = city
        self.path = path
        self.datum_offset_m = datum_offset_m
        self._sites: list[LandingSite] | None = None

    def sites(self) -> list[LandingSite]:
        """All sites of the file (validated on first call)."""
        if self._sites is None:
            rows = load_castagno_csv(self.path)
            lon = np.array([r.lon_deg for r in rows])
            lat = np.array([r.lat_deg for r in rows])
            xs, ys = self.frame.to_local(lon, lat)
            out = []
            for r, x, y in zip(rows, xs, ys, strict=True):
                b = self.city.building_at(float(x), float(y), 0.0) if self.city else None
                alt = (float(self.city.heights_m[b]) if b is not None and self.city is not None
                       else r.alt_m - self.datum_offset_m)
                out.append(LandingSite(f"castagno:{r.osm_id}", float(x), float(y), alt,
                                       r.radius_m, r.risk, b, self.name))
            self._sites = out
        return list(self._sites)


class RoofSites:
    """Flat roofs large enough for the vehicle, extracted from the city's building polygons.

    Rule (``[roof_sites]`` of ``configs/landing.toml``): a building gives one site if

    1. its roof height is at least ``min_height_m``;
    2. its roof is flat: the map's ``roof_shape`` tag is ``flat`` or absent (OSM tags pitched
       roofs as ``gabled``, ``hipped``, ...; Manhattan's untagged roofs are overwhelmingly flat);
    3. the largest circle inscribed in its footprint (shapely ``maximum_inscribed_circle``) has
       a radius of at least ``min_pad_radius_m`` (vehicle half-span + tracking bound).

    The pad is that circle's centre, radius min(inscribed radius, ``max_pad_radius_m``), at roof
    height; risk = ``risk_at_min_pad * min_pad_radius_m / radius`` (a bigger pad forgives more
    wind and tracking error; a stand-in where Castagno's risk map has no data).
    ``roof_shape`` is read from the map file when it is a GeoJSON with that property.
    """

    name = "roofs"

    def __init__(self, city: City, settings: RoofSiteSettings,
                 bbox_m: tuple[float, float, float, float] | None = None):
        self.city = city
        self.settings = settings
        self.bbox_m = bbox_m
        self._sites: list[LandingSite] | None = None

    def _pitched(self) -> set[int]:
        """City indices of buildings whose map feature has a non-flat ``roof_shape``."""
        out: set[int] = set()
        src = Path(self.city.source) if self.city.source else None
        if src is None or not src.exists():
            return out
        doc = read_map(src)  # the map the city was read from, checked the same way
        fr = self.city.frame
        pts = []
        for f in doc.get("features", []):
            shape_tag = (f.get("properties") or {}).get("roof_shape")
            if shape_tag and str(shape_tag).lower() != "flat":
                g = f.get("geometry") or {}
                if g.get("type") in ("Polygon", "MultiPolygon"):
                    p = shapely.geometry.shape(g).representative_point()
                    pts.append((p.x, p.y))
        if pts:
            a = np.array(pts)
            x, y = fr.to_local(a[:, 0], a[:, 1])
            _, bi = self.city.intersecting(shapely.points(x, y))
            out.update(int(b) for b in bi)
        return out

    def sites(self) -> list[LandingSite]:
        """The extracted sites (computed on first call)."""
        if self._sites is None:
            st = self.settings
            city = self.city
            pitched = self._pitched()
            box = shapely.box(*self.bbox_m) if self.bbox_m is not None else None
            out = []
            for b, (poly, h) in enumerate(zip(city.polygons, city.heights_m, strict=True)):
                if h < st.min_height_m or b in pitched:
                    continue
                if box is not None and not poly.intersects(box):
                    continue
                # cheap bound first: the inscribed radius is at most sqrt(area / pi)
                if math.sqrt(poly.area / math.pi) < st.min_pad_radius_m:
                    continue
                line = shapely.maximum_inscribed_circle(poly, tolerance=0.25)
                c = shapely.get_point(line, 0)
                r = float(shapely.length(line))
                if r < st.min_pad_radius_m:
                    continue
                r = min(r, st.max_pad_radius_m)
                risk = min(1.0, st.risk_at_min_pad * st.min_pad_radius_m / r)
                out.append(LandingSite(f"roof:{b}", float(shapely.get_x(c)),
                                       float(shapely.get_y(c)), float(h), r, risk, b, self.name))
            self._sites = out
        return list(self._sites)


def usable_sites(sites: list[LandingSite], city: City, site_settings: SiteSettings,
                 clearance_m: float, vertical_clearance_m: float,
                 bbox_m: tuple[float, float, float, float] | None = None) -> list[LandingSite]:
    """Sites a landing can be planned to: risk <= ``max_risk``, pad altitude <=
    ``max_altitude_m``, inside ``bbox_m`` and the map's coverage, on a mapped roof, and the
    touchdown point outside every geofence but its own building's."""
    st = site_settings
    mb = city.map_bounds_m
    out = []
    for s in sites:
        if s.risk > st.max_risk or s.altitude_m > st.max_altitude_m or s.building is None:
            continue
        if mb is not None and not (mb[0] <= s.x_m <= mb[2] and mb[1] <= s.y_m <= mb[3]):
            continue
        if bbox_m is not None and not (bbox_m[0] <= s.x_m <= bbox_m[2]
                                       and bbox_m[1] <= s.y_m <= bbox_m[3]):
            continue
        z = s.altitude_m + st.touchdown_height_m
        if city.nearest_fence(s.x_m, s.y_m, z, clearance_m, vertical_clearance_m,
                              exempt=(s.building,)) is not None:
            continue
        out.append(s)
    return out
