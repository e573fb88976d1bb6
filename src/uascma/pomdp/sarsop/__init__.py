"""SARSOP point-based POMDP solver, one module per algorithm phase (NativeSARSOP.jl layout)."""

from uascma.pomdp.sarsop.solver import SARSOP_REVISION, SARSOPSolver, SolverSettingsError

__all__ = ["SARSOP_REVISION", "SARSOPSolver", "SolverSettingsError"]
