"""Calibrating the decision network's factors from counts of abstract transitions.

Input: ``N[a, s, s']``, how often flights went from state ``s`` under action ``a`` to ``s'``
(:meth:`uascma.campaign.store.ResultStore.transition_counts`). Output: a model config of the same
form as the paper's, every factor row replaced by its posterior mean, and a report of where the
data and the config disagree.

**From joint counts to factor counts.** The model generates a step from a transient ``s`` under
a flight action ``a`` (docs/model.md) as: fail (FL) with ``1 - (1 - control)(1 - energy)``;
else complete (C) with ``completion[FS']``; else continue in ``(FS', MH', MM', BH, RM')`` with
the three distribution factors drawn independently given their parents. So each count is read
as follows:

- ``s -> s'`` with ``s'`` transient: one observation of each distribution factor, for the row of
  its parents' values in ``(a, s)`` and the child's value in ``s'`` (the factors are independent
  given the parents, so the counts of a factor's child marginalise the joint counts over the other
  children exactly);
- ``s -> C``: a success of ``completion[FS']``; ``s -> s'`` transient: a failure of it (a step
  that did not fail either completed or went on);
- ``s -> FL``: a failure of the step, whose cause (instability, ``control_failure[FS, MH]``, or
  energy, ``energy_failure[FS, RM]``) is not observed: the two event factors are estimated
  jointly by expectation-maximisation (below); every step of ``(FS, MH, RM)`` is a trial of both.
- counts the model's structure cannot produce (a transient ``s'`` whose FS is not the action's
  plan or whose BH differs from ``s``'s, Terminate to anything but T, a flight action to T or E,
  an action unavailable in ``s``) are not factor numbers: they are reported as *structural*
  mismatches and left out. Counts from C, T, FL and E (which always go to E) are ignored.

**Prior and posterior.** Each distribution row gets a Dirichlet prior centred on the config's row
with ``K`` pseudo-counts (``alpha = K p_config``), each event a Beta prior ``(K p, K (1 - p))``.
The calibrated number is the posterior mean ``(alpha + n) / (K + N_row)``: a transition the
config allows stays possible however little data the row has; one it forbids (``p = 0``) stays
forbidden unless the data show it, when it gets the data's weight. The marginal posterior of one
entry is ``Beta(alpha_i + n_i, K + N_row - alpha_i - n_i)``, which gives its credible interval.

**Failure causes (EM).** With ``p_c = control_failure[FS, MH]`` and ``p_e = energy_failure[FS,
RM]``, a failure in cell ``(FS, MH, RM)`` had the control event with probability
``p_c / (1 - (1 - p_c)(1 - p_e))`` and the energy event with ``p_e / (...)``. The E step shares
each cell's failures between the two factors' rows by these expected counts; the M step sets each
row to its posterior mean given them; 200 iterations (or a change below 1e-15) are plenty for the
two-parameter-per-cell problem. The credible intervals of these two factors use the expected
counts as if observed, so they are a little too narrow where the cause is ambiguous.

**Mismatch report.** Per factor and row: the transitions the data produced that the config
forbids (``p = 0``, with their counts), those it under-weights (the count is improbable under the
config's row: binomial upper tail below 1e-3), and the Jensen-Shannon divergence (nats) between
the config's row and the calibrated one, averaged over rows with weights the rows' counts.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from uascma.configio import read_toml
from uascma.io import atomic_write_text
from uascma.model.config import (
    FACTOR_SPECS,
    VARIABLE_DOMAINS,
    ModelConfig,
    parse_model_config,
)
from uascma.model.states import (
    ACTIONS,
    AVAILABLE_ACTIONS,
    FEATURES,
    N_TRANSIENT,
    NEXT_FLIGHT_STATUS,
    STATE_INDEX,
    STATE_NAMES,
    TRANSIENT_STATES,
)

#: Binomial upper-tail probability under which a count is reported as under-weighted.
UNDERWEIGHT_P_VALUE = 1e-3

_EVENT_FACTORS = ("completion", "control_failure", "energy_failure")
_DISTRIBUTION_FACTORS = ("motor_health", "motor_margin", "reachability_margin")
_C, _T, _FL, _E = (STATE_INDEX[n] for n in ("C", "T", "FL", "E"))


@dataclass
class FactorEstimate:
    """Prior and data of one factor, as dense arrays over its parents (and child).

    ``prior`` and ``counts`` have shape ``(*parent sizes, child size)``; an event factor is held
    as a two-valued child ``(event, no event)``.
    """

    name: str
    parents: tuple[str, ...]
    parent_values: tuple[tuple[str, ...], ...]
    child_values: tuple[str, ...]
    is_event: bool
    config_row: np.ndarray
    prior_strength: float
    counts: np.ndarray = field(default=None)  # type: ignore[arg-type]  # zeros by __post_init__

    def __post_init__(self) -> None:
        if self.counts is None:
            self.counts = np.zeros_like(self.config_row)

    @property
    def alpha(self) -> np.ndarray:
        """The Dirichlet posterior parameters ``K p_config + counts``."""
        result: np.ndarray = self.prior_strength * self.config_row + self.counts
        return result

    @property
    def posterior_mean(self) -> np.ndarray:
        """The calibrated rows (each sums to 1)."""
        a = self.alpha
        result: np.ndarray = a / a.sum(axis=-1, keepdims=True)
        return result

    def credible_interval(self, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
        """Per entry, the central ``level`` interval of its Beta marginal posterior."""
        a = self.alpha
        rest = a.sum(axis=-1, keepdims=True) - a
        lo = np.zeros_like(a)
        hi = np.zeros_like(a)
        ok = a > 0
        lo[ok] = stats.beta.ppf((1 - level) / 2, a[ok], np.maximum(rest[ok], 1e-300))
        hi[ok] = stats.beta.ppf((1 + level) / 2, a[ok], np.maximum(rest[ok], 1e-300))
        one = ok & (rest <= 0)
        lo[one] = hi[one] = 1.0
        return lo, hi

    def row_keys(self) -> list[tuple[tuple[int, ...], str]]:
        """``(index, key)`` of every parent combination, the key as the config writes it."""
        out = []
        for index in np.ndindex(*(len(v) for v in self.parent_values)):
            out.append((index, "|".join(v[i] for v, i in zip(self.parent_values, index,
                                                               strict=True))))
        return out

    def rows(self) -> dict[str, Any]:
        """The calibrated rows in config form (one explicit row per parent combination)."""
        mean = self.posterior_mean
        out: dict[str, Any] = {}
        for index, key in self.row_keys():
            row = mean[index]
            if self.is_event:
                out[key] = float(row[0])
            else:
                values = [float(v) for v in row]
                # put the rounding residue on the largest entry so the row sums to 1 exactly
                k = int(np.argmax(values))
                values[k] = 1.0 - math.fsum(v for i, v in enumerate(values) if i != k)
                out[key] = dict(zip(self.child_values, values, strict=True))
        return out

    def mismatches(self) -> dict[str, Any]:
        """The factor's part of the mismatch report (see the module docstring)."""
        mean = self.posterior_mean
        forbidden, under = [], []
        weights, divergences = [], []
        for index, key in self.row_keys():
            n = self.counts[index]
            total = float(n.sum())
            if total <= 0:
                continue
            p = self.config_row[index]
            weights.append(total)
            divergences.append(_jensen_shannon(p, mean[index]))
            for j, child in enumerate(self.child_values):
                if n[j] <= 0:
                    continue
                entry = {"row": key, "value": child, "count": float(n[j]), "row_count": total,
                         "config_probability": float(p[j]),
                         "expected_count": float(total * p[j]),
                         "calibrated_probability": float(mean[index][j])}
                if p[j] == 0.0:
                    forbidden.append(entry)
                else:
                    tail = float(stats.binom.sf(math.ceil(n[j]) - 1, math.floor(total), p[j]))
                    if tail < UNDERWEIGHT_P_VALUE:
                        under.append({**entry, "p_value": tail})
        w = np.array(weights)
        js = np.array(divergences)
        return {
            "factor": self.name,
            "observations": float(self.counts.sum()),
            "rows_with_data": len(weights),
            "js_divergence_weighted": float((w * js).sum() / w.sum()) if len(w) else 0.0,
            "js_divergence_max": float(js.max()) if len(js) else 0.0,
            "forbidden": sorted(forbidden, key=lambda e: -e["count"]),
            "under_weighted": sorted(under, key=lambda e: e["p_value"]),
        }


