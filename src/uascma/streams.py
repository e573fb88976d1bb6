"""Named random streams, and the one SplitMix64 of the package.

Every consumer of randomness takes its own stream **by name**, from a master seed and a name
path: ``stream(seed, "flight", "wind")`` is the turbulence and gusts of the flight of ``seed``,
``named(master_seed, "campaign", "run", 17).child("wind")`` the steady wind of campaign run 17.
A stream depends on its seed and its own name path only, never on which other streams exist or
in which order they were taken: adding a consumer (a new name) leaves every other consumer's
draws as they were. (Streams taken by position, children spawned in order or seeds derived by
arithmetic, move whenever a consumer is added before another.)

Construction (:meth:`Stream.seed_sequence`): each component of the name path, a string or a
non-negative integer, is encoded with its type (``b"s" + UTF-8`` or ``b"i" + decimal digits``,
so that ``"17"`` and ``17`` differ) and hashed with BLAKE2b (8-byte digest, personalisation
:data:`PERSON`); the 64-bit digest, little-endian, gives two 32-bit words, low word first. The
stream's ``numpy.random.SeedSequence`` has the master seed as its entropy and the words of
every component, in path order, as its spawn key. The generator is
``numpy.random.Generator(numpy.random.PCG64(seed_sequence))``, named explicitly rather than
``default_rng``'s choice of the day. Why it is stable across versions and platforms:

- BLAKE2b (:func:`uascma.persist.blake2b_word`) is a fixed, specified function of the bytes,
  unlike Python's salted ``hash()``; the encoding is fixed here;
- numpy guarantees that ``SeedSequence`` and ``PCG64`` produce the same bits for the same input
  on every platform and in every version (its policy on reproducible streams, NEP 19); the
  *distribution* methods of ``Generator`` (``normal``, ``integers``, ...) carry no such promise
  across numpy versions, which is why ``uascma numerics`` records numpy's version in its
  fingerprint;
- each component adds exactly two spawn-key words, so two different paths never assemble the
  same spawn key (barring a 64-bit hash collision).

A kernel that needs a 64-bit seed instead of a generator (POMCP's search, the
transition-matrix simulator's counter-based uniforms) takes :meth:`Stream.word`: the first
64-bit word of the stream's ``SeedSequence.generate_state``.

SplitMix64 (Steele, Lea and Flood 2014; Vigna's reference ``splitmix64.c``) is defined once,
here: :func:`splitmix64_mix` (the output function of a state), :func:`splitmix64_next` (advance
a one-element ``uint64`` state and return the next output) and :func:`unit_double` (the top 53
bits as a float in [0, 1)). They are plain Python over NumPy ``uint64`` values and arrays,
which numba compiles as they are; :func:`compiled` returns their compiled copies for compiled
kernels to call (a compiled function can only call compiled functions; numba is imported then,
not when this module is).

:data:`REVISION` names this derivation; a campaign store records it and a resume under another
refuses (``uascma.campaign.runner``): draws of two derivations never mix in one table.
"""

from __future__ import annotations

import types
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from uascma.errors import UascmaError
from uascma.persist import blake2b_word

#: The derivation of the streams, as a campaign store records it: a store recording another
#: (or none: one written before streams were named) is not resumed.
REVISION = "named-streams-1"

#: BLAKE2b personalisation of a name component's hash (at most 16 bytes).
PERSON = b"uascma.streams"

_MASK32 = 0xFFFFFFFF

Name = str | int


def _component_words(name: Name) -> tuple[int, int]:
    if isinstance(name, bool) or not isinstance(name, (str, int, np.integer)):
        raise TypeError(f"a stream name is a string or a non-negative integer, not {name!r}")
    if isinstance(name, str):
        data = b"s" + name.encode("utf-8")
    else:
        if int(name) < 0:
            raise UascmaError(f"a stream name is a string or a non-negative integer, not "
                              f"{int(name)}")
        data = b"i" + str(int(name)).encode("ascii")
    word = blake2b_word(data, person=PERSON)
    return word & _MASK32, word >> 32


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"a master seed is a non-negative integer, not {seed!r}")
    if int(seed) < 0:
        raise UascmaError(f"a seed must be a non-negative integer, not {int(seed)}")
    return int(seed)


