"""LandPract: checkpoints on the nominal plan and the pre-flight emergency-landing database.

Paper, "Action Space Description", LandPract, after Kim, Atkins et al. 2021 (Assured
Contingency Landing Management): checkpoints divide the nominal flight plan into equal-length
segments; before flight, collision-free landing trajectories are planned from every checkpoint
to the landing sites reachable from it and stored; in flight, LandPract takes the checkpoint
nearest to the vehicle and the stored trajectory with the largest reachability margin
RM = 1 - t_flight / t_EOD (Eq. 2).

- :func:`checkpoints`: ``n_segments`` equal arc-length segments of the plan; a checkpoint at the
  start of each (plan time, position and velocity of the plan there).
- :func:`build_landpract`: for each checkpoint, the usable sites within ``max_site_distance_m``
  (horizontal), nearest first, planned with :class:`uascma.hifi.world.planner.CityPlanner` from the
  checkpoint's position and velocity (so the plan starts by braking straight ahead, as the
  vehicle would) onto the pad (the site's building exempt from the geofences), until
  ``sites_per_checkpoint`` plans succeed.
- Each entry stores the trajectory, its flight time (the plan's duration, the quantity the
  flight loop's RM uses) and its energy: the quasi-steady battery power of the existing power
  model (thrust |m (a + g) + drag(v - wind)| shared equally by the working rotors, momentum
  theory with the figure of merit, over the motor/ESC efficiency, plus avionics; the same model
  ``FlightSim`` predicts its EOD load with), integrated over the plan, once with all rotors and
  once with two rotors off (the quadrotor after a jam). The 1 Hz load profiles are stored too,
  so an executive can predict each candidate's EOD with ``Battery.time_to_eod_s``.
- :meth:`LandPractDatabase.query`: nearest checkpoint, then the entry of largest RM under a
  given t_EOD (a number, or a function of the entry for per-trajectory EOD predictions).
- :func:`splice`: the rest of the nominal plan up to the chosen checkpoint, then the stored
  landing, to swap in with ``FlightSim.set_plan`` before the vehicle reaches the checkpoint.
- :func:`load_or_build`: the database on disk (``.npz``, written atomically) under a key that
  hashes the plan, the sites, the settings and the airframe's power model, so a campaign builds
  it once per route, in one process at a time (:func:`uascma.persist.load_or_produce`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uascma.errors import ConfigError, ModelFileError
from uascma.hifi.contingency.config import LandPractSettings, default_landing_config
from uascma.hifi.vehicle.airframe import Airframe
from uascma.hifi.vehicle.trajectory import Trajectory
from uascma.hifi.world.landing_sites import LandingSite, SiteSettings
from uascma.io import atomic_open, load_npz
from uascma.persist import hasher, load_or_produce, writable_cache_folder

if TYPE_CHECKING:
    from uascma.hifi.world.planner import CityPlanner

logger = logging.getLogger(__name__)

FORMAT_VERSION = 1


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint: ``index``, plan time (s), arc length from the start (m), position (3,) m
    and the plan's velocity there (3,) m/s."""

    index: int
    plan_time_s: float
    distance_m: float
    position_m: np.ndarray
    velocity_m_s: np.ndarray


def checkpoints(plan: Trajectory, n_segments: int) -> list[Checkpoint]:
    """Checkpoints at the starts of ``n_segments`` equal arc-length segments of ``plan``
    (the first at the plan's start; the destination is not one)."""
    if n_segments < 1:
        raise ValueError("n_segments must be >= 1")
    pos = plan.positions
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pos, axis=0), axis=1))])
    total = s[-1]
    out = []
    for k in range(n_segments):
        target = total * k / n_segments
        i = int(np.clip(np.searchsorted(s, target, side="right") - 1, 0, len(s) - 2))
        seg = s[i + 1] - s[i]
        fr = 0.0 if seg <= 0 else (target - s[i]) / seg
        smp = plan.samples[i] * (1 - fr) + plan.samples[i + 1] * fr
        out.append(Checkpoint(k, (i + fr) * plan.dt_s, float(target), smp[0:3].copy(),
                              smp[3:6].copy()))
    return out


