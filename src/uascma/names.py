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

#: ``pomcp``'s default budget: simulations per decision
DEFAULT_POMCP_SIMULATIONS = 1000
#: ``pomcp``'s prior: new nodes start at the MDP's Q-values, worth this many simulations each
DEFAULT_POMCP_PRIOR_VISITS = 5
#: ``pomcp``'s UCB constant on the CMA model. The one-step reward range (0.78, the generic
#: default of uascma.pomdp.pomcp) starves NoOp once a landing's optimistic rollout value is
#: ahead: from 400 beliefs of flights at P_o 0.8, battery P, 1000 simulations disagreed with
#: SARSOP in 6 (all NoOp -> landing) with c = 0.78, in 1 with c = 2 and in none with c = 4;
#: 300 transition-matrix runs then gave a mean reward of 17.41 against SARSOP's 17.64
#: (docs/pomcp.md)
DEFAULT_POMCP_EXPLORATION = 4.0
