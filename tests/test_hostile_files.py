"""Hostile files: every file the project reads or writes is handled safely (docs/reliability.md).

One test per finding of a hostile-user review: a device or a FIFO where a file is read (the
city map, a campaign's observation model), a malformed map, a gzip bomb, an output that is a
FIFO or a device, a ``.lock`` planted as a symbolic link, two runs writing one flight folder,
and a full disk in the middle of a write. Each asserts the one-line error (``uascma: error:
...``, exit code 2) or the safe behaviour, and that nothing outside the output is touched.
"""

from __future__ import annotations

import errno
import gzip
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uascma.cli import main
from uascma.errors import ConfigError, ModelFileError, UascmaError
from uascma.io import (
    FileWriteError,
    atomic_open,
    atomic_write_text,
    file_sha256,
    load_npz,
    open_append,
    read_bytes,
    read_maybe_gzip,
)
from uascma.lock import FolderBusyError, FolderLock, LockFileError

CONFIGS = Path(__file__).resolve().parents[1] / "src" / "uascma" / "configs"
TMAT_SPEC = """
name = "hostile"
simulator = "tmat"
policies = ["noop"]
p_obs = [0.9]
batteries = ["G"]
runs_per_cell = 4
master_seed = 1
{extra}
[tmat]
steps = 10
runs_per_task = 4
"""


def one_error(capsys, argv: list[str], *fragments: str) -> str:
    """Run ``main(argv)``: exit code 2 and exactly one stderr line holding every fragment."""
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("uascma: error: "), err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


def hifi_config_with_map(tmp_path: Path, map_path: str | Path) -> Path:
    text = (CONFIGS / "hifi.toml").read_text()
    assert 'map = ""' in text
    z = tmp_path / "z.toml"
    z.write_text(text.replace('map = ""', f'map = "{map_path}"', 1))
    return z


@pytest.fixture
def fifo(tmp_path) -> Path:
    path = tmp_path / "fifo"
    os.mkfifo(path)
    return path


def _run(argv: list[str], timeout: float = 300.0) -> subprocess.CompletedProcess:
    """``uascma ARGV`` in a child process (the timeout only keeps a hang from blocking the
    suite; it is far above what the command needs)."""
    return subprocess.run([sys.executable, "-m", "uascma.cli", *argv], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


# --- the city map -------------------------------------------------------------------------

def test_dev_zero_as_the_city_map_is_refused_without_reading_it(tmp_path, capsys):
    z = hifi_config_with_map(tmp_path, "/dev/zero")
    one_error(capsys, ["fly", "--config", str(z), "--json"], "/dev/zero", "city.map",
              "character device")


def test_a_fifo_as_the_city_map_returns_at_once_with_an_error(tmp_path, fifo):
    z = hifi_config_with_map(tmp_path, fifo)
    # a child process: were the FIFO opened for reading without O_NONBLOCK, it would wait for a
    # writer forever (no writer ever comes); the timeout only stops the suite from hanging
    out = _run(["fly", "--config", str(z), "--json"])
    assert out.returncode == 2, out.stderr
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("uascma: error: "), out.stderr
    assert str(fifo) in lines[0] and "FIFO" in lines[0]


def _map(features) -> dict:
    return {"type": "FeatureCollection", "features": features}


_SQUARE = [[-73.99, 40.75], [-73.989, 40.75], [-73.989, 40.751], [-73.99, 40.751],
           [-73.99, 40.75]]


@pytest.mark.parametrize("doc, fragment", [
    ({"type": "FeatureCollection"}, "'features' list"),
    (_map({"a": 1}), "'features' must be a list"),
    (_map(["not a feature"]), "feature 0: must be a GeoJSON Feature"),
    (_map([{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [[
        [str(x), str(y)] for x, y in _SQUARE]]}, "properties": {"height_m": 10}}]),
     "'-73.99' is not a finite number"),
    (_map([{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [
        [[-73.99, 40.75], [-73.98, 40.75]]]}, "properties": {"height_m": 10}}]),
     "at least 4 positions"),
    (_map([{"type": "Feature", "geometry": {"type": "MultiPolygon", "coordinates": [
        [[[1.0, 2.0, 3.0, 4.0]] * 4]]}, "properties": {"height_m": 10}}]),
     "a position must be [lon, lat]"),
    (_map([{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": 5},
            "properties": {"height_m": 10}}]), "must be a list, not int"),
], ids=["no-features", "features-not-list", "feature-not-object", "string-coordinates",
        "short-ring", "bad-position", "coordinates-not-list"])