def _jensen_shannon(p: np.ndarray, q: np.ndarray) -> float:
    m = 0.5 * (p + q)

    def kl(a: np.ndarray) -> float:
        nz = a > 0
        return float(np.sum(a[nz] * np.log(a[nz] / m[nz])))

    return 0.5 * kl(p) + 0.5 * kl(q)


@dataclass
class Calibration:
    """The calibrated factors, the structural mismatches, and the config they started from."""

    config: ModelConfig
    factors: dict[str, FactorEstimate]
    structural: list[dict[str, Any]]
    transitions_used: int
    prior_strength: float

    def report(self) -> dict[str, Any]:
        """The mismatch report, JSON-ready."""
        return {
            "config": self.config.path,
            "prior_strength": self.prior_strength,
            "transitions_used": self.transitions_used,
            "factors": [f.mismatches() for f in self.factors.values()],
            "structural": self.structural,
        }

    def report_text(self, limit: int = 8) -> str:
        """The mismatch report as text: per factor the forbidden and under-weighted transitions
        (most counts first, at most ``limit`` of each) and the divergence."""
        lines = [f"calibration of {self.config.name!r} from {self.transitions_used} transitions "
                 f"(prior strength {self.prior_strength:g} pseudo-counts per row)"]
        for f in self.factors.values():
            m = f.mismatches()
            lines.append(f"  {m['factor']}: {m['observations']:.0f} observations in "
                         f"{m['rows_with_data']} rows; Jensen-Shannon divergence config vs "
                         f"calibrated {m['js_divergence_weighted']:.3g} nats (count-weighted), "
                         f"max {m['js_divergence_max']:.3g}")
            for kind, label in (("forbidden", "forbidden by the config"),
                                ("under_weighted", "under-weighted by the config")):
                for e in m[kind][:limit]:
                    lines.append(f"    {label}: {e['row']} -> {e['value']}: {e['count']:.0f} of "
                                 f"{e['row_count']:.0f} (config p = {e['config_probability']:.3g},"
                                 f" expected {e['expected_count']:.3g}; calibrated "
                                 f"{e['calibrated_probability']:.3g})")
                if len(m[kind]) > limit:
                    lines.append(f"    ... and {len(m[kind]) - limit} more {label}")
        if self.structural:
            total = sum(e["count"] for e in self.structural)
            lines.append(f"  structural: {total} transitions the model's structure cannot "
                         f"produce (left out):")
            for e in sorted(self.structural, key=lambda e: -e["count"])[:limit]:
                lines.append(f"    {e['state']} -{e['action']}-> {e['next']}: {e['count']} "
                             f"({e['why']})")
        return "\n".join(lines)


