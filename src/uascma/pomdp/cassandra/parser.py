"""The parser of the ``.pomdp`` reader: statements (:mod:`uascma.pomdp.cassandra.lexer`) into
a :class:`~uascma.pomdp.tabular.TabularPOMDP`: the preamble, the start belief, the ``T`` and
``O`` tables (:mod:`uascma.pomdp.cassandra.rows`) and the rewards reduced to ``R(s, a)``. The
grammar and the semantics are in :mod:`uascma.pomdp.cassandra`.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence

import numpy as np
from scipy import sparse

from uascma.errors import ModelFileError
from uascma.io import read_maybe_gzip
from uascma.pomdp.cassandra.lexer import (
    INT_RE,
    NAME_RE,
    NUMBER_RE,
    NUMBERS_RE,
    PREAMBLE,
    RESERVED,
    Statement,
    statements,
    token_line,
)
from uascma.pomdp.cassandra.rows import ROUNDING_TOLERANCE, RowTable, beyond_rounding
from uascma.pomdp.tabular import PROBABILITY_TOLERANCE, TabularPOMDP
from uascma.validate import memory_budget_bytes

#: Largest number of states, actions or observations a file may declare (guards memory).
MAX_ELEMENTS = 1_000_000


class ModelFileWarning(UserWarning):
    """A model file was read with a repair: a start belief off by rounding was renormalised."""



class _Parser:
    """State of one parse: the preamble, the tables of entries, the start belief."""

    def __init__(self, source: str):
        self.source = source
        self.discount: float | None = None
        self.values: str | None = None
        self.names: dict[str, tuple[str, ...]] = {}
        self.index: dict[str, dict[str, int]] = {}
        self.seen: dict[str, int] = {}
        self.start: np.ndarray | None = None
        self.start_line = 0
        self.phase = 0  # 0: preamble, 1: after start:, 2: in T/O/R entries
        self.trans: RowTable | None = None
        self.obs: RowTable | None = None
        # reward rows: per action, state -> constant; and state -> later finer commands
        self.r_base: list[dict[int, float]] = []
        self.r_fine: list[dict[int, list[tuple[int, int, float | np.ndarray, int]]]] = []
        self.eof_line = 0

    # ---- errors and tokens -----------------------------------------------------------------

    def error(self, message: str, line: int) -> ModelFileError:
        return ModelFileError(message, path=self.source, line=line)

    def number(self, stmt: Statement, k: int, what: str) -> float:
        toks = stmt[2]
        if k >= len(toks):
            raise self.error(f"{self._head(stmt)}: expected {what}, found end of entry",
                             token_line(stmt, k))
        tok = toks[k]
        if not NUMBER_RE.match(tok):
            raise self.error(f"{self._head(stmt)}: expected {what}, found {tok!r}",
                             token_line(stmt, k))
        value = float(tok)
        if not math.isfinite(value):
            raise self.error(f"{self._head(stmt)}: number {tok!r} is out of range",
                             token_line(stmt, k))
        return value

    def numbers(self, stmt: Statement, k0: int, count: int, what: str,
                probabilities: bool) -> np.ndarray:
        toks = stmt[2]
        found = len(toks) - k0
        if found != count:
            raise self.error(
                f"{self._head(stmt)}: expected {count} {what}, found {found} tokens",
                stmt[1] if found < count else token_line(stmt, k0 + count))
        words = toks[k0:]
        if not NUMBERS_RE.match(" ".join(words)):
            for k, tok in enumerate(words):
                if not NUMBER_RE.match(tok):
                    raise self.error(f"{self._head(stmt)}: expected a number, found {tok!r}",
                                     token_line(stmt, k0 + k))
        values = np.array(words, dtype=float)
        if not np.all(np.isfinite(values)):
            k = int(np.flatnonzero(~np.isfinite(values))[0])
            raise self.error(f"{self._head(stmt)}: number {words[k]!r} is out of range",
                             token_line(stmt, k0 + k))
        if probabilities:
            bad = np.flatnonzero((values < 0.0) | (values > 1.0))
            if len(bad):
                k = int(bad[0])
                raise self.error(
                    f"{self._head(stmt)}: probability {words[k]} is outside [0, 1]",
                    token_line(stmt, k0 + k))
        return values

    def probability(self, stmt: Statement, k: int) -> float:
        p = self.number(stmt, k, "a probability")
        if not 0.0 <= p <= 1.0:
            raise self.error(f"{self._head(stmt)}: probability {stmt[2][k]} is outside [0, 1]",
                             token_line(stmt, k))
        if len(stmt[2]) > k + 1:
            raise self.error(
                f"{self._head(stmt)}: expected one probability, found extra token "
                f"{stmt[2][k + 1]!r}", token_line(stmt, k + 1))
        return p

    @staticmethod
    def _head(stmt: Statement) -> str:
        return stmt[0]

    def element(self, stmt: Statement, k: int, kind: str, wildcard: bool = True) -> int:
        """Index of the ``kind`` named by token ``k`` (-1 for ``*``)."""
        tok = stmt[2][k]
        idx = self.index[kind].get(tok)
        if idx is not None and (idx >= 0 or wildcard):
            return idx
        singular = kind[:-1]
        line = token_line(stmt, k)
        if tok == "*":
            raise self.error(f"{self._head(stmt)}: '*' is not allowed here", line)
        if INT_RE.match(tok) and int(tok) < len(self.names[kind]):
            return int(tok)  # an index with leading zeros
        if INT_RE.match(tok):
            raise self.error(
                f"{self._head(stmt)}: {singular} index {tok} is out of range "
                f"(there are {len(self.names[kind])} {kind})", line)
        if NAME_RE.match(tok) and tok not in RESERVED:
            raise self.error(f"{self._head(stmt)}: unknown {singular} name {tok!r}", line)
        raise self.error(
            f"{self._head(stmt)}: expected {'an' if singular[0] in 'ao' else 'a'} {singular} "
            f"(name, index{' or *' if wildcard else ''}), found {tok!r}", line)

    def fields(self, stmt: Statement, max_fields: int) -> tuple[list[int], int]:
        """Token positions of the ``:``-separated fields after the keyword, and where values start.

        ``T: a : s : s' p`` gives field positions ``[1, 3, 5]`` and values at 6.
        """
        toks = stmt[2]
        if not toks or toks[0] != ":":
            found = repr(toks[0]) if toks else "end of entry"
            raise self.error(f"expected ':' after {stmt[0]}, found {found}", stmt[1])
        positions = []
        k = 1
        while True:
            if k >= len(toks) or toks[k] == ":":
                found = "end of entry" if k >= len(toks) else "':'"
                raise self.error(f"{self._head(stmt)}: expected an action, state or "
                                 f"observation, found {found}", token_line(stmt, k))
            positions.append(k)
            k += 1
            if k < len(toks) and toks[k] == ":":
                if len(positions) == max_fields:
                    raise self.error(f"{self._head(stmt)}: too many ':'-separated fields "
                                     f"(at most {max_fields})", token_line(stmt, k))
                k += 1
                continue
            return positions, k

    # ---- statements ------------------------------------------------------------------------

    def handle(self, stmt: Statement) -> None:
        keyword, line, toks, _ = stmt
        if keyword in ("T", "O", "R"):
            if self.phase < 2:
                self.begin_entries(stmt)
            if keyword != "R" and len(toks) == 7 and toks[0] == toks[2] == toks[4] == ":":
                # fast path for the single entries that make up large files; anything
                # unusual falls through to the general path, which reports errors
                table = self.trans if keyword == "T" else self.obs
                assert table is not None
                col_index = self.index["states" if keyword == "T" else "observations"]
                a = self.index["actions"].get(toks[1])
                r = self.index["states"].get(toks[3])
                c = col_index.get(toks[5])
                tok = toks[6]
                if a is not None and r is not None and c is not None and NUMBER_RE.match(tok):
                    p = float(tok)
                    if 0.0 <= p <= 1.0:
                        table.set_entry(a, r, c, p, line)
                        return
            if keyword == "T":
                self.transition(stmt)
            elif keyword == "O":
                self.observation(stmt)
            else:
                self.reward(stmt)
        elif keyword == "start":
            self.start_belief(stmt)
        else:
            self.preamble(stmt)

    def preamble(self, stmt: Statement) -> None:
        keyword, line, toks, _ = stmt
        if self.phase > 0:
            where = "start:" if self.phase == 1 else "T:/O:/R: entries"
            raise self.error(f"{keyword}: must come in the preamble, before {where}", line)
        if keyword in self.seen:
            raise self.error(f"{keyword}: is given twice (first at line {self.seen[keyword]})",
                             line)
        self.seen[keyword] = line
        if not toks or toks[0] != ":":
            found = repr(toks[0]) if toks else "end of entry"
            raise self.error(f"expected ':' after {keyword}, found {found}", line)
        if keyword == "discount":
            value = self.number(stmt, 1, "the discount factor")
            if len(toks) > 2:
                raise self.error(f"discount: expected one number, found extra token "
                                 f"{toks[2]!r}", token_line(stmt, 2))
            if not 0.0 <= value < 1.0:
                raise self.error(f"discount: {toks[1]} is not in [0, 1) (an undiscounted "
                                 f"model cannot be solved for an infinite horizon)", line)
            self.discount = value
        elif keyword == "values":
            if len(toks) != 2 or toks[1] not in ("reward", "cost"):
                found = " ".join(toks[1:]) or "nothing"
                raise self.error(f"values: expected 'reward' or 'cost', found {found!r}", line)
            self.values = toks[1]
        else:
            self.declare(stmt)

    def declare(self, stmt: Statement) -> None:
        kind, line, toks, _ = stmt
        words = toks[1:]
        if not words:
            raise self.error(f"{kind}: expected a count or a list of names, found nothing",
                             line)
        if len(words) == 1 and INT_RE.match(words[0]):
            count = int(words[0])
            if count < 1:
                raise self.error(f"{kind}: there must be at least one", line)
            if count > MAX_ELEMENTS:
                raise self.error(f"{kind}: {count} is more than the supported "
                                 f"{MAX_ELEMENTS}", line)
            names = tuple(str(i) for i in range(count))
        else:
            for k, word in enumerate(words, start=1):
                if not NAME_RE.match(word) or word in RESERVED:
                    why = "is a reserved word" if word in RESERVED else (
                        "is not a name (a name starts with a letter and holds letters, "
                        "digits, '_' and '-')")
                    raise self.error(f"{kind}: {word!r} {why}", token_line(stmt, k))
            names = tuple(words)
            if len(set(names)) != len(names):
                seen: set[str] = set()
                for k, word in enumerate(words, start=1):
                    if word in seen:
                        raise self.error(f"{kind}: name {word!r} is listed twice",
                                         token_line(stmt, k))
                    seen.add(word)
        index = {name: i for i, name in enumerate(names)}
        index.update({str(i): i for i in range(len(names))})
        index["*"] = -1
        self.names[kind] = names
        self.index[kind] = index

    def require(self, kinds: Sequence[str], stmt: Statement) -> None:
        for kind in kinds:
            if kind not in self.names:
                raise self.error(f"{stmt[0]}: comes before the {kind}: declaration "
                                 f"(missing header)", stmt[1])

    def start_belief(self, stmt: Statement) -> None:
        _, line, toks, _ = stmt
        if self.phase > 0:
            where = "is given twice" if self.phase == 1 else "must come before T:/O:/R: entries"
            raise self.error(f"start: {where}", line)
        self.require(("states",), stmt)
        self.phase = 1
        self.start_line = line
        n_s = len(self.names["states"])
        mode = None
        k = 0
        if toks and toks[0] in ("include", "exclude"):
            mode, k = toks[0], 1
        if k >= len(toks) or toks[k] != ":":
            found = repr(toks[k]) if k < len(toks) else "end of entry"
            raise self.error(f"expected ':' after start{' ' + mode if mode else ''}, "
                             f"found {found}", line)
        k += 1
        words = toks[k:]
        head = f"start {mode}:" if mode else "start:"
        if not words:
            raise self.error(f"{head} expected a start belief, found nothing", line)
        if mode is not None:
            chosen = np.zeros(n_s, dtype=bool)
            for j in range(k, len(toks)):
                chosen[self.element(stmt, j, "states", wildcard=False)] = True
            if mode == "exclude":
                chosen = ~chosen
            if not chosen.any():
                raise self.error(f"{head} leaves no state to start in", line)
            self.start = chosen / chosen.sum()
            return
        if len(words) == 1 and words[0] == "uniform":
            self.start = np.full(n_s, 1.0 / n_s)
            return
        single_state = len(words) == 1 and (
            not NUMBER_RE.match(words[0]) or (n_s > 1 and INT_RE.match(words[0])))
        if len(words) == 1 and n_s > 1 and not single_state:
            raise self.error(f"start: expected {n_s} probabilities, 'uniform' or a "
                             f"state, found the single number {words[0]}", line)
        if single_state:
            state = self.element(stmt, k, "states", wildcard=False)
            self.start = np.zeros(n_s)
            self.start[state] = 1.0
            return
        belief = self.numbers(stmt, k, n_s, "start probabilities (one per state)", True)
        total = float(belief.sum())
        deviation = abs(total - 1.0)
        if deviation > PROBABILITY_TOLERANCE:
            if beyond_rounding(deviation):
                raise self.error(f"start: probabilities sum to {total:.10g}, not 1 (rounding "
                                 f"up to {ROUNDING_TOLERANCE:g} is tolerated)", line)
            warnings.warn(
                f"{self.source}:{line}: start belief sums to {total:.10g}; renormalised",
                ModelFileWarning, stacklevel=4)
            belief = belief / total
        self.start = belief

    def begin_entries(self, stmt: Statement) -> None:
        self.require(("states", "actions", "observations"), stmt)
        for keyword in ("discount", "values"):
            if keyword not in self.seen:
                raise self.error(f"{stmt[0]}: comes before a {keyword}: line (missing header; "
                                 f"it must be in the preamble)", stmt[1])
        self.phase = 2
        n_s = len(self.names["states"])
        n_a = len(self.names["actions"])
        n_o = len(self.names["observations"])
        self.trans = RowTable(n_a, n_s, n_s)
        self.obs = RowTable(n_a, n_s, n_o)
        self.r_base = [{} for _ in range(n_a)]
        self.r_fine = [{} for _ in range(n_a)]

    def transition(self, stmt: Statement) -> None:
        assert self.trans is not None
        self._probabilities(stmt, self.trans, "states", "next states", ("uniform", "identity"))

    def observation(self, stmt: Statement) -> None:
        assert self.obs is not None
        self._probabilities(stmt, self.obs, "observations", "observations", ("uniform",))

    def _probabilities(self, stmt: Statement, table: RowTable, columns: str, row_over: str,
                       keywords: Sequence[str]) -> None:
        """A ``T:`` or ``O:`` statement into ``table`` (per action, rows of states, columns of
        ``columns``): one entry, one row (over ``row_over``) or a whole matrix, given as numbers
        or by one of the matrix ``keywords``."""
        pos, k = self.fields(stmt, 3)
        line = stmt[1]
        a = self.element(stmt, pos[0], "actions")
        n_r, n_c = table.n_rows, table.n_cols
        if len(pos) == 3:
            r = self.element(stmt, pos[1], "states")
            c = self.element(stmt, pos[2], columns)
            table.set_entry(a, r, c, self.probability(stmt, k), line)
        elif len(pos) == 2:
            r = self.element(stmt, pos[1], "states")
            if self._keyword_value(stmt, k, ("uniform",)):
                table.set_row(a, r, 1.0 / n_c, line)
            else:
                row = self.numbers(stmt, k, n_c, f"probabilities (a row over {row_over})", True)
                table.set_row(a, r, row, line)
        else:
            word = self._keyword_value(stmt, k, keywords)
            if word == "uniform":
                table.set_matrix(a, 1.0 / n_c, line)
            elif word == "identity":
                table.set_matrix(a, "identity", line)
            else:
                values = self.numbers(stmt, k, n_r * n_c,
                                      f"probabilities (a {n_r}x{n_c} matrix)", True)
                table.set_matrix(a, values.reshape(n_r, n_c), line)

    def _keyword_value(self, stmt: Statement, k: int, allowed: Sequence[str]) -> str | None:
        """The matrix keyword at token ``k`` when the entry's value is one, else None."""
        toks = stmt[2]
        if k < len(toks) and toks[k] in RESERVED:
            if toks[k] not in allowed:
                raise self.error(f"{self._head(stmt)}: {toks[k]!r} is not allowed here "
                                 f"(expected numbers{' or ' if allowed else ''}"
                                 f"{' or '.join(repr(w) for w in allowed)})",
                                 token_line(stmt, k))
            if len(toks) > k + 1:
                raise self.error(f"{self._head(stmt)}: unexpected token {toks[k + 1]!r} "
                                 f"after {toks[k]!r}", token_line(stmt, k + 1))
            return toks[k]
        return None

    def reward(self, stmt: Statement) -> None:
        pos, k = self.fields(stmt, 4)
        if len(pos) < 2:
            raise self.error("R: expected 'R: action : state ...' (at least an action and a "
                             "start state)", stmt[1])
        a = self.element(stmt, pos[0], "actions")
        s = self.element(stmt, pos[1], "states")
        n_s = len(self.names["states"])
        n_o = len(self.names["observations"])
        if len(pos) == 4:
            sp = self.element(stmt, pos[2], "states")
            o = self.element(stmt, pos[3], "observations")
            value: float | np.ndarray = self.number(stmt, k, "a reward")
            if len(stmt[2]) > k + 1:
                raise self.error(f"R: expected one reward, found extra token "
                                 f"{stmt[2][k + 1]!r}", token_line(stmt, k + 1))
            form = 0
        elif len(pos) == 3:
            sp = self.element(stmt, pos[2], "states")
            o = -1
            value = self.numbers(stmt, k, n_o, "rewards (a row over observations)", False)
            form = 1
        else:
            sp, o = -1, -1
            value = self.numbers(stmt, k, n_s * n_o, f"rewards (a {n_s}x{n_o} matrix)", False)
            form = 2
        whole_row = sp < 0 and o < 0
        actions = range(len(self.r_base)) if a < 0 else (a,)
        states = range(n_s) if s < 0 else (s,)
        for ai in actions:
            base, fine = self.r_base[ai], self.r_fine[ai]
            if whole_row and form == 0:
                assert isinstance(value, float)  # form 0: one number
                for si in states:
                    base[si] = value
                    fine.pop(si, None)
            elif whole_row:
                command = (sp, o, value, form)
                for si in states:
                    base[si] = 0.0
                    fine[si] = [command]
            else:
                command = (sp, o, value, form)
                for si in states:
                    cmds = fine.get(si)
                    if cmds is None:
                        fine[si] = [command]
                    else:
                        cmds.append(command)

    # ---- assembly --------------------------------------------------------------------------

    def finish(self) -> TabularPOMDP:
        for keyword in PREAMBLE:
            if keyword not in self.seen:
                raise self.error(f"missing header: no {keyword}: line", self.eof_line)
        if self.trans is None or self.obs is None:
            raise self.error("no T:, O: or R: entries (end of file reached)", self.eof_line)
        states = self.names["states"]
        actions = self.names["actions"]
        observations = self.names["observations"]
        transitions = self.trans.build("T", actions, states, self.source, self.eof_line)
        obs = self.obs.build("O", actions, states, self.source, self.eof_line)
        rewards = self.expected_rewards(transitions, obs)
        if self.values == "cost":
            rewards = -rewards + 0.0  # + 0.0 turns -0.0 into 0.0
        if not np.all(np.isfinite(rewards)):
            raise self.error("expected rewards overflow (a reward is too large)",
                             self.eof_line)
        start = self.start if self.start is not None else np.full(len(states),
                                                                  1.0 / len(states))
        assert self.discount is not None
        return TabularPOMDP(
            transitions=transitions,
            observations=obs,
            rewards=rewards,
            initial_belief=start,
            discount=self.discount,
            states=states,
            actions=actions,
            observation_names=observations,
        )

    def expected_rewards(self, transitions: Sequence[sparse.csr_array],
                         obs: Sequence[sparse.csr_array]) -> np.ndarray:
        """``R(s, a)`` from the reward entries: expected over ``s'`` and ``o``, shape (S, A)."""
        n_s = len(self.names["states"])
        n_o = len(self.names["observations"])
        rewards = np.zeros((n_s, len(self.r_base)))
        for a, (base, fine) in enumerate(zip(self.r_base, self.r_fine, strict=True)):
            if base:
                rows = np.fromiter(base.keys(), dtype=np.int64, count=len(base))
                rewards[rows, a] = np.fromiter(base.values(), dtype=float, count=len(base))
            if not fine:
                continue
            t, o_mat = transitions[a], obs[a]
            for s, commands in fine.items():
                lo, hi = t.indptr[s], t.indptr[s + 1]
                next_states = t.indices[lo:hi]
                t_probs = t.data[lo:hi]
                starts = o_mat.indptr[next_states]
                counts = o_mat.indptr[next_states + 1] - starts
                total = int(counts.sum())
                offsets = np.repeat(starts - (np.cumsum(counts) - counts), counts)
                flat = np.arange(total) + offsets
                sp_arr = np.repeat(next_states, counts)
                o_arr = o_mat.indices[flat]
                weights = np.repeat(t_probs, counts) * o_mat.data[flat]
                vals = np.full(total, base.get(s, 0.0))
                for sp, o, value, form in commands:
                    if form == 2:
                        vals = np.asarray(value).reshape(n_s, n_o)[sp_arr, o_arr]
                        continue
                    mask = np.ones(total, dtype=bool)
                    if sp >= 0:
                        mask &= sp_arr == sp
                    if o >= 0:
                        mask &= o_arr == o
                    vals[mask] = value if form == 0 else np.asarray(value)[o_arr[mask]]
                if total and np.all(vals == vals[0]):
                    rewards[s, a] = vals[0]  # one value over the support: exact, not summed
                else:
                    rewards[s, a] = float(np.dot(weights, vals))
        return rewards


