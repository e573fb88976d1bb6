# The uascma docs site: `mkdocs build --strict` (tests/test_docs.py runs it), `mkdocs serve`.
site_name: uascma
site_description: Risk-aware MDP and POMDP contingency management autonomy for multirotor UAS
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

hooks:
  - mkdocs_hooks.py   # the CLI reference, the top-level API and the examples' sources

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            merge_init_into_class: true

# outputs of the calibration experiment (docs/verify.md), built but not in the navigation
not_in_nav: |
  /calibration/
  /results/
  /fit/
  /robustness/

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The decision model: model.md
  - Transition-matrix simulation: tmat.md
  - High-fidelity flight: hifi.md
  - Faults and their detection: faults.md
  - Emergency landing: landing.md
  - The CMA in the loop: cma.md
  - Why policies terminate: terminations.md
  - "The CMA beside an autopilot (MAVLink)": mavlink.md
  - Campaigns and reproduce: campaigns.md
  - Campaigns on a cluster: cluster.md
  - The paper's results (full size): paper-results.md
  - "The claims ledger": claims-api.md
  - Verification, constrained MDP, calibration: verify.md
  - "Observations from estimators": observations.md
  - The open numbers, fitted: fit.md
  - Robustness of the findings: robustness.md
  - "POMCP: an online planner": pomcp.md
  - "Online planners: DESPOT, POMCPOW": online.md
  - Gymnasium environments: envs.md
  - Architecture: architecture.md
  - Command line: cli.md
  - Reliability: reliability.md
  - Reproducibility across machines: reproducibility.md
  - Examples:
      - examples/index.md
      - Solve the MDP: examples/solve_mdp.md
      - Compare the policies: examples/compare_policies.md
      - The case study: examples/case_study.md
      - Q-learning: examples/q_learning.md
      - A campaign on Dask: examples/campaign_dask.md
  - API reference:
      - api/index.md
      - uascma.model: api/model.md
      - uascma.pomdp: api/pomdp.md
      - uascma.policies: api/policies.md
      - uascma.tmat: api/tmat.md
      - uascma.campaign: api/campaign.md
      - uascma.hifi: api/hifi.md
      - uascma.cma: api/cma.md
      - uascma.envs: api/envs.md
      - uascma.mavlink: api/mavlink.md
      - verify, reproduce, report: api/analysis.md
