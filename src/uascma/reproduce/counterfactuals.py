"""Counterfactual runs of a ``uascma reproduce`` folder: one mechanism changed per run, and the
claims ledger decided on each (``uascma reproduce --out RUN --counterfactuals [FILE]``).

A *variant file* (TOML; the packaged default is ``src/uascma/configs/counterfactuals.toml``) lists
variants, each with a ``name`` (its folder), a one-line ``mechanism``, a ``why`` and exactly one
kind of change against the base run (the folder's run, or its first config's with
``--configs``)::

    [[variant]]
    name = "open-numbers"
    mechanism = "the open numbers of the model config, fitted"
    why = "..."
    config = "paper-fit"               # (a) another model config (a packaged name or a file)

    [[variant]]
    name = "rm-loss"
    mechanism = "..."
    why = "..."
    open_numbers = { "rm.noop.loss.P" = 0.02 }   # (a) open numbers set in the base's config

    [[variant]]
    name = "gnc-profile"
    mechanism = "..."
    why = "..."
    hifi_spec.hifi.profile = "uascma"  # (b) keys of the hifi (or tmat_spec: the tmat) campaign

    [[variant]]
    name = "sample-size"
    mechanism = "..."
    why = "..."
    runs_per_cell = 140                # (c) the sample size of the campaigns listed
    campaigns = ["hifi"]

``hifi_spec`` and ``tmat_spec`` take any key of a campaign spec (:data:`uascma.campaign.spec.
SCHEMA`) but ``name``, ``simulator`` and ``runs_per_cell`` (the sample size is its own kind),
checked against the spec's schema when the file is read (a misspelt key is one error naming
it); a variant may set both. They are merged into the base campaign's spec (tables key by key,
a list replaced whole), and the result is validated as a spec before anything runs.

:func:`run_counterfactuals` runs each variant into ``RUN/counterfactuals/NAME/``, only the steps
its change affects: a model config reruns both campaigns (new policies) and the case study; a
campaign's keys or its sample size rerun that campaign; what a variant does not change is the
base run's, linked (``tmat``, ``hifi``, ``case-study``, ``policies``: the solved policies are
shared, a campaign solves only those its spec needs anew). Each campaign resumes from its store
(a killed run loses and duplicates nothing), the case study from the folder's ``steps.json``.
Then the ledger is decided on the folder, and the claims x variants matrix
(:mod:`uascma.report.counterfactuals`) is written to ``RUN/counterfactuals/matrix.json`` and
``matrix.md``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uascma import schema
from uascma.campaign import run_campaign
from uascma.campaign.runner import check_configs
from uascma.campaign.spec import SCHEMA as SPEC_SCHEMA
from uascma.campaign.spec import SIMULATORS, CampaignSpec, parse_spec
from uascma.campaign.store import ResultStore, campaign_spec_of, open_existing, spec_cells
from uascma.claims.ledger import Ledger, evaluate_folder
from uascma.configio import packaged_config_path, read_toml
from uascma.errors import ConfigError, UascmaError
from uascma.io import atomic_write_json, atomic_write_text
from uascma.model.calibrate import to_toml
from uascma.model.config import (
    default_config_path,
    load_model_config,
    parse_model_config,
    resolve_config_path,
)
from uascma.model.open_params import PARAMETER_INDEX
from uascma.persist import atomic_symlink
from uascma.progress import ProgressCallback, relabel
from uascma.report.counterfactuals import (
    COUNTERFACTUALS,
    ORDER_FILE,
    build_matrix,
    matrix_markdown,
    variant_folders,
)
from uascma.report.inputs import record_run_inputs, run_inputs
from uascma.report.results import run_folders
from uascma.reproduce.manifest import read_manifest

#: the packaged default variant file
DEFAULT_VARIANTS = "counterfactuals.toml"
#: the kinds of change a variant makes
KINDS = ("config", "campaign", "sample-size")
#: the steps of a counterfactual run, in order (the ledger is decided after them)
CF_STEPS = ("tmat", "hifi", "case-study")
#: the spec keys a campaign override may not set: what the campaign is, and its sample size
_NOT_OVERRIDDEN = ("name", "simulator", "runs_per_cell")
#: spec keys holding a path, resolved against the variant file's folder
_PATH_KEYS = (("model_config",), ("observation_model",), ("hifi", "config"),
              ("hifi", "fault_config"), ("hifi", "landing_config"))
_NAME = re.compile(r"^[a-z0-9][a-z0-9._-]{0,63}$")


def _optional(field: schema.Field) -> schema.Field:
    """``field`` as an optional one; a table's fields too, recursively."""
    if isinstance(field, schema.Table):
        return dataclasses.replace(field, optional=True, fields={
            k: _optional(f) for k, f in field.fields.items()})
    return dataclasses.replace(field, optional=True)


