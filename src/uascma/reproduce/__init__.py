"""``uascma reproduce``: the paper's results end to end into one folder.

- :mod:`~uascma.reproduce.pipeline` the steps (MDP, both campaigns, the case study, the
  report), resumable through ``steps.json`` (:mod:`~uascma.reproduce.manifest`);
- :mod:`~uascma.reproduce.index` the folder's index, ``report.html`` and ``summary.md``.
"""

from uascma.reproduce.manifest import read_manifest
from uascma.reproduce.pipeline import (
    EXPLAINED_STATE,
    SPECS,
    STEPS,
    campaign_spec_path,
    reproduce,
    reproduce_configs,
    solve_mdp_step,
)

__all__ = ["EXPLAINED_STATE", "SPECS", "STEPS", "campaign_spec_path", "read_manifest",
           "reproduce", "reproduce_configs", "solve_mdp_step"]
