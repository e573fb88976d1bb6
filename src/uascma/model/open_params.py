"""The numbers the paper leaves open, as named parameters of a model config.

The paper fixes the reward, Tables 1-2 (NoOp's motor-margin rows and the motor-health chain) and
the observation model; every other number of ``paper.toml`` is ours (docs/architecture.md, "What
the paper leaves open"). :data:`OPEN_PARAMETERS` names each of them, says which config rows it
sets and what its domain is, so the fit (:mod:`uascma.analysis.fit`) and the robustness sweep
(:mod:`uascma.analysis.robustness`) move the same numbers through the same code.

A parameter is one probability (or the discount). For a two-valued distribution row it is the
probability of the named child value and the other value gets ``1 - p``; for an event factor it is
the event's probability. A parameter may set several rows (``cf.jam.landing`` sets ``ELPract|JF``
and ``ELASAP|JF``); a row the base config does not have is appended, so it overrides the ``*``
rows before it (factor rows apply in order, :mod:`uascma.model.factors`).
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from uascma.errors import UascmaError


@dataclass(frozen=True)
class OpenParameter:
    """One open number of the model config.

    Attributes:
        name: dotted name (``rm.noop.loss.G``).
        factor: the factor it sets, or ``"discount"``.
        rows: the row keys it sets (all to the same value).
        child: for a distribution factor, the child value whose probability this is.
        domain: the values that make a valid config, ``(lo, hi)`` inclusive.
        meaning: one line, what the number stands for.
    """

    name: str
    factor: str
    rows: tuple[str, ...]
    child: str | None
    domain: tuple[float, float]
    meaning: str

    def value(self, data: Mapping[str, Any]) -> float:
        """The parameter's value in a config mapping (its first row)."""
        if self.factor == "discount":
            return float(data["discount"]["value"])
        rows = data["factors"][self.factor]["rows"]
        key = self.rows[0]
        if key not in rows:
            key = _covering_row(rows, key)
        row = rows[key]
        return float(row if self.child is None else row[self.child])

    def set(self, data: dict[str, Any], value: float) -> None:
        """Set the parameter in a config mapping (in place)."""
        lo, hi = self.domain
        if not lo <= value <= hi:
            raise UascmaError(f"{self.name} = {value!r} is outside its domain [{lo:g}, {hi:g}]")
        if self.factor == "discount":
            data["discount"]["value"] = float(value)
            return
        rows = data["factors"][self.factor]["rows"]
        for key in self.rows:
            if self.child is None:
                rows[key] = float(value)
            else:
                other = _OTHER[self.child]
                rows[key] = {self.child: float(value), other: 1.0 - float(value)}
                if self.child > other:  # keep the children in the config's order
                    rows[key] = {other: 1.0 - float(value), self.child: float(value)}


_OTHER = {"RM0": "RM1", "RM1": "RM0", "MM0": "MM1", "MM1": "MM0"}


def _covering_row(rows: Mapping[str, Any], key: str) -> str:
    """The last row whose pattern covers ``key`` (the one that decides it)."""
    parts = key.split("|")
    found = None
    for k in rows:
        pattern = k.split("|")
        if len(pattern) == len(parts) and all(p in ("*", q) for p, q in zip(pattern, parts,
                                                                           strict=True)):
            found = k
    if found is None:
        raise UascmaError(f"no row covers {key!r}")
    return found


def _p(name: str, factor: str, rows: Iterable[str], child: str | None, meaning: str,
       domain: tuple[float, float] = (0.0, 1.0)) -> OpenParameter:
    return OpenParameter(name, factor, tuple(rows), child, domain, meaning)