def _estimate(config: ModelConfig, name: str, k: float) -> FactorEstimate:
    factor = config.factors[name]
    parents, child = FACTOR_SPECS[name]
    if factor.is_event:
        row = np.stack([factor.table, 1.0 - factor.table], axis=-1)
        child_values: tuple[str, ...] = ("event", "no_event")
    else:
        assert child is not None  # a distribution factor names its child values
        row = factor.table.copy()
        child_values = child
    return FactorEstimate(name, parents, tuple(VARIABLE_DOMAINS[p] for p in parents),
                          child_values, factor.is_event, row, k)


def calibrate_from_counts(config: ModelConfig, counts: np.ndarray, *,
                          prior_strength: float = 100.0, em_iterations: int = 200
                          ) -> Calibration:
    """Estimate every factor from ``counts`` ``N[a, s, s']`` (shape ``(4, 112, 112)``).

    Raises:
        ValueError: ``counts`` has the wrong shape or negative entries, or the prior strength is
            not positive.
    """
    counts = np.asarray(counts)
    if counts.shape != (len(ACTIONS), len(STATE_NAMES), len(STATE_NAMES)):
        raise ValueError(f"counts must have shape ({len(ACTIONS)}, {len(STATE_NAMES)}, "
                         f"{len(STATE_NAMES)}), not {counts.shape}")
    if np.any(counts < 0):
        raise ValueError("counts must be >= 0")
    if not prior_strength > 0:
        raise ValueError(f"prior strength must be > 0, not {prior_strength}")
    est = {name: _estimate(config, name, prior_strength) for name in FACTOR_SPECS}
    fs_i = {v: i for i, v in enumerate(FEATURES["FS"])}
    mh_i = {v: i for i, v in enumerate(FEATURES["MH"])}
    mm_i = {v: i for i, v in enumerate(FEATURES["MM"])}
    bh_i = {v: i for i, v in enumerate(FEATURES["BH"])}
    rm_i = {v: i for i, v in enumerate(FEATURES["RM"])}
    flight_i = {v: i for i, v in enumerate(VARIABLE_DOMAINS["A"])}
    # failure cells (FS, MH, RM): trials and failures
    cell_trials = np.zeros((3, 3, 2))
    cell_fails = np.zeros((3, 3, 2))
    structural: dict[tuple[int, int, int, str], int] = {}
    used = 0

    def odd(s: int, a: int, s2: int, n: int, why: str) -> None:
        structural[(s, a, s2, why)] = structural.get((s, a, s2, why), 0) + int(n)

    for a, s, s2 in zip(*np.nonzero(counts[:, :N_TRANSIENT, :]), strict=True):
        n = int(counts[a, s, s2])
        state = TRANSIENT_STATES[s]
        action = ACTIONS[a]
        if action not in AVAILABLE_ACTIONS[state.FS]:
            odd(s, a, s2, n, "action unavailable in the state")
            continue
        if action == "Terminate":
            if s2 != _T:
                odd(s, a, s2, n, "Terminate goes to T")
            else:
                used += n
            continue
        fs_next = NEXT_FLIGHT_STATUS[action][state.FS]
        if s2 in (_T, _E):
            odd(s, a, s2, n, "a flight action cannot end in T or E")
            continue
        if s2 < N_TRANSIENT:
            nxt = TRANSIENT_STATES[s2]
            if nxt.FS != fs_next:
                odd(s, a, s2, n, f"{action} from {state.FS} flies {fs_next}")
                continue
            if nxt.BH != state.BH:
                odd(s, a, s2, n, "the battery health is constant in a flight")
                continue
            est["motor_health"].counts[mh_i[state.MH], mh_i[nxt.MH]] += n
            est["motor_margin"].counts[flight_i[action], mh_i[state.MH], mm_i[state.MM],
                                       mm_i[nxt.MM]] += n
            est["reachability_margin"].counts[flight_i[action], mh_i[state.MH], bh_i[state.BH],
                                              rm_i[state.RM], rm_i[nxt.RM]] += n
            est["completion"].counts[fs_i[fs_next], 1] += n
        elif s2 == _C:
            est["completion"].counts[fs_i[fs_next], 0] += n
        if s2 == _FL:
            cell_fails[fs_i[state.FS], mh_i[state.MH], rm_i[state.RM]] += n
        cell_trials[fs_i[state.FS], mh_i[state.MH], rm_i[state.RM]] += n
        used += n
    _failure_em(est["control_failure"], est["energy_failure"], cell_trials, cell_fails,
                em_iterations)
    return Calibration(
        config, est,
        [{"state": STATE_NAMES[s], "action": ACTIONS[a], "next": STATE_NAMES[s2], "count": n,
          "why": why} for (s, a, s2, why), n in structural.items()],
        used, prior_strength)


