"""Inferring the open numbers of the model from the paper's own evidence (its "fingerprints").

The paper leaves the numbers of :data:`uascma.model.open_params.OPEN_PARAMETERS` open but
publishes consequences of them. :func:`fingerprints` measures those consequences for a config,
:func:`objective` turns them into one number, and :func:`fit` searches the open parameters with
``scipy.optimize.differential_evolution`` inside the bounds of :data:`FIT_BOUNDS`.

**The fingerprints** (each a residual; docs/fit.md shows them per config):

- ``pmm.mean``, ``pmm.std``, ``pmm.min``: P_MinMax (paper Eq. 10) of the MAP MDP over the paper's
  design, 5000 runs per battery health and ``P_o`` in {1.0, 0.9, 0.8, 0.6}, 100 steps; the paper
  reports mean 0.991, std 0.031, min 0.5073 ("Policy Evaluation using Transition Matrix
  Simulations"). Residuals ``(mean - 0.991) / 0.002``, ``(std - 0.031) / 0.005`` and the distance
  of the min outside [0.45, 0.58] over 0.03. Inside the objective the runs per cell are fewer
  and every cell has a fixed seed (common random numbers: two parameter vectors meet the same
  uniforms, so the objective is a deterministic function of the parameters).
- ``worked_example``: ``N|NF|MM0|G|RM0`` picks LandPract (paper "Optimal MDP Solution"), and its
  four Q-values keep paper.toml's order (the paper's figure of it is not in the source we have;
  paper.toml's order is LandPract > NoOp > LandASAP > Terminate). One unit per wrong pair.
- ``sensitivity``: the quadrant actions of the sensitivity figure (``uascma sensitivity``) for a
  healthy or spalling motor, every battery health, equal to paper.toml's (which the paper's
  text fixes: NoOp in the safe quadrant, LandPract in the hazardous quadrant with a good or medium
  battery and LandASAP with a poor one, a landing in the critical quadrant). One unit per cell.
- ``jam_lands``: the policies "aggressively execute emergency landing in scenarios where MM < 0,
  i.e. a single motor is about to fail or has already failed and RM > 0" (paper, "CMA Performance
  based on Battery Health"): ``N|JF|MM0|<BH>|RM1`` must pick LandPract or LandASAP, for every
  battery health. One unit per state.
- ``case_study``: the case study's decisions (spall found, NoOp; jam found, LandPract; the
  landing flown to touchdown): ``N|SF|MM1|G|RM1`` -> NoOp, ``N|JF|MM0|G|RM0`` -> LandPract,
  ``ELPract|JF|MM0|G|RM1`` and ``ELPract|JF|MM0|G|RM0`` not Terminate. One unit per state.
- ``shape``: qualitative results the transition-matrix model decides exactly (absorbing-chain
  propagation, :mod:`uascma.tmat.exact`, 100 steps from ``N|NF|MM1|<BH>|RM1``): the True MDP's
  completion falls with battery health (G > M > P), NoOp completes at least as much as the True
  MDP and is at most as safe, for every battery health. One unit per violated inequality.

NoOp's high-fidelity rates are a fingerprint of the high-fidelity simulator, not of this model
(NoOp reads no model), so they are outside the objective (docs/fit.md).

**The objective** is ``sum(residual**2)`` with weight 1 on the three P_MinMax residuals and 25
(per unit) on the discrete fingerprints, plus a weak prior ``0.2 sum(((z - z0) / (hi - lo))**2)``
in the search coordinates ``z`` (:func:`search_coordinates`: log10 of the rate for the
per-second probabilities, log10 increments for the ordered ones), which keeps the parameters the
fingerprints do not pin down at paper.toml's values instead of letting them drift.

**The orderings** of :data:`ORDERED_SEARCH` (a worse battery loses the margin at least as fast)
hold by construction: the search moves G's rate and non-negative log10 increments for M and P
(:func:`to_search`, :func:`from_search`). :func:`orderings` checks every ordering over battery
health of a config (``uascma fit check``).

**What the fit was fitted to** is written into the fitted config as ``[fit]`` (the fingerprints
and the ledger claims they are, :data:`FINGERPRINT_CLAIMS`), read as
``ModelConfig.fit_targets``; :func:`mark_fitted` shows those claims as ``fitted`` in the ledger
table of ``uascma fit claims``, never counted as reproduced. :func:`profile` says which fitted
numbers the targets pin down (``uascma fit profile``).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from uascma.configio import read_toml, read_toml_bytes
from uascma.errors import ModelFileError
from uascma.io import atomic_write_json, atomic_write_text, open_append, read_text
from uascma.model.config import (
    ModelConfig,
    default_config_path,
    parse_model_config,
    resolve_config_path,
)
from uascma.model.mdp import build_cma_mdp
from uascma.model.open_params import (
    OPEN_PARAMETERS,
    PARAMETER_INDEX,
    parameter_values,
    with_parameters,
)
from uascma.model.pomdp import build_cma_pomdp, initial_belief
from uascma.model.states import FEATURES, REGIONS
from uascma.policies.policies import MAPMDPPolicy
from uascma.pomdp.mdpsolvers import MDPPolicy, ValueIteration, explain_state
from uascma.progress import ProgressCallback, report
from uascma.tmat.exact import exact_outcomes
from uascma.tmat.simulator import TransitionMatrixSimulator

#: The paper's P_MinMax over 60 000 MAP MDP runs (section "Policy Evaluation using Transition
#: Matrix Simulations").
PAPER_PMM = {"mean": 0.991, "std": 0.031, "min": 0.5073}
#: The paper's design: P_o and battery health of the 12 cells, 5000 runs each, 100 steps.
PAPER_DESIGN_P_OBS: tuple[float, ...] = (1.0, 0.9, 0.8, 0.6)
PAPER_DESIGN_RUNS = 5000
PAPER_STEPS = 100
#: Band the fit aims the pooled minimum at (inside the target [0.40, 0.62]).
MIN_BAND = (0.45, 0.58)

WORKED_EXAMPLE = "N|NF|MM0|G|RM0"
LANDINGS = ("LandPract", "LandASAP")

#: The parameters the search moves and their bounds; ``log`` bounds are searched in log10.
#: Each range lies inside the plausible range ``configs/robustness.toml`` gives the number with
#: its reason (so both shipped configs lie inside the robustness sweep's ranges;
#: ``tests/test_fit.py`` checks it), and the upper bounds of an ordered triple
#: (:data:`ORDERED_SEARCH`) do not fall from G to P. The other open parameters stay at the base
#: config's values (the local sensitivity in docs/fit.md shows the fingerprints are flat or
#: nearly flat in them).
FIT_BOUNDS: dict[str, tuple[float, float, bool]] = {
    "rm.noop.loss.G": (1e-6, 1e-3, True),
    "rm.noop.loss.M": (5e-6, 3e-3, True),
    "rm.noop.loss.P": (1e-5, 1e-2, True),
    "rm.noop.jam_loss.G": (5e-3, 0.5, True),
    "rm.noop.jam_loss.M": (5e-3, 0.7, True),
    "rm.noop.jam_loss.P": (5e-3, 0.9, True),
    "rm.noop.recover": (1e-4, 0.05, True),
    "mm.landpract.sf_regain": (0.1, 0.8, False),
    "mm.landasap.sf_regain": (0.6, 0.95, False),
    "completion.N": (1 / 500, 1 / 70, True),
    "completion.ELPract": (1 / 180, 0.0333, True),
    "completion.ELASAP": (1 / 90, 1 / 15, True),
    "cf.jam.N": (1e-4, 0.05, True),
    "cf.jam.landing": (1e-4, 0.01, True),
    "discount": (0.9, 0.99, False),
}

#: Which claims of the claims ledger each fingerprint is: a claim listed here reads the same
#: data the fingerprint does (the solved MDP's decisions, the MAP MDP's P_MinMax over the
#: paper's transition-matrix design), so a config fitted to the fingerprint meets the claim by
#: construction and the claim is no evidence for that config. ``uascma fit run`` writes the
#: union into the fitted config's ``[fit] targets`` (``ModelConfig.fit_targets``).
#:
#: - ``jam_lands`` and ``sensitivity`` together decide ``mdp.land-when-motor-lost`` (JF and SF
#:   with MM0 and RM1; the SF states are the sensitivity grid's critical quadrant).
#: - ``case_study`` checks the case study's decisions at the states its flight passes through;
#:   ``case.sequence`` also reads the flight's timeline and landing (high-fidelity), which no
#:   model number sets, but its first contingency action is the fitted decision, so it counts
#:   as a target.
#: - ``shape`` reads the transition-matrix model exactly (absorbing chain): the True MDP's
#:   completion falls with battery health, NoOp completes at least as much and is at most as
#:   safe. The ledger's claims of that shape (``hifi.completion-falls-with-battery``,
#:   ``hifi.true-below-noop``, ``hifi.noop-completes-most``, ``hifi.noop-least-safe``) are
#:   decided on high-fidelity flights, data the fit never saw, and no transition-matrix claim
#:   reads these inequalities, so ``shape`` is a constraint of the fit and no claim's target.
FINGERPRINT_CLAIMS: dict[str, tuple[str, ...]] = {
    "pmm.mean": ("tmat.pminmax-mean",),
    "pmm.std": ("tmat.pminmax-std",),
    "pmm.min": ("tmat.pminmax-min",),
    "worked_example": ("mdp.worked-example",),
    "sensitivity": ("mdp.sensitivity-quadrants", "mdp.land-when-motor-lost"),
    "jam_lands": ("mdp.land-when-motor-lost",),
    "case_study": ("case.sequence",),
    "shape": (),
}


def fit_targets(fingerprint_names: Sequence[str] | None = None) -> list[str]:
    """The claim ids the fingerprints ``fingerprint_names`` (all when ``None``) are, each once,
    in :data:`FINGERPRINT_CLAIMS` order."""
    names = list(FINGERPRINT_CLAIMS) if fingerprint_names is None else fingerprint_names
    out: list[str] = []
    for n in names:
        for cid in FINGERPRINT_CLAIMS[n]:
            if cid not in out:
                out.append(cid)
    return out


DISCRETE_WEIGHT = 25.0
PRIOR_WEIGHT = 0.2


@dataclass(frozen=True)
class FingerprintSettings:
    """How the P_MinMax fingerprint is simulated."""

    runs_per_cell: int = PAPER_DESIGN_RUNS
    steps: int = PAPER_STEPS
    seed: int = 0
    p_obs: tuple[float, ...] = PAPER_DESIGN_P_OBS
    batteries: tuple[str, ...] = ("G", "M", "P")


@dataclass
class Fingerprints:
    """What a config shows of each fingerprint, and its residuals."""

    p_minmax: dict[str, float]
    worked_example: list[dict]
    sensitivity: dict[str, str]
    sensitivity_mismatches: list[str]
    jam_actions: dict[str, str]
    case_study: dict[str, str]
    case_study_mismatches: list[str]
    shape: dict[str, dict[str, float]]
    shape_violations: list[str]
    residuals: dict[str, float] = field(default_factory=dict)
    #: per ``N|JF|MM0|<BH>|RM1``: the best landing's Q-value minus NoOp's (how firmly the
    #: ``jam_lands`` fingerprint is met; the residual counts only the sign)
    jam_margins: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON-ready values (``uascma fit check --json``)."""
        return {k: getattr(self, k) for k in (
            "p_minmax", "worked_example", "sensitivity", "sensitivity_mismatches", "jam_actions",
            "case_study", "case_study_mismatches", "shape", "shape_violations", "residuals",
            "jam_margins")}


