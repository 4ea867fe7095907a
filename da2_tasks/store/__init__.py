"""The warehouse: atomic Parquet shards and DuckDB views (``warehouse``), committed SQL run with
bound parameters (``queries``), the SQL itself under ``sql/`` (package data). The table
schemas live in the top-level ``schemas`` package."""
