"""Kernels compiled ahead of time (uascma.aot): signatures, the guard that sends a call of other
types to numba, and a probe bundle built, loaded without numba, damaged, re-keyed and failed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from oracles import require_c_compiler
from uascma import aot

# ---- signatures ----


def test_parse_signature_examples():
    assert aot.parse_signature("int64(float64[::1], float64, int64[:, ::1])") == (
        "int64", [("float64", 1), ("float64", 0), ("int64", 2)])
    assert aot.parse_signature("none(float64[:, :, ::1])") == ("none", [("float64", 3)])
    assert aot.parse_signature("float64()") == ("float64", [])


@pytest.mark.parametrize("bad", ["float64", "int64(float32)", "none(float64[:, :])",
                                 "none(float64[::1, :])", "(float64)", "none(complex128[::1])",
                                 "float32(float64)", "int64(float64"])
def test_parse_signature_refuses(bad):
    with pytest.raises(ValueError, match="signature"):
        aot.parse_signature(bad)


ARG = st.tuples(st.sampled_from(["float64", "int64"]), st.integers(0, 3))


def _text(dtype: str, ndim: int) -> str:
    return dtype if ndim == 0 else f"{dtype}[{', '.join([':'] * (ndim - 1) + ['::1'])}]"


@given(st.sampled_from(["none", "int64", "float64"]), st.lists(ARG, max_size=12))
def test_parse_signature_round_trip(ret, args):
    sig = f"{ret}({', '.join(_text(d, n) for d, n in args)})"
    assert aot.parse_signature(sig) == (ret, args)


# ---- the guard ----


def test_guard_sends_only_exact_types_to_the_entry():
    calls = []
    call = aot.guarded(lambda *a: calls.append("entry") or "entry",
                       "float64(float64[:, ::1], float64, int64, int64[::1])",
                       lambda: (lambda *a: calls.append("jit") or "jit"))
    a2, i1 = np.zeros((2, 3)), np.zeros(4, dtype=np.int64)
    assert call(a2, 1.0, 2, i1) == "entry"
    assert call(a2, np.float64(1.0), np.int64(2), i1) == "entry"
    readonly = a2.copy()
    readonly.flags.writeable = False
    for args in [(a2, 1, 2, i1),  # an int where numba would type a float: another signature
                 (a2, 1.0, 2.0, i1), (a2, 1.0, True, i1),
                 (np.zeros((3, 2)).T, 1.0, 2, i1),  # not C-ordered
                 (readonly, 1.0, 2, i1),
                 (a2.astype(np.float32), 1.0, 2, i1), (a2, 1.0, 2, i1.astype(np.float64)),
                 (a2.astype(">f8"), 1.0, 2, i1),  # another byte order
                 # misaligned:
                 (np.zeros(49, np.uint8)[1:].view(np.float64).reshape(2, 3), 1.0, 2, i1),
                 (a2[0], 1.0, 2, i1), (a2, 1.0, 2), (list(a2), 1.0, 2, i1)]:
        calls.clear()
        assert call(*args) == "jit", args
    assert calls == ["jit"]


def _value(kind, dtype, shape, order, step, writeable):
    if kind == "py":
        return {"float64": 1.5, "int64": 3, "float32": True}[dtype]
    if kind == "np":
        return np.dtype(dtype).type(1)
    a = np.zeros(tuple(s * step for s in shape), dtype=dtype, order=order)
    a = a[tuple(slice(None, None, step) for _ in shape)]
    a.flags.writeable = writeable
    return a


@given(st.sampled_from(["py", "np", "array"]), st.sampled_from(["float64", "int64", "float32",
                                                                 ">f8"]),
       st.lists(st.integers(1, 3), min_size=1, max_size=3), st.sampled_from("CF"),
       st.sampled_from([1, 2]), st.booleans(), st.sampled_from(["float64", "int64"]),
       st.integers(0, 3))
@settings(deadline=None)  # the first example imports numba
def test_accepts_agrees_with_numbas_own_typing(kind, dtype, shape, order, step, writeable,
                                               want_dtype, want_ndim):
    """The guard's check against an independent oracle: numba's typeof of the value equals the
    signature's type exactly when the guard lets the value through to the entry."""
    import numba
    from numba.core import sigutils

    if kind != "array" and dtype == ">f8":
        dtype = "float64"
    value = _value(kind, dtype, shape, order, step, writeable)
    sig = f"none({_text(want_dtype, want_ndim)})"
    (want,), _ = sigutils.normalize_signature(sig)
    try:
        typed = numba.typeof(value)
    except (ValueError, numba.core.errors.NumbaError):  # numba has no type for it (">f8")
        typed = None
    assert aot._accepts(sig)(value) == (typed == want), (value, sig)


