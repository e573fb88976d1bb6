"""The cold-start notice: one line when numba compiles a uascma kernel, none when the kernel
loads from numba's cache or when the code compiled is not uascma's."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from uascma.jitcache import COMPILE_SECONDS

PROBE = """
import importlib.util, sys
import numba
from uascma.jitcache import announce_compilation

spec = importlib.util.spec_from_file_location(sys.argv[2], sys.argv[1])
module = importlib.util.module_from_spec(spec)
sys.modules[sys.argv[2]] = module
spec.loader.exec_module(module)
announce_compilation("tmat")
print(module.twice(21))
"""

KERNEL = """
import numba

@numba.njit(cache=True)
def twice(x):
    return 2 * x
"""


def run(tmp_path, module_name, notice="1"):
    env = dict(os.environ, UASCMA_COMPILE_NOTICE=notice, NUMBA_CACHE_DIR=str(tmp_path / "nb"))
    done = subprocess.run([sys.executable, "-c", PROBE, str(tmp_path / "kernel.py"),
                           module_name], env=env, capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["42"]
    return done.stderr.strip().splitlines()


def test_notice_once_when_compiling_then_silent(tmp_path):
    (tmp_path / "kernel.py").write_text(KERNEL)
    about = COMPILE_SECONDS["tmat"]  # the figure the probe's announce_compilation("tmat") names
    assert run(tmp_path, "uascma._probe_kernel") == ["uascma: compiling kernels, once "
                                                     f"(about {about:.0f} s)"]
    assert run(tmp_path, "uascma._probe_kernel") == []  # loaded from numba's cache


def test_no_notice_for_other_code_or_when_silenced(tmp_path):
    (tmp_path / "kernel.py").write_text(KERNEL)
    assert run(tmp_path, "someone_else", notice="1") == []
    (tmp_path / "kernel.py").write_text(KERNEL + "\n# a new version of the source\n")
    assert run(tmp_path, "uascma._probe_kernel", notice="0") == []


OPT_PROBE = """
import contextlib, io, sys
from uascma.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    main(["model", "info", "--json"])
from numba.core import config
print(int(config.OPT))
"""


def _cli_opt_level(**env_extra: str) -> int:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_OPT"} | env_extra
    done = subprocess.run([sys.executable, "-c", OPT_PROBE], env=env, capture_output=True,
                          text=True, check=True)
    return int(done.stdout.split()[-1])


def test_the_command_line_compiles_at_level_2_unless_the_user_says_otherwise():
    assert _cli_opt_level() == 2
    assert _cli_opt_level(NUMBA_OPT="3") == 3
    assert _cli_opt_level(NUMBA_OPT="1") == 1


def test_a_program_that_imports_uascma_keeps_numbas_default():
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_OPT"}
    done = subprocess.run([sys.executable, "-c", "import uascma.hifi.vehicle.kernels\n"
                           "from numba.core import config; print(int(config.OPT))"],
                          env=env, capture_output=True, text=True, check=True)
    assert int(done.stdout.split()[-1]) == 3


CLOCK_PROBE = """
import importlib.util, json, sys, time
from uascma.jitcache import Deadline

spec = importlib.util.spec_from_file_location(sys.argv[2], sys.argv[1])
module = importlib.util.module_from_spec(spec)
sys.modules[sys.argv[2]] = module
spec.loader.exec_module(module)
deadline = Deadline(None)
module.twice(21)  # the first call compiles (or loads from the cache)
elapsed = deadline.elapsed()
wall = time.perf_counter() - deadline.start  # read after: at least the same instant
print(json.dumps({"wall": wall, "compiling": deadline.compiling(), "elapsed": elapsed}))
"""


def clock(tmp_path, module_name):
    env = dict(os.environ, UASCMA_COMPILE_NOTICE="0", NUMBA_CACHE_DIR=str(tmp_path / "nb"))
    done = subprocess.run([sys.executable, "-c", CLOCK_PROBE, str(tmp_path / "kernel.py"),
                           module_name], env=env, capture_output=True, text=True, check=True)
    import json

    return json.loads(done.stdout)


def test_a_deadline_does_not_count_the_time_spent_compiling_uascma_kernels(tmp_path):
    (tmp_path / "kernel.py").write_text(KERNEL)
    first = clock(tmp_path, "uascma._probe_kernel")
    # numba compiled the kernel: the compile clock holds that time, and the work clock is the
    # wall time without it
    assert 0 < first["compiling"] <= first["wall"]
    assert first["elapsed"] <= first["wall"] - first["compiling"]
    # loaded from the cache: nothing compiled, nothing subtracted
    assert clock(tmp_path, "uascma._probe_kernel")["compiling"] == 0
    # someone else's kernel compiling is not uascma's compilation
    (tmp_path / "kernel.py").write_text(KERNEL + "\n# a new version of the source\n")
    assert clock(tmp_path, "someone_else")["compiling"] == 0


def test_a_deadline_without_compilation_is_the_wall_clock():
    from uascma.jitcache import Deadline

    assert Deadline(None).remaining() is None and not Deadline(None).passed()
    d = Deadline(0.0)
    assert d.passed() and d.remaining() <= 0
    d = Deadline(3600.0)
    assert not d.passed() and 0 < d.remaining() <= 3600.0 and d.compiling() == 0


def test_a_cpu_deadline_counts_the_process_s_cpu_time_not_a_sleep():
    import time

    from uascma.jitcache import Deadline

    wall, cpu = Deadline(3600.0), Deadline(3600.0, "cpu")
    time.sleep(0.3)  # a sleeping process uses no CPU time
    assert wall.elapsed() >= 0.3
    assert cpu.elapsed() < 0.15
    busy = Deadline(3600.0, "cpu")
    start = spent = time.process_time()
    while spent - start < 0.2:  # spin on this process's CPU for 0.2 s
        spent = time.process_time()
    assert busy.elapsed() >= 0.2 - 1e-3
    with pytest.raises(ValueError, match="clock"):
        Deadline(1.0, "monotonic")
