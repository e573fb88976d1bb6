"""The planned mission on disk: built once (seconds), then loaded (milliseconds).

Four kinds of entry, each one ``.npz`` file (read with ``allow_pickle=False``; a JSON header
inside holds the scalars and the key):

- ``mission-<key>.npz``: what :func:`uascma.hifi.mission.build_mission` computes: the city
  (footprints as coordinate arrays, roof heights, names, local frame, map extent, and the
  footprints buffered by the planner's clearance: its geofences, as
  :meth:`uascma.hifi.world.city.City.geofences` makes them), the delivery plan (samples and
  meta), the 1 m collision raster, the start and destination;
- ``fence-<key>.npz``: the inflated-geofence raster of the mission's city planner (the lattice
  of :attr:`uascma.hifi.mission.Mission.city_planner` is derived from it);
- ``sites-<key>.npz``: the usable landing sites of the mission (Castagno's pads and flat roofs
  that pass the landing config's rules);
- ``wind-<key>.npz``: the wind model's Dryden state filters of a config's turbulence (SciPy's
  matrix exponential and Lyapunov solution, bit for bit; the key has SciPy's version).

The key is the SHA-256 of everything the entry is computed from: the map file's bytes, the
settings read from the configs (route, planner, landing-site rules; the Castagno file's bytes),
the package version, the source of the modules that compute it, and :data:`FORMAT`. A changed
input is a new key, so a new entry (:func:`uascma.persist.content_key`). An entry that cannot
be read (truncated, corrupt, another key) is never trusted: it is rebuilt and rewritten, with one
line on stderr. Writes go to a temporary file renamed into place (:func:`uascma.io.atomic_open`),
so concurrent campaign workers read the old file or the new one, never half of one, and an entry
is built by one process at a time (:func:`uascma.persist.load_or_produce`: the others wait for
it and load it); a cache folder that cannot be written costs the speed-up, not the flight.

Where: ``$UASCMA_MISSION_CACHE`` if set (``off`` disables the cache), else ``missions/`` in the
user's uascma cache (:func:`uascma.io.default_cache_dir`: ``$UASCMA_CACHE_DIR``,
``$XDG_CACHE_HOME/uascma`` or ``~/.cache/uascma``). Timings in BENCHMARKS.md ("Mission cache").
"""

from __future__ import annotations

import importlib.util
import json
import logging
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, TypeVar

import numpy as np

import uascma.hifi.world.landing_sites as ls
from uascma import __version__, envvars
from uascma.errors import ConfigError, ModelFileError
from uascma.hifi.vehicle import wind as _wind
from uascma.hifi.vehicle.flight import HeightMap
from uascma.hifi.vehicle.trajectory import Trajectory
from uascma.hifi.world.city import City, LocalFrame
from uascma.io import atomic_open, default_cache_dir, load_npz, package_version_bytes
from uascma.io import file_sha256 as _sha256_of_file
from uascma.persist import content_key, hasher, load_or_produce, sha256_hex
from uascma.validate import check_size

logger = logging.getLogger(__name__)

if TYPE_CHECKING:
    from uascma.hifi.world.landing_sites import LandingSite
    from uascma.hifi.world.planner import PlannerSettings


class PlannedMission(Protocol):
    """What the cache reads of a mission (:class:`uascma.hifi.mission.Mission`, which builds on
    this module and hands its constructor to :func:`cached_mission`): a frozen dataclass."""

    __dataclass_fields__: ClassVar[dict[str, Any]]

    @property
    def frame(self) -> LocalFrame: ...
    @property
    def city(self) -> City: ...
    @property
    def plan(self) -> Trajectory: ...
    @property
    def heightmap(self) -> HeightMap: ...
    @property
    def start_m(self) -> np.ndarray: ...
    @property
    def destination_m(self) -> np.ndarray: ...
    @property
    def planner(self) -> PlannerSettings: ...
    @property
    def cache_key(self) -> str | None: ...


_M = TypeVar("_M", bound=PlannedMission)

#: Version of the entries' layout; bump it when the encoding below changes.
FORMAT = 2
ENV = envvars.MISSION_CACHE

