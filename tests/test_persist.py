"""uascma.persist: the one content key, file lock, atomic write and cache-folder policy that every
cache and store uses; concurrent and killed writers of one cache entry."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uascma import persist
from uascma.persist import (
    CacheFolderError,
    FileLock,
    LockBusyError,
    LockFileError,
    content_key,
    json_digest,
    load_or_produce,
)

ROOT = Path(__file__).resolve().parents[1]
#: generous: only so that a hung child cannot hang the suite
TIMEOUT_S = 600

# --- keys --------------------------------------------------------------------------------------

_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                     st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=8))
_values = st.recursive(_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=12)
_keys = st.dictionaries(st.text(max_size=8), _values, max_size=6).map(
    lambda d: {**d, "format": 1})


@settings(max_examples=60, deadline=None)
@given(_keys, st.randoms(use_true_random=False))
def test_the_key_does_not_depend_on_the_order_of_the_fields(key, rnd):
    def shuffled(value):
        if isinstance(value, dict):
            items = list(value.items())
            rnd.shuffle(items)
            return {k: shuffled(v) for k, v in items}
        if isinstance(value, list):
            return [shuffled(v) for v in value]
        return value

    assert content_key(shuffled(key)) == content_key(key)


@settings(max_examples=40, deadline=None)
@given(st.lists(_keys, min_size=2, max_size=12, unique_by=lambda k: json.dumps(
    k, sort_keys=True)))
def test_distinct_keys_give_distinct_values(keys):
    assert len({content_key(k) for k in keys}) == len(keys)


@settings(max_examples=30, deadline=None)
@given(_keys, st.binary(max_size=64), st.binary(max_size=64))
def test_bytes_enter_the_key_as_their_sha256(key, a, b):
    key.pop("blob_sha256", None)
    assert content_key(key, data={"blob": a}) == content_key(
        {**key, "blob_sha256": persist.sha256_hex(a)})
    assert (content_key(key, data={"blob": a}) == content_key(key, data={"blob": b})) == (a == b)


def test_keys_are_stable_against_recorded_values():
    # recorded once; a change here invalidates every cache entry and store digest of the package
    key = {"format": 1, "version": "0.0", "route": [1.5, -2, "x"], "planner": {"b": 2, "a": None}}
    assert content_key(key) == \
        "1a572422b2d4b6cd392fb383802dc304b40af1f47042e8bd7fab30ade3f41e99"
    assert content_key(key, data={"map": b"city"}) == \
        "e75a023169f81bee93f797ec3d95a470f4b25d025286f8f266d78f264212769f"
    assert json_digest({"b": [1, 2], "a": "x"}) == \
        "5125d018f84d57c49a8d3c2cfa6063d23cc3f4cd7ff13f4fdedfa2c1d3162f30"
    assert persist.sha256_hex(b"uascma") == \
        "c9f6f02bd5053b0a3f0421da8968654853a15c92432c5e2d5e1ba08743657145"


def test_the_key_is_the_hash_the_caches_always_used():
    # the caches' keys were sha256(json.dumps(doc, sort_keys=True)); the same values now, so
    # their entries stay valid
    import hashlib

    doc = {"version": "1", "p_obs": 0.9, "sarsop": {"precision": 0.5}, "battery": "G"}
    assert content_key(doc) == hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def test_a_key_names_its_revision_and_holds_no_nan():
    with pytest.raises(ValueError, match="revision"):
        content_key({"p_obs": 0.9})
    with pytest.raises(ValueError):
        content_key({"format": 1, "x": float("nan")})
    with pytest.raises(ValueError, match="already has"):
        content_key({"format": 1, "map_sha256": "0"}, data={"map": b""})


def test_file_hashes_are_unchanged_by_the_move(tmp_path):
    # the published results' inputs hash files with uascma.io.file_sha256, now on persist's
    # hasher: the same digest as hashing the bytes at once
    import hashlib

    from uascma.io import file_sha256

    f = tmp_path / "config.toml"
    f.write_bytes(os.urandom(3 * (1 << 20) + 17))  # more than one chunk
    assert file_sha256(f) == hashlib.sha256(f.read_bytes()).hexdigest()


# --- the cache folder ----------------------------------------------------------------------------

def test_the_cache_root_follows_the_variables(monkeypatch, tmp_path):
    monkeypatch.delenv("UASCMA_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert persist.cache_root() == tmp_path / "home" / ".cache" / "uascma"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert persist.cache_root() == tmp_path / "xdg" / "uascma"
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(tmp_path / "mine"))
    assert persist.cache_root() == tmp_path / "mine"
    monkeypatch.setenv("UASCMA_CACHE_DIR", "")  # empty is unset
    assert persist.cache_root() == tmp_path / "xdg" / "uascma"
    assert not (tmp_path / "xdg").exists()  # deciding creates nothing


def test_an_unwritable_cache_folder_is_one_error_naming_its_variable(monkeypatch, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(blocker / "cache"))
    with pytest.raises(CacheFolderError, match="set by UASCMA_CACHE_DIR") as info:
        persist.writable_cache_folder(persist.cache_root() / "policies", what="policy cache")
    assert "policy cache" in str(info.value)
    assert persist.writable_cache_folder(tmp_path / "ok") == tmp_path / "ok"
    assert list((tmp_path / "ok").iterdir()) == []  # the probe is gone


def test_an_unwritable_policy_cache_is_exit_2_before_the_solve(monkeypatch, tmp_path, cli_error):
    from uascma.pomdp.sarsop import SARSOPSolver

    def no_solve(self, pomdp):
        raise AssertionError("solved although the cache cannot be written")

    monkeypatch.setattr(SARSOPSolver, "solve_info", no_solve)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("UASCMA_CACHE_DIR", str(blocker / "cache"))
    line = cli_error(["tmat", "run", "--policy", "pomdp", "--p-obs", "0.9", "--battery", "G",
                      "--runs", "2", "--steps", "5", "--json"], "UASCMA_CACHE_DIR")
    assert "cannot write the policy cache" in line
    assert blocker.read_text() == "not a folder"


# --- atomic writes -----------------------------------------------------------------------------

def test_atomic_dir_replaces_a_folder_whole_or_not_at_all(tmp_path):
    final = tmp_path / "bundle"
    with persist.atomic_dir(final) as tmp:
        (tmp / "a").write_text("one")
    assert (final / "a").read_text() == "one"
    with pytest.raises(RuntimeError), persist.atomic_dir(final) as tmp:
        (tmp / "a").write_text("half")
        raise RuntimeError("killed")
    assert (final / "a").read_text() == "one"
    with persist.atomic_dir(final) as tmp:
        (tmp / "b").write_text("two")
    assert sorted(p.name for p in final.iterdir()) == ["b"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bundle"]  # no temporary folder left


def test_atomic_symlink_replaces_a_link_without_a_fixed_temporary_name(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    link = tmp_path / "link"
    persist.atomic_symlink(link, "a")
    persist.atomic_symlink(link, "b")
    assert os.readlink(link) == "b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "b", "link"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "entry.json"
    persist.atomic_write_json(target, {"a": 1})

    def fail(tmp: Path) -> None:
        tmp.write_text("partial")
        raise OSError(28, "No space left on device")

    with pytest.raises(persist.FileWriteError, match="left as it was"):
        persist.atomic_write(target, fail)
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["entry.json"]


# --- the lock ----------------------------------------------------------------------------------

def test_a_planted_lock_link_is_refused_and_its_target_untouched(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("keep me")
    (tmp_path / ".entry.lock").symlink_to(victim)
    with pytest.raises(LockFileError, match="symbolic link"):
        FileLock(tmp_path / ".entry.lock").acquire()
    assert victim.read_text() == "keep me"


def test_the_lock_excludes_another_holder_and_forked_children_drop_it(tmp_path):
    path = tmp_path / ".lock"
    with FileLock(path, what="kernel build") as lock:
        fd = lock.fd
        # another open file of the same lock (as another process would have) is refused
        with pytest.raises(LockBusyError, match="kernel build is locked by another process"):
            FileLock(path, what="kernel build").acquire(blocking=False)
        assert persist.held_elsewhere(path)
        pid = os.fork()
        if pid == 0:  # the child: its copy of the descriptor was closed at fork
            os._exit(0 if not persist._HELD and _closed(fd) else 1)
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 0
    assert not persist.held_elsewhere(path)
    FileLock(path).acquire(blocking=False).release()


def _closed(fd: int) -> bool:
    try:
        os.fstat(fd)
    except OSError:
        return True
    return False


def test_a_robustness_sweep_holds_its_folder(tmp_path):
    from uascma.analysis.robustness import STORE_DIR, load_robustness_spec, run_robustness
    from uascma.lock import FolderBusyError, FolderLock

    spec = load_robustness_spec(ROOT / "tests" / "data" / "robustness-tiny.toml")
    with FolderLock(tmp_path / STORE_DIR, what="robustness sweep folder"), \
            pytest.raises(FolderBusyError, match="in use by pid"):
        run_robustness(spec, tmp_path)


# --- concurrent and killed writers of one entry ---------------------------------------------------

#: A process that asks for one cache entry through load_or_produce with a slow producer: it waits
#: for the start signal (a file), loads or produces the entry (a JSON document written in three
#: parts, with pauses between them), records whether it produced it, and prints what it got.
_WRITER = textwrap.dedent("""
    import json, os, sys, time
    from pathlib import Path
    from uascma import persist

    entry, go, log = (Path(a) for a in sys.argv[1:4])
    pause = float(sys.argv[4])
    while not go.exists():
        time.sleep(0.01)

    def load(p):
        return json.loads(p.read_text()) if p.exists() else None

    def produce():
        with open(log, "a") as fh:
            fh.write(f"{os.getpid()}\\n")
        return {"by": os.getpid(), "rows": list(range(100_000))}

    def store(value, p):
        text = json.dumps(value)
        with persist.atomic_open(p, "w") as fh:
            for k in range(3):
                fh.write(text[k * len(text) // 3:(k + 1) * len(text) // 3])
                fh.flush()
                if k == 0:
                    Path(str(log) + ".writing").touch()
                time.sleep(pause)

    value = persist.load_or_produce(entry, load, produce, store)
    print(json.dumps({"by": value["by"], "n": len(value["rows"])}))
""")


def _writers(tmp_path: Path, n: int, pause: float) -> tuple[list[subprocess.Popen], Path, Path]:
    entry = tmp_path / "cache" / "entry.json"
    go, log = tmp_path / "go", tmp_path / "producers.log"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER, str(entry), str(go), str(log),
                               str(pause)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(n)]
    return procs, entry, go


def test_concurrent_processes_compute_an_entry_once_and_all_get_it_whole(tmp_path):
    procs, entry, go = _writers(tmp_path, 4, 0.3)
    time.sleep(1.0)  # let them start and wait at the line (they need not: any order is valid)
    go.touch()
    outs = [p.communicate(timeout=TIMEOUT_S) for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, [err for _, err in outs]
    assert all(err == "" for _, err in outs), [err for _, err in outs]
    producers = (tmp_path / "producers.log").read_text().split()
    assert len(producers) == 1  # exactly one computed
    got = [json.loads(out) for out, _ in outs]
    assert got == [{"by": int(producers[0]), "n": 100_000}] * 4  # everyone got that entry, whole
    assert json.loads(entry.read_text())["by"] == int(producers[0])
    # no temporary file left, nor the lock file: the entry only
    assert [p.name for p in entry.parent.iterdir()] == ["entry.json"]


def test_a_killed_writer_leaves_no_entry_and_the_next_one_writes_it(tmp_path):
    procs, entry, go = _writers(tmp_path, 1, 60.0)
    go.touch()
    writing = Path(str(tmp_path / "producers.log") + ".writing")
    deadline = time.monotonic() + TIMEOUT_S
    while not writing.exists():  # a third of the entry is on disk, under a temporary name
        assert procs[0].poll() is None and time.monotonic() < deadline, procs[0].communicate()
        time.sleep(0.02)
    procs[0].send_signal(signal.SIGKILL)
    procs[0].wait(timeout=TIMEOUT_S)
    assert not entry.exists()  # nothing half-written under the entry's name
    leftovers = [p.name for p in entry.parent.glob(".entry.json.*.tmp")]
    assert len(leftovers) == 1  # the killed writer's temporary file

    # the lock died with its holder: the next process takes it at once, removes the leftover
    # and writes the entry whole
    value = load_or_produce(entry, lambda p: json.loads(p.read_text()) if p.exists() else None,
                            lambda: {"by": os.getpid(), "rows": [1, 2, 3]},
                            lambda v, p: persist.atomic_write_json(p, v))
    assert value == {"by": os.getpid(), "rows": [1, 2, 3]}
    assert json.loads(entry.read_text()) == value
    assert [p.name for p in entry.parent.iterdir()] == ["entry.json"]


#: Processes asking for the same solved policy: each counts its own SARSOP solves.
_POLICY = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from uascma.policies import PolicySettings, make_policy
    from uascma.pomdp.sarsop import SARSOPSolver

    cache, go, log = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
    original = SARSOPSolver.solve_info

    def counted(self, pomdp):
        with open(log, "a") as fh:
            fh.write("solve\\n")
        return original(self, pomdp)

    SARSOPSolver.solve_info = counted
    while not go.exists():
        time.sleep(0.01)
    settings = PolicySettings(sarsop_precision=0.5, sarsop_timeout=5.0, cache_dir=cache)
    policy = make_policy("pomdp", p_obs=0.9, battery="G", settings=settings)
    print(policy.alpha.alphas.shape[0], float(policy.alpha.alphas.sum()))
""")


def test_processes_asking_for_one_policy_solve_it_once(tmp_path):
    go, log = tmp_path / "go", tmp_path / "solves.log"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    procs = [subprocess.Popen([sys.executable, "-c", _POLICY, str(tmp_path / "cache"), str(go),
                               str(log)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(3)]
    time.sleep(1.0)
    go.touch()
    outs = [p.communicate(timeout=TIMEOUT_S) for p in procs]
    assert [p.returncode for p in procs] == [0] * 3, [err for _, err in outs]
    assert log.read_text().split() == ["solve"]
    assert len({out for out, _ in outs}) == 1  # the same policy for all three
    names = sorted(p.name for p in (tmp_path / "cache" / "policies").iterdir())
    assert len(names) == 2 and names[0].endswith(".json") and names[1].endswith(".npz")
    assert names[0].removesuffix(".json") == names[1].removesuffix(".npz")


def test_only_persist_imports_hashlib_or_fcntl():
    # one module holds the keys, the lock and the hashes: a second use of hashlib or fcntl in
    # the package would be a second key function or a second lock
    import ast

    import uascma

    root = Path(uascma.__file__).parent
    users = set()
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] in ("hashlib", "fcntl") for n in names):
                users.add(path.relative_to(root).as_posix())
    assert users == {"persist.py"}


def test_blake2b_word_is_the_little_endian_8_byte_blake2b():
    import hashlib

    from uascma.persist import blake2b_word

    for data, person in ((b"", b""), (b"sflight", b"uascma.streams"), (bytes(range(200)), b"x")):
        digest = hashlib.blake2b(data, digest_size=8, person=person).digest()
        assert blake2b_word(data, person=person) == int.from_bytes(digest, "little")
        assert 0 <= blake2b_word(data, person=person) < 2 ** 64
