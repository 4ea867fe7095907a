"""The query API: committed SQL files run with bound parameters over a warehouse's views.

Every statistic of the report comes from one file under ``da2_tasks/store/sql/queries/`` (one
question per file, named for what it answers, ``$name`` parameters bound, never formatted in).

A query is named by its file's stem, and only the committed names exist: ``query_text`` refuses
any other name (``../x``, an absolute path, a file the package does not ship), so ``da2 sql
--query NAME`` can run nothing but these files. Every statement, committed or typed by a user,
passes ``read_only_statements`` (SELECT and EXPLAIN only) before it reaches DuckDB.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pyarrow as pa

from da2_tasks.store.files import SQL_DIR
from da2_tasks.store.query_cache import cached_query, stored_query_result
from da2_tasks.store.warehouse import Warehouse

QUERY_DIR = SQL_DIR / "queries"
_PARAMETER = re.compile(r"\$([A-Za-z_][A-Za-z0-9_]*)")


READ_ONLY_STATEMENTS = ("SELECT", "EXPLAIN")  # the statement kinds a query may hold


class QueryError(ValueError):
    """A committed query that does not exist or was given the wrong parameters."""


class QueryRefused(PermissionError):
    """SQL holding a statement that is not read-only (``READ_ONLY_STATEMENTS``)."""


def query_names() -> list[str]:
    """Names of the committed queries (file stems under da2_tasks/store/sql/queries/)."""
    return sorted(p.stem for p in QUERY_DIR.glob("*.sql"))


def query_text(name: str) -> str:
    """The SQL of the committed query ``name``; QueryError for any name not in
    ``query_names()`` (a path, ``../name``, a file that is not shipped)."""
    known = query_names()
    if name not in known:
        raise QueryError(f"no committed query {name!r}; known: {known}")
    return (QUERY_DIR / f"{name}.sql").read_text()


def read_only_statements(con, sql: str) -> list:
    """The statements of ``sql`` (DuckDB's parser), each SELECT or EXPLAIN; QueryRefused
    naming the first other kind (COPY, ATTACH, SET, CREATE, ...), QueryError when there is
    none. A sandboxed connection (``Warehouse.connect(read_only=True)``) cannot reach files
    outside the warehouse; this filter keeps it from writing inside it."""
    statements = con.extract_statements(sql)
    if not statements:
        raise QueryError("no SQL statement given")
    for statement in statements:
        kind = statement.type.name
        if kind not in READ_ONLY_STATEMENTS:
            raise QueryRefused(
                f"{kind} statements are refused: da2 sql is read-only (SELECT and EXPLAIN only)"
            )
    return statements


def query_parameters(sql: str) -> set[str]:
    """The ``$name`` parameters a query binds (comments ignored)."""
    code = "\n".join(line.split("--", 1)[0] for line in sql.splitlines())
    return set(_PARAMETER.findall(code))


def _check_parameters(name: str, sql: str, params: dict) -> None:
    wanted = query_parameters(sql)
    if wanted != set(params):
        raise QueryError(f"query {name!r} binds {sorted(wanted)}, got {sorted(params)}")


def run_query(con, name: str, **params: Any) -> pa.Table:
    """Run ``da2_tasks/store/sql/queries/<name>.sql`` with bound parameters (a pyarrow Table).

    Raises QueryError when a parameter the query binds is missing or an unknown one is given,
    QueryRefused when its SQL is not read-only (``read_only_statements``).
    A result over a compacted version with no newer shard comes from ``query_cache.cached_query``
    (computed once per version and parameter set).
    """
    sql = query_text(name)
    _check_parameters(name, sql, params)

    read_only_statements(con, sql)  # committed SQL passes the filter user SQL passes

    def compute() -> pa.Table:
        relation = con.sql(sql, params=params) if params else con.sql(sql)
        return relation.to_arrow_table()

    # Over a compacted version with no newer shard the result is stored beside the version
    # and read back by the next call (the run's end warms the parameterless ones).
    return cached_query(con, name, sql, params, compute)


def stored_result(root: Path, name: str, **params: Any) -> Path | None:
    """The Parquet file holding ``run_query(connect(root), name, **params)``'s answer when it
    is stored and current (``query_cache.stored_query_result``), else None: a reader that wants
    only part of a stored answer (``da2 sql --query`` prints its first rows and its row count)
    reads it without opening a connection. QueryError as ``run_query``."""
    sql = query_text(name)
    _check_parameters(name, sql, params)
    return stored_query_result(Path(root), name, sql, params)


def rows(con, name: str, **params: Any) -> list[dict]:
    """``run_query`` as a list of row dicts."""
    return run_query(con, name, **params).to_pylist()


def connect(root: Path):
    """A connection with every view, over the compacted layer when there is one (writes
    nothing; a table without shards is an empty view; a damaged shard never fails it, see
    ``Warehouse.connect``)."""
    return Warehouse(Path(root)).connect()
