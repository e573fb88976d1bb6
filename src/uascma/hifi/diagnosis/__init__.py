"""Diagnosis and prognosis of the high-fidelity flight, compiled: the fault layer's kernels.

- :mod:`~uascma.hifi.diagnosis.imm_kernels`: the IMM cycle (interaction, per-mode Kalman
  prediction and update, mode probabilities, the declaration rule) and the model matrices, the
  one source of the filter that :class:`uascma.hifi.diagnosis.imm.IMM` and the compiled loop both
  run;
- :mod:`~uascma.hifi.diagnosis.prognosis`: bearing-spall growth by Paris' law over a filter
  step and the time to the jam under a predicted load (the compiled counterparts of
  :mod:`uascma.hifi.vehicle.motor`, which stays the readable model and the tests' oracle);
- :mod:`~uascma.hifi.diagnosis.loop`: the fault layer inside the compiled flight loop (IMM at
  20 Hz, spall growth and jam, EOD and prognosis, each epoch's margins), which leaves
  the compiled code only when Python must act: a hook is due (the CMA's 1 Hz decision), the
  IMM declares a failure (the reconfiguration), a low-voltage event is injected, or a buffer
  needs room.

The Python-level objects (:class:`uascma.hifi.diagnosis.faults.FaultMonitor`,
:class:`uascma.hifi.diagnosis.imm.IMM`)
stay where they are; this package holds what runs compiled, and
:mod:`~uascma.hifi.diagnosis.epochs`, the record of each decision epoch's physics the monitor
hands to its observer (the seam with :mod:`uascma.cma.abstraction`).
"""
