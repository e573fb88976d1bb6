"""What the config layer costs: our schema helper against pydantic, in the same run.

    python benchmarks/bench_config.py [--repeat 5] [--no-fly]

Whole-process wall times (fresh interpreters, interleaved so that load changes hit every
command alike; median of ``--repeat``): ``python -c pass``; importing :mod:`uascma.schema`;
importing pydantic (if installed: ``pip install 'pydantic>=2.6'``); ``uascma fly --battery G
--seed 1 --json`` (warm: run it once before) as is and with ``import pydantic`` first, which is
what a pydantic config layer would add to it. Because a fly's own spread under load hides a few
tenths of a second, also: in fresh interpreters that have already imported numpy and the config
loaders, the time of ``from pydantic import BaseModel, ConfigDict, Field`` plus two small strict
models (the least a pydantic layer costs), against :func:`uascma.schema.check` of hifi.toml.
Then, in this process, the time to load every shipped config through the layer. Prints the load
average before and after.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import time

FLY = "from uascma.cli.app import main; main(['fly', '--battery', 'G', '--seed', '1', '--json'])"


def wall(code: str) -> float:
    """Wall time (s) of ``python -c code``; its output is discarded, a failure raises."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


INCREMENT = """
import time, tomllib
import numpy
import uascma.hifi.config, uascma.model.config
from uascma import schema
from uascma.configio import packaged_config_path
t = time.perf_counter()
from pydantic import BaseModel, ConfigDict, Field
class Battery(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)
    cell_capacity_ah: float = Field(gt=0, le=1000)
    soc_initial: float = Field(gt=0, le=1)
class Hifi(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)
    battery: Battery
Hifi.model_validate({"battery": {"cell_capacity_ah": 1.2, "soc_initial": 1.0}})
t1 = time.perf_counter()
d = tomllib.loads(packaged_config_path("hifi.toml").read_text())
t2 = time.perf_counter()
schema.check(uascma.hifi.config.SCHEMA, d, "hifi.toml")
print(t1 - t, time.perf_counter() - t2)
"""


def increments(repeat: int) -> tuple[float, float]:
    """Median seconds of pydantic's import with two models, and of one schema check."""
    a, b = [], []
    for _ in range(repeat):
        out = subprocess.run([sys.executable, "-c", INCREMENT], check=True, capture_output=True,
                             text=True).stdout.split()
        a.append(float(out[0]))
        b.append(float(out[1]))
    return statistics.median(a), statistics.median(b)


def load_all_configs() -> None:
    """Every shipped config through its loader (the config layer)."""
    from uascma.analysis.robustness import load_robustness_spec
    from uascma.campaign.spec import load_spec
    from uascma.configio import packaged_config_path
    from uascma.hifi.config import load_config
    from uascma.hifi.contingency.config import load_landing_config
    from uascma.hifi.diagnosis.faults import load_fault_config
    from uascma.model.config import load_model_config

    load_config()
    load_fault_config()
    load_landing_config()
    load_model_config()
    for f in sorted(packaged_config_path("campaigns").glob("*.toml")):
        (load_robustness_spec if f.name == "robustness.toml" else load_spec)(f)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--no-fly", action="store_true", help="skip the two fly commands")
    args = parser.parse_args()
    commands = {"python -c pass": "pass", "import uascma.schema": "import uascma.schema"}
    have_pydantic = importlib.util.find_spec("pydantic") is not None
    if have_pydantic:
        commands["import pydantic (BaseModel, Field)"] = "from pydantic import BaseModel, Field"
    if not args.no_fly:
        commands["uascma fly --battery G --seed 1 --json"] = FLY
        if have_pydantic:
            commands["import pydantic; uascma fly ..."] = "import pydantic; " + FLY
    for code in commands.values():  # warm the file cache, the .pyc files, the kernels
        wall(code)
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    times: dict[str, list[float]] = {name: [] for name in commands}
    for _ in range(args.repeat):
        for name, code in commands.items():
            times[name].append(wall(code))
    base = statistics.median(times["python -c pass"])
    print(f"{'command':<44}{'median':>8}{'min':>8}{'- base':>8}  (s, {args.repeat} runs)")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:<44}{med:8.3f}{min(ts):8.3f}{med - base:8.3f}")
    if "import pydantic; uascma fly ..." in times:
        fly = statistics.median(times["uascma fly --battery G --seed 1 --json"])
        both = statistics.median(times["import pydantic; uascma fly ..."])
        print(f"pydantic's import adds {both - fly:+.3f} s to fly ({both / fly:.2f}x)")
    if have_pydantic:
        pyd, ours = increments(args.repeat)
        print(f"after numpy and the loaders: pydantic import + 2 models {pyd:.3f} s; "
              f"uascma.schema.check(hifi.toml) {ours * 1e3:.2f} ms")
    load_all_configs()  # imports
    start = time.perf_counter()
    n = 20
    for _ in range(n):
        load_all_configs()
    print(f"every shipped config loaded through the layer: "
          f"{(time.perf_counter() - start) / n * 1e3:.1f} ms")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
