"""SARSOP (Kurniawati, Hsu & Lee 2008): point-based POMDP solving with anytime bounds at ``b0``.

Each iteration samples one path of the belief tree toward the optimally reachable belief space
(:mod:`.sample`), backs up both bounds along it from the leaf up (:mod:`.backup`; the lower
bound only for the actions not ruled out by their upper bound), backs up the sawtooth's corners
every ``corner_period * |S|`` backups, and occasionally prunes alpha vectors and dominated
sawtooth points (:mod:`.prune`). The lower bound is initialised by a lower-bound solver (blind
policy), the upper bound by an upper-bound solver (FIB) whose vectors give the sawtooth corners
(:mod:`.bounds`); both are swappable.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any, Protocol, TextIO

import numpy as np

from uascma.compiled import use_compiled
from uascma.errors import UascmaError
from uascma.jitcache import DEADLINE_CLOCKS, Deadline, announce_compilation
from uascma.pomdp.beliefs import CompiledPOMDP, compile_pomdp
from uascma.pomdp.blind import BlindLowerBound
from uascma.pomdp.fib import FIBSolver
from uascma.pomdp.policy import AlphaVectorPolicy
from uascma.pomdp.sarsop.backup import _IMPROVEMENT_TOLERANCE, backup, backup_corners
from uascma.pomdp.sarsop.bounds import AlphaVectorSet, SawtoothUpperBound
from uascma.pomdp.sarsop.prune import prune_alpha_vectors, prune_due, prune_points
from uascma.pomdp.sarsop.sample import sample_trial
from uascma.pomdp.sarsop.tree import BeliefTree
from uascma.pomdp.solve_info import SolveInfo
from uascma.pomdp.tabular import TabularPOMDP


class SolverSettingsError(UascmaError):
    """A solver setting is out of range (the message names it)."""


class BoundInitialiser(Protocol):
    """Anything with ``vectors(model) -> (K, S)`` alpha vectors: a bound solver."""

    def vectors(self, model: CompiledPOMDP) -> np.ndarray:
        """Bounding alpha vectors ``(K, S)`` of a compiled model."""
        ...


#: Revision of the search. Bump it with every change to this package that changes the
#: policies a solve returns: the policy cache (:mod:`uascma.policies.build`) keys on it, so
#: that a policy solved by an older search is not served as this one's. 1: the first search;
#: 2: periodic corner sweeps, skipped and stale actions, dominated points pruned; 3: a trial is
#: never cut short by the time slices of the compiled search (whose sizes follow the measured
#: speed), so a solve that ends at its precision gives the same policy on any machine and load.
#: The settings added since (:data:`_ADDED_SINCE`) are in the key only where they change it.
SARSOP_REVISION = 3

#: Settings that change what is printed, not what is solved (left out of :meth:`cache_key`).
_OUTPUT_ONLY = ("verbose", "progress_interval", "stream")
#: Settings added after revision 3, each with the value that solves as revision 3 did: in
#: :meth:`cache_key` only at another value, so that the policies cached before them are found
#: under the same key (``closed_policy``'s default, on, returns another policy: in the key).
_ADDED_SINCE: dict[str, Any] = {"keep_successor_witnesses": False, "closed_policy": False,
                                "descent_backups": False, "timeout_clock": "wall"}
#: what a search returns: the lower bound's vectors and their actions, the upper bound at b0,
#: why it stopped, its trials, backups and beliefs, and the engine's own counts
_SearchResult = tuple[np.ndarray, np.ndarray, float, str, int, int, int, dict[str, Any]]

#: Corner sweeps in a row when the upper bound stalls.
_MAX_CORNER_SWEEPS = 20

_HEADER = (f"{'time_s':>9} {'trials':>7} {'backups':>8} {'lower':>12} {'upper':>12} "
           f"{'gap':>10} {'alphas':>7} {'beliefs':>8}")


def _initial_successors(init_lower: BoundInitialiser, n_vectors: int,
                        n_observations: int) -> np.ndarray:
    """The plans of the initial lower-bound vectors (:class:`.bounds.AlphaVectorSet`): a blind
    vector repeats its action whatever is observed, so it is its own successor; another
    initialiser's vectors are plans not known (``-1``)."""
    if type(init_lower) is BlindLowerBound:
        return np.repeat(np.arange(n_vectors, dtype=np.int64)[:, None], n_observations, axis=1)
    return np.full((n_vectors, n_observations), -1, dtype=np.int64)


