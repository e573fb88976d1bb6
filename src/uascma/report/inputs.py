"""The inputs of the published results, hashed: what a ``uascma reproduce`` run computes its
numbers from, so that a page published from a run can say what made it and a test can tell when
the code or a config has changed since (``tests/test_published_results.py``).

:func:`run_inputs` gives the digest and its parts (``{part: sha256}``) for one recipe (the model
configs and the campaign specs of a run); :func:`published_inputs` the recipe of the published
page (``paper.toml`` and ``paper-fit.toml``, the paper-size specs). The parts are listed in
:func:`run_inputs`'s docstring and in ``docs/reproducibility.md`` ("The published results'
inputs").

Everything is read from the installed package's folder (``importlib.resources``): the
repository's ``configs/`` is a link to ``src/uascma/configs/campaigns``, the folder the pipeline
reads its specs from, so a git checkout and an installed wheel give the same digest.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from uascma.configio import packaged_config_path, read_toml
from uascma.errors import ModelFileError, UascmaError
from uascma.io import MAX_DOCUMENT_BYTES, atomic_write_json, file_sha256, read_json
from uascma.persist import hasher, json_digest

#: The packages whose every ``.py`` file computes a published number (one part each,
#: ``code:<package>``): the decision model, the generic solvers, the policies, both simulators,
#: the CMA, the campaigns and the claims.
CODE_PACKAGES: tuple[str, ...] = ("model", "pomdp", "policies", "tmat", "hifi", "cma",
                                  "campaign", "claims")
#: Single modules the numbers depend on (one part each, ``code:<path>``): the package's import
#: (it caps NumPy's CPU dispatch), the numerics, the compiled-or-interpreted switch and the
#: kernels compiled from the simulator, the config readers and their schema, the defaults of
#: ``names``, the environment variables read, the readers and writers of every file and the
#: caches' keys (``persist.py``), the random streams, the checks of numbers and sizes, the
#: comparison table of the page and the reproduction's steps (with the manifest of those
#: finished).
CODE_MODULES: tuple[str, ...] = ("__init__.py", "aot.py", "compiled.py", "configio.py",
                                 "envvars.py", "io.py", "jitcache.py", "metrics.py", "names.py",
                                 "numerics.py", "persist.py", "protocols.py", "readings.py",
                                 "schema.py", "streams.py", "validate.py", "report/compare.py",
                                 "reproduce/pipeline.py", "reproduce/manifest.py")
#: The module of the observation model (its own part, ``observation-model``, with any learned
#: model a spec names; not in ``code:model``).
OBSERVATION_MODULE = "model/observations.py"
#: What the pipeline imports but is not hashed: it makes pages and messages, not numbers
#: (``tests/test_published_results.py`` checks that every other module the pipeline imports is
#: hashed). Besides these, nothing of ``cli/``, ``mavlink/``, ``envs/``, ``analysis/`` (the fit
#: and robustness studies: the fit's outcome is ``paper-fit.toml``, which is hashed) or the
#: docs is read.
NOT_HASHED: tuple[str, ...] = ("errors.py", "lock.py", "report/__init__.py",
                               "report/campaign.py", "report/case_study.py",
                               "report/counterfactuals.py", "report/faults.py",
                               "report/flight.py", "report/inputs.py", "report/landing.py",
                               "report/mdp.py", "report/model_figures.py",
                               "report/paper_figures.py", "report/results.py", "report/tmat.py",
                               "reproduce/__init__.py", "reproduce/index.py", "progress.py")
#: The simulator's configs, packaged (``configs/``): a hifi spec's ``[hifi]`` keys name others
SIMULATOR_CONFIGS: dict[str, str] = {"config": "hifi.toml", "airframe": "hexacopter.toml",
                                     "fault_config": "faults.toml",
                                     "landing_config": "landing.toml"}
#: The simulator's map and mission data (``hifi/world/data``; the attribution is not data)
WORLD_DATA = "hifi/world/data"
#: The model configs of the published page, in the order it shows their ledgers
PUBLISHED_CONFIGS: tuple[str, ...] = ("paper", "paper-fit")
#: The campaign specs of the published page (packaged, ``configs/``)
PUBLISHED_SPECS: dict[str, str] = {"tmat": "paper-tmat.toml", "hifi": "paper-hifi.toml"}
#: The parts whose code runs when the page is published, not when the run is made: the claims
#: ledger and the comparison table are computed from the run's stores by the publishing code, so
#: a run is still publishable when only these changed (the page is then republished from it)
PUBLISH_TIME_PARTS: tuple[str, ...] = ("code:claims", "code:report/compare.py")
#: How a packaged spec is named in a recipe (a spec that is not packaged: its absolute path)
PACKAGED = "packaged:"


def package_root() -> Path:
    """The folder of the installed ``uascma`` package (``src/uascma`` in a checkout)."""
    return Path(str(resources.files("uascma")))


@dataclass(frozen=True)
class Inputs:
    """The digest of a recipe's inputs and its parts (``{part: sha256}``)."""

    parts: dict[str, str]
    configs: tuple[str, ...]
    specs: dict[str, str]
    files: dict[str, list[str]] = field(default_factory=dict, compare=False)

    @property
    def digest(self) -> str:
        """SHA-256 of the parts (sorted by name)."""
        return digest_of(self.parts)

    def as_json(self) -> dict[str, Any]:
        """What ``inputs.json`` holds: the digest, the parts and the recipe."""
        return {"digest": self.digest, "parts": dict(sorted(self.parts.items())),
                "configs": list(self.configs), "specs": dict(self.specs)}