def test_a_malformed_map_is_one_error_naming_the_file_and_the_problem(tmp_path, capsys, doc,
                                                                       fragment):
    bad = tmp_path / "map.geojson"
    bad.write_text(json.dumps(doc))
    z = hifi_config_with_map(tmp_path, bad)
    one_error(capsys, ["fly", "--config", str(z), "--json"], str(bad), "city.map", fragment)


# --- observation models -------------------------------------------------------------------

@pytest.mark.parametrize("which", ["/dev/zero", "fifo"])
def test_a_device_or_fifo_as_the_campaigns_observation_model_is_refused(tmp_path, capsys, which):
    # named .npz and used by a policy of the spec (map-mdp), so that the spec itself is valid
    # and the file's kind is what is refused
    target = tmp_path / "model.npz"
    if which == "fifo":
        os.mkfifo(target)
    else:
        target.symlink_to(which)
    spec = tmp_path / "spec.toml"
    spec.write_text(TMAT_SPEC.replace('policies = ["noop"]', 'policies = ["map-mdp"]').format(
        extra=f'observation_model = "{target}"\n'))
    target = str(target)
    out = tmp_path / "camp"
    one_error(capsys, ["campaign", "run", str(spec), "--out", str(out)], target,
              "FIFO" if which == "fifo" else "character device")


def test_the_observation_model_hash_and_loader_refuse_a_fifo_at_once(fifo):
    from uascma.model.observations import ObservationModelError, load_observation_model

    with pytest.raises(ModelFileError, match="FIFO"):
        file_sha256(fifo, error=ModelFileError)
    with pytest.raises(ObservationModelError, match="FIFO"):
        load_observation_model(fifo)


# --- a gzip bomb --------------------------------------------------------------------------

def test_a_gzip_bomb_pomdp_is_refused_by_its_decompressed_size(tmp_path, capsys, monkeypatch):
    bomb = tmp_path / "bomb.pomdp.gz"
    with gzip.open(bomb, "wb", compresslevel=9) as gz:
        chunk = b"\n" * 2**20
        for _ in range(64):  # 64 MiB of newlines, ~64 KiB compressed
            gz.write(chunk)
    assert bomb.stat().st_size < 2**20
    monkeypatch.setenv("UASCMA_MEMORY_BUDGET", "16M")
    one_error(capsys, ["solve", "pomdp", str(bomb), "--solver", "fib"], str(bomb),
              "decompressed")


def test_the_gzip_reader_reads_a_good_gzip_file_whole(tmp_path):
    data = b"discount: 0.95\n" * 1000
    good = tmp_path / "x.gz"
    good.write_bytes(gzip.compress(data))
    assert read_maybe_gzip(good, max_bytes=len(data)) == data
    with pytest.raises(ConfigError, match="decompressed to more than"):
        read_maybe_gzip(good, max_bytes=len(data) - 1)


# --- outputs that are not regular files ----------------------------------------------------

@pytest.mark.parametrize("which", ["fifo", "/dev/null"])
def test_fit_identify_refuses_a_fifo_or_device_as_out(tmp_path, capsys, fifo, which):
    target = str(fifo) if which == "fifo" else which
    one_error(capsys, ["fit", "identify", "--out", target], target, "not a regular file")
    if which == "fifo":
        assert fifo.is_fifo()  # not replaced by a regular file


