"""The CMA beside a real autopilot, over MAVLink (docs/mavlink.md).

- :mod:`uascma.mavlink.bridge`: the bridge (``uascma serve --mavlink``): the CMA executive once a
  second on the vehicle's telemetry, its actions sent as MAVLink commands;
- :mod:`uascma.mavlink.telemetry`: the telemetry held, bad messages counted and dropped, the
  CMA's observation built from it;
- :mod:`uascma.mavlink.vehicle`: the high-fidelity simulator as a MAVLink vehicle
  (``uascma fly --mavlink``, lock-step);
- :mod:`uascma.mavlink.landing`: LandASAP's landing site, the nearest usable one within reach;
- :mod:`uascma.mavlink.replay`: the decisions over a recorded telemetry log (``uascma replay``);
- :mod:`uascma.mavlink.protocol`: the MAVLink numbers and the action-to-command mapping.

pymavlink (the ``mavlink`` extra) is imported only where a link or a log is opened.
"""
