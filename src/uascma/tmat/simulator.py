"""The transition-matrix simulator: the solved model's own dynamics as the simulator.

``N`` runs are advanced together as arrays (no Python loop over runs). At each decision ``t``:
the policy picks ``a`` for every run still flying; the run earns ``R(s, a)``; the next state is
drawn from ``T[a][s, :]``, the observation from ``O[a][s', :]`` (the POMDP's observation model
with accuracy ``P_o``); the beliefs are updated in one batch, conditioned on the run still
flying (see :mod:`uascma.pomdp.updater`: the CMA knows its flight has not ended, and the
condition keeps the belief off the end states). A run ends when it reaches C, T or
FL (it then also earns that state's reward once) or after ``steps`` decisions.

Definitions used for every run record (and, later, by the high-fidelity simulator):

- **original flight plan completed**: the run reached C on the nominal plan, i.e. from a state
  with FS = N under NoOp (the flight was never diverted to an emergency landing);
- **landed at an emergency site**: the run reached C on a LandPract or LandASAP plan;
- **terminated**: the run reached T (the Terminate action, parachute);
- **failed**: the run reached FL (instability or battery below threshold);
- **no failure** (``no_failure``): the run did not fail (the paper's results: safety rate = 1 -
  failure rate; a Terminate is not a failure);
- **safe flight** (``safe``): the paper's "terminate action avoided, landing successful": no
  failure and not terminated (:mod:`uascma.readings`); a run still flying at the step limit
  counts in both and is not completed;
- **reward**: the undiscounted sum of ``R(s_t, a_t)`` plus the reward of the end state reached;
- **P_MinMax**: ``min_t max_s b_t(s)`` over the beliefs the policy decided on (paper Eq. 10).

Randomness: every draw is a uniform ``u(run, t, k)`` computed by a counter-based hash
(SplitMix64, :mod:`uascma.streams`) of the run's global index and the decision under the key of
the purpose ``k``: the named stream ``(master seed, "tmat", purpose)`` of :mod:`uascma.streams`
(:func:`run_keys`; purposes ``initial-state``, ``transition``, ``observation``, ``policy``), so
that a new purpose leaves the others' draws as they are. A run's trajectory therefore does not
depend on the batch size, on which other runs share its batch or on the number of workers. The
policy is called through :class:`uascma.protocols.BatchPolicy` with the runs' global indices as
``run_ids``; a policy that keeps state per run (``uses_run_ids``: ``pomcp``) is called for the
runs still flying only, any other for every row of the batch. A randomised policy
(``uses_random_stream``, such as ``constrained-mdp``) is also passed its own uniform
``u(run, t, policy)`` per run and decision as ``uniforms``, so its choices are reproducible in
the same way. A :class:`uascma.protocols.TabularPolicy` (every action a table lookup:
``true-mdp``, ``map-mdp``, ``obs-mdp``, ``noop``) runs in a compiled loop instead.

``simulate(..., record_transitions=True)`` also returns every abstract transition ``(run, s, a,
s')`` the runs went through (``RunRecords.transitions``), the counts a calibration reads.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numba as _numba
import numpy as np
from numba import prange as _prange

from uascma.compiled import use_compiled
from uascma.jitcache import announce_compilation, cache_twin
from uascma.model.states import ACTION_INDEX, END_STATES, STATE_INDEX, STATE_NAMES
from uascma.pomdp.tabular import TabularPOMDP
from uascma.pomdp.updater import CompiledUpdater, update_row
from uascma.protocols import BatchPolicy as Policy
from uascma.protocols import TabularPolicy
from uascma.readings import outcomes
from uascma.streams import GAMMA, compiled, named, splitmix64_mix

C, T, FL, E = (STATE_INDEX[n] for n in END_STATES)
NOOP = ACTION_INDEX["NoOp"]
_NOMINAL = np.array([name.startswith("N|") for name in STATE_NAMES])
_FLYING = np.array([name not in END_STATES for name in STATE_NAMES])

#: the purposes of the uniform draws, each its own named stream (:func:`run_keys`): the index
#: of its key in the keys array, and its name
_TRANSITION, _OBSERVATION, _INITIAL, _POLICY = 0, 1, 2, 3
PURPOSES = ("transition", "observation", "initial-state", "policy")


def uniforms(keys: np.ndarray, runs: np.ndarray, t: int, purpose: int) -> np.ndarray:
    """``u(run, t, purpose)`` in [0, 1) for an array of global run indices: two SplitMix64
    steps from the state ``((run << 32) + t) ^ keys[purpose]``."""
    counter = (runs.astype(np.uint64) << np.uint64(32)) + np.uint64(t)
    with np.errstate(over="ignore"):
        z = splitmix64_mix((counter ^ keys[purpose]) + GAMMA)
        z = splitmix64_mix(z + GAMMA)
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))


def run_keys(seed: int) -> np.ndarray:
    """The ``uint64`` keys of a master seed's runs, one per purpose (:data:`PURPOSES`): the
    64-bit words of the named streams ``(seed, "tmat", purpose)``."""
    return np.array([named(seed, "tmat", p).word() for p in PURPOSES], dtype=np.uint64)


@dataclass(frozen=True, eq=False)
class _CompactRows:
    """Each distribution row as its non-zero entries, padded: ``index[r, k]`` and ``cum[r, k]``."""

    index: np.ndarray
    cum: np.ndarray

    @classmethod
    def from_dense(cls, rows: np.ndarray) -> _CompactRows:
        width = max(1, int((rows > 0).sum(axis=1).max()))
        index = np.zeros((rows.shape[0], width), dtype=np.int64)
        cum = np.ones((rows.shape[0], width))
        for r, row in enumerate(rows):
            nz = np.flatnonzero(row > 0)
            index[r, : len(nz)] = nz
            index[r, len(nz):] = nz[-1] if len(nz) else 0
            cum[r, : len(nz)] = np.cumsum(row[nz])
        cum[:, -1] = np.inf  # rounding can leave the last cumulative sum a hair below 1
        return cls(index, cum)

    def sample(self, rows: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Index drawn from each row ``rows[i]`` with the uniform ``u[i]`` (inverse CDF)."""
        out = np.empty(len(rows), dtype=np.int64)
        _sample_compiled(self.index, self.cum, np.asarray(rows, dtype=np.int64), u, out)
        return out


