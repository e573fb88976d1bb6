"""Alpha-vector policy: a set of linear value functions over beliefs, each tagged with an action.

``value(b) = max_k alpha_k . b`` and ``action(b)`` is the action of the maximising vector. The
policy saves to an own ``.npz`` format (with names) and reads and writes the APPL/SARSOP
``.policy`` XML format so that policies move between tools.
"""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from uascma.errors import ModelFileError
from uascma.io import atomic_open, load_npz, read_bytes

_FORMAT_TAG = "uascma-alpha-vector-policy-1"


def _atomic_write_bytes(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """Write ``write(binary handle)`` to ``path`` atomically (see :mod:`uascma.io`)."""
    with atomic_open(path, "wb") as handle:
        write(handle)


@dataclass(frozen=True, eq=False)
class AlphaVectorPolicy:
    """A POMDP policy given by alpha vectors.

    Attributes:
        alphas: ``(K, S)`` array, value of each vector at each state (reward units).
        alpha_actions: ``(K,)`` int array, the action index of each vector.
        action_names: names of the model's actions (index order); ``()`` if unknown.
        state_names: names of the model's states (index order); ``()`` if unknown.
    """

    alphas: np.ndarray
    alpha_actions: np.ndarray
    action_names: tuple[str, ...] = ()
    state_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        alphas = np.atleast_2d(np.asarray(self.alphas, dtype=float))
        acts = np.asarray(self.alpha_actions, dtype=np.int64).reshape(-1)
        if alphas.shape[0] != acts.shape[0]:
            raise ValueError(f"{alphas.shape[0]} alpha vectors but {acts.shape[0]} actions")
        if alphas.shape[0] == 0:
            raise ValueError("an alpha-vector policy needs at least one vector")
        if self.state_names and len(self.state_names) != alphas.shape[1]:
            raise ValueError(f"{len(self.state_names)} state names for vectors of length "
                             f"{alphas.shape[1]}")
        object.__setattr__(self, "alphas", alphas)
        object.__setattr__(self, "alpha_actions", acts)
        object.__setattr__(self, "action_names", tuple(self.action_names))
        object.__setattr__(self, "state_names", tuple(self.state_names))

    @property
    def n_vectors(self) -> int:
        return int(self.alphas.shape[0])

    @property
    def n_states(self) -> int:
        return int(self.alphas.shape[1])

    def _check_beliefs(self, beliefs: np.ndarray) -> np.ndarray:
        b = np.asarray(beliefs, dtype=float)
        if b.shape[-1] != self.n_states:
            raise ValueError(f"belief has {b.shape[-1]} entries, policy has {self.n_states} "
                             "states")
        return b

    def best_vector(self, belief: np.ndarray) -> int:
        """Index of the vector that is maximal at ``belief`` (shape ``(S,)``)."""
        return int(np.argmax(self.alphas @ self._check_beliefs(belief)))

    def value(self, belief: np.ndarray) -> float:
        """``max_k alpha_k . b`` at one belief of shape ``(S,)`` (reward units)."""
        return float(np.max(self.alphas @ self._check_beliefs(belief)))

    def action(self, belief: np.ndarray) -> int:
        """Action index of the maximising vector at one belief of shape ``(S,)``."""
        return int(self.alpha_actions[self.best_vector(belief)])

    def values(self, beliefs: np.ndarray) -> np.ndarray:
        """Batched :meth:`value`: ``(N, S)`` beliefs to ``(N,)`` values."""
        b = np.atleast_2d(self._check_beliefs(beliefs))
        result: np.ndarray = np.max(b @ self.alphas.T, axis=1)
        return result

    def actions(self, beliefs: np.ndarray) -> np.ndarray:
        """Batched :meth:`action`: ``(N, S)`` beliefs to ``(N,)`` action indices."""
        b = np.atleast_2d(self._check_beliefs(beliefs))
        result: np.ndarray = self.alpha_actions[np.argmax(b @ self.alphas.T, axis=1)]
        return result

    def action_name(self, belief: np.ndarray) -> str:
        """Name of :meth:`action` (needs ``action_names``)."""
        return self.action_names[self.action(belief)]

    # ------------------------------------------------------------------ own format

    def save(self, path: str | os.PathLike[str], *, header: dict[str, Any] | None = None) -> None:
        """Save to ``path`` as ``.npz`` (vectors, actions, names), written atomically;
        ``header``, a JSON-ready mapping (what the policy was solved for), is stored with it and
        read back by :meth:`load_with_header`."""
        payload: dict[str, Any] = {  # the arrays by name
            "format": np.array(_FORMAT_TAG),
            "alphas": self.alphas,
            "alpha_actions": self.alpha_actions,
            "action_names": np.array(self.action_names, dtype=str),
            "state_names": np.array(self.state_names, dtype=str),
        }
        if header is not None:
            payload["header"] = np.array(json.dumps(header, sort_keys=True, allow_nan=False))
        _atomic_write_bytes(Path(path), lambda h: np.savez_compressed(h, **payload))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> AlphaVectorPolicy:
        """Load a policy written by :meth:`save`; raises ``ModelFileError`` if it is not one."""
        return cls.load_with_header(path)[0]

    @classmethod
    def load_with_header(cls, path: str | os.PathLike[str]
                         ) -> tuple[AlphaVectorPolicy, dict[str, Any] | None]:
        """:meth:`load`, with the header :meth:`save` stored (``None`` when it stored none)."""
        try:  # a regular file whose arrays fit the memory budget (uascma.io.load_npz)
            data = load_npz(path, what="policy")
            if "format" not in data or str(data["format"]) != _FORMAT_TAG:
                raise ModelFileError("not a uascma alpha-vector policy file", path=str(path))
            alphas = data["alphas"]
            if alphas.dtype.kind != "f" or not np.isfinite(alphas).all():
                raise ModelFileError("the alpha vectors are not finite numbers", path=str(path))
            header = json.loads(str(data["header"][()])) if "header" in data else None
            if header is not None and not isinstance(header, dict):
                raise ModelFileError("the policy's header is not a JSON object", path=str(path))
            return cls(alphas=alphas, alpha_actions=data["alpha_actions"],
                       action_names=tuple(str(x) for x in data["action_names"]),
                       state_names=tuple(str(x) for x in data["state_names"])), header
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise ModelFileError(f"cannot read policy: {exc}", path=str(path)) from None

    # ------------------------------------------------------------------ APPL XML

    def to_appl_xml(self, model_name: str = "") -> str:
        """The policy as APPL ``.policy`` XML text (dense ``Vector`` entries, 0-based actions)."""
        lines = [
            '<?xml version="1.0" encoding="ISO-8859-1"?>',
            f'<Policy version="0.1" type="value" model="{_xml_escape(model_name)}" '
            'xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" '
            'xsi:noNamespaceSchemaLocation="policyx.xsd">',
            f'<AlphaVector vectorLength="{self.n_states}" numObsValue="1" '
            f'numVectors="{self.n_vectors}">',
        ]
        for a, row in zip(self.alpha_actions, self.alphas, strict=True):
            numbers = " ".join(repr(float(x)) for x in row)
            lines.append(f'<Vector action="{int(a)}" obsValue="0">{numbers} </Vector>')
        lines.append("</AlphaVector> </Policy>")
        return "\n".join(lines) + "\n"

    def save_appl(self, path: str | os.PathLike[str], model_name: str = "") -> None:
        """Write :meth:`to_appl_xml` to ``path`` atomically."""
        text = self.to_appl_xml(model_name).encode("latin-1")
        _atomic_write_bytes(Path(path), lambda h: h.write(text))

    @classmethod
    def load_appl(cls, path: str | os.PathLike[str], action_names: Sequence[str] = (),
                  state_names: Sequence[str] = ()) -> AlphaVectorPolicy:
        """Read an APPL ``.policy`` file (dense ``Vector`` or ``SparseVector`` entries)."""
        raw = read_bytes(path, what="APPL policy", error=ModelFileError)  # regular, bounded
        try:
            root = ET.fromstring(raw)
        except ET.ParseError as exc:
            raise ModelFileError(f"cannot parse APPL policy XML: {exc}", path=str(path)) from None
        return cls._from_appl_root(root, str(path), action_names, state_names)

    @classmethod
    def from_appl_xml(cls, text: str, action_names: Sequence[str] = (),
                      state_names: Sequence[str] = ()) -> AlphaVectorPolicy:
        """Parse APPL ``.policy`` XML text (see :meth:`load_appl`)."""
        try:
            root = ET.fromstring(text)
        except ET.ParseError as exc:
            raise ModelFileError(f"cannot parse APPL policy XML: {exc}") from None
        return cls._from_appl_root(root, None, action_names, state_names)

    @classmethod
    def _from_appl_root(cls, root: ET.Element, path: str | None, action_names: Sequence[str],
                        state_names: Sequence[str]) -> AlphaVectorPolicy:
        if root.tag != "Policy":
            raise ModelFileError(f"root element is <{root.tag}>, expected <Policy>", path=path)
        block = root.find("AlphaVector")
        if block is None:
            raise ModelFileError("no <AlphaVector> element", path=path)
        try:
            length = int(block.attrib["vectorLength"])
            n_obs_value = int(block.attrib.get("numObsValue", "1"))
        except (KeyError, ValueError):
            raise ModelFileError("<AlphaVector> needs an integer vectorLength",
                                 path=path) from None
        if n_obs_value != 1:
            raise ModelFileError(f"numObsValue={n_obs_value}: only POMDP policies "
                                 "(numObsValue=1) are supported, not MOMDP ones", path=path)
        vectors, actions = [], []
        for element in block:
            try:
                action = int(element.attrib["action"])
            except (KeyError, ValueError):
                raise ModelFileError(f"<{element.tag}> needs an integer action attribute",
                                     path=path) from None
            if element.tag == "Vector":
                try:
                    row = np.array([float(x) for x in (element.text or "").split()])
                except ValueError:
                    raise ModelFileError("<Vector> holds a non-number", path=path) from None
                if row.shape[0] != length:
                    raise ModelFileError(f"<Vector> has {row.shape[0]} entries, vectorLength "
                                         f"is {length}", path=path)
            elif element.tag == "SparseVector":
                row = np.zeros(length)
                for entry in element.findall("Entry"):
                    parts = (entry.text or "").split()
                    try:
                        row[int(parts[0])] = float(parts[1])
                    except (IndexError, ValueError):
                        raise ModelFileError("<Entry> must be 'index value' inside the vector",
                                             path=path) from None
            else:
                raise ModelFileError(f"unexpected element <{element.tag}> in <AlphaVector>",
                                     path=path)
            vectors.append(row)
            actions.append(action)
        expected = block.attrib.get("numVectors")
        if expected is not None and not expected.strip().isdigit():
            raise ModelFileError(f"numVectors={expected!r} is not a count", path=path)
        if expected is not None and int(expected) != len(vectors):
            raise ModelFileError(f"numVectors={expected} but {len(vectors)} vectors found",
                                 path=path)
        if not vectors:
            raise ModelFileError("the policy has no vectors", path=path)
        return cls(alphas=np.vstack(vectors), alpha_actions=np.array(actions),
                   action_names=tuple(action_names), state_names=tuple(state_names))


def _xml_escape(text: str) -> str:
    return (text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            .replace('"', "&quot;"))
