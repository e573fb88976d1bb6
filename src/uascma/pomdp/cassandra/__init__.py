"""Read and write POMDPs in Cassandra's ``.pomdp`` text format (pomdp-solve, APPL, POMDPs.jl).

The reader understands the whole grammar of pomdp.org's file specification:

- Preamble, in any order, before everything else: ``discount: %f`` (required, in ``[0, 1)``),
  ``values: reward|cost`` (required too: guessing it would risk a silent change of sign),
  ``states:``/``actions:``/``observations:`` as a count or a list of names (a name starts with a
  letter and holds letters, digits, ``_`` and ``-``; keywords such as ``T`` or ``uniform`` are
  reserved). Counted elements are named ``"0"``, ``"1"``, ...
- Optional start belief, after the preamble: ``start:`` followed by ``|S|`` probabilities,
  ``uniform`` or one state (name or index); ``start include: s ...`` (uniform over the listed
  states) and ``start exclude: s ...`` (uniform over the others). Without one, ``b0`` is uniform.
- ``T:``, ``O:``, ``R:`` entries, each as a single entry, a row or a matrix::

      T: a : s : s' p        T: a : s  <|S| probs | uniform>   T: a <|S|x|S| | uniform | identity>
      O: a : s' : o p        O: a : s' <|O| probs | uniform>   O: a <|S|x|O| | uniform>
      R: a : s : s' : o v    R: a : s : s' <|O| numbers>       R: a : s <|S|x|O| numbers>

  with ``*`` for "every" anywhere an action, state or observation goes, names or indices, and
  later entries overriding earlier ones element by element. ``#`` starts a comment; entries may
  span lines; numbers are in any decimal or exponent syntax.

Semantics of the returned :class:`~uascma.pomdp.tabular.TabularPOMDP`:

- Rewards ``R(s, a, s', o)`` are reduced to the expected reward
  ``R(s, a) = sum_{s'} T(s'|s, a) sum_o O(o|s', a) R(s, a, s', o)`` (as APPL SARSOP does). When
  ``R(s, a, s', o)`` takes one value over the whole support of ``(s, a)`` that value is returned
  exactly, not as a rounded weighted sum; rewards at ``(s', o)`` that cannot occur do not
  matter. ``values: cost`` negates the rewards so that the
  returned model always maximises reward.
- Rounding: a ``T`` or ``O`` row, or the start belief, whose sum is within
  :data:`PROBABILITY_TOLERANCE` (1e-9) of 1 is kept exactly as written. One within
  :data:`ROUNDING_TOLERANCE` (1e-4; files are written with 4 to 6 digits, e.g. ``0.333333``
  three times) is divided by its sum: silently for ``T`` and ``O`` rows (1d, aloha.10, machine
  and TagAvoid need it; their rows are off by up to 5e-6), with a :class:`ModelFileWarning` for
  the start belief (4x4.95's sums to 1.000005). A larger deviation is a
  :class:`~uascma.errors.ModelFileError` naming the row and the line that last set it. Single
  probabilities must lie in ``[0, 1]``.
- Every ``T`` and ``O`` row must be set by some entry; a row never set is an error.

Malformed input of any kind raises :class:`~uascma.errors.ModelFileError` with the file, the line
and what was expected.

The reader runs in phases, one module each: :mod:`~uascma.pomdp.cassandra.lexer` (the text into
statements), :mod:`~uascma.pomdp.cassandra.parser` (statements into a model, with the ``T`` and
``O`` tables of :mod:`~uascma.pomdp.cassandra.rows`); :mod:`~uascma.pomdp.cassandra.writer`
writes. Import from this package: its names are the public ones.

The writer emits single entries (rows when they are dense), floats with ``repr`` precision (with
a decimal point, as the specification asks), and only ``R(s, a)``, so that ``parse(format(m))``
returns the same arrays, names, start belief and discount. The action mask ``available`` has no
place in the format and is not written, nor are declared ``terminal`` states (a comment in the
file says so); the reader returns all actions available and no declared terminal states.
"""

from uascma.pomdp.cassandra.parser import MAX_ELEMENTS, ModelFileWarning, parse_pomdp, read_pomdp
from uascma.pomdp.cassandra.rows import ROUNDING_TOLERANCE
from uascma.pomdp.cassandra.writer import format_pomdp, write_pomdp

__all__ = [
    "MAX_ELEMENTS",
    "ROUNDING_TOLERANCE",
    "ModelFileWarning",
    "format_pomdp",
    "parse_pomdp",
    "read_pomdp",
    "write_pomdp",
]
