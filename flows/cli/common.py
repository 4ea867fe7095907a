"""Argument helpers shared by the ``da2`` sub-commands."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

DEFAULT_WAREHOUSE = Path("warehouse")  # relative to the working directory
PRESET_NAMES = ("tiny", "default", "paper")


def add_config_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--preset", default="default", choices=PRESET_NAMES, help="named configuration preset"
    )
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        help="TOML/JSON file overriding config fields, e.g. [sampling] target_grasps = 500",
    )
    parser.add_argument(
        "--limit",
        type=int,
        default=None,
        help="ingest at most N source meshes (None: the preset's limit; all)",
    )
    parser.add_argument(
        "--seed", type=int, default=None, help="global seed (None: the preset's, 0)"
    )


def warehouse_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--warehouse",
        type=Path,
        default=DEFAULT_WAREHOUSE,
        help="warehouse folder (Parquet shards, meshes, cache, da2.duckdb)",
    )


def load_config(args: argparse.Namespace) -> Any:
    """The RunConfig of a command's --preset, --config, --limit and --seed."""
    from da2_tasks.config import load_config

    return load_config(args.preset, args.config, limit=args.limit, seed=args.seed)


def summary_line(summary: dict) -> str:
    from flows.pipeline import RunSummary

    fields = {k: summary[k] for k in RunSummary.__dataclass_fields__}
    return RunSummary(**fields).line()


def connect(warehouse: Path):
    from da2_tasks.store.warehouse import Warehouse

    if not (warehouse / "tables").is_dir():
        raise SystemExit(f"da2: error: no warehouse at {warehouse} (run `da2 dataset` first)")
    return Warehouse(warehouse).connect()


def format_table(table, max_rows: int = 100) -> str:
    """A plain-text table of a pyarrow Table (lists shown compactly)."""
    columns = table.column_names
    rows = table.slice(0, max_rows).to_pylist()

    def show(value) -> str:
        if isinstance(value, float):
            return f"{value:.6g}"
        if isinstance(value, list):
            inner = ", ".join(show(v) for v in value[:4])
            return f"[{inner}{', …' if len(value) > 4 else ''}]"
        return "NULL" if value is None else str(value)

    cells = [[show(row[c]) for c in columns] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    lines = [
        " | ".join(c.ljust(w) for c, w in zip(columns, widths)),
        "-+-".join("-" * w for w in widths),
    ]
    lines += [" | ".join(v.ljust(w) for v, w in zip(r, widths)) for r in cells]
    if table.num_rows > max_rows:
        lines.append(f"… {table.num_rows - max_rows} more rows")
    lines.append(f"({table.num_rows} row{'s' if table.num_rows != 1 else ''})")
    return "\n".join(lines)