def _override_schema(simulator: str) -> schema.Table:
    """The keys a variant may set in the ``simulator`` campaign's spec, every one optional."""
    other = "hifi" if simulator == "tmat" else "tmat"
    return schema.Table(doc=f"keys of the {simulator} campaign's spec", optional=True, fields={
        k: _optional(f) for k, f in SPEC_SCHEMA.fields.items()
        if k not in (*_NOT_OVERRIDDEN, other)})


def _check_open_number(name: str) -> str | None:
    if name not in PARAMETER_INDEX:
        return (f"unknown open parameter (expected one of: {', '.join(PARAMETER_INDEX)}; "
                "uascma.model.open_params)")
    return None


_VARIANT = schema.Table(fields={
    "name": schema.Str(doc="the variant's name: its folder RUN/counterfactuals/NAME",
                       nonempty=True),
    "mechanism": schema.Str(doc="the mechanism changed, in one line", nonempty=True),
    "why": schema.Str(doc="what in the paper or in our model it changes", nonempty=True),
    "config": schema.Str(doc="(a) a model config instead of the base's: a packaged name or a "
                         "file, relative to the variant file", nonempty=True, optional=True),
    "open_numbers": schema.Map(doc="(a) open numbers set in the base's model config",
                               value=schema.Num(unit="-"), keys=_check_open_number, min_len=1,
                               optional=True),
    "tmat_spec": _override_schema("tmat"),
    "hifi_spec": _override_schema("hifi"),
    "runs_per_cell": schema.Int(doc="(c) runs per cell of the campaigns listed", unit="-", ge=1,
                                le=10**7, optional=True),
    "campaigns": schema.List(doc="(c) the campaigns whose sample size changes", min_len=1,
                             max_len=2, unique=True, item=schema.Str(choices=SIMULATORS),
                             optional=True),
})

#: The schema of a variant file: a non-empty array of ``[[variant]]`` tables.
VARIANTS_SCHEMA = schema.Table(fields={
    "variant": schema.List(doc="the variants, each one change against the base run", min_len=1,
                           max_len=1000, item=_VARIANT),
})


