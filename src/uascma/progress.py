"""The one progress-callback type of the package.

Every public function that reports progress takes ``progress: ProgressCallback | None`` and
calls it with a :class:`ProgressEvent`: what is progressing (``step``), how far (``done`` of
``total``), in which unit, and, for a step that has something to say at each update, a ``note``
(a fit's best objective so far, say). The callback runs in the caller's process and thread; an
exception it raises stops the work as the function's own would.

    from uascma.campaign import load_spec, run_campaign

    def show(ev):
        print(f"{ev.step}: {ev.done}/{ev.total} {ev.unit}s {ev.note}")

    run_campaign(load_spec("configs/quick.toml"), "quick/", progress=show)

The functions that take one: :func:`uascma.campaign.run_campaign` (step ``campaign``, tasks),
:func:`uascma.campaign.tmat_sweep.run_sweep` (the same), :func:`uascma.tmat.cell.run_cell`
(``tmat cell``, runs), :func:`uascma.analysis.robustness.run_robustness` (``robustness``, models),
:func:`uascma.analysis.fit.fit` and its two checks (``fit``, ``identifiability``, ``profile``),
:func:`uascma.reproduce.reproduce` (each step's campaign, named by the step) and
:func:`uascma.reproduce.counterfactuals.run_counterfactuals` (``VARIANT/STEP``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class ProgressEvent:
    """One progress update.

    Attributes:
        step: what is progressing (``campaign``, ``tmat cell``, a reproduce step's name, ...).
        done: units finished so far (``0 <= done <= total``).
        total: units in all.
        unit: what one unit is, singular (``task``, ``run``, ``model``, ``generation``).
        note: a line about this update, or ``""``.
    """

    step: str
    done: int
    total: int
    unit: str = "task"
    note: str = ""


#: The type of every progress callback the package takes.
ProgressCallback = Callable[[ProgressEvent], None]


def report(progress: ProgressCallback | None, step: str, done: int, total: int,
           unit: str = "task", note: str = "") -> None:
    """Call ``progress`` (if any) with the event of these fields."""
    if progress is not None:
        progress(ProgressEvent(step, done, total, unit, note))


def relabel(progress: ProgressCallback | None, step: str) -> ProgressCallback | None:
    """``progress`` with every event's ``step`` replaced by ``step`` (a pipeline names the
    campaign it runs after its own step); ``None`` stays ``None``."""
    if progress is None:
        return None
    inner = progress

    def call(ev: ProgressEvent) -> None:
        inner(replace(ev, step=step))

    return call
