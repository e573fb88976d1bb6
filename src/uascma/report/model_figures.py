"""The paper's structure figures drawn from the code: the Bayes net of the state factors
(fig:BayesNet), the decomposed DDN (fig:DecompDDN) and the system diagram (fig:systemDiag).

The two networks are read from a model config's factors (:func:`factor_edges`): each factor's
parents as the config validated them (:data:`uascma.model.config.FACTOR_SPECS`) and its child,
the state feature whose domain is the factor's child domain, or, for an event factor, the end
state the MDP builder (:func:`uascma.model.mdp._flight_step`) sends its probability to. The
flight status and the battery health move by the builder's own rules (``NEXT_FLIGHT_STATUS``,
the battery is constant in a flight), drawn as such. The system diagram is read from the
executive's source (:func:`executive_calls`): what :class:`uascma.cma.executive.CMAExecutive` calls
each second, found by walking its methods' syntax trees, so neither picture can drift from the
code. Figures are :class:`matplotlib.figure.Figure` objects (no global figure state, no backend
switch).
"""

from __future__ import annotations

import ast
import inspect
import textwrap
from collections.abc import Sequence
from pathlib import Path

from uascma.cma.executive import CMAExecutive
from uascma.io import save_figure as _save_figure
from uascma.model.config import load_model_config
from uascma.model.states import FEATURES

#: where the MDP builder sends an event factor's probability
EVENT_CHILDREN: dict[str, str] = {"completion": "C", "control_failure": "FL",
                                  "energy_failure": "FL"}
#: variables the builder moves by rule, not by a factor: (child, parents, rule)
RULE_EDGES: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("FS'", ("FS", "A"), "NEXT_FLIGHT_STATUS"),
    ("BH'", ("BH",), "constant in a flight"),
    ("T", ("A",), "Terminate"),
)


def _node(parent: str) -> str:
    """A factor parent's node: ``FS_next`` is the next flight status; the rest are slice t."""
    return "FS'" if parent == "FS_next" else parent


def factor_child(factor) -> str:
    """The node a factor's table gives the distribution (or event probability) of."""
    if factor.is_event:
        return EVENT_CHILDREN[factor.name]
    matches = [f for f, values in FEATURES.items() if tuple(values) == factor.child_values]
    if len(matches) != 1:
        raise ValueError(f"factor {factor.name}: child domain {factor.child_values} matches "
                         f"{matches or 'no feature'}")
    return matches[0] + "'"


def factor_edges(config=None) -> dict[str, tuple[str, tuple[str, ...]]]:
    """``{factor name: (child node, parent nodes)}`` of a model config (the paper's when
    ``None``); nodes of slice t+1 carry a prime."""

    config = load_model_config() if config is None else config
    return {name: (factor_child(f), tuple(_node(p) for p in f.parents))
            for name, f in config.factors.items()}


def edge_set(config=None) -> set[tuple[str, str]]:
    """Every (parent, child) edge drawn in the Bayes net: the factors' and the rules'."""
    edges = {(p, child) for child, parents in factor_edges(config).values() for p in parents}
    edges |= {(p, child) for child, parents, _ in RULE_EDGES for p in parents}
    return edges


# -- drawing ----------------------------------------------------------------------------------

_COLOURS = {"state": "#dbe9f6", "next": "#fde7c8", "action": "#e3d7f0", "end": "#f4cccc"}


def _kind(node: str) -> str:
    if node == "A":
        return "action"
    if node in ("C", "FL", "T"):
        return "end"
    return "next" if node.endswith("'") else "state"


def _draw_graph(ax, positions: dict[str, tuple[float, float]],
                edges: Sequence[tuple[str, str, str]], title: str) -> None:
    """Nodes as rounded boxes, edges as arrows."""
    for parent, child, _ in edges:
        (x0, y0), (x1, y1) = positions[parent], positions[child]
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0),
                    arrowprops=dict(arrowstyle="-|>", color="#555", lw=0.9, shrinkA=16,
                                    shrinkB=16, connectionstyle="arc3,rad=0.08"))
    for node, (x, y) in positions.items():
        ax.text(x, y, node.replace("'", "$_{t+1}$") if node.endswith("'") else
                (node + "$_t$" if _kind(node) in ("state", "action") else node),
                ha="center", va="center", fontsize=10,
                bbox=dict(boxstyle="round,pad=0.45", fc=_COLOURS[_kind(node)], ec="#333"))
    ax.set_title(title, fontsize=10)
    ax.set_axis_off()
    xs = [p[0] for p in positions.values()]
    ys = [p[1] for p in positions.values()]
    ax.set_xlim(min(xs) - 0.8, max(xs) + 0.8)
    ax.set_ylim(min(ys) - 0.8, max(ys) + 0.8)


