"""uascma: risk-aware MDP and POMDP contingency management autonomy for multirotor UAS.

The main pieces, importable from here (loaded on first use), one verb per concept (build, solve,
make, simulate, fly, run)::

    import uascma

    config = uascma.load_model_config()                 # the paper's validated config
    mdp = uascma.build_cma_mdp(config)                  # 112 states, 4 actions
    policy = uascma.ValueIteration().solve(mdp)         # a solver is a config; it returns a policy
    pomdp = uascma.build_cma_pomdp(config, p_obs=0.8, battery="P")
    alpha = uascma.SARSOPSolver(precision=1e-2, timeout=30).solve(pomdp)
    cma = uascma.make_policy("map-mdp", p_obs=0.8, battery="P")   # one of the paper's policies
    runs = uascma.TransitionMatrixSimulator(pomdp).simulate(cma, runs=1000, steps=100, seed=0)
    record = uascma.fly(battery="G", seed=1)            # the high-fidelity delivery flight
    record, monitor = uascma.fly_with_faults(battery="P", seed=3, random_faults=True)
    record, monitor, executive, mission = uascma.fly_with_cma(   # the CMA in the loop
        cma, pomdp, cache_dir="cache/", battery="P", seed=3, random_faults=True, p_obs=0.8)
    record, monitor, executive, mission = uascma.run_case_study("case/")  # the paper's case study
    uascma.run_campaign(uascma.load_spec("configs/quick.toml"), "quick/", workers=2)
    exact = uascma.verify_policy("true-mdp", battery="P")  # exact P(failure), ... (docs/verify.md)
    from uascma.reproduce import reproduce              # the paper's results end to end
    reproduce("reproduce/", quick=True)

The Gymnasium environments (the ``envs`` extra) are :class:`CMATransitionMatrixEnv` and
:class:`CMAHighFidelityEnv`, registered as ``uascma/CMA-TransitionMatrix-v0`` and
``uascma/CMA-HighFidelity-v0`` when :mod:`uascma.envs` is imported.
"""

from __future__ import annotations

import importlib
import logging as _logging
from typing import Any

from uascma import numerics as _numerics

# a library's etiquette: its records go nowhere until the program configures logging (the
# ``uascma`` command does: uascma.cli.app.logging_to_stderr); each module logs to its own
# ``uascma.<module>`` logger
_logging.getLogger(__name__).addHandler(_logging.NullHandler())

# NumPy's CPU dispatch capped before anything imports NumPy, so that results do not depend on
# which CPU computed them (uascma.numerics; UASCMA_NUMERICS=native keeps NumPy's own choice)
_numerics.apply()

__version__ = "0.1.0"

#: public name -> module that defines it
_EXPORTS = {
    "load_model_config": "uascma.model.config",
    "build_cma_mdp": "uascma.model.mdp",
    "build_cma_pomdp": "uascma.model.pomdp",
    "TabularMDP": "uascma.pomdp.tabular",
    "TabularPOMDP": "uascma.pomdp.tabular",
    "check_mdp": "uascma.pomdp.tabular",
    "check_pomdp": "uascma.pomdp.tabular",
    "ValueIteration": "uascma.pomdp.mdpsolvers",
    "PolicyIteration": "uascma.pomdp.mdpsolvers",
    "LinearProgram": "uascma.pomdp.mdpsolvers",
    "QMDPSolver": "uascma.pomdp.qmdp",
    "FIBSolver": "uascma.pomdp.fib",
    "SARSOPSolver": "uascma.pomdp.sarsop",
    "AlphaVectorPolicy": "uascma.pomdp.policy",
    "DiscreteUpdater": "uascma.pomdp.updater",
    "read_pomdp": "uascma.pomdp.cassandra",
    "write_pomdp": "uascma.pomdp.cassandra",
    "make_policy": "uascma.policies",
    "TransitionMatrixSimulator": "uascma.tmat",
    "load_spec": "uascma.campaign",
    "run_campaign": "uascma.campaign",
    "verify_policy": "uascma.analysis.verify",
    "calibrate_from_counts": "uascma.model.calibrate",
    "OccupationMeasureLP": "uascma.pomdp.cmdp",
    "fly": "uascma.hifi.mission",
    "fly_with_faults": "uascma.hifi.fault_flights",
    "fly_with_cma": "uascma.cma.executive",
    "run_case_study": "uascma.cma.case_study",
    "CMATransitionMatrixEnv": "uascma.envs",
    "CMAHighFidelityEnv": "uascma.envs",
}

#: exports that need an optional extra: name -> (module it needs, extra)
_EXTRAS = {"CMATransitionMatrixEnv": ("gymnasium", "envs"),
           "CMAHighFidelityEnv": ("gymnasium", "envs")}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'uascma' has no attribute {name!r}")
    try:
        value = getattr(importlib.import_module(module), name)
    except ModuleNotFoundError as exc:
        needs = _EXTRAS.get(name)
        if needs is None or exc.name != needs[0]:
            raise
        raise ImportError(f"uascma.{name} needs {needs[0]}: pip install 'uascma[{needs[1]}]'"
                          ) from exc
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
