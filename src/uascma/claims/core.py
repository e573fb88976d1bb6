"""The claim record and the registry of the paper's findings.

A :class:`ClaimDef` is one finding the paper states: an id, the paper's section, the statement in
our words, the metric, the test kind (:data:`uascma.claims.decide.TEST_KINDS`), the data it needs
and the function that decides it. Evaluating it gives a :class:`Claim`: the same fields plus the
verdict, the numbers it was decided on, the runs per cell that would settle an inconclusive one,
the paper's sentences it is read from (:mod:`uascma.claims.quotes`), and, for one not
reproduced, the mechanism of our system that makes the difference with the evidence computed
for it.

A claim whose data the model config was fitted to (the config's ``[fit] targets``) is
``fitted``: its verdict is still computed and shown, but a number the code fitted is not a
reproduction, so the ledger counts it apart (:meth:`uascma.claims.ledger.Ledger.counts`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any, TypeVar

import numpy as np

from uascma.claims.decide import TEST_KINDS, VERDICTS, Decision
from uascma.model.config import ModelConfig
from uascma.pomdp.mdpsolvers import MDPPolicy
from uascma.pomdp.tabular import TabularMDP

#: what a claim is decided on
SOURCES: tuple[str, ...] = ("tmat", "hifi", "tmat+hifi", "hifi+mdp", "mdp", "case-study")


@dataclass(frozen=True)
class _Finding:
    """What names a finding of the paper, defined (:class:`ClaimDef`) or evaluated
    (:class:`Claim`): its id, section, statement, metric, test (one of ``TEST_KINDS``) and the
    data it is decided on (``source``)."""

    id: str
    section: str
    statement: str
    metric: str
    test: str
    source: str

    def __post_init__(self) -> None:
        if self.test not in TEST_KINDS:
            raise ValueError(f"{self.id}: test {self.test!r} not in {TEST_KINDS}")


@dataclass(frozen=True)
class Claim(_Finding):
    """One evaluated finding of the paper."""

    verdict: str
    numbers: dict[str, Any]
    runs_needed: int | None = None
    mechanism: str | None = None
    evidence: dict[str, Any] | None = None
    model: str = "paper"
    note: str | None = None
    #: the model config was fitted to this claim's data (its verdict is not a reproduction)
    fitted: bool = False
    #: the paper's sentences the claim is read from: ``{"line": int, "text": str}``
    quotes: tuple[dict[str, Any], ...] = ()
    #: the combined test's p-value (an intersection's largest part's, a union's smallest
    #: Holm-adjusted one; ``None`` for a match or a threshold) and power (equivalences)
    p_value: float | None = None
    power: float | None = None
    #: every margin the claim's tests used
    margins: tuple[float, ...] = ()
    #: the safety reading the verdict is in (``None`` where no campaign is read), and the
    #: verdict under every reading, each other reading with the numbers it was decided on (the
    #: headline's are :attr:`numbers`): ``{reading: {"verdict", "runs_needed", "p_value"[,
    #: "numbers"]}}``
    reading: str | None = None
    readings: dict[str, dict[str, Any]] | None = None
    #: what the verdict was decided on: the model config, and per campaign read its name, size
    #: and simulator settings (the high-fidelity campaign's GNC/diagnosis profile, spall
    #: process, flight plans, low-voltage rate, landing mode, readings' hold ...)
    decided_on: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"{self.id}: verdict {self.verdict!r} not in {VERDICTS}")
        super().__post_init__()

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (``uascma claims --json``)."""
        doc: dict[str, Any] = _jsonable(asdict(self))
        return doc

    @property
    def status(self) -> str:
        """What the ledger reports: ``fitted`` for a fit target, else the verdict."""
        return "fitted" if self.fitted else self.verdict

    def with_mechanism(self, mechanism: str, evidence: dict[str, Any]) -> Claim:
        """A copy carrying the mechanism of a claim not reproduced and its evidence."""
        return replace(self, mechanism=mechanism, evidence=_jsonable(evidence))

    def with_readings(self, reading: str, claims: dict[str, Claim]) -> Claim:
        """A copy headlined in ``reading`` carrying every reading's verdict."""
        return replace(self, reading=reading, readings={
            r: {"verdict": c.verdict, "runs_needed": c.runs_needed, "p_value": c.p_value,
                **({} if r == reading else {"numbers": c.numbers})}
            for r, c in claims.items()})

    def with_decided_on(self, decided_on: dict[str, Any]) -> Claim:
        """A copy saying what it was decided on (:attr:`decided_on`)."""
        return replace(self, decided_on=_jsonable(decided_on))

    def as_fitted(self) -> Claim:
        """A copy marked as a fit target of its model config."""
        return replace(self, fitted=True)


