"""Argument helpers shared by the ``da2`` sub-commands.

Errors at the boundary are one line on stderr and exit status 2 (``fail``): a bad flag value,
a bad config field, a missing folder. Parsers made with ``one_line_errors`` print argparse's
own errors the same way (no usage block).
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from da2_tasks.config import (
    DEFAULT_WORKERS,
    PRESETS,
    ConfigError,
    NonNegFloat,
    PosInt,
    RunConfig,
    SamplingConfig,
    check_value,
    choices,
    field_hint,
    value_type,
)

DEFAULT_WAREHOUSE = Path("warehouse")  # relative to the working directory
PRESET_NAMES = tuple(PRESETS)
EXIT_BAD_INPUT = 2  # a bad flag, config value, path
EXIT_LOCKED = 3  # the warehouse is in use by another run (and --wait ran out)


def fail(message: str, code: int = EXIT_BAD_INPUT) -> NoReturn:
    """One line on stderr, then exit with ``code``."""
    print(f"da2: error: {message}", file=sys.stderr)
    raise SystemExit(code)


def one_line_errors(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Make argparse's errors of this parser one line (``da2 <cmd>: error: ...``), exit 2."""

    def error(message: str) -> NoReturn:
        print(f"{parser.prog}: error: {message} (see {parser.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)

    parser.error = error  # type: ignore[method-assign]
    return parser


def flag(hint: Any, field: str | None = None) -> Callable[[str], Any]:
    """The argparse ``type`` of a flag, from a config annotation (one rule for a value, wherever
    it is given): ``flag(PhysicsConfig, "mu")`` for a flag that sets a config field (checked
    exactly as that field in a config file), ``flag(PosInt)`` for one that sets none. The text
    is parsed as the annotation's type (``nan`` and ``inf`` parse as floats, then are refused),
    then checked against its Range/NotIn/OneOf; a bad value is argparse's one-line error
    naming the flag (``argument --mu: nan is not allowed: expected a finite number in ...``)."""
    annotation = field_hint(hint, field) if field is not None else hint
    kind = value_type(annotation)
    noun = {int: "an integer", float: "a number"}.get(kind, "a value")

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {noun}") from None
        try:
            return check_value(annotation, value, field or "value")
        except ConfigError as error:
            raise argparse.ArgumentTypeError(
                f"{text} is not allowed: expected {error.expected}"
            ) from None

    parse.__name__ = field or kind.__name__  # argparse names the type in some messages
    return parse


def flag_choices(section: type, field: str) -> tuple[str, ...]:
    """argparse ``choices`` of a flag setting a string field: its OneOf/DataFile values."""
    values = choices(field_hint(section, field))
    assert values is not None, f"{section.__name__}.{field} declares no choices"
    return values


# Flags that set no config field, by the same rules.
positive_int = flag(PosInt)  # an integer ≥ 1
seconds = flag(NonNegFloat)  # a finite duration ≥ 0 [s]
_gripper_value = flag(SamplingConfig, "gripper")


def gripper_problem(spec: str) -> str | None:
    """What a gripper file that exists lacks (``load_gripper``'s first problem, one line), or
    None when it loads."""
    from da2_tasks.grasps.gripper import GripperFileError, load_gripper

    try:
        load_gripper(spec)
    except GripperFileError as error:
        more = len(error.problems) - 1
        extra = f" (and {more} more: da2 gripper check {error.source})" if more else ""
        return f"a gripper file `da2 gripper check` accepts: {error.problems[0]}{extra}"
    except (OSError, UnicodeDecodeError) as error:
        return f"a readable gripper file ({getattr(error, 'strerror', None) or error})"
    return None


def gripper_flag(text: str) -> str:
    """argparse ``type`` of ``--gripper NAME|FILE`` (``sampling.gripper``): a library name or a
    gripper file's path, made absolute; an unknown name (the library listed), a missing file or
    a broken one (its first problem) is argparse's one-line error, exit 2."""
    value = _gripper_value(text)
    problem = gripper_problem(value)
    if problem is not None:
        raise argparse.ArgumentTypeError(f"{text} is not allowed: expected {problem}")
    return value


def host_port(address: str) -> tuple[str, int]:
    """(host, port) of a ``[tcp://]HOST:PORT`` address; ValueError when it names none."""
    from urllib.parse import urlsplit

    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    host, port = parts.hostname, parts.port  # (.port raises ValueError for a bad port)
    if not host or not port:
        raise ValueError(address)
    return host, port


def dask_address(text: str) -> str:
    """argparse type of ``--dask-address``: a scheduler's ``[tcp://]HOST:PORT``, as given
    (whether a scheduler answers there is checked before the run starts)."""
    try:
        host_port(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an address: expected tcp://HOST:PORT"
        ) from None
    return text


def cron_expression(text: str) -> str:
    """argparse type of ``serve --cron``: a cron expression Prefect's schedules accept."""
    from prefect.client.schemas.schedules import CronSchedule

    try:
        CronSchedule(cron=text)
    except ValueError as error:  # pydantic's ValidationError is a ValueError
        errors = getattr(error, "errors", None)
        detail = errors()[0].get("msg") if callable(errors) and errors() else str(error)
        raise argparse.ArgumentTypeError(
            f'{text!r} is not a cron expression ({str(detail).splitlines()[0]}), e.g. "0 3 * * *"'
        ) from None
    return text


def repair_arg(parser: argparse.ArgumentParser) -> None:
    """``--repair`` of the stage commands (``flows.stage.Run.check_files``): what ``da2 verify``
    suggests for a table only that command writes."""
    parser.add_argument(
        "--repair",
        action="store_true",
        help="hash every file the manifest records first (as `da2 verify`), not only those "
        "changed since: what this command wrote that is damaged, even with its size and time "
        "kept, is written again (give the flags it was run with)",
    )


def workers_arg(parser: argparse.ArgumentParser, what: str) -> None:
    """``--workers`` of the stage commands that run one task per object or scene in threads
    (``config.DEFAULT_WORKERS`` by default: Prefect's own pool would be unbounded)."""
    parser.add_argument(
        "--workers",
        type=flag(PosInt),
        default=DEFAULT_WORKERS,
        help=f"{what} at once (threads), ≥ 1: each holds its inputs in memory",
    )


def thread_runner(args: argparse.Namespace) -> Any:
    """The thread pool of ``--workers`` (``workers_arg``); Prefect imported here only."""
    from prefect.task_runners import ThreadPoolTaskRunner

    return ThreadPoolTaskRunner(max_workers=args.workers)


def overwrite_arg(parser: argparse.ArgumentParser) -> None:
    """``--overwrite`` of every export (``da2_tasks.interop.staging``)."""
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace DIR when it holds files (or a warehouse), once the new export is complete",
    )


