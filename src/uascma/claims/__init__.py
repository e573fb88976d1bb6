"""The paper's findings, checked by code: the claims ledger (``uascma claims DIR``).

- :mod:`uascma.claims.decide`: the tests (interval overlap, within k SEM, sign, ordering,
  threshold, match) as pure functions from estimates to a verdict;
- :mod:`uascma.claims.table`: the per-cell summary table any model's results fit into;
- :mod:`uascma.claims.tmat`: the transition-matrix findings as predicates over that table;
- :mod:`uascma.claims.core`: the :class:`Claim` record and the claim definitions' registry.

See ``docs/claims-api.md`` for what a robustness sweep calls.
"""

# The names are loaded on first use (module ``__getattr__``), so that building the command line's
# parser, which imports :mod:`uascma.cli.claims`, imports no NumPy (tests/test_startup.py).
_EXPORTS = {
    "Claim": "core", "ClaimDef": "core",
    "INCONCLUSIVE": "decide", "NOT_REPRODUCED": "decide", "REPRODUCED": "decide",
    "VERDICTS": "decide", "Decision": "decide", "Estimate": "decide",
    "Cell": "table", "CellTable": "table", "PMinMax": "table", "pooled_p_minmax": "table",
    "TMAT_CLAIMS": "tmat", "evaluate_tmat_claims": "tmat",
}


def __getattr__(name: str):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f"uascma.claims.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'uascma.claims' has no attribute {name!r}")


__all__ = ["INCONCLUSIVE", "NOT_REPRODUCED", "REPRODUCED", "TMAT_CLAIMS", "VERDICTS", "Cell",
           "CellTable", "Claim", "ClaimDef", "Decision", "Estimate", "PMinMax",
           "evaluate_tmat_claims", "pooled_p_minmax"]
