"""A campaign's results as Parquet files: ``uascma campaign export DIR --format parquet``.

The export folder (default ``DIR/export``) holds one folder per table, each a dataset that
pandas, polars and DuckDB read as one table, and the manifest::

    OUT/manifest.json                       what is exported (cells, run ranges, files)
    OUT/runs/e000001-true-mdp-p0.9-G.parquet    one file per cell and export
    OUT/transitions/e000001-...parquet      high fidelity: each run's (s, a, s') counts
    OUT/observations/e000001-...parquet     high fidelity, estimated mode: (s, o) counts

The files are partitioned by cell (one file per cell per export, the cell's policy, P_o and
battery as typed columns in the file) rather than in Hive-style ``key=value`` folders: the
readers infer the type of a folder's key each in its own way (``p_obs=1`` and ``p_obs=0.9`` are
a categorical of strings for pandas, a float for polars and text for DuckDB), so the same data
would not read the same. Every file of a table has the same schema (:data:`SCHEMAS`: column
types, and each column's unit and meaning in its Arrow field metadata); each file's key-value
metadata holds the campaign's stored metadata (its spec, spec digest, package version, config
hashes and numerics fingerprint), the table's name and what the file holds.

Incremental: the manifest records, per cell, the run ranges exported. An export reads the store
in one snapshot (a campaign may be writing it), writes the runs stored since the last export as
new part files, then replaces the manifest (atomically). With nothing new it writes nothing. A
store whose identity changed (another spec digest, config or numerics) is refused unless
``force``, which starts the export over. Each part is written under a hidden temporary name and
renamed when complete, so a killed export leaves no half-written part under a final name; the
parts of an export that did not finish (renamed, but not in the manifest) are removed by the
next export, which writes their runs again.

The store keeps no time series of a flight: its per-second records are the counts of the 1 Hz
decision steps ``(s, a, s')`` and of the observations made in each state ``(s, o)``, per run;
those are what ``transitions`` and ``observations`` hold.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path
from typing import Any

from uascma.campaign.store import (
    ResultStore,
    StoreError,
    campaign_spec_of,
    open_existing,
    spec_cells,
)
from uascma.errors import UascmaError
from uascma.io import atomic_write, atomic_write_json, read_json
from uascma.lock import locked_output
from uascma.model.pomdp import OBSERVATION_NAMES
from uascma.model.states import ACTIONS, STATE_NAMES
from uascma.validate import prepare_output

#: The version of the export's layout and schema (in the manifest and every file).
FORMAT_VERSION = 2
FORMAT = "uascma campaign export"
MANIFEST = "manifest.json"
#: The exported tables, in the order a cell's parts are written.
TABLES: tuple[str, ...] = ("runs", "transitions", "observations")
#: The store's metadata a resumed export must find unchanged (as a resumed campaign does).
IDENTITY_KEYS: tuple[str, ...] = ("spec_digest", "config_sha256", "simulator_configs_sha256",
                                  "observation_model_sha256", "numerics")
#: Rows read from the store and written as one Parquet row group.
BATCH_ROWS = 65536

_CELL = (
    ("cell", "string", "", "the cell, as the store names it: policy|p_obs|battery"),
    ("run", "int64", "", "the run's index in its cell; the run draws its scenario from the "
                         "named stream (master_seed, 'campaign', 'run', run), the same in "
                         "every cell"),
    ("policy", "string", "", "the policy flown (uascma.policies.POLICY_NAMES)"),
    ("p_obs", "float64", "1 (probability)", "observation accuracy P_o of the cell"),
    ("battery", "string", "", "battery health of the cell: G, M or P"),
)
_FLAG = "int8"

#: Each table's columns: name, Arrow type, unit (empty: none) and meaning. The unit and the
#: meaning are each field's metadata (``unit``, ``description``) in the files.
SCHEMAS: dict[str, tuple[tuple[str, str, str, str], ...]] = {
    "runs": (
        *_CELL,
        ("status", "string", "", "ok, or error: the run raised (its traceback in error, its "
                                 "outcome columns null)"),
        ("completed_original", _FLAG, "0 or 1", "the original plan was completed"),
        ("landed_emergency", _FLAG, "0 or 1", "landed at an emergency site (LandASAP, "
                                              "LandPract)"),
        ("terminated", _FLAG, "0 or 1", "the run ended in T: the flight was terminated"),
        ("failed", _FLAG, "0 or 1", "the run ended in FL (unstable, battery, collision)"),
        ("safe", _FLAG, "0 or 1", "safe in the paper's reading (terminate action avoided, "
                                  "landing successful): no_failure and not terminated"),
        ("no_failure", _FLAG, "0 or 1", "the run did not end in FL (a Terminate under parachute "
                                        "is not a failure)"),
        ("steps", "int64", "decisions", "decisions taken: model steps (tmat), decisions at "
                                        "1 Hz, i.e. seconds under the CMA (hifi)"),
        ("reward", "float64", "reward of the model config",
         "undiscounted sum of R(s_t, a_t) along the run plus the end state's"),
        ("p_minmax", "float64", "1 (probability)",
         "smallest probability of the belief's most likely state over the run"),
        ("error", "string", "", "traceback of a run that raised, else null"),
        ("extra", "string", "JSON", "simulator-specific details (hifi: the scenario drawn, "
                                    "exit status and reason, flight_time_s in s, landing site, "
                                    "first contingency, action counts), else null"),
    ),
    "transitions": (
        *_CELL,
        ("s", "int16", "state index", "abstract state (uascma.model.states.STATE_NAMES; the "
                                      "names in the file's uascma.names metadata)"),
        ("a", "int16", "action index", "action executed in s (uascma.model.states.ACTIONS)"),
        ("s2", "int16", "state index", "abstract state one decision (1 s) later"),
        ("n", "int64", "count", "how many decision steps of the run went s -a-> s2"),
    ),
    "observations": (
        *_CELL,
        ("s", "int16", "state index", "abstract state the observation was made in"),
        ("o", "int16", "observation index",
         "observation (uascma.model.pomdp.OBSERVATION_NAMES)"),
        ("n", "int64", "count", "how many decision steps of the run observed o in s"),
    ),
}

#: Upper bounds (exclusive) of the index columns of the counts tables.
_INDEX_BOUNDS = {"s": len(STATE_NAMES), "s2": len(STATE_NAMES), "a": len(ACTIONS),
                 "o": len(OBSERVATION_NAMES)}

_PART = re.compile(r"e(\d{6})-[A-Za-z0-9._-]+\.parquet")
_TEMP = re.compile(r"\.e\d{6}-[A-Za-z0-9._-]+\.parquet\..*\.tmp")
_LISTED = re.compile(r"(runs|transitions|observations)/e\d{6}-[A-Za-z0-9._-]+\.parquet")


class ExportError(UascmaError):
    """An export cannot be made: no pyarrow, an export folder holding another store's export or
    foreign files, a damaged manifest."""


@dataclass
class ExportResult:
    """What one export did."""

    out: Path
    #: the export's number, or None: nothing was new and nothing was written
    export: int | None
    #: runs written by this export, and rows per table
    runs: int = 0
    rows: dict[str, int] = field(default_factory=dict)
    cells: int = 0
    files: list[str] = field(default_factory=list)
    #: runs exported in all (this export included)
    total_runs: int = 0


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ExportError("the Parquet export needs pyarrow: pip install 'uascma[parquet]'"
                          ) from None
    return pa, pq


def arrow_schema(table: str):
    """The Arrow schema of ``table``'s files, with each field's ``unit`` and ``description``."""
    pa, _ = _pyarrow()
    return pa.schema([pa.field(name, getattr(pa, kind)(), nullable=True,
                               metadata={"unit": unit, "description": doc})
                      for name, kind, unit, doc in SCHEMAS[table]])


# -- run ranges ----------------------------------------------------------------------------

Ranges = list[tuple[int, int]]


def _subtract(have: Ranges, done: Ranges) -> Ranges:
    """The parts of the half-open ranges ``have`` not in ``done`` (both ascending, disjoint)."""
    out = []
    for lo, hi in have:
        for dlo, dhi in done:
            if dhi <= lo or dlo >= hi:
                continue
            if dlo > lo:
                out.append((lo, dlo))
            lo = max(lo, dhi)
            if lo >= hi:
                break
        if lo < hi:
            out.append((lo, hi))
    return out


def _union(a: Ranges, b: Ranges) -> Ranges:
    """The union of two lists of half-open ranges, merged, ascending."""
    out: Ranges = []
    for lo, hi in sorted(a + b):
        if out and lo <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return out


def _count(ranges: Ranges) -> int:
    return sum(hi - lo for lo, hi in ranges)


def _shown(ranges: Ranges, limit: int = 3) -> str:
    text = ", ".join(f"{lo}-{hi - 1}" for lo, hi in ranges[:limit])
    return text + (f" and {len(ranges) - limit} more ranges" if len(ranges) > limit else "")


# -- the manifest --------------------------------------------------------------------------

def _new_manifest(meta: dict[str, Any]) -> dict[str, Any]:
    return {"format": FORMAT, "format_version": FORMAT_VERSION,
            "campaign": meta["spec"].get("name"), "simulator": meta["spec"].get("simulator"),
            "store": {k: meta.get(k) for k in IDENTITY_KEYS}, "cells": {}, "exports": []}


def _bad_manifest(path: Path, what: str) -> ExportError:
    return ExportError(f"{path}: not an export manifest this version reads ({what}); give "
                       "--force to start the export over, or choose another --out folder")


def _load_manifest(out: Path) -> dict[str, Any] | None:
    """The export folder's manifest (None if there is none), checked: a damaged or hand-edited
    one is an :class:`ExportError`, as is a listed part that is missing."""
    from uascma.errors import ModelFileError

    path = out / MANIFEST
    if not path.exists() and not path.is_symlink():
        return None
    try:
        data = read_json(path, what="export manifest", error=ModelFileError)
    except ModelFileError as exc:
        raise _bad_manifest(path, str(exc)) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise _bad_manifest(path, "no format entry")
    if data.get("format_version") != FORMAT_VERSION:
        raise _bad_manifest(path, f"format_version {data.get('format_version')!r}")
    if not isinstance(data.get("store"), dict):
        raise _bad_manifest(path, "no store entry")
    cells = data.get("cells")
    if not isinstance(cells, dict):
        raise _bad_manifest(path, "no cells entry")
    for cell, ranges in cells.items():
        ok = isinstance(ranges, list) and all(
            isinstance(r, list) and len(r) == 2 and all(type(x) is int for x in r)
            and 0 <= r[0] < r[1] for r in ranges)
        if not ok or [tuple(r) for r in ranges] != _union([tuple(r) for r in ranges], []):
            raise _bad_manifest(path, f"the run ranges of cell {cell!r}")
        cells[cell] = [tuple(r) for r in ranges]
    exports = data.get("exports")
    if not isinstance(exports, list):
        raise _bad_manifest(path, "no exports entry")
    for entry in exports:
        if not (isinstance(entry, dict) and type(entry.get("export")) is int
                and isinstance(entry.get("files"), list)):
            raise _bad_manifest(path, "an export entry")
        for f in entry["files"]:
            name = f.get("path") if isinstance(f, dict) else None
            if not isinstance(name, str) or not _LISTED.fullmatch(name):
                raise _bad_manifest(path, f"a file entry {name!r}")
            if not (out / name).is_file():
                raise ExportError(f"{out / name}: listed in {path} but missing (or not a "
                                  "file); give --force to start the export over")
    return data


def _listed(manifest: dict[str, Any]) -> set[str]:
    return {f["path"] for e in manifest["exports"] for f in e["files"]}


def _remove_unlisted(out: Path, manifest: dict[str, Any] | None,
                     log: Callable[[str], None]) -> None:
    """Remove the parts (and temporary files) of an export that did not finish; refuse a table
    folder holding files the export did not write."""
    listed = _listed(manifest) if manifest is not None else set()
    removed = 0
    for table in TABLES:
        folder = out / table
        if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
            raise ExportError(f"{folder}: is not a folder; the export writes its {table} "
                              "there: move it away or choose another --out folder")
        if not folder.is_dir():
            continue
        for entry in sorted(folder.iterdir()):
            name = f"{table}/{entry.name}"
            if name in listed:
                continue
            ours = _PART.fullmatch(entry.name) or _TEMP.fullmatch(entry.name)
            if not ours or entry.is_symlink() or not entry.is_file():
                raise ExportError(f"{entry}: not a file this export wrote; the export folder "
                                  "must hold only the export: move it away or choose another "
                                  "--out folder")
            entry.unlink()
            removed += 1
    if removed:
        log(f"removed {removed} files of an export that did not finish; their runs are "
            "exported again")


# -- writing -------------------------------------------------------------------------------

def _slug(policy: str, p_obs: float, battery: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", f"{policy}-p{p_obs:g}-{battery}")


def _batches(store: ResultStore, table: str, cell: str, ranges: Ranges
             ) -> Iterator[list[tuple[Any, ...]]]:
    return chain.from_iterable(store.iter_table(table, cell, range(lo, hi), batch=BATCH_ROWS)
                               for lo, hi in ranges)


def _record_batch(table: str, rows: list[tuple[Any, ...]], cell_values: tuple[str, float, str],
                  schema, store: ResultStore, cell: str):
    """One batch of store rows as an Arrow record batch of ``table``'s schema; a value the
    schema cannot hold (damage the row checks do not see: the counts tables) is a
    :class:`StoreError` naming it."""
    pa, _ = _pyarrow()
    import pyarrow.compute as pc

    columns: list[Sequence[Any]] = list(zip(*rows, strict=True))
    if table != "runs":  # the store's counts rows carry (cell, run, ...): add the cell's values
        n = len(rows)
        columns = [columns[0], columns[1], *([v] * n for v in cell_values), *columns[2:]]
    arrays = []
    for values, f in zip(columns, schema, strict=True):
        try:
            array = pa.array(values, type=f.type)
        except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError, TypeError) as exc:
            raise StoreError(f"{store.path}: damaged {table} row in cell {cell!r}: column "
                             f"{f.name} ({' '.join(str(exc).split())[:120]}); restore the "
                             "store from a copy, or run the campaign again with --force-new"
                             ) from None
        if table != "runs" and f.name in (*_INDEX_BOUNDS, "n"):
            lo, hi = 0, _INDEX_BOUNDS.get(f.name)
            found = pc.min_max(array).as_py()
            if array.null_count or found["min"] < lo or (hi is not None and found["max"] >= hi):
                raise StoreError(f"{store.path}: damaged {table} row in cell {cell!r}: column "
                                 f"{f.name} holds a value out of range (min {found['min']}, "
                                 f"max {found['max']}, {array.null_count} null; expected "
                                 f"{lo} to {'any' if hi is None else hi - 1}); restore the "
                                 "store from a copy, or run the campaign again with --force-new")
        arrays.append(array)
    return pa.RecordBatch.from_arrays(arrays, schema=schema)


def _write_part(path: Path, table: str, batches: Iterator[list[tuple[Any, ...]]],
                first: list[tuple[Any, ...]], metadata: dict[str, str],
                cell_values: tuple[str, float, str], store: ResultStore, cell: str) -> int:
    """Write one part file (atomically: a hidden temporary file renamed when complete);
    returns its row count."""
    _, pq = _pyarrow()
    schema = arrow_schema(table).with_metadata(metadata)
    written = 0

    def write(tmp: Path) -> None:
        nonlocal written
        with pq.ParquetWriter(str(tmp), schema, compression="zstd") as writer:
            for rows in chain([first], batches):
                writer.write_batch(_record_batch(table, rows, cell_values, schema, store, cell))
                written += len(rows)

    atomic_write(path, write)
    return written


def _file_metadata(table: str, meta: dict[str, Any], part: dict[str, Any]) -> dict[str, str]:
    out = {"uascma.format": FORMAT, "uascma.format_version": str(FORMAT_VERSION),
           "uascma.table": table,
           "uascma.campaign": json.dumps(meta, sort_keys=True, allow_nan=False),
           "uascma.part": json.dumps(part, sort_keys=True)}
    if table != "runs":
        out["uascma.names"] = json.dumps({"states": list(STATE_NAMES),
                                          "actions": list(ACTIONS),
                                          "observations": list(OBSERVATION_NAMES)})
    return out


def export_parquet(folder: str | Path, out: str | Path | None = None, *, force: bool = False,
                   log: Callable[[str], None] | None = None) -> ExportResult:
    """Export the campaign in ``folder`` as Parquet into ``out`` (default ``folder/export``):
    the runs stored since the last export, or everything with ``force`` (which also accepts an
    export of another store, and starts it over). ``log`` gets a line for each notice.

    Raises:
        StoreError: ``folder`` is not a campaign folder, or its store is damaged.
        ExportError: no pyarrow; ``out`` holds an export of another store (without ``force``),
            a damaged manifest or files the export did not write.
    """
    _pyarrow()
    log = log or (lambda line: None)
    folder = Path(folder)
    out = Path(out) if out is not None else folder / "export"
    with open_existing(folder) as store:
        meta = store.campaign_meta()
        spec = campaign_spec_of(meta)
        if spec is None:
            raise StoreError(f"{store.path}: holds no campaign spec this version reads (another "
                             "job's store, or a damaged spec)")
        if out.resolve() == folder.resolve():
            raise ExportError(f"--out {out}: is the campaign folder itself; give a folder of "
                              "its own (default: DIR/export)")
        prepare_output(out, folder=True, option="--out")
        with locked_output(out, what="export folder"):
            return _export_locked(store, spec, meta, out, force, log)


def _export_locked(store, spec, meta, out: Path, force: bool,
                   log: Callable[[str], None]) -> ExportResult:
    identity = {k: meta.get(k) for k in IDENTITY_KEYS}
    try:
        manifest = _load_manifest(out)
    except ExportError:
        if not force:
            raise
        manifest = None
    if manifest is not None and manifest["store"] != identity:
        if not force:
            changed = [k for k in IDENTITY_KEYS if manifest["store"].get(k) != identity[k]]
            raise ExportError(f"{out}: holds an export of another campaign store (its "
                              f"{', '.join(changed)} differ: campaign "
                              f"{manifest.get('campaign')!r} against {meta['spec'].get('name')!r}"
                              "); give --force to start the export over, or choose another "
                              "--out folder")
    if force or manifest is None or manifest["store"] != identity:
        if manifest is not None:  # its parts are unlisted once the new manifest is written
            log(f"{out}: starting the export over (--force)")
        manifest = _new_manifest(meta)
        if (out / MANIFEST).exists() or (out / MANIFEST).is_symlink():
            atomic_write_json(out / MANIFEST, manifest)
    _remove_unlisted(out, manifest, log)
    cells = spec_cells(spec)
    with store.snapshot():
        stored = store.run_ranges()
        exported: dict[str, Ranges] = manifest["cells"]
        for cell, ranges in exported.items():
            lost = _subtract(ranges, stored.get(cell, []))
            if lost:
                raise ExportError(f"{out}: the export holds runs the store no longer has (cell "
                                  f"{cell!r}, runs {_shown(lost)}: the campaign was started "
                                  "again or runs were removed); give --force to start the "
                                  "export over")
        new = {cell: r for cell in sorted(stored)
               if (r := _subtract(stored[cell], exported.get(cell, [])))}
        total = sum(_count(r) for r in exported.values())
        if not new:
            return ExportResult(out, None, total_runs=total)
        number = 1 + max((e["export"] for e in manifest["exports"]), default=0)
        result = ExportResult(out, number, rows=dict.fromkeys(TABLES, 0), cells=len(new))
        files: list[dict[str, Any]] = []
        try:
            for cell, ranges in new.items():
                policy, p_obs, battery = cells[cell]
                for table in TABLES:
                    batches = _batches(store, table, cell, ranges)
                    first = next(batches, None)
                    if first is None:
                        continue
                    name = f"{table}/e{number:06d}-{_slug(policy, p_obs, battery)}.parquet"
                    part = {"export": number, "cell": cell, "runs": [list(r) for r in ranges]}
                    rows = _write_part(out / name, table, batches, first,
                                       _file_metadata(table, meta, part), cells[cell], store,
                                       cell)
                    files.append({"path": name, "table": table, "cell": cell,
                                  "runs": part["runs"], "rows": rows,
                                  "bytes": (out / name).stat().st_size})
                    result.rows[table] += rows
                result.runs += _count(ranges)
                exported[cell] = _union(exported.get(cell, []), ranges)
        except BaseException:  # a failed export leaves the folder as it was
            for f in files:
                (out / f["path"]).unlink(missing_ok=True)
            raise
    manifest["cells"] = {c: [list(r) for r in exported[c]] for c in sorted(exported)}
    manifest["exports"].append({"export": number,
                                "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                "runs": result.runs, "rows": result.rows,
                                "package_version": meta.get("version"), "files": files})
    atomic_write_json(out / MANIFEST, manifest)
    result.files = [f["path"] for f in files]
    result.total_runs = total + result.runs
    return result