RUN_FLAGS = ("limit", "seed")  # the config flags beyond --preset/--config: what to ingest, the seed


def add_config_args(parser: argparse.ArgumentParser, flags: tuple[str, ...] = RUN_FLAGS) -> None:
    """--preset, --config and --gripper, and of ``RUN_FLAGS`` those in ``flags`` (a command
    shows only the flags it uses: --limit only where sources are ingested, --seed where a seed
    is drawn)."""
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
        "--gripper",
        type=gripper_flag,
        default=None,
        metavar="NAME|FILE",
        help="the gripper (sampling.gripper): a library name (`da2 gripper list`) or your own "
        "gripper file (`da2 gripper check FILE`; docs/grippers.md); None: the config's, "
        "robotiq_2f85",
    )
    if "limit" in flags:
        parser.add_argument(
            "--limit",
            type=flag(RunConfig, "limit"),
            default=None,
            help="ingest at most N source meshes, N ≥ 1 (None: the preset's limit; all)",
        )
    if "seed" in flags:
        parser.add_argument(
            "--seed",
            type=flag(RunConfig, "seed"),
            default=None,
            help="global seed ≥ 0 (None: the preset's, 0)",
        )


def warehouse_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--warehouse",
        type=Path,
        default=DEFAULT_WAREHOUSE,
        help="warehouse folder (Parquet shards, meshes, cache, da2.duckdb)",
    )


def command(
    subparsers,
    name: str,
    help: str,
    formatter_class,
    func=None,
    *,
    config: bool = False,
    flags: tuple[str, ...] = RUN_FLAGS,
) -> argparse.ArgumentParser:
    """A sub-command's parser with the arguments most share: ``--warehouse``, the config flags
    (``add_config_args``, with ``flags`` of ``RUN_FLAGS``) when ``config``, and ``func`` as its
    ``args.func``; its help line is also its description (``da2 CMD --help`` says what it
    does); its errors are one line (``one_line_errors``)."""
    parser = one_line_errors(
        subparsers.add_parser(name, help=help, description=help, formatter_class=formatter_class)
    )
    warehouse_arg(parser)
    if config:
        add_config_args(parser, flags)
    if func is not None:
        parser.set_defaults(func=func)
    return parser


