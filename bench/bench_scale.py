"""The warehouse at DA² scale: committed queries over the compacted layer vs per-shard views.

A synthetic warehouse of N objects is written through the project's own writer
(``Warehouse.write``): a real tiny warehouse's shards (built here with the tiny preset unless
``--source`` names one) are replicated under new object ids, their rows tiled to the default
preset's sizes (1,000 grasps, 2,001 pairs, 2 scenes × 2,001 scene pairs per object) and their
float measures jittered so the files compress like real ones. The warehouse grows through the
sizes asked for (default 1 k, 3 k, 10 k objects); at each size it times, in the same run:

* the compaction (incremental: only the objects added since the last size), and a no-op one;
* every committed query (``da2_tasks/store/sql/queries/*.sql``), each on a fresh connection
  (connect + query), over per-shard views (a glob over every shard, as a warehouse is read
  before its first compaction) and over the compacted views (``views.create_views``, what
  ``Warehouse.connect`` reads);
* the CLI end to end in a fresh process: ``da2 info`` and ``da2 sql "select 1"``, both ways;
* the DuckDB file (``da2.duckdb``) opened by a fresh process and queried, both ways.

Usage: python bench/bench_scale.py [--sizes 1000 3000 10000] [--work /tmp/da2-bench-scale]
10 k objects need ~5 GB under --work and several minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from da2_tasks.config import InteropConfig  # noqa: E402
from da2_tasks.store import compact  # noqa: E402
from da2_tasks.store.files import note_write, scan_shards  # noqa: E402
from da2_tasks.store.queries import query_names, query_parameters, query_text  # noqa: E402
from da2_tasks.store.views import create_views  # noqa: E402
from da2_tasks.store.warehouse import Warehouse  # noqa: E402
from flows.finish import warm_query_cache  # noqa: E402
from schemas import SCHEMAS  # noqa: E402

TABLE_VIEW_SQL = (
    "CREATE OR REPLACE VIEW {table} AS SELECT * EXCLUDE (shard) FROM read_parquet("
    "'tables/{table}/*/*.parquet', hive_partitioning = true, union_by_name = true)"
)  # the per-shard view (a glob over every shard's footer): the baseline, no reader's

OBJECT_TABLES = ("objects", "grasps", "grasp_stats", "pairs", "pair_stats", "pair_physics")
OBJECT_TABLES_AS_IS = ("pair_lifts",)  # a sample of the object's pairs: not tiled
SCENE_TABLES = ("scenes", "scene_pairs", "scene_reach")  # scene_reach last: the resume marker
TILED = {  # row id columns: these tables are tiled to the default preset's sizes
    "grasps": "grasp_id",
    "pairs": "pair_id",
    "scene_pairs": "pair_id",
    "pair_physics": "pair_id",
    "scene_reach": "pair_id",
}
JITTER = {  # float columns given a small random factor, so tiled rows are not identical
    "grasps": ("width_m",),  # not cone_tan: the friction cone γ is one value per run
    "pairs": ("omega", "msv", "lambda_min", "cos_theta_g"),
    "pair_physics": ("max_payload_kg", "peak_force_per_kg"),
    "scene_pairs": (),
}
RUN_TABLES = ("models", "train_epochs")  # copied as they are (one trained model)


def synthetic_id(index: int) -> str:
    return f"{index:016x}"  # 16 hex chars like real object ids; sorts by index


class Replicator:
    """Holds the source shards (per source object) and writes copies under new ids."""

    def __init__(self, source: Path, sizes: dict[str, int], scenes: int):
        src = Warehouse(source)
        objects = [k for k in scan_shards(source, "objects") if k != "_empty"]
        if not objects:
            raise SystemExit(f"bench_scale: no objects in {source}")
        splits = src.read("splits", "default")
        split_of = dict(zip(splits["object_id"].to_pylist(), range(splits.num_rows), strict=True))
        checks = set(scan_shards(source, "selection_checks"))
        self.sources = []
        for oid in sorted(objects):
            tables = {t: src.read(t, oid) for t in (*OBJECT_TABLES, *OBJECT_TABLES_AS_IS)}
            scene_keys = sorted(k for k in scan_shards(source, "scenes") if k.startswith(oid))
            if not scene_keys:
                continue
            for table in SCENE_TABLES:
                tables[table] = src.read(table, scene_keys[0])
            if scene_keys[0] in checks:
                tables["selection_checks"] = src.read("selection_checks", scene_keys[0])
            tables["source_scene"] = scene_keys[0]
            tables["n_source_pairs"] = tables["pairs"].num_rows
            tables["splits"] = splits.slice(split_of[oid], 1) if oid in split_of else None
            for table, id_column in TILED.items():
                tables[table] = _tile(tables[table], id_column, sizes[table])
            self.sources.append(tables)
        self.scenes = scenes
        self.tiled_rows = sizes["pairs"]

    def source(self, index: int) -> dict:
        return self.sources[index % len(self.sources)]

    def write(self, root: Path, indices) -> None:
        wh = Warehouse(root)
        rng = np.random.default_rng(indices[0] if len(indices) else 0)
        for index in indices:
            tables = self.source(index)
            oid = synthetic_id(index)
            for table in (*OBJECT_TABLES, *OBJECT_TABLES_AS_IS):
                wh.write(table, oid, _relabel(tables[table], table, oid, None, rng))
            for s in range(self.scenes):
                sid = f"{oid}-{s:03d}"
                extra = ("selection_checks",) if "selection_checks" in tables else ()
                for table in (*extra, *SCENE_TABLES):
                    wh.write(table, sid, _relabel(tables[table], table, oid, sid, rng))

    def write_global(self, root: Path, source: Path, n: int) -> None:
        """The tables with one shard for the whole dataset: splits, dataset_versions, and the
        trained model's models / train_epochs / predictions (every val/test scene's pairs)."""
        wh = Warehouse(root)
        src = Warehouse(source)
        ids = [synthetic_id(i) for i in range(n)]
        rows = [(i, self.source(i)["splits"]) for i in range(n)]
        split_rows = pa.concat_tables([r for _, r in rows if r is not None])
        keep = np.array([r is not None for _, r in rows])
        with_split = [oid for oid, k in zip(ids, keep, strict=True) if k]
        i = split_rows.schema.get_field_index("object_id")
        wh.write("splits", "default", split_rows.set_column(i, "object_id", pa.array(with_split)))
        now = pa.array([time.time_ns() // 1000] * n, pa.timestamp("us", tz="UTC"))
        wh.write(
            "dataset_versions",
            "bench-scale",
            {"run_id": ["bench-scale"] * n, "object_id": ids, "recorded_at": now},
        )
        for table in RUN_TABLES:
            for key in scan_shards(source, table):
                if key != "_empty":
                    wh.write(table, key, src.read(table, key))
        for key in scan_shards(source, "predictions"):
            if key == "_empty":
                continue
            data = src.read("predictions", key)
            by_scene: dict[str, list[int]] = {}
            for j, sid in enumerate(data["scene_id"].to_pylist()):
                by_scene.setdefault(sid, []).append(j)
            pieces = []
            for index in range(n):
                tables = self.source(index)
                rows_of = by_scene.get(tables["source_scene"])
                if not rows_of:
                    continue
                pieces.append((index, data.take(pa.array(rows_of)), tables["n_source_pairs"]))
            if pieces:
                wh.write(
                    "predictions", key, _tile_predictions(pieces, self.scenes, self.tiled_rows)
                )
            note_write(root, "predictions")
        for table in ("splits", "dataset_versions", *RUN_TABLES):
            note_write(root, table)


def _tile_predictions(pieces, scenes: int, rows: int) -> pa.Table:
    """Each synthetic val/test scene gets its source scene's predictions, tiled like its pairs
    (source pair p -> p + period · j below ``rows``), under the synthetic ids."""
    out = []
    for index, part, period in pieces:
        reps = -(-rows // period)
        tiled = pa.concat_tables([part] * reps).combine_chunks()
        shift = np.repeat(np.arange(reps, dtype=np.int32) * period, part.num_rows)
        pair_id = tiled["pair_id"].to_numpy() + shift
        i = tiled.schema.get_field_index("pair_id")
        tiled = tiled.set_column(i, "pair_id", pa.array(pair_id))
        tiled = tiled.filter(pa.array(pair_id < rows))
        oid = synthetic_id(index)
        rng = np.random.default_rng(index)
        for s in range(scenes):
            n = tiled.num_rows
            i = tiled.schema.get_field_index("tie_break")  # seeded and distinct, as the real one
            t = tiled.set_column(i, "tie_break", pa.array(rng.random(n)))
            for column, value in (("object_id", oid), ("scene_id", f"{oid}-{s:03d}")):
                i = t.schema.get_field_index(column)
                t = t.set_column(i, column, pa.array(np.full(n, value, dtype=object), pa.string()))
            out.append(t)
    return pa.concat_tables(out).combine_chunks()


def _tile(data: pa.Table, id_column: str, rows: int) -> pa.Table:
    reps = -(-rows // max(1, data.num_rows))
    tiled = pa.concat_tables([data] * reps).slice(0, rows).combine_chunks()
    index = tiled.schema.get_field_index(id_column)
    return tiled.set_column(index, id_column, pa.array(np.arange(rows, dtype=np.int32)))


def _relabel(data: pa.Table, table: str, oid: str, sid: str | None, rng) -> pa.Table:
    n = data.num_rows
    out = data
    for column, value in (("object_id", oid), ("scene_id", sid)):
        if value is not None and column in out.column_names:
            i = out.schema.get_field_index(column)
            out = out.set_column(i, column, pa.array(np.full(n, value, dtype=object), pa.string()))
    for column in JITTER.get(table, ()):
        i = out.schema.get_field_index(column)
        factor = pa.array(1.0 + 0.01 * rng.standard_normal(n))
        out = out.set_column(i, column, pc.multiply(out.column(column), factor))
    return out


_REPLICATOR: Replicator | None = None  # made once by grow(); the forked writers inherit it


def _write_chunk(args) -> int:
    root, indices = args
    assert _REPLICATOR is not None  # set by grow() before the pool forks
    _REPLICATOR.write(Path(root), indices)
    return len(indices)


def complete_objects(root: Path, scenes: int) -> set[str]:
    """Objects whose last shard (the last scene's scene_pairs) is written (resume after kill)."""
    suffix = f"-{scenes - 1:03d}"
    keys = scan_shards(root, SCENE_TABLES[-1] if scenes else OBJECT_TABLES[-1])
    return {k.removesuffix(suffix) for k in keys if not scenes or k.endswith(suffix)}


def grow(root: Path, source: Path, stop: int, sizes: dict, scenes: int, workers: int):
    done = complete_objects(root, scenes)
    missing = [i for i in range(stop) if synthetic_id(i) not in done]
    chunks = [(str(root), missing[a : a + 250]) for a in range(0, len(missing), 250)]
    global _REPLICATOR
    _REPLICATOR = Replicator(source, sizes, scenes)  # an incomplete source fails here, once
    ctx = get_context("fork")  # (a pool initializer that raises is respawned without end)
    with ctx.Pool(workers) as p:
        for _ in p.imap_unordered(_write_chunk, chunks):
            pass
    return len(missing)


# ----------------------------------------------------------------------------- timing


def per_shard_connect(root: Path):
    import duckdb

    con = duckdb.connect()
    con.execute("SET file_search_path = ?", [str(root)])  # TABLE_VIEW_SQL: relative globs
    con.execute("SET VARIABLE da2_root = ?", [str(root)])
    con.execute("CREATE OR REPLACE MACRO da2_root() AS getvariable('da2_root')")
    for table in SCHEMAS:
        con.execute(TABLE_VIEW_SQL.format(table=table))
    for sql_file in sorted((ROOT / "da2_tasks/store/sql").glob("views_*.sql")):
        con.execute(sql_file.read_text())
    return con


def compacted_connect(root: Path):
    import duckdb

    con = duckdb.connect()
    con.execute("SET VARIABLE da2_root = ?", [str(root)])
    con.execute("CREATE OR REPLACE MACRO da2_root() AS getvariable('da2_root')")
    create_views(con, root)
    return con


def query_params(name: str, values: dict) -> dict:
    return {p: values[p] for p in query_parameters(query_text(name))}


def default_params(root: Path, n: int) -> tuple[dict, dict]:
    """The parameters the project's own callers pass (report, exporters, evaluation), and a
    second, non-default set (other bins, object, split, thresholds, k)."""
    con = compacted_connect(root)
    model = con.sql("select model_id from models order by finished_at desc limit 1").fetchall()
    scenes = con.sql(
        "select distinct scene_id from selection_checks order by scene_id limit 50"
    ).fetchall()
    ends = con.sql(  # objects_with_pair_count: a file holding this object's pairs is imported
        "select min(omega), max(omega), min(msv), max(msv) from pairs where object_id = ?",
        params=[synthetic_id(n // 2)],
    ).fetchall()[0]
    con.close()

    def object_near(index: int) -> str:  # an id with a hex letter: `--param` would read
        while synthetic_id(index).isdigit():  # 0000000000001388 as the integer 1388
            index += 1
        return synthetic_id(index)

    default = {
        "bins": 40,  # ReportConfig.bins_q_for / bins_score (bins_measures: 30, set per query)
        "k": 10,  # learned_model.RANKING_K (object_top_pairs: ReportConfig.picture_top_k, 30)
        "object_id": object_near(n // 2),
        "paper_medium": 0.85,
        "paper_good": 0.92,
        "model_id": model[0][0] if model else "none",
        "split": "test",
        "setup": "ur5e_pair",
        "usable_only": False,
        "n": 2001,  # objects_with_pair_count: an imported DA² file's pairs per object
        "scene_ids": [r[0] for r in scenes],
        "omega_min": ends[0],
        "omega_max": ends[1],
        "msv_min": ends[2],
        "msv_max": ends[3],
        "tol": InteropConfig().match_tol,
    }
    other = dict(default, bins=25, k=5, object_id=object_near(n // 3), paper_medium=0.8)
    other.update(paper_good=0.9, split="val", usable_only=True, n=1500, scene_ids=[])
    return default, other


BASELINE_QUERIES = ("class_balance", "dataset_counts", "object_top_pairs", "pairs_by_q_for")
# the per-shard views take tens of seconds per query at 1 k objects: beyond
# --all-baseline-up-to objects the baseline runs these (scores, counts, one object, a join)

PER_QUERY_DEFAULTS = {  # where a caller passes another value than the shared default above
    "measure_histograms": {"bins": 30},
    "object_top_pairs": {"k": 30},
    "payload_label_disagreement": {"n": 10},
}
PER_QUERY_OTHER = {"measure_histograms": {"bins": 100}, "payload_label_disagreement": {"n": 50}}


def time_queries(root: Path, connect, values: dict, names=None) -> dict[str, float]:
    """In this process: each query on a fresh connection (connect + run)."""
    out = {}
    for name in names or query_names():
        started = time.perf_counter()
        con = connect(root)
        params = query_params(name, dict(values, **PER_QUERY_DEFAULTS.get(name, {})))
        sql = query_text(name)
        (con.sql(sql, params=params) if params else con.sql(sql)).to_arrow_table()
        out[name] = time.perf_counter() - started
        con.close()
    return out


def query_command(root: Path, name: str, params: dict) -> list[str] | None:
    """`da2 sql --query NAME --param k=v ...` as a user runs it (None: a list parameter,
    which the CLI cannot pass: then the Python API is timed)."""
    argv = ["sql", "--query", name, "--warehouse", str(root)]
    for key, value in params.items():
        if isinstance(value, list):
            return None
        argv += ["--param", f"{key}={str(value).lower() if isinstance(value, bool) else value}"]
    return argv


API = (
    "import sys, json; from pathlib import Path; "
    "from da2_tasks.store.queries import connect, run_query; "
    "run_query(connect(Path(sys.argv[1])), sys.argv[2], **json.loads(sys.argv[3]))"
)


BULK_QUERIES = ("learning_samples", "payload_measures")  # answers of 20–25 M rows at 10 k: read
# whole by their callers (flows/learning.py, da2_tasks/reports/physics.py) through run_query


def time_query_process(root: Path, name: str, params: dict, wired: bool) -> float:
    """One committed query in a fresh process, the CLI's start included."""
    argv = query_command(root, name, params)
    if argv is not None:
        return time_cli(argv, wired)
    return time_api(root, name, params)


def time_api(root: Path, name: str, params: dict) -> float:
    """``run_query(queries.connect(root), name, **params)`` in a fresh Python process: the
    whole answer as a pyarrow Table, as the project's callers fetch it (start included)."""
    started = time.perf_counter()
    env = process_env()
    subprocess.run(
        [sys.executable, "-c", API, str(root), name, json.dumps(params)], env=env, check=True
    )
    return time.perf_counter() - started


def time_every_query(
    root: Path, values: dict, other: dict, wired: bool, calls: int, names=None
) -> dict:
    """Per committed query: first and second call in fresh processes, and one call with the
    non-default parameters (parameterised queries only)."""
    out = {}
    for name in names or query_names():
        params = query_params(name, dict(values, **PER_QUERY_DEFAULTS.get(name, {})))
        row: dict = {"first_s": time_query_process(root, name, params, wired)}
        if calls > 1:
            row["second_s"] = time_query_process(root, name, params, wired)
            if params:
                alt = query_params(name, dict(other, **PER_QUERY_OTHER.get(name, {})))
                row["other_s"] = time_query_process(root, name, alt, wired)
                row["other_params"] = {k: v for k, v in alt.items() if params[k] != v}
        out[name] = row
        print(
            f"  {name:28s} "
            + " ".join(f"{k} {v:.2f}" for k, v in row.items() if isinstance(v, float)),
            flush=True,
        )
    return out


def time_duckdb_queries(path: Path, values: dict) -> dict[str, float]:
    """Every committed query through da2.duckdb in a fresh process (DuckDB's Python client:
    the DuckDB CLI of the same version is not installed here)."""
    out = {}
    for name in query_names():
        params = query_params(name, dict(values, **PER_QUERY_DEFAULTS.get(name, {})))
        code = (
            "import duckdb, sys, json; con = duckdb.connect(sys.argv[1], read_only=True); "
            "con.execute('SET enable_progress_bar = false'); p = json.loads(sys.argv[3]); "
            "(con.sql(sys.argv[2], params=p) if p else con.sql(sys.argv[2])).fetchall()"
        )
        started = time.perf_counter()
        subprocess.run(
            [sys.executable, "-c", code, str(path), query_text(name), json.dumps(params)],
            check=True,
            cwd=path.parent,  # the per-shard views' globs are relative to the warehouse
        )
        out[name] = time.perf_counter() - started
    return out


PER_SHARD = (
    "import sys, pathlib; from da2_tasks.store import files, warehouse\n"
    "from schemas import SCHEMAS\n"
    f"TABLE_VIEW_SQL = {TABLE_VIEW_SQL!r}\n"
    "def connect(self, read_only=False, on_damage=None, **_):\n"
    "    import duckdb\n"
    "    root = self.root.resolve(); con = duckdb.connect()\n"
    "    con.execute('SET file_search_path = ?', [str(root)])\n"
    "    con.execute('SET VARIABLE da2_root = ?', [str(root)])\n"
    "    con.execute(\"CREATE OR REPLACE MACRO da2_root() AS getvariable('da2_root')\")\n"
    "    for table in SCHEMAS:\n"
    "        con.execute(TABLE_VIEW_SQL.format(table=table))\n"
    "    for f in sorted(files.SQL_DIR.glob('views_*.sql')):\n"
    "        con.execute(f.read_text())\n"
    "    return con\n"
    "warehouse.Warehouse.connect = connect\n"
    "from flows.cli import main; sys.exit(main(sys.argv[1:]))"
)  # the baseline: every view a glob over its table's shards (union_by_name), as before; not
# sandboxed (the sandbox refuses the relative globs)
PLAIN = "import sys; from flows.cli import main; sys.exit(main(sys.argv[1:]))"  # as shipped


def process_env() -> dict[str, str]:
    """The environment of a timed fresh process: this checkout on the path, and bytecode
    caching on as in a user's install (PYTHONDONTWRITEBYTECODE, set on the project's VM,
    makes every start compile the project's modules again: 0.05–0.07 s)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def time_cli(argv: list[str], wired: bool) -> float:
    env = process_env()
    started = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", PLAIN if wired else PER_SHARD, *argv],
        env=env,
        capture_output=True,
        text=True,
    )
    elapsed = time.perf_counter() - started
    if proc.returncode != 0:
        raise SystemExit(f"bench_scale: {' '.join(argv)} failed: {proc.stderr.strip()[-400:]}")
    return elapsed


def write_duckdb(root: Path, wired: bool) -> Path:
    """da2.duckdb with per-shard or compacted views (what Warehouse.write_duckdb_file writes)."""
    import duckdb

    path = root / ("da2-compacted.duckdb" if wired else "da2.duckdb")
    path.unlink(missing_ok=True)
    con = duckdb.connect(str(path))
    literal = "'" + str(root).replace("'", "''") + "'"
    con.execute("SET file_search_path = ?", [str(root)])  # relative globs (per-shard views)
    con.execute("CREATE OR REPLACE MACRO da2_root() AS " + literal)
    if wired:
        create_views(con, root)
    else:
        for table in SCHEMAS:
            con.execute(TABLE_VIEW_SQL.format(table=table))
        for sql_file in sorted((ROOT / "da2_tasks/store/sql").glob("views_*.sql")):
            con.execute(sql_file.read_text())
    con.close()
    return path


def time_duckdb_file(path: Path, sql: str) -> float:
    code = (
        "import duckdb,sys; con = duckdb.connect(sys.argv[1], read_only=True); "
        "con.execute('SET enable_progress_bar = false'); con.sql(sys.argv[2]).fetchall()"
    )
    started = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, str(path), sql], check=True, cwd=path.parent)
    return time.perf_counter() - started


def build_source(work: Path) -> Path:
    """A real tiny warehouse with every table the replicator copies: `da2 dataset`, then a
    trained model with its evaluation (models, train_epochs, predictions), simulated lifts
    (pair_lifts) and the closed-loop checks (selection_checks). Each step runs once: a step
    whose table already has shards is skipped (a source built by an earlier call is kept)."""
    source = work / "source"
    env = dict(os.environ, PYTHONPATH=str(ROOT), PREFECT_HOME=str(work / "prefect"))
    env.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
    da2 = [sys.executable, "-c", PLAIN]
    where = ["--warehouse", str(source)]
    steps = (
        ("runs", ["dataset", "--preset", "tiny"]),
        ("predictions", ["train", "--preset", "tiny", "--epochs", "2", "--evaluate"]),
        ("pair_lifts", ["lift", "--preset", "tiny"]),
        ("selection_checks", ["closed-loop", "--preset", "tiny"]),
    )
    for table, argv in steps:
        if set(scan_shards(source, table)) - {"_empty"}:
            continue  # built by an earlier call
        subprocess.run([*da2, *argv, *where], env=env, check=True)
    return source


def du(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 3000, 10000])
    parser.add_argument("--work", type=Path, default=Path("/tmp/da2-bench-scale"))
    parser.add_argument("--source", type=Path, default=None, help="a built warehouse to copy")
    parser.add_argument("--grasps", type=int, default=1000, help="grasps per object")
    parser.add_argument("--pairs", type=int, default=2001, help="pairs per object")
    parser.add_argument("--scenes", type=int, default=2, help="scenes per object")
    parser.add_argument("--workers", type=int, default=2, help="writer processes")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    parser.add_argument(
        "--resume", action="store_true", help="keep the objects already in --work's warehouse"
    )
    parser.add_argument(
        "--baseline-up-to",
        type=int,
        default=3000,
        help="beyond this size the per-shard baseline times only its connect and `select 1`",
    )
    parser.add_argument(
        "--all-baseline-up-to",
        type=int,
        default=1000,
        help="time every query on the per-shard views up to this size; beyond, a subset",
    )
    parser.add_argument("--no-baseline", action="store_true", help="time the compacted views only")
    parser.add_argument(
        "--no-warm",
        action="store_true",
        help="skip what a run's end does after compacting (flows.finish.warm_query_cache)",
    )
    parser.add_argument(
        "--build-only", action="store_true", help="grow and compact the warehouse, time nothing"
    )
    args = parser.parse_args()

    args.work.mkdir(parents=True, exist_ok=True)
    source = args.source or build_source(args.work)
    root = (args.work / "warehouse").resolve()
    if not args.resume:
        shutil.rmtree(root, ignore_errors=True)
    wh = Warehouse(root).init()
    for table in SCHEMAS:
        note_write(root, table)  # the writers' hook is on (see files.note_write)
    sizes = {"grasps": args.grasps, "pairs": args.pairs}
    sizes.update(scene_pairs=args.pairs, pair_physics=args.pairs, scene_reach=args.pairs)
    run_keys = sorted(k for k in scan_shards(source, "runs") if k != "_empty")
    runs_row = Warehouse(source).read("runs", run_keys[-1])
    run_id = runs_row.column("run_id")[0].as_py()
    if run_id not in scan_shards(root, "runs"):  # else kept: the views stay current
        wh.write("runs", run_id, runs_row)

    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; source {source}"
    )
    results = []
    for n in sorted(args.sizes):
        started = time.perf_counter()
        added = grow(root, source, n, sizes, args.scenes, args.workers)
        splits = root / "tables" / "splits" / "shard=default"
        if added or not splits.exists():  # else: reused as built (--resume)
            Replicator(source, sizes, args.scenes).write_global(root, source, n)
        write_s = time.perf_counter() - started
        report = compact.compact(wh.root)
        noop = compact.compact(wh.root)
        print(f"N = {n}: written in {write_s:.0f} s; {report.line()}; no-op {noop.seconds:.1f} s")
        warm_s = None
        if not args.no_warm:  # what a run's end does after its compaction (finish_run)
            started = time.perf_counter()
            warmed = warm_query_cache(wh)
            warm_s = time.perf_counter() - started
            print(f"  warmed {len(warmed)} committed queries' stored results in {warm_s:.1f} s")
        if args.build_only:
            continue
        con = compacted_connect(root)
        counts = {
            t: con.sql(f"select count(*) from {t}").fetchall()[0][0]
            for t in ("pairs", "scene_pairs")
        }
        con.close()
        row = {
            "n_objects": n,
            "pairs": counts["pairs"],
            "scene_pairs": counts["scene_pairs"],
            "shard_files": sum(len(scan_shards(root, t)) for t in SCHEMAS),
            "tables_gb": du(root / "tables") / 1e9,
            "compacted_gb": du(root / "compacted" / report.version) / 1e9,
            "write_s": write_s,
            "compaction_s": report.seconds,
            "compaction_shards_read": report.shards_read,
            "noop_compaction_s": noop.seconds,
            "warm_s": warm_s,
            "load": os.getloadavg()[0],
        }
        values, other = default_params(root, n)
        info = ["info", "--warehouse", str(root)]
        select1 = ["sql", "select 1", "--warehouse", str(root)]
        for mode, connect in (("compacted", compacted_connect), ("per_shard", per_shard_connect)):
            wired = mode == "compacted"
            if not wired and args.no_baseline:
                continue
            if not wired and n > args.baseline_up_to:
                row["per_shard_cli_select1_s"] = time_cli(select1, False)
                print(f"per-shard `da2 sql 'select 1'`: {row['per_shard_cli_select1_s']:.2f} s")
                continue
            started = time.perf_counter()
            connect(root).close()
            row[f"{mode}_connect_s"] = time.perf_counter() - started
            print(f"\nN = {n:,}, {mode} views: connect {row[f'{mode}_connect_s']:.2f} s")
            row[f"{mode}_cli_info_s"] = time_cli(info, wired)
            row[f"{mode}_cli_select1_s"] = time_cli(select1, wired)
            print(
                f"  da2 info {row[f'{mode}_cli_info_s']:.2f} s, "
                f"da2 sql 'select 1' {row[f'{mode}_cli_select1_s']:.2f} s",
                flush=True,
            )
            subset = None if wired or n <= args.all_baseline_up_to else BASELINE_QUERIES
            row[f"{mode}_queries"] = time_every_query(
                root, values, other, wired, 2 if wired else 1, subset
            )
            if wired:  # computed over the views (no stored result), in this process
                row["compacted_computed"] = time_queries(root, connect, values)
                row["compacted_fetch"] = {q: time_api(root, q, {}) for q in BULK_QUERIES}
                print(
                    "  bulk, whole answer via run_query in a fresh process: "
                    + ", ".join(f"{q} {t:.2f} s" for q, t in row["compacted_fetch"].items()),
                    flush=True,
                )
            path = write_duckdb(root, wired)
            row[f"{mode}_duckdb_file_count_pairs_s"] = time_duckdb_file(
                path, "select count(*) from pairs"
            )
            if wired or n <= args.all_baseline_up_to:
                row[f"{mode}_duckdb_file_queries"] = time_duckdb_queries(path, values)
        row["load_after"] = os.getloadavg()[0]
        results.append(row)
        print_row(row)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


def _short(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def print_row(row: dict) -> None:
    print(
        f"\n## N = {row['n_objects']:,} objects: {row['pairs']:,} pairs, "
        f"{row['scene_pairs']:,} scene pairs, {row['shard_files']:,} shard files, "
        f"{row['tables_gb']:.2f} GB of shards, compacted {row['compacted_gb']:.2f} GB; "
        f"load {row['load']:.1f} → {row['load_after']:.1f}"
    )
    print(
        f"written in {row['write_s']:.0f} s; compaction {row['compaction_s']:.1f} s "
        f"({row['compaction_shards_read']:,} shards read), no-op compaction "
        f"{row['noop_compaction_s']:.2f} s"
        + (f"; warm-up (run's end) {row['warm_s']:.1f} s" if row.get("warm_s") else "")
    )
    print("\n| what | per-shard views [s] | compacted [s] |\n|---|---:|---:|")
    for label, key in (
        ("connect (views defined, in process)", "connect_s"),
        ("`da2 info` (fresh process)", "cli_info_s"),
        ('`da2 sql "select 1"`', "cli_select1_s"),
        ("da2.duckdb: count(*) pairs (fresh process)", "duckdb_file_count_pairs_s"),
    ):
        a, b = row.get(f"per_shard_{key}"), row.get(f"compacted_{key}")
        print(f"| {label} | {'–' if a is None else f'{a:.2f}'} | {b:.2f} |")
    compacted = row["compacted_queries"]
    shards = row.get("per_shard_queries", {})
    duck = row.get("compacted_duckdb_file_queries", {})
    computed = row.get("compacted_computed", {})
    print(
        "\n| committed query (fresh process, CLI start incl.) | per-shard 1st [s] "
        "| compacted 1st [s] | 2nd [s] | other parameters [s] | da2.duckdb [s] "
        "| computed, in process [s] |"
        "\n|---|---:|---:|---:|---:|---:|---:|"
    )
    for name, t in compacted.items():
        base = shards.get(name, {}).get("first_s")
        other = t.get("other_s")
        changed = ", ".join(f"{k}={_short(v)}" for k, v in t.get("other_params", {}).items())
        print(
            f"| {name} | {'–' if base is None else f'{base:.2f}'} | **{t['first_s']:.2f}** "
            f"| {t.get('second_s', float('nan')):.2f} "
            f"| {'–' if other is None else f'{other:.2f} ({changed})'} "
            f"| {duck.get(name, float('nan')):.2f} "
            f"| {computed.get(name, float('nan')):.2f} |"
        )
    for name, t in row.get("compacted_fetch", {}).items():
        print(f"{name}: the whole answer through run_query (fresh process) {t:.2f} s")
    under = [n for n, t in compacted.items() if t["first_s"] < 1.0]
    print(f"\n{len(under)} of {len(compacted)} committed queries < 1 s on the first call")
    sys.stdout.flush()


if __name__ == "__main__":
    sys.exit(main())