#: Modules whose code computes the entries: their source is part of the key.
_MISSION_CODE = ("uascma.hifi.world.city", "uascma.hifi.world.planner",
                 "uascma.hifi.world.lattice_kernels", "uascma.hifi.vehicle.trajectory",
                 "uascma.hifi.mission", "uascma.hifi.mission_cache")
_SITES_CODE = (*_MISSION_CODE, "uascma.hifi.world.landing_sites")
_WIND_CODE = ("uascma.hifi.vehicle.wind", "uascma.hifi.mission_cache")

#: What reading an entry can raise when the file is damaged (a damaged zip member fails its
#: CRC check: BadZipFile; a truncated header: ValueError).
#: A file planted in its place (a FIFO, a device, an oversized file) is a ModelFileError.
_DAMAGED = (OSError, ValueError, KeyError, IndexError, EOFError, zipfile.BadZipFile, zlib.error,
            ModelFileError)

_file_hashes: dict[tuple[str, int, int], str] = {}


def cache_folder() -> Path | None:
    """The folder of the entries, or ``None`` when ``$UASCMA_MISSION_CACHE`` is ``off``
    (:func:`uascma.envvars.mission_cache`)."""
    value = envvars.mission_cache()
    if value == "off":
        return None
    return default_cache_dir() / "missions" if value is None else Path(value)