def _jit(fn, **options):
    """``fn`` compiled by numba (cached on disk)."""
    return _numba.njit(cache=True, nogil=True, **options)(fn)


@_jit
def _draw(index, cum, r, u):
    """Inverse CDF: the entry of row ``r`` whose cumulative probability first exceeds ``u``
    (the last column's is inf)."""
    k = 0
    while cum[r, k] <= u:
        k += 1
    return index[r, k]


def _sample_rows(index, cum, rows, u, out):
    """:func:`_draw` for each row ``rows[i]`` and uniform ``u[i]``."""
    for i in range(rows.shape[0]):
        out[i] = _draw(index, cum, rows[i], u[i])


_sample_compiled = _jit(_sample_rows)

# --- the compiled run loop: every run from start to end in one kernel -------------------------
# The same draws and the same arithmetic as the array path (_simulate_arrays), run by run: the
# counter-based uniforms make a run's draws independent of the others, the inverse-CDF sample
# and the belief update (uascma.pomdp.updater.update_row) are the very same code, so the
# results are equal bit for bit (tests/test_tmat.py compares the two paths).


_MASK32 = np.uint64(32)
_INV_2_53 = 1.0 / (1 << 53)
_mix = compiled()["splitmix64_mix"]
#: policy sources of the run loop: the action is table[state], table[MAP state] or
#: table[obs_table[last observation]] (``first`` before any observation)
_TRUE, _MAP, _OBS = 0, 1, 2


@_jit
def _uniform_one(key, run, t, purpose):
    """``uniforms`` for one run (the same bits); ``key``: the keys array of :func:`run_keys`."""
    z = ((np.uint64(run) << _MASK32) + np.uint64(t)) ^ key[purpose]
    z = _mix(z + GAMMA)
    z = _mix(z + GAMMA)
    return np.float64(z >> np.uint64(11)) * _INV_2_53


