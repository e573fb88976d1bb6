"""Kernels compiled ahead of time: a process that runs them need not import numba.

numba's JIT charges every process about 0.75 s before the first kernel runs, even when every
kernel is in its on-disk cache: numba's import, its type registries (which import
``scipy.linalg``) and loading the machine code. For a one-flight command that is most of the
wall time (BENCHMARKS.md, "Start-up and speed targets"). So the kernels a command calls from Python
are also built, once, into a CPython extension module (``numba.pycc``), which a later process
imports with NumPy alone.

A *bundle* is a module that lists its entry kernels and their exact signatures (``ENTRIES``)
and the modules whose source they are compiled from (``MODULES``); the flight's is
:mod:`uascma.hifi.compiled_flight`. Its extension module lives under the user cache
(``kernels/``, :func:`kernel_folder`), keyed by the SHA-256 of those sources, this file, numba's
and llvmlite's versions, NumPy's, Python's, the platform and the CPU: a changed input means
another key, so a stale build is never loaded. A manifest beside it records the module's own
SHA-256; a file that does not match it (truncated, damaged) is reported in one line, removed
and rebuilt, never imported.

Kernel functions are decorated with :func:`kernel_decorator` of their bundle. A decorated
function is a :class:`Kernel`; on its first call it becomes

- the bundle's compiled entry, when the bundle is on (``UASCMA_AOT=1``; the command line sets it
  unless the user has set ``0``), the function is an entry, and the call's arguments have the
  entry's exact types (arrays: dtype, dimensions, C order, aligned, writeable); any other call
  goes to numba, as below, so a result never depends on which path ran;
- otherwise the numba dispatcher ``njit(cache=True, nogil=True, **options)``, created then:
  numba is imported by the first call that needs it, not at import. Compiled code that calls a
  :class:`Kernel` sees its dispatcher (numba's ``typeof`` is taught the class).

The two paths give the same numbers bit for bit: the entries are the same numba compilation of
the same source, called through a C wrapper instead of the dispatcher
(``tests/hifi/test_compiled_flight.py`` flies both). When the bundle is on but not built, the
first call builds it in a child process (``python -m uascma.aot BUNDLE``, under a lock
(:class:`uascma.persist.FileLock` on ``kernels/NAME.lock``), so two processes never build the
same key; the folder is filled under a temporary name and renamed into place,
:func:`uascma.persist.atomic_dir`) and then loads it; :func:`prebuild` starts that child early,
so that a command can do other work while it compiles. A build that fails (no C compiler, say)
is recorded beside the folder with its error, reported once, and the JIT is used from then on.

**A backup, not a requirement.** The package's mechanism for compiled kernels is numba's JIT
with its on-disk cache (``cache=True``), filled by the first command that needs a kernel (the
notice of :mod:`uascma.jitcache`) or beforehand by ``uascma warm``. ``numba.pycc``, which builds
the bundles, is deprecated by numba and announced for removal, so the bundle is kept only where
it was measured to pay: the flight's (:mod:`uascma.hifi.compiled_flight`), whose warm one-flight
``uascma fly`` does not import numba (BENCHMARKS.md, "Fresh install": 0.47-0.65 s and 97 MB of a
whole process, against 1.38 s and 217 MB on the JIT cache alone).
:func:`pycc_available` is checked before anything is built, without importing numba; where
``numba.pycc`` cannot be imported (or a build child finds it cannot), nothing is built, one
debug record says so, and the kernels come from numba's cache with the same numbers. Where it
goes away for good, deleting the bundle costs a warm ``fly`` that import and nothing else.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.machinery
import importlib.util
import json
import logging
import os
import platform
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple, cast

from uascma import envvars
from uascma.io import default_cache_dir, package_version_bytes
from uascma.persist import (
    FileLock,
    LockFileError,
    LockUnsupportedError,
    atomic_dir,
    atomic_write_text,
    hasher,
    remove_leftovers,
    sha256_hex,
)

logger = logging.getLogger(__name__)

ENV = envvars.AOT
#: the folder of the built modules: ``$UASCMA_KERNEL_CACHE``, else ``kernels/`` of the user cache
FOLDER_ENV = envvars.KERNEL_CACHE
#: the manifest's layout; bump it when the manifest or the module naming changes
FORMAT = 1

_OPTIONS_DEFAULT = {"cache": True, "nogil": True}


def enabled() -> bool:
    """Whether kernels use their bundle's compiled entries (``UASCMA_AOT`` on; unset or empty:
    off)."""
    return bool(envvars.flag(ENV, default=False))


def use_cli_default() -> None:
    """The command line's default: bundles on (``UASCMA_AOT=1``) unless the user set it, for
    this process and the worker processes it starts (an empty value counts as unset)."""
    envvars.set_default(ENV, "1")


_pycc: dict[str, bool] = {}
#: the first line of a build's failure record when numba.pycc could not be imported
_NO_PYCC = "numba.pycc cannot be imported"


def pycc_available() -> bool:
    """Whether ``numba.pycc``, which builds the bundles, can be had (checked once per process;
    numba has announced its removal). Without it nothing is built and the kernels use numba's
    JIT and its on-disk cache, which give the same numbers: said in one debug record, not as a
    warning, since nothing is wrong.

    numba is not imported for this (a flight's process that loads a built bundle never imports
    it): when it is not loaded yet, the check is that its package has a ``pycc`` subpackage; a
    build child that then cannot import it records so, and that too is a debug record
    (:func:`_wait`). An import made to fail (``sys.modules["numba.pycc"] = None``) counts."""
    if "ok" not in _pycc:
        reason = _pycc_missing()
        if reason is not None:
            logger.debug("%s (%s): the compiled kernels come from numba's JIT and its on-disk "
                         "cache, not from an ahead-of-time bundle", _NO_PYCC, reason)
        _pycc["ok"] = reason is None
    return _pycc["ok"]


def _pycc_missing() -> str | None:
    """Why ``numba.pycc`` cannot be imported, or None when it can (as far as is known without
    importing numba)."""
    if "numba.pycc" in sys.modules:
        return None if sys.modules["numba.pycc"] is not None else "its import is blocked"
    if "numba" in sys.modules:
        import warnings

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # numba.pycc's pending deprecation
                importlib.import_module("numba.pycc")
        except ImportError as exc:
            return str(exc) or type(exc).__name__
        return None
    spec = importlib.util.find_spec("numba")
    folders = [] if spec is None else list(spec.submodule_search_locations or [])
    if any((Path(f) / "pycc" / "__init__.py").is_file() for f in folders):
        return None
    return "numba has no pycc subpackage"


def kernel_folder() -> Path:
    """Where built bundles live (``$UASCMA_KERNEL_CACHE``, else the user cache's ``kernels``)."""
    folder = envvars.path(FOLDER_ENV)
    return default_cache_dir() / "kernels" if folder is None else folder


# ---- signatures ----

_SCALARS = ("float64", "int64")
_RETURNS = ("none", *_SCALARS)


def parse_signature(sig: str) -> tuple[str, list[tuple[str, Any]]]:
    """``"int64(float64[::1], float64, int64[:, ::1])"`` -> ``("int64", [("float64", 1),
    ("float64", 0), ("int64", 2)])``: the return type and each argument's dtype and dimensions
    (0 for a scalar). Arrays are C-ordered (``[:, ::1]``); scalars and dtypes are float64 or
    int64; the return type is one of them or ``none``.

    An argument may also be a *record*, a ``typing.NamedTuple`` of such scalars and arrays
    named by its module and class: ``"none(pkg.mod.State(float64[::1], int64))"`` -> ``("none",
    [("pkg.mod.State", [("float64", 1), ("int64", 0)])])``. A kernel reads its fields by name;
    numba passes it as the fields' values (:func:`numba_signature`)."""
    sig = sig.replace(" ", "")
    head, _, rest = sig.partition("(")
    if head not in _RETURNS or not rest.endswith(")"):
        raise ValueError(f"signature {sig!r}: expected RETURN(ARG, ...), RETURN one of "
                         f"{', '.join(_RETURNS)}")
    args: list[tuple[str, Any]] = []
    for tok in _split_args(rest[:-1]):
        name, paren, fields = tok.partition("(")
        if not paren:
            args.append(_parse_value(sig, tok))
            continue
        parts = name.split(".")
        if len(parts) < 2 or not all(p.isidentifier() for p in parts) \
                or not fields.endswith(")"):
            raise ValueError(f"signature {sig!r}: record {tok!r} is not MODULE.CLASS(ARG, ...)")
        values = [_parse_value(sig, f) for f in _split_args(fields[:-1])]
        if not values:
            raise ValueError(f"signature {sig!r}: record {tok!r} has no fields")
        args.append((name, values))
    return head, args


def _parse_value(sig: str, tok: str) -> tuple[str, int]:
    dtype, _, dims = tok.partition("[")
    if dtype not in _SCALARS:
        raise ValueError(f"signature {sig!r}: argument type {tok!r} is not float64 or int64")
    if not dims:
        return dtype, 0
    parts = dims.rstrip("]").split(",")
    if parts[-1] != "::1" or any(p != ":" for p in parts[:-1]):
        raise ValueError(f"signature {sig!r}: array {tok!r} is not C-ordered ([:, ::1])")
    return dtype, len(parts)


def _split_args(body: str) -> list[str]:
    out, depth, cur = [], 0, ""
    for ch in body:
        depth += ch in "[("
        depth -= ch in "])"
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    if cur:
        out.append(cur)
    return out


def record_class(qualname: str) -> type[NamedTuple]:
    """The ``typing.NamedTuple`` class a signature's record names (``"pkg.mod.Class"``)."""
    module, _, name = qualname.rpartition(".")
    cls = getattr(importlib.import_module(module), name)
    if not (isinstance(cls, type) and issubclass(cls, tuple) and hasattr(cls, "_fields")):
        raise TypeError(f"{qualname} is not a NamedTuple class")
    return cast("type[NamedTuple]", cls)  # checked just above


def _value_text(dtype: str, ndim: int) -> str:
    return dtype if ndim == 0 else f"{dtype}[{', '.join([':'] * (ndim - 1) + ['::1'])}]"


def numba_signature(sig: str):
    """``sig`` as numba's ``Signature`` (numba is imported): a record is the named tuple type
    numba gives an instance of its class (``NamedTuple`` or, fields all of one type,
    ``NamedUniTuple``), as ``numba.typeof`` does."""
    from numba.core import sigutils, types, typing

    def value(dtype: str, ndim: int):
        return sigutils.normalize_signature(f"none({_value_text(dtype, ndim)})")[0][0]

    ret, args = parse_signature(sig)
    out = []
    for name, spec in args:
        if isinstance(spec, int):
            out.append(value(name, spec))
        else:
            cls = record_class(name)
            if len(cls._fields) != len(spec):
                raise ValueError(f"signature {sig!r}: {name} has {len(cls._fields)} fields, "
                                 f"not {len(spec)}")
            out.append(types.BaseTuple.from_types([value(*f) for f in spec], cls))
    rtype = types.none if ret == "none" else getattr(types, ret)
    return typing.signature(rtype, *out)


#: ``ndarray.flags.num`` bits an entry's array needs: C-contiguous, aligned, writeable
_FLAGS = 0x1 | 0x100 | 0x400


def _accepts(sig: str) -> Callable[..., bool]:
    """A function of the arguments of a call: whether numba would type them exactly as ``sig``
    (scalars: Python's or NumPy's float64/int64, not bool; arrays: exactly ``ndarray``, the
    dtype, the dimensions, C-ordered, aligned, writeable; a record: exactly its class, and each
    field so). Generated as one expression, since it runs at every call of an entry: half the
    time of a loop over one check per argument."""
    import numpy as np

    args = parse_signature(sig)[1]
    names = [f"a{i}" for i in range(len(args))]
    namespace: dict[str, Any] = {
        "ndarray": np.ndarray, "FLAGS": _FLAGS, "np_float64": np.float64, "np_int64": np.int64,
        "dt_float64": np.dtype(np.float64), "dt_int64": np.dtype(np.int64)}

    def term(a: str, dtype: str, ndim: int) -> str:
        if ndim == 0:
            py = "float" if dtype == "float64" else "int"
            return f"(type({a}) is {py} or type({a}) is np_{dtype})"
        return (f"(type({a}) is ndarray and {a}.dtype is dt_{dtype} and {a}.ndim == {ndim} "
                f"and {a}.flags.num & FLAGS == FLAGS)")

    terms = []
    for i, (a, (name, spec)) in enumerate(zip(names, args, strict=True)):
        if isinstance(spec, int):
            terms.append(term(a, name, spec))
            continue
        namespace[f"R{i}"] = record_class(name)
        terms.append(f"type({a}) is R{i}")
        terms.extend(term(f"{a}[{k}]", *f) for k, f in enumerate(spec))
    source = (f"def accepts({', '.join(names)}):\n"
              f"    return {' and '.join(terms) or 'True'}\n")
    exec(compile(source, f"<uascma.aot accepts {sig}>", "exec"), namespace)
    return namespace["accepts"]


def guarded(entry: Callable, sig: str, fallback: Callable[[], Callable]) -> Callable:
    """``entry`` (a compiled entry of signature ``sig``) for calls whose arguments have exactly
    its types; any other call goes to ``fallback()`` (the numba dispatcher). A dtype that is
    not NumPy's own float64/int64 object (another byte order, say) goes to numba too."""
    accepts = _accepts(sig)
    n = len(parse_signature(sig)[1])

    def call(*args):
        if len(args) == n and accepts(*args):
            return entry(*args)
        return fallback()(*args)

    call.__wrapped__ = entry  # type: ignore[attr-defined]  # as functools.wraps records it
    return call


def mangle(module: str, name: str) -> str:
    """The exported name of kernel ``module.name`` in a bundle's extension module."""
    return f"{module.replace('.', '_')}__{name}"


# ---- the kernels ----


class Kernel:
    """A kernel function; on its first call it binds to its bundle's compiled entry or to its
    numba dispatcher (module docstring). ``py_func`` is the plain function."""

    _typeof_registered = False

    def __init__(self, py_func: Callable, bundle: str, options: dict[str, Any],
                 on_dispatcher: Callable[[Any], None] | None = None) -> None:
        self.py_func = py_func
        self.bundle = bundle
        self.options = {**_OPTIONS_DEFAULT, **options}
        self.on_dispatcher = on_dispatcher
        self.__name__ = py_func.__name__
        self.__qualname__ = py_func.__qualname__
        self.__module__ = py_func.__module__
        self.__doc__ = py_func.__doc__
        self.__wrapped__ = py_func
        self._dispatcher = None
        self._call: Callable = self._first_call

    def __repr__(self) -> str:
        return f"<uascma kernel {self.__module__}.{self.__name__}>"

    def __reduce__(self) -> tuple:
        """Pickled by name, like a function: the other process binds its own copy."""
        return (_kernel_named, (self.__module__, self.__qualname__))

    def __call__(self, *args):
        return self._call(*args)

    def _first_call(self, *args):
        entry = bundle_entry(self.bundle, self.__module__, self.__name__) if enabled() else None
        if entry is None:
            self._call = self.dispatcher()
        else:
            self._call = guarded(entry[0], entry[1], self.dispatcher)
        return self._call(*args)

    def dispatcher(self):
        """The numba dispatcher of this kernel (numba is imported now if it was not)."""
        if self._dispatcher is None:
            import numba

            _register_typeof()
            from uascma import jitcache

            jitcache.numba_ready()
            self._dispatcher = numba.njit(**self.options)(self.py_func)
            if self.on_dispatcher is not None:
                self.on_dispatcher(self._dispatcher)
        return self._dispatcher


def _kernel_named(module: str, qualname: str) -> Kernel:
    return getattr(importlib.import_module(module), qualname)


def _register_typeof() -> None:
    if Kernel._typeof_registered:
        return
    from numba.core import types
    from numba.extending import typeof_impl

    @typeof_impl.register(Kernel)
    def _typeof_kernel(val: Kernel, c) -> types.Type:
        return types.Dispatcher(val.dispatcher())

    Kernel._typeof_registered = True


def kernel_decorator(bundle: str) -> Callable:
    """The decorator of the kernels of ``bundle`` (a module name): ``@jit`` or
    ``@jit(boundscheck=False, ...)`` with numba's options; ``on_dispatcher=f`` calls ``f`` with
    the dispatcher when it is created."""

    def jit(fn: Callable | None = None, /, *, on_dispatcher=None, **options):
        def wrap(f: Callable) -> Kernel:
            return Kernel(f, bundle, options, on_dispatcher)

        return wrap if fn is None else wrap(fn)

    return jit


def drop_stale_cache(dispatcher, *modules: ModuleType) -> bool:
    """Flush numba's on-disk cache of ``dispatcher`` if a module whose compiled functions it
    calls has changed since the cache was written.

    numba keys a cached function by its own source file only, and a cached caller carries the
    machine code of the callees it was compiled with: after an edit of a callee's file alone, a
    cached caller would go on running the old code. Returns True if flushed.
    """
    try:
        index = dispatcher._cache._cache_file._index_path  # private-read: numba: no public API
        if not os.path.exists(index):
            return False
        newest = max(os.path.getmtime(f) for m in modules if (f := m.__file__) is not None)
        if newest <= os.path.getmtime(index):
            return False
        dispatcher._cache.flush()  # private-read: numba: no public API
        return True
    except (AttributeError, OSError):  # pragma: no cover - numba without a file cache
        return False


# ---- bundles: key, load, build ----

_loaded: dict[str, dict[str, tuple[Callable, str]] | None] = {}
#: the build children this process started (:func:`prebuild`); a forked worker has none (it
#: waits on the build lock instead)
_building: dict[str, subprocess.Popen] = {}
os.register_at_fork(after_in_child=_building.clear)


def _source_path(module: str) -> Path:
    spec = importlib.util.find_spec(module)
    if spec is None or spec.origin is None:
        raise ImportError(f"no module {module}")
    return Path(spec.origin)


def _cpu_identity() -> str:
    """The CPU's model and feature flags (Linux ``/proc/cpuinfo``), else ``platform``'s name."""
    from uascma.numerics import cpu_info

    wanted = cpu_info()
    if wanted:
        return json.dumps(wanted, sort_keys=True)
    return f"{platform.processor()} {platform.machine()}"


def bundle_key(bundle: str) -> str:
    """The content key of a bundle's build (module docstring)."""
    import numpy as np

    spec = importlib.import_module(bundle)
    h = hasher(f"format {FORMAT}\n".encode())
    for module in (bundle, __name__, *spec.MODULES):
        h.update(module.encode())
        h.update(hasher(_source_path(module).read_bytes()).digest())
    for package in ("numba", "llvmlite"):
        h.update(hasher(package_version_bytes(package)).digest())
    for part in (np.__version__, sys.version, sysconfig.get_config_var("EXT_SUFFIX") or "",
                 platform.system(), platform.machine(), _cpu_identity()):
        h.update(str(part).encode() + b"\0")
    return h.hexdigest()


def _module_name(bundle: str, key: str) -> str:
    return f"_uascma_{importlib.import_module(bundle).NAME}_{key[:16]}"


def bundle_folder(bundle: str, key: str | None = None) -> Path:
    """The folder of a bundle's build for ``key`` (today's key by default)."""
    key = key or bundle_key(bundle)
    return kernel_folder() / f"{importlib.import_module(bundle).NAME}-{key[:24]}"


def _failure_file(folder: Path) -> Path:
    return folder.with_name(folder.name + ".failed")


def _sha256_file(path: Path) -> str:
    return sha256_hex(path.read_bytes())


def _notice(text: str) -> None:
    """A build or load that went wrong and was worked around: a warning record."""
    logger.warning("%s", text)


def _load(bundle: str, key: str) -> dict[str, tuple[Callable, str]] | None:
    """The entries of the built module of ``key``, or None when there is none; a damaged one
    is reported and removed."""
    folder = bundle_folder(bundle, key)
    manifest_path = folder / "manifest.json"
    if not folder.exists():
        return None
    try:
        manifest = json.loads(manifest_path.read_text())
        name = manifest["module"]
        so = folder / manifest["file"]
        if manifest.get("key") != key or manifest.get("format") != FORMAT:
            raise ValueError("its manifest is for another key")
        if _sha256_file(so) != manifest["sha256"]:
            raise ValueError(f"{so.name} does not match its manifest's SHA-256")
        loader = importlib.machinery.ExtensionFileLoader(name, str(so))
        spec = importlib.util.spec_from_file_location(name, so, loader=loader)
        assert spec is not None
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
        spec_module = importlib.import_module(bundle)
        return {mangle(*k): (getattr(module, mangle(*k)), sig)
                for k, sig in spec_module.ENTRIES.items()}
    except (OSError, ValueError, KeyError, TypeError, ImportError, AttributeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        _notice(f"the compiled kernels in {folder} are damaged ({reason}); rebuilding them")
        shutil.rmtree(folder, ignore_errors=True)
        return None


@contextlib.contextmanager
def _build_lock(bundle: str):
    folder = kernel_folder()
    folder.mkdir(parents=True, exist_ok=True)
    name = importlib.import_module(bundle).NAME
    with FileLock(folder / f"{name}.lock", what="kernel build"):
        yield


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env[ENV] = "0"  # the child builds with the JIT
    return env


def prebuild(bundle: str) -> None:
    """Start building ``bundle`` in a child process now if it is on, not built and not known to
    fail; the first call of one of its kernels waits for it. Does nothing otherwise."""
    if not enabled() or bundle in _loaded or bundle in _building:
        return
    folder = bundle_folder(bundle)
    if folder.exists() or _failure_file(folder).exists() or not pycc_available():
        return
    _announce(bundle)
    _building[bundle] = _spawn(bundle, holding_lock=False)


def _spawn(bundle: str, *, holding_lock: bool) -> subprocess.Popen:
    """The child that builds ``bundle``; it takes the build lock unless this process holds it.
    Its output goes to a temporary file (a failure is recorded by the child itself)."""
    log = tempfile.TemporaryFile()
    cmd = [sys.executable, "-m", "uascma.aot", bundle, *(["--no-lock"] if holding_lock else [])]
    proc = subprocess.Popen(cmd, env=_child_env(), stdin=subprocess.DEVNULL, stdout=log,
                            stderr=log)
    proc.log = log  # type: ignore[attr-defined]  # the build's log goes with its child
    return proc


def _announce(bundle: str) -> None:
    """The cold-start notice of a build, with the figure its bundle names (``NOTICE``, a key of
    :data:`uascma.jitcache.COMPILE_SECONDS`)."""
    from uascma import jitcache

    jitcache.announce_build(getattr(importlib.import_module(bundle), "NOTICE", ""))


def _wait(bundle: str, proc: subprocess.Popen) -> None:
    """Wait for a build child; report its failure if it recorded one (a child that was killed or
    interrupted records none: the next command builds again)."""
    proc.wait()
    proc.log.close()  # type: ignore[attr-defined]  # set by _spawn
    failed = _failure_file(bundle_folder(bundle))
    if failed.exists():
        text = failed.read_text(errors="replace")
        if text.startswith(_NO_PYCC):
            logger.debug("%s: the compiled kernels come from numba's JIT and its on-disk "
                         "cache (recorded in %s)", text.strip(), failed)
            return
        last = [ln for ln in text.strip().splitlines() if ln.strip()][-1:] or ["unknown error"]
        _notice(f"could not build the compiled kernels ({last[0][:200]}); using numba's JIT "
                f"(details: {failed})")


def bundle_entry(bundle: str, module: str, name: str) -> tuple[Callable, str] | None:
    """The compiled entry of kernel ``module.name`` of ``bundle`` and its signature: loaded
    (built first if needed) once per process; None when the bundle cannot be had or the kernel
    is not one of its entries."""
    if bundle not in _loaded:
        _loaded[bundle] = _obtain(bundle)
    entries = _loaded[bundle]
    return None if entries is None else entries.get(mangle(module, name))


def _obtain(bundle: str) -> dict[str, tuple[Callable, str]] | None:
    try:
        key = bundle_key(bundle)
    except (OSError, ImportError) as exc:  # pragma: no cover - an unreadable installation
        _notice(f"cannot key the compiled kernels ({exc}); using numba's JIT")
        return None
    proc = _building.pop(bundle, None)
    if proc is not None:
        _wait(bundle, proc)
    entries = _load(bundle, key)
    if entries is not None:
        return entries
    folder = bundle_folder(bundle, key)
    if _failure_file(folder).exists() or not pycc_available():
        return None
    try:
        with _build_lock(bundle):
            entries = _load(bundle, key)  # another process may have built it meanwhile
            if entries is not None or _failure_file(folder).exists():
                return entries
            if proc is None:
                _announce(bundle)
            _wait(bundle, _spawn(bundle, holding_lock=True))
    except (OSError, LockFileError, LockUnsupportedError) as exc:  # a read-only or full cache
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        _notice(f"cannot build the compiled kernels in {kernel_folder()} ({reason}); using "
                "numba's JIT")
        return None
    return _load(bundle, key)


def ensure(bundle: str) -> bool:
    """Load ``bundle`` now, building it first if it is on (:func:`enabled`), not built and
    ``numba.pycc`` can be imported (``uascma warm``); whether its compiled entries are loaded.
    Idempotent: a built bundle is only loaded."""
    if not enabled():
        return False
    if bundle not in _loaded:
        _loaded[bundle] = _obtain(bundle)
    return _loaded[bundle] is not None


def build(bundle: str, *, locked: bool = True) -> Path:
    """Build ``bundle``'s extension module into its folder (this process compiles: numba, the
    JIT path of every kernel, and a C compiler); returns the folder. Written in a temporary
    folder and renamed into place, so a killed build leaves nothing a reader would load."""
    key = bundle_key(bundle)
    final = bundle_folder(bundle, key)
    ctx = _build_lock(bundle) if locked else contextlib.nullcontext()
    with ctx:
        if (final / "manifest.json").exists():
            return final
        spec = importlib.import_module(bundle)
        name = _module_name(bundle, key)
        kernel_folder().mkdir(parents=True, exist_ok=True)
        remove_leftovers(kernel_folder(), spec.NAME)  # a killed build's (we hold the lock)
        with atomic_dir(final) as tmp:
            start = time.perf_counter()
            stale = _compile(spec, name, tmp)
            files = [p for p in tmp.iterdir() if p.name.startswith(name)]
            if len(files) != 1:
                raise RuntimeError(f"numba.pycc wrote {[p.name for p in tmp.iterdir()]}")
            so = files[0]
            manifest = {"format": FORMAT, "key": key, "module": name, "file": so.name,
                        "sha256": _sha256_file(so), "entries": [".".join(k) for k in
                                                               spec.ENTRIES],
                        "build_s": round(time.perf_counter() - start, 1), "warm_unused": stale}
            (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return final


def _compile(spec: ModuleType, name: str, out: Path) -> list[str]:
    """Compile ``spec``'s entries into extension module ``name`` in ``out``; returns the
    ``WARM`` kernels that the entries did not use as warmed (their signature is stale)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numba.pycc's pending deprecation
        from llvmlite import binding

        try:
            from numba.pycc import CC
        except ImportError as exc:
            raise _PyccMissing(str(exc) or type(exc).__name__) from exc

    warm = list(getattr(spec, "WARM", {}))
    helpers = [subprocess.Popen([sys.executable, "-m", "uascma.aot", spec.__name__, "--warm",
                                 ":".join(k)], env=_child_env(), stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
               for k in warm[1:]]
    if warm:
        _warm(spec, warm[0])
    for proc in helpers:  # a helper that failed only costs time: the entries compile it
        proc.wait()
    cc = CC(name)
    cc.output_dir = str(out)
    cc.target_cpu = binding.get_host_cpu_name()  # as the JIT compiles (the key has the CPU)
    for (module, fn), sig in spec.ENTRIES.items():
        cc.export(mangle(module, fn), numba_signature(sig))(_kernel(module, fn).py_func)
    cc.compile()
    return [".".join(k) for k in warm if _args(spec.WARM[k]) not in
            _kernel(*k).dispatcher().overloads]


class _PyccMissing(RuntimeError):
    """The build child could not import ``numba.pycc``."""


def _kernel(module: str, name: str) -> Kernel:
    kernel = getattr(importlib.import_module(module), name)
    if not isinstance(kernel, Kernel):
        raise TypeError(f"{module}.{name} is not a uascma kernel")
    kernel.dispatcher()  # numba knows Kernel objects from now on
    return kernel


def _args(sig: str) -> tuple:
    return tuple(numba_signature(sig).args)


def _warm(spec: ModuleType, key: tuple[str, str]) -> None:
    """Compile (or load) kernel ``key`` of ``spec.WARM`` into numba's cache."""
    _kernel(*key).dispatcher().compile(_args(spec.WARM[key]))


def _main(argv: list[str]) -> int:
    """``python -m uascma.aot BUNDLE [--no-lock | --warm MODULE:KERNEL]``: build the bundle (the
    child that :func:`prebuild` and a first call start; ``--no-lock`` when its parent holds the
    lock), or compile one of its ``WARM`` kernels into numba's cache (a build's helper)."""
    os.environ[ENV] = "0"
    if len(argv) == 3 and argv[1] == "--warm":
        spec = importlib.import_module(argv[0])
        module, kernel = argv[2].split(":")
        _warm(spec, (module, kernel))
        return 0
    if not argv or argv[1:] not in ([], ["--no-lock"]):
        print("usage: python -m uascma.aot BUNDLE [--no-lock | --warm MODULE:KERNEL]",
              file=sys.stderr)
        return 2
    try:
        build(argv[0], locked=argv[1:] != ["--no-lock"])
    except _PyccMissing as exc:  # not an error: recorded, the JIT is used (pycc_available)
        with contextlib.suppress(OSError):
            atomic_write_text(_failure_file(bundle_folder(argv[0])), f"{_NO_PYCC}: {exc}\n")
        return 1
    except Exception:  # a build error (no C compiler, say), not an interruption: recorded
        import traceback

        text = traceback.format_exc()
        with contextlib.suppress(OSError):
            atomic_write_text(_failure_file(bundle_folder(argv[0])), text)
        print(text, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    from uascma.aot import _main as _real_main

    sys.exit(_real_main(sys.argv[1:]))