def load_profile_w(traj: Trajectory, airframe: Airframe, n_working: int | None = None,
                   wind_mean_m_s: np.ndarray | None = None) -> np.ndarray:
    """Quasi-steady battery power (W) at every sample of ``traj`` with ``n_working`` rotors
    sharing the thrust equally (default: all)."""
    af = airframe
    nw = af.n_rotors if n_working is None else int(n_working)
    thrust = traj.rotor_thrust_profile_n(af.mass_kg, af.gravity_m_s2,
                                         af.drag_coefficient_kg_per_m, wind_mean_m_s)
    return af.rotor_power_w(thrust / nw) * nw / af.motor_esc_efficiency + af.avionics_power_w


def per_second_mean(p: np.ndarray, dt_s: float) -> np.ndarray:
    """Means of ``p`` (sampled every ``dt_s``) over each second; a last partial second is padded
    with the last sample."""
    per_s = max(round(1.0 / dt_s), 1)
    m = math.ceil(len(p) / per_s)
    pad = np.full(m * per_s, p[-1])
    pad[: len(p)] = p
    return pad.reshape(m, per_s).mean(axis=1)


def trajectory_energy_wh(traj: Trajectory, airframe: Airframe, n_working: int | None = None,
                         wind_mean_m_s: np.ndarray | None = None) -> float:
    """Battery energy (Wh) to fly ``traj``: the trapezoidal integral of :func:`load_profile_w`."""
    p = load_profile_w(traj, airframe, n_working, wind_mean_m_s)
    return float(np.sum(0.5 * (p[1:] + p[:-1])) * traj.dt_s / 3600.0)


@dataclass
class LandPractEntry:
    """A stored emergency landing: from checkpoint ``checkpoint`` to ``site``.

    ``energy_wh`` (2,): all rotors, two rotors off; ``load_w`` (2, seconds): the 1 Hz load
    profiles (W) for the same two cases.
    """

    checkpoint: int
    site: LandingSite
    trajectory: Trajectory
    flight_time_s: float
    energy_wh: np.ndarray
    load_w: np.ndarray


@dataclass
class LandPractChoice:
    """LandPract's answer: the entry, its RM and t_EOD, the checkpoint and the distance (m) from
    the vehicle to it."""

    entry: LandPractEntry
    reachability_margin: float
    t_eod_s: float
    checkpoint: Checkpoint
    distance_to_checkpoint_m: float


