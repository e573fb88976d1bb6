"""The paper's policies (section "Policies and Policy Evaluation") behind one interface.

Every policy answers ``actions(states, beliefs, observations)`` for a batch of runs:
``states`` ``(N,)`` true state indices, ``beliefs`` ``(N, S)`` current beliefs, ``observations``
``(N,)`` the last observation indices (``None`` at the first decision, before any observation).
A policy reads only what its definition allows: ``true-mdp`` the state, ``obs-mdp`` the
observation, the others the belief; ``noop`` nothing.

The policies, by name:

- ``true-mdp``: the MDP policy on the true state (the paper's upper bound on performance);
- ``obs-mdp``: the observation taken as the truth: FS and RM as observed, MM1 -> (NF, MM1),
  MM0 -> (SF, MM0), JF -> (JF, MM0), BH the most probable one of the initial belief; the MDP
  policy on that state (at the first decision: the initial belief's MAP state);
- ``map-mdp``: the MDP policy on the most probable state of the updated belief;
- ``pomdp``: SARSOP's alpha vectors on the belief;
- ``qmdp``: QMDP's alpha vectors on the belief;
- ``noop``: NoOp always (the paper's Baseline NoOp);
- ``constrained-mdp`` (not in the paper): the most original-plan completions subject to
  P(failure) <= delta (``PolicySettings.max_failure``), a possibly randomised policy on the true
  state from the constrained-MDP linear program (:mod:`uascma.policies.constrained`);
- ``pomcp`` (not in the paper): the online Monte Carlo tree search planner POMCP, one search per
  run and decision from the belief (:mod:`uascma.policies.online`, :mod:`uascma.pomdp.pomcp`).
"""

from uascma.policies.build import POLICY_NAMES, PolicySettings, make_policy
from uascma.policies.constrained import ConstrainedMDPPolicy
from uascma.policies.policies import (
    AlphaVectorBeliefPolicy,
    MAPMDPPolicy,
    NoOpPolicy,
    ObsMDPPolicy,
    Policy,
    TrueMDPPolicy,
)

__all__ = [
    "POLICY_NAMES",
    "AlphaVectorBeliefPolicy",
    "ConstrainedMDPPolicy",
    "MAPMDPPolicy",
    "NoOpPolicy",
    "ObsMDPPolicy",
    "Policy",
    "PolicySettings",
    "TrueMDPPolicy",
    "make_policy",
]
