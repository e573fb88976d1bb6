"""First-run and warm whole-process times of the commands on a fresh install, with and without
``uascma warm`` first.

    python benchmarks/bench_fresh_install.py [--quick] [--only PREFIX] [--venv DIR]
        [--source DIR] [--keep]

Creates a virtual environment in a temporary folder (``python3 -m venv``) and installs the
package into it the way a user does, not editable (``pip install SOURCE``: the compiled sources
and their ``__pycache__`` live in site-packages, and nothing of the working tree's caches is
seen). ``--venv DIR`` uses an existing environment instead and reinstalls only uascma into it
(``pip install --no-deps --force-reinstall``): the same code, without downloading the
dependencies again.

Then, for each command and each of the two ways (``plain``: the command straight away;
``warm first``: ``uascma warm TARGET`` and then the command), in new empty caches
(``NUMBA_CACHE_DIR``, ``UASCMA_CACHE_DIR`` and ``XDG_CACHE_HOME`` pointed at empty folders,
so the kernel bundle, the mission cache and numba's cache all start empty), the command runs
twice under ``/usr/bin/time -v``: ``first`` and ``again`` (warm). Each row gives the wall time
and the largest resident set; for ``solve pomdp`` also the JSON's ``time_s`` (the search) and
``compile_s`` (what the compilation took, which its ``--timeout`` does not count:
:class:`uascma.jitcache.Deadline`). The ``fly`` rows end with the same flight on numba's JIT
cache alone (``UASCMA_AOT=0``), the figure the ahead-of-time bundle is kept for.

``--quick``: only the ``tmat run`` and ``solve pomdp --timeout 5`` rows (a few minutes on two
cores instead of a quarter of an hour); ``--only PREFIX``: the rows of the commands whose label
starts with it (``fly``, ``solve``, ``tmat``, ``"solve pomdp --p-obs 0.6 --battery P
--timeout"``). The script prints a Markdown table, the date and the load average before and
after (``uptime``); it is not part of the test suite.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: (label, arguments, the ``uascma warm`` target)
COMMANDS = [
    ("fly", ["fly"], "fly"),
    # the slowest cell of the paper's POMDPs (about 25 s to the default 1e-3 on two cores):
    # a 5 s limit stops it
    ("solve pomdp --p-obs 0.6 --battery P",
     ["solve", "pomdp", "--p-obs", "0.6", "--battery", "P", "--json", "--quiet"], "solve"),
    ("solve pomdp --p-obs 0.6 --battery P --timeout 5",
     ["solve", "pomdp", "--p-obs", "0.6", "--battery", "P", "--timeout", "5", "--json",
      "--quiet"], "solve"),
    ("tmat run --policy map-mdp --p-obs 0.9 --runs 1000",
     ["tmat", "run", "--policy", "map-mdp", "--p-obs", "0.9", "--runs", "1000", "--json"],
     "tmat"),
]
QUICK = ("tmat run --policy map-mdp --p-obs 0.9 --runs 1000",
         "solve pomdp --p-obs 0.6 --battery P --timeout 5")


def uptime() -> str:
    out = subprocess.run(["uptime"], capture_output=True, text=True).stdout
    return out.split("load average:")[-1].strip()


def install(venv: Path | None, source: Path, folder: Path) -> Path:
    """The environment's ``bin`` folder, uascma installed into it from ``source``."""
    if venv is None:
        venv = folder / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(venv / "bin" / "pip"), "install", "-q", str(source)], check=True)
    else:
        subprocess.run([str(venv / "bin" / "pip"), "install", "-q", "--no-deps",
                        "--force-reinstall", str(source)], check=True)
    return venv / "bin"