@dataclass
class LandPractDatabase:
    """Checkpoints and the stored emergency trajectories from them."""

    checkpoints: list[Checkpoint]
    entries: list[LandPractEntry]
    key: str = ""

    def nearest_checkpoint(self, position_m: np.ndarray,
                           plan_time_s: float | None = None) -> Checkpoint:
        """The checkpoint nearest (3-D distance) to ``position_m``; with ``plan_time_s`` (the
        vehicle's time on the nominal plan), the nearest not yet passed (plan time at least
        ``plan_time_s``), or the nearest of all when every checkpoint is behind."""
        p = np.asarray(position_m, dtype=float)
        cps = self.checkpoints
        if plan_time_s is not None:
            ahead = [c for c in cps if c.plan_time_s >= plan_time_s]
            cps = ahead or cps
        d = [float(np.linalg.norm(c.position_m - p)) for c in cps]
        return cps[int(np.argmin(d))]

    def entries_from(self, checkpoint: int) -> list[LandPractEntry]:
        """The stored entries of one checkpoint."""
        return [e for e in self.entries if e.checkpoint == checkpoint]

    def query(self, position_m: np.ndarray,
              t_eod_s: float | Callable[[LandPractEntry], float], *,
              plan_time_s: float | None = None) -> LandPractChoice | None:
        """The stored trajectory of largest RM from the checkpoint nearest to ``position_m``
        (the paper's rule; with ``plan_time_s``, the nearest one ahead, which :func:`splice`
        can fly to).

        ``t_eod_s``: the EOD time (s), or a function giving it per entry (for example
        ``lambda e: battery.time_to_eod_s(e.load_w[1])`` after a reconfiguration). Ties go to
        the lower site risk. None if the checkpoint has no stored trajectory.
        """
        cp = self.nearest_checkpoint(position_m, plan_time_s)
        best = None
        for e in self.entries_from(cp.index):
            t_eod = float(t_eod_s(e)) if callable(t_eod_s) else float(t_eod_s)
            rm = 1.0 - e.flight_time_s / t_eod if t_eod > 0 else -math.inf
            if best is None or (rm, -e.site.risk) > (best.reachability_margin,
                                                     -best.entry.site.risk):
                best = LandPractChoice(e, rm, t_eod, cp, float(np.linalg.norm(
                    cp.position_m - np.asarray(position_m, dtype=float))))
        return best

    # ---- persistence ----
    def save(self, path: str | Path) -> Path:
        """Write the database to ``path`` (``.npz``), atomically."""
        sites: dict[str, int] = {}
        site_rows: list[dict[str, Any]] = []
        for e in self.entries:
            if e.site.id not in sites:
                sites[e.site.id] = len(site_rows)
                site_rows.append(dataclasses.asdict(e.site))
        cps = np.array([[c.index, c.plan_time_s, c.distance_m, *c.position_m, *c.velocity_m_s]
                        for c in self.checkpoints], dtype=float).reshape(-1, 9)
        n_samp = [len(e.trajectory.samples) for e in self.entries]
        n_load = [e.load_w.shape[1] for e in self.entries]
        arrays = dict(
            meta=np.array(json.dumps({"version": FORMAT_VERSION, "key": self.key,
                                      "sites": site_rows})),
            checkpoints=cps,
            entry_checkpoint=np.array([e.checkpoint for e in self.entries], dtype=np.int64),
            entry_site=np.array([sites[e.site.id] for e in self.entries], dtype=np.int64),
            entry_flight_time_s=np.array([e.flight_time_s for e in self.entries]),
            entry_energy_wh=np.array([e.energy_wh for e in self.entries]).reshape(-1, 2),
            entry_dt_s=np.array([e.trajectory.dt_s for e in self.entries]),
            sample_offsets=np.concatenate([[0], np.cumsum(n_samp)]).astype(np.int64),
            samples=(np.vstack([e.trajectory.samples for e in self.entries]) if self.entries
                     else np.zeros((0, 10))),
            load_offsets=np.concatenate([[0], np.cumsum(n_load)]).astype(np.int64),
            loads=(np.hstack([e.load_w for e in self.entries]) if self.entries
                   else np.zeros((2, 0))),
        )

        named: dict[str, Any] = arrays  # the arrays by name
        with atomic_open(path, "wb") as f:
            np.savez(f, **named)
        return Path(path)

    @staticmethod
    def load(path: str | Path, expected_key: str | None = None) -> LandPractDatabase:
        """Read a database written by :meth:`save`; ModelFileError if it is malformed or its
        key is not ``expected_key``."""
        p = str(path)
        try:  # a regular file whose arrays fit the memory budget (uascma.io.load_npz)
            d = load_npz(path, what="LandPract database")
        except ModelFileError:
            raise
        except Exception as e:  # zip or npy errors of a corrupt file
            raise ModelFileError(f"not a LandPract database: {e}", path=p) from None
        need = ("meta", "checkpoints", "entry_checkpoint", "entry_site", "entry_flight_time_s",
                "entry_energy_wh", "entry_dt_s", "sample_offsets", "samples", "load_offsets",
                "loads")
        for k in need:
            if k not in d:
                raise ModelFileError(f"missing array {k!r}", path=p)
        try:
            meta = json.loads(str(d["meta"]))
        except json.JSONDecodeError as e:
            raise ModelFileError(f"bad metadata: {e}", path=p) from None
        if meta.get("version") != FORMAT_VERSION:
            raise ModelFileError(f"format version {meta.get('version')!r}, expected "
                                 f"{FORMAT_VERSION}", path=p)
        if expected_key is not None and meta.get("key") != expected_key:
            raise ModelFileError("key does not match the route and sites (stale database)",
                                 path=p)
        n = len(d["entry_checkpoint"])
        so, lo = d["sample_offsets"], d["load_offsets"]
        if (len(so) != n + 1 or len(lo) != n + 1 or so[-1] != len(d["samples"])
                or lo[-1] != d["loads"].shape[1] or d["samples"].shape[1:] != (10,)
                or d["checkpoints"].shape[1:] != (9,)):
            raise ModelFileError("inconsistent array shapes", path=p)
        sites = [LandingSite(**s) for s in meta["sites"]]
        cps = [Checkpoint(int(r[0]), float(r[1]), float(r[2]), r[3:6].copy(), r[6:9].copy())
               for r in d["checkpoints"]]
        entries = []
        for i in range(n):
            tr = Trajectory(d["samples"][so[i]:so[i + 1]].copy(), float(d["entry_dt_s"][i]),
                            kind="emergency")
            site = sites[int(d["entry_site"][i])]
            tr.meta.update(landpract_checkpoint=int(d["entry_checkpoint"][i]), site=site.id)
            entries.append(LandPractEntry(int(d["entry_checkpoint"][i]), site, tr,
                                          float(d["entry_flight_time_s"][i]),
                                          d["entry_energy_wh"][i].copy(),
                                          d["loads"][:, lo[i]:lo[i + 1]].copy()))
        return LandPractDatabase(cps, entries, meta.get("key", ""))