def _labelled_edges(config) -> list[tuple[str, str, str]]:
    out = [(p, child, name) for name, (child, parents) in factor_edges(config).items()
           for p in parents]
    out += [(p, child, rule) for child, parents, rule in RULE_EDGES for p in parents]
    return out


def bayes_net_figure(config=None):
    """fig:BayesNet: the two-slice network of the CMA MDP's state factors, action and end
    states, every edge from :func:`edge_set`."""
    from matplotlib.figure import Figure

    feats = list(FEATURES)
    pos: dict[str, tuple[float, float]] = {}
    for i, f in enumerate(feats):
        pos[f] = (0.0, -1.2 * i)
        pos[f + "'"] = (4.0, -1.2 * i)
    pos["A"] = (2.0, 1.4)
    pos["C"], pos["FL"], pos["T"] = (6.6, -0.6), (6.6, -2.4), (6.6, -4.2)
    fig = Figure(figsize=(9.0, 6.4))
    ax = fig.add_subplot()
    _draw_graph(ax, pos, _labelled_edges(config), "CMA MDP: state factors at t and t+1, the "
                "action, the end states (edges: the config's factor parents)")
    return fig


def ddn_figure(config=None):
    """fig:DecompDDN: one panel per group of children, (a) battery health and reachability
    margin, (b) motor health and motor margin, (c) completion, (d) failure."""
    from matplotlib.figure import Figure

    groups = (("(a) Battery health and reachability margin", ("BH'", "RM'")),
              ("(b) Motor health and motor margin", ("MH'", "MM'")),
              ("(c) Completion", ("C", "FS'")),
              ("(d) Failure", ("FL",)))
    edges = _labelled_edges(config)
    fig = Figure(figsize=(11.0, 8.0))
    for k, (title, children) in enumerate(groups):
        ax = fig.add_subplot(2, 2, k + 1)
        mine = [e for e in edges if e[1] in children]
        if "C" in children:  # completion reads FS_{t+1}: draw what moves FS too
            mine += [e for e in edges if e[1] == "FS'" and e not in mine]
        parents = sorted({p for p, _, _ in mine if p not in children},
                         key=lambda n: (n == "A", list(FEATURES).index(n.rstrip("'"))
                                        if n.rstrip("'") in FEATURES else 9))
        pos = {p: (0.0, -1.1 * i) for i, p in enumerate(parents)}
        kids = [c for c in children if any(e[1] == c for e in mine)]
        for j, c in enumerate(kids):
            pos[c] = (3.0, -1.1 * j - 0.5 * (len(parents) - len(kids)))
        _draw_graph(ax, pos, mine, title)
        labels: dict[tuple[str, str], list[str]] = {}
        for p, c, label in mine:  # one label per arrow: the factors (or rule) behind it
            labels.setdefault((p, c), []).append(label)
        for (p, c), names in labels.items():
            (x0, y0), (x1, y1) = pos[p], pos[c]
            ax.text(0.35 * x0 + 0.65 * x1, 0.35 * y0 + 0.65 * y1 + 0.12, ", ".join(names),
                    fontsize=6.5, color="#666", ha="center")
    fig.suptitle("Decomposed DDN of the transition model (from the config's factors)")
    fig.tight_layout()
    return fig


# -- the executive's loop ---------------------------------------------------------------------

def _calls(fn) -> list[str]:
    """The calls a function's body makes, in source order, as dotted names (``self.act``,
    ``self.updater.update``, ``parachute_descent``)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    out = []

    def name(node) -> str | None:
        if isinstance(node, ast.Name):
            return node.id
        if isinstance(node, ast.Attribute):
            base = name(node.value)
            return None if base is None else f"{base}.{node.attr}"
        return None

    # a local bound to one of several callables (``fn = self.a if ... else self.b``) calls each
    aliases: dict[str, list[str]] = {}
    for node in ast.walk(tree):
        if (isinstance(node, ast.Assign) and len(node.targets) == 1
                and isinstance(node.targets[0], ast.Name) and isinstance(node.value, ast.IfExp)):
            options = [name(v) for v in (node.value.body, node.value.orelse)]
            named = [o for o in options if o]
            if len(named) == len(options):
                aliases[node.targets[0].id] = named
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            n = name(node.func)
            for target in aliases.get(n, [n]) if n is not None else []:
                out.append((node.lineno, node.col_offset, target))
    return [n for _, _, n in sorted(out)]


#: calls of no interest in the diagram (bookkeeping, numpy, builtins)
_NOISE = ("time.", "np.", "math.", "int", "float", "str", "len", "max", "min", "round",
          "bool", "abs", "isinstance", "getattr", "dict", "list", "super", "range", "sorted",
          "self.timings_s", "self.decisions", "sim.events", "self._failed_at", "RuntimeError",
          "Decision", "PendingDecision", "Trajectory", "STATE_NAMES", "OBSERVATION_NAMES",
          "extra", "np", "self._site_info", "ACTIONS", "self.policy_rng")


def executive_calls() -> dict[str, list[str]]:
    """``{method: [calls]}`` reachable from :meth:`CMAExecutive.__call__`, following the
    executive's own methods (``self.x``) and listing every other call once per method."""

    graph: dict[str, list[str]] = {}
    todo = ["__call__"]
    while todo:
        m = todo.pop(0)
        if m in graph:
            continue
        calls = []
        for c in _calls(getattr(CMAExecutive, m)):
            if c.startswith(_NOISE) or c in calls:
                continue
            calls.append(c)
            if c.startswith("self.") and c.count(".") == 1 and hasattr(CMAExecutive, c[5:]):
                todo.append(c[5:])
        graph[m] = calls
    return graph


