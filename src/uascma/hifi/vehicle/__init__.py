"""The vehicle: airframe, GNC, motors, battery, degradation, wind, trajectories, the flight loop.

- :mod:`~uascma.hifi.vehicle.airframe` mass properties, rotor geometry, control allocation;
- :mod:`~uascma.hifi.vehicle.control` GNC gains;
- :mod:`~uascma.hifi.vehicle.kernels` the 200 Hz loop (rigid body, motors, geometric control,
  allocation, battery) as scalar code over flat arrays, and
  :mod:`~uascma.hifi.vehicle.kernel_paths` the two ways to run it (compiled by numba, or the
  same source as plain Python);
- :mod:`~uascma.hifi.vehicle.battery` LiPo packs and end-of-discharge prediction,
  :mod:`~uascma.hifi.vehicle.degradation` power and capacity fade (battery health);
- :mod:`~uascma.hifi.vehicle.motor` bearing spalling, remaining useful life, the jam;
- :mod:`~uascma.hifi.vehicle.wind` steady wind, turbulence, gusts;
- :mod:`~uascma.hifi.vehicle.trajectory` reference trajectories;
- :mod:`~uascma.hifi.vehicle.flight` the multi-rate loop, hooks, exit status, flight record.

Nothing here knows of the city, of diagnosis or of contingency landings.
"""