def splice(plan: Trajectory, plan_time_s: float, choice: LandPractChoice) -> Trajectory | None:
    """A plan to swap in now (``FlightSim.set_plan``) that flies the rest of the nominal ``plan``
    from ``plan_time_s`` up to the chosen entry's checkpoint, then its stored landing.

    The stored landing starts with the plan's state at the checkpoint, so the two join without
    a jump. None if the vehicle is past the checkpoint (``plan_time_s`` > its plan time by more
    than one sample): then the landing must be re-planned from the vehicle's state. The stored
    and nominal plans must share their sample period.
    """
    cp = choice.checkpoint
    stored = choice.entry.trajectory
    if abs(stored.dt_s - plan.dt_s) > 1e-12:
        raise ValueError("the stored landing and the plan must share their sample period")
    dt = plan.dt_s
    lead = cp.plan_time_s - plan_time_s
    if lead < -dt:
        return None
    n = max(math.ceil(lead / dt - 1e-9), 0)
    head = np.array([plan.at(plan_time_s + k * dt) for k in range(n)]).reshape(-1, 10)
    # the last head sample lies at most one sample period before the stored start, so the join
    # shifts the landing's timing by less than one sample (0.05 s: under 0.5 m at cruise)
    samples = np.vstack([head, stored.samples])
    tr = Trajectory(samples, dt, kind="emergency", meta=dict(stored.meta))
    tr.meta.update(spliced_from_plan_time_s=float(plan_time_s), checkpoint=cp.index)
    return tr


def database_key(plan: Trajectory, sites: list[LandingSite], settings: LandPractSettings,
                 site_settings: SiteSettings, planner_settings, airframe: Airframe,
                 wind_mean_m_s: np.ndarray | None = None) -> str:
    """sha256 (hex) of everything a database depends on: the plan's samples, the sites, the
    LandPract, site and planner settings, the airframe's power model and the mean wind."""
    h = hasher()
    h.update(f"landpract v{FORMAT_VERSION}".encode())
    h.update(np.ascontiguousarray(plan.samples, dtype=np.float64).tobytes())
    h.update(repr(float(plan.dt_s)).encode())
    # the fields as dataclasses.asdict gives them (same JSON), without its deep copies
    names = [f.name for f in dataclasses.fields(LandingSite)]
    h.update(json.dumps([{n: getattr(s, n) for n in names} for s in sites],
                        sort_keys=True).encode())
    for st in (settings, site_settings, planner_settings):
        h.update(json.dumps(dataclasses.asdict(st), sort_keys=True).encode())
    af = airframe
    h.update(json.dumps([af.n_rotors, af.mass_kg, af.gravity_m_s2, af.rotor_radius_m,
                         af.figure_of_merit, af.air_density_kg_m3, af.motor_esc_efficiency,
                         af.avionics_power_w, list(map(float, af.drag_coefficient_kg_per_m))]
                        ).encode())
    w = np.zeros(3) if wind_mean_m_s is None else np.asarray(wind_mean_m_s, dtype=float)
    h.update(w.tobytes())
    return h.hexdigest()


