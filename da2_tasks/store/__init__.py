"""The warehouse: atomic Parquet shards and DuckDB views (``warehouse``), committed SQL run with
bound parameters (``queries``), the SQL itself under ``sql/`` (package data), the score
defaults the views fall back on, generated from ``ScoreConfig`` (``score_defaults``). The table
schemas and their records live in the top-level ``schemas`` package."""
