"""Prefect flows and thin tasks of the DA² pipeline, one module per stage, and the CLI.

Tasks per stage: ``objects`` (ingest), ``grasps`` (sample, label), ``physics`` (payload,
lift), ``scenes`` (render), ``reach``, ``learning`` (splits, crops, training, evaluation),
``select`` (camera clouds, the closed loop). ``pipeline`` composes them into the ``dataset``
flow, ``per_object`` runs an object's stages as one task (``--tasks object``), ``stage`` runs
every stage flow against a warehouse and keeps its accounts (``run_in_warehouse``, ``Run``,
``RunSummary``), ``finish`` ends every command that writes shards, ``artifacts`` records a
run's figures in the UI, ``labels`` names and tags its flow runs. Around them: ``keys`` (every
cache key), ``env`` (Prefect's environment, set before Prefect is imported), ``server`` (the
API a run reports to), ``runners`` (``--runner process``), ``schedule`` (``da2 serve``), and
``cli``, the ``da2`` command.
"""

from flows.env import configure_prefect_env

configure_prefect_env()  # before any flows module imports Prefect