def file_sha256(path: str | Path, *, what: str = "input") -> str:
    """SHA-256 of a file's bytes (remembered per path, size and mtime in this process), read
    a chunk at a time by :func:`uascma.io.file_sha256`: a FIFO, device or folder is refused
    with a :class:`~uascma.errors.ConfigError` naming the file (``what`` says what it is)."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError:  # missing, a dangling link: the reader says so
        st = None
    memo = (str(p.resolve()), st.st_size, st.st_mtime_ns) if st is not None else None
    if memo is None or memo not in _file_hashes:
        digest_ = _sha256_of_file(p, what=what, error=ConfigError)
        if memo is None:
            return digest_
        _file_hashes[memo] = digest_
    return _file_hashes[memo]


def _code_sha256(modules: tuple[str, ...]) -> str:
    # the modules' files, found without importing them (this module is below uascma.hifi.mission)
    h = hasher()
    for name in modules:
        spec = importlib.util.find_spec(name)
        h.update(file_sha256((spec.origin if spec is not None else None) or "").encode())
    return h.hexdigest()


def digest(parts: dict[str, Any]) -> str:
    """The key of an entry: SHA-256 of ``parts`` (JSON) with the format and package version."""
    return content_key({"format": FORMAT, "version": __version__, **parts}, default=str)


def mission_key(map_path: Path, height_property: str, route: tuple, planner: PlannerSettings
                ) -> str:
    """The key of a mission entry."""
    return digest({"kind": "mission", "map_sha256": file_sha256(map_path, what="map"),
                   "height_property": height_property, "route": [float(x) for x in route],
                   "planner": asdict(planner), "code": _code_sha256(_MISSION_CODE)})


def _entry_path(kind: str, key: str) -> Path | None:
    folder = cache_folder()
    return None if folder is None else folder / f"{kind}-{key[:32]}.npz"


def _read(path: Path, key: str) -> tuple[dict, dict[str, np.ndarray]] | None:
    """The header and arrays of an entry, or ``None`` when there is none (no notice)."""
    if not path.exists():
        return None
    arrays = load_npz(path, what="mission cache entry")  # a regular file, sizes checked
    header = json.loads(str(arrays.pop("header")[()]))
    if header.get("key") != key or header.get("format") != FORMAT:
        raise ValueError("the entry's key does not match its name")
    return header, arrays


def _write(path: Path, key: str, header: dict, arrays: dict[str, np.ndarray]) -> None:
    doc = json.dumps({**header, "key": key, "format": FORMAT})

    try:
        named: dict[str, Any] = {"header": np.array(doc), **arrays}  # the arrays by name
        with atomic_open(path, "wb") as fh:
            np.savez(fh, **named)
    except OSError as exc:  # a read-only or full cache: fly anyway, uncached
        logger.warning("could not write the mission cache %s (%s); continuing without it",
                       path, exc.strerror or exc)


def load_or_build(kind: str, key: str, build: Callable[[], Any],
                  encode: Callable[[Any], tuple[dict, dict[str, np.ndarray]]],
                  decode: Callable[[dict, dict[str, np.ndarray]], Any]) -> Any:
    """The value of entry ``kind-key``: decoded from the cache if a good entry is there, else
    ``build()`` (then encoded and written), by one process at a time
    (:func:`uascma.persist.load_or_produce`). A damaged entry is reported and rebuilt."""
    path = _entry_path(kind, key)
    if path is None:
        return build()
    reported: list[Path] = []

    def load(p: Path) -> Any:
        try:
            found = _read(p, key)
            return None if found is None else decode(*found)
        except _DAMAGED as exc:
            if not reported:
                reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                logger.warning("mission cache entry %s is damaged (%s); rebuilding it", p,
                               reason)
            reported.append(p)
            return None

    return load_or_produce(path, load, build, lambda value, p: _write(p, key, *encode(value)),
                           what="mission cache entry")


# --- rasters: few distinct heights (one per building), so a table and a small index -----------

def _pack_raster(name: str, heights: np.ndarray) -> dict[str, np.ndarray]:
    values, index = np.unique(heights, return_inverse=True)
    dtype = np.uint16 if len(values) <= 1 << 16 else np.uint32
    return {f"{name}.values": values, f"{name}.index": index.reshape(heights.shape).astype(dtype)}


def _unpack_raster(name: str, a: dict[str, np.ndarray]) -> np.ndarray:
    values, index = a[f"{name}.values"], a[f"{name}.index"]
    if index.ndim != 2 or (index.size and int(index.max()) >= len(values)):
        raise ValueError(f"raster {name!r} indexes past its table of heights")
    # the raster as built (float64), as the planner's own check counts it (uascma.hifi.world)
    check_size(f"{name} raster of {index.shape[0]:,} x {index.shape[1]:,} cells (from the "
               "mission cache)", index.size, 8)
    return values[index]


# --- missions -------------------------------------------------------------------------------

def _encode_mission(m: PlannedMission) -> tuple[dict, dict[str, np.ndarray]]:
    import shapely

    kinds = set(shapely.get_type_id(m.city.polygons).tolist())
    if kinds != {shapely.GeometryType.POLYGON.value}:
        raise ValueError(f"city footprints must all be polygons, got type ids {kinds}")
    _, coords, (ring_offsets, polygon_offsets) = shapely.to_ragged_array(m.city.polygons)
    meta_arrays = {f"plan_meta.{k}": v for k, v in m.plan.meta.items()
                   if isinstance(v, np.ndarray)}
    meta_rest = {k: (list(v) if isinstance(v, tuple) else v) for k, v in m.plan.meta.items()
                 if not isinstance(v, np.ndarray)}
    header: dict[str, Any] = {
        "frame": [m.frame.lat0_deg, m.frame.lon0_deg],
        "map_bounds_m": list(m.city.map_bounds_m) if m.city.map_bounds_m else None,
        "plan": {"dt_s": m.plan.dt_s, "kind": m.plan.kind, "meta": meta_rest,
                 "meta_tuples": [k for k, v in m.plan.meta.items() if isinstance(v, tuple)]},
        "heightmap": [m.heightmap.x0_m, m.heightmap.y0_m, m.heightmap.res_m]}
    arrays = {"coords": coords, "ring_offsets": ring_offsets, "polygon_offsets": polygon_offsets,
              "heights_m": m.city.heights_m, "names": np.array(m.city.names, dtype=str),
              "plan_samples": m.plan.samples, **_pack_raster("heightmap", m.heightmap.heights_m),
              "start_m": m.start_m, "destination_m": m.destination_m, **meta_arrays}
    # the planner's geofences (the footprints buffered by its clearance), as computed
    fences = m.city.geofences(m.planner.clearance_m)
    if set(shapely.get_type_id(fences).tolist()) == {shapely.GeometryType.POLYGON.value}:
        _, fc, (fr, fp) = shapely.to_ragged_array(fences)
        header["geofence_clearance_m"] = m.planner.clearance_m
        arrays.update({"geofence_coords": fc, "geofence_ring_offsets": fr,
                       "geofence_polygon_offsets": fp})
    return header, arrays


def _decode_mission(header: dict, a: dict[str, np.ndarray], *, source: str,
                    planner: PlannerSettings, key: str, make: Callable[..., _M]) -> _M:
    import shapely

    frame = LocalFrame(*header["frame"])
    polygons = list(shapely.from_ragged_array(
        shapely.GeometryType.POLYGON, a["coords"], (a["ring_offsets"], a["polygon_offsets"])))
    if len(polygons) != len(a["heights_m"]) or len(a["names"]) != len(polygons):
        raise ValueError("footprints, heights and names differ in number")
    bounds = header["map_bounds_m"]
    city = City(polygons, a["heights_m"], [str(n) for n in a["names"]], frame, source=source,
                map_bounds_m=tuple(bounds) if bounds is not None else None)
    clearance = header.get("geofence_clearance_m")
    if clearance is not None:
        if clearance != planner.clearance_m:
            raise ValueError(f"geofences of clearance {clearance} m, the planner's is "
                             f"{planner.clearance_m} m")
        city.adopt_geofences(clearance, list(shapely.from_ragged_array(
            shapely.GeometryType.POLYGON, a["geofence_coords"],
            (a["geofence_ring_offsets"], a["geofence_polygon_offsets"]))))
    p = header["plan"]
    meta = {k: (tuple(v) if k in p["meta_tuples"] else v) for k, v in p["meta"].items()}
    meta.update({k.removeprefix("plan_meta."): v for k, v in a.items()
                 if k.startswith("plan_meta.")})
    plan = Trajectory(a["plan_samples"], p["dt_s"], p["kind"], meta)
    hm = HeightMap(_unpack_raster("heightmap", a), *header["heightmap"])
    return make(frame, city, plan, hm, a["start_m"], a["destination_m"], planner,
                cache_key=key)


def cached_mission(map_path: Path, height_property: str, route: tuple,
                   planner: PlannerSettings, build: Callable[[], _M], make: Callable[..., _M]
                   ) -> _M:
    """The mission of this map, route and planner: from the cache, else ``build()``. A cached
    one is ``make(frame, city, plan, heightmap, start_m, destination_m, planner,
    cache_key=key)`` (the :class:`uascma.hifi.mission.Mission` constructor)."""
    if cache_folder() is None:
        return build()
    key = mission_key(map_path, height_property, route, planner)

    def built() -> _M:
        from dataclasses import replace

        return replace(build(), cache_key=key)

    return load_or_build("mission", key, built, _encode_mission,
                         lambda h, a: _decode_mission(h, a, source=str(map_path),
                                                      planner=planner, key=key,
                                                      make=make))


# --- the wind's Dryden state filters ----------------------------------------------------------

def cached_wind_filters(params: _wind.WindParams, dt_s: float) -> None:
    """Make the Dryden state filters of ``params`` at step ``dt_s`` known to the wind model
    (:func:`uascma.hifi.vehicle.wind.state_filter`): from the cache, else computed (SciPy's
    matrix exponential and Lyapunov solve) and stored. They are stored bit for bit, so the
    wind is the same either way, and a flight of a cached mission does not import SciPy."""
    keys = _wind.state_filter_keys(params, dt_s)
    if cache_folder() is None or not keys or all(map(_wind.knows_state_filter, keys)):
        return
    key = digest({"kind": "wind", "filters": keys, "code": _code_sha256(_WIND_CODE),
                  "scipy": sha256_hex(package_version_bytes("scipy"))})

    def encode(filters: dict) -> tuple[dict, dict[str, np.ndarray]]:
        arrays = {f"{name}_{i}": a for i, k in enumerate(keys)
                  for name, a in zip(("phi", "lq", "l0"), filters[k], strict=True)}
        return {"filters": [list(k) for k in keys]}, arrays

    def decode(header: dict, a: dict[str, np.ndarray]) -> dict:
        if [tuple(k) for k in header["filters"]] != keys:
            raise ValueError("the entry is for other filters")
        return {k: tuple(a[f"{name}_{i}"] for name in ("phi", "lq", "l0"))
                for i, k in enumerate(keys)}

    _wind.remember_state_filters(load_or_build(
        "wind", key, lambda: {k: _wind.state_filter(*k) for k in keys}, encode, decode))


# --- the city planner's fence raster --------------------------------------------------------

def cached_fence(mission: PlannedMission, bbox_m: tuple[float, float, float, float],
                 build: Callable[[], HeightMap]) -> HeightMap:
    """The inflated-geofence raster of the mission's city planner over ``bbox_m``."""

    if mission.cache_key is None:
        return build()
    key = digest({"kind": "fence", "mission": mission.cache_key,
                  "bbox_m": [float(x) for x in bbox_m]})
    return load_or_build(
        "fence", key, build,
        lambda f: ({"grid": [f.x0_m, f.y0_m, f.res_m]}, _pack_raster("fence", f.heights_m)),
        lambda h, a: HeightMap(_unpack_raster("fence", a), *h["grid"]))


