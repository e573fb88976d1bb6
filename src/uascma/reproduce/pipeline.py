"""``uascma reproduce``: the paper's results end to end, into one folder.

The steps, in order (each can be resumed: a killed run picks up where it stopped)::

    DIR/mdp/          the CMA MDP solved by value iteration: policy.json, policy.txt (the table
                      ``uascma solve mdp`` prints), sensitivity.png, explain.json (Q-values in
                      N|NF|MM0|G|RM0, the paper's one-state figure)
    DIR/policies/     the POMDP policies (SARSOP), solved once, used by both campaigns
    DIR/tmat/         the transition-matrix campaign and its report
    DIR/hifi/         the high-fidelity campaign and its report
    DIR/case-study/   the paper's case study (the seeded draw of configs/case-study.toml):
                      flight.json, the flight's files and figures
    DIR/model/        the Bayes net, the decomposed DDN and the system diagram, drawn from the
                      config's factors and the executive's source (report step)
    DIR/claims.json   the claims ledger: every finding of the paper, decided (report step)
    DIR/report.html   the index: every figure under the label and caption of the paper's figure, the
    DIR/summary.md    transition-matrix vs high-fidelity table, the campaign specs

``quick`` uses ``configs/quick-tmat.toml`` and ``configs/quick-hifi.toml`` (1000 runs per cell,
3 flights per cell, SARSOP to precision 1e-2 or 20 s); the full run the paper's sizes,
``configs/paper-tmat.toml`` (5000 runs per cell) and ``configs/paper-hifi.toml`` (35 flights per
cell). ``DIR/steps.json`` records the steps finished; the campaigns resume from their stores.
``DIR/inputs.json`` records, when the run starts, the digest of every input its numbers are
computed from (:mod:`uascma.report.inputs`): the published page is made only from a folder whose
digest is the code's.

``config`` runs every step under another model config (``paper-fit``, a file): the MDP, the
campaigns' policies, the case study and the claims. :func:`reproduce_configs` runs several, each
into its own folder ``DIR/<name>/`` (listed in ``DIR/configs.json``), which
``python -m uascma.report.results DIR docs`` publishes together.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

from uascma.campaign import load_spec, run_campaign
from uascma.configio import packaged_config_path
from uascma.errors import UascmaError
from uascma.io import atomic_write_json, atomic_write_text
from uascma.model.config import default_config_path, load_model_config, resolve_config_path
from uascma.model.mdp import load_cma_mdp
from uascma.pomdp.mdpsolvers import ValueIteration, explain_state
from uascma.progress import ProgressCallback, relabel
from uascma.report.campaign import make_report
from uascma.report.inputs import PUBLISH_TIME_PARTS, record_run_inputs, run_inputs
from uascma.report.mdp import policy_document, policy_table, sensitivity_figure
from uascma.report.results import CONFIGS_FILE, run_folders
from uascma.reproduce.manifest import read_manifest

STEPS = ("mdp", "tmat", "hifi", "case-study", "report")
#: the campaign specs of each mode (in ``uascma/configs/campaigns``, linked as ``configs/``)
SPECS = {True: {"tmat": "quick-tmat.toml", "hifi": "quick-hifi.toml"},
         False: {"tmat": "paper-tmat.toml", "hifi": "paper-hifi.toml"}}
#: the state whose Q-values the paper plots ("Optimal action executed from S_t")
EXPLAINED_STATE = "N|NF|MM0|G|RM0"


def campaign_spec_path(name: str) -> Path:
    """A packaged campaign spec (``quick-hifi.toml``, ...)."""
    return packaged_config_path(f"campaigns/{name}")


def reproduce(out: str | Path, *, quick: bool = False, workers: int = 1,
              scheduler: str | None = None, dask_local: int | None = None,
              log: Callable[[str], None] = print,
              progress: ProgressCallback | None = None,
              specs: dict[str, str | Path] | None = None,
              config: str | Path | None = None) -> Path:
    """Run every step into ``out``; returns the path of ``report.html``.

    ``workers``, ``scheduler``, ``dask_local``: how the campaigns run
    (:func:`uascma.campaign.run_campaign`); ``log`` gets one line per step; ``progress``
    (:mod:`uascma.progress`) is called as the campaigns' tasks finish, each event's ``step`` the
    reproduce step's name (``tmat``, ``hifi``); ``specs``: campaign spec files
    to use instead of the packaged ones (keys ``tmat``, ``hifi``; their simulators must match);
    ``config``: the model config of every step (a packaged name or a file; default the paper's,
    or the one a spec names for its campaign).
    """

    model_config = None
    if config is not None:
        model_config = resolve_config_path(config)
        load_model_config(model_config)  # a bad config is one error before anything runs
    campaigns = {}
    for step in ("tmat", "hifi"):  # every spec is checked before anything runs
        spec = load_spec((specs or {}).get(step) or campaign_spec_path(SPECS[quick][step]))
        if spec.simulator != step:
            raise UascmaError(f"{spec.path}: the {step} step needs a {step!r} campaign spec, "
                              f"not a {spec.simulator!r} one")
        if model_config is not None:
            # the paper's stays None, so a folder started without --configs resumes with it
            spec = dataclasses.replace(spec, model_config=None if model_config.resolve()
                                       == default_config_path().resolve()
                                       else str(model_config.resolve()))
        campaigns[step] = spec
    used = [model_config or default_config_path(),
            *(Path(s.model_config) for s in campaigns.values() if s.model_config)]
    label = (model_config or default_config_path()).stem
    inputs = run_inputs(list(dict.fromkeys(p.resolve() for p in used)),
                        {step: spec.path for step, spec in campaigns.items()})
    out = Path(out)
    if (out / CONFIGS_FILE).exists():
        raise UascmaError(f"{out} holds a reproduction of the configs "
                          f"{', '.join(name for name, _ in run_folders(out))}, each in its "
                          f"folder; use another --out folder for a reproduction of {label}")
    out.mkdir(parents=True, exist_ok=True)
    manifest_path = out / "steps.json"
    manifest: dict[str, Any] = read_manifest(manifest_path)
    mode = "quick" if quick else "full"
    if manifest.get("mode", mode) != mode:
        raise UascmaError(f"{out} holds a {manifest['mode']} reproduction; use another --out "
                          f"folder for the {mode} one")
    if manifest.get("config", label) != label:
        raise UascmaError(f"{out} holds a reproduction under {manifest['config']}; use another "
                          f"--out folder for the one under {label}")
    manifest["mode"] = mode
    manifest["config"] = label
    manifest.setdefault("steps", {})
    changed = [p for p in record_run_inputs(out, inputs) if p not in PUBLISH_TIME_PARTS]
    if changed:
        log(f"{out} was started by other code or configs (changed since: {', '.join(changed)}); "
            "its results now mix both and it will not be published (start a new --out folder "
            "for a publishable run)")

    def finish(step: str, started: float, **info: Any) -> None:
        manifest["steps"][step] = {"seconds": round(time.perf_counter() - started, 1), **info}
        atomic_write_json(manifest_path, manifest)
        log(f"[{STEPS.index(step) + 1}/{len(STEPS)}] {step}: done in "
            f"{manifest['steps'][step]['seconds']:.0f} s")

    t0 = time.perf_counter()
    if "mdp" not in manifest["steps"]:
        log(f"[1/{len(STEPS)}] mdp: solving the CMA MDP")
        finish("mdp", t0, **solve_mdp_step(out / "mdp", config=model_config))
    sims: tuple[Literal["tmat", "hifi"], ...] = ("tmat", "hifi")
    for step in sims:
        t0 = time.perf_counter()
        spec = campaigns[step]
        log(f"[{STEPS.index(step) + 1}/{len(STEPS)}] {step}: campaign {spec.name!r} "
            f"({len(spec.policies)} policies x {len(spec.p_obs)} P_o x {len(spec.batteries)} "
            f"battery healths x {spec.runs_per_cell} runs)")
        counts = run_campaign(
            spec, out / step, workers=workers, scheduler=scheduler, dask_local=dask_local,
            policy_cache=out, log=log,
            progress=relabel(progress, step))
        if counts["run"] or step not in manifest["steps"]:
            finish(step, t0, spec=spec.name, tasks=counts["tasks"])
    t0 = time.perf_counter()
    if "case-study" not in manifest["steps"]:
        from uascma.campaign.case_study import run_drawn_case
        from uascma.report.case_study import write_case_figures

        log(f"[4/{len(STEPS)}] case-study: the paper's spall, jam and LandPract flight "
            "(the seeded draw of configs/case-study.toml)")
        rec, mon, ex, mission = run_drawn_case(out / "case-study", config=model_config)
        write_case_figures(rec, mon, ex, mission, out / "case-study")
        finish("case-study", t0, exit_status=rec.exit_status.value,
               flight_time_s=round(rec.flight_time_s, 1))
    t0 = time.perf_counter()
    from uascma.reproduce.index import write_index

    log(f"[5/{len(STEPS)}] report: figures, tables, report.html")
    for step in ("tmat", "hifi"):
        make_report(out / step)
    page = write_index(out, quick=quick)
    finish("report", t0)
    return page


def reproduce_configs(out: str | Path, configs: Sequence[str | Path], **kwargs: Any
                      ) -> list[Path]:
    """:func:`reproduce` under each of ``configs``: one config into ``out`` itself, several each
    into ``out/<name>/`` (``name`` the config's file name without ``.toml``; the names listed in
    ``out/configs.json``). ``kwargs`` go to :func:`reproduce`; returns the ``report.html``
    paths."""

    if len(configs) == 1:
        return [reproduce(out, config=configs[0], **kwargs)]
    names = [resolve_config_path(c).stem for c in configs]
    if len(set(names)) != len(names):
        raise UascmaError(f"configs {', '.join(map(str, configs))}: two have the name of one "
                          "folder; give each config once, with distinct file names")
    for c in configs:  # every config is checked before anything runs
        load_model_config(resolve_config_path(c))
    out = Path(out)
    if (out / "steps.json").exists():
        raise UascmaError(f"{out} holds a reproduction of one config; use another --out folder "
                          f"for one of {', '.join(names)}")
    if (out / CONFIGS_FILE).exists():
        held = [name for name, _ in run_folders(out)]
        if held != names:
            raise UascmaError(f"{out} holds a reproduction of the configs {', '.join(held)}; "
                              f"use another --out folder for {', '.join(names)}")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / CONFIGS_FILE, {"configs": names})
    pages = []
    log = kwargs.get("log", print)
    for i, (name, config) in enumerate(zip(names, configs, strict=True)):
        log(f"config {i + 1}/{len(names)}: {name} into {out / name}")
        pages.append(reproduce(out / name, config=config, **kwargs))
    return pages


def solve_mdp_step(folder: Path, config: str | Path | None = None) -> dict[str, Any]:
    """Solve the MDP of ``config`` (default the paper's); write ``policy.json``,
    ``policy.txt``, ``sensitivity.png`` and ``explain.json`` into ``folder``."""

    folder.mkdir(parents=True, exist_ok=True)
    mdp = load_cma_mdp(config)
    policy, info = ValueIteration().solve_info(mdp)
    atomic_write_json(folder / "policy.json", policy_document(mdp, policy, info))
    atomic_write_text(folder / "policy.txt", policy_table(policy))
    sensitivity_figure(policy, folder / "sensitivity.png")
    atomic_write_json(folder / "explain.json",
                      {"state": EXPLAINED_STATE,
                       "q_values": explain_state(policy, mdp.available, EXPLAINED_STATE)})
    return {"iterations": info.iterations, "bellman_residual": info.bellman_residual}


__all__ = ["SPECS", "STEPS", "campaign_spec_path", "reproduce", "reproduce_configs",
           "solve_mdp_step"]