def missing_warehouse(warehouse: Path) -> str | None:
    """Why ``warehouse`` is not a warehouse (it has no ``tables/``), or None."""
    if (warehouse / "tables").is_dir():
        return None
    return f"no warehouse at {warehouse} (run `da2 dataset` first)"


def require_warehouse(warehouse: Path, command: str | None = None) -> bool:
    """Whether ``warehouse`` is a warehouse; when not, one line on stderr
    (``da2 <command>: error: no warehouse at ...``) and the caller returns EXIT_BAD_INPUT."""
    problem = missing_warehouse(warehouse)
    if problem is not None:
        print(f"da2{' ' + command if command else ''}: error: {problem}", file=sys.stderr)
    return problem is None


def load_config(args: argparse.Namespace, **sections: dict[str, Any]) -> Any:
    """The RunConfig of a command's --preset, --config, --gripper, --limit and --seed, and of
    its own flags as section overrides (``physics={"mu": args.mu}``; a flag not given is None
    and sets nothing); validated: a bad value is one line and exit 2."""
    from da2_tasks.config import load_config

    gripper = getattr(args, "gripper", None)
    if gripper is not None:
        sections["sampling"] = {**sections.get("sampling", {}), "gripper": gripper}
    try:
        config = load_config(
            args.preset,
            args.config,
            limit=getattr(args, "limit", None),  # a command without --limit ingests nothing
            seed=getattr(args, "seed", None),
            **sections,
        )
    except ConfigError as error:
        fail(str(error))
    problem = gripper_problem(config.sampling.gripper)  # a config file's gripper, read now
    if problem is not None:
        fail(f"config field 'sampling.gripper' = {config.sampling.gripper!r}: expected {problem}")
    return config


def summary_line(summary: dict) -> str:
    from flows.stage import RunSummary

    return RunSummary.from_dict(summary).line()


def connect(warehouse: Path, read_only: bool = False, version: str | None = None):
    """A connection to an existing warehouse's views (writes nothing). A damaged shard is
    left out of its view (or served from the compacted layer), named in one warning line on
    stderr. version : a run id, the dataset as of that run (an unknown one: one line, exit 2).
    """
    from da2_tasks.store.warehouse import Warehouse

    if not (warehouse / "tables").is_dir():
        fail(f"no warehouse at {warehouse} (run `da2 dataset` first)")

    def warn(line: str) -> None:
        print(f"da2: warning: damaged shard {line} (`da2 verify` says more)", file=sys.stderr)

    try:
        return Warehouse(warehouse).connect(read_only=read_only, on_damage=warn, version=version)
    except ValueError as error:  # version_filter_views: no such run; names the latest ones
        fail(str(error))


def stage_start() -> int:
    """The timestamp ``finish_stage`` takes: call it before a stage command writes anything."""
    import time

    return time.time_ns()


def finish_stage(command: str, warehouse: Path, since_ns: int, config: Any = None) -> None:
    """The end of a command that wrote shards (``flows.finish.finish_stage``): what it wrote
    recorded in the manifest, the warehouse compacted, ``da2.duckdb`` rewritten. A failed
    compaction is one warning line on stderr, not an error of the command.

    config : the command's RunConfig (its ``compaction`` section) or None (the defaults).
    """
    from flows.finish import finish_stage as finish

    def warn(line: str) -> None:
        print(f"da2 {command}: warning: {line}", file=sys.stderr)

    compaction = getattr(config, "compaction", None)
    finish(warehouse, since_ns, compaction, info=lambda line: print(f"  {line}"), error=warn)


def print_failures(failures: list[str]) -> None:
    """``  FAILED <line>`` per failed task of a command's summary — unless a task failed
    because the disk is full: then that fault is raised (one line and its exit status,
    ``flows.cli.faults``), since every other failure says the same."""
    from flows.stage import disk_full_error

    for line in failures:
        error = disk_full_error(line)
        if error is not None:
            raise error
    for line in failures:
        print(f"  FAILED {line}")


def format_duration(value: Any) -> str:
    """An interval as seconds (under a minute) or h:mm:ss; months/days spelled out."""
    months = days = 0
    if isinstance(value, dt.timedelta):
        total = value.total_seconds()
    else:  # pyarrow MonthDayNano
        months, days, total = value.months, value.days, value.nanoseconds / 1e9
    prefix = (f"{months} months " if months else "") + (f"{days} days " if days else "")
    if abs(total) < 60:
        return f"{prefix}{total:.3g} s"
    sign, total = ("-" if total < 0 else ""), abs(total)
    hours, rest = divmod(round(total), 3600)
    return f"{prefix}{sign}{hours}:{rest // 60:02d}:{rest % 60:02d}"