# --- landing sites --------------------------------------------------------------------------

_SITE_FLOATS = ("x_m", "y_m", "altitude_m", "radius_m", "risk")


def cached_sites(mission: PlannedMission, settings: dict[str, Any],
                 build: Callable[[], list[LandingSite]]) -> list[LandingSite]:
    """The mission's usable landing sites for these ``settings`` (everything else they are
    computed from, as JSON-able values: the site rules, the clearances, the sites file's
    SHA-256); from the cache, else ``build()``."""

    if mission.cache_key is None:
        return build()
    key = digest({"kind": "sites", "mission": mission.cache_key, "settings": settings,
                  "code": _code_sha256(_SITES_CODE)})

    def encode(sites: list[LandingSite]) -> tuple[dict, dict[str, np.ndarray]]:
        arrays = {f: np.array([getattr(s, f) for s in sites], dtype=float) for f in _SITE_FLOATS}
        arrays["building"] = np.array([-1 if s.building is None else s.building for s in sites],
                                      dtype=np.int64)
        arrays["id"] = np.array([s.id for s in sites], dtype=str)
        arrays["source"] = np.array([s.source for s in sites], dtype=str)
        return {"n": len(sites)}, arrays

    def decode(header: dict, a: dict[str, np.ndarray]) -> list[LandingSite]:
        n = header["n"]
        if any(len(a[f]) != n for f in (*_SITE_FLOATS, "building", "id", "source")):
            raise ValueError("the site columns differ in length")
        cols = {f: a[f].tolist() for f in _SITE_FLOATS}
        return [ls.LandingSite(str(a["id"][i]), cols["x_m"][i], cols["y_m"][i],
                               cols["altitude_m"][i], cols["radius_m"][i], cols["risk"][i],
                               None if a["building"][i] < 0 else int(a["building"][i]),
                               str(a["source"][i])) for i in range(n)]

    return load_or_build("sites", key, build, encode, decode)