def _policy(config: ModelConfig) -> tuple[Any, MDPPolicy]:
    mdp = build_cma_mdp(config, check=False)
    return mdp, ValueIteration().solve(mdp)


def _reference_policy() -> MDPPolicy:
    global _REFERENCE
    if _REFERENCE is None:
        _REFERENCE = _policy(parse_model_config(read_toml(default_config_path())))[1]
    return _REFERENCE


_REFERENCE: MDPPolicy | None = None


def q_order(mdp, policy: MDPPolicy, state: str) -> list[dict]:
    """The available actions of ``state``, best Q-value first."""

    return explain_state(policy, mdp.available, state)


def pooled_p_minmax(config: ModelConfig, policy: MDPPolicy,
                    settings: FingerprintSettings) -> tuple[dict[str, float], np.ndarray]:
    """P_MinMax of the MAP MDP pooled over the design's cells; also every run's value."""

    values = []
    map_policy = MAPMDPPolicy(policy)
    for p_obs in settings.p_obs:
        pomdp = build_cma_pomdp(config, p_obs=p_obs, battery="G", check=False)
        for bh in settings.batteries:
            cell = replace(pomdp, initial_belief=initial_belief(config, bh))
            records = TransitionMatrixSimulator(cell).simulate(
                map_policy, runs=settings.runs_per_cell, steps=settings.steps,
                seed=settings.seed, batch_size=20_000)
            values.append(records.p_minmax)
    pmm = np.concatenate(values)
    return ({"runs": int(pmm.size), "mean": float(pmm.mean()),
             "std": float(pmm.std(ddof=1)), "min": float(pmm.min())}, pmm)