def digest_of(parts: Mapping[str, str]) -> str:
    """The digest of a ``{part: sha256}`` breakdown."""
    return json_digest(dict(parts))


def changed_parts(old: Mapping[str, str], new: Mapping[str, str]) -> list[str]:
    """The parts that differ between two breakdowns (changed, added or removed), sorted."""
    return sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))


def run_time_changes(old: Mapping[str, str], new: Mapping[str, str]) -> list[str]:
    """:func:`changed_parts` but those of :data:`PUBLISH_TIME_PARTS`: what makes a run's
    stores another code's."""
    return [p for p in changed_parts(old, new) if p not in PUBLISH_TIME_PARTS]


def spec_name(spec: str | Path) -> str:
    """How a spec is named in a recipe: ``packaged:NAME`` for a packaged spec, else its
    absolute path."""
    path = Path(spec)
    packaged = packaged_config_path(f"campaigns/{path.name}")
    if not packaged.exists():
        return str(path.resolve())
    if path.exists():
        return PACKAGED + path.name if path.resolve() == packaged.resolve() else str(
            path.resolve())
    return PACKAGED + path.name if path.parent == Path(".") else str(path.resolve())


def spec_path(name: str) -> Path:
    """The file a recipe's spec name stands for (see :func:`spec_name`)."""
    if name.startswith(PACKAGED):
        return packaged_config_path(f"campaigns/{name[len(PACKAGED):]}")
    return Path(name)


def _part(files: Iterable[tuple[str, Path]]) -> str:
    """SHA-256 over the ``(name, file)`` pairs, sorted by name: each line the name and the
    SHA-256 of the file's bytes."""
    h = hasher()
    for name, path in sorted(files):
        h.update(f"{name}\0{file_sha256(path, what='input of the published results')}\n"
                 .encode())
    return h.hexdigest()


def _config_label(config: str | Path) -> tuple[str, Path]:
    from uascma.model.config import resolve_config_path

    path = resolve_config_path(config)
    return path.stem, path


def run_inputs(configs: Sequence[str | Path] = PUBLISHED_CONFIGS,
               specs: Mapping[str, str | Path] | None = None, *,
               root: Path | None = None) -> Inputs:
    """The inputs of a run of ``configs`` (model configs: packaged names or files) and
    ``specs`` (campaign spec files by simulator, ``tmat`` and ``hifi``; default the paper-size
    ones), hashed into these parts (each the SHA-256 of its files' names and bytes):

    - ``code:<package>`` for each of :data:`CODE_PACKAGES` (model, pomdp, policies, tmat, hifi,
      cma, campaign, claims): every ``.py`` file under it (``__pycache__`` and ``.pyc`` are not
      read);
    - ``code:<module>`` for each of :data:`CODE_MODULES` (``__init__.py``, aot, compiled,
      configio, envvars, io, jitcache, metrics, names, numerics, persist, protocols, readings,
      schema, streams, validate, ``report/compare.py``, ``reproduce/pipeline.py``,
      ``reproduce/manifest.py``);
    - ``observation-model``: ``model/observations.py`` and any learned model (``.npz``) a spec
      names;
    - ``model-config:<name>`` for each model config (``paper.toml``, ``paper-fit.toml``);
    - ``campaign-spec:tmat``, ``campaign-spec:hifi``: the spec files;
    - ``simulator-config:<file>``: the high-fidelity simulator's ``hifi.toml``,
      ``hexacopter.toml`` (its airframe), ``faults.toml`` and ``landing.toml``, or the files
      the hifi spec's ``[hifi]`` names instead;
    - ``world-data``: the map and the landing sites (``hifi/world/data``, not its attribution).

    Not hashed: ``cli/``, ``mavlink/``, ``envs/``, ``analysis/``, the page-making modules of
    ``report/`` and ``reproduce/`` (:data:`NOT_HASHED`), ``errors.py``, ``lock.py``, the docs.
    Files are named by their path in the package (a file outside it by its name only), so the
    digest does not depend on where the package is installed. ``root``: the package folder to
    read (default the installed one; tests hash a copy).
    """

    from uascma.campaign.spec import load_spec

    installed = package_root().resolve()
    root = installed if root is None else Path(root).resolve()

    def at(path: str | Path) -> Path:
        """``path`` resolved, an installed package file taken from ``root`` instead."""
        path = Path(path).resolve()
        return root / path.relative_to(installed) if path.is_relative_to(installed) else path

    def entry(path: Path) -> tuple[str, Path]:
        """A file and its name: its path in the package, or its name alone if outside."""
        return (path.relative_to(root).as_posix() if path.is_relative_to(root) else path.name,
                path)

    spec_names = {sim: spec_name(s) for sim, s in
                  {**PUBLISHED_SPECS, **{k: v for k, v in (specs or {}).items() if v}}.items()}
    files: dict[str, list[tuple[str, Path]]] = {}
    for pkg in CODE_PACKAGES:
        files[f"code:{pkg}"] = [entry(p) for p in sorted((root / pkg).rglob("*.py"))
                                if "__pycache__" not in p.relative_to(root).parts
                                and entry(p)[0] != OBSERVATION_MODULE]
    for module in CODE_MODULES:
        files[f"code:{module}"] = [entry(root / module)]
    observation = [entry(root / OBSERVATION_MODULE)]
    simulator = {key: root / "configs" / name for key, name in SIMULATOR_CONFIGS.items()}
    for sim in ("tmat", "hifi"):
        path = at(spec_path(spec_names[sim]))
        files[f"campaign-spec:{sim}"] = [entry(path)]
        spec = load_spec(path)
        if spec.observation_model is not None:
            observation.append(entry(at(spec.observation_model)))
        if spec.hifi is not None:
            for key in ("config", "fault_config", "landing_config"):
                if getattr(spec.hifi, key):
                    simulator[key] = at(getattr(spec.hifi, key))
    if simulator["config"] != root / "configs" / SIMULATOR_CONFIGS["config"]:
        airframe = read_toml(simulator["config"]).get("airframe", {}).get("file")
        if isinstance(airframe, str):  # next to the config, else packaged (uascma.hifi.config)
            near = simulator["config"].parent / airframe
            simulator["airframe"] = near if near.exists() else root / "configs" / airframe
    for key, path in simulator.items():
        files[f"simulator-config:{SIMULATOR_CONFIGS[key]}"] = [entry(path)]
    files["observation-model"] = observation
    labels = []
    for config in configs:
        label, path = _config_label(config)
        labels.append(label)
        files[f"model-config:{label}"] = [entry(at(path))]
    files["world-data"] = [entry(p) for p in sorted((root / WORLD_DATA).iterdir())
                           if p.is_file() and p.name != "ATTRIBUTION.md"]
    missing = [part for part, fs in files.items() if not fs]
    if missing:
        raise UascmaError(f"{root}: no files for {', '.join(missing)} (not a uascma package?)")
    return Inputs({part: _part(fs) for part, fs in files.items()}, tuple(labels), spec_names,
                  {part: sorted(name for name, _ in fs) for part, fs in files.items()})


