"""Which of our files is which figure of the paper: the table the reproduce index, the claims
pages and the docs share."""

from __future__ import annotations

from pathlib import Path

#: (paper figure label, what it shows, our files relative to the reproduce folder)
PAPER_FIGURES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("fig:top_down_mahattan", "Top-down view of Manhattan with the nominal flight path and the "
     "contingency landing sites", ("case-study/map_landing_sites.png", "case-study/map_top.png")),
    ("fig:mahattan_3D_flightTraj", "3-D Manhattan with the nominal flight path and the "
     "pre-planned checkpoints", ("case-study/flight_3d.png",)),
    ("fig:footprintEOD", "Multicopter footprint for different battery EOD values, initial "
     "velocity 9 m/s", ("case-study/footprint_cone.png",)),
    ("fig:LandPract", "Emergency landing plans from checkpoints, computed before flight",
     ("case-study/map_landing_sites.png",)),
    ("fig:RewSen", "Reward sensitivity: optimal action per risk quadrant",
     ("mdp/sensitivity.png",)),
    ("fig:EODPolicy", "EOD and remaining flight time with the policy (case study)",
     ("case-study/eod_remaining_time.png",)),
    ("fig:CurrPolicy", "Motor currents after the reconfiguration (case study)",
     ("case-study/motor_currents.png",)),
    ("fig:OptPolicy", "Time series of the contingency management policy's execution",
     ("case-study/cma_actions.png", "case-study/faults.png")),
    ("fig:LandPracPolicy", "3-D execution of the CMA MDP policy: actual and nominal plan, "
     "checkpoints", ("case-study/flight_3d.png",)),
    ("fig:FvsSP", "High fidelity: original mission completion vs safe flights, poor battery, "
     "95 % bounds", ("hifi/report/completion_vs_safety_P.png",)),
    ("fig:FvsSM", "High fidelity: completion vs safety, medium battery",
     ("hifi/report/completion_vs_safety_M.png",)),
    ("fig:FvsSG", "High fidelity: completion vs safety, good battery",
     ("hifi/report/completion_vs_safety_G.png",)),
    ("fig:ObsMissSafety", "High fidelity: safety and completion rates by battery health at "
     "P_o 0.6, 0.8 and 1.0", ("hifi/report/rates_by_battery_po0.6.png",
                             "hifi/report/rates_by_battery_po0.8.png",
                             "hifi/report/rates_by_battery_po1.png")),
    ("fig:tmat1", "Transition matrix: completion vs safety, 95 % bounds (the paper shows poor "
     "battery; we draw every battery health)", ("tmat/report/completion_vs_safety_P.png",
                                                 "tmat/report/completion_vs_safety_M.png",
                                                 "tmat/report/completion_vs_safety_G.png")),
    ("fig:tmat2", "Transition matrix: average undiscounted reward, 2-sigma bounds",
     ("tmat/report/reward_vs_pobs_P.png", "tmat/report/reward_vs_pobs_M.png",
      "tmat/report/reward_vs_pobs_G.png")),
    # drawn from the config's factor graph and the executive's source (report/model_figures.py)
    ("fig:BayesNet", "State transition graph of the CMA MDP: state factors at t and t+1, the "
     "action, the end states", ("model/bayes_net.png",)),
    ("fig:DecompDDN", "Decomposed DDN: battery health and RM, motor health and MM, completion, "
     "failure", ("model/ddn.png",)),
    ("fig:systemDiag", "System diagram: what the CMA executive calls each second",
     ("model/system_diagram.png",)),
)
#: figures of the paper that are not results of our system, and why
NOT_COVERED = (
    ("fig:oneStateOptim", "a diagram; its Q-values are in mdp/explain.json and below"),
)
OSM_NOTICE = ("Map data (c) OpenStreetMap contributors, available under the Open Database "
              "License (ODbL), openstreetmap.org/copyright.")


def missing_figures(folder: str | Path) -> list[str]:
    """The files of :data:`PAPER_FIGURES` a reproduce folder does not hold (a campaign spec
    without P_o 0.6 cells has no figure for them, for example)."""
    return sorted({f for _, _, files in PAPER_FIGURES for f in files
                   if not (Path(folder) / f).exists()})


__all__ = ["NOT_COVERED", "OSM_NOTICE", "PAPER_FIGURES", "missing_figures"]
