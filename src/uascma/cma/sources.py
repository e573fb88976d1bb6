"""What an observation source of the abstraction is: the protocols
:class:`uascma.cma.abstraction.Abstraction` draws from. The paper's sampler
(:class:`uascma.cma.abstraction.ObservationSampler`) and the estimated mode's source
(:class:`uascma.cma.estimated.EstimatedObservation`) implement them; both modules import them
from here (re-exported by :mod:`uascma.cma.abstraction`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from uascma.hifi.diagnosis.epochs import Epoch


class ObservationSource(Protocol):
    """Where the observation of an epoch comes from (see :mod:`uascma.cma.abstraction`)."""

    def draw(self, state: str, epoch: Epoch | None = None) -> str:
        """The observation name for the true state name ``state`` at ``epoch`` (None: the
        terminal state the flight ended in)."""
        ...


class RecordingSource(ObservationSource, Protocol):
    """An :class:`ObservationSource` that also records, per epoch, the values behind its
    observation (the estimated mode's :class:`uascma.cma.estimated.EstimatedObservation`)."""

    #: the names of what :meth:`record` returns (the log's extra columns)
    columns: tuple[str, ...]

    def record(self, state: str, epoch: Epoch) -> tuple:
        """The ``columns`` values of the epoch whose true state name is ``state``."""
        ...


__all__ = ["ObservationSource", "RecordingSource"]
