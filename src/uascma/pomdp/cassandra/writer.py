"""The writer of ``.pomdp`` files: single entries (rows when they are dense), floats exact to
the last bit (``repr``, with the decimal point the format asks for), and only ``R(s, a)``, so
that reading the text back returns the same arrays, names, start belief and discount (see
:mod:`uascma.pomdp.cassandra`).
"""

from __future__ import annotations

import gzip
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy import sparse

from uascma.errors import ModelConsistencyError, ModelFileError
from uascma.io import FileWriteError, atomic_write_bytes
from uascma.pomdp.cassandra.lexer import NAME_RE, RESERVED
from uascma.pomdp.cassandra.rows import ROUNDING_TOLERANCE
from uascma.pomdp.tabular import TabularPOMDP


def _float(x: float) -> str:
    """``repr`` of ``x`` with a decimal point, as the format requires (``1e-05`` -> ``1.0e-05``)."""
    text = repr(float(x))
    if "e" in text and "." not in text:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}.0e{exponent}"
    return text


def _default_names(names: Sequence[str]) -> bool:
    return all(name == str(i) for i, name in enumerate(names))


def _check_names(kind: str, names: Sequence[str]) -> None:
    if not names:
        raise ModelConsistencyError(f"cannot write a .pomdp file with no {kind}")
    if _default_names(names):
        return
    for name in names:
        if not isinstance(name, str) or not NAME_RE.match(name) or name in RESERVED:
            raise ModelConsistencyError(
                f"cannot write {kind[:-1]} name {name!r} to a .pomdp file: a name must start "
                f"with a letter, hold only letters, digits, '_' and '-', and not be a keyword")
    if len(set(names)) != len(names):
        raise ModelConsistencyError(f"{kind} names are not unique")


def _check_distribution(what: str, matrix: sparse.csr_array | np.ndarray,
                        shape: tuple[int, ...]) -> None:
    m = sparse.csr_array(matrix)
    if m.shape != shape:
        raise ModelConsistencyError(f"{what} has shape {m.shape}, expected {shape}")
    if m.nnz and (not np.all(np.isfinite(m.data)) or m.data.min() < 0 or m.data.max() > 1):
        raise ModelConsistencyError(f"{what} has a probability outside [0, 1]")
    sums = np.asarray(m.sum(axis=1)).ravel()
    bad = np.flatnonzero(np.abs(sums - 1.0) > ROUNDING_TOLERANCE)
    if len(bad):
        raise ModelConsistencyError(f"{what}: row {int(bad[0])} sums to {sums[bad[0]]:.10g}")


def format_pomdp(pomdp: TabularPOMDP) -> str:
    """The text of ``pomdp`` as a Cassandra ``.pomdp`` file, exact to the last bit of every float.

    Args:
        pomdp: the model; names must be valid ``.pomdp`` names (or ``"0"``, ``"1"``, ...).

    Returns:
        The file's contents, ending with a newline.

    Raises:
        ModelConsistencyError: a name cannot be written, or an array is not a valid model.
    """
    n_s, n_a, n_o = pomdp.n_states, pomdp.n_actions, pomdp.n_observations
    _check_names("states", pomdp.states)
    _check_names("actions", pomdp.actions)
    _check_names("observations", pomdp.observation_names)
    if not 0.0 <= pomdp.discount < 1.0:
        raise ModelConsistencyError(f"discount {pomdp.discount} is not in [0, 1)")
    if len(pomdp.transitions) != n_a or len(pomdp.observations) != n_a:
        raise ModelConsistencyError("need one T and one O matrix per action")
    for a in range(n_a):
        _check_distribution(f"T[{pomdp.actions[a]}]", pomdp.transitions[a], (n_s, n_s))
        _check_distribution(f"O[{pomdp.actions[a]}]", pomdp.observations[a], (n_s, n_o))
    rewards = np.asarray(pomdp.rewards, dtype=float)
    if rewards.shape != (n_s, n_a) or not np.all(np.isfinite(rewards)):
        raise ModelConsistencyError(f"rewards must be finite with shape {(n_s, n_a)}")
    b0 = np.asarray(pomdp.initial_belief, dtype=float)
    _check_distribution("initial belief", b0.reshape(1, -1), (1, n_s))

    def listing(names: Sequence[str]) -> str:
        return str(len(names)) if _default_names(names) else " ".join(names)

    s_name = list(pomdp.states)
    a_name = list(pomdp.actions)
    o_name = list(pomdp.observation_names)
    out = [
        "# POMDP in Cassandra's .pomdp format, written by uascma.",
        "# Rewards are the expected immediate rewards R(s, a).",
    ]
    if not np.all(pomdp.available):
        out.append("# The model's action mask is not representable here and was not written.")
    if pomdp.terminal:
        out.append("# Terminal states (not representable here): "
                   + " ".join(s_name[i] for i in pomdp.terminal))
    out += [
        "",
        f"discount: {_float(pomdp.discount)}",
        "values: reward",
        f"states: {listing(s_name)}",
        f"actions: {listing(a_name)}",
        f"observations: {listing(o_name)}",
        "",
        "start:",
        " ".join(_float(p) for p in b0),
        "",
    ]
    for key, matrices, col_name in (("T", pomdp.transitions, s_name),
                                    ("O", pomdp.observations, o_name)):
        for a in range(n_a):
            m = sparse.csr_array(pomdp.transitions[a] if key == "T" else matrices[a])
            m.sort_indices()
            indptr, indices, data = m.indptr, m.indices, m.data
            n_cols = m.shape[1]
            for r in range(n_s):
                lo, hi = indptr[r], indptr[r + 1]
                cols, vals = indices[lo:hi], data[lo:hi]
                nonzero = vals != 0.0
                cols, vals = cols[nonzero], vals[nonzero]
                if 3 * len(cols) > n_cols and n_cols > 3:
                    row = np.zeros(n_cols)
                    row[cols] = vals
                    out.append(f"{key}: {a_name[a]} : {s_name[r]}")
                    out.append(" ".join(_float(p) for p in row))
                else:
                    prefix = f"{key}: {a_name[a]} : {s_name[r]} : "
                    out.extend(f"{prefix}{col_name[c]} {_float(p)}"
                               for c, p in zip(cols.tolist(), vals.tolist(), strict=True))
            out.append("")
    for a in range(n_a):
        for s in np.flatnonzero(rewards[:, a]).tolist():
            out.append(f"R: {a_name[a]} : {s_name[s]} : * : * {_float(rewards[s, a])}")
    out.append("")
    return "\n".join(out)


def write_pomdp(pomdp: TabularPOMDP, path: str | os.PathLike[str]) -> None:
    """Write ``pomdp`` to ``path`` atomically (a temporary file in the same folder, then rename).

    Args:
        pomdp: the model (see :func:`format_pomdp` for what can be written).
        path: the destination; a name ending in ``.gz`` is written gzip-compressed.

    Raises:
        ModelConsistencyError: the model cannot be written.
        ModelFileError: the file cannot be written.
    """
    data = format_pomdp(pomdp).encode("ascii")
    if Path(path).suffix == ".gz":
        data = gzip.compress(data, mtime=0)
    try:
        atomic_write_bytes(path, data)
    except FileWriteError as exc:  # a refused target, a full disk: the file is left as it was
        raise ModelFileError(str(exc).removeprefix(f"{path}: "), path=str(path)) from exc


__all__ = ["format_pomdp", "write_pomdp"]
