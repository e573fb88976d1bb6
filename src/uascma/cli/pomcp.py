"""The ``--pomcp-*`` options of the commands that take ``--policy`` (``tmat run``, ``tmat sweep``,
``fly``), in a module that imports nothing heavy: the parser is built before any command runs.
:func:`uascma.policies.online.pomcp_options` turns the parsed values into policy settings.
"""

from __future__ import annotations

import argparse

from uascma.names import (
    DEFAULT_DESPOT_TRIALS,
    DEFAULT_POMCP_EXPLORATION,
    DEFAULT_POMCP_PRIOR_VISITS,
    DEFAULT_POMCP_SIMULATIONS,
    DEFAULT_POMCPOW_SIMULATIONS,
)


def add_pomcp_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--pomcp-sims``, ``--pomcp-seconds``, ``--pomcp-exploration``, ``--pomcp-rollout``
    and ``--pomcp-belief`` (they matter with ``--policy pomcp``), ``--despot-trials`` (with
    ``--policy despot``) and ``--pomcpow-sims`` (with ``--policy pomcpow``) to an ``argparse``
    parser."""
    group = parser.add_argument_group("pomcp (online planner)")
    group.add_argument("--pomcp-sims", metavar="N", type=float, default=None,
                       help=f"simulations per decision (default {DEFAULT_POMCP_SIMULATIONS}; "
                            "with --pomcp-seconds: a cap)")
    group.add_argument("--pomcp-seconds", metavar="S", type=float, default=None,
                       help="seconds per decision instead of a number of simulations")
    group.add_argument("--pomcp-exploration", metavar="C", type=float, default=None,
                       help=f"UCB exploration constant (default {DEFAULT_POMCP_EXPLORATION})")
    group.add_argument("--pomcp-rollout", choices=("mdp", "random"), default=None,
                       help="default policy of the rollouts (default mdp)")
    group.add_argument("--pomcp-prior-visits", metavar="K", type=int, default=None,
                       help=f"new nodes start at the MDP's Q-values as if tried K times "
                            f"(default {DEFAULT_POMCP_PRIOR_VISITS}; 0: plain POMCP)")
    group.add_argument("--pomcp-belief", choices=("particle", "exact"), default=None,
                       help="particle belief (default), or the simulator's exact belief at "
                            "the root")
    group = parser.add_argument_group("despot and pomcpow (online planners from the exact "
                                      "belief)")
    group.add_argument("--despot-trials", metavar="N", type=float, default=None,
                       help=f"DESPOT's trials per decision (default {DEFAULT_DESPOT_TRIALS})")
    group.add_argument("--pomcpow-sims", metavar="N", type=float, default=None,
                       help=f"POMCPOW's simulations per decision (default "
                            f"{DEFAULT_POMCPOW_SIMULATIONS}; its UCB constant is "
                            f"--pomcp-exploration's)")
