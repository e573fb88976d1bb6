"""The paper's findings, checked by code: the claims ledger (``uascma claims DIR``).

- :mod:`uascma.claims.decide`: the tests (interval overlap, within k SEM, sign, ordering,
  threshold, match) as pure functions from estimates to a verdict;
- :mod:`uascma.claims.table`: the per-cell summary table any model's results fit into;
- :mod:`uascma.claims.tmat`: the transition-matrix findings as predicates over that table;
- :mod:`uascma.claims.core`: the :class:`Claim` record and the claim definitions' registry.

See ``CLAIMS_API.md`` for what a robustness sweep calls.
"""

from uascma.claims.core import Claim, ClaimDef
from uascma.claims.decide import (
    INCONCLUSIVE,
    NOT_REPRODUCED,
    REPRODUCED,
    VERDICTS,
    Decision,
    Estimate,
)
from uascma.claims.table import Cell, CellTable, PMinMax, pooled_p_minmax
from uascma.claims.tmat import TMAT_CLAIMS, evaluate_tmat_claims

__all__ = ["INCONCLUSIVE", "NOT_REPRODUCED", "REPRODUCED", "TMAT_CLAIMS", "VERDICTS", "Cell",
           "CellTable", "Claim", "ClaimDef", "Decision", "Estimate", "PMinMax",
           "evaluate_tmat_claims", "pooled_p_minmax"]
