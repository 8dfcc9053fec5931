"""``tailwncs sweep``: parameter studies on a local or Ray executor into a resumable Parquet store.

A sweep file (TOML)::

    base = "paper"              # or "authors" (a preset of :mod:`.settings`)
    methods = ["V1", "Full"]
    runs = 20
    horizon = 1000
    seed = 0
    chunk_runs = 10
    [scenario]                  # optional: scenario fields for every cell
    [system]                    # optional: per-system fields for every system of every cell
    plant = "mountain_car"
    [axes]                      # grid over every combination
    num_systems = [6, 21]
    v = [1.0, 10.0, 100.0]
    [zip]                       # optional: lists of equal length, varied together
    psi_beta = [1.0, 2.0]
    psi_p = [1.0, 0.5]

An axis is a :class:`tailwncs.Scenario` field, a per-system field (:class:`tailwncs.SystemConfig`,
applied to every system), ``num_systems`` or ``fleet``: a plant name (M identical systems of that
plant) or a shipped fleet (``fleet3``: its loop classes cycled to M systems; ``lossy``: those
classes at path losses spread over 0-15 dB), applied before the ``[system]`` table
(:func:`.settings.fleet_systems`). A method is a preset name (``Full``) or a
design ``"scheduler+predictor+policy"`` (``"voi+kalman+aware"``). Cells are the grid's combinations times the zip's
rows; each cell's runs are split into chunks of ``chunk_runs``; a chunk is a pure function of
(cell, method, seed, run range), so the rows are bit-identical whatever the executor, the chunking
or the order of completion. The store is a directory of Parquet files, one per chunk, written
atomically: a killed sweep resumes with no row lost or duplicated. The dataset has one row per
(cell, method, run) with the method, one column per axis, the run index, every metric, the
fairness spread across the systems, the diverged slot and the cell's scenario hash.

The directory is a Parquet dataset as it stands: ``pandas.read_parquet(DIR)``,
``pyarrow.dataset.dataset(DIR)`` and DuckDB's ``read_parquet('DIR/*.parquet')`` read exactly the
rows :func:`sweep` returns. Everything else in it starts with ``_`` or ``.``, which those readers
skip (the Hive/Spark convention): the manifest ``_sweep.json``, the lock ``_sweep.lock`` held while
a sweep writes (a second sweep on the same directory stops with :class:`StoreBusyError`) and the
``.part-*.tmp`` files a write goes through. The directory holds one sweep's parts: a later sweep
extends it (more runs, methods or cells), and a sweep with other inputs (another horizon, seed,
setting or chunk size) moves the parts it would not write into ``_superseded/`` instead of mixing
them into the dataset; they come back, without being simulated again, when a sweep needs them.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._convert import describe, located
from ..errors import InvalidInputError, StoreBusyError, TailwncsError
from ..scenario import Scenario, SystemConfig
from ..sim import METRICS, resolve_method
from .executors import EXECUTORS, ROW_METRICS, Chunk, run_chunks
from .settings import fleet_systems, scenario_for

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: The store's own files, named so that Parquet readers skip them.
MANIFEST, LOCK, SUPERSEDED = "_sweep.json", "_sweep.lock", "_superseded"
_SYSTEM_FIELDS = set(SystemConfig.model_fields)
_SCENARIO_FIELDS = set(Scenario.model_fields) - {"systems"}
#: Keys of a cell that are neither a Scenario field nor a per-system one.
_CELL_KEYS = ("num_systems", "fleet")


@dataclass
class SweepSpec:
    base: str = "paper"
    methods: list[str] = field(default_factory=lambda: ["V1", "Full"])
    runs: int = 20
    horizon: int = 1000
    seed: int = 0
    chunk_runs: int = 10
    scenario: dict[str, Any] = field(default_factory=dict)
    system: dict[str, Any] = field(default_factory=dict)
    axes: dict[str, list[Any]] = field(default_factory=dict)
    zip: dict[str, list[Any]] = field(default_factory=dict)

    @classmethod
    def from_toml(cls, path: str | Path) -> SweepSpec:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise InvalidInputError(f"invalid sweep file {str(p)!r}: {exc}") from None
        return cls.from_dict(data, source=str(p))

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "sweep") -> SweepSpec:
        if not isinstance(data, dict):
            raise InvalidInputError(f"invalid sweep {source!r}: expected a table of keys, got {describe(data)}")
        known = set(cls.__dataclass_fields__)
        extra = {str(k) for k in data} - known
        if extra:
            raise InvalidInputError(
                f"invalid sweep {source!r}: unknown keys {sorted(extra)} (expected {sorted(known)})"
            )
        spec = cls(**data)
        spec.validate(source)
        return spec

    def validate(self, source: str = "sweep") -> None:
        def bad(key: str, expected: str, got: Any) -> InvalidInputError:
            return InvalidInputError(f"invalid `{key}` in {source!r}: expected {expected}, got {describe(got)}")

        if self.base not in ("paper", "authors"):
            raise bad("base", "'paper' or 'authors'", self.base)
        for key in ("runs", "horizon", "chunk_runs"):
            v = getattr(self, key)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise bad(key, "an integer >= 1", v)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise bad("seed", "an integer >= 0", self.seed)
        if not isinstance(self.methods, list) or not self.methods:
            raise bad("methods", "a non-empty list of method names", self.methods)
        for m in self.methods:
            if not isinstance(m, str):
                raise bad("methods", "a list of method names (str)", m)
            try:
                resolve_method(m)
            except TailwncsError as exc:
                raise located(exc, repr(source)) from None
        for table in ("scenario", "system", "axes", "zip"):
            if not isinstance(getattr(self, table), dict):
                raise bad(table, "a table of fields", getattr(self, table))
        for table in ("axes", "zip"):
            for k, vals in getattr(self, table).items():
                if k not in _CELL_KEYS and k not in _SCENARIO_FIELDS and k not in _SYSTEM_FIELDS:
                    raise bad(f"{table}.{k}", "a Scenario field, a SystemConfig field, num_systems or fleet", k)
                if not isinstance(vals, list) or not vals:
                    raise bad(f"{table}.{k}", "a non-empty list of values", vals)
        lengths = {len(v) for v in self.zip.values()}
        if len(lengths) > 1:
            raise bad("zip", "lists of equal length", {k: len(v) for k, v in self.zip.items()})
        both = set(self.axes) & set(self.zip)
        if both:
            raise bad("axes", "keys not also in [zip]", sorted(both))
        for k in self.scenario:
            if k not in _SCENARIO_FIELDS and k not in _CELL_KEYS:
                raise bad(f"scenario.{k}", "a Scenario field, num_systems or fleet", k)
        for k in self.system:
            if k not in _SYSTEM_FIELDS:
                raise bad(f"system.{k}", "a SystemConfig field", k)
        try:
            self.cells()  # every cell must build
        except TailwncsError as exc:
            raise located(exc, repr(source)) from None

    @property
    def axis_names(self) -> list[str]:
        return [*self.axes, *self.zip]

    def cell_values(self) -> list[dict[str, Any]]:
        grid = [dict(zip(self.axes, combo, strict=True)) for combo in itertools.product(*self.axes.values())]
        n_zip = len(next(iter(self.zip.values()))) if self.zip else 1
        rows = [{k: v[i] for k, v in self.zip.items()} for i in range(n_zip)]
        return [{**g, **z} for g in grid for z in rows]

    def cells(self) -> list[Scenario]:
        out = []
        for values in self.cell_values():
            fields = {**self.scenario}
            system = {**self.system}
            m = fields.pop("num_systems", 6)
            fleet = fields.pop("fleet", None)
            for k, v in values.items():
                if k == "num_systems":
                    m = v
                elif k == "fleet":
                    fleet = v
                elif k in _SCENARIO_FIELDS:
                    fields[k] = v
                else:
                    system[k] = v
            sc = scenario_for(self.base, m)
            data = sc.model_dump()
            data.update(fields)
            systems = data["systems"] if fleet is None else fleet_systems(fleet, data["systems"])
            data["systems"] = [{**s, **system} for s in systems]
            out.append(Scenario.build(**data))
        return out

    def chunks(self) -> list[Chunk]:
        out = []
        for c in range(len(self.cell_values())):
            for meth in self.methods:
                for start in range(0, self.runs, self.chunk_runs):
                    out.append(Chunk(c, meth, start, min(self.chunk_runs, self.runs - start)))
        return out


#: System fields added after stores were written: left out of the hash when None (a discrete,
#: mountain-car or default cart-pole / pendulum plant), so that a store written before them
#: resumes rather than recomputes.
_LATER_SYSTEM_FIELDS = (
    "Ac",
    "Bc",
    "dt",
    "discretization",
    "gravity",
    "masscart",
    "masspole",
    "mass",
    "length",
    "damping",
)
#: Fields added later, left out of the hash at their default so the stores written before them
#: resume: per system, and of the scenario.
_LATER_SYSTEM_DEFAULTS = {"path_loss_db": 0.0}
_LATER_DEFAULTS = {"fading_rho": 0.0, "loss_aware": False}


def scenario_hash(scenario: Scenario) -> str:
    data = scenario.model_dump(mode="json")
    data["systems"] = [
        {
            k: v
            for k, v in s.items()
            if not (k in _LATER_SYSTEM_FIELDS and v is None) and not (_LATER_SYSTEM_DEFAULTS.get(k, ()) == v)
        }
        for s in data["systems"]
    ]
    data = {k: v for k, v in data.items() if _LATER_DEFAULTS.get(k, ()) != v}
    text = json.dumps(data, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _part_name(chunk: Chunk, key: str) -> str:
    meth = chunk.method.replace("+", "plus")
    if not re.fullmatch(r"[A-Za-z0-9._-]+", meth):
        # A method naming a file (a scorer's path as the scheduler): its tail made a file name,
        # and a digest of the whole name so that two paths never share a part.
        digest = hashlib.sha256(chunk.method.encode()).hexdigest()[:12]
        meth = re.sub(r"[^A-Za-z0-9._-]", "_", meth)[-48:] + "-" + digest
    return f"part-{chunk.cell:05d}-{meth}-{chunk.start:07d}-{chunk.runs}-{key}.parquet"


def _axis_types(spec: SweepSpec) -> dict[str, Any]:
    """One Arrow type per axis column, from all of its values, so every part has the same schema
    (an axis [1, 2.5] is a double column in every part, not int64 in one and double in another)."""
    import pyarrow as pa

    return {k: pa.array([v[k] for v in spec.cell_values()]).type for k in spec.axis_names}


def _write_part(
    path: Path, spec: SweepSpec, chunk: Chunk, values: dict[str, Any], key: str, rows: dict, types: dict[str, Any]
) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    n = len(rows["run"])
    cols: dict[str, Any] = {"method": pa.array([chunk.method] * n, pa.string())}
    for k in spec.axis_names:
        cols[k] = pa.array([values[k]] * n, types[k])
    cols["cell"] = pa.array([chunk.cell] * n, pa.int64())
    for k, v in rows.items():
        cols[k] = pa.array(v)
    cols["scenario_hash"] = pa.array([key] * n, pa.string())
    # Hidden while it is written: readers of the directory never see a partial part.
    tmp = path.with_name(f".{path.stem}.tmp")
    pq.write_table(pa.table(cols), tmp)
    tmp.replace(path)  # atomic: a killed sweep never leaves a half-written part


class _StoreLock:
    """An exclusive, non-blocking ``flock`` on ``DIR/_sweep.lock`` for the sweep's duration. The
    kernel drops it when the process ends, however it ends, so a killed sweep never leaves a stale
    lock behind."""

    def __init__(self, out: Path) -> None:
        self.path = out / LOCK
        self.fd: int | None = None

    def __enter__(self) -> _StoreLock:
        import fcntl

        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 64).decode(errors="replace").strip()
            os.close(fd)
            who = f" (process {holder})" if holder.isdigit() else ""
            raise StoreBusyError(
                f"store {str(self.path.parent)!r} is being written by another sweep{who}; wait for it to "
                "finish or choose another `out`"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self.fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self.fd is not None:
            os.close(self.fd)  # releases the flock
            self.fd = None


def _set_aside_other_parts(out: Path, expected: set[str]) -> None:
    """Moves the parts this sweep would not write (another sweep's: another horizon, seed, setting
    or chunk size) into ``out/_superseded/``, which Parquet readers skip, and brings back the ones
    it needs from there. Nothing is deleted."""
    aside = out / SUPERSEDED
    for p in sorted(out.glob("part-*.parquet")):
        if p.name not in expected:
            aside.mkdir(exist_ok=True)
            p.replace(aside / p.name)
    if aside.is_dir():
        for p in sorted(aside.glob("part-*.parquet")):
            if p.name in expected and not (out / p.name).exists():
                p.replace(out / p.name)  # an earlier sweep with these very inputs: reused


def sweep(
    spec: SweepSpec | dict[str, Any] | str | Path,
    out: str | Path,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    on_chunk: Callable[[Chunk], None] | None = None,
) -> Any:
    """Run (or resume) a sweep into the Parquet store ``out``; returns the dataset as a pyarrow Table
    sorted by (cell, method, run)."""
    if isinstance(spec, (str, Path)):
        spec = SweepSpec.from_toml(spec)
    elif isinstance(spec, dict):
        spec = SweepSpec.from_dict(spec)
    elif isinstance(spec, SweepSpec):
        spec.validate()
    else:
        raise InvalidInputError(
            f"invalid `spec`: expected a sweep TOML path, a dict or a SweepSpec, got {describe(spec)}"
        )
    if executor not in EXECUTORS:
        raise InvalidInputError(f"invalid `executor`: expected one of {', '.join(EXECUTORS)}, got {executor!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with _StoreLock(out):
        return _sweep_locked(spec, out, executor, address, progress, on_chunk)


def _sweep_locked(
    spec: SweepSpec,
    out: Path,
    executor: str,
    address: str | None,
    progress: bool,
    on_chunk: Callable[[Chunk], None] | None,
) -> Any:
    legacy = out / "sweep.json"  # stores written before the manifest was hidden from readers
    if legacy.exists():
        legacy.replace(out / MANIFEST)
    for stale in [*out.glob(".part-*.tmp"), *out.glob("part-*.tmp")]:
        stale.unlink()  # a write the previous (killed) sweep did not finish
    scenarios = spec.cells()
    values = spec.cell_values()
    types = _axis_types(spec)
    keys = [scenario_hash(s) for s in scenarios]
    # A part is reused only for the same scenario, horizon and seed (the method and runs are in its name).
    parts = [hashlib.sha256(f"{k}-{spec.horizon}-{spec.seed}".encode()).hexdigest()[:16] for k in keys]
    names = {c: _part_name(c, parts[c.cell]) for c in spec.chunks()}
    _set_aside_other_parts(out, set(names.values()))
    manifest = {**spec.__dict__, "parts": sorted(names.values())}
    tmp = out / f".{MANIFEST}.tmp"
    tmp.write_text(json.dumps(manifest, indent=1, default=str))
    tmp.replace(out / MANIFEST)
    todo = [c for c in spec.chunks() if not (out / names[c]).exists()]
    total = len(spec.chunks())
    import contextlib

    from ..progress import progress_bar

    bar_cm = (
        progress_bar(f"sweep: {total} chunks ({total - len(todo)} stored)", total=total)
        if progress
        else contextlib.nullcontext(lambda n=1: None)
    )
    with bar_cm as bar:
        bar(total - len(todo))

        def done(chunk: Chunk, rows: dict) -> None:
            _write_part(out / names[chunk], spec, chunk, values[chunk.cell], keys[chunk.cell], rows, types)
            bar(1)
            if on_chunk is not None:
                on_chunk(chunk)

        run_chunks(executor, scenarios, todo, spec.horizon, spec.seed, address, done)
    return load(out, sorted(names.values()))


def load(out: str | Path, names: Sequence[str] | None = None) -> Any:
    """The store's rows as one pyarrow Table sorted by (cell, method, run); with ``names``, only
    those part files (the current sweep's)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = sorted(Path(out).glob("part-*.parquet"))
    if names is not None:
        wanted = set(names)
        parts = [p for p in parts if p.name in wanted]
    if not parts:
        return pa.table({})
    table = pa.concat_tables([pq.read_table(p) for p in parts])
    return table.sort_by([("cell", "ascending"), ("method", "ascending"), ("run", "ascending")])


def rows_by_method_m(table: Any) -> dict[tuple[str, int], dict[str, Any]]:
    """Summary rows keyed by (method, num_systems), for sweeps whose only axis is num_systems."""
    return {(r["method"], int(r["num_systems"])): r for r in summarize(table, by=["num_systems"])}


def summarize(table: Any, by: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """Mean and 95% CI (1.96 s / sqrt(n), non-diverged runs) of every metric per (cell, method)."""
    data = table.to_pydict()
    n = len(data.get("run", []))
    groups: dict[tuple[int, str], list[int]] = {}
    for i in range(n):
        groups.setdefault((data["cell"][i], data["method"][i]), []).append(i)
    skip = {"method", "cell", "run", "scenario_hash", *ROW_METRICS}
    axes = list(by) if by is not None else [k for k in data if k not in skip]
    out = []
    for (cell, meth), idx in sorted(groups.items()):
        ok = [i for i in idx if data["diverged_slot"][i] < 0]
        row: dict[str, Any] = {"cell": cell, "method": meth, **{a: data[a][idx[0]] for a in axes}}
        row["runs"], row["diverged_runs"] = len(idx), len(idx) - len(ok)
        for mtr in (*METRICS, "fairness", "ca_differs"):
            v = np.array([data[mtr][i] for i in ok], dtype=float)
            row[mtr] = float(v.mean()) if v.size else math.nan
            row[f"{mtr}_ci95"] = float(1.96 * v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
        out.append(row)
    return out