def _exact_shape(mdp, policy: MDPPolicy, config: ModelConfig, steps: int) -> dict:
    noop = np.zeros(mdp.n_states, dtype=np.int64)
    out = {}
    for bh in FEATURES["BH"]:
        b0 = initial_belief(config, bh)
        t = exact_outcomes(mdp, policy.actions, b0, steps)
        n = exact_outcomes(mdp, noop, b0, steps)
        out[bh] = {"true_mdp_completion": t.completed_original, "true_mdp_safety": 1 - t.failed,
                   "noop_completion": n.completed_original, "noop_safety": 1 - n.failed}
    return out


def fingerprints(config: ModelConfig, settings: FingerprintSettings | None = None
                 ) -> Fingerprints:
    """Measure every fingerprint of ``config`` (see the module docstring)."""
    settings = FingerprintSettings() if settings is None else settings
    mdp, policy = _policy(config)
    reference = _reference_policy()
    pmm, _ = pooled_p_minmax(config, policy, settings)

    worked = q_order(mdp, policy, WORKED_EXAMPLE)
    ref_order = [r["action"] for r in q_order(mdp, reference, WORKED_EXAMPLE)]
    order = [r["action"] for r in worked]
    inversions = sum(1 for i in range(len(order)) for j in range(i + 1, len(order))
                     if ref_order.index(order[i]) > ref_order.index(order[j]))
    worked_res = inversions + (0 if order[0] == "LandPract" else 1)

    grid, mismatches = {}, []
    for bh in FEATURES["BH"]:
        for mh in ("NF", "SF"):
            for mm, rm in REGIONS:
                s = f"N|{mh}|{mm}|{bh}|{rm}"
                grid[s] = policy.action_name(s)
                if grid[s] != reference.action_name(s):
                    mismatches.append(s)
    jam = {f"N|JF|MM0|{bh}|RM1": policy.action_name(f"N|JF|MM0|{bh}|RM1")
           for bh in FEATURES["BH"]}
    jam_res = sum(1 for a in jam.values() if a not in LANDINGS)
    jam_margins = {}
    for s in jam:
        q = {r["action"]: r["q_value"] for r in q_order(mdp, policy, s)}
        jam_margins[s] = max(q[a] for a in LANDINGS if a in q) - q["NoOp"]

    case_expect = {"N|SF|MM1|G|RM1": ("NoOp",), "N|JF|MM0|G|RM0": ("LandPract",),
                   "ELPract|JF|MM0|G|RM1": ("NoOp", "LandASAP"),
                   "ELPract|JF|MM0|G|RM0": ("NoOp", "LandASAP")}
    case = {s: policy.action_name(s) for s in case_expect}
    case_bad = [s for s, a in case.items() if a not in case_expect[s]]

    shape = _exact_shape(mdp, policy, config, settings.steps)
    violations = []
    c = {bh: shape[bh]["true_mdp_completion"] for bh in shape}
    if not c["G"] > c["M"]:
        violations.append("true-mdp completion G > M")
    if not c["M"] > c["P"]:
        violations.append("true-mdp completion M > P")
    for bh, v in shape.items():
        if v["noop_completion"] < v["true_mdp_completion"] - 1e-12:
            violations.append(f"noop completes at least as much as true-mdp ({bh})")
        if v["noop_safety"] > v["true_mdp_safety"] + 1e-12:
            violations.append(f"noop at most as safe as true-mdp ({bh})")

    lo, hi = MIN_BAND
    residuals = {
        "pmm.mean": (pmm["mean"] - PAPER_PMM["mean"]) / 0.002,
        "pmm.std": (pmm["std"] - PAPER_PMM["std"]) / 0.005,
        "pmm.min": max(lo - pmm["min"], pmm["min"] - hi, 0.0) / 0.03,
        "worked_example": float(worked_res),
        "sensitivity": float(len(mismatches)),
        "jam_lands": float(jam_res),
        "case_study": float(len(case_bad)),
        "shape": float(len(violations)),
    }
    return Fingerprints(pmm, worked, grid, mismatches, jam, case, case_bad, shape, violations,
                        residuals, jam_margins)


