"""What names and tags a flow run in the Prefect UI: the command, preset, warehouse and γ.

``flows.stage.run_in_warehouse`` names every flow run it starts ``run_name(...)`` — ``dataset
warehouse (tiny)``, ``reach warehouse (default)``, ``stats gamma-sweep γ=0.2 warehouse
(tiny)`` — and tags it (``da2``, ``command:…``, ``warehouse:…``, ``preset:…``, ``gamma:…``), so
runs can be told apart and filtered in the UI instead of carrying Prefect's random names. The
CLI says which command and preset are running (``labelled``, around every command); the
γ-sweep adds its γ. No Prefect import here: the CLI sets the labels before it knows whether a
flow will run.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class RunLabels:
    """What names and tags a flow run besides its flow (``run_name``); None: not known.

    command : the ``da2`` command that started it (default: the flow's name)
    preset : the configuration preset (a flow's own ``preset`` parameter wins)
    warehouse : the warehouse it is named after (default: its folder's name)
    gamma : the friction-cone γ of a γ-sweep run
    """

    command: str | None = None
    preset: str | None = None
    warehouse: str | None = None
    gamma: float | None = None


_LABELS: contextvars.ContextVar[RunLabels | None] = contextvars.ContextVar(
    "da2_run_labels", default=None
)


def current() -> RunLabels:
    """The labels of the flow runs started now (``labelled``; none given: all None)."""
    return _LABELS.get() or RunLabels()


@contextlib.contextmanager
def labelled(**labels: Any) -> Iterator[RunLabels]:
    """Name and tag the flow runs started inside (``run_in_warehouse``) with ``labels``
    (``RunLabels`` fields; those given replace the enclosing ones)."""
    token = _LABELS.set(dataclasses.replace(current(), **labels))
    try:
        yield current()
    finally:
        _LABELS.reset(token)


def run_name(flow_name: str, root: Path, preset: str | None = None) -> tuple[str, list[str]]:
    """(flow-run name, tags) of a run of ``flow_name`` over the warehouse ``root``: the
    command, γ, the warehouse's name and the preset (``preset``: the flow's own, else the
    label's), e.g. ``dataset warehouse (tiny)`` tagged ``da2``, ``command:dataset``,
    ``warehouse:warehouse``, ``preset:tiny``."""
    labels = current()
    command = labels.command or flow_name
    preset = preset or labels.preset
    warehouse = labels.warehouse or root.name
    gamma = None if labels.gamma is None else f"{labels.gamma:g}"
    words = [command, *([f"γ={gamma}"] if gamma else []), warehouse]
    name = " ".join(words) + (f" ({preset})" if preset else "")
    tags = ["da2", f"command:{command}", f"warehouse:{warehouse}"]
    tags += [f"flow:{flow_name}"] if command != flow_name else []
    tags += [f"preset:{preset}"] if preset else []
    tags += [f"gamma:{gamma}"] if gamma else []
    return name, tags