# ---- a probe bundle, built and loaded in child processes ----

KERNELS = '''
import numpy as np
from uascma import aot

jit = aot.kernel_decorator("probe_bundle")


@jit
def _scale(x, k):
    return k * x


@jit(boundscheck=False)
def weighted_sum(a, w):
    s = 0.0
    for i in range(a.shape[0]):
        s += _scale(a[i], w)
    return s
'''

BUNDLE = '''
NAME = "probe"
MODULES = ("probe_kernels",)
ENTRIES = {("probe_kernels", "weighted_sum"): "float64(float64[::1], float64)"}
'''

RUN = '''
import logging, sys
logging.basicConfig(format="%(name)s: %(message)s")  # the library's warnings on stderr
import numpy as np
import probe_kernels
a = np.arange(5.0) if sys.argv[1] == "float" else np.arange(5)
print(probe_kernels.weighted_sum(a, 2.0), "numba" in sys.modules)
'''


def _probe(tmp_path: Path, *, aot_on: bool = True, kind: str = "float",
           extra_env: dict[str, str] | None = None) -> tuple[list[str], list[str]]:
    env = dict(os.environ, PYTHONPATH=str(tmp_path), UASCMA_AOT="1" if aot_on else "0",
               UASCMA_KERNEL_CACHE=str(tmp_path / "kernels"), NUMBA_CACHE_DIR=str(
                   tmp_path / "numba"), UASCMA_COMPILE_NOTICE="1", **(extra_env or {}))
    done = subprocess.run([sys.executable, "-c", RUN, kind], env=env, capture_output=True,
                          text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    return done.stdout.split(), done.stderr.strip().splitlines()


def _folders(tmp_path: Path) -> list[Path]:
    return sorted(p for p in (tmp_path / "kernels").glob("probe-*") if p.is_dir())


@pytest.fixture
def probe(tmp_path):
    require_c_compiler("the compiled-kernel build tests")
    (tmp_path / "probe_kernels.py").write_text(KERNELS)
    (tmp_path / "probe_bundle.py").write_text(BUNDLE)
    return tmp_path


def test_built_once_then_loaded_without_numba(probe):
    out, err = _probe(probe)
    assert out == ["20.0", "False"]  # the first run builds in a child, then loads the module
    assert [ln for ln in err if "compiling kernels, once" in ln] == err and len(err) == 1
    (folder,) = _folders(probe)
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["entries"] == ["probe_kernels.weighted_sum"]
    assert not list((probe / "kernels").glob(".probe-*"))  # no temporary folder left
    out, err = _probe(probe)
    assert out == ["20.0", "False"] and err == []  # loaded: no build, no notice
    out, err = _probe(probe, aot_on=False)
    assert out == ["20.0", "True"] and err == []  # the JIT path: the same number


def test_a_call_of_other_types_goes_to_numba(probe):
    _probe(probe)
    out, _ = _probe(probe, kind="int")  # int64 array: not the entry's signature
    assert out == ["20.0", "True"]


def test_a_damaged_build_is_reported_and_rebuilt(probe):
    _probe(probe)
    (folder,) = _folders(probe)
    manifest = json.loads((folder / "manifest.json").read_text())
    so = folder / manifest["file"]
    so.write_bytes(so.read_bytes()[: so.stat().st_size // 2])  # truncated
    out, err = _probe(probe)
    assert out == ["20.0", "False"]
    assert len([ln for ln in err if "damaged" in ln and str(folder) in ln]) == 1
    rebuilt = json.loads((folder / "manifest.json").read_text())
    assert aot._sha256_file(folder / rebuilt["file"]) == rebuilt["sha256"]  # a whole module
    (folder / "manifest.json").write_text("{not json")
    out, err = _probe(probe)
    assert out == ["20.0", "False"] and any("damaged" in ln for ln in err)
    assert _probe(probe) == (["20.0", "False"], [])


def test_a_changed_source_is_another_build(probe):
    _probe(probe)
    (old,) = _folders(probe)
    (probe / "kernels" / ".probe-0123-killed").mkdir()  # a killed build's temporary folder
    (probe / "probe_kernels.py").write_text(KERNELS.replace("return k * x", "return 3.0 * x"))
    out, _ = _probe(probe)
    assert out == ["30.0", "False"]  # the new source, built anew: never the old module
    assert old in _folders(probe) and len(_folders(probe)) == 2
    assert not list((probe / "kernels").glob(".probe-*"))  # a new build clears a killed one's


def test_a_failed_build_falls_back_to_the_jit_and_is_not_retried(probe):
    env = {"CC": str(probe / "no-such-compiler")}
    out, err = _probe(probe, extra_env=env)
    assert out == ["20.0", "True"]
    assert any("could not build the compiled kernels" in ln for ln in err)
    (failed,) = (probe / "kernels").glob("probe-*.failed")
    assert failed.read_text()
    assert not _folders(probe)
    out, err = _probe(probe, extra_env=env)
    assert out == ["20.0", "True"] and err == []  # recorded: no second attempt, no notice


def test_two_processes_at_once_share_one_build(probe):
    env = dict(os.environ, PYTHONPATH=str(probe), UASCMA_AOT="1",
               UASCMA_KERNEL_CACHE=str(probe / "kernels"), NUMBA_CACHE_DIR=str(probe / "nb"))
    procs = [subprocess.Popen([sys.executable, "-c", RUN, "float"], env=env, cwd=probe,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate()[0].split() for p in procs]
    assert [o[0] for o in outs] == ["20.0", "20.0"]
    assert len(_folders(probe)) == 1 and not list((probe / "kernels").glob(".probe-*"))


def test_a_kernel_pickles_by_name():
    import pickle

    from uascma.hifi.vehicle import kernels as K

    assert pickle.loads(pickle.dumps(K.predict_eod)) is K.predict_eod


def test_cli_default_and_the_folder(monkeypatch, tmp_path):
    monkeypatch.delenv(aot.ENV, raising=False)
    assert not aot.enabled()
    aot.use_cli_default()
    assert aot.enabled()
    monkeypatch.setenv(aot.ENV, "0")
    aot.use_cli_default()
    assert not aot.enabled()  # the user's choice stands
    monkeypatch.setenv(aot.FOLDER_ENV, str(tmp_path))
    assert aot.kernel_folder() == tmp_path


def test_build_command_usage():
    done = subprocess.run([sys.executable, "-m", "uascma.aot"], capture_output=True, text=True)
    assert done.returncode == 2 and "usage" in done.stderr


# ---- records ----


def test_parse_signature_reads_a_record():
    sig = "int64(float64, uascma.hifi.records.Ground(float64[:, ::1], float64, float64, " \
          "float64))"
    assert aot.parse_signature(sig) == ("int64", [
        ("float64", 0),
        ("uascma.hifi.records.Ground", [("float64", 2), ("float64", 0), ("float64", 0),
                                        ("float64", 0)])])
    for bad in ["none(Ground(float64))", "none(a.B())", "none(a.B(float32))",
                "none(a.B(float64[:, :]))"]:
        with pytest.raises(ValueError, match="signature"):
            aot.parse_signature(bad)


def test_guard_checks_a_records_class_and_each_field():
    from uascma.hifi.records import Ground, Track

    sig = "int64(uascma.hifi.records.Ground(float64[:, ::1], float64, float64, float64))"
    calls = []
    call = aot.guarded(lambda *a: calls.append("entry") or "entry", sig,
                       lambda: (lambda *a: calls.append("jit") or "jit"))
    heights = np.zeros((2, 3))
    assert call(Ground(heights, 0.0, 1.0, 2.0)) == "entry"
    for args in [(tuple(Ground(heights, 0.0, 1.0, 2.0)),),  # a plain tuple: another type
                 (Ground(heights.T, 0.0, 1.0, 2.0),), (Ground(heights, 0, 1.0, 2.0),),
                 (Track(heights, 0.0, 1.0),)]:
        assert call(*args) == "jit", args
    assert calls == ["entry", "jit", "jit", "jit", "jit"]


def test_a_records_numba_type_is_numbas_own():
    """The signature's type of a record is what numba's typeof gives an instance (so a call
    with the record's exact types is the entry's signature)."""
    import numba

    from uascma.hifi.records import Ground

    sig = "none(uascma.hifi.records.Ground(float64[:, ::1], float64, float64, float64))"
    (want,) = aot.numba_signature(sig).args
    assert numba.typeof(Ground(np.zeros((2, 2)), 0.0, 1.0, 2.0)) == want


# ---- without numba.pycc (announced for removal by numba) ----


def test_pycc_missing_is_a_debug_record_not_a_warning(monkeypatch, caplog):
    monkeypatch.setitem(sys.modules, "numba.pycc", None)  # its import fails
    monkeypatch.setattr(aot, "_pycc", {})
    with caplog.at_level("DEBUG", logger="uascma.aot"):
        assert aot.pycc_available() is False
        assert aot.pycc_available() is False  # checked once
    assert [r.levelname for r in caplog.records] == ["DEBUG"]
    assert "numba.pycc cannot be imported" in caplog.records[0].getMessage()


def test_without_pycc_the_kernels_run_on_the_jit_cache_and_nothing_is_built(probe):
    no_pycc = ('import sys; sys.modules["numba.pycc"] = None\n'
               'import logging; logging.getLogger("uascma").setLevel(logging.DEBUG)\n')
    run = probe / "run_no_pycc.py"
    run.write_text(no_pycc + RUN)
    env = dict(os.environ, PYTHONPATH=str(probe), UASCMA_AOT="1",
               UASCMA_KERNEL_CACHE=str(probe / "kernels"), NUMBA_CACHE_DIR=str(probe / "nb"))
    for _ in range(2):
        done = subprocess.run([sys.executable, str(run), "float"], env=env, cwd=probe,
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert done.stdout.split() == ["20.0", "True"]  # numba's JIT: the same number
        err = done.stderr.strip().splitlines()
        assert err and all("numba.pycc cannot be imported" in ln for ln in err), err
    assert not _folders(probe) and not list((probe / "kernels").glob("probe-*.failed"))
    out, err = _probe(probe)  # with numba.pycc back, the bundle is built as before
    assert out == ["20.0", "False"] and len(_folders(probe)) == 1


def test_ensure_is_off_without_the_bundle_switch(monkeypatch):
    monkeypatch.setenv("UASCMA_AOT", "0")
    assert aot.ensure("uascma.hifi.compiled_flight") is False


def test_a_build_child_without_pycc_is_a_debug_record(monkeypatch, tmp_path, caplog):
    (tmp_path / "flight-0.failed").write_text(f"{aot._NO_PYCC}: No module named 'numba.pycc'\n")
    monkeypatch.setattr(aot, "bundle_folder", lambda bundle, key=None: tmp_path / "flight-0")

    class Child:  # a build child that has exited
        log = open(os.devnull, "rb")  # closed by _wait

        def wait(self) -> int:
            return 1

    with caplog.at_level("DEBUG", logger="uascma.aot"):
        aot._wait("uascma.hifi.compiled_flight", Child())  # type: ignore[arg-type]
    assert [r.levelname for r in caplog.records] == ["DEBUG"]
    assert "numba's JIT" in caplog.records[0].getMessage()
