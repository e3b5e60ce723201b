"""Fly a sweep on Dask: chunks of encounters as tasks, rows written as they come back.

``dask.distributed`` does the distributing: a ``LocalCluster`` of one-thread worker
processes on this machine by default, or an existing cluster (``dask scheduler`` and
``dask worker`` processes) by its scheduler address. The client (this process) submits
``chunk_size`` encounters per task and writes each finished task's rows to its own
Parquet part file (``parts/``, written whole then renamed: an interruption never leaves
half a part), so a sweep interrupted at any point resumes from the rows on disk. A task
whose worker dies, or that fails as a whole, is still rows: one error row per
encounter. Workers never touch the output directory (a cluster's workers need not
share a disk with the client).
"""

from __future__ import annotations

import json
import os
import time
import uuid
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
from pydantic import ValidationError

from companion.config import ConfigError, _format_validation
from sitl.sweep import encounter
from sitl.sweep.spec import SweepSpec

SWEEP_FILE = "sweep.json"
"""In the output directory: the spec (base resolved) and the base mission's data."""
PARTS_DIR = "parts"
TABLE_FILE = "results.parquet"


def schema(spec: SweepSpec) -> pa.Schema:
    """The table's columns: the same for every part, whatever a part holds."""
    fields = [pa.field("row_id", pa.int64()), pa.field("outcome", pa.string()), pa.field("error", pa.string()),
              pa.field("sensor_seed", pa.int64())]
    for name in spec.columns():
        dist = spec.parameters.get(name) or getattr(spec.encounter, name, None)
        values = dist.values() if dist is not None else [0.0]
        if name in ("geometry",) or any(isinstance(v, (str, bool)) for v in values):
            kind = pa.string()
        else:
            kind = pa.float64()
        fields.append(pa.field(name, kind))
    fields += [pa.field("mission_complete", pa.bool_()), pa.field("collided", pa.bool_()),
               pa.field("min_clearance_m", pa.float64()), pa.field("waypoints_reached", pa.int64()),
               pa.field("waypoints_total", pa.int64()), pa.field("sim_time_s", pa.float64()),
               pa.field("wall_time_s", pa.float64()), pa.field("law", pa.string()), pa.field("sensor", pa.string())]
    fields += [pa.field(f"time_{m}_s", pa.float64()) for m in encounter.MODES]
    fields += [pa.field("envelope_inside", pa.bool_()), pa.field("envelope_kinds", pa.string()),
               pa.field("envelope_warnings", pa.string())]
    fields += [pa.field(n, pa.float64()) for n in encounter.ENVELOPE_COLUMNS[3:]]
    return pa.schema(fields)


def _coerce(value, kind: pa.DataType):
    if value is None:
        return None
    if pa.types.is_string(kind):
        return str(value)
    if pa.types.is_floating(kind):
        return float(value)
    return value


def rows_to_table(rows: list[dict], sch: pa.Schema) -> pa.Table:
    cols = {f.name: [_coerce(r.get(f.name), f.type) for r in rows] for f in sch}
    return pa.table(cols, schema=sch)


def read_parts(out: Path, sch: pa.Schema) -> pa.Table:
    """Every row written so far, one per row_id (sorted)."""
    files = sorted((out / PARTS_DIR).glob("*.parquet")) if (out / PARTS_DIR).is_dir() else []
    if not files:
        return sch.empty_table()
    table = pa.concat_tables([pq.read_table(f, schema=sch) for f in files])
    table = table.sort_by("row_id")
    ids = table.column("row_id").to_pylist()
    keep = [i for i, rid in enumerate(ids) if i == 0 or rid != ids[i - 1]]
    return table.take(keep) if len(keep) != len(ids) else table


def _write_part(out: Path, rows: list[dict], sch: pa.Schema) -> None:
    parts = out / PARTS_DIR
    name = f"part-{rows[0]['row_id']:08d}-{uuid.uuid4().hex[:8]}.parquet"
    tmp = parts / f".{name}.tmp"
    pq.write_table(rows_to_table(rows, sch), tmp)
    os.replace(tmp, parts / name)