def objective_value(residuals: Mapping[str, float]) -> float:
    """``sum(residual**2)``, the discrete fingerprints weighted (see the module docstring)."""
    total = 0.0
    for k, r in residuals.items():
        w = 1.0 if k.startswith("pmm.") else DISCRETE_WEIGHT
        total += w * r * r
    return total


#: The orderings of the paper's model that the search keeps by construction: each triple is
#: one number per battery health, good to poor, and a worse battery loses the reachability
#: margin at least as fast (under NoOp, with a nominal or spalling motor and after a jam): the
#: fitted value of G <= M <= P. The search does not move G, M and P but G's value and two
#: non-negative log10 increments, ``log10(M / G)`` and ``log10(P / M)`` (:func:`to_search`,
#: :func:`from_search`), so every point it can reach is ordered.
ORDERED_SEARCH: tuple[tuple[str, str, str], ...] = (
    ("rm.noop.loss.G", "rm.noop.loss.M", "rm.noop.loss.P"),
    ("rm.noop.jam_loss.G", "rm.noop.jam_loss.M", "rm.noop.jam_loss.P"),
)
#: Every ordering over battery health :func:`orderings` checks (``fit check`` reports them):
#: the searched ones above (``"increasing"``: a worse battery loses the margin faster) and the
#: probabilities of regaining the margin on replanning a landing, which the search holds at the
#: base config's values (``"decreasing"``: a worse battery regains it less often).
ORDERINGS: tuple[tuple[str, tuple[str, str, str]], ...] = (
    *(("increasing", t) for t in ORDERED_SEARCH),
    *(("decreasing", (f"rm.{plan}.{kind}.G", f"rm.{plan}.{kind}.M", f"rm.{plan}.{kind}.P"))
      for plan in ("landpract", "landasap") for kind in ("regain", "jam_regain")),
)

_PREVIOUS = {t[i]: t[i - 1] for t in ORDERED_SEARCH for i in (1, 2)}


def search_coordinates() -> list[str]:
    """What each coordinate of the search is, in :data:`FIT_BOUNDS` order: ``log10(name)``,
    ``name`` or, for M and P of an :data:`ORDERED_SEARCH` triple, ``log10(M / G)`` and
    ``log10(P / M)``."""
    out = []
    for name, (_lo, _hi, log) in FIT_BOUNDS.items():
        if name in _PREVIOUS:
            out.append(f"log10({name} / {_PREVIOUS[name]})")
        else:
            out.append(f"log10({name})" if log else name)
    return out


def z_bounds() -> list[tuple[float, float]]:
    """The search's bounds in its coordinates (:func:`search_coordinates`), in FIT_BOUNDS
    order; an increment runs from 0 to the widest ratio the two parameters' bounds allow."""
    out = []
    for name, (lo, hi, log) in FIT_BOUNDS.items():
        if name in _PREVIOUS:
            out.append((0.0, math.log10(hi / FIT_BOUNDS[_PREVIOUS[name]][0])))
        else:
            out.append((math.log10(lo), math.log10(hi)) if log else (lo, hi))
    return out


def from_search(z: Sequence[float] | np.ndarray) -> dict[str, float]:
    """Parameter values of a point of the search, each clipped into its FIT_BOUNDS range.

    For an ordered triple ``M = min(G 10**z_M, hi_M)`` and ``P = min(M 10**z_P, hi_P)``; with
    ``z_M, z_P >= 0`` and the upper bounds non-decreasing from G to P this gives G <= M <= P
    whatever the point."""
    out: dict[str, float] = {}
    for (name, (lo, hi, log)), v in zip(FIT_BOUNDS.items(), z, strict=True):
        if name in _PREVIOUS:
            x = out[_PREVIOUS[name]] * 10.0 ** float(v)
        else:
            x = 10.0 ** float(v) if log else float(v)
        out[name] = float(min(max(x, lo), hi))
    return out


def to_search(values: Mapping[str, float]) -> np.ndarray:
    """The search coordinates of parameter values (the inverse of :func:`from_search` for
    values inside their bounds that keep the orderings; an unordered value gives a negative
    increment, outside :func:`z_bounds`)."""
    z = []
    for name, (_lo, _hi, log) in FIT_BOUNDS.items():
        v = float(values[name])
        if name in _PREVIOUS:
            z.append(math.log10(v / float(values[_PREVIOUS[name]])))
        else:
            z.append(math.log10(v) if log else v)
    return np.array(z)


def orderings(data: Mapping[str, Any]) -> list[dict]:
    """Every ordering of :data:`ORDERINGS` at a config mapping: its parameters, their values,
    whether it holds (``fit check`` prints them; the shipped paper-fit.toml keeps them all)."""
    values = parameter_values(data)
    out = []
    for direction, names in ORDERINGS:
        v = [values[n] for n in names]
        holds = v[0] <= v[1] <= v[2] if direction == "increasing" else v[0] >= v[1] >= v[2]
        sign = " <= " if direction == "increasing" else " >= "
        out.append({"ordering": sign.join(names), "direction": direction,
                    "values": dict(zip(names, v, strict=True)), "holds": bool(holds),
                    "searched": names[0] in FIT_BOUNDS})
    return out