def parse_pomdp(text: str, *, source: str = "<string>") -> TabularPOMDP:
    """Parse the text of a Cassandra ``.pomdp`` file into a :class:`TabularPOMDP`.

    Args:
        text: the file's contents.
        source: the name used in error messages (a path, or ``"<string>"``).

    Returns:
        The model, with sparse ``T[a]`` (S, S), ``O[a]`` (S, O), expected rewards (S, A).

    Raises:
        ModelFileError: the text is malformed; the message names the line and what was expected.
    """
    parser = _Parser(source)
    for stmt in statements(text, source):
        parser.handle(stmt)
    # the last line of the file, for errors found only once everything has been read
    parser.eof_line = max(1, text.count("\n") + (not text.endswith("\n")))
    return parser.finish()


def read_pomdp(path: str | os.PathLike[str]) -> TabularPOMDP:
    """Read a ``.pomdp`` file (gzip-compressed files are unpacked in memory).

    Args:
        path: the file; gzip is recognised by its magic bytes, whatever the name.

    Returns:
        The model, as :func:`parse_pomdp` returns it.

    Raises:
        ModelFileError: the file cannot be read or is malformed.
    """

    source = str(path)
    # a parse takes many times the text's size: a file above 1/20 of the memory budget is
    # refused before reading, a gzip file once 1/20 of the budget has been decompressed (a
    # chunk at a time: a gzip bomb is never unpacked whole), and a folder, FIFO or device
    # (/dev/zero) is not read at all
    data = read_maybe_gzip(path, max_bytes=memory_budget_bytes() // 20, what=".pomdp",
                           error=ModelFileError, limit_note=" (1/20 of the memory budget, "
                           "UASCMA_MEMORY_BUDGET)")
    # latin-1 never fails; a non-ASCII byte outside a comment is then refused as a bad token
    return parse_pomdp(data.decode("latin-1"), source=source)


__all__ = ["MAX_ELEMENTS", "ModelFileWarning", "parse_pomdp", "read_pomdp"]
