"""Prefect flows and thin tasks of the DA² pipeline, one module per stage, and the CLI.

``objects`` (ingest), ``grasps`` (sample, label), ``scenes`` (render) hold the tasks;
``pipeline`` composes them into the ``dataset`` flow; ``keys`` builds their cache keys;
``schedule`` serves the flow on a cron schedule; ``cli`` is the ``da2`` command.
"""

from flows.env import configure_prefect_env

configure_prefect_env()  # before any flows module imports Prefect