def _failure_em(control: FactorEstimate, energy: FactorEstimate, trials: np.ndarray,
                fails: np.ndarray, iterations: int) -> None:
    """Share each (FS, MH, RM) cell's failures between the control (FS, MH) and energy (FS, RM)
    factors by EM, and store the expected counts in the two estimates."""
    k = control.prior_strength
    pc0, pe0 = control.config_row[..., 0], energy.config_row[..., 0]   # (FS, MH), (FS, RM)
    n_c = trials.sum(axis=2)                                           # trials per (FS, MH)
    n_e = trials.sum(axis=1)                                           # trials per (FS, RM)
    pc, pe = pc0.copy(), pe0.copy()
    for _ in range(max(1, iterations)):
        a = np.broadcast_to(pc[:, :, None], fails.shape)
        b = np.broadcast_to(pe[:, None, :], fails.shape)
        p_fail = 1.0 - (1.0 - a) * (1.0 - b)
        safe = np.where(p_fail > 0, p_fail, 1.0)
        # a failure where the current estimates allow neither cause: share it evenly
        share_c = np.where(p_fail > 0, a / safe, 0.5)
        share_e = np.where(p_fail > 0, b / safe, 0.5)
        e_c = (fails * share_c).sum(axis=2)
        e_e = (fails * share_e).sum(axis=1)
        new_c = (k * pc0 + e_c) / (k + n_c)
        new_e = (k * pe0 + e_e) / (k + n_e)
        change = max(np.abs(new_c - pc).max(), np.abs(new_e - pe).max())
        pc, pe = new_c, new_e
        if change < 1e-15:
            break
    # the expected counts of the last E step, as the data of the two estimates
    control.counts = np.stack([e_c, n_c - e_c], axis=-1)
    energy.counts = np.stack([e_e, n_e - e_e], axis=-1)