def system_figure():
    """fig:systemDiag: the flight loop (GNC at 200 Hz, hooks each second) and what the CMA
    executive calls each second, read from its source (:func:`executive_calls`)."""
    from matplotlib.figure import Figure

    graph = executive_calls()
    fig = Figure(figsize=(12.0, 7.5))
    ax = fig.add_subplot()
    ax.set_axis_off()
    # the methods as columns: depth from __call__
    depth = {"__call__": 0}
    for m, calls in graph.items():
        for c in calls:
            if c.startswith("self.") and c[5:] in graph:
                depth.setdefault(c[5:], depth[m] + 1)
    cols: dict[int, list[str]] = {}
    for m in graph:
        cols.setdefault(depth.get(m, 1), []).append(m)
    pos = {}
    for d, ms in cols.items():
        for i, m in enumerate(ms):
            pos[m] = (1.0 + 3.0 * d, -2.2 * i)
    for m, (x, y) in pos.items():
        ext = [c for c in graph[m] if not (c.startswith("self.") and c[5:] in graph)]
        label = f"CMAExecutive.{m}" + "".join(f"\n  {c}()" for c in ext)
        ax.text(x, y, label, ha="left", va="top", fontsize=7.5, family="monospace",
                bbox=dict(boxstyle="round,pad=0.4", fc="#eef3f8", ec="#345"))
        for c in graph[m]:
            if c.startswith("self.") and c[5:] in pos:
                x1, y1 = pos[c[5:]]
                ax.annotate("", xy=(x1 - 0.05, y1 - 0.15), xytext=(x + 2.0, y - 0.15),
                            arrowprops=dict(arrowstyle="-|>", color="#345", lw=0.8))
    ys = [p[1] for p in pos.values()]
    top = max(ys) + 2.2
    loop = ("FlightSim (GNC 200 Hz: guidance, allocation, motors, battery) -> every 1 s the hooks "
            "in order: FaultMonitor (spall, RUL, IMM jam detection, the abstraction: true state "
            "and observation) then CMAExecutive.__call__ -> the plan it sets (set_plan) or the "
            "parachute (terminate) goes back to the GNC")
    ax.text(0.8, top, textwrap.fill(loop, 120), fontsize=9, va="bottom",
            bbox=dict(boxstyle="round,pad=0.5", fc="#fff4dc", ec="#a60"))
    xs = [p[0] for p in pos.values()]
    ax.set_xlim(0.5, max(xs) + 3.5)
    ax.set_ylim(min(ys) - 3.2, top + 1.4)
    ax.set_title("System diagram: the CMA executive's loop each second (calls read from "
                 "uascma.cma.executive)", fontsize=10)
    return fig


def save_figure(fig, path: str | Path) -> Path:
    """Write a Figure atomically (format from the suffix; :func:`uascma.io.save_figure`)."""
    return _save_figure(fig, path, dpi=110)


#: the files of :func:`write_model_figures`, relative to its folder
MODEL_FIGURES = ("bayes_net.png", "ddn.png", "system_diagram.png")


def write_model_figures(folder: str | Path, config=None) -> list[Path]:
    """Draw the three structure figures into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    figs = (bayes_net_figure(config), ddn_figure(config), system_figure())
    return [save_figure(f, folder / name) for f, name in zip(figs, MODEL_FIGURES, strict=True)]


__all__ = ["EVENT_CHILDREN", "MODEL_FIGURES", "RULE_EDGES", "bayes_net_figure", "ddn_figure",
           "edge_set", "executive_calls", "factor_child", "factor_edges", "save_figure",
           "system_figure", "write_model_figures"]
