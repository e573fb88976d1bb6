"""The paper's findings, checked by code: the claims ledger (``uascma claims DIR``).

- :mod:`uascma.claims.stats`: the statistics (McNemar's exact test, Newcombe's intervals, TOST
  and non-inferiority with power, the clustered trend test, Holm) on counts and arrays;
- :mod:`uascma.claims.decide`: the tests a claim is decided by (equivalence, non-inferiority,
  difference, ordering, trend, threshold, match) as pure functions from estimates to a verdict;
- :mod:`uascma.claims.table`: the per-cell table any model's results fit into, with the runs one
  by one when they come from a store, in either safety reading;
- :mod:`uascma.claims.tmat`, :mod:`uascma.claims.hifi`, :mod:`uascma.claims.ledger`: the
  findings as predicates, and the ledger of a reproduce folder;
- :mod:`uascma.claims.quotes`: the paper's sentence behind each claim, with its line;
- :mod:`uascma.claims.core`: the :class:`Claim` record and the claim definitions' registry.

See ``docs/claims-api.md`` for the rules and what a robustness sweep calls.
"""

from typing import Any

# The names are loaded on first use (module ``__getattr__``), so that building the command line's
# parser, which imports :mod:`uascma.cli.claims`, imports no NumPy (tests/test_startup.py).
_EXPORTS = {
    "Claim": "core", "ClaimDef": "core",
    "INCONCLUSIVE": "decide", "NOT_REPRODUCED": "decide", "REPRODUCED": "decide",
    "VERDICTS": "decide", "Decision": "decide", "Estimate": "decide",
    "Cell": "table", "CellTable": "table", "PMinMax": "table", "pooled_p_minmax": "table",
    "READINGS": "table", "RunOutcomes": "table",
    "TMAT_CLAIMS": "tmat", "evaluate_tmat_claims": "tmat",
}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f"uascma.claims.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'uascma.claims' has no attribute {name!r}")


__all__ = ["INCONCLUSIVE", "NOT_REPRODUCED", "READINGS", "REPRODUCED", "TMAT_CLAIMS", "VERDICTS",
           "Cell", "CellTable", "Claim", "ClaimDef", "Decision", "Estimate", "PMinMax",
           "RunOutcomes", "evaluate_tmat_claims", "pooled_p_minmax"]