class Objective:
    """The fit's objective over the search coordinates ``z`` (one per :data:`FIT_BOUNDS` key).

    Every evaluation is appended to ``log_path`` (JSON lines) when given, and an evaluation
    already in it is read back instead of simulated, so a killed fit resumes where it stopped
    (the search is deterministic for a seed, so it asks for the same points again).
    """

    def __init__(self, base: Mapping[str, Any], settings: FingerprintSettings,
                 log_path: Path | None = None):
        self.base = base
        self.settings = settings
        self.names = list(FIT_BOUNDS)
        bounds = z_bounds()
        # the base point, moved into the search's box if it breaks an ordering or a bound
        self.z0 = np.array([min(max(v, lo), hi) for v, (lo, hi) in
                            zip(to_search(parameter_values(base)), bounds, strict=True)])
        self.span = np.array([hi - lo for lo, hi in bounds])
        self.log_path = log_path
        self.cache: dict[str, dict] = {}
        self.evaluations = 0
        if log_path is not None and log_path.exists():
            text = read_text(log_path, what="evaluation log", error=ModelFileError)
            for line in text.splitlines():
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:  # a line cut by a kill: recomputed
                    continue
                self.cache[rec["key"]] = rec

    def values(self, z: Sequence[float] | np.ndarray) -> dict[str, float]:
        """Parameter values of a point of the search (:func:`from_search`)."""
        return from_search(z)

    def config(self, z: Sequence[float] | np.ndarray) -> ModelConfig:
        """The validated model config of a point of the search."""
        return parse_model_config(with_parameters(self.base, self.values(z)), path="<fit>")

    def prior(self, z: Sequence[float] | np.ndarray) -> float:
        """The weak prior's penalty: squared distance from the base config, per full range."""
        return float(PRIOR_WEIGHT * np.sum(((np.asarray(z) - self.z0) / self.span) ** 2))

    def evaluate(self, z: Sequence[float] | np.ndarray) -> dict[str, Any]:
        """Fingerprints, residuals and objective of a point (from the log when it has it)."""
        key = json.dumps([round(float(v), 12) for v in z])
        if key in self.cache:
            return self.cache[key]
        fp = fingerprints(self.config(z), self.settings)
        rec: dict[str, Any] = {"key": key, "values": self.values(z), "residuals": fp.residuals,
               "p_minmax": fp.p_minmax, "objective": objective_value(fp.residuals),
               "prior": self.prior(z)}
        rec["total"] = rec["objective"] + rec["prior"]
        self.cache[key] = rec
        self.evaluations += 1
        if self.log_path is not None:  # never through a link, only onto a regular file
            with open_append(self.log_path) as fh:
                fh.write(json.dumps(rec) + "\n")
        return rec

    def __call__(self, z: np.ndarray) -> float:
        return float(self.evaluate(z)["total"])


@dataclass(frozen=True)
class FitSettings:
    """The search's settings (``uascma fit run``)."""

    runs_per_cell: int = 300
    popsize: int = 3
    maxiter: int = 10
    seed: int = 0


def fit(out_dir: str | Path, *, base_path: str | Path | None = None,
        settings: FitSettings | None = None,
        progress: ProgressCallback | None = None) -> dict:
    """Search the open parameters of :data:`FIT_BOUNDS` against the fingerprints.

    Writes ``out_dir/evaluations.jsonl`` (every evaluation, for resuming), ``out_dir/fit.json``
    (the best point, its residuals at the search's size and at the paper's size) and
    ``out_dir/paper-fit.toml``. Returns the content of ``fit.json``. ``progress``
    (:mod:`uascma.progress`): step ``fit``, one event per generation, the best point so far in
    its ``note``.
    """
    from scipy.optimize import differential_evolution

    settings = FitSettings() if settings is None else settings
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base_path = default_config_path() if base_path is None else resolve_config_path(base_path)
    base = read_toml(base_path)
    parse_model_config(base, path=str(base_path))
    fps = FingerprintSettings(runs_per_cell=settings.runs_per_cell, seed=settings.seed)
    obj = Objective(base, fps, out / "evaluations.jsonl")
    start = time.perf_counter()
    generation = [0]

    def callback(xk, convergence=None):
        generation[0] += 1
        best = obj.evaluate(xk)
        report(progress, "fit", generation[0], settings.maxiter, "generation",
               f"best {best['total']:.3f} (P_MinMax mean {best['p_minmax']['mean']:.4f}, "
               f"std {best['p_minmax']['std']:.4f}, min {best['p_minmax']['min']:.4f}); "
               f"{obj.evaluations} new evaluations, {time.perf_counter() - start:.0f} s")

    result = differential_evolution(
        obj, z_bounds(), x0=obj.z0, popsize=settings.popsize, maxiter=settings.maxiter,
        seed=settings.seed, polish=False, init="sobol", updating="immediate", tol=0.0,
        callback=callback)
    best = obj.evaluate(result.x)
    values = obj.values(result.x)
    doc = {"base": str(base_path), "settings": settings.__dict__, "search_runs_per_cell":
           settings.runs_per_cell, "values": values,
           "base_values": {n: parameter_values(base)[n] for n in values},
           "search": best, "evaluations": len(obj.cache),
           "elapsed_s": time.perf_counter() - start, "message": str(result.message)}
    atomic_write_json(out / "fit.json", doc)
    write_fit_config(base_path, values, out / "paper-fit.toml", doc)
    return doc


