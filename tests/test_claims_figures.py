"""The structure figures are drawn from the code: the Bayes net's edges are the factors' parents
as the MDP builder reads them (checked against the dependencies of the built transition matrix,
found numerically), and the system diagram follows the executive's calls."""

from __future__ import annotations

import numpy as np
import pytest

from uascma.model.states import ACTIONS, AVAILABLE_ACTIONS, FEATURES, STATE_INDEX, STATE_NAMES
from uascma.report.model_figures import (
    RULE_EDGES,
    edge_set,
    executive_calls,
    factor_edges,
    write_model_figures,
)

TRANSIENT = [n for n in STATE_NAMES if n.count("|") == 4]


def _quantities(mdp, action: str, state: str) -> dict[str, np.ndarray]:
    """Per next-slice node, what the built matrix says about it from (state, action): P(FL),
    P(C | not failed), and each feature's marginal given the flight continues."""
    row = mdp.transitions[ACTIONS.index(action)][STATE_INDEX[state]]
    p_fail, p_done = row[STATE_INDEX["FL"]], row[STATE_INDEX["C"]]
    cont = 1.0 - p_fail - p_done
    out = {"FL": np.array([p_fail]), "C": np.array([p_done / (1.0 - p_fail)])}
    for i, f in enumerate(FEATURES):
        out[f + "'"] = np.array([sum(row[STATE_INDEX[n]] for n in TRANSIENT
                                     if n.split("|")[i] == v) / cont for v in FEATURES[f]])
    return out


def dependencies(mdp) -> dict[str, set[str]]:
    """For each next-slice node, the slice-t variables (features and A) it changes with:
    vary one of them, keep the rest, compare."""
    q = {(s, a): _quantities(mdp, a, s) for s in TRANSIENT
         for a in AVAILABLE_ACTIONS[s.split("|")[0]] if a != "Terminate"}
    deps: dict[str, set[str]] = {k: set() for k in next(iter(q.values()))}
    for (s, a), here in q.items():
        parts = s.split("|")
        neighbours = [("A", (s, b)) for b in ACTIONS]
        for i, f in enumerate(FEATURES):
            for v in FEATURES[f]:
                neighbours.append((f, ("|".join([*parts[:i], v, *parts[i + 1:]]), a)))
        for var, key in neighbours:
            if key in q:
                for node, x in here.items():
                    if not np.allclose(x, q[key][node], atol=1e-12):
                        deps[node].add(var)
    return deps


def test_drawn_edges_are_the_factor_parents(paper_config):
    edges = edge_set(paper_config)
    for name, factor in paper_config.factors.items():
        child, _parents = factor_edges(paper_config)[name]
        expected = {"FS'" if p == "FS_next" else p for p in factor.parents}
        assert {p for p, c in edges if c == child} >= expected
    assert ("FS", "FS'") in edges and ("A", "FS'") in edges and ("BH", "BH'") in edges


def test_drawn_edges_equal_the_built_matrix_dependencies(paper_mdp, paper_config):
    """Every edge is a real dependency of the matrix the builder made, and every dependency is
    drawn (completion reads FS_{t+1}, so C depends on what FS_{t+1} depends on)."""
    edges = edge_set(paper_config)
    drawn = {}
    for node in ("FL", "C", "FS'", "MH'", "MM'", "BH'", "RM'"):
        direct = {p for p, c in edges if c == node}
        via = set().union(*({p for p, c in edges if c == d} for d in direct if d.endswith("'")))
        drawn[node] = {p for p in direct | via if not p.endswith("'")}
    assert drawn == dependencies(paper_mdp)


def test_rule_edges_name_the_builder_rules():
    assert {child for child, _, _ in RULE_EDGES} == {"FS'", "BH'", "T"}


def test_system_diagram_follows_the_executive():
    calls = executive_calls()
    assert calls["__call__"][:3] == ["self.observe", "self.policy.actions", "self.act"]
    assert "self.updater.update" in calls["observe"]
    assert {"self._terminate", "self._landpract", "self._landasap", "sim.set_plan"} <= set(
        calls["execute_action"])
    assert "parachute_descent" in calls["_terminate"]
    assert "plan_landasap" in calls["_landasap"]


@pytest.mark.parametrize("name", ["bayes_net.png", "ddn.png", "system_diagram.png"])
def test_figures_are_written(tmp_path_factory, name):
    folder = tmp_path_factory.getbasetemp() / "model_figures"
    if not (folder / name).exists():
        write_model_figures(folder)
    assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
