"""The city: building prisms in a local metric frame, geofences with a clearance, rasters.

The map is pluggable: any GeoJSON FeatureCollection of Polygon/MultiPolygon footprints (WGS84
lon/lat) with a height property (m) works; the default is the packaged OpenStreetMap extract of
Manhattan, 14th to 42nd Street (© OpenStreetMap contributors, ODbL; see ``data/ATTRIBUTION.md``).

Local frame: east-north-up tangent plane at an origin (lat0, lon0) with the WGS84 radii of
curvature, x = N cos(lat0) dlon, y = M dlat (radians). Over the 3 km of a route the scale error
of this approximation is below 1e-3 (under 1 m), well inside the geofence clearance.

Geofence: each footprint buffered horizontally by ``clearance_m`` and extended vertically to
roof height plus ``vertical_clearance_m``; a point is inside when it is inside a buffered
footprint and below that height (Kim & Atkins 2022 build geofences around buildings the same way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.errors import GEOSException
from shapely.geometry import shape

from uascma.errors import ConfigError
from uascma.hifi.vehicle.flight import HeightMap
from uascma.io import read_json
from uascma.validate import check_size

WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3
OSM_ATTRIBUTION = "© OpenStreetMap contributors (ODbL)"


def default_map_path() -> Path:
    """Path of the packaged default map (OSM buildings, Manhattan 14th to 42nd Street)."""
    return Path(str(resources.files("uascma") / "hifi" / "world" / "data"
                    / "buildings_osm_14th_to_42nd.geojson"))


@dataclass(frozen=True)
class LocalFrame:
    """ENU tangent plane at (``lat0_deg``, ``lon0_deg``); metres east (x) and north (y)."""

    lat0_deg: float
    lon0_deg: float

    @property
    def _scales(self) -> tuple[float, float]:
        phi = math.radians(self.lat0_deg)
        s2 = math.sin(phi) ** 2
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2)
        m = WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2) ** 1.5
        return n * math.cos(phi) * math.pi / 180.0, m * math.pi / 180.0

    def to_local(self, lon_deg: np.ndarray | float, lat_deg: np.ndarray | float
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) m from (lon, lat) degrees."""
        sx, sy = self._scales
        return ((np.asarray(lon_deg) - self.lon0_deg) * sx,
                (np.asarray(lat_deg) - self.lat0_deg) * sy)

    def to_lonlat(self, x_m: np.ndarray | float, y_m: np.ndarray | float
                  ) -> tuple[np.ndarray, np.ndarray]:
        """(lon, lat) degrees from (x, y) m."""
        sx, sy = self._scales
        return (self.lon0_deg + np.asarray(x_m) / sx, self.lat0_deg + np.asarray(y_m) / sy)


#: Largest map file read (the packaged Manhattan map is 3.7 MB); the memory budget
#: (:func:`uascma.io.read_limit`) may set a lower limit. Checked before the file is read.
MAX_MAP_BYTES = 256 * 2**20


def read_map(path: str | Path) -> dict[str, Any]:
    """The GeoJSON FeatureCollection of the map file ``path``, checked: a regular file of at
    most :data:`MAX_MAP_BYTES` and the memory budget (never a FIFO or a device), JSON, a
    ``features`` list whose Polygon and MultiPolygon geometries have well-formed, finite,
    numeric coordinates.

    Raises:
        ConfigError: naming the file (key ``city.map``), the feature and what is wrong.
    """
    p = Path(path)
    doc = read_json(p, max_bytes=MAX_MAP_BYTES, what="map", error=ConfigError, key="city.map")

    def bad(message: str) -> ConfigError:
        return ConfigError(message, key="city.map", path=str(p))

    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection":
        raise bad("map must be a GeoJSON FeatureCollection")
    features = doc.get("features")
    if not isinstance(features, list):
        raise bad("a FeatureCollection needs a 'features' list" if features is None else
                  f"'features' must be a list, not {type(features).__name__}")
    for k, f in enumerate(features):
        if not isinstance(f, dict):
            raise bad(f"feature {k}: must be a GeoJSON Feature (an object), not "
                      f"{type(f).__name__}")
        g = f.get("geometry")
        if g is not None and not isinstance(g, dict):
            raise bad(f"feature {k}: 'geometry' must be an object or null, not "
                      f"{type(g).__name__}")
        props = f.get("properties")
        if props is not None and not isinstance(props, dict):
            raise bad(f"feature {k}: 'properties' must be an object or null, not "
                      f"{type(props).__name__}")
        if g is None or g.get("type") not in ("Polygon", "MultiPolygon"):
            continue
        problem = _coordinates_problem(g.get("coordinates"), g["type"])
        if problem is not None:
            raise bad(f"feature {k}: {g['type']} coordinates {problem}")
    return doc