#: Every open number of the model, in the order docs and tables list them.
OPEN_PARAMETERS: tuple[OpenParameter, ...] = (
    # reachability margin under NoOp
    *(_p(f"rm.noop.loss.{bh}", "reachability_margin", [f"NoOp|*|{bh}|RM1"], "RM0",
         f"per-second loss of the margin, nominal or spalling motor, battery {bh}")
      for bh in "GMP"),
    *(_p(f"rm.noop.jam_loss.{bh}", "reachability_margin", [f"NoOp|JF|{bh}|RM1"], "RM0",
         f"per-second loss of the margin after a jam (quadrotor current draw), battery {bh}")
      for bh in "GMP"),
    _p("rm.noop.recover", "reachability_margin", ["NoOp|*|*|RM0"], "RM1",
       "per-second return of a margin estimated just below zero, healthy or spalling motor"),
    _p("rm.noop.jam_recover", "reachability_margin", ["NoOp|JF|*|RM0"], "RM1",
       "per-second return of the margin after a jam"),
    # reachability margin regained by a landing plan from RM0
    *(_p(f"rm.landpract.regain.{bh}", "reachability_margin", [f"LandPract|*|{bh}|RM0"], "RM1",
         f"the stored ~60 s landing fits in t_EOD, battery {bh}") for bh in "GMP"),
    *(_p(f"rm.landpract.jam_regain.{bh}", "reachability_margin", [f"LandPract|JF|{bh}|RM0"],
         "RM1", f"the same after a jam, battery {bh}") for bh in "GMP"),
    *(_p(f"rm.landasap.regain.{bh}", "reachability_margin", [f"LandASAP|*|{bh}|RM0"], "RM1",
         f"the ~30 s minimum-time landing fits in t_EOD, battery {bh}") for bh in "GMP"),
    *(_p(f"rm.landasap.jam_regain.{bh}", "reachability_margin", [f"LandASAP|JF|{bh}|RM0"],
         "RM1", f"the same after a jam, battery {bh}") for bh in "GMP"),
    # motor margin under the landing actions (NoOp's rows are the paper's Table 1)
    _p("mm.landpract.sf_loss", "motor_margin", ["LandPract|SF|MM1"], "MM0",
       "per-second loss of motor margin of a spalling motor against the LandPract plan"),
    _p("mm.landasap.sf_loss", "motor_margin", ["LandASAP|SF|MM1"], "MM0",
       "per-second loss of motor margin of a spalling motor against the LandASAP plan"),
    _p("mm.landpract.sf_regain", "motor_margin", ["LandPract|SF|MM0"], "MM1",
       "a spalling motor's RUL covers the LandPract plan (MM0 -> MM1 on replanning)"),
    _p("mm.landasap.sf_regain", "motor_margin", ["LandASAP|SF|MM0"], "MM1",
       "a spalling motor's RUL covers the LandASAP plan (MM0 -> MM1 on replanning)"),
    # completion of the plan being flown
    _p("completion.N", "completion", ["N"], None,
       "per-second completion of the nominal plan (1 / mean remaining time)"),
    _p("completion.ELPract", "completion", ["ELPract"], None,
       "per-second completion of the LandPract plan"),
    _p("completion.ELASAP", "completion", ["ELASAP"], None,
       "per-second completion of the LandASAP plan"),
    # failure hazards
    _p("cf.healthy", "control_failure", ["*|NF", "*|SF"], None,
       "per-second loss of control with six working rotors"),
    _p("cf.jam.N", "control_failure", ["N|JF"], None,
       "per-second loss of control with a jammed rotor on the nominal plan"),
    _p("cf.jam.landing", "control_failure", ["ELPract|JF", "ELASAP|JF"], None,
       "per-second loss of control with a jammed rotor on an emergency-landing plan"),
    _p("ef.N", "energy_failure", ["N|RM0"], None,
       "per-second battery-voltage failure with RM0 on the nominal plan"),
    _p("ef.ELPract", "energy_failure", ["ELPract|RM0"], None,
       "per-second battery-voltage failure with RM0 on the LandPract plan"),
    _p("ef.ELASAP", "energy_failure", ["ELASAP|RM0"], None,
       "per-second battery-voltage failure with RM0 on the LandASAP plan"),
    _p("discount", "discount", [], None, "the MDP's discount factor", domain=(0.0, 0.999999)),
)

PARAMETER_INDEX: dict[str, OpenParameter] = {p.name: p for p in OPEN_PARAMETERS}


def parameter(name: str) -> OpenParameter:
    """The open parameter called ``name``; :class:`UascmaError` naming it if there is none."""
    try:
        return PARAMETER_INDEX[name]
    except KeyError:
        raise UascmaError(f"unknown open parameter {name!r} (expected one of: "
                          f"{', '.join(PARAMETER_INDEX)})") from None


def with_parameters(data: Mapping[str, Any], values: Mapping[str, float] | Sequence[tuple[str,
                    float]]) -> dict[str, Any]:
    """A deep copy of a config mapping with the named parameters set."""
    out = copy.deepcopy(dict(data))
    items = values.items() if isinstance(values, Mapping) else values
    for name, value in items:
        parameter(name).set(out, float(value))
    return out


def parameter_values(data: Mapping[str, Any]) -> dict[str, float]:
    """Every open parameter's value in a config mapping."""
    return {p.name: p.value(data) for p in OPEN_PARAMETERS}