def timed(cmd: list[str], env: dict[str, str]) -> dict:
    """Run ``cmd`` under ``/usr/bin/time -v``: wall s, max RSS MB, stdout, exit code."""
    proc = subprocess.run(["/usr/bin/time", "-v", *cmd], env=env, capture_output=True,
                          text=True, stdin=subprocess.DEVNULL)
    wall = re.search(r"Elapsed \(wall clock\) time.*: (?:(\d+):)?(\d+):([\d.]+)", proc.stderr)
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)
    seconds = float("nan")
    if wall:
        h, m, s = wall.groups()
        seconds = int(h or 0) * 3600 + int(m) * 60 + float(s)
    return {"wall_s": seconds, "rss_mb": int(rss.group(1)) / 1024 if rss else float("nan"),
            "stdout": proc.stdout, "stderr": proc.stderr, "rc": proc.returncode}


def solve_figures(stdout: str) -> str:
    try:
        doc = json.loads(stdout)
    except ValueError:
        return ""
    found = {}

    def walk(d):
        if isinstance(d, dict):
            for k, v in d.items():
                if k in ("time_s", "compile_s", "stopped_by", "iterations") and k not in found:
                    found[k] = v
                walk(v)

    walk(doc)
    parts = [f"{k} {found[k]}" for k in ("time_s", "compile_s", "stopped_by") if k in found]
    return ", ".join(parts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="only tmat run and the timed solve")
    ap.add_argument("--only", help="only the commands whose label starts with this")
    ap.add_argument("--venv", type=Path, help="an existing environment: reinstall uascma only")
    ap.add_argument("--source", type=Path, default=REPO, help="the package to install")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = ap.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="uascma-fresh-"))
    load_before, started = uptime(), datetime.datetime.now(datetime.UTC)
    rows = []
    try:
        bindir = install(args.venv, args.source, folder)
        uascma = str(bindir / "uascma")
        base = {k: v for k, v in os.environ.items()
                if not k.startswith(("UASCMA_", "NUMBA_", "VIRTUAL_ENV"))}
        for label, argv, target in COMMANDS:
            skip = args.only is not None and not label.startswith(args.only)
            if skip or (args.quick and label not in QUICK):
                continue
            for way in ("plain", "warm first"):
                run = Path(tempfile.mkdtemp(dir=folder))
                env = dict(base, NUMBA_CACHE_DIR=str(run / "numba"),
                           UASCMA_CACHE_DIR=str(run / "uascma"), XDG_CACHE_HOME=str(run / "xdg"),
                           UASCMA_COMPILE_NOTICE="1")
                if way == "warm first":
                    r = timed([uascma, "warm", target], env)
                    last = [ln for ln in r["stderr"].splitlines() if "ready in" in ln]
                    rows.append((f"`uascma warm {target}`", "", "warm step", r, last[-1].split(
                        "ready in ")[-1] if last else f"exit {r['rc']}"))
                for when in ("first", "again"):
                    r = timed([uascma, *argv], env)
                    note = solve_figures(r["stdout"]) if argv[0] == "solve" else ""
                    if r["rc"]:
                        note = f"exit {r['rc']}: {r['stderr'].strip().splitlines()[-1][:80]}"
                    rows.append((f"`{label}`", way, when, r, note))
                if argv[0] == "fly" and way == "plain":
                    for when in ("first", "again"):
                        r = timed([uascma, *argv], dict(env, UASCMA_AOT="0"))
                        rows.append((f"`UASCMA_AOT=0 {label}`", "after the above", when, r,
                                     "numba's JIT cache only"))
                print(f"{label} ({way}) done", file=sys.stderr, flush=True)
    finally:
        if args.keep:
            print(f"kept {folder}", file=sys.stderr)
        else:
            shutil.rmtree(folder, ignore_errors=True)
    print(f"{started:%Y-%m-%d %H:%M} UTC, load average before: {load_before}, after: "
          f"{uptime()}\n")
    print("| command | way | run | wall s | max RSS MB | notes |")
    print("|---|---|---|---:|---:|---|")
    for label, way, when, r, note in rows:
        print(f"| {label} | {way} | {when} | {r['wall_s']:.2f} | {r['rss_mb']:.0f} | {note} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