def test_an_atomic_write_refuses_a_symlink_or_fifo_target_and_keeps_the_victim(tmp_path, fifo):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    link = tmp_path / "out.json"
    link.symlink_to(victim)
    with pytest.raises(FileWriteError, match="symbolic link"):
        atomic_write_text(link, "{}")
    with pytest.raises(FileWriteError, match="FIFO"):
        atomic_write_text(fifo, "{}")
    assert victim.read_text() == "precious\n" and link.is_symlink() and fifo.is_fifo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "out.json", "victim.txt"]


def test_an_appended_log_is_never_opened_through_a_symlink(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    log = tmp_path / "evaluations.jsonl"
    log.symlink_to(victim)
    with pytest.raises(UascmaError, match="symbolic link"):
        open_append(log)
    assert victim.read_text() == "precious\n"
    good = tmp_path / "good.jsonl"
    with open_append(good) as fh:
        fh.write("1\n")
    with open_append(good) as fh:
        fh.write("2\n")
    assert good.read_text() == "1\n2\n"


# --- the folder lock ----------------------------------------------------------------------

def test_a_symlinked_lock_file_is_refused_and_its_victim_survives(tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    spec = tmp_path / "tiny.toml"
    spec.write_text(TMAT_SPEC.format(extra=""))
    out = tmp_path / "camp"
    out.mkdir()
    (out / ".lock").symlink_to(victim)
    one_error(capsys, ["campaign", "run", str(spec), "--out", str(out)], ".lock",
              "symbolic link")
    assert victim.read_text() == "precious\n"
    assert (out / ".lock").is_symlink()


def test_a_hard_linked_or_fifo_lock_file_is_refused(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    hard = tmp_path / "hard"
    hard.mkdir()
    os.link(victim, hard / ".lock")
    with pytest.raises(LockFileError, match="hard link"):
        FolderLock(hard).acquire()
    assert victim.read_text() == "precious\n"
    fifo_dir = tmp_path / "fifo"
    fifo_dir.mkdir()
    os.mkfifo(fifo_dir / ".lock")
    with pytest.raises(LockFileError, match="FIFO"):
        FolderLock(fifo_dir).acquire()


# --- two runs on one flight folder -----------------------------------------------------------

def test_a_second_fly_on_a_locked_flight_folder_is_refused_naming_the_holder(tmp_path):
    out = tmp_path / "flight"
    with FolderLock(out, what="flight folder"):  # the first run, held deterministically
        done = _run(["fly", "--out", str(out), "--json"])
    assert done.returncode == 2, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("uascma: error: "), done.stderr
    assert f"pid {os.getpid()}" in lines[0] and "in use" in lines[0]
    assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing of a second flight


def test_a_second_case_study_on_a_locked_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "case"
    with FolderLock(out, what="case-study folder"):
        one_error(capsys, ["case-study", "--out", str(out), "--no-figures"], "in use",
                  f"pid {os.getpid()}")
    assert sorted(p.name for p in out.iterdir()) == [".lock"]


def test_a_refused_flight_leaves_no_folder_behind(tmp_path, capsys):
    out = tmp_path / "new" / "flight"
    z = hifi_config_with_map(tmp_path, "/dev/zero")
    one_error(capsys, ["fly", "--config", str(z), "--out", str(out)], "/dev/zero")
    assert not out.exists()


def test_folder_busy_names_the_holder():
    import tempfile

    with tempfile.TemporaryDirectory() as d, FolderLock(d, what="flight folder"):
        with pytest.raises(FolderBusyError, match=f"pid {os.getpid()}"):
            FolderLock(d, what="flight folder").acquire()


# --- a full disk ---------------------------------------------------------------------------

def _full_disk_after(monkeypatch, module, name: str):
    """Make ``module.name`` (a writer taking a handle first) write a little, then fail as a
    full disk does."""
    def failing(fh, *args, **kwargs):
        fh.write(b"partial" if "b" in getattr(fh, "mode", "w") else "partial")
        fh.flush()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(module, name, failing)


def test_a_full_disk_while_writing_log_csv_leaves_no_file_under_its_name(tmp_path,
                                                                        monkeypatch):
    from uascma.hifi.vehicle.flight import LOG_COLUMNS, SECOND_COLUMNS, ExitStatus, FlightRecord

    rec = FlightRecord(ExitStatus.COMPLETED, "ok", 1.0, 1.0, 1.0, 22.0, 0.1, 0.9, 0.1, 6,
                       np.zeros((3, len(LOG_COLUMNS) + 6)),
                       np.zeros((2, len(SECOND_COLUMNS))))
    _full_disk_after(monkeypatch, np, "savetxt")
    out = tmp_path / "flight"
    with pytest.raises(FileWriteError) as err:
        rec.save(out)
    message = str(err.value)
    assert "\n" not in message and "log.csv" in message and "No space left" in message
    assert not (out / "log.csv").exists() and not (out / "seconds.csv").exists()
    assert sorted(p.name for p in out.iterdir()) == ["flight.json"]  # no temporary left


def test_a_full_disk_during_an_export_is_one_line_and_leaves_no_file(tmp_path, capsys,
                                                                     monkeypatch):
    _full_disk_after(monkeypatch, np, "savez")
    target = tmp_path / "mdp.npz"
    one_error(capsys, ["export", "model", "--out", str(target)], "mdp.npz", "No space left")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_atomic_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_open(target, "w") as fh:
        fh.write("new, half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


# --- the reader itself ---------------------------------------------------------------------

def test_the_reader_refuses_by_kind_and_size(tmp_path, fifo):
    import socket

    with pytest.raises(ConfigError, match="is a folder"):
        read_bytes(tmp_path)
    with pytest.raises(ConfigError, match="FIFO"):
        read_bytes(fifo)
    with pytest.raises(ConfigError, match="character device"):
        read_bytes("/dev/urandom")
    sock_path = tmp_path / "s.sock"
    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(sock_path))
        with pytest.raises(ConfigError, match="socket"):
            read_bytes(sock_path)
    sparse = tmp_path / "sparse"
    with open(sparse, "wb") as fh:
        fh.truncate(2**40)  # 1 TiB claimed, nothing on disk
    with pytest.raises(ConfigError, match=r"1,099,511,627,776 bytes.*exceeds the memory budget"):
        read_bytes(sparse)
    with pytest.raises(ConfigError, match="exceeds the memory budget"):
        file_sha256(sparse)
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    with pytest.raises(ConfigError, match="cannot read"):
        read_bytes(loop)
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    with pytest.raises(ConfigError, match="not found"):
        read_bytes(dangling)
    small = tmp_path / "small"
    small.write_bytes(b"12345")
    assert read_bytes(small, max_bytes=5) == b"12345"
    with pytest.raises(ConfigError, match="5 bytes, more than the 4 bytes"):
        read_bytes(small, max_bytes=4)


def test_the_reader_is_bound_by_the_memory_budget(tmp_path, monkeypatch):
    big = tmp_path / "big"
    big.write_bytes(b"x" * 3000)
    monkeypatch.setenv("UASCMA_MEMORY_BUDGET", "2K")
    with pytest.raises(ConfigError, match="UASCMA_MEMORY_BUDGET"):
        read_bytes(big, max_bytes=10**9)


def test_an_npz_whose_members_unpack_beyond_the_limit_is_refused(tmp_path):
    path = tmp_path / "z.npz"
    np.savez_compressed(path, a=np.zeros(2**20))  # 8 MiB of zeros, a few KiB on disk
    assert path.stat().st_size < 2**16
    with pytest.raises(ModelFileError, match="unpack to"):
        load_npz(path, max_bytes=2**20)
    assert load_npz(path)["a"].shape == (2**20,)
    single = tmp_path / "one.npy"
    np.save(single, np.zeros(3))
    with pytest.raises(ModelFileError, match="zip archive"):
        load_npz(single)
