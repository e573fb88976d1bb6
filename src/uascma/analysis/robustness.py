"""How robust is each finding of the paper to the numbers it left open?

A *ranges spec* (TOML, ``configs/robustness.toml``) declares a plausible range and its reason for
every open parameter of :data:`uascma.model.open_params.OPEN_PARAMETERS`. The sweep draws models
from the box of ranges with Saltelli's scheme (``SALib.sample.sobol``, first-order and total
indices: ``N (K + 2)`` models for ``N`` base samples and ``K = D + 1`` dimensions, the ``D``
parameters and the dummy :data:`NOISE` from which each model's seed is drawn; a range marked
``log = true`` is sampled uniformly in log10), and on each model:

- solves the MDP (value iteration) and, for the POMDP policy, runs SARSOP with a small time
  budget at each ``P_o`` of the figure cells, recording its bounds and gap at b0;
- the True MDP and NoOp (state-feedback policies) are evaluated *exactly* by absorbing-chain
  propagation (:mod:`uascma.tmat.exact`), the belief policies (Obs MDP, MAP MDP, POMDP) by the
  transition-matrix simulator, every cell of the model from the model's seed (common random
  numbers: run ``r`` of every cell meets the same draws);
- evaluates the transition-matrix claims of the ledger (:mod:`uascma.claims.tmat`, the same
  predicates ``uascma claims`` uses) on those cells, each cell with its runs one by one
  (:meth:`uascma.claims.table.RunOutcomes.from_records`), so two policies' cells are compared
  pair by pair: the figure claims on the figure's battery (``P``), the P_MinMax claims on the
  MAP MDP cells of the P_MinMax design. Each model's row keeps, beside the verdicts, the
  power and runs needed of every equivalence and non-inferiority part (:func:`power_parts`) and
  the discordance of its paired cells.

Models whose design rows differ in an open parameter only share their seed; a row that differs
in the :data:`NOISE` column only is the same model with other runs. The Sobol indices of the
dummy are then what the Monte Carlo noise of the runs alone gives an input: the noise floor
(:func:`noise_floor`) the heat map draws.

The sweep is a campaign: each task is a handful of models, run by
:func:`uascma.campaign.runner.execute_tasks` (in process, local pool or Dask) and stored by the
coordinating process in a :class:`~uascma.campaign.store.ResultStore` (``DIR/campaign``), one row
per model with its verdicts and outputs in ``extra``; a rerun skips stored models, so a killed
sweep resumes (a model that raised is stored with its traceback and evaluated again on the
next run). :func:`analyse` then gives, per claim, the fraction of models where it holds with a
Wilson interval, and the first-order and total Sobol indices (``SALib.analyze.sobol``) of the
MAP MDP's completion and safety, the POMDP-minus-MAP-MDP reward gap and the pooled P_MinMax mean,
and of each claim's verdict (1 if reproduced), drawn as a heat map (claims x parameters), with
per claim the share of models where it was inconclusive and the median runs needed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from uascma import schema
from uascma.campaign.runner import execute_tasks
from uascma.campaign.store import ResultStore, open_existing
from uascma.claims import Cell, CellTable, evaluate_tmat_claims
from uascma.claims.decide import POWER
from uascma.claims.table import RunOutcomes
from uascma.claims.tmat import TMAT_CLAIMS
from uascma.configio import read_toml
from uascma.errors import ConfigError, UascmaError
from uascma.io import atomic_write_json, atomic_write_text
from uascma.lock import FolderLock
from uascma.metrics import wilson_interval
from uascma.model import open_params
from uascma.model.config import (
    default_config_path,
    load_model_config,
    parse_model_config,
    resolve_config_path,
)
from uascma.model.mdp import build_cma_mdp
from uascma.model.pomdp import build_cma_pomdp, initial_belief
from uascma.persist import json_digest
from uascma.policies.build import cma_sarsop_solver
from uascma.policies.policies import AlphaVectorBeliefPolicy, MAPMDPPolicy, ObsMDPPolicy
from uascma.pomdp.mdpsolvers import ValueIteration
from uascma.progress import ProgressCallback, report
from uascma.streams import REVISION as STREAMS_REVISION
from uascma.streams import named
from uascma.tmat.cell import summarise
from uascma.tmat.exact import exact_outcomes
from uascma.tmat.simulator import TransitionMatrixSimulator

CELL = "robustness"
STORE_DIR = "campaign"
#: The design's dummy dimension: the model ignores it, the seed of the model's runs is drawn
#: from it. Its Sobol indices are what the verdicts' Monte Carlo noise alone gives an input
#: (the heat map's noise floor, :func:`noise_floor`).
NOISE = "(run seed)"


@dataclass(frozen=True)
class Range:
    """A parameter's plausible range and why."""

    name: str
    lo: float
    hi: float
    log: bool
    reason: str