@dataclass(frozen=True)
class ClaimDef(_Finding):
    """A finding of the paper and the function that decides it from its data (``decide`` takes
    the data named by ``source``: a :class:`~uascma.claims.table.CellTable` for ``tmat`` or
    ``hifi``, both tables for ``tmat+hifi``, a :class:`MDPFacts` for
    ``mdp``, the case study's flight document for ``case-study``)."""

    decide: Callable[..., Decision]
    note: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.source not in SOURCES:
            raise ValueError(f"{self.id}: source {self.source!r} not in {SOURCES}")

    def evaluate(self, *data: Any, model: str = "paper") -> Claim:
        """Decide the claim on ``data`` (see the class docstring); label it ``model``."""
        d = self.decide(*data)
        p, power = d.numbers.get("p_value"), d.numbers.get("power")
        return Claim(self.id, self.section, self.statement, self.metric, self.test, self.source,
                     d.verdict, _jsonable(d.numbers), d.runs_needed, model=model, note=self.note,
                     quotes=quotes_of(self.id),
                     p_value=float(p) if isinstance(p, int | float) else None,
                     power=float(power) if isinstance(power, int | float) else None,
                     margins=_margins(d.numbers))

    def missing(self, what: str, model: str = "paper") -> Claim:
        """The claim, inconclusive for want of its data (``what``)."""
        return Claim(self.id, self.section, self.statement, self.metric, self.test, self.source,
                     "inconclusive", {"missing": what}, None, model=model, note=self.note,
                     quotes=quotes_of(self.id))


def _margins(numbers: Any) -> tuple[float, ...]:
    found: set[float] = set()

    def walk(n: Any) -> None:
        if isinstance(n, dict):
            m = n.get("margin")
            if isinstance(m, int | float) and m > 0:
                found.add(round(float(m), 9))
            for v in n.values():
                walk(v)

    walk(numbers)
    return tuple(sorted(found))


def quotes_of(claim_id: str) -> tuple[dict[str, Any], ...]:
    """The paper's sentences a claim is read from, with their lines in the paper's source."""
    try:
        from uascma.claims.quotes import QUOTES
    except ImportError:  # pragma: no cover - the module ships with the package
        return ()
    return tuple({"line": q.line, "text": q.text, **({"note": q.note} if q.note else {})}
                 for q in QUOTES.get(claim_id, ()))


def _jsonable(x: Any) -> Any:
    """Plain JSON types (numpy scalars, tuples, infinities as strings)."""
    import math

    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, str | bytes):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return "inf" if x > 0 else "-inf" if x < 0 else "nan"
    return x


_Decide = TypeVar("_Decide", bound=Callable[..., Decision])


class ClaimRegistry:
    """The claims of one module in the order they are declared: with ``claim =
    ClaimRegistry()``, ``@claim(id, section, statement, metric, test, source)`` above the
    function that decides a claim declares it, and :attr:`defs` is ``{id: ClaimDef}``. A
    second declaration of an id is refused."""

    def __init__(self) -> None:
        self.defs: dict[str, ClaimDef] = {}

    def __call__(self, id: str, section: str, statement: str, metric: str, test: str,
                source: str, *, note: str | None = None) -> Callable[[_Decide], _Decide]:
        """The decorator that declares the claim ``id`` decided by the function below it (the
        function itself is returned unchanged)."""
        def declare(decide: _Decide) -> _Decide:
            if id in self.defs:
                raise ValueError(f"duplicate claim id {id!r}")
            self.defs[id] = ClaimDef(id, section, statement, metric, test, source, decide,
                                     note=note)
            return decide
        return declare


@dataclass(frozen=True)
class MDPFacts:
    """The solved MDP of a model config: its policy (actions, values, Q-values) and arrays."""

    label: str
    config: ModelConfig
    mdp: TabularMDP
    policy: MDPPolicy

    def action(self, state: str) -> str:
        """The optimal action in ``state``."""
        return self.policy.action_name(state)

    def q_values(self, state: str) -> dict[str, float]:
        """Q-value of every action available in ``state``."""
        s = self.policy.states.index(state)
        return {self.policy.action_names[a]: float(self.policy.q_values[s, a])
                for a in np.flatnonzero(self.mdp.available[s]).tolist()}


__all__ = ["SOURCES", "Claim", "ClaimDef", "ClaimRegistry", "MDPFacts"]
