"""``DIR/steps.json``, the manifest of a ``uascma reproduce`` folder: the mode and config it
was made under and the steps finished (with their seconds and counts). The pipeline
(:mod:`uascma.reproduce.pipeline`) writes it after each step; the index
(:mod:`uascma.reproduce.index`) and the counterfactuals page read it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from uascma.errors import ModelFileError, UascmaError
from uascma.io import MAX_DOCUMENT_BYTES, read_text


def read_manifest(path: Path) -> dict[str, Any]:
    """The steps a reproduction finished (``DIR/steps.json``; empty if absent), or one
    :class:`~uascma.errors.UascmaError` naming the file if it is corrupt."""

    if not path.exists():
        return {}
    try:
        manifest = json.loads(read_text(path, max_bytes=MAX_DOCUMENT_BYTES,
                                        what="reproduction manifest", error=ModelFileError))
    except (ValueError, UnicodeDecodeError) as exc:
        raise UascmaError(f"{path}: corrupt reproduction manifest ({exc}); delete it to redo "
                          "the steps (the campaigns resume from their stores)") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("steps", {}), dict):
        raise UascmaError(f"{path}: not a reproduction manifest (expected an object with "
                          "'steps')")
    return manifest


__all__ = ["read_manifest"]
