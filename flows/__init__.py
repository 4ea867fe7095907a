"""Prefect flows and thin tasks of the DA² pipeline."""