@dataclass(frozen=True)
class RobustnessSpec:
    """A validated ranges spec."""

    name: str
    base_config: str
    seed: int
    sobol_base_samples: int
    models_per_task: int
    battery: str
    p_obs: tuple[float, ...]
    pminmax_p_obs: tuple[float, ...]
    pminmax_batteries: tuple[str, ...]
    runs_per_cell: int
    steps: int
    sarsop_timeout_s: float
    sarsop_precision: float
    ranges: tuple[Range, ...]
    path: str = "<spec>"
    #: runs per P_MinMax cell (``None``: ``runs_per_cell``)
    pminmax_runs_per_cell: int | None = None

    @property
    def pminmax_runs(self) -> int:
        """Runs per cell of the P_MinMax design."""
        return self.pminmax_runs_per_cell or self.runs_per_cell

    @property
    def models(self) -> int:
        """Number of models: Saltelli's ``N (K + 2)`` without second-order terms, for the
        ``K = D + 1`` dimensions of the design (the open parameters and :data:`NOISE`)."""
        return self.sobol_base_samples * (len(self.ranges) + 3)

    def as_dict(self) -> dict[str, Any]:
        """The spec as JSON-ready values (what the digest and the store's metadata hold)."""
        d = asdict(self)
        d.pop("path")
        d["ranges"] = [asdict(r) for r in self.ranges]
        return d

    @property
    def digest(self) -> str:
        """SHA-256 of the content: a changed spec has a different digest."""
        return json_digest(self.as_dict())

    def problem(self) -> dict[str, Any]:
        """The SALib problem: bounds in the sampling coordinates (log10 for ``log`` ranges),
        the open parameters first, then the dummy :data:`NOISE` on ``[0, 1]``."""
        return {"num_vars": len(self.ranges) + 1,
                "names": [r.name for r in self.ranges] + [NOISE],
                "bounds": [[math.log10(r.lo), math.log10(r.hi)] if r.log else [r.lo, r.hi]
                           for r in self.ranges] + [[0.0, 1.0]]}

    def samples(self) -> np.ndarray:
        """The models' sampling coordinates ``(models, D + 1)``, the last column the
        :data:`NOISE` coordinate (deterministic for the seed)."""
        sobol_sample = _salib("sample")

        return sobol_sample.sample(self.problem(), self.sobol_base_samples,
                                   calc_second_order=False, scramble=True,
                                   seed=named(self.seed, "robustness", "design").integer(32))

    def values(self, z: Sequence[float]) -> dict[str, float]:
        """Parameter values of one model from its sampling coordinates (the open parameters'
        columns; the :data:`NOISE` column, when given, is the seed's: :meth:`run_seed`)."""
        out = {}
        for r, v in zip(self.ranges, z[:len(self.ranges)], strict=True):
            x = 10.0 ** float(v) if r.log else float(v)
            out[r.name] = min(max(x, r.lo), r.hi)
        return out

    def run_seed(self, z: Sequence[float]) -> int:
        """The seed of one model's runs, from its :data:`NOISE` coordinate (the last): the
        same for every cell of the model (its cells are paired run by run), different between
        models whose coordinates differ."""
        return _run_seed(self.seed, float(z[len(self.ranges)]))


def _run_seed(seed: int, z: float) -> int:
    """A 32-bit seed: the named stream ``(seed, "robustness", "model", int(z 2**32))``."""
    return named(seed, "robustness", "model", int(z * 2**32)).integer(32)


def load_robustness_spec(path: str | Path) -> RobustnessSpec:
    """Load and validate a ranges spec; :class:`ConfigError` naming the file and key."""
    return parse_robustness_spec(read_toml(path), path=str(path))


def _p_list(doc: str) -> schema.List:
    return schema.List(doc=doc, min_len=1, item=schema.Num(unit="-", gt=0.5, le=1.0))


def _range_key(name: str) -> str | None:
    if name in open_params.PARAMETER_INDEX:
        return None
    return f"unknown open parameter (expected one of: {', '.join(open_params.PARAMETER_INDEX)})"


#: The schema of a ranges spec (every key required).
SCHEMA = schema.Table(fields={
    "name": schema.Str(doc="the study's name", nonempty=True),
    "base_config": schema.Str(doc="model config whose open numbers vary (a file or a packaged "
                              "name)", nonempty=True),
    "seed": schema.Int(doc="seed of the Sobol' design", ge=0),
    "sobol_base_samples": schema.Int(doc="Saltelli's N (a power of 2)", unit="-", ge=1),
    "models_per_task": schema.Int(doc="models evaluated in one task", unit="-", ge=1),
    "evaluation": schema.Table(fields={
        "battery": schema.Str(doc="battery health of the figure cells", choices=("G", "M", "P")),
        "p_obs": _p_list("P_o of the figure cells (must include 1.0)"),
        "pminmax_p_obs": _p_list("P_o of the P_MinMax design"),
        "pminmax_batteries": schema.List(doc="battery healths of the P_MinMax design",
                                         min_len=1,
                                         item=schema.Str(choices=("G", "M", "P"))),
        "runs_per_cell": schema.Int(doc="runs per cell", unit="-", ge=1),
        "pminmax_runs_per_cell": schema.Int(doc="runs per cell of the P_MinMax design "
                                            "(default runs_per_cell)", unit="-", ge=1,
                                            optional=True),
        "steps": schema.Int(doc="decisions per run", unit="-", ge=1),
        "sarsop_timeout_s": schema.Num(doc="SARSOP's time limit per model", unit="s", gt=0.0),
        "sarsop_precision": schema.Num(doc="SARSOP's target gap", unit="reward", gt=0.0),
    }),
    "ranges": schema.Map(doc="a range for every open parameter", keys=_range_key,
                         value=schema.Table(fields={
                             "lo": schema.Num(doc="lower end (in the parameter's domain)"),
                             "hi": schema.Num(doc="upper end (>= lo)"),
                             "log": schema.Bool(doc="sample uniformly in log10"),
                             "reason": schema.Str(doc="why this range", nonempty=True),
                         })),
})


