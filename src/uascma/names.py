"""Names the command line offers as choices, in a module that imports nothing heavy.

The parser of ``uascma`` is built before any command runs, so its help texts take these from
here rather than from :mod:`uascma.policies` or :mod:`uascma.verify` (which import NumPy, SciPy
and numba); those modules re-export them, so each name has this one source.
"""

from __future__ import annotations

#: The policies, in the order the figures show them; ``constrained-mdp`` (not in the paper) is
#: the safety-constrained policy of :mod:`uascma.policies.constrained`, ``pomcp`` (not in the
#: paper) the online planner of :mod:`uascma.policies.online`.
POLICY_NAMES: tuple[str, ...] = ("true-mdp", "obs-mdp", "map-mdp", "pomdp", "qmdp", "noop",
                                 "constrained-mdp", "pomcp")

#: Policies whose chain is finite and so can be verified exactly (:mod:`uascma.verify`).
VERIFIABLE_POLICIES: tuple[str, ...] = ("true-mdp", "noop", "constrained-mdp", "obs-mdp")