class Draws(NamedTuple):
    """The cumulative rows the run loop draws from (:class:`uascma.tmat` sampler rows): the
    initial state, the transitions and the observations."""

    start_index: np.ndarray
    start_cum: np.ndarray
    t_index: np.ndarray
    t_cum: np.ndarray
    o_index: np.ndarray
    o_cum: np.ndarray


class Chain(NamedTuple):
    """What the run loop needs of the POMDP besides the belief model: the initial belief, the
    rewards ``(S, A)``, the available actions, the end states and the nominal ones (bool, S),
    the NoOp action and the completed state."""

    b0: np.ndarray
    rewards: np.ndarray
    available: np.ndarray
    ends: np.ndarray
    nominal: np.ndarray
    noop: int
    c_state: int


class PolicyArrays(NamedTuple):
    """A table-lookup policy (:func:`_policy_table`): the action is ``table[state]``,
    ``table[MAP state]`` or ``table[obs_table[last observation]]`` (``first`` before any),
    by ``source``."""

    source: int
    table: np.ndarray
    obs_table: np.ndarray
    first: int


class RunOutputs(NamedTuple):
    """The run loop's per-run outputs (arrays of length N), written in place."""

    final: np.ndarray
    reward: np.ndarray
    p_minmax: np.ndarray
    completed: np.ndarray
    n_steps: np.ndarray
    fallbacks: np.ndarray
    bad: np.ndarray