def parse_robustness_spec(data: Mapping[str, Any], *, path: str = "<spec>") -> RobustnessSpec:
    """Validate a parsed ranges spec (:data:`SCHEMA`; see the module docstring and
    configs/robustness.toml)."""
    def err(msg: str, key: str) -> ConfigError:
        return ConfigError(msg, key=key, path=path)

    d = schema.check(SCHEMA, data, path)
    base_samples = d["sobol_base_samples"]
    if base_samples & (base_samples - 1):
        raise err(f"must be a power of 2 (Sobol' sequence), not {base_samples}",
                  "sobol_base_samples")
    ev = d["evaluation"]
    p_obs = tuple(sorted(set(ev["p_obs"]), reverse=True))
    if 1.0 not in p_obs:
        raise err("must include 1.0 (the full-observability claims)", "evaluation.p_obs")
    pmm_p_obs = tuple(sorted(set(ev["pminmax_p_obs"]), reverse=True))
    table = d["ranges"]
    ranges = []
    for p in open_params.OPEN_PARAMETERS:
        where = schema.join("ranges", p.name)
        if p.name not in table:
            raise err("missing: every open parameter needs a range and its reason", where)
        r = table[p.name]
        lo, hi, log = r["lo"], r["hi"], r["log"]
        d_lo, d_hi = p.domain
        for key, v in (("lo", lo), ("hi", hi)):
            if not d_lo <= v <= d_hi:
                raise err(f"{v!r} is outside the parameter's domain [{d_lo:g}, {d_hi:g}]",
                          f"{where}.{key}")
        if lo > hi:
            raise err(f"lo {lo!r} is above hi {hi!r}", f"{where}.hi")
        if log and lo <= 0:
            raise err("a log range needs lo > 0", f"{where}.lo")
        ranges.append(Range(p.name, lo, hi, log, r["reason"]))
    return RobustnessSpec(d["name"], d["base_config"], d["seed"], base_samples,
                          d["models_per_task"], ev["battery"], p_obs, pmm_p_obs,
                          tuple(ev["pminmax_batteries"]), ev["runs_per_cell"], ev["steps"],
                          ev["sarsop_timeout_s"], ev["sarsop_precision"], tuple(ranges), path,
                          ev.get("pminmax_runs_per_cell"))


def _salib(part: str):
    """SALib's Sobol sampler or analyser, or a one-line error naming the extra to install."""
    try:
        if part == "sample":
            from SALib.sample import sobol
        else:
            from SALib.analyze import sobol
    except ImportError:
        raise UascmaError("SALib is not installed: pip install 'uascma[robustness]'") from None
    return sobol


# -- one model ---------------------------------------------------------------------------------

FIGURE_POLICIES = ("obs-mdp", "map-mdp", "pomdp")


def _cell_summary(records, policy: str, p_obs: float, battery: str, steps: int) -> dict:
    return summarise(records, policy=policy, p_obs=p_obs, battery=battery, steps=steps,
                     elapsed_s=0.0)


def _paired_cells(sims: Sequence[tuple[dict, Any]]) -> list[Cell]:
    """The claims ledger's cells of simulated summaries, each with its runs one by one
    (:meth:`RunOutcomes.from_records`): every cell of a model is simulated from the same seed,
    so the tests pair two cells' runs by run index."""
    return [replace(c, outcomes=RunOutcomes.from_records(r))
            for s, r in sims for c in CellTable.from_summaries([s])]


def _discordance(a, b) -> dict[str, float]:
    """Per outcome (completion, safety): the share of runs on which two cells simulated from the
    same seed disagree, and the share two independent samples with the same rates would
    (``p_a (1 - p_b) + p_b (1 - p_a)``)."""
    out = {}
    for name, x, y in (("completion", a.completed_original, b.completed_original),
                       ("safety", a.no_failure, b.no_failure)):
        pa, pb = float(np.mean(x)), float(np.mean(y))
        out[name] = float(np.mean(x != y))
        out[f"{name}_independent"] = pa * (1 - pb) + pb * (1 - pa)
    return out


def power_parts(numbers: Any, label: str = "") -> list[dict[str, Any]]:
    """The equivalence (TOST) and non-inferiority parts of a decided claim, found in its
    ``numbers`` (the ledger's parts nest under their labels): label, test, paired, power at a
    true difference of 0 and the runs per cell that would give the ledger's power."""
    if not isinstance(numbers, Mapping):
        return []
    if "power" in numbers and "margin" in numbers and "paired" in numbers:
        need = numbers.get("runs_needed")
        return [{"part": label, "test": numbers.get("test"), "paired": numbers["paired"],
                 "power": numbers["power"], "margin": numbers["margin"],
                 "runs_needed": need if isinstance(need, int) else None}]
    out = []
    for k, v in numbers.items():
        out += power_parts(v, f"{label} / {k}" if label else str(k))
    return out