def fit_note(name: str) -> str:
    """What a fitted number was fitted to (the source comment of its row)."""
    targets = {
        "rm": "P_MinMax mean/std (0.991/0.031) and the jam -> landing fingerprint",
        "mm": "P_MinMax and the critical-quadrant landing actions",
        "completion": "P_MinMax, the worked example's Q-order and the results' shape",
        "cf": "the jam -> landing fingerprint (paper: land whether the motor is about to fail "
              "or has failed) and P_MinMax",
        "discount": "the worked example's Q-order, the sensitivity quadrants and the jam -> "
                    "landing fingerprint",
    }
    return targets[name.split(".")[0]]


def write_fit_config(base_path: Path, values: Mapping[str, float], out: Path,
                     doc: Mapping[str, Any]) -> Path:
    """Write the fitted config: the base config's text with each fitted row replaced and a
    ``# fitted`` comment on it naming what it was fitted to and the base value, the factors'
    ``source`` strings saying which of their rows were fitted. Validated before it is written."""
    import re

    base, raw = read_toml_bytes(base_path)  # a regular file, checked (uascma.configio)
    text = raw.decode("utf-8")
    text = text.replace('name = "paper"', 'name = "paper-fit"', 1)
    text = re.sub(r'^description = ".*"$',
                  'description = "The paper\'s CMA MDP with the open numbers fitted to the '
                  'paper\'s fingerprints (uascma fit; docs/fit.md)"', text, count=1, flags=re.M)
    header = ("# FITTED: this is paper.toml with the open numbers marked '# fitted' inferred from "
              "the paper's\n# fingerprints by `uascma fit run` (src/uascma/analysis/fit.py; "
              "docs/fit.md shows the objective,\n# the residual per fingerprint and which "
              "numbers the fingerprints leave undetermined).\n")
    text = header + text
    appended: dict[str, list[str]] = {}
    fitted_by_factor: dict[str, list[str]] = {}
    for name, value in values.items():
        p = PARAMETER_INDEX[name]
        old = p.value(base)
        note = f"# fitted (uascma fit) to {fit_note(name)}; paper.toml: {old:.6g}"
        if p.factor == "discount":
            text = re.sub(r"^(\[discount\]\nvalue = )[^\n]*", rf"\g<1>{value:.6g}  {note}", text,
                          count=1, flags=re.M)
            text = text.replace('source = """assumption: the paper does not give it.',
                                'source = """fitted (uascma fit, docs/fit.md) to '
                                f'{fit_note(name)}; paper.toml had {old:g}. Original reason: '
                                'assumption: the paper does not give it.', 1)
            continue
        fitted_by_factor.setdefault(p.factor, []).append(name)
        for key in p.rows:
            if p.child is None:
                row_text = f"{value:.6g}"
            else:
                other = {"RM0": "RM1", "RM1": "RM0", "MM0": "MM1", "MM1": "MM0"}[p.child]
                first, second = sorted([p.child, other])
                v6 = float(f"{value:.6g}")
                vals = {p.child: f"{v6:.6g}", other: f"{1.0 - v6:.15g}"}
                row_text = f"{{ {first} = {vals[first]}, {second} = {vals[second]} }}"
            line = f'"{key}" = {row_text}  {note}'
            pattern = re.compile(rf'^(?:"{re.escape(key)}"|{re.escape(key)}) = [^\n]*$', re.M)
            section = _section_span(text, p.factor)
            found = pattern.search(text, *section)
            if found:
                text = text[:found.start()] + line + text[found.end():]
            else:
                appended.setdefault(p.factor, []).append(line)
    for factor, lines in appended.items():
        _start, end = _section_span(text, factor)
        block = ("# rows added by the fit (they override the '*' rows above):\n"
                 + "\n".join(lines) + "\n")
        text = text[:end] + block + text[end:]
    for factor, names in fitted_by_factor.items():
        marker = f"[factors.{factor}]\nsource = \"\"\""
        text = text.replace(marker, marker + "FITTED rows (uascma fit, docs/fit.md): "
                            + ", ".join(names) + " (marked '# fitted' below). Original reason: ",
                            1)
    text = text.rstrip("\n") + "\n" + _fit_table()
    data = __import__("tomllib").loads(text)
    parse_model_config(data, path=str(out))
    got = parameter_values(data)
    for name, value in values.items():
        if not math.isclose(got[name], float(f"{value:.6g}"), rel_tol=1e-9, abs_tol=1e-15):
            raise RuntimeError(f"internal error: {name} written as {got[name]}, not {value}")
    return atomic_write_text(out, text)


def _fit_table() -> str:
    """The fitted config's ``[fit]`` table: the fingerprints and the ledger claims they are."""
    def items(xs: Sequence[str]) -> str:
        return "[" + ", ".join(json.dumps(x) for x in xs) + "]"

    return ("\n# What these numbers were fitted to (uascma.analysis.fit.FINGERPRINT_CLAIMS): the\n"
            "# claims listed are met by construction here, so they are never counted as\n"
            "# reproduced by this config.\n[fit]\n"
            f"fingerprints = {items(list(FINGERPRINT_CLAIMS))}\n"
            f"targets = {items(fit_targets())}\n")


def _section_span(text: str, factor: str) -> tuple[int, int]:
    """Character span of ``[factors.<factor>.rows]``'s rows: from the header to the end of its
    last row line (the blank line and comments before the next section stay outside)."""
    import re

    head = re.search(rf"^\[factors\.{factor}\.rows\]\n", text, re.M)
    if head is None:
        raise RuntimeError(f"internal error: no rows section for {factor}")
    nxt = re.search(r"^\[", text[head.end():], re.M)
    end = head.end() + (nxt.start() if nxt else len(text) - head.end())
    stop = head.end()
    for m in re.finditer(r"^[^#\s\n][^\n]*\n", text[head.end():end], re.M):
        stop = head.end() + m.end()
    return head.end(), stop