def _coordinates_problem(coords: Any, kind: str) -> str | None:
    """What is wrong with a Polygon's or MultiPolygon's ``coordinates`` (``None``: nothing)."""
    polygons = coords if kind == "MultiPolygon" else [coords]
    if not isinstance(coords, list):
        return f"must be a list, not {type(coords).__name__}"
    for i, rings in enumerate(polygons):
        where = f"[{i}]" if kind == "MultiPolygon" else ""
        if not isinstance(rings, list) or not rings:
            return f"{where}: a polygon must be a non-empty list of rings"
        for j, ring in enumerate(rings):
            if not isinstance(ring, list) or len(ring) < 4:
                return f"{where}[{j}]: a ring must be a list of at least 4 positions"
            for n, pos in enumerate(ring):
                if not isinstance(pos, list) or not 2 <= len(pos) <= 3:
                    return f"{where}[{j}][{n}]: a position must be [lon, lat] or [lon, lat, alt]"
                for x in pos:
                    if isinstance(x, bool) or not isinstance(x, int | float) \
                            or not math.isfinite(x):
                        return f"{where}[{j}][{n}]: {x!r} is not a finite number"
    return None


class City:
    """Buildings as prisms (footprint polygon in local metres, roof height m).

    ``polygons``: shapely polygons (local frame); ``heights_m`` (B,); ``names`` (B,) labels for
    messages (OSM name or id).
    """

    def __init__(self, polygons: list, heights_m: np.ndarray, names: list[str], frame: LocalFrame,
                 source: str = "", map_bounds_m: tuple[float, float, float, float] | None = None):
        self.polygons = polygons
        self.heights_m = np.asarray(heights_m, dtype=float)
        self.names = names
        self.frame = frame
        self.source = source
        # extent of the whole map file (local m), also of buildings left out by a bbox filter;
        # a flight outside it would fly over terrain the map knows nothing of
        self.map_bounds_m = map_bounds_m
        self._tree = shapely.STRtree(polygons)
        # the footprints buffered by a clearance, and their tree, by clearance
        self._fence_cache: dict[float, tuple[shapely.STRtree, list]] = {}

    @staticmethod
    def from_geojson(path: str | Path | None, frame: LocalFrame,
                     bbox_local_m: tuple[float, float, float, float] | None = None,
                     height_key: str = "height_m") -> City:
        """Load footprints from GeoJSON, keeping those that intersect ``bbox_local_m``.

        ``bbox_local_m``: (x0, y0, x1, y1) m in ``frame``; None keeps all.
        """
        p = Path(path) if path is not None else default_map_path()
        doc = read_map(p)
        sx, sy = frame._scales
        polys, hs, names = [], [], []
        ext = [np.inf, np.inf, -np.inf, -np.inf]
        box = shapely.box(*bbox_local_m) if bbox_local_m is not None else None
        for k, f in enumerate(doc["features"]):
            g = f.get("geometry") or {}
            if g.get("type") not in ("Polygon", "MultiPolygon"):
                continue
            props = f.get("properties") or {}
            h = props.get(height_key)
            if not isinstance(h, int | float) or isinstance(h, bool) or not math.isfinite(h) \
                    or h <= 0:
                continue
            try:
                geom = shape(g)
            except (ValueError, TypeError, GEOSException) as exc:
                raise ConfigError(f"feature {k}: not a valid {g['type']}: {exc}",
                                  key="city.map", path=str(p)) from None
            geom = shapely.transform(
                geom, lambda c: np.column_stack([(c[:, 0] - frame.lon0_deg) * sx,
                                                 (c[:, 1] - frame.lat0_deg) * sy]))
            if not geom.is_valid:
                geom = shapely.make_valid(geom)
            b = geom.bounds
            ext = [min(ext[0], b[0]), min(ext[1], b[1]), max(ext[2], b[2]), max(ext[3], b[3])]
            if box is not None and not geom.intersects(box):
                continue
            parts = list(geom.geoms) if hasattr(geom, "geoms") else [geom]
            for part in parts:
                if part.geom_type == "Polygon" and part.area > 0:
                    polys.append(part)
                    hs.append(float(h))
                    names.append(str(props.get("name") or props.get("osm_id") or f"feature {k}"))
        if not np.isfinite(ext[0]):
            raise ConfigError(f"map has no building footprints with a positive {height_key!r}",
                              key="city.map", path=str(p))
        return City(polys, np.array(hs), names, frame, source=str(p),
                    map_bounds_m=(ext[0], ext[1], ext[2], ext[3]))

    def intersecting(self, geometry):
        """The buildings whose footprint intersects ``geometry`` (local m): their indices for
        one shapely geometry; for an array of geometries, ``(2, M)`` pairs (geometry index,
        building index), as ``shapely.STRtree.query``."""
        return self._tree.query(geometry, predicate="intersects")

    def building_at(self, x_m: float, y_m: float, z_m: float = 0.0) -> int | None:
        """Index of the building whose prism contains (x, y, z), or None."""
        idx = self._tree.query(shapely.Point(x_m, y_m), predicate="intersects")
        for i in idx:
            if z_m < self.heights_m[i]:
                return int(i)
        return None

    def geofences(self, clearance_m: float) -> list:
        """The footprints buffered by ``clearance_m`` (shapely, 4 segments a quarter circle), in
        the footprints' order: the geofences' outlines, made once per clearance (or adopted:
        :meth:`adopt_geofences`)."""
        return self._fences(clearance_m)[1]

    def adopt_geofences(self, clearance_m: float, polygons: list) -> None:
        """Take ``polygons`` as :meth:`geofences` of ``clearance_m`` instead of buffering the
        footprints again (the mission cache keeps them: buffering a city's thousands of
        footprints is the slow part of a process's first geofence check). They must be what
        :meth:`geofences` computes, one per footprint in its order: the tree over them, and so
        every check, is then the same."""
        if len(polygons) != len(self.polygons):
            raise ValueError(f"{len(polygons)} geofences for {len(self.polygons)} footprints")
        self._fence_cache[float(clearance_m)] = (shapely.STRtree(polygons), list(polygons))

    def _fences(self, clearance_m: float) -> tuple[shapely.STRtree, list]:
        key = float(clearance_m)
        if key not in self._fence_cache:
            buf = list(shapely.buffer(np.array(self.polygons, dtype=object), clearance_m,
                                      quad_segs=4))
            self._fence_cache[key] = (shapely.STRtree(buf), buf)
        return self._fence_cache[key]

    def geofence_violations(self, points_m: np.ndarray, clearance_m: float,
                            vertical_clearance_m: float, exempt: tuple[int, ...] = ()
                            ) -> np.ndarray:
        """Indices of the points (N, 3) inside any geofence (exact polygon test), ignoring the
        buildings in ``exempt``."""
        pts = np.asarray(points_m, dtype=float)
        tree, _ = self._fences(clearance_m)
        pi, bi = tree.query(shapely.points(pts[:, 0], pts[:, 1]), predicate="intersects")
        bad = pts[pi, 2] < self.heights_m[bi] + vertical_clearance_m
        if exempt:
            bad &= ~np.isin(bi, np.asarray(exempt, dtype=int))
        return np.unique(pi[bad])

    def nearest_fence(self, x_m: float, y_m: float, z_m: float, clearance_m: float,
                      vertical_clearance_m: float, exempt: tuple[int, ...] = ()) -> int | None:
        """Index of a building (not in ``exempt``) whose geofence contains (x, y, z), or None."""
        tree, _ = self._fences(clearance_m)
        for i in tree.query(shapely.Point(x_m, y_m), predicate="intersects"):
            if int(i) not in exempt and z_m < self.heights_m[i] + vertical_clearance_m:
                return int(i)
        return None

    def raster(self, bbox_m: tuple[float, float, float, float], res_m: float,
               clearance_m: float = 0.0, vertical_clearance_m: float = 0.0) -> HeightMap:
        """Max (roof height + vertical clearance) over footprints buffered by ``clearance_m``,
        on cells of ``res_m`` over ``bbox_m`` (x0, y0, x1, y1); a cell counts if its centre is
        inside."""
        x0, y0, x1, y1 = bbox_m
        nx = math.ceil((x1 - x0) / res_m)
        ny = math.ceil((y1 - y0) / res_m)
        # the raster and the planner's maximum-filtered copy of it (8 bytes each a cell)
        check_size(f"height raster of {nx:,} x {ny:,} cells ({res_m:g} m over "
                   f"{x1 - x0:.0f} x {y1 - y0:.0f} m)", nx * ny, 16)
        hm = np.zeros((nx, ny))
        if clearance_m > 0:
            _, polys = self._fences(clearance_m)
        else:
            polys = self.polygons
        for poly, h in zip(polys, self.heights_m, strict=True):
            bx0, by0, bx1, by1 = poly.bounds
            i0 = max(math.floor((bx0 - x0) / res_m), 0)
            i1 = min(math.ceil((bx1 - x0) / res_m), nx)
            j0 = max(math.floor((by0 - y0) / res_m), 0)
            j1 = min(math.ceil((by1 - y0) / res_m), ny)
            if i1 <= i0 or j1 <= j0:
                continue
            xs = x0 + (np.arange(i0, i1) + 0.5) * res_m
            ys = y0 + (np.arange(j0, j1) + 0.5) * res_m
            gx, gy = np.meshgrid(xs, ys, indexing="ij")
            inside = shapely.contains_xy(poly, gx, gy)
            blk = hm[i0:i1, j0:j1]
            np.maximum(blk, np.where(inside, h + vertical_clearance_m, 0.0), out=blk)
        return HeightMap(hm, x0, y0, res_m)