def prepare(spec: SweepSpec, base: dict, out: Path, resume: bool) -> None:
    """Create the output directory, or check that it holds this very sweep (--resume)."""
    record = {"spec": json.loads(spec.model_dump_json()), "base": base}
    path = out / SWEEP_FILE
    if path.exists():
        if not resume:
            raise ConfigError(f"{out}: already holds a sweep; pass --resume to finish it, or choose another --out")
        if json.loads(path.read_text()) != json.loads(json.dumps(record)):
            raise ConfigError(f"{out}: holds a different sweep (its spec or base mission differs); "
                              "choose another --out")
    else:
        (out / PARTS_DIR).mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record, indent=1) + "\n")
    (out / PARTS_DIR).mkdir(exist_ok=True)


def load_recorded(out: Path) -> tuple[SweepSpec, dict]:
    """The spec and base mission a sweep directory was flown with (for replay, report)."""
    path = out / SWEEP_FILE
    if not path.is_file():
        raise ConfigError(f"{out}: not a sweep directory (no {SWEEP_FILE})")
    try:
        record = json.loads(path.read_text())
        spec, base = record["spec"], record["base"]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as err:
        raise ConfigError(f"{path}: not a readable sweep record ({type(err).__name__}: {err})") from None
    try:
        return SweepSpec.model_validate(spec), base
    except ValidationError as err:
        # e.g. a directory recorded before a config field moved: say so, name the field
        raise ConfigError(_format_validation(path, err) + " (recorded by an older version? re-run the sweep)") from None


def _error_rows(row_ids: list[int], why: str) -> list[dict]:
    return [{"row_id": i, "outcome": "error", "error": why} for i in row_ids]


def run(spec: SweepSpec, base: dict, out: Path, scheduler: str | None = None, workers: int | None = None,
        resume: bool = False, progress: bool = True, log=print) -> dict:
    """Fly every encounter not yet in ``out``'s table; returns figures of this run."""
    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    prepare(spec, base, out, resume)
    sch = schema(spec)
    done = read_parts(out, sch)
    have = set(done.column("row_id").to_pylist())
    todo = [i for i in range(spec.encounters) if i not in have]
    ok = sum(1 for o in done.column("outcome").to_pylist() if o == "avoided")
    if have:
        log(f"sweep: {len(have)} encounters already in {out}; flying the other {len(todo)}")
    figures = {"flown": 0, "skipped": len(have), "wall_s": 0.0, "fly_s": 0.0, "workers": 0}
    """wall_s: the whole run, cluster start included; fly_s: from the workers' being ready to the last row."""
    if not todo:
        return figures
    chunks = [todo[i:i + spec.chunk_size] for i in range(0, len(todo), spec.chunk_size)]
    t0 = time.perf_counter()
    cluster = None
    if scheduler is None:
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=50)  # CRITICAL: not the workers' shutdown chatter
    try:
        with Client(cluster if cluster is not None else scheduler, timeout="30s") as client:
            if scheduler is not None and workers:
                client.wait_for_workers(workers, timeout=120)
            figures["workers"] = len(client.scheduler_info(n_workers=-1)["workers"])
            spec_f, base_f = client.scatter([spec, base], broadcast=True)
            t_fly = time.perf_counter()
            futures = {client.submit(encounter.fly_chunk, spec_f, base_f, c, pure=False, retries=0): c
                       for c in chunks}
            flown = avoided = 0
            with tqdm(total=spec.encounters, initial=len(have), disable=not progress, unit="enc",
                      dynamic_ncols=True, smoothing=0.05) as bar:
                for fut in as_completed(futures):
                    ids = futures.pop(fut)
                    try:
                        rows = fut.result()
                    except Exception as err:  # noqa: BLE001 - the task as a whole failed (e.g. its worker died)
                        rows = _error_rows(ids, f"{type(err).__name__}: {err}")
                    _write_part(out, rows, sch)
                    flown += len(rows)
                    avoided += sum(1 for r in rows if r["outcome"] == "avoided")
                    total = len(have) + flown
                    bar.update(len(rows))
                    bar.set_postfix_str(f"success {100.0 * (ok + avoided) / total:.1f} %")
            figures["flown"] = flown
            figures["fly_s"] = time.perf_counter() - t_fly
    finally:
        if cluster is not None:
            cluster.close()
    figures["wall_s"] = time.perf_counter() - t0
    return figures


def finish(spec: SweepSpec, out: Path, csv: bool) -> pa.Table:
    """Write the whole table (results.parquet, results.csv on request) from the parts."""
    table = read_parts(out, schema(spec))
    pq.write_table(table, out / TABLE_FILE)
    if csv:
        import pyarrow.csv as pacsv

        pacsv.write_csv(table, out / "results.csv")
    return table