def _perturbed(name: str, value: float) -> list[float]:
    """The two neighbours of ``value`` the local sensitivity evaluates (see
    :func:`local_sensitivity`), inside the parameter's domain."""
    lo, hi = PARAMETER_INDEX[name].domain
    if name == "discount":
        steps = [value - 0.01, value + 0.01]
    elif name.startswith(("rm.land", "mm.landpract.sf_regain", "mm.landasap.sf_regain")):
        steps = [value - 0.05, value + 0.05]
    else:  # a per-second rate: halve and double it
        steps = [value / 2.0, value * 2.0] if value > 0 else [0.0, 1e-6]
    return [min(max(v, lo), min(hi, 1.0 - 1e-9) if hi >= 1.0 else hi) for v in steps]


def local_sensitivity(data: Mapping[str, Any], settings: FingerprintSettings,
                      progress: ProgressCallback | None = None) -> dict:
    """Identifiability at a config: each open parameter moved to its two neighbours (rates
    halved and doubled, probabilities of a replanned margin +- 0.05, the discount +- 0.01), all
    others held, with the same random numbers; the change of every residual and of the
    objective. A parameter whose moves change the objective by less than 0.05 and no discrete
    fingerprint is *flat*: the fingerprints do not pin it down. ``progress``
    (:mod:`uascma.progress`): step ``identifiability``, one event per parameter, its verdict in
    the ``note``."""

    base_fp = fingerprints(parse_model_config(data, path="<base>"), settings)
    base_obj = objective_value(base_fp.residuals)
    rows = []
    for i, p in enumerate(OPEN_PARAMETERS, 1):
        value = p.value(data)
        moves: list[dict[str, Any]] = []
        for v in _perturbed(p.name, value):
            fp = fingerprints(parse_model_config(with_parameters(data, {p.name: v}),
                                                 path="<move>"), settings)
            moves.append({"value": v, "objective": objective_value(fp.residuals),
                          "residuals": fp.residuals})
        d_obj = max(abs(m["objective"] - base_obj) for m in moves)
        discrete = sorted({k for m in moves for k, r in m["residuals"].items()
                           if not k.startswith("pmm.") and r != base_fp.residuals[k]})
        d_res = {k: max(abs(m["residuals"][k] - base_fp.residuals[k]) for m in moves)
                 for k in base_fp.residuals}
        verdict = ("pinned" if d_obj >= 1.0 or discrete else
                   "weak" if d_obj >= 0.05 else "flat")
        rows.append({"parameter": p.name, "value": value, "moves": moves,
                     "objective_change": d_obj, "residual_change": d_res,
                     "discrete_changed": discrete, "verdict": verdict})
        report(progress, "identifiability", i, len(OPEN_PARAMETERS), "parameter",
               f"{p.name}: {verdict} (objective change {d_obj:.3g})")
    return {"objective": base_obj, "residuals": base_fp.residuals,
            "p_minmax": base_fp.p_minmax, "parameters": rows}


# --- the ledger's transition-matrix claims of fitted configs (``uascma fit claims``) ----------

#: The verdict a fit target is shown with under the config fitted to it: the claim holds there
#: by construction, so it is no evidence and is never counted as reproduced.
FITTED = "fitted"


def mark_fitted(doc: Mapping[str, Any]) -> dict[str, Any]:
    """A ``claims_at_config`` document with each claim's shown verdict and the counts.

    A claim in the document's ``fit_targets`` shows ``fitted (would be: <verdict>)`` and counts
    as ``fitted``, not as reproduced; every other claim shows its verdict (an undecided one with
    the runs per cell that would decide it, from ``runs_needed``). Adds ``shown``
    (claim id -> text) and ``counts`` (``reproduced``, ``fitted``, ``claims``)."""
    from uascma.claims.decide import REPRODUCED

    targets = set(doc.get("fit_targets", ()))
    needed = doc.get("runs_needed", {})
    shown, reproduced, fitted = {}, 0, 0
    for cid, verdict in doc["claims"].items():
        if cid in needed and verdict != REPRODUCED:
            verdict = f"{verdict} (~{needed[cid]:,} runs per cell would settle it)"
        if cid in targets:
            shown[cid] = f"{FITTED} (would be: {verdict})"
            fitted += 1
        else:
            shown[cid] = verdict
            reproduced += verdict == REPRODUCED
    return {**doc, "shown": shown,
            "counts": {"reproduced": reproduced, "fitted": fitted, "claims": len(shown)}}