def _is_duration(value: Any) -> bool:
    return isinstance(value, dt.timedelta) or all(
        hasattr(value, name) for name in ("months", "days", "nanoseconds")
    )


def _pylist(table) -> list[dict]:
    """``table.to_pylist()`` without pandas: pyarrow converts a time-zone-aware timestamp
    through pandas (0.7 s of imports in a fresh `da2 sql`); here the UTC instants are read
    naive and given their zone with zoneinfo (the same datetimes)."""
    import pyarrow as pa

    zoned = [f for f in table.schema if pa.types.is_timestamp(f.type) and f.type.tz]
    if not zoned:
        return table.to_pylist()
    import zoneinfo

    rows = table.drop_columns([f.name for f in zoned]).to_pylist()
    for f in zoned:
        zone = zoneinfo.ZoneInfo(f.type.tz)
        chunks = table.column(f.name).chunks  # the same int64 instants, viewed zone-free
        naive = [v for c in chunks for v in c.view(pa.timestamp(f.type.unit)).to_pylist()]
        for row, v in zip(rows, naive, strict=True):
            row[f.name] = None if v is None else v.replace(tzinfo=dt.UTC).astimezone(zone)
    return rows


def format_table(table, max_rows: int = 100, n_rows: int | None = None) -> str:
    """A plain-text table of a pyarrow Table (lists shown compactly, intervals as durations).

    n_rows : the whole answer's row count when ``table`` holds only its first rows (at least
        ``max_rows`` of them, or all): what the "more rows" and count lines say."""
    columns = table.column_names
    rows = _pylist(table.slice(0, max_rows))

    def show(value) -> str:
        if isinstance(value, float):
            return f"{value:.6g}"
        if isinstance(value, list):
            inner = ", ".join(show(v) for v in value[:4])
            return f"[{inner}{', …' if len(value) > 4 else ''}]"
        if value is not None and _is_duration(value):
            return format_duration(value)
        return "NULL" if value is None else str(value)

    cells = [[show(row[c]) for c in columns] for row in rows]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]
    lines = [
        " | ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True)),
        "-+-".join("-" * w for w in widths),
    ]
    lines += [" | ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in cells]
    total = table.num_rows if n_rows is None else n_rows
    if total > max_rows:
        lines.append(f"… {total - max_rows} more rows")
    lines.append(f"({total} row{'s' if total != 1 else ''})")
    return "\n".join(lines)


SECONDS_PER_MONTH = 30 * 86400  # an interval's month in seconds, as DuckDB's epoch() counts it


def _json_value(value: Any) -> Any:
    """A nested value as JSON holds it: NaN/inf as null, intervals as seconds, other
    non-JSON scalars (dates, decimals, bytes) as their text."""
    if isinstance(value, dict):
        return {str(k): _json_value(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        if all(isinstance(v, tuple) and len(v) == 2 for v in value) and value:
            return {str(k): _json_value(v) for k, v in value}  # a map: [(key, value), ...]
        return [_json_value(v) for v in value]
    if isinstance(value, float):
        return value if value == value and abs(value) != float("inf") else None
    if value is None or isinstance(value, bool | int | str):
        return value
    if _is_duration(value):
        return _seconds(value)
    return str(value)


def _seconds(value: Any) -> float:
    if isinstance(value, dt.timedelta):
        return value.total_seconds()
    return value.months * SECONDS_PER_MONTH + value.days * 86400 + value.nanoseconds / 1e9


def csv_ready(table):
    """``table`` with every column a CSV file can hold: lists, structs and maps as JSON text,
    intervals and durations as seconds (float; a month is ``SECONDS_PER_MONTH``)."""
    import json

    import pyarrow as pa

    columns = []
    for column, schema_field in zip(table.columns, table.schema, strict=True):
        kind = schema_field.type
        nested = pa.types.is_nested(kind)
        interval = pa.types.is_interval(kind) or pa.types.is_duration(kind)
        if not (nested or interval):
            columns.append(column)
            continue
        values = column.to_pylist()
        if nested:
            text = [None if v is None else json.dumps(_json_value(v)) for v in values]
            columns.append(pa.array(text, pa.string()))
        else:
            columns.append(pa.array([None if v is None else _seconds(v) for v in values]))
    return pa.Table.from_arrays(columns, names=table.column_names)