# --- writing the calibrated config -----------------------------------------------------------

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE_KEY.match(k) else json.dumps(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v!r} in a config")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise ValueError(f"cannot write {type(v).__name__} in a config")


def _is_inline(v: Any) -> bool:
    return isinstance(v, Mapping) and all(not isinstance(x, Mapping) for x in v.values())


def to_toml(data: Mapping[str, Any]) -> str:
    """A TOML document for a config mapping (strings, numbers, lists, tables); tables whose
    values are all scalars are written inline, the others as ``[sections]``."""
    lines: list[str] = []

    def table(path: list[str], d: Mapping[str, Any]) -> None:
        in_rows = bool(path) and path[-1] == "rows"
        scalar_keys = {k for k, v in d.items()
                       if not isinstance(v, Mapping) or (in_rows and _is_inline(v))}
        scalars = [(k, v) for k, v in d.items() if k in scalar_keys]
        tables = [(k, v) for k, v in d.items() if k not in scalar_keys]
        if path and (scalars or not tables):
            lines.append("")
            lines.append("[" + ".".join(_key(p) for p in path) + "]")
        for k, v in scalars:
            lines.append(f"{_key(k)} = {_value(v)}")
        for k, v in tables:
            table([*path, k], v)

    table([], data)
    return "\n".join(lines).lstrip("\n") + "\n"


def calibrated_config_data(result: Calibration, *, source: str) -> dict[str, Any]:
    """The calibrated config as a mapping: the original config with every factor's rows
    replaced by the posterior means and its source saying how."""
    data = read_toml(result.config.path)
    data["name"] = f"{result.config.name}-calibrated"
    data["description"] = (f"{result.config.name} calibrated from {source} "
                           f"({result.transitions_used} transitions, prior strength "
                           f"{result.prior_strength:g})")
    for name, f in result.factors.items():
        spec = data["factors"][name]
        n = f.counts.sum()
        spec["source"] = (f"calibrated: posterior mean from {n:.0f} observations in {source}, "
                          f"Dirichlet prior of {result.prior_strength:g} pseudo-counts centred "
                          f"on {result.config.name}'s rows. Original source: "
                          + " ".join(str(spec["source"]).split()))
        spec["rows"] = f.rows()
    return data


def write_calibrated_config(result: Calibration, path: str | Path, *, source: str) -> Path:
    """Write the calibrated config to ``path`` atomically, after checking that it loads."""
    text = to_toml(calibrated_config_data(result, source=source))
    parse_model_config(tomllib.loads(text), path=str(path))  # raises before anything is written
    return atomic_write_text(path, text)
