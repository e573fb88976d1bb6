"""Names the command line offers as choices, in a module that imports nothing heavy.

The parser of ``uascma`` is built before any command runs, so its help texts take these from
here rather than from :mod:`uascma.policies` or :mod:`uascma.analysis.verify` (which import NumPy,
SciPy
and numba); those modules re-export them, so each name has this one source.
"""

from __future__ import annotations

#: The policies, in the order the figures show them; ``constrained-mdp`` (not in the paper) is
#: the safety-constrained policy of :mod:`uascma.policies.constrained`, ``pomcp``, ``despot``
#: and ``pomcpow`` (not in the paper) the online planners of :mod:`uascma.policies.online`.
POLICY_NAMES: tuple[str, ...] = ("true-mdp", "obs-mdp", "map-mdp", "pomdp", "qmdp", "noop",
                                 "constrained-mdp", "pomcp", "despot", "pomcpow")
#: The policies that plan online, searching at every decision (no policy is solved ahead)
ONLINE_POLICIES: tuple[str, ...] = ("pomcp", "despot", "pomcpow")

#: The solver settings each policy is made with (the groups of
#: :class:`uascma.policies.PolicySettings`): ``sarsop`` (``sarsop_*``: solved by SARSOP, slowly,
#: and cached; a campaign solves it once before its runs), ``pomcp`` (``pomcp_*``: an online
#: planner, searching at every decision), ``despot`` and ``pomcpow`` (``despot_trials``,
#: ``pomcpow_simulations``: their budgets). A command refuses the options of a group for a
#: policy that does not take it; a policy not named here takes none.
POLICY_SETTINGS: dict[str, tuple[str, ...]] = {"pomdp": ("sarsop",), "pomcp": ("pomcp",),
                                               "despot": ("despot",), "pomcpow": ("pomcpow",)}


def policies_taking(group: str, policies: tuple[str, ...] | list[str] = POLICY_NAMES
                    ) -> tuple[str, ...]:
    """The policies of ``policies`` made with the settings ``group`` (:data:`POLICY_SETTINGS`)."""
    return tuple(p for p in policies if group in POLICY_SETTINGS.get(p, ()))


#: Policies whose chain is finite and so can be verified exactly (:mod:`uascma.analysis.verify`).
VERIFIABLE_POLICIES: tuple[str, ...] = ("true-mdp", "noop", "constrained-mdp", "obs-mdp")

#: SARSOP's default target gap at b0 (reward units) and time limit per solve (s): the policies'
#: settings (:class:`uascma.policies.PolicySettings`), ``--sarsop-precision`` /
#: ``--sarsop-timeout`` and a campaign's absent ``[solver]`` keys
DEFAULT_SARSOP_PRECISION = 1e-3
DEFAULT_SARSOP_TIMEOUT_S = 60.0
#: A Dask run's defaults (s): how long the scheduler has to answer (``--connect-timeout``), and
#: how long a run waits while the scheduler has no worker (``--no-worker-timeout``)
DEFAULT_CONNECT_TIMEOUT_S = 20.0
DEFAULT_NO_WORKER_TIMEOUT_S = 60.0
#: ``pomcp``'s default budget: simulations per decision
DEFAULT_POMCP_SIMULATIONS = 1000
#: ``pomcp``'s prior: new nodes start at the MDP's Q-values, worth this many simulations each.
#: With 5, POMCP fell short of SARSOP at P_o 1.0, battery G (-2.47 +- 0.37 per run over 300
#: transition-matrix runs: unnecessary emergency landings); 20 ties it there (docs/pomcp.md,
#: the slow grid test checks all 12 cells of the paper)
DEFAULT_POMCP_PRIOR_VISITS = 20
#: ``pomcp``'s UCB constant on the CMA model. The one-step reward range (0.78, the generic
#: default of uascma.pomdp.pomcp) starves NoOp once a landing's optimistic rollout value is
#: ahead: from 400 beliefs of flights at P_o 0.8, battery P, 1000 simulations with the default
#: 20 prior visits disagreed with SARSOP in 3 with c = 0.78, in 2 with c = 2 and in 1 with c = 4
#: (with 5 prior visits: 6, 1, 0); the slow grid test checks the mean reward against SARSOP's
#: at the paper's 12 cells (docs/pomcp.md)
DEFAULT_POMCP_EXPLORATION = 4.0
#: ``despot``'s budget on the CMA model: trials of its 500 scenarios per decision (a decision
#: of 50 trials takes a few ms; its return over the six cells at P_o 0.6 and 0.8 is in
#: BENCHMARKS.md, "Online planners against SARSOP")
DEFAULT_DESPOT_TRIALS = 50
#: ``pomcpow``'s budget on the CMA model: simulations per decision (its UCB constant is
#: ``pomcp``'s, :data:`DEFAULT_POMCP_EXPLORATION`, for the same reason)
DEFAULT_POMCPOW_SIMULATIONS = 2000

#: What the CMA observes in a high-fidelity flight (docs/observations.md): ``synthetic``, the
#: paper's flips of the true state at ``P_o``; ``estimated``, readings of the flight's own
#: estimators (:mod:`uascma.hifi.diagnosis.estimators`, :mod:`uascma.cma.estimated`).
OBSERVATION_MODES: tuple[str, ...] = ("synthetic", "estimated")

#: The GNC/diagnosis profiles a flight or a campaign may select (``uascma fly --profile``, a
#: campaign spec's ``[hifi] profile``): ``uascma``, this simulator's own choices (the packaged
#: configs), and ``paper``, the choices of the paper's simulator. What each one sets is
#: :data:`uascma.hifi.config.GNC_PROFILES` (docs/faults.md, "GNC/diagnosis profiles").
GNC_PROFILE_NAMES: tuple[str, ...] = ("uascma", "paper")
#: How a bearing spall grows to the jam in a high-fidelity flight (docs/faults.md):
#: ``deterministic``, Paris' law with the fault config's constants to a fixed threshold;
#: ``random``, a Paris C and a seizure size drawn per bearing from the flight's seed.
SPALL_PROCESSES: tuple[str, ...] = ("deterministic", "random")

#: What the CMA executive does with a landing already chosen (docs/terminations.md):
#: ``redecide``, the CMA stays active during the landing with the flight status's reduced
#: action set (the paper's case study; the default); ``commit``, a landing once chosen is flown
#: to its end: during ELPract and ELASAP only NoOp and Terminate are executed (a LandASAP chosen
#: during a LandPract landing is executed as NoOp).
LANDING_MODES: tuple[str, ...] = ("redecide", "commit")