def evaluate_model(spec: RobustnessSpec, base: Mapping[str, Any], values: Mapping[str, float],
                   *, seed: int | None = None) -> dict[str, Any]:
    """Every claim and output of one model (see the module docstring); ``seed``: the seed of
    its runs (default the spec's), the same for every cell of the model."""

    start = time.perf_counter()
    seed = spec.seed if seed is None else seed
    config = parse_model_config(open_params.with_parameters(base, values),
                                path="<robustness model>")
    mdp = build_cma_mdp(config, check=False)
    policy = ValueIteration().solve(mdp)
    b = spec.battery
    sims: list[tuple[dict, Any]] = []  # the figure cells: summary and records
    exact_cells = []
    b0 = initial_belief(config, b)
    for name, actions in (("true-mdp", policy.actions),
                          ("noop", np.zeros(mdp.n_states, dtype=np.int64))):
        e = exact_outcomes(mdp, actions, b0, spec.steps)
        exact_cells.append(Cell(policy=name, p_obs=1.0, battery=b, runs=None,
                                completed=e.completed_original,
                                safe=1.0 - e.failed - e.terminated, no_failure=1.0 - e.failed,
                                reward_mean=e.expected_reward, reward_sem=0.0,
                                reading="no_failure"))
    sarsop = []
    map_policy = MAPMDPPolicy(policy)
    pmm_sims: list[tuple[dict, Any]] = []
    discordance = []
    for p in sorted(set(spec.p_obs) | set(spec.pminmax_p_obs), reverse=True):
        pomdp = build_cma_pomdp(config, p_obs=p, battery=b, check=False)
        batteries = [x for x in spec.pminmax_batteries if p in spec.pminmax_p_obs]
        if p in spec.p_obs and b not in batteries:
            batteries.append(b)
        map_fig = None
        for bh in batteries:
            cell_pomdp = pomdp if bh == b else replace(pomdp,
                                                       initial_belief=initial_belief(config, bh))
            runs: dict[int, Any] = {}  # one simulation per run count

            def simulate(n: int, cell_pomdp=cell_pomdp, runs=runs) -> Any:
                if n not in runs:
                    runs[n] = TransitionMatrixSimulator(cell_pomdp).simulate(
                        map_policy, runs=n, steps=spec.steps, seed=seed)
                return runs[n]

            if p in spec.pminmax_p_obs and bh in spec.pminmax_batteries:
                r = simulate(spec.pminmax_runs)
                pmm_sims.append((_cell_summary(r, "map-mdp", p, bh, spec.steps), r))
            if p in spec.p_obs and bh == b:
                r = simulate(spec.runs_per_cell)
                sims.append((_cell_summary(r, "map-mdp", p, bh, spec.steps), r))
                map_fig = r
        if p not in spec.p_obs:
            continue
        sim = TransitionMatrixSimulator(pomdp)
        obs = ObsMDPPolicy(policy, pomdp.initial_belief)
        r_obs = sim.simulate(obs, runs=spec.runs_per_cell, steps=spec.steps, seed=seed)
        sims.append((_cell_summary(r_obs, "obs-mdp", p, b, spec.steps), r_obs))
        alpha, info = cma_sarsop_solver(spec.sarsop_precision,
                                        spec.sarsop_timeout_s).solve_info(pomdp)
        sarsop.append({"p_obs": p, "lower": info.lower, "upper": info.upper,
                       "gap": info.upper - info.lower, "stopped_by": info.stopped_by,
                       "time_s": info.time_s})
        pol = AlphaVectorBeliefPolicy(alpha, pomdp.available, name="pomdp")
        r = sim.simulate(pol, runs=spec.runs_per_cell, steps=spec.steps, seed=seed)
        sims.append((_cell_summary(r, "pomdp", p, b, spec.steps), r))
        discordance.append({"p_obs": p, "map-mdp/pomdp": _discordance(map_fig, r),
                            "obs-mdp/map-mdp": _discordance(r_obs, map_fig)})

    cells = [s for s, _ in sims]
    pmm_cells = [s for s, _ in pmm_sims]
    # the sweep measures safety as its outputs always have: no failure (a Terminate is not one)
    figure = CellTable([*_paired_cells(sims), *exact_cells]).under("no_failure")
    pmm_table = CellTable(_paired_cells(pmm_sims)).under("no_failure")
    pmm_ids = [i for i in TMAT_CLAIMS if i.startswith("tmat.pminmax")]
    fig_ids = [i for i in TMAT_CLAIMS if i not in pmm_ids]
    claims = (evaluate_tmat_claims(figure, model="robustness", ids=fig_ids)
              + evaluate_tmat_claims(pmm_table, model="robustness", ids=pmm_ids))

    def at(policy_name: str, key: str) -> float:
        return float(np.mean([c[key] for c in cells if c["policy"] == policy_name]))

    gaps = [next(c["mean_reward"] for c in cells if c["policy"] == "pomdp" and c["p_obs"] == p)
            - next(c["mean_reward"] for c in cells if c["policy"] == "map-mdp"
                   and c["p_obs"] == p) for p in spec.p_obs]
    n = np.array([c["runs"] for c in pmm_cells], dtype=float)
    pmm_mean = float((n * np.array([c["p_minmax"]["mean"] for c in pmm_cells])).sum() / n.sum())
    outputs = {"completion": at("map-mdp", "completion_rate"),
               "safety": at("map-mdp", "no_failure_rate"),
               "reward_gap": float(np.mean(gaps)),
               "p_minmax": pmm_mean}
    return {"values": dict(values), "seed": seed, "outputs": outputs,
            "claims": {c.id: c.verdict for c in claims},
            "runs_needed": {c.id: c.runs_needed for c in claims if c.runs_needed},
            "power": {c.id: parts for c in claims if (parts := power_parts(c.numbers))},
            "discordance": discordance,
            "sarsop": sarsop, "cells": cells, "pminmax_cells": pmm_cells,
            "exact": [c.as_dict() for c in exact_cells],
            "elapsed_s": time.perf_counter() - start}


#: Output names and what they are (the Sobol table's rows).
OUTPUTS = {
    "completion": "MAP MDP original-plan completion, figure battery, mean over P_o",
    "safety": "MAP MDP no-failure rate (a Terminate is not a failure), figure battery, mean "
              "over P_o",
    "reward_gap": "POMDP minus MAP MDP mean reward, figure battery, mean over P_o",
    "p_minmax": "P_MinMax mean of the MAP MDP over the P_MinMax design",
}


