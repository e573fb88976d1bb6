"""What every shipped config loads to, as JSON: the regression record of the config layer.

``tests/data/config_snapshot.json`` was written by this module from the loaders as they were
before the one config layer replaced them; ``tests/test_config_layer.py``
checks that the new layer gives the simulators exactly the same objects. Regenerate only when a
shipped config's numbers change on purpose::

    python tests/config_snapshot.py > tests/data/config_snapshot.json
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np


def plain(obj: Any) -> Any:
    """A JSON-ready copy of a loaded config object (dataclasses, arrays, tuples, floats)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if f.name == "path" and isinstance(v, str):
                v = Path(v).name  # where it was read from, not the machine's folder
            if f.name in ("city_map", "observation_model") and isinstance(v, str):
                v = Path(v).name
            if f.name == "sha256":
                continue  # a comment edit changes the bytes, not the model
            out[f.name] = plain(v)
        return {"__type__": type(obj).__name__, **out}
    if isinstance(obj, np.ndarray):
        return {"__array__": list(obj.shape), "values": plain(obj.ravel().tolist())}
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else repr(obj)
    if isinstance(obj, np.floating | np.integer):
        return plain(obj.item())
    return obj


def snapshot() -> dict[str, Any]:
    """Every shipped config, loaded by the public loaders."""
    from uascma.analysis.robustness import load_robustness_spec
    from uascma.campaign.spec import load_spec
    from uascma.configio import packaged_config_path
    from uascma.hifi.config import load_config
    from uascma.hifi.contingency.config import load_landing_config
    from uascma.hifi.diagnosis.faults import load_fault_config
    from uascma.hifi.vehicle.airframe import load_airframe
    from uascma.model.config import load_model_config

    out: dict[str, Any] = {
        "hifi.toml": plain(load_config()),
        "faults.toml": plain(load_fault_config()),
        "landing.toml": plain(load_landing_config()),
        "hexacopter.toml": plain(load_airframe()),
        "paper.toml": plain(load_model_config("paper")),
        "paper-fit.toml": plain(load_model_config("paper-fit")),
    }
    for f in sorted(packaged_config_path("campaigns").glob("*.toml")):
        if f.name == "robustness.toml":
            out[f"campaigns/{f.name}"] = plain(load_robustness_spec(f))
        else:
            spec = load_spec(f)
            # a spec naming a file holds its absolute path, so its digest depends on the folder
            # of the checkout (the learned observation_model)
            digest = spec.digest if spec.observation_model is None else "(folder-dependent)"
            out[f"campaigns/{f.name}"] = {"spec": plain(spec), "digest": digest}
    return out


if __name__ == "__main__":
    json.dump(snapshot(), sys.stdout, indent=1, sort_keys=True)
    sys.stdout.write("\n")