def build_landpract(plan: Trajectory, sites: list[LandingSite], planner, airframe: Airframe,
                    settings: LandPractSettings | None = None,
                    site_settings: SiteSettings | None = None,
                    wind_mean_m_s: np.ndarray | None = None) -> LandPractDatabase:
    """Plan the database before flight (``planner``: a :class:`CityPlanner` over the route;
    ``sites``: usable sites, see :func:`uascma.hifi.world.landing_sites.usable_sites`)."""
    st = settings or default_landing_config().landpract
    ss = site_settings or default_landing_config().sites
    cps = checkpoints(plan, st.n_segments)
    xy = np.array([[s.x_m, s.y_m] for s in sites]).reshape(-1, 2)
    n_off = 2 if airframe.n_rotors > 4 else 0
    entries = []
    for cp in cps:
        d = np.hypot(xy[:, 0] - cp.position_m[0], xy[:, 1] - cp.position_m[1])
        order = [int(i) for i in np.argsort(d, kind="stable") if d[i] <= st.max_site_distance_m]
        got = 0
        for i in order[: 3 * st.sites_per_checkpoint]:
            s = sites[i]
            tgt = s.position_m + np.array([0.0, 0.0, ss.touchdown_height_m])
            try:
                tr = planner.plan(cp.position_m, tgt,
                                  exempt_buildings=() if s.building is None else (s.building,),
                                  initial_velocity_m_s=cp.velocity_m_s, kind="emergency",
                                  key_prefix="landpract")
            except ConfigError:
                continue
            tr.meta.update(landpract_checkpoint=cp.index, site=s.id)
            loads = np.vstack([
                per_second_mean(load_profile_w(tr, airframe, None, wind_mean_m_s), tr.dt_s),
                per_second_mean(load_profile_w(tr, airframe, airframe.n_rotors - n_off,
                                           wind_mean_m_s), tr.dt_s)])
            energy = np.array([trajectory_energy_wh(tr, airframe, None, wind_mean_m_s),
                               trajectory_energy_wh(tr, airframe, airframe.n_rotors - n_off,
                                                    wind_mean_m_s)])
            entries.append(LandPractEntry(cp.index, s, tr, tr.duration_s, energy, loads))
            got += 1
            if got >= st.sites_per_checkpoint:
                break
    key = database_key(plan, sites, st, ss, planner.settings, airframe, wind_mean_m_s)
    return LandPractDatabase(cps, entries, key)


def load_or_build(cache_dir: str | Path, plan: Trajectory, sites: list[LandingSite],
                  planner_factory: Callable[[], CityPlanner], airframe: Airframe,
                  settings: LandPractSettings, site_settings: SiteSettings, planner_settings,
                  wind_mean_m_s: np.ndarray | None = None) -> LandPractDatabase:
    """The database for this route and these sites from ``cache_dir`` if built before, else
    built (``planner_factory()`` gives the :class:`CityPlanner`, called only then) and saved as
    ``cache_dir/landpract-<key[:16]>.npz``, by one process at a time (the others wait for it
    and load it). A ``cache_dir`` that cannot be written is a
    :class:`~uascma.persist.CacheFolderError` before the build starts."""
    st, ss = settings, site_settings
    key = database_key(plan, sites, st, ss, planner_settings, airframe, wind_mean_m_s)
    path = Path(cache_dir) / f"landpract-{key[:16]}.npz"
    warned: list[str] = []

    def load(p: Path) -> LandPractDatabase | None:
        if not p.exists():
            return None
        try:
            return LandPractDatabase.load(p, expected_key=key)
        except ModelFileError as exc:  # a corrupt cache entry is rebuilt, not fatal
            if not warned:
                logger.warning("%s; building the database again", exc)
            warned.append(str(exc))
            return None

    def build() -> LandPractDatabase:
        writable_cache_folder(path.parent, what="LandPract database")
        planner = planner_factory()
        if planner.settings != planner_settings:
            raise ValueError("planner_factory's planner settings differ from planner_settings")
        return build_landpract(plan, sites, planner, airframe, st, ss, wind_mean_m_s)

    return load_or_produce(path, load, build, lambda db, p: db.save(p),
                           what="LandPract database")