def run_models(spec: RobustnessSpec, base: Mapping[str, Any], samples: np.ndarray,
               indices: Sequence[int]) -> list[dict[str, Any]]:
    """One store row per model index (status ``error`` with the traceback if it raised)."""
    import traceback

    from threadpoolctl import threadpool_limits

    rows = []
    for i in indices:
        try:
            with threadpool_limits(limits=1, user_api="blas"):
                extra = evaluate_model(spec, base, spec.values(samples[i]),
                                       seed=spec.run_seed(samples[i]))
            rows.append({"run": int(i), "policy": CELL, "p_obs": 0.0, "battery": spec.battery,
                         "status": "ok", "error": None, "extra": extra})
        except Exception:  # recorded, and the sweep goes on
            rows.append({"run": int(i), "policy": CELL, "p_obs": 0.0, "battery": spec.battery,
                         "status": "error", "error": traceback.format_exc(), "extra": None})
    return rows


def _task(spec: RobustnessSpec, base: Mapping[str, Any], samples: np.ndarray,
          indices: tuple[int, ...]) -> list[dict[str, Any]]:
    return run_models(spec, base, samples, indices)


def _base_data(spec: RobustnessSpec) -> dict[str, Any]:
    path = resolve_config_path(spec.base_config)
    load_model_config(path)  # one-line error for a bad base config
    return read_toml(path)


def run_robustness(spec: RobustnessSpec, out_dir: str | Path, *, workers: int = 1,
                   scheduler: str | None = None, dask_local: int | None = None,
                   force_new: bool = False,
                   progress: ProgressCallback | None = None) -> dict[str, int]:
    """Run or resume the sweep into ``out_dir/campaign``; returns task counts. The run holds the
    store folder's lock (:class:`uascma.lock.FolderLock`): a second run on it is refused,
    naming the first. ``progress`` (:mod:`uascma.progress`): step ``robustness``, models
    evaluated of all, after each task."""

    base = _base_data(spec)
    samples = spec.samples()
    with FolderLock(Path(out_dir) / STORE_DIR, what="robustness sweep folder"):
        return _run_locked(spec, out_dir, base, samples, workers=workers, scheduler=scheduler,
                           dask_local=dask_local, force_new=force_new, progress=progress)


def _run_locked(spec: RobustnessSpec, out_dir: str | Path, base: dict[str, Any],
                samples: np.ndarray, *, workers: int, scheduler: str | None,
                dask_local: int | None, force_new: bool,
                progress: ProgressCallback | None) -> dict[str, int]:
    store = ResultStore(Path(out_dir) / STORE_DIR)
    try:
        meta = store.meta()
        if meta and not force_new and meta.get("spec_digest") != spec.digest:
            raise UascmaError(f"{out_dir} holds a robustness sweep of a different spec "
                              f"({meta.get('spec', {}).get('name', '?')!r}); use --force-new "
                              "to discard it, or another --out folder")
        if meta and not force_new and meta.get("streams") != STREAMS_REVISION:
            raise UascmaError(f"{out_dir} holds a robustness sweep drawn from random streams "
                              "derived another way ("
                              f"{meta.get('streams') or 'by position, before named streams'}; "
                              f"this version: {STREAMS_REVISION}); use --force-new to discard "
                              "it, or another --out folder")
        if force_new:
            store.clear()
        store.set_meta({"kind": "robustness", "spec": spec.as_dict(),
                        "spec_digest": spec.digest, "streams": STREAMS_REVISION})
        failed = [r["run"] for r in store.rows("WHERE cell = ? AND status != 'ok'", (CELL,))]
        store.remove_runs(CELL, failed)  # a model that raised is evaluated again on a rerun
        done = {run for cell, run in store.done_runs() if cell == CELL}
        todo = [i for i in range(spec.models) if i not in done]
        chunks = [tuple(todo[k:k + spec.models_per_task])
                  for k in range(0, len(todo), spec.models_per_task)]
        total = math.ceil(spec.models / spec.models_per_task)
        skipped = total - len(chunks)
        count = skipped
        report(progress, "robustness", len(done), spec.models, "model")
        fn = partial(_task, spec, base, samples)
        finished = len(done)
        for _chunk, rows in execute_tasks(fn, chunks, workers=workers, scheduler=scheduler,
                                          dask_local=dask_local):
            store.add_runs(CELL, rows)
            count += 1
            finished += len(rows)
            report(progress, "robustness", finished, spec.models, "model")
        return {"models": spec.models, "run": len(todo), "skipped": len(done)}
    finally:
        store.close()


# -- analysis ----------------------------------------------------------------------------------

def _wilson(k: int, n: int) -> list[float]:
    return wilson_interval(k, n).as_list() if n else [0.0, 1.0]