@dataclass(frozen=True)
class Variant:
    """One counterfactual: a name, the mechanism it changes and why, and the change: ``config``
    (a model config file), ``open_numbers``, ``specs`` (``{simulator: partial spec mapping}``)
    or ``runs_per_cell`` with ``campaigns``."""

    name: str
    mechanism: str
    why: str
    kind: str
    config: str | None = None
    open_numbers: dict[str, float] | None = None
    specs: dict[str, dict[str, Any]] | None = None
    runs_per_cell: int | None = None
    campaigns: tuple[str, ...] = ()

    def change(self) -> dict[str, Any]:
        """The change, as the variant file says it (paths resolved)."""
        if self.config is not None:
            return {"config": self.config}
        if self.open_numbers is not None:
            return {"open_numbers": dict(self.open_numbers)}
        if self.specs is not None:
            return {f"{sim}_spec": dict(tab) for sim, tab in self.specs.items()}
        return {"runs_per_cell": self.runs_per_cell, "campaigns": list(self.campaigns)}

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: what ``variant.json`` holds."""
        return {"name": self.name, "mechanism": self.mechanism, "why": self.why,
                "kind": self.kind, "change": self.change()}


def default_variants_path() -> Path:
    """The packaged variant file (``src/uascma/configs/counterfactuals.toml``)."""
    return packaged_config_path(DEFAULT_VARIANTS)


def load_variants(path: str | Path | None = None) -> list[Variant]:
    """Read and validate a variant file (the packaged one when ``None``)."""
    path = Path(path) if path is not None else default_variants_path()
    return parse_variants(read_toml(path), path=str(path))


def parse_variants(data: Mapping[str, Any], *, path: str = "<variants>") -> list[Variant]:
    """Validate a parsed variant file (:data:`VARIANTS_SCHEMA`); one
    :class:`~uascma.errors.ConfigError` naming the file and the dotted key of the first
    problem."""
    d = schema.check(VARIANTS_SCHEMA, data, path)
    here = Path(path).parent
    out: list[Variant] = []
    seen: set[str] = set()
    for i, (v, raw) in enumerate(zip(d["variant"], data["variant"], strict=True)):
        where = f"variant[{i}]"

        def err(message: str, key: str, where: str = where) -> ConfigError:
            return ConfigError(message, key=schema.join(where, key), path=path)

        name = v["name"]
        if not _NAME.match(name):
            raise err(f"{name!r}: a variant's name is its folder: lower-case letters, digits, "
                      "'.', '_' and '-', starting with a letter or digit, at most 64", "name")
        if name in seen:
            raise err(f"{name!r} is the name of an earlier variant", "name")
        seen.add(name)
        for key in ("mechanism", "why"):
            if "\n" in v[key]:
                raise err("one line (no line break)", key)
        given = [k for k in ("config", "open_numbers", "tmat_spec", "hifi_spec",
                             "runs_per_cell") if v[k] is not None]
        kinds = {"config" if k in ("config", "open_numbers") else
                 "campaign" if k.endswith("_spec") else "sample-size" for k in given}
        if len(kinds) != 1 or {"config", "open_numbers"} <= set(given):
            what = ", ".join(given) or "none"
            raise err(f"a variant makes exactly one kind of change: config, open_numbers, "
                      f"tmat_spec and/or hifi_spec, or runs_per_cell (with campaigns); this one "
                      f"gives {what}", "")
        kind = kinds.pop()
        if (v["campaigns"] is not None) != (kind == "sample-size"):
            raise err("campaigns goes with runs_per_cell (the campaigns whose sample size "
                      "changes), and only with it", "campaigns" if v["campaigns"] else
                      "runs_per_cell")
        common = {"name": name, "mechanism": v["mechanism"], "why": v["why"], "kind": kind}
        if v["config"] is not None:
            config = _config_file(v["config"], here)
            try:
                load_model_config(config)
            except ConfigError as exc:  # the variant's key, then what is wrong with the file
                raise err(str(exc), "config") from None
            out.append(Variant(**common, config=config))
        elif v["open_numbers"] is not None:
            for key, value in v["open_numbers"].items():
                lo, hi = PARAMETER_INDEX[key].domain
                if not lo <= value <= hi:
                    raise err(f"must be in its domain [{lo:g}, {hi:g}], got {value!r}",
                              schema.join("open_numbers", key))
            out.append(Variant(**common, open_numbers=dict(v["open_numbers"])))
        elif kind == "campaign":
            specs = {sim: _resolved_paths(dict(raw[f"{sim}_spec"]), here)
                     for sim in SIMULATORS if v[f"{sim}_spec"] is not None}
            for sim, tab in specs.items():
                if not tab:
                    raise err("an empty table changes nothing", f"{sim}_spec")
            out.append(Variant(**common, specs=specs))
        else:
            out.append(Variant(**common, runs_per_cell=v["runs_per_cell"],
                               campaigns=tuple(v["campaigns"])))
    return out


def _config_file(value: str, here: Path) -> str:
    """A variant's model config: a file (relative to the variant file) as its absolute path, a
    packaged name as it is written."""
    near = here / value
    if not Path(value).is_absolute() and near.is_file():
        return str(near.resolve())
    path = resolve_config_path(value)
    return value if path != Path(value) or not path.exists() else str(path.resolve())


def _resolved_paths(tab: dict[str, Any], here: Path) -> dict[str, Any]:
    """A campaign override with its path keys resolved against the variant file's folder."""
    out = json.loads(json.dumps(tab))
    for keys in _PATH_KEYS:
        holder = out
        for k in keys[:-1]:
            holder = holder.get(k) if isinstance(holder.get(k), dict) else {}
        value = holder.get(keys[-1])
        if isinstance(value, str) and value and not Path(value).is_absolute():
            holder[keys[-1]] = str((here / value).resolve())
    return out


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` merged in: tables key by key, anything else replaced."""
    out = dict(base)
    for k, v in over.items():
        out[k] = (_merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping)
                  else v)
    return out


# -- the base run --------------------------------------------------------------------------------

@dataclass(frozen=True)
class Base:
    """The run the variants change: its folder, its campaigns' specs (read from their stores)
    and its model config file."""

    folder: Path
    specs: dict[str, CampaignSpec]
    config: Path
    case_study: bool


def base_run(run: str | Path) -> Base:
    """The base run of a reproduce folder (its first config's with ``--configs``): every
    campaign it holds must be finished, so that the variants are compared with whole
    campaigns."""
    run = Path(run)
    if not run.is_dir():
        raise UascmaError(f"{run}: no such folder (run `uascma reproduce --out {run}` first)")
    folder = run_folders(run)[0][1]
    specs: dict[str, CampaignSpec] = {}
    for sim in SIMULATORS:
        if not (folder / sim / ResultStore.FILE).exists():
            continue
        with open_existing(folder / sim) as store:
            spec = campaign_spec_of(store.meta())
            counts = store.counts()
        if spec is None:
            raise UascmaError(f"{folder / sim}: its store holds no campaign spec this code reads")
        short = [c for c in spec_cells(spec)
                 if counts.get(c, {}).get("runs", 0) < spec.runs_per_cell]
        if short:
            raise UascmaError(f"{folder / sim}: the base campaign is not finished ({len(short)} "
                              f"cells short of {spec.runs_per_cell} runs, e.g. {short[0]}); "
                              f"finish it first (`uascma reproduce --out {run}` resumes it)")
        specs[sim] = dataclasses.replace(spec, path=str(folder / sim / "spec.toml"))
    if not specs:
        raise UascmaError(f"{folder}: holds no campaign (no tmat/ or hifi/ store); run "
                          f"`uascma reproduce --out {run}` first")
    configs = {s.model_config for s in specs.values()}
    if len(configs) > 1:
        raise UascmaError(f"{folder}: its campaigns ran under different model configs "
                          f"({', '.join(sorted(map(str, configs)))})")
    config = configs.pop()
    return Base(folder, specs, Path(config) if config else default_config_path(),
                (folder / "case-study" / "flight.json").exists())


# -- one variant's plan ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Plan:
    """What a variant runs: the specs of the campaigns it reruns, its model config file (a
    written one for open numbers: ``config_text``), the steps it runs and the base parts it
    links."""

    variant: Variant
    folder: Path
    specs: dict[str, CampaignSpec]
    config: Path
    config_text: str | None
    steps: tuple[str, ...]
    linked: tuple[str, ...]


def plan_variant(variant: Variant, base: Base, root: Path) -> Plan:
    """The variant's plan against ``base``, every spec and config it makes validated (nothing
    is written)."""
    folder = root / variant.name
    config, text = base.config, None
    specs: dict[str, CampaignSpec] = {}
    where = f"variant {variant.name!r}"
    if variant.kind == "config":
        if variant.config is not None:
            config = resolve_config_path(variant.config).resolve()
        else:
            data = read_toml(base.config)
            from uascma.model.open_params import with_parameters

            data = with_parameters(data, variant.open_numbers or {})
            data["name"] = f"{data.get('name', base.config.stem)}+{variant.name}"
            data.pop("fit", None)  # the base's fit targets are not this config's
            text = to_toml(data)
            config = folder / "config.toml"
            parse_model_config(tomllib.loads(text), path=str(config))
        is_paper = config.resolve() == default_config_path().resolve()
        for sim, spec in base.specs.items():
            specs[sim] = dataclasses.replace(
                spec, model_config=None if is_paper else str(config.resolve()),
                name=f"{spec.name}+{variant.name}", path=str(folder / f"{sim}-spec.toml"))
        steps = (*specs, *(("case-study",) if base.case_study else ()))
    else:
        changes = (variant.specs or {}) if variant.kind == "campaign" else {
            sim: {"runs_per_cell": variant.runs_per_cell} for sim in variant.campaigns}
        for sim, over in changes.items():
            if sim not in base.specs:
                raise UascmaError(f"{where} changes the {sim} campaign, which the base run "
                                  f"{base.folder} does not hold")
            spec_path = folder / f"{sim}-spec.toml"
            data = _merge(base.specs[sim].to_mapping(), over)
            data["name"] = f"{base.specs[sim].name}+{variant.name}"
            try:
                spec = parse_spec(data, path=str(spec_path))
            except ConfigError as exc:
                raise UascmaError(f"{where}: {exc}") from None
            if spec.digest == dataclasses.replace(base.specs[sim], name=spec.name).digest:
                raise UascmaError(f"{where}: its {sim} campaign is the base run's (the keys it "
                                  "sets have the base's values): it would change nothing")
            try:
                check_configs(spec)  # plan names, simulator configs: an error before running
            except ConfigError as exc:
                raise UascmaError(f"{where}: {exc}") from None
            specs[sim] = spec
        steps = tuple(specs)
    linked: tuple[str, ...]
    linked = tuple(p for p in ("tmat", "hifi", "case-study") if p not in steps and (
        p in base.specs or (p == "case-study" and base.case_study)))
    if variant.kind != "config":
        linked = (*linked, "policies")
    return Plan(variant, folder, specs, config, text, steps, linked)


# -- running -----------------------------------------------------------------------------------

def run_counterfactuals(run: str | Path, variants: str | Path | Sequence[Variant] | None = None,
                        *, only: Sequence[str] | None = None, workers: int = 1,
                        scheduler: str | None = None, dask_local: int | None = None,
                        log: Callable[[str], None] = print,
                        progress: ProgressCallback | None = None
                        ) -> dict[str, Any]:
    """Run every variant (or those named in ``only``) against the base run of ``run``, decide
    the ledger on each, and write the matrix (``RUN/counterfactuals/matrix.json`` and
    ``.md``); returns the matrix.

    ``variants``: a variant file (default the packaged one) or the variants; ``log`` gets a line
    per variant and per step, with the step's time; ``progress`` (:mod:`uascma.progress`) as
    the campaigns' tasks finish (each event's ``step`` is ``NAME/tmat``, ``NAME/hifi``); the
    other arguments are :func:`uascma.campaign.run_campaign`'s. Every variant is planned and
    checked before anything runs.
    """
    listed = select_variants(variants, only)
    run = Path(run)
    base = base_run(run)
    root = run / COUNTERFACTUALS
    plans = [plan_variant(v, base, root) for v in listed]
    for p in plans:  # a folder made by another definition of the variant is refused
        _check_definition(p)
    root.mkdir(parents=True, exist_ok=True)
    order = [v["name"] for v, _ in variant_folders(run)]
    atomic_write_json(root / ORDER_FILE, {"variants": [
        *order, *[p.variant.name for p in plans if p.variant.name not in order]]})
    decided = {}
    for i, p in enumerate(plans, 1):
        log(f"variant {i}/{len(plans)} {p.variant.name} ({p.variant.kind}): "
            f"{p.variant.mechanism}; runs {', '.join(p.steps) or 'nothing'}"
            + (f", the base's {', '.join(p.linked)}" if p.linked else ""))
        t0 = time.perf_counter()
        decided[p.variant.name] = _run_plan(p, base, workers=workers, scheduler=scheduler,
                                            dask_local=dask_local, log=log, progress=progress)
        log(f"variant {i}/{len(plans)} {p.variant.name}: done in "
            f"{time.perf_counter() - t0:.0f} s")
    return write_matrix(run, decided)


def select_variants(variants: str | Path | Sequence[Variant] | None = None,
                    only: Sequence[str] | None = None) -> list[Variant]:
    """The variants of a file (default the packaged one), or those of ``only``; a name
    ``only`` gives that the file lacks is one error."""
    listed = (load_variants(variants) if variants is None or isinstance(variants, str | Path)
              else list(variants))
    if only:
        names = [v.name for v in listed]
        unknown = [n for n in only if n not in names]
        if unknown:
            raise UascmaError(f"--only {', '.join(unknown)}: no such variant (the file's: "
                              f"{', '.join(names)})")
        listed = [v for v in listed if v.name in only]
    return listed


def _check_definition(plan: Plan) -> None:
    doc = plan.folder / "variant.json"
    if not doc.exists():
        return
    try:
        old = json.loads(doc.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        old = None
    if old != plan.variant.as_dict():
        raise UascmaError(f"{plan.folder}: holds a run of another definition of the variant "
                          f"{plan.variant.name!r}; delete the folder to run this one, or give "
                          "the variant another name")


def _run_plan(p: Plan, base: Base, **run_options: Any) -> Ledger:
    """Run a variant's steps (each resumed) and decide its ledger (``claims.json``)."""
    log: Callable[[str], None] = run_options.pop("log")
    progress = run_options.pop("progress")
    p.folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(p.folder / "variant.json", p.variant.as_dict())
    if p.config_text is not None:
        atomic_write_text(p.config, p.config_text)
    # every campaign the folder's ledger reads, its own or the base's, has its spec here: the
    # inputs record hashes what the variant's numbers are computed from
    spec_files = {}
    for sim, base_spec in base.specs.items():
        spec = p.specs.get(sim, base_spec)
        spec_files[sim] = p.folder / f"{sim}-spec.toml"
        atomic_write_text(spec_files[sim], to_toml(spec.to_mapping()))
    for part in p.linked:
        _link(p.folder / part, base.folder / part)
    changed = record_run_inputs(p.folder, run_inputs([p.config.resolve()], spec_files))
    if changed:
        log(f"  {p.folder} was started by other code or configs (changed since: "
            f"{', '.join(changed)}); its results now mix both")
    manifest_path = p.folder / "steps.json"
    manifest = read_manifest(manifest_path)
    manifest.setdefault("steps", {})
    seconds: dict[str, float] = {}
    name = p.variant.name
    for j, step in enumerate(p.steps, 1):
        t0 = time.perf_counter()
        if step in ("tmat", "hifi"):
            spec = p.specs[step]
            log(f"  [{j}/{len(p.steps)}] {name}/{step}: campaign {spec.name!r} "
                f"({len(spec.policies)} policies x {len(spec.p_obs)} P_o x "
                f"{len(spec.batteries)} battery healths x {spec.runs_per_cell} runs)")
            run_campaign(spec, p.folder / step, policy_cache=p.folder, log=log,
                         progress=relabel(progress, f"{name}/{step}"),
                         **run_options)
        elif "case-study" not in manifest["steps"]:
            from uascma.campaign.case_study import run_drawn_case
            from uascma.report.case_study import write_case_figures

            log(f"  [{j}/{len(p.steps)}] {name}/case-study: the paper's spall, jam and "
                "LandPract flight (the reproduce step's seeded draw)")
            model_config = None if p.config.resolve() == default_config_path().resolve() \
                else p.config
            rec, mon, ex, mission = run_drawn_case(p.folder / "case-study", config=model_config)
            write_case_figures(rec, mon, ex, mission, p.folder / "case-study")
        seconds[step] = round(time.perf_counter() - t0, 1)
        manifest["steps"].setdefault(step, {"seconds": seconds[step]})
        atomic_write_json(manifest_path, manifest)
        log(f"  [{j}/{len(p.steps)}] {name}/{step}: done in {seconds[step]:.0f} s")
    t0 = time.perf_counter()
    ledger = evaluate_folder(p.folder, model=name)
    atomic_write_json(p.folder / "claims.json", ledger.as_json())
    log(f"  {name}/ledger: decided in {time.perf_counter() - t0:.0f} s ("
        + ", ".join(f"{n} {v}" for v, n in ledger.counts().items()) + ")")
    return ledger


def _link(link: Path, target: Path) -> None:
    """``link`` -> ``target`` (relative), made once; a link elsewhere or a real folder is an
    error."""
    rel = Path(os.path.relpath(target, link.parent))
    if link.is_symlink():
        if Path(os.readlink(link)) == rel:
            return
        raise UascmaError(f"{link}: links to {os.readlink(link)}, not to the base's {target}")
    if link.exists():
        raise UascmaError(f"{link}: a folder of its own where the variant uses the base run's "
                          f"{target.name}; delete it")
    if not target.exists():
        target.mkdir(parents=True)  # the base's solved policies, as yet none
    atomic_symlink(link, rel)


def write_matrix(run: str | Path, decided: Mapping[str, Ledger] | None = None
                 ) -> dict[str, Any]:
    """The claims x variants matrix of a reproduce folder's counterfactual runs, written to
    ``RUN/counterfactuals/matrix.json`` and ``matrix.md``: the ledgers of ``decided`` (by
    variant name), every other one decided now on its stores."""
    run = Path(run)
    base = base_run(run)
    decided = decided or {}
    matrix = build_matrix(evaluate_folder(base.folder), [
        (doc, decided.get(doc["name"]) or evaluate_folder(folder, model=doc["name"]))
        for doc, folder in variant_folders(run)])
    root = run / COUNTERFACTUALS
    atomic_write_json(root / "matrix.json", matrix)
    atomic_write_text(root / "matrix.md", matrix_markdown(matrix, "#"))
    return matrix


__all__ = ["CF_STEPS", "DEFAULT_VARIANTS", "KINDS", "VARIANTS_SCHEMA", "Base", "Plan", "Variant",
           "base_run", "default_variants_path", "load_variants", "parse_variants",
           "plan_variant", "run_counterfactuals", "select_variants", "write_matrix"]