#: The file of a reproduce folder that records the inputs of its run
RUN_INPUTS = "inputs.json"


def record_run_inputs(folder: str | Path, inputs: Inputs) -> list[str]:
    """Record ``inputs`` in ``folder/inputs.json`` as the run starts; returns ``[]``, or, when
    the folder was started by other inputs (a resumed run with changed code or configs), the
    parts that changed: the first run's record stays and the new digest is added under
    ``resumed_with`` (such a folder mixes two codes' results and is not published)."""

    path = Path(folder) / RUN_INPUTS
    old = read_run_inputs(folder)
    if old is None:
        atomic_write_json(path, inputs.as_json())
        return []
    if old.get("digest") == inputs.digest:
        return []
    changed = changed_parts(old.get("parts", {}), inputs.parts)
    resumed = [r for r in old.get("resumed_with", []) if r.get("digest") != inputs.digest]
    old["resumed_with"] = [*resumed, {"digest": inputs.digest, "changed": changed}]
    atomic_write_json(path, old)
    return changed


def read_run_inputs(folder: str | Path) -> dict[str, Any] | None:
    """The inputs recorded in ``folder/inputs.json`` (``None`` if absent), or one
    :class:`~uascma.errors.UascmaError` naming the file if it is not such a record."""

    path = Path(folder) / RUN_INPUTS
    if not path.exists():
        return None
    doc = read_json(path, max_bytes=MAX_DOCUMENT_BYTES, what="inputs record",
                    error=ModelFileError)
    if not (isinstance(doc, dict) and isinstance(doc.get("digest"), str)
            and isinstance(doc.get("parts"), dict)):
        raise UascmaError(f"{path}: not an inputs record (expected an object with 'digest' and "
                          "'parts')")
    return doc


def published_inputs(*, root: Path | None = None) -> Inputs:
    """The inputs of the published page's runs: :data:`PUBLISHED_CONFIGS` and
    :data:`PUBLISHED_SPECS`, as the code is now."""
    return run_inputs(PUBLISHED_CONFIGS, PUBLISHED_SPECS, root=root)


__all__ = ["CODE_MODULES", "CODE_PACKAGES", "NOT_HASHED", "PUBLISHED_CONFIGS", "PUBLISHED_SPECS",
           "PUBLISH_TIME_PARTS", "RUN_INPUTS", "Inputs", "changed_parts", "digest_of",
           "package_root", "published_inputs", "read_run_inputs", "record_run_inputs",
           "run_inputs", "run_time_changes", "spec_name", "spec_path"]