def analyse(spec: RobustnessSpec, out_dir: str | Path) -> dict[str, Any]:
    """Claim fractions and Sobol indices from the stored models (what has finished)."""

    with open_existing(Path(out_dir) / STORE_DIR) as store:
        meta = store.meta()
        if meta.get("spec_digest") != spec.digest:
            raise UascmaError(f"{out_dir}: the stored sweep is of a different spec")
        rows = [r for r in store.rows() if r["cell"] == CELL]
    ok = {r["run"]: r["extra"] for r in rows if r["status"] == "ok"}
    errors = [r["run"] for r in rows if r["status"] != "ok"]
    claim_ids = list(TMAT_CLAIMS)
    fractions = {}
    for cid in claim_ids:
        verdicts = [m["claims"].get(cid) for m in ok.values()]
        n = len(verdicts)
        k = sum(v == "reproduced" for v in verdicts)
        k_not = sum(v == "not reproduced" for v in verdicts)
        needed = [m["runs_needed"].get(cid) for m in ok.values()
                  if m["claims"].get(cid) == "inconclusive"]
        finite = [r for r in needed if r]
        fractions[cid] = {"models": n, "reproduced": k, "not_reproduced": k_not,
                          "inconclusive": n - k - k_not,
                          "fraction": k / n if n else float("nan"), "ci95": _wilson(k, n),
                          "inconclusive_share": (n - k - k_not) / n if n else float("nan"),
                          "runs_needed_median": (float(np.median(finite)) if finite else None),
                          "runs_needed_unbounded": len(needed) - len(finite),
                          "statement": TMAT_CLAIMS[cid].statement}
    gaps = [s["gap"] for m in ok.values() for s in m["sarsop"]]
    doc: dict[str, Any] = {
        "spec": spec.as_dict(), "models_expected": spec.models, "models_done": len(ok),
        "models_failed": errors, "claims": fractions,
        "sarsop_gap": ({"median": float(np.median(gaps)), "p90": float(np.quantile(gaps, 0.9)),
                        "max": float(np.max(gaps)),
                        "timeouts": sum(s["stopped_by"] == "timeout" for m in ok.values()
                                        for s in m["sarsop"]), "solves": len(gaps)}
                       if gaps else None),
        "mean_model_s": float(np.mean([m["elapsed_s"] for m in ok.values()])) if ok else None,
        "pairing": pairing_summary(ok.values()), "power": power_summary(ok.values(), spec),
        "sobol": None}
    if len(ok) == spec.models:
        doc["sobol"] = sobol_indices(spec, ok, claim_ids)
    return doc


def pairing_summary(models: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Per pair of policies and outcome, over the models' partially observed P_o (at P_o 1
    the belief policies act alike): the median and 90th percentile of the share of runs on
    which the two cells disagree (discordance), and of the share two independent samples
    with the same rates would; the paired tests' standard error scales with the first, the
    unpaired ones' with the second."""
    acc: dict[str, dict[str, list[float]]] = {}
    for m in models:
        for row in m.get("discordance", ()):
            if row["p_obs"] >= 1.0:
                continue
            for pair, d in row.items():
                if pair == "p_obs":
                    continue
                for k, v in d.items():
                    acc.setdefault(pair, {}).setdefault(k, []).append(v)
    return {pair: {k: {"median": float(np.median(v)), "p90": float(np.quantile(v, 0.9)),
                       "cells": len(v)} for k, v in d.items()} for pair, d in acc.items()}


def power_summary(models: Iterable[Mapping[str, Any]], spec: RobustnessSpec
                  ) -> dict[str, Any]:
    """Per claim and kind of part (TOST, non-inferiority): how many parts the models' cells
    held, whether they were paired, the share with the ledger's power at this
    ``runs_per_cell``, and the median and 90th percentile of the runs per cell they need."""
    acc: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for m in models:
        for cid, parts in m.get("power", {}).items():
            for part in parts:
                acc.setdefault((cid, str(part["test"])), []).append(part)
    out = []
    for (cid, test), parts in acc.items():
        need = [p["runs_needed"] for p in parts if p["runs_needed"] is not None]
        out.append({"claim": cid, "test": test, "parts": len(parts),
                    "paired": sum(bool(p["paired"]) for p in parts),
                    "powered": sum(p["power"] >= POWER for p in parts) / len(parts),
                    "runs_needed_median": float(np.median(need)) if need else None,
                    "runs_needed_p90": float(np.quantile(need, 0.9)) if need else None,
                    "runs_per_cell": spec.runs_per_cell})
    return {"parts": out}


def pilot(spec: RobustnessSpec, *, models: int = 10, runs_per_cell: int = 400
          ) -> dict[str, Any]:
    """How many runs per cell the study needs: ``models`` design points spread evenly over the
    design, each evaluated as in the sweep at ``runs_per_cell``; the power of their
    equivalence and non-inferiority parts (:func:`power_summary`), the discordance of their
    paired cells (:func:`pairing_summary`) and, per claim, the 90th percentile over the models
    of the runs per cell its parts need (the largest of a model's parts: a claim needs every
    part)."""
    s = replace(spec, runs_per_cell=runs_per_cell)
    base = _base_data(s)
    z = s.samples()
    rows = [evaluate_model(s, base, s.values(z[i]), seed=s.run_seed(z[i]))
            for i in np.linspace(0, s.models - 1, models).round().astype(int)]
    per_claim: dict[str, list[float]] = {}
    for m in rows:
        for cid, parts in m["power"].items():
            need = [p["runs_needed"] for p in parts]
            per_claim.setdefault(cid, []).append(math.inf if None in need else max(need))
    return {"models": models, "runs_per_cell": runs_per_cell,
            "power": power_summary(rows, s), "pairing": pairing_summary(rows),
            "runs_needed_p90": {c: float(np.quantile(v, 0.9)) for c, v in per_claim.items()},
            "mean_model_s": float(np.mean([m["elapsed_s"] for m in rows]))}


