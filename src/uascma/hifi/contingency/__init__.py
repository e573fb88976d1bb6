"""The contingency actions' physics: LandPract, LandASAP and Terminate.

- :mod:`~uascma.hifi.contingency.config` the validated emergency-landing config
  (``configs/landing.toml``);
- :mod:`~uascma.hifi.contingency.landpract` checkpoints on the plan and the pre-flight
  emergency-landing database;
- :mod:`~uascma.hifi.contingency.footprint` the LandASAP reachable footprint and best landing;
- :mod:`~uascma.hifi.contingency.parachute` the Terminate descent under a parachute
  (its loop compiled: :mod:`~uascma.hifi.contingency.parachute_kernels`).

Each is physics of a landing; which one is flown, and when, is decided above (:mod:`uascma.cma`).
"""
