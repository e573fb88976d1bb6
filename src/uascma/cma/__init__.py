"""Where the high-fidelity simulator meets the decision model.

- :mod:`~uascma.cma.abstraction` the continuous flight to the MDP's abstract state and the
  POMDP's observation (1 Hz): the observer the fault monitor hands each epoch's physics to;
- :mod:`~uascma.cma.executive` the CMA executive, a 1 Hz decision hook of the flight loop that
  asks a policy and flies its action;
- :mod:`~uascma.cma.scenarios` one Monte Carlo flight of a campaign: its scenario draw and its
  outcome;
- :mod:`~uascma.cma.case_study` the paper's case study from one command.

It imports :mod:`uascma.hifi` (physics) and :mod:`uascma.policies` / :mod:`uascma.model`
(decisions); neither of those imports it.
"""