def sobol_indices(spec: RobustnessSpec, models: Mapping[int, Mapping[str, Any]],
                  claim_ids: Sequence[str]) -> dict[str, Any]:
    """First-order and total Sobol indices (SALib, Saltelli's estimators, 95 % bootstrap
    half-widths) of every output and of every claim's verdict indicator."""
    sobol_analyze = _salib("analyze")

    problem = spec.problem()
    order = range(spec.models)
    targets = {f"output.{k}": np.array([models[i]["outputs"][k] for i in order])
               for k in OUTPUTS}
    targets.update({f"claim.{c}": np.array([float(models[i]["claims"].get(c) == "reproduced")
                                            for i in order]) for c in claim_ids})
    out: dict[str, dict[str, Any] | None] = {}
    for name, y in targets.items():
        if not np.all(np.isfinite(y)):
            out[name] = None
            continue
        if np.ptp(y) == 0.0:  # constant: no parameter matters
            zeros = [0.0] * problem["num_vars"]
            out[name] = {"S1": zeros, "ST": zeros, "S1_conf": zeros, "ST_conf": zeros,
                         "constant": float(y[0])}
            continue
        # 1000 bootstrap resamples (the intervals decide the heat map's marks); SALib leaves a
        # seed of 0 unseeded, hence at least 1
        r = sobol_analyze.analyze(problem, y, calc_second_order=False, num_resamples=1000,
                                  seed=max(1, named(spec.seed, "robustness",
                                                    "bootstrap").integer(32)))
        out[name] = {k: [float(v) for v in r[k]] for k in ("S1", "ST", "S1_conf", "ST_conf")}
    for ind in out.values():
        if ind is not None:
            ind["floor"] = noise_floor(ind, problem["names"].index(NOISE))
    return {"parameters": problem["names"], "noise": NOISE, "indices": out}


def noise_floor(ind: Mapping[str, Sequence[float]], j: int) -> float:
    """The level a total index reaches from Monte Carlo noise alone: the upper end of the 95 %
    bootstrap interval of the :data:`NOISE` dummy's total index (``j``: its column), at least
    0. The dummy changes nothing but the seed of the runs, so its index is the share of the
    target's variance the runs' noise explains; a parameter whose index is not above it
    decides the target no more than the seed does."""
    return max(0.0, float(ind["ST"][j]) + float(ind["ST_conf"][j]))


def below_floor(ind: Mapping[str, Any]) -> list[bool]:
    """Per column of the design: is the total index at or below the noise floor?"""
    return [float(v) <= ind["floor"] for v in ind["ST"]]


def resolved(ind: Mapping[str, Any]) -> list[bool]:
    """Per column of the design: does the total index's 95 % bootstrap interval lie above the
    noise floor (the index is told apart from the runs' noise at this many base samples)?"""
    return [float(v) - float(c) > ind["floor"] for v, c in zip(ind["ST"], ind["ST_conf"],
                                                                 strict=True)]


# -- report ------------------------------------------------------------------------------------