@dataclass(frozen=True)
class SARSOPSolver:
    """SARSOP settings; ``solve`` returns the lower bound's alpha-vector policy.

    Attributes:
        precision: stop when ``upper - lower <= precision`` at ``b0`` (reward units).
        timeout: stop after this many seconds of solving (``None``: no limit).
        timeout_clock: what ``timeout`` counts: ``"wall"`` seconds, or the process's ``"cpu"``
            seconds, as APPL's ``pomdpsol --timeout`` does (on a loaded machine a CPU-time
            limit buys the same work as on an idle one, so two solvers run side by side at
            the same limit compare like with like: ``benchmarks/bench_appl.py --clock cpu``).
        epsilon: target gap of a trial at the root, as a fraction of the current root gap.
        kappa: a path stops where the gap is below ``kappa * epsilon * gamma^-depth``.
        max_depth: hard cap on the depth of one trial.
        prune_growth: prune alpha vectors when their number grew by at least this fraction
            and the backups since the last prune cost about as much as a prune
            (:func:`.prune.prune_due`).
        point_prune_growth: drop the dominated sawtooth points when their number grew by
            this fraction since the last time (:func:`.prune.prune_points`; ``None``: never).
            The bound is the same function without them, so the search takes the same
            steps; each query scans fewer points.
        skip_actions: at a backup, leave out the lower-bound backup of the actions whose
            upper bound ``Q_U(b, a)`` is below the node's lower bound (not optimal there:
            :func:`.backup.skipped_actions`); their lower ``Q`` is ``-inf``.
        corner_stall_trials: back up the corner beliefs of the upper bound when the root's
            upper bound has not moved for this many trials (``None``: never).
        corner_period: also back up the corner beliefs after every ``corner_period * |S|``
            backups (``None``: only on a stall). A sweep queries the sawtooth at the
            ``|A| |O|`` successors of each of the ``|S|`` corners, about the upper-bound work
            of ``|S|`` backups (on the CMA export, P_o 0.6, the sweeps take 2-5 % of the
            time). The corners start at the FIB values and are never sampled; as the sawtooth
            points come down, the corners' own backups come down with them, and every
            interpolated value (``c . b`` plus one point's correction) with the corners.
        keep_successor_witnesses: a prune also keeps, for every tree node, the vectors its
            last backup found best at the successors ``b_ao`` of its best action (most of
            them never sampled), not only the vectors best at the tree's beliefs
            (:mod:`.prune`). The lower bound then keeps rising where the tree's witnesses
            alone stall it (TagAvoid, aloha.10: ``benchmarks/bench_sarsop_lower.py``), at the
            cost of larger vector sets, which slows the models whose bound the pruning does
            not stall (Hallway, tiger-grid, the CMA model); so off by default.
        descent_backups: a trial backs up every node below the root on its way down as well as
            on its way back (:func:`.sample.sample_trial`), as APPL's ``pomdpsol`` does, not
            only the nodes it reaches for the first time. Each step down then chooses its action
            and observation, and carries its targets, from bounds that include the backups the
            path has just made. Where one trial passes the same beliefs many times
            (machine.POMDP, TagAvoid, aloha.10) the lower bound gains about as much per trial
            as ``pomdpsol``'s, where without it the trials' gains stall; a trial costs up to
            twice the backups (``benchmarks/bench_appl.py``). ``False`` is the search of the
            policies solved before the setting existed.
        closed_policy: return the kept vectors and every vector their plans reach
            (:meth:`.bounds.AlphaVectorSet.plan_vectors`): the greedy policy of that set earns
            at least its lower bound ``max_k alpha_k . b`` from every belief, which the pruned
            set alone does not promise (on aloha.10 a 3 s solve's pruned set claims 534.4 at
            ``b0`` and flies to about 185). The search is the same either way; ``False``
            returns the pruned set, as APPL's ``pomdpsol`` writes its policy. The guarantee
            needs initial vectors whose plans are known: the blind vectors (each its own
            successor); another ``init_lower``'s vectors count as plans that end there.
        init_lower: lower-bound initialiser (default: blind policy).
        init_upper: upper-bound initialiser, also the sawtooth corners (default: FIB).
        compiled: run the whole search compiled (:mod:`.compiled`: trials, backups, sawtooth,
            tree and pruning in numba, and the default FIB initialiser too); ``False`` runs
            the NumPy path, the same algorithm step for step; ``None``: the
            ``UASCMA_KERNELS`` switch (:func:`uascma.compiled.use_compiled`).
        verbose: print a progress table to ``stream`` (default stderr) while solving.
        progress_interval: seconds between progress rows.
        max_trials: stop after this many trials (``None``: no limit; ``stopped_by`` is then
            ``"timeout"``, the bounds remain valid).
    """

    precision: float = 1e-3
    timeout: float | None = None
    timeout_clock: str = "wall"
    epsilon: float = 0.5
    kappa: float = 0.5
    max_depth: int = 1000
    prune_growth: float = 0.1
    corner_stall_trials: int | None = 25
    corner_period: float | None = 1.0
    point_prune_growth: float | None = 0.2
    skip_actions: bool = True
    keep_successor_witnesses: bool = False
    descent_backups: bool = True
    closed_policy: bool = True
    init_lower: BoundInitialiser = field(default_factory=BlindLowerBound)
    init_upper: BoundInitialiser = field(default_factory=FIBSolver)
    compiled: bool | None = None
    verbose: bool = False
    progress_interval: float = 1.0
    max_trials: int | None = None
    stream: TextIO | None = None

    def __post_init__(self) -> None:
        if not self.precision > 0:
            raise SolverSettingsError(f"precision must be > 0, got {self.precision}")
        if self.timeout is not None and not self.timeout > 0:
            raise SolverSettingsError(f"timeout must be > 0 seconds, got {self.timeout}")
        if self.timeout_clock not in DEADLINE_CLOCKS:
            raise SolverSettingsError(f"timeout_clock must be one of "
                                      f"{', '.join(DEADLINE_CLOCKS)}, got {self.timeout_clock!r}")
        if not 0 < self.epsilon <= 1:
            raise SolverSettingsError(f"epsilon must be in (0, 1], got {self.epsilon}")
        if not 0 < self.kappa <= 1:
            raise SolverSettingsError(f"kappa must be in (0, 1], got {self.kappa}")
        if self.corner_period is not None and not self.corner_period > 0:
            raise SolverSettingsError(f"corner_period must be > 0 (or None), "
                                      f"got {self.corner_period}")
        if self.point_prune_growth is not None and not self.point_prune_growth >= 0:
            raise SolverSettingsError(f"point_prune_growth must be >= 0 (or None), "
                                      f"got {self.point_prune_growth}")

    def cache_key(self) -> dict[str, Any]:
        """What a solve's policy depends on besides the model, JSON-ready: every setting that
        steers the search (the initialisers by class and fields) and :data:`SARSOP_REVISION`."""
        key: dict[str, Any] = {"revision": SARSOP_REVISION}
        for f in fields(self):
            if f.name in _OUTPUT_ONLY:
                continue
            value = getattr(self, f.name)
            if f.name in _ADDED_SINCE and value == _ADDED_SINCE[f.name]:
                # a setting added since: at its default the search is the one the policies
                # cached before it were solved by, under the same key
                continue
            if f.name == "compiled":
                # the engine that runs, resolved; under the key's name from before the switch
                # had one name, so that the policies cached then are still found
                key["use_numba"] = use_compiled(value)
                continue
            if f.name.startswith("init_"):
                # a non-dataclass initialiser's repr names its address: a miss, never a
                # wrong hit
                value = {"class": f"{type(value).__module__}.{type(value).__qualname__}",
                         **(asdict(value) if is_dataclass(value) and not isinstance(value, type)
                            else {"repr": repr(value)})}
            key[f.name] = value
        return key

    def solve(self, pomdp: TabularPOMDP) -> AlphaVectorPolicy:
        """The alpha-vector policy of the lower bound."""
        return self.solve_info(pomdp)[0]

    def solve_info(self, pomdp: TabularPOMDP) -> tuple[AlphaVectorPolicy, SolveInfo]:
        """Policy and :class:`SolveInfo` (bounds at ``b0``, time, sizes, stop reason)."""
        run_compiled = use_compiled(self.compiled)
        if run_compiled:
            announce_compilation("sarsop")  # the first solve of an install compiles
        # the time limit is on the search's work: a first solve's compilation does not count
        deadline = Deadline(self.timeout, self.timeout_clock)
        start = deadline.start
        stream = self.stream if self.stream is not None else sys.stderr
        model = compile_pomdp(pomdp)

        lower_init = np.atleast_2d(self.init_lower.vectors(model))
        upper_init = np.atleast_2d(self._upper_vectors(model, run_compiled))
        lower_actions = np.arange(lower_init.shape[0]) % model.n_actions
        lower_successors = _initial_successors(self.init_lower, lower_init.shape[0],
                                               model.n_observations)
        r = model.rewards
        scale = float((r.max() - r.min()) / (1.0 - model.discount)) or 1.0
        b0 = model.initial_belief
        if run_compiled:
            result = self._search_compiled(model, lower_init, lower_actions, lower_successors,
                                           upper_init, scale,
                                           deadline, start, stream)
        else:
            result = self._search_numpy(model, lower_init, lower_actions, lower_successors,
                                        upper_init, scale,
                                        deadline, start, stream)
        vectors, actions, upper_b0, stopped_by, trials, backups, beliefs, extra = result
        elapsed = time.perf_counter() - start
        policy = AlphaVectorPolicy(vectors, actions, pomdp.actions, pomdp.states)
        # the reported lower bound is the returned policy's own bound at b0
        info = SolveInfo(lower=policy.value(b0), upper=upper_b0, time_s=elapsed,
                         alpha_vectors=policy.n_vectors, beliefs=beliefs, iterations=trials,
                         backups=backups, stopped_by=stopped_by,
                         extra={"solver": "sarsop", **extra, "numba": run_compiled,
                                "compile_s": round(deadline.compiling(), 3)})
        return policy, info

    def _upper_vectors(self, model: CompiledPOMDP, run_compiled: bool) -> np.ndarray:
        # the default FIB initialiser has a compiled twin (same sweeps, same margin)
        if run_compiled and type(self.init_upper) is FIBSolver:
            from uascma.pomdp.sarsop import compiled
            from uascma.pomdp.sarsop.engine import stacked_transitions

            max_sweeps = self.init_upper.max_sweeps
            vectors: np.ndarray = compiled.fib_vectors(
                *stacked_transitions(model), model.observations, model.rewards,
                model.discount, self.init_upper.tolerance,
                -1 if max_sweeps is None else int(max_sweeps))
            return vectors
        return self.init_upper.vectors(model)

    def _search_compiled(self, model: CompiledPOMDP, lower_init: np.ndarray,
                         lower_actions: np.ndarray, lower_successors: np.ndarray,
                         upper_init: np.ndarray, scale: float,
                         deadline: Deadline, start: float, stream: TextIO) -> _SearchResult:
        from uascma.pomdp.sarsop.engine import CompiledSearch

        search = CompiledSearch(model, lower_init, lower_actions, lower_successors, upper_init,
                                scale=scale,
                                epsilon=self.epsilon, kappa=self.kappa,
                                precision=self.precision, improvement=_IMPROVEMENT_TOLERANCE,
                                prune_growth=self.prune_growth, max_depth=self.max_depth,
                                corner_stall_trials=self.corner_stall_trials,
                                corner_period=self.corner_period,
                                point_prune_growth=self.point_prune_growth,
                                skip_actions=self.skip_actions,
                                keep_successor_witnesses=self.keep_successor_witnesses,
                                descent_backups=self.descent_backups)

        def progress() -> None:
            self._print_row(stream, time.perf_counter() - start, search.trials, search.backups,
                            search.root_lower, search.root_upper, search.n_alpha,
                            search.n_beliefs)

        if self.verbose:
            print(_HEADER, file=stream)
        stopped_by = search.search(deadline=deadline, max_trials=self.max_trials,
                                   max_sweeps=_MAX_CORNER_SWEEPS,
                                   progress=progress if self.verbose else None,
                                   progress_interval=self.progress_interval)
        search.prune()
        if self.verbose:
            progress()
        vectors, actions = search.plan_vectors() if self.closed_policy else \
            search.alpha_vectors()
        return (vectors, actions, search.root_upper, stopped_by, search.trials, search.backups,
                search.n_beliefs, {"sawtooth_points": search.n_points,
                                   "corner_sweeps": search.corner_sweeps, "engine": "compiled"})

    def _search_numpy(self, model: CompiledPOMDP, lower_init: np.ndarray,
                      lower_actions: np.ndarray, lower_successors: np.ndarray,
                      upper_init: np.ndarray, scale: float,
                      deadline: Deadline, start: float, stream: TextIO) -> _SearchResult:
        lower = AlphaVectorSet(lower_init, lower_actions, lower_successors)
        upper = SawtoothUpperBound(upper_init, compiled=False)
        tree = BeliefTree(model.n_states)
        b0 = model.initial_belief
        tree.find_or_add(b0, float(lower.values(b0[:, None])[0]),
                         float(upper.values(b0[None, :])[0]))
        root = tree.nodes[0]

        out_of_time = deadline.passed
        trials = backups = 0
        corner_sweeps = 0
        stall_upper, stall_since = root.upper, 0
        # as the compiled path: a count of backups, compared as a float
        corner_period = None if self.corner_period is None else \
            self.corner_period * model.n_states
        last_corners = 0
        last_point_prune = 0
        last_prune_size = lower.size
        last_print = -np.inf
        if self.verbose:
            print(_HEADER, file=stream)
        stopped_by = "timeout"
        while True:
            if self.verbose and time.perf_counter() - last_print >= self.progress_interval:
                last_print = time.perf_counter()
                self._print_row(stream, last_print - start, trials, backups, root.lower,
                                root.upper, lower.size, len(tree))
            if root.upper - root.lower <= self.precision:
                stopped_by = "precision"
                break
            if out_of_time() or (self.max_trials is not None and trials >= self.max_trials):
                break
            target = self.epsilon * (root.upper - root.lower)
            path, done = sample_trial(model, tree, lower, upper, target, self.kappa,
                                      self.max_depth, scale, out_of_time, self.skip_actions,
                                      self.descent_backups)
            backups += done
            for index in reversed(path):
                backup(model, tree.nodes[index], lower, upper, scale, self.skip_actions)
                backups += 1
            trials += 1
            corners_due = False
            if root.upper < stall_upper - 1e-3 * self.precision:
                stall_upper, stall_since = root.upper, trials
            elif self.corner_stall_trials is not None and \
                    trials - stall_since >= self.corner_stall_trials:
                corners_due = True
            if corner_period is not None and backups - last_corners >= corner_period:
                corners_due = True
            if corners_due:
                # sweep the corners until they settle (a few sweeps, like value iteration)
                for _ in range(_MAX_CORNER_SWEEPS):
                    corner_sweeps += 1
                    if backup_corners(model, upper, out_of_time) <= self.precision or out_of_time():
                        break
                stall_upper, stall_since = root.upper, trials
                last_corners = backups
            if prune_due(lower.size, last_prune_size, self.prune_growth, tree.entries,
                         model.n_actions * model.n_observations):
                prune_alpha_vectors(lower, tree, _IMPROVEMENT_TOLERANCE * scale,
                                    self.keep_successor_witnesses)
                last_prune_size = lower.size
            if self.point_prune_growth is not None and \
                    upper.n_points > (1.0 + self.point_prune_growth) * last_point_prune:
                prune_points(upper, tree, _IMPROVEMENT_TOLERANCE * scale)
                last_point_prune = upper.n_points
        prune_alpha_vectors(lower, tree, _IMPROVEMENT_TOLERANCE * scale,
                            self.keep_successor_witnesses)
        if self.verbose:
            self._print_row(stream, time.perf_counter() - start, trials, backups, root.lower,
                            root.upper, lower.size, len(tree))
        vectors, actions = lower.plan_vectors() if self.closed_policy else \
            (lower.vectors.copy(), lower.actions.copy())
        return (vectors, actions, float(root.upper), stopped_by,
                trials, backups, len(tree), {"sawtooth_points": upper.n_points,
                                             "corner_sweeps": corner_sweeps,
                                             "engine": "numpy"})

    @staticmethod
    def _print_row(stream: TextIO, elapsed: float, trials: int, backups: int, lower: float,
                   upper: float, alphas: int, beliefs: int) -> None:
        print(f"{elapsed:9.2f} {trials:7d} {backups:8d} {lower:12.5f} {upper:12.5f} "
              f"{upper - lower:10.5f} {alphas:7d} {beliefs:8d}", file=stream, flush=True)