@dataclass(frozen=True)
class Stream:
    """The stream of a master seed and a name path (see the module docstring).

    ``Stream(seed)`` is the root; :meth:`child` extends the path: ``Stream(7).child("a", 3)``
    is the same stream as ``named(7, "a", 3)``.
    """

    seed: int
    path: tuple[Name, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "seed", _check_seed(self.seed))
        for n in self.path:
            _component_words(n)  # a bad name fails here, not at the first draw
        object.__setattr__(self, "path", tuple(
            n if isinstance(n, str) else int(n) for n in self.path))

    def child(self, *names: Name) -> Stream:
        """The stream at this path extended by ``names``."""
        return Stream(self.seed, (*self.path, *names))

    def seed_sequence(self) -> np.random.SeedSequence:
        """The stream's ``SeedSequence``: entropy the master seed, spawn key the path's words."""
        key = tuple(w for n in self.path for w in _component_words(n))
        return np.random.SeedSequence(self.seed, spawn_key=key)

    def generator(self) -> np.random.Generator:
        """A fresh generator of the stream (PCG64 on :meth:`seed_sequence`)."""
        return np.random.Generator(np.random.PCG64(self.seed_sequence()))

    def word(self) -> int:
        """A 64-bit seed of the stream, for kernels seeded by one word (0 .. 2**64 - 1)."""
        return int(self.seed_sequence().generate_state(1, dtype=np.uint64)[0])

    def integer(self, bits: int = 31) -> int:
        """A ``bits``-bit non-negative integer of the stream (the top bits of :meth:`word`): a
        seed for code that takes a small integer seed (SciPy, SALib)."""
        if not 1 <= bits <= 64:
            raise ValueError(f"bits must be in 1..64, not {bits}")
        return self.word() >> (64 - bits)

    def __str__(self) -> str:
        return "/".join([str(self.seed), *(str(n) for n in self.path)])


def named(seed: int, *names: Name) -> Stream:
    """The :class:`Stream` of ``seed`` at the name path ``names``."""
    return Stream(seed, names)


def stream(seed: int, *names: Name) -> np.random.Generator:
    """The generator of ``seed``'s stream at the name path ``names``."""
    return named(seed, *names).generator()


def stream_word(seed: int, *names: Name) -> int:
    """The 64-bit seed of ``seed``'s stream at the name path ``names`` (:meth:`Stream.word`)."""
    return named(seed, *names).word()


# -- SplitMix64 --------------------------------------------------------------------------------

#: SplitMix64's increment (the golden ratio as a 64-bit odd integer) and output multipliers
GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


def splitmix64_mix(z):
    """SplitMix64's output function of the state ``z`` (``uint64``, scalar or array; wraps
    modulo 2**64: call under ``np.errstate(over="ignore")`` with NumPy scalars)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def splitmix64_next(state):
    """Advance the one-element ``uint64`` array ``state`` by :data:`GAMMA` and return the next
    output (Vigna's ``next()``)."""
    state[0] += GAMMA
    return splitmix64_mix(state[0])


def unit_double(z):
    """The top 53 bits of the ``uint64`` ``z`` as a float in [0, 1)."""
    return float(z >> _S11) * _TO_UNIT


_SPLITMIX = ("splitmix64_mix", "splitmix64_next", "unit_double")


@cache
def compiled() -> dict:
    """``{name: compiled function}`` of the three SplitMix64 functions, for compiled kernels
    (each compiled copy calls the others' compiled copies; numba compiles each at its first
    call and caches it on disk)."""
    return compiled_copies(globals(), _SPLITMIX)


def compiled_copies(module: dict[str, Any], names: tuple[str, ...],
                    callees: dict[str, Any] | None = None) -> dict[str, Any]:
    """``{name: compiled function}`` of the plain-Python functions ``names`` of a module (its
    ``globals()``), each a copy compiled by numba (``njit(cache=True, nogil=True)``, at its
    first call) whose calls of the others, and of ``callees`` (compiled functions by name),
    go to the compiled copies; the module's own functions stay plain Python."""
    import numba

    namespace = dict(module)
    namespace.update(callees or {})
    for name in names:
        f = module[name]
        copy = types.FunctionType(f.__code__, namespace, name, f.__defaults__, f.__closure__)
        copy.__qualname__ = f.__qualname__
        copy.__module__ = f.__module__
        namespace[name] = numba.njit(cache=True, nogil=True)(copy)
    return {name: namespace[name] for name in names}


def splitmix64_outputs(seed: int, n: int) -> np.ndarray:
    """The first ``n`` outputs of SplitMix64 seeded with ``seed`` (``uint64``), as Vigna's
    reference code gives them."""
    state = np.array([int(seed) & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64)
    out = np.empty(n, dtype=np.uint64)
    with np.errstate(over="ignore"):
        for i in range(n):
            out[i] = splitmix64_next(state)
    return out


__all__ = [
    "GAMMA",
    "PERSON",
    "REVISION",
    "Stream",
    "compiled",
    "named",
    "splitmix64_mix",
    "splitmix64_next",
    "splitmix64_outputs",
    "stream",
    "stream_word",
    "unit_double",
]