def markdown(doc: Mapping[str, Any]) -> str:
    """The result as Markdown: the claims' fractions, the SARSOP gaps, the Sobol tables."""
    lines = [f"Models: {doc['models_done']} of {doc['models_expected']} evaluated"
             + (f", {len(doc['models_failed'])} raised" if doc["models_failed"] else "") + ".",
             "", "| claim | holds in | 95 % interval | not reproduced | inconclusive | "
                 "median runs needed |",
             "|---|---:|---|---:|---:|---:|"]
    for cid, f in doc["claims"].items():
        share = f.get("inconclusive_share", f["inconclusive"] / f["models"] if f["models"]
                      else float("nan"))
        need = f.get("runs_needed_median")
        need_txt = "-" if need is None else f"{need:.0f}"
        if f.get("runs_needed_unbounded"):
            need_txt += f" ({f['runs_needed_unbounded']} unbounded)"
        lines.append(f"| `{cid}`: {f['statement']} | {f['reproduced']}/{f['models']} "
                     f"({f['fraction']:.0%}) | [{f['ci95'][0]:.2f}, {f['ci95'][1]:.2f}] | "
                     f"{f['not_reproduced']} | {f['inconclusive']} ({share:.0%}) | "
                     f"{need_txt} |")
    lines += ["", "Median runs needed: over the models where the claim is inconclusive, the runs "
                  "per cell the ledger says would settle it (unbounded: no finite number would, "
                  "the estimate sits on a margin)."]
    pw = (doc.get("power") or {}).get("parts")
    if pw:
        lines += ["", f"Power of the equivalence and non-inferiority parts at "
                      f"{pw[0]['runs_per_cell']} runs per cell (paired: the two cells' runs "
                      "compared run by run):", "",
                  "| claim | test | parts | paired | with power >= 0.8 | runs needed: median | "
                  "90th percentile |", "|---|---|---:|---:|---:|---:|---:|"]
        for r in pw:
            med, p90 = r["runs_needed_median"], r["runs_needed_p90"]
            lines.append(f"| `{r['claim']}` | {r['test']} | {r['parts']} | {r['paired']} | "
                         f"{r['powered']:.0%} | {'-' if med is None else f'{med:.0f}'} | "
                         f"{'-' if p90 is None else f'{p90:.0f}'} |")
    pairing = doc.get("pairing")
    if pairing:
        lines += ["", "Discordance of paired cells (P_o < 1: share of runs on which the two "
                      "policies' outcomes differ, against the share for independent samples "
                      "with the same rates), median [90th percentile] over the cells:", "",
                  "| policies | completion | independent | safety | independent |",
                  "|---|---:|---:|---:|---:|"]
        for pair, d in pairing.items():
            row = [f"{d[k]['median']:.3f} [{d[k]['p90']:.3f}]"
                   for k in ("completion", "completion_independent", "safety",
                             "safety_independent")]
            lines.append(f"| {pair} | " + " | ".join(row) + " |")
    g = doc.get("sarsop_gap")
    if g:
        lines += ["", f"SARSOP at b0 ({g['solves']} solves): gap median {g['median']:.3g}, "
                      f"90th percentile {g['p90']:.3g}, max {g['max']:.3g}; "
                      f"{g['timeouts']} stopped by the time budget."]
    sob = doc.get("sobol")
    if sob is None:
        lines += ["", "Sobol indices: not computed (they need every model of the design; "
                      "rerun the same command to resume the sweep)."]
        return "\n".join(lines) + "\n"
    names = sob["parameters"]
    noise = sob.get("noise")
    lines += ["", "Total Sobol index +- its 95 % bootstrap half-width (first-order index in "
                  "brackets) of each output, for the parameters with a total index >= 0.05 in "
                  "any output" + (f", and the dummy `{noise}` (its index is the noise floor, "
                                  "last row)" if noise else "") + ":", ""]
    keep = [j for j, name in enumerate(names)
            if name == noise or any(sob["indices"][f"output.{o}"]
                                    and sob["indices"][f"output.{o}"]["ST"][j] >= 0.05
                                    for o in OUTPUTS)]
    lines.append("| parameter | " + " | ".join(OUTPUTS) + " |")
    lines.append("|---|" + "---:|" * len(OUTPUTS))
    for j in keep:
        cells = []
        for o in OUTPUTS:
            ind = sob["indices"][f"output.{o}"]
            cells.append("-" if ind is None else
                         f"{ind['ST'][j]:.2f} +- {ind['ST_conf'][j]:.2f} ({ind['S1'][j]:.2f})")
        lines.append(f"| `{names[j]}` | " + " | ".join(cells) + " |")
    claims = [k for k in sob["indices"] if k.startswith("claim.") and sob["indices"][k]
              and "floor" in sob["indices"][k]]
    if claims:
        lines += ["", "Noise floor of each claim's verdict (the upper end of the 95 % bootstrap "
                      "interval of the run seed's total index) and the parameters whose total "
                      "index lies above it (+- its 95 % bootstrap half-width; in bold when the "
                      "whole interval lies above the floor):",
                  "", "| claim | noise floor | parameters above the floor |", "|---|---:|---|"]
        for k in claims:
            ind = sob["indices"][k]
            sure = resolved(ind)
            above = sorted(((ind["ST"][j], j) for j, b in enumerate(below_floor(ind))
                            if not b and names[j] != noise), reverse=True)
            txt = ", ".join((f"**`{names[j]}` {v:.2f} +- {ind['ST_conf'][j]:.2f}**" if sure[j]
                             else f"`{names[j]}` {v:.2f} +- {ind['ST_conf'][j]:.2f}")
                            for v, j in above) or "none"
            lines.append(f"| `{k.removeprefix('claim.')}` | {ind['floor']:.2f} | {txt} |")
    return "\n".join(lines) + "\n"


def write_report(spec: RobustnessSpec, out_dir: str | Path) -> dict[str, Any]:
    """Analyse and write ``robustness.json`` and ``robustness.md`` into ``out_dir``; returns
    the document, from which :func:`uascma.report.robustness.write_figures` draws
    ``heatmap.png`` and ``sobol.png`` (``uascma robustness`` does)."""
    out = Path(out_dir)
    doc = analyse(spec, out)
    atomic_write_json(out / "robustness.json", doc)
    atomic_write_text(out / "robustness.md", markdown(doc))
    return doc


def claims_at_config(spec: RobustnessSpec, config: str | Path | None, *,
                     runs_per_cell: int | None = None, sarsop_timeout_s: float | None = None,
                     p_obs: tuple[float, ...] | None = None, steps: int | None = None,
                     sarsop_precision: float | None = None) -> dict[str, Any]:
    """The transition-matrix claims of one config (its own numbers, nothing sampled), evaluated
    exactly as each model of the sweep is, optionally at other sizes (runs, steps, the figure's
    P_o, the SARSOP budget; more runs apply to every cell, the P_MinMax cells too): the ledger's
    transition-matrix part for that config. ``fit_targets`` lists the claims the config was
    fitted to (``ModelConfig.fit_targets``)."""

    path = default_config_path() if config is None else resolve_config_path(config)
    cfg = load_model_config(path)
    base = read_toml(path)
    s = replace(spec, runs_per_cell=runs_per_cell or spec.runs_per_cell,
                pminmax_runs_per_cell=None if runs_per_cell else spec.pminmax_runs_per_cell,
                sarsop_timeout_s=sarsop_timeout_s or spec.sarsop_timeout_s,
                p_obs=tuple(p_obs) if p_obs else spec.p_obs, steps=steps or spec.steps,
                sarsop_precision=sarsop_precision or spec.sarsop_precision)
    out = evaluate_model(s, base, open_params.parameter_values(base))
    out["config"] = str(path)
    out["config_name"] = cfg.name
    out["fit_targets"] = list(cfg.fit_targets)
    out["statements"] = {k: TMAT_CLAIMS[k].statement for k in out["claims"]}
    out["settings"] = {"runs_per_cell": s.runs_per_cell, "pminmax_runs_per_cell": s.pminmax_runs,
                       "sarsop_timeout_s": s.sarsop_timeout_s,
                       "battery": s.battery, "p_obs": list(s.p_obs),
                       "pminmax_p_obs": list(s.pminmax_p_obs), "steps": s.steps,
                       "seed": s.seed, "sarsop_precision": s.sarsop_precision}
    return out