def mission_sites(mission: PlannedMission, landing_config, clearance_m: float,
                  vertical_clearance_m: float, castagno_path: str | Path | None = None
                  ) -> list[LandingSite]:
    """The mission's usable landing sites (:func:`uascma.hifi.world.landing_sites.usable_sites`
    of the Castagno pads, from ``castagno_path`` or the packaged file, and the city's flat roofs)
    under a :class:`uascma.hifi.contingency.config.LandingConfig` and the planner's clearances
    (m); cached (:func:`cached_sites`). What the in-process LandASAP and the MAVLink bridge
    choose from."""

    lc = landing_config
    path = Path(castagno_path) if castagno_path is not None else ls.default_castagno_path()
    rules = {"castagno_sha256": file_sha256(path),
             "roof_sites": asdict(lc.roof_sites), "sites": asdict(lc.sites),
             "clearance_m": clearance_m, "vertical_clearance_m": vertical_clearance_m}
    city = mission.city
    return cached_sites(mission, rules, lambda: ls.usable_sites(
        ls.CastagnoSites(mission.frame, city, path,
                         datum_offset_m=lc.sites.castagno_datum_offset_m).sites()
        + ls.RoofSites(city, lc.roof_sites).sites(),
        city, lc.sites, clearance_m, vertical_clearance_m))
