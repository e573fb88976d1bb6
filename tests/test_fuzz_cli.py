"""Fuzzing the command line and every config kind with hostile inputs (docs/reliability.md).

Property: whatever the arguments or the config values (NaN, infinities, huge, negative, empty,
wrong type, paths to folders, FIFOs, devices, files used as folders, deeply nested TOML), a run
ends with exit code 0 (or 1 where a command reports a failed check) or with exit code 2 and
exactly one line ``uascma: error: ...`` on stderr, never a traceback; and a config that loads
holds only finite numbers.

File attacks: every option or config key that names an input file (configs, ``--config``,
``.pomdp`` files, ``--observation-model``, the city map, campaign specs and their
``observation_model``, store folders) gets a device (``/dev/zero``, ``/dev/urandom``,
``/dev/null``), a FIFO, a Unix socket, a dangling symbolic link, a link loop, a folder, a gzip
bomb or a sparse file claiming 1 TiB; every ``--out`` gets a symbolic link to a victim file, a
FIFO, a device, or a file where a folder is expected. Beyond the property above, nothing may be
written outside the target folder: a sentinel tree and the victim are checked after each input.

The default suite runs a few dozen inputs per property; the ``slow`` variants run
``UASCMA_FUZZ_CLI_EXAMPLES`` (default 10 000) argument lists, ``UASCMA_FUZZ_EXAMPLES``
(default 13 000) edits of each of the seven config kinds, over 10^5 in all (BENCHMARKS.md), and
``UASCMA_FUZZ_FILE_EXAMPLES`` (default 3 000) file attacks. Everything runs in-process through
``main(argv)``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import re
import time
import tomllib
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from uascma.cli import main
from uascma.errors import UascmaError

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "src" / "uascma" / "configs"
ONE_ERROR = re.compile(r"\Auascma(?: [a-z -]+)?: error: [^\n]+\n\Z")
SLOW_EXAMPLES = int(os.environ.get("UASCMA_FUZZ_EXAMPLES", "13000"))  # per config kind
SLOW_CLI_EXAMPLES = int(os.environ.get("UASCMA_FUZZ_CLI_EXAMPLES", "10000"))
FAST = settings(max_examples=25, deadline=None, derandomize=True,
                suppress_health_check=list(HealthCheck))
SLOW = settings(max_examples=SLOW_EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=list(HealthCheck))

#: inputs the properties saw (the slow run reports them: UASCMA_FUZZ_LOG)
COUNTS: dict[str, int] = {}


def _count(name: str) -> None:
    COUNTS[name] = COUNTS.get(name, 0) + 1
    if COUNTS[name] % 1000 == 0:  # progress of a slow run
        _report(name)


@pytest.fixture(scope="module")
def places(tmp_path_factory):
    """Hostile paths: a folder, a FIFO, devices, a file used as a folder, bad TOML files."""
    d = tmp_path_factory.mktemp("fuzz")
    fifo = d / "fifo"
    os.mkfifo(fifo)
    a_file = d / "file.txt"
    a_file.write_text("just text\n")
    (d / "deep.toml").write_text("a = " + "[" * 2000 + "]" * 2000 + "\n")
    (d / "binary.toml").write_bytes(b"\xff\xfe\x00\x01" * 64)
    (d / "nan.toml").write_text((CONFIGS / "paper.toml").read_text().replace(
        "FL = 0.408", "FL = nan", 1))
    (d / "empty.toml").write_text("")
    corrupt = d / "camp"
    corrupt.mkdir()
    (corrupt / "results.sqlite").write_bytes(b"garbage" * 100)
    bad_outs = [str(a_file), str(a_file / "below"), "/proc/uascma-fuzz/x", "", "/dev/null",
                str(fifo), "/dev/zero"]
    return {"dir": d, "bad_outs": bad_outs,
            "paths": [str(d), str(fifo), "/dev/zero", "/dev/null", str(a_file),
                                str(a_file / "below"), str(d / "missing.toml"),
                                str(d / "deep.toml"), str(d / "binary.toml"),
                                str(d / "nan.toml"), str(d / "empty.toml"), str(corrupt), "",
                                "/proc/uascma-fuzz/x", str(d / "new" / "out")]}


NUMBERS = st.one_of(
    st.sampled_from(["nan", "NaN", "inf", "-inf", "+inf", "1e308", "-1e308", "1e999", "-1",
                     "0", "-0", "0.5", "0.9", "1", "1.0", "2", "1e15", "99999999999999999999",
                     "", " ", "abc", "0x10", "1_000", "true", "[]", "--", "-x", "1,2", "٣"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(2**70), 2**70).map(str),
    st.text(max_size=6),
)
#: counts that are cheap when valid (the fuzz must not start hour-long runs)
SMALL = st.one_of(st.integers(-3, 40).map(str),
                  st.sampled_from(["nan", "inf", "-1", "0", "1e3", "", "x", "10**9",
                                   "1000000000000000000000"]))
POLICIES = st.sampled_from(["noop", "true-mdp", "obs-mdp", "map-mdp", "qmdp", "constrained-mdp",
                            "bogus", "", "POMDP"])
BATTERIES = st.sampled_from(["G", "M", "P", "unknown", "X", ""])


def _paths(places):
    return st.sampled_from(places["paths"])


def _argv(places):
    """Argument lists of every command, with hostile values in the slots."""
    p = _paths(places)
    bad_out = st.sampled_from(places["bad_outs"])
    pomdp_files = st.sampled_from([*places["paths"], str(REPO / "tests" / "data" / "1d.pomdp")])
    lists = st.one_of(st.lists(NUMBERS, max_size=4).map(",".join), NUMBERS)
    return st.one_of(
        st.tuples(st.just(["model", "info", "--config"]), p).map(lambda t: [*t[0], t[1]]),
        st.builds(lambda c, a: ["solve", "mdp", "--algorithm", a, "--config", c],
                  p, st.sampled_from(["vi", "pi", "lp", "x"])),
        st.builds(lambda f, s, e: ["solve", "pomdp", f, "--solver", s, "--precision", e],
                  pomdp_files, st.sampled_from(["qmdp", "fib"]), NUMBERS),
        st.builds(lambda n, s, b: ["solve", "pomdp", "--p-obs", n, "--solver", s,
                                   "--battery", b], NUMBERS, st.sampled_from(["qmdp", "fib"]),
                  st.sampled_from(["G", "M", "Z"])),
        st.builds(lambda pol, po, r, k, seed, b: ["tmat", "run", "--policy", pol, "--p-obs", po,
                                                  "--runs", r, "--steps", k, "--seed", seed,
                                                  "--battery", b, "--no-cache"],
                  POLICIES, NUMBERS, SMALL, SMALL, NUMBERS, BATTERIES),
        st.builds(lambda o, po, r, seed: ["tmat", "sweep", "--out", o, "--p-obs", po, "--runs",
                                          r, "--seed", seed, "--policies", "noop"],
                  st.sampled_from([str(places["paths"][4]), "/proc/uascma-fuzz", ""]), lists,
                  SMALL, NUMBERS),
        st.builds(lambda pol, k, po, d: ["verify", "--policy", pol, "--steps", k, "--p-obs", po,
                                         "--max-failure", d],
                  POLICIES, SMALL, NUMBERS, NUMBERS),
        st.builds(lambda d, b: ["solve", "cmdp", "--max-failure", d, "--battery", b],
                  NUMBERS, st.sampled_from(["G", "P", "Q"])),
        st.builds(lambda o, c: ["export", "model", "--out", o, "--config", c],
                  st.one_of(p, st.just(str(places["dir"] / "m.npz"))), p),
        st.builds(lambda o, po: ["export", "pomdp", "--out", o, "--p-obs", po],
                  st.one_of(p, st.just(str(places["dir"] / "m.pomdp"))), NUMBERS),
        st.builds(lambda d: ["campaign", "status", d], p),
        st.builds(lambda d: ["report", d], p),
        st.builds(lambda a, b: ["compare", a, b], p, p),
        st.builds(lambda d, o, k: ["calibrate", d, "--out", o, "--prior-strength", k],
                  p, p, NUMBERS),
        st.builds(lambda s, o, w: ["campaign", "run", s, "--out", o, "--workers", w],
                  p, p, SMALL),
        st.builds(lambda c, w, seed, t: ["fly", "--config", c, "--wind-speed", w, "--seed", seed,
                                         "--spall-time", t],
                  p, NUMBERS, NUMBERS, NUMBERS),
        st.builds(lambda o, f: ["sensitivity", "--out", o, "--flight-status", f],
                  p, st.sampled_from(["N", "ELASAP", "Q"])),
        # (a writable folder would start the 40 s case study or an hour-long reproduction)
        st.builds(lambda o: ["case-study", "--out", o], bad_out),
        st.builds(lambda o, q: ["reproduce", "--out", o, q], bad_out,
                  st.sampled_from(["--quick", "--bogus"])),
        st.lists(st.one_of(NUMBERS, p), max_size=4),
    )


def run_main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's usage errors and --help/--version
            code = exc.code if isinstance(exc.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def check_cli(argv: list[str]) -> None:
    _count("cli")
    t0 = time.perf_counter()
    code, _, err = run_main(argv)
    assert "Traceback" not in err, (argv, err)
    if code == 2:
        assert ONE_ERROR.match(err), (argv, err)
    else:
        assert code in (0, 1), (argv, code, err)
        assert "error" not in err.lower() or "uascma: warning" in err, (argv, err)
    if os.environ.get("UASCMA_FUZZ_TIMES"):
        with open(os.environ["UASCMA_FUZZ_TIMES"], "a", encoding="utf-8") as fh:
            fh.write(f"{time.perf_counter() - t0:.3f} {code} {argv}\n")


def _cli_property(places, config):
    @config
    @given(argv=_argv(places))
    def prop(argv):
        check_cli(argv)

    prop()


def test_fuzz_cli(places):
    _cli_property(places, FAST)


@pytest.mark.slow
def test_fuzz_cli_slow(places):
    _cli_property(places, settings(SLOW, max_examples=SLOW_CLI_EXAMPLES))
    _report("cli")


# --- config kinds ----------------------------------------------------------------------------

#: (file, loader): every config kind and the function that reads it
KINDS = {
    "model": ("paper.toml", "uascma.model.config:load_model_config"),
    "hifi": ("hifi.toml", "uascma.hifi.config:load_config"),
    "faults": ("faults.toml", "uascma.hifi.diagnosis.faults:load_fault_config"),
    "landing": ("landing.toml", "uascma.hifi.contingency.config:load_landing_config"),
    "airframe": ("hexacopter.toml", "uascma.hifi.vehicle.airframe:load_airframe"),
    "campaign-tmat": ("campaigns/quick-tmat.toml", "uascma.campaign.spec:load_spec"),
    "campaign-hifi": ("campaigns/quick-hifi.toml", "uascma.campaign.spec:load_spec"),
}
TOML_VALUES = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "+nan", "1e308", "-1e308", "1e999", "-1", "0", "-0.0",
                     "1e15", "9223372036854775807", "99999999999999999999999", "''", '"x"',
                     '"/dev/zero"', "[]", "{}", "true", "false", "[1, 2]", "[nan, inf]",
                     "[[1]]", "1979-05-27", "{a = 1}", "[" * 300 + "]" * 300, "=", ""]),
    st.floats(allow_nan=True, allow_infinity=True).map(
        lambda x: "nan" if math.isnan(x) else ("inf" if x == math.inf else
                                                "-inf" if x == -math.inf else repr(x))),
    st.integers(-(2**63), 2**63 - 1).map(str),
    st.text(alphabet="abc123.-_", max_size=5).map(lambda s: json.dumps(s)),
)
_ASSIGNMENT = re.compile(r"(?m)^(\s*[A-Za-z_][\w-]*\s*=\s*)(.*)$")


def _loader(dotted: str):
    import importlib

    module, name = dotted.split(":")
    return getattr(importlib.import_module(module), name)


def _assert_finite(obj, where="config") -> None:
    """Every float reachable from a loaded config is finite."""
    if isinstance(obj, float):
        assert math.isfinite(obj), where
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            _assert_finite(getattr(obj, f.name), f"{where}.{f.name}")
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _assert_finite(v, f"{where}.{k}")
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            _assert_finite(v, f"{where}[{i}]")


def _config_property(kind: str, folder: Path, config):
    file, loader_name = KINDS[kind]
    source = (CONFIGS / file).read_text()
    lines = [m for m in _ASSIGNMENT.finditer(source)]
    load = _loader(loader_name)
    target = folder / Path(file).name
    if kind == "hifi":  # its airframe file is looked up next to it
        (folder / "hexacopter.toml").write_text((CONFIGS / "hexacopter.toml").read_text())

    @config
    @given(picks=st.lists(st.tuples(st.integers(0, len(lines) - 1), TOML_VALUES),
                          min_size=1, max_size=3))
    def prop(picks):
        _count(f"config-{kind}")
        text = source
        for index, value in sorted(picks, reverse=True):  # later lines first: offsets hold
            m = _ASSIGNMENT.search(text, lines[index].start()) if index < len(lines) else None
            if m is None:
                continue
            text = text[:m.start(2)] + value + text[m.end(2):]
        target.write_text(text)
        try:
            cfg = load(target)
        except UascmaError as exc:
            assert str(exc).strip(), kind  # a message naming the culprit
            return
        _assert_finite(cfg)
        try:  # the mapping itself parsed, so its numbers were TOML numbers
            tomllib.loads(text)
        except tomllib.TOMLDecodeError:  # pragma: no cover - the loader would have refused
            pytest.fail("a config that is not TOML loaded")

    prop()


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_fuzz_config(kind, tmp_path):
    _config_property(kind, tmp_path, FAST)


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_fuzz_config_slow(kind, tmp_path):
    _config_property(kind, tmp_path, SLOW)
    _report(f"config-{kind}")


def test_fuzz_model_config_through_the_cli(places, tmp_path):
    """The model config through ``uascma model info``: exit 0 or one error line."""
    source = (CONFIGS / "paper.toml").read_text()
    lines = list(_ASSIGNMENT.finditer(source))
    target = tmp_path / "model.toml"

    @FAST
    @given(index=st.integers(0, len(lines) - 1), value=TOML_VALUES)
    def prop(index, value):
        m = lines[index]
        target.write_text(source[:m.start(2)] + value + source[m.end(2):])
        check_cli(["model", "info", "--config", str(target)])

    prop()


# --- file attacks: devices, FIFOs, sockets, links, bombs where a file is read or written -----

SLOW_FILE_EXAMPLES = int(os.environ.get("UASCMA_FUZZ_FILE_EXAMPLES", "3000"))
#: the memory budget of the file attacks: small enough that the gzip bomb and the sparse file
#: are refused at once, large enough for every command the fuzz may complete
FILE_BUDGET = "256M"
TINY_SPEC = """
name = "fuzz-files"
simulator = "tmat"
policies = ["noop"]
p_obs = [0.9]
batteries = ["G"]
runs_per_cell = 2
master_seed = 3
{extra}
[tmat]
steps = 5
runs_per_task = 2
"""


@pytest.fixture(scope="module")
def arena(tmp_path_factory):
    """Hostile inputs and outputs around a target folder, and what must never change: a
    sentinel tree and a victim file outside the target, whose checksums each example checks."""
    import gzip
    import socket

    root = tmp_path_factory.mktemp("files")
    target = root / "target"  # the only folder a command may write into
    target.mkdir()
    sentinel = root / "sentinel"
    (sentinel / "sub").mkdir(parents=True)
    (sentinel / "a.txt").write_text("sentinel a\n")
    (sentinel / "sub" / "b.bin").write_bytes(bytes(range(256)) * 4)
    victim = root / "victim.txt"
    victim.write_text("victim: must survive every example\n")
    hostile = root / "hostile"
    hostile.mkdir()
    fifo = hostile / "fifo"
    os.mkfifo(fifo)
    sock_path = hostile / "sock"
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(sock_path))
    (hostile / "dangling").symlink_to(root / "nowhere")
    (hostile / "loop").symlink_to(hostile / "loop")
    (hostile / "folder").mkdir()
    bomb = hostile / "bomb.gz"
    with gzip.open(bomb, "wb", compresslevel=9) as gz:
        for _ in range(32):  # 32 MiB of newlines, ~32 KiB compressed
            gz.write(b"\n" * 2**20)
    sparse = hostile / "sparse"
    with open(sparse, "wb") as fh:
        fh.truncate(2**40)  # claims 1 TiB, holds nothing
    (hostile / "victim-link").symlink_to(victim)
    inputs = ["/dev/zero", "/dev/urandom", "/dev/null", str(fifo), str(sock_path),
              str(hostile / "dangling"), str(hostile / "loop"), str(hostile / "folder"),
              str(bomb), str(sparse)]
    out_files = [str(hostile / "victim-link"), str(fifo), "/dev/null", "/dev/zero",
                 str(hostile / "folder"), str(target / "new.out")]
    out_dirs = [str(hostile / "victim-link"), str(fifo), "/dev/null", str(victim),
                str(target / "new-dir")]
    spec = root / "tiny.toml"
    spec.write_text(TINY_SPEC.format(extra=""))
    hifi = (CONFIGS / "hifi.toml").read_text()
    assert 'map = ""' in hifi
    map_configs, om_specs = {}, {}  # a hifi config naming each input as its map; a spec, as
    for k, f in enumerate(inputs):  # its observation model
        map_configs[f] = root / f"map-{k}.toml"
        map_configs[f].write_text(hifi.replace('map = ""', f'map = "{f}"', 1))
        om_specs[f] = root / f"spec-om-{k}.toml"
        om_specs[f].write_text(TINY_SPEC.format(extra=f'observation_model = "{f}"\n'))
    saved = os.environ.get("UASCMA_MEMORY_BUDGET")
    os.environ["UASCMA_MEMORY_BUDGET"] = FILE_BUDGET
    try:
        yield {"root": root, "target": target, "inputs": inputs, "out_files": out_files,
               "out_dirs": out_dirs, "spec": spec, "map_configs": map_configs,
               "om_specs": om_specs, "hifi": hifi, "before": _snapshot(root)}
    finally:
        sock.close()
        if saved is None:
            os.environ.pop("UASCMA_MEMORY_BUDGET", None)
        else:
            os.environ["UASCMA_MEMORY_BUDGET"] = saved


def _snapshot(root: Path) -> dict[str, tuple]:
    """Every entry under ``root`` but the target folder: its kind and content (a checksum of a
    small regular file, the size of a large one, a link's target)."""
    import hashlib
    import stat

    seen: dict[str, tuple] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        if here == root:
            dirnames[:] = [d for d in dirnames if d != "target"]
        for name in [*dirnames, *filenames]:
            path = here / name
            st_ = os.lstat(path)
            if stat.S_ISLNK(st_.st_mode):
                seen[str(path)] = ("link", os.readlink(path))
            elif stat.S_ISREG(st_.st_mode):
                if st_.st_size <= 2**20:
                    seen[str(path)] = ("file", hashlib.sha256(path.read_bytes()).hexdigest())
                else:
                    seen[str(path)] = ("file", st_.st_size, st_.st_mtime_ns)
            else:
                seen[str(path)] = ("other", stat.S_IFMT(st_.st_mode))
    return seen


def _file_argv(arena):
    """Commands with a hostile file in an input slot, or a hostile output location."""
    src = st.sampled_from(arena["inputs"])
    out_file = st.sampled_from(arena["out_files"])
    out_dir = st.sampled_from(arena["out_dirs"])
    spec, camp = str(arena["spec"]), str(arena["target"] / "camp")

    def with_map(f: str) -> list[str]:
        return ["fly", "--config", str(arena["map_configs"][f]), "--json"]

    def spec_with_model(f: str) -> list[str]:
        return ["campaign", "run", str(arena["om_specs"][f]), "--out", camp + "-om"]

    target = arena["target"]
    gen = target / "gen"  # generated inputs live in the target folder (the one writable place)
    counter = iter(range(10**9))

    def made(kind: str, payload) -> str:
        """Write a generated hostile input and return its path."""
        import gzip

        gen.mkdir(exist_ok=True)
        path = gen / f"{next(counter)}.{kind}"
        if kind == "sparse":
            with open(path, "wb") as fh:
                fh.truncate(payload)
        elif kind == "bomb.gz":
            size, byte = payload
            with gzip.open(path, "wb", compresslevel=1) as gz:
                for _ in range(size // 2**20):
                    gz.write(byte * 2**20)
                gz.write(byte * (size % 2**20))
        elif kind == "json":
            path.write_text(json.dumps(payload))
        elif kind == "chain":  # a chain of symbolic links ending in a hostile input
            depth, end = payload
            previous = Path(end)
            for k in range(depth):
                link = gen / f"{path.name}-{k}"
                link.symlink_to(previous)
                previous = link
            return str(previous)
        else:  # raw bytes under a name (.pomdp, .npz, .toml, .gz)
            path.write_bytes(payload)
        return str(path)

    json_value = st.recursive(
        st.one_of(st.none(), st.booleans(), st.integers(-10, 10**12), st.text(max_size=4),
                  st.floats(allow_nan=False, allow_infinity=False)),
        lambda inner: st.one_of(st.lists(inner, max_size=5),
                                st.dictionaries(st.sampled_from(
                                    ["type", "features", "geometry", "coordinates",
                                     "properties", "height_m", "name"]), inner, max_size=4)),
        max_leaves=30)
    ring = st.lists(st.lists(st.one_of(st.floats(-180, 180), st.text(max_size=3), st.none()),
                             min_size=1, max_size=4), max_size=6)
    feature = st.fixed_dictionaries({
        "type": st.just("Feature"),
        "geometry": st.one_of(json_value, st.fixed_dictionaries({
            "type": st.sampled_from(["Polygon", "MultiPolygon", "Point"]),
            "coordinates": st.one_of(st.lists(ring, max_size=3), json_value)})),
        "properties": st.one_of(json_value, st.fixed_dictionaries(
            {"height_m": st.one_of(st.floats(), st.integers(), st.text(max_size=3))}))})
    maps = st.one_of(
        json_value,
        st.fixed_dictionaries({"type": st.just("FeatureCollection"),
                               "features": st.one_of(st.lists(feature, max_size=4),
                                                     json_value)}))
    generated = st.one_of(
        st.integers(1, 2**43).map(lambda n: made("sparse", n)),
        st.tuples(st.integers(2**16, 24 * 2**20), st.sampled_from([b"\n", b"0", b" "])).map(
            lambda t: made("bomb.gz", t)),
        st.binary(max_size=512).map(lambda b: made("pomdp", b)),
        st.binary(max_size=512).map(lambda b: made("npz", b)),
        st.binary(max_size=64).map(lambda b: made("gz", b"\x1f\x8b" + b)),
        st.tuples(st.integers(1, 45), src).map(lambda t: made("chain", t)),
    )
    any_input = st.one_of(src, generated)

    def generated_map(doc) -> list[str]:
        path = made("json", doc)
        config = gen / f"{Path(path).stem}-hifi.toml"
        config.write_text(arena["hifi"].replace('map = ""', f'map = "{path}"', 1))
        return ["fly", "--config", str(config), "--json"]

    return st.one_of(
        maps.map(generated_map),
        st.builds(lambda f, o: ["solve", "mdp", "--config", f, "--out", o], any_input,
                  out_file),
        st.builds(lambda f, o: ["export", "model", "--config", f, "--out", o], any_input,
                  out_file),
        st.builds(lambda f, o: ["campaign", "run", f, "--out", o], any_input, out_dir),
        st.builds(lambda f, o: ["fly", "--config", f, "--out", o], any_input, out_dir),
        st.builds(lambda f, s_: ["solve", "pomdp", f, "--solver", s_], any_input,
                  st.sampled_from(["qmdp", "fib"])),
        any_input.map(lambda f: ["solve", "pomdp", "--solver", "qmdp",
                                 "--observation-model", f]),
        any_input.map(lambda f: ["calibrate", f, "--out", str(target / "cal.toml")]),
        src.map(lambda f: ["model", "info", "--config", f]),
        src.map(lambda f: ["solve", "mdp", "--config", f]),
        src.map(lambda f: ["solve", "pomdp", f, "--solver", "qmdp"]),
        src.map(lambda f: ["solve", "pomdp", "--solver", "qmdp", "--observation-model", f]),
        src.map(lambda f: ["fly", "--config", f]),
        src.map(lambda f: ["fly", "--faults-config", f, "--json"]),
        src.map(lambda f: ["fly", "--policy", "true-mdp", "--observation-model", f]),
        src.map(with_map),
        src.map(lambda f: ["campaign", "run", f, "--out", camp]),
        src.map(spec_with_model),
        src.map(lambda f: ["campaign", "status", f]),
        src.map(lambda f: ["report", f]),
        src.map(lambda f: ["calibrate", f, "--out", str(arena["target"] / "cal.toml")]),
        out_file.map(lambda o: ["export", "model", "--out", o]),
        out_file.map(lambda o: ["export", "pomdp", "--p-obs", "0.9", "--out", o]),
        out_file.map(lambda o: ["solve", "mdp", "--out", o]),
        out_file.map(lambda o: ["fit", "identify", "--out", o, "--config", "/dev/zero"]),
        out_dir.map(lambda o: ["campaign", "run", spec, "--out", o]),
        out_dir.map(lambda o: ["case-study", "--out", o, "--policy", "bogus"]),
        out_dir.map(lambda o: ["fly", "--out", o, "--config", "/dev/zero"]),
        out_dir.map(lambda o: ["tmat", "sweep", "--out", o, "--p-obs", "0.9", "--runs", "2",
                               "--policies", "noop"]),
    )


def _file_property(arena, config):
    @config
    @given(argv=_file_argv(arena))
    def prop(argv):
        import shutil

        _count("files")
        try:
            check_cli(argv)
            after = _snapshot(arena["root"])
            assert after == arena["before"], (argv, set(after.items())
                                              ^ set(arena["before"].items()))
        finally:  # the generated inputs of this example
            shutil.rmtree(arena["target"] / "gen", ignore_errors=True)

    prop()


def test_fuzz_file_attacks(arena):
    """A few dozen file attacks (derandomized): no traceback, one error line or success, and
    nothing outside the target folder written (the sentinel tree and the victim unchanged)."""
    _file_property(arena, settings(FAST, max_examples=40))


@pytest.mark.slow
def test_fuzz_file_attacks_slow(arena):
    _file_property(arena, settings(SLOW, max_examples=SLOW_FILE_EXAMPLES))
    _report("files")


_STARTED = time.perf_counter()


def _report(name: str) -> None:
    """Append the number of inputs and the wall time to ``$UASCMA_FUZZ_LOG`` (slow runs)."""
    log = os.environ.get("UASCMA_FUZZ_LOG")
    if log:
        with open(log, "a", encoding="utf-8") as fh:
            fh.write(json.dumps({"property": name, "inputs": COUNTS.get(name, 0),
                                 "elapsed_s": round(time.perf_counter() - _STARTED, 1)}) + "\n")