def claims_markdown(docs: Sequence[Mapping[str, Any]]) -> str:
    """The side-by-side Markdown table of :func:`mark_fitted` documents (docs/fit.md's "The
    ledger's transition-matrix claims, both configs"), with the reproduced count last."""
    names = [d["config_name"] for d in docs]
    lines = ["| claim | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for cid, statement in docs[0]["statements"].items():
        lines.append(f"| `{cid}`: {statement} | "
                     + " | ".join(d["shown"][cid] for d in docs) + " |")
    lines.append("| reproduced (fit targets not counted) | " + " | ".join(
        f"{d['counts']['reproduced']} of {d['counts']['claims'] - d['counts']['fitted']}"
        + (f" ({d['counts']['fitted']} fitted)" if d["counts"]["fitted"] else "")
        for d in docs) + " |")
    return "\n".join(lines) + "\n"


# --- what the targets pin down: the objective's profile (``uascma fit profile``) --------------

#: A fitted number is *pinned* on a side when the profile leaves the band (objective within
#: this many units of the profile's minimum) before that side's search bound.
PROFILE_BAND = 1.0
#: ... and *pinned* overall when, bounded on both sides, the targets leave it less than this
#: share of its search range (*loose* when more; :func:`profile`).
PINNED_SHARE = 0.5


def _profile_range(name: str, values: Mapping[str, float]) -> tuple[float, float]:
    """Where ``name`` may go with the others held: its search bounds, narrowed by the orderings
    of :data:`ORDERED_SEARCH` (G at most M, P at least M, M between them)."""
    lo, hi, _log = FIT_BOUNDS[name]
    for triple in ORDERED_SEARCH:
        if name in triple:
            i = triple.index(name)
            if i > 0:
                lo = max(lo, values[triple[i - 1]])
            if i < 2:
                hi = min(hi, values[triple[i + 1]])
    return lo, hi


def profile(data: Mapping[str, Any], settings: FingerprintSettings, *, points: int = 25,
            band: float = PROFILE_BAND, progress: ProgressCallback | None = None) -> dict:
    """The objective (:func:`objective_value`, the targets only, no prior) along each searched
    parameter of :data:`FIT_BOUNDS`, one at a time, the others at ``data``'s values.

    Each parameter is evaluated at ``points`` values evenly spaced (in log10 for the rates)
    over its search range narrowed by the orderings (:func:`_profile_range`), and at its own
    value. The values within ``band`` of the profile's minimum are the interval the targets
    allow: ``allowed`` is the run of values inside the band through the fitted value (through
    the profile's minimum if the fitted value is outside it, ``fitted_in_band`` false), its
    first and last value; ``allowed_at_most`` the nearest values outside it, where the band's
    ends lie at most; ``also_in_band_elsewhere`` the values inside the band beyond a value
    outside it. ``ends`` says whether the band ends inside the
    range on both sides (``bounded``) or reaches one end or both (``free below``, ``free
    above``, ``free both``). The verdict: ``free`` when the band reaches an end of the range
    (the targets leave the number free on that side up to the search's bound); ``pinned`` when
    it is bounded and the at-most interval covers less than :data:`PINNED_SHARE` of its
    :data:`FIT_BOUNDS` (in the search's coordinate, log10 for a rate, ``share_of_bounds``);
    ``loose`` when it is bounded but wider. The
    same random numbers at every point (common random numbers), so the profile is a
    deterministic function of the parameter. ``progress`` (:mod:`uascma.progress`): step
    ``profile``, one event per parameter, its verdict in the ``note``."""

    values = parameter_values(data)
    rows = []
    for i, name in enumerate(FIT_BOUNDS, 1):
        lo, hi = _profile_range(name, values)
        log = FIT_BOUNDS[name][2]
        grid = (np.logspace(math.log10(lo), math.log10(hi), points) if log
                else np.linspace(lo, hi, points))
        grid[0], grid[-1] = lo, hi  # the range's ends exactly, not 10**log10(x)
        xs = sorted({float(x) for x in grid} | {values[name]})
        curve: list[dict[str, Any]] = []
        for x in xs:
            fp = fingerprints(parse_model_config(with_parameters(data, {name: x}),
                                                 path="<profile>"), settings)
            curve.append({"value": x, "objective": objective_value(fp.residuals),
                          "residuals": fp.residuals})
        best = min(c["objective"] for c in curve)
        at_fit = next(c["objective"] for c in curve if c["value"] == values[name])
        ok = [c["objective"] <= best + band for c in curve]
        # the interval: the run of values within the band through the fitted value (through
        # the profile's minimum when the fitted value is outside the band)
        anchor = xs.index(values[name]) if ok[xs.index(values[name])] else \
            min(range(len(xs)), key=lambda k: curve[k]["objective"])
        first = last = anchor
        while first > 0 and ok[first - 1]:
            first -= 1
        while last < len(xs) - 1 and ok[last + 1]:
            last += 1
        elsewhere = [xs[k] for k in range(len(xs)) if ok[k] and not first <= k <= last]
        ends = ("free both" if first == 0 and last == len(xs) - 1 else
                "free below" if first == 0 else
                "free above" if last == len(xs) - 1 else "bounded")
        # the grid resolves the band's ends to a step: each lies between the last value inside
        # and the next one outside (or at the range's end)
        outer = [xs[max(first - 1, 0)], xs[min(last + 1, len(xs) - 1)]]
        coord = math.log10 if log else (lambda x: x)
        blo, bhi = FIT_BOUNDS[name][:2]
        share = (coord(outer[1]) - coord(outer[0])) / (coord(bhi) - coord(blo))
        verdict = ("free" if ends != "bounded" else "pinned" if share < PINNED_SHARE
                   else "loose")
        rows.append({
            "parameter": name, "value": values[name], "range": [lo, hi], "log": log,
            "objective_at_value": at_fit, "profile_minimum": best,
            "fitted_in_band": ok[xs.index(values[name])],
            "allowed": [xs[first], xs[last]], "allowed_at_most": outer,
            "also_in_band_elsewhere": elsewhere,
            "ends": ends, "share_of_bounds": share, "verdict": verdict, "curve": curve})
        report(progress, "profile", i, len(FIT_BOUNDS), "parameter",
               f"{name}: {verdict} ({ends}), allowed [{xs[first]:.4g}, {xs[last]:.4g}] of "
               f"[{lo:.4g}, {hi:.4g}]")
    return {"band": band, "points": points, "settings": settings.__dict__,
            "parameters": rows}