def _run_loop(run_ids, steps, key, draws, model, chain, policy, out):
    """Runs ``run_ids`` for up to ``steps`` decisions each into ``out`` (records: ``draws`` a
    :class:`Draws`, ``model`` a :class:`uascma.pomdp.updater.BeliefModel`, ``chain`` a
    :class:`Chain`, ``policy`` a :class:`PolicyArrays`, ``out`` a :class:`RunOutputs`); the
    records are unpacked first, so the loop below is the code it was with one argument each."""
    start_index, start_cum, t_index, t_cum, o_index, o_cum = draws
    b0, rewards, available, ends, nominal, noop, c_state = chain
    source, table, obs_table, first = policy
    final, reward, p_minmax, completed, n_steps, fallbacks, bad = out
    n = run_ids.shape[0]
    n_s = b0.shape[0]
    b0_max = -1.0
    b0_arg = 0
    b0_lo = n_s
    b0_hi = -1
    for j in range(n_s):
        if b0[j] > b0_max:
            b0_max = b0[j]
            b0_arg = j
        if b0[j] != 0.0:
            b0_lo = min(b0_lo, j)
            b0_hi = max(b0_hi, j)
    n_chunks = min(n, 64)
    for c in _prange(n_chunks):  # chunks run in parallel when compiled, one scratch each
        belief = np.zeros((1, n_s))
        pred = np.zeros(n_s)
        touched = np.zeros(n_s, dtype=np.int64)
        for i in range(c * n // n_chunks, (c + 1) * n // n_chunks):
            run = run_ids[i]
            s = _draw(start_index, start_cum, 0, _uniform_one(key, run, 0, _INITIAL))
            total = 0.0
            pmm = b0_max
            ms = b0_arg
            done_ok = False
            k = 0
            if not ends[s]:
                belief[0, :] = b0
                lo, hi = b0_lo, b0_hi
                last = -1
                for t in range(steps):
                    if source == _TRUE:
                        a = table[s]
                    elif source == _MAP:
                        a = table[ms]
                    elif last < 0:
                        a = first
                    else:
                        a = table[obs_table[last]]
                    if not available[s, a]:
                        bad[i] = True
                        break
                    total += rewards[s, a]
                    s2 = _draw(t_index, t_cum, a * n_s + s, _uniform_one(key, run, t, _TRANSITION))
                    o2 = _draw(o_index, o_cum, a * n_s + s2,
                               _uniform_one(key, run, t, _OBSERVATION))
                    p_max, ms, fell_back, lo, hi = update_row(
                        belief, 0, a, o2, model, pred, touched, lo, hi)
                    if fell_back:
                        fallbacks[i] += 1
                    k = t + 1
                    if ends[s2]:
                        total += rewards[s2, 0]
                        done_ok = s2 == c_state and nominal[s] and a == noop
                        s = s2
                        break
                    if t + 1 < steps:
                        pmm = min(pmm, p_max)
                    s = s2
                    last = o2
                belief[0, :] = 0.0
            final[i] = s
            reward[i] = total
            p_minmax[i] = pmm
            completed[i] = done_ok
            n_steps[i] = k


_run_loop_serial = _jit(_run_loop)
_run_loop_parallel = _jit(cache_twin(_run_loop, "_parallel"), parallel=True)  # own cache

#: batches of at least this many runs use the parallel run loop (as the belief kernel's rows:
#: numba's GNU OpenMP threads make a later fork() abort, and campaigns fork their workers, so
#: their tasks, smaller than this, stay serial)
PARALLEL_RUNS = 16_384


#: the run loop's code of what a policy table reads (uascma.protocols.PolicyTable.reads)
_SOURCES = {"state": _TRUE, "map_state": _MAP, "observation": _OBS}


def _policy_table(policy: Policy, n_states: int):
    """``(source, table, obs_table, first)`` of a policy the run loop can evaluate (a
    :class:`uascma.protocols.TabularPolicy` whose table fits the model), else None."""
    if not isinstance(policy, TabularPolicy):
        return None
    table = policy.policy_table()
    actions = np.ascontiguousarray(table.actions, dtype=np.int64)
    if actions.shape != (n_states,):
        return None
    obs = (np.zeros(1, dtype=np.int64) if table.observation_states is None
           else np.ascontiguousarray(table.observation_states, dtype=np.int64))
    return _SOURCES[table.reads], actions, obs, int(table.first_action)


@dataclass
class RunRecords:
    """One entry per run (arrays of length ``N``); see the module docstring for definitions."""

    run: np.ndarray
    completed_original: np.ndarray
    landed_emergency: np.ndarray
    terminated: np.ndarray
    failed: np.ndarray
    steps: np.ndarray
    reward: np.ndarray
    p_minmax: np.ndarray
    final_state: np.ndarray
    belief_fallbacks: int = 0
    #: ``(K, 4)`` int64 rows ``(run, s, a, s')``, one per decision, when recorded; else ``None``
    transitions: np.ndarray | None = None

    @property
    def no_failure(self) -> np.ndarray:
        """The runs that did not fail (bool)."""
        return outcomes(failed=self.failed, terminated=self.terminated)["no_failure"] \
            .astype(bool)

    @property
    def safe(self) -> np.ndarray:
        """The runs safe in the paper's reading: no failure, no Terminate (bool)."""
        return outcomes(failed=self.failed, terminated=self.terminated)["safe"].astype(bool)

    def __len__(self) -> int:
        return len(self.run)

    def columns(self) -> dict[str, np.ndarray]:
        """The per-run columns, for tables."""
        return {"run": self.run, "completed_original": self.completed_original,
                "landed_emergency": self.landed_emergency, "terminated": self.terminated,
                "failed": self.failed, "safe": self.safe, "no_failure": self.no_failure,
                "steps": self.steps,
                "reward": self.reward, "p_minmax": self.p_minmax,
                "final_state": self.final_state}

    @classmethod
    def concatenate(cls, parts: list[RunRecords]) -> RunRecords:
        names = ("run", "completed_original", "landed_emergency", "terminated", "failed",
                 "steps", "reward", "p_minmax", "final_state")
        transitions = None
        recorded = [p.transitions for p in parts if p.transitions is not None]
        if len(recorded) == len(parts):
            transitions = np.concatenate(recorded)
        columns = {n: np.concatenate([getattr(p, n) for p in parts]) for n in names}
        return cls(columns["run"], columns["completed_original"], columns["landed_emergency"],
                   columns["terminated"], columns["failed"], columns["steps"], columns["reward"],
                   columns["p_minmax"], columns["final_state"],
                   belief_fallbacks=sum(p.belief_fallbacks for p in parts),
                   transitions=transitions)

    def transition_counts(self, n_states: int, n_actions: int) -> np.ndarray:
        """Counts ``N[a, s, s']`` of the recorded transitions over all runs."""
        if self.transitions is None:
            raise ValueError("transitions were not recorded (simulate(record_transitions=True))")
        counts = np.zeros((n_actions, n_states, n_states), dtype=np.int64)
        _, s, a, s2 = self.transitions.T
        np.add.at(counts, (a, s, s2), 1)
        return counts

    def transition_rows(self) -> dict[int, list[tuple[int, int, int, int]]]:
        """Per run: its transitions as ``(s, a, s', n)`` counts (the result store's rows)."""
        if self.transitions is None:
            raise ValueError("transitions were not recorded (simulate(record_transitions=True))")
        out: dict[int, list[tuple[int, int, int, int]]] = {int(r): [] for r in self.run}
        keys, n = np.unique(self.transitions, axis=0, return_counts=True)
        for (run, s, a, s2), k in zip(keys.tolist(), n.tolist(), strict=True):
            out[run].append((s, a, s2, k))
        return out


@dataclass(frozen=True, eq=False)
class TransitionMatrixSimulator:
    """Vectorised simulator of a tabular POMDP's own dynamics (the CMA POMDP's states).

    Attributes:
        pomdp: the model that drives the simulation (its T, O, R and b0).
        initial_distribution: where true states start; ``None`` draws them from ``b0``.
        compiled: run the compiled kernels (``False``: the same loops in pure Python, slow:
            the reference the tests check the compiled kernels against; ``None``: the
            ``UASCMA_KERNELS`` switch, read when the simulator is made).
    """

    pomdp: TabularPOMDP
    initial_distribution: np.ndarray | None = None
    compiled: bool | None = None
    # set by __post_init__: whether the compiled kernels run (``compiled`` resolved)
    _run_compiled: bool = field(init=False, repr=False)
    # set by __post_init__ from the model: dense T and O, their rows for sampling, and b0's
    _t: np.ndarray = field(init=False, repr=False)
    _o: np.ndarray = field(init=False, repr=False)
    _t_rows: _CompactRows = field(init=False, repr=False)
    _o_rows: _CompactRows = field(init=False, repr=False)
    _start: _CompactRows = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_run_compiled", use_compiled(self.compiled))
        t = self.pomdp.dense_transitions()
        o = self.pomdp.dense_observations()
        n_a, n_s, _ = t.shape
        object.__setattr__(self, "_t_rows", _CompactRows.from_dense(t.reshape(n_a * n_s, n_s)))
        object.__setattr__(self, "_o_rows", _CompactRows.from_dense(
            o.reshape(n_a * n_s, o.shape[2])))
        object.__setattr__(self, "_t", t)
        object.__setattr__(self, "_o", o)
        start = self.pomdp.initial_belief if self.initial_distribution is None else \
            np.asarray(self.initial_distribution, dtype=float)
        object.__setattr__(self, "_start", _CompactRows.from_dense(start[None, :]))

    def simulate(self, policy: Policy, *, runs: int, steps: int, seed: int,
                 first_run: int = 0, batch_size: int | None = None,
                 record_transitions: bool = False) -> RunRecords:
        """Simulate runs ``first_run .. first_run + runs - 1`` for at most ``steps`` decisions.

        ``batch_size`` bounds memory (``None``: all runs in one batch); it never changes the
        result. ``record_transitions`` also keeps every ``(run, s, a, s')``.
        """
        if runs <= 0 or steps <= 0:
            raise ValueError(f"runs and steps must be > 0, got {runs} and {steps}")
        if self._run_compiled:
            announce_compilation("tmat")  # the first simulation of an install compiles
        batch = runs if batch_size is None else max(1, int(batch_size))
        parts = [self._simulate_batch(policy, np.arange(lo, min(lo + batch, runs)) + first_run,
                                      steps, run_keys(seed), record_transitions)
                 for lo in range(0, runs, batch)]
        return parts[0] if len(parts) == 1 else RunRecords.concatenate(parts)

    def _simulate_batch(self, policy: Policy, run_ids: np.ndarray, steps: int,
                        key: np.ndarray, record_transitions: bool = False) -> RunRecords:
        table = _policy_table(policy, self.pomdp.n_states)
        if table is None or record_transitions or not self._run_compiled:
            return self._simulate_arrays(policy, run_ids, steps, key, record_transitions)
        return self._simulate_compiled(policy, run_ids, steps, key, table)

    def _simulate_compiled(self, policy: Policy, run_ids: np.ndarray, steps: int,
                           key: np.ndarray, table) -> RunRecords:
        """The compiled run loop (policies whose action is a table lookup)."""
        pomdp = self.pomdp
        n = len(run_ids)
        updater = CompiledUpdater(self._t, self._o, _FLYING)
        final = np.empty(n, dtype=np.int64)
        reward, p_minmax = np.empty(n), np.empty(n)
        completed = np.zeros(n, dtype=np.bool_)
        n_steps = np.zeros(n, dtype=np.int64)
        fallbacks = np.zeros(n, dtype=np.int64)
        bad = np.zeros(n, dtype=np.bool_)
        source, actions, obs_table, first = table
        kernel = _run_loop_parallel if n >= PARALLEL_RUNS else _run_loop_serial
        rows = (self._start, self._t_rows, self._o_rows)
        kernel(np.asarray(run_ids, dtype=np.int64), int(steps), np.asarray(key, dtype=np.uint64),
               Draws(start_index=rows[0].index, start_cum=rows[0].cum, t_index=rows[1].index,
                     t_cum=rows[1].cum, o_index=rows[2].index, o_cum=rows[2].cum),
               updater.belief_model(),
               Chain(b0=np.ascontiguousarray(pomdp.initial_belief, dtype=np.float64),
                     rewards=np.ascontiguousarray(pomdp.rewards, dtype=np.float64),
                     available=np.ascontiguousarray(pomdp.available, dtype=np.bool_),
                     ends=np.isin(np.arange(pomdp.n_states), _ENDS), nominal=_NOMINAL,
                     noop=NOOP, c_state=C),
               PolicyArrays(source=source, table=actions, obs_table=obs_table, first=first),
               RunOutputs(final=final, reward=reward, p_minmax=p_minmax, completed=completed,
                          n_steps=n_steps, fallbacks=fallbacks, bad=bad))
        if bad.any():  # the array path raises the error, naming the action and the state
            return self._simulate_arrays(policy, run_ids, steps, key)
        return RunRecords(run=run_ids, completed_original=completed,
                          landed_emergency=(final == C) & ~completed, terminated=final == T,
                          failed=final == FL, steps=n_steps, reward=reward, p_minmax=p_minmax,
                          final_state=final, belief_fallbacks=int(fallbacks.sum()))

    def _simulate_arrays(self, policy: Policy, run_ids: np.ndarray, steps: int,
                         key: np.ndarray, record_transitions: bool = False) -> RunRecords:
        """The array path: all runs advanced together, step by step (any policy)."""
        pomdp = self.pomdp
        n, n_s = len(run_ids), pomdp.n_states
        rewards, available = pomdp.rewards, pomdp.available
        updater = CompiledUpdater(self._t, self._o, _FLYING, compiled=self._run_compiled)
        out = _Outputs(n)
        random_policy = bool(policy.uses_random_stream)
        recorded: list[np.ndarray] = []

        # working arrays of the runs still in the batch (compacted as runs end)
        pos: np.ndarray = np.arange(n)
        state: np.ndarray = self._start.sample(np.zeros(n, dtype=np.int64),
                                               uniforms(key, run_ids, 0, _INITIAL))
        belief: np.ndarray = np.tile(pomdp.initial_belief, (n, 1))
        observation: np.ndarray = np.zeros(n, dtype=np.int64)
        total: np.ndarray = np.zeros(n)
        p_minmax: np.ndarray = np.full(n, pomdp.initial_belief.max())
        map_state: np.ndarray = np.full(n, int(np.argmax(pomdp.initial_belief)), dtype=np.int64)
        alive: np.ndarray = ~np.isin(state, _ENDS)
        started_ended = np.flatnonzero(~alive)  # an initial distribution may include end states
        out.record(pos[started_ended], state[started_ended], total[started_ended],
                   p_minmax[started_ended], np.zeros(len(started_ended), dtype=bool))

        for t in range(steps):
            if not alive.any():
                break
            if alive.sum() < 0.8 * len(alive):  # compact: drop the rows of finished runs
                keep = alive
                pos, state, belief, observation, total, p_minmax, map_state, alive = (
                    x[keep] for x in (pos, state, belief, observation, total, p_minmax,
                                      map_state, alive))
            last = None if t == 0 else observation
            live = np.flatnonzero(alive)
            # a policy that keeps state per run sees the runs still flying only; any other
            # sees every row of the batch (the actions of ended runs are not used)
            rows = live if policy.uses_run_ids and len(live) < len(alive) else slice(None)
            runs_here = run_ids[pos[rows]]
            a = np.zeros(len(alive), dtype=np.int64)
            a[rows] = np.asarray(policy.actions(
                state[rows], belief[rows], None if last is None else last[rows],
                map_state[rows], run_ids=runs_here,
                uniforms=uniforms(key, runs_here, t, _POLICY) if random_policy else None),
                dtype=np.int64)
            s, a_live = state[live], a[live]
            if not available[s, a_live].all():
                bad = np.flatnonzero(~available[s, a_live])[0]
                raise RuntimeError(f"policy {policy.name} chose {pomdp.actions[a_live[bad]]} "
                                   f"in {pomdp.states[s[bad]]}, where it is not available")
            total[live] += rewards[s, a_live]
            runs_here = run_ids[pos[live]]
            s_next = self._t_rows.sample(a_live * n_s + s,
                                         uniforms(key, runs_here, t, _TRANSITION))
            o_next = self._o_rows.sample(a_live * n_s + s_next,
                                         uniforms(key, runs_here, t, _OBSERVATION))
            p_max, map_state[live] = updater.update_rows(belief, live, a_live, o_next)
            if record_transitions:
                recorded.append(np.stack([runs_here, s, a_live, s_next], axis=1))
            state[live], observation[live] = s_next, o_next
            done = np.isin(s_next, _ENDS)
            if t + 1 < steps:  # the posterior is decided on at the next step, if there is one
                p_minmax[live[~done]] = np.minimum(p_minmax[live[~done]], p_max[~done])
            out.steps[pos[live]] = t + 1
            if done.any():
                rows = live[done]
                total[rows] += rewards[s_next[done], 0]
                completed = (s_next[done] == C) & _NOMINAL[s[done]] & (a_live[done] == NOOP)
                out.record(pos[rows], state[rows], total[rows], p_minmax[rows], completed)
                alive[rows] = False
        rest = np.flatnonzero(alive)
        out.record(pos[rest], state[rest], total[rest], p_minmax[rest],
                   np.zeros(len(rest), dtype=bool))
        records = out.records(run_ids, updater.fallbacks)
        if record_transitions:
            records.transitions = (np.concatenate(recorded).astype(np.int64) if recorded
                                   else np.zeros((0, 4), dtype=np.int64))
        return records


_ENDS = np.array([C, T, FL, E])


class _Outputs:
    """Per-run results, filled as runs end."""

    def __init__(self, n: int):
        self.final_state = np.full(n, -1, dtype=np.int64)
        self.reward = np.zeros(n)
        self.p_minmax = np.ones(n)
        self.completed = np.zeros(n, dtype=bool)
        self.steps = np.zeros(n, dtype=np.int64)

    def record(self, pos, state, reward, p_minmax, completed) -> None:
        self.final_state[pos] = state
        self.reward[pos] = reward
        self.p_minmax[pos] = p_minmax
        self.completed[pos] = completed

    def records(self, run_ids: np.ndarray, fallbacks: int) -> RunRecords:
        if np.any(self.final_state < 0):
            raise RuntimeError("internal error: a run was never recorded")
        final = self.final_state
        return RunRecords(
            run=run_ids,
            completed_original=self.completed,
            landed_emergency=(final == C) & ~self.completed,
            terminated=final == T,
            failed=final == FL,
            steps=self.steps,
            reward=self.reward,
            p_minmax=self.p_minmax,
            final_state=final,
            belief_fallbacks=fallbacks,
        )
