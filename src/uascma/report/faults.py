"""The fault layer's figure of a flight (``faults.png`` of ``uascma fly --out`` and of the case
study): spall size and t_RUL, motor currents, t_EOD with the margins, IMM mode probabilities and
the abstract state, from a :class:`uascma.hifi.diagnosis.faults.FaultMonitor`'s logs and the
states of its observer (:class:`uascma.cma.abstraction.Abstraction`).

Drawn on a :class:`matplotlib.figure.Figure` (no global figure state, no backend switch).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from uascma.cma.abstraction import Abstraction
from uascma.io import save_figure

if TYPE_CHECKING:
    from uascma.hifi.diagnosis.faults import FaultMonitor


def figure_faults(mon: FaultMonitor, path: str | Path,
                  states: Iterable[tuple[float, str]] | None = None) -> Path:
    """Spall size and t_RUL, motor currents, t_EOD and RM, IMM mode probabilities and the
    abstract state over the flight, with the spall onset, the jam and the IMM's declaration
    marked; written to ``path`` (PNG, 90 dpi). Returns the path.

    ``states``: ``(t_s, state)`` of each epoch for the abstract-state panel; by default those of
    the monitor's observer when it is the decision layer's :class:`Abstraction`, else none.
    """
    if states is None and isinstance(mon.observer, Abstraction):
        states = mon.observer.epoch_states()
    sec = np.asarray(mon.second_log)
    cur = np.asarray(mon.motor_current_log)
    imm = np.asarray(mon.imm_log)
    fig = Figure(figsize=(9, 12))
    ax = fig.subplots(5, 1, sharex=True)
    t = sec[:, 0]
    ax[0].plot(t, sec[:, 1] * 1e3, color="tab:brown")
    ax[0].set_ylabel("spall size (mm)")
    a0 = ax[0].twinx()
    rul = np.where(sec[:, 2] < mon.cfg.bearing.healthy_rul_s, sec[:, 2], np.nan)
    a0.plot(t, rul, color="tab:gray", ls="--")
    a0.set_ylabel("t_RUL (s)")
    for k in range(cur.shape[1] - 1):
        ax[1].plot(cur[:, 0], cur[:, 1 + k], label=f"motor {k + 1}")
    ax[1].set_ylabel("motor current (A)")
    ax[1].legend(ncol=6, fontsize=7)
    ax[2].plot(t, sec[:, 5], color="tab:blue")
    ax[2].set_ylabel("t_EOD (s)")
    a2 = ax[2].twinx()
    a2.plot(t, sec[:, 4], color="tab:red")
    a2.plot(t, np.clip(sec[:, 3], -2.0, 1.0), color="tab:purple", ls=":")
    a2.set_ylabel("RM (red), MM (purple, clipped)")
    for k in range(imm.shape[1] - 2):
        ax[3].plot(imm[:, 0], imm[:, 2 + k], label="nominal" if k == 0 else f"rotor {k} out")
    ax[3].set_ylabel("IMM mode probability")
    ax[3].legend(ncol=4, fontsize=7)
    rows = list(states or ())
    names = sorted({r[1] for r in rows})
    ax[4].step([r[0] for r in rows], [names.index(r[1]) for r in rows], where="post")
    ax[4].set_yticks(range(len(names)), names, fontsize=7)
    ax[4].set_xlabel("time (s)")
    marks = (mon.spall.onset_s if mon.spall and mon.spall.active else None,
             mon.spall.jam_time_s if mon.spall else None, mon.jam_detected_s)
    for a in ax:
        for tt in marks:  # spall onset, jam, IMM declaration
            if tt is not None:
                a.axvline(tt, color="k", lw=0.6, ls="--")
    fig.tight_layout()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, p, dpi=90)
    return p


__all__ = ["figure_faults"]
