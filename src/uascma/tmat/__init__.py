"""The transition-matrix simulator (paper, "Transition Matrix Simulations") and the evaluation of
one cell (its sweep over cells is a campaign: :mod:`uascma.campaign.tmat_sweep`)."""

from uascma.tmat.simulator import RunRecords, TransitionMatrixSimulator

__all__ = ["RunRecords", "TransitionMatrixSimulator"]
