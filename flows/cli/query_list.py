"""``da2 sql --list``: every committed query with what it answers, its parameters, what each
means and a value to try.

The queries are the files of ``da2_tasks/store/sql/queries/`` (``store.queries.query_names``);
what one answers is the first sentence of its leading comment. ``PARAMETERS`` says what each
``$name`` means and gives an example value, per query where the same name means another thing
(``k``: the best pairs drawn, or the ranks counted); a committed query with a parameter this
table lacks fails ``tests/test_cli_help.py``.
"""

from __future__ import annotations

import re
import sys
import textwrap
from dataclasses import dataclass
from typing import TextIO

# $name → (what it is, example value); "query:name" entries override for one query.
PARAMETERS: dict[str, tuple[str, str]] = {
    "bins": ("equal bins of the histogram", "40"),
    "k": ("how many of the best", "10"),
    "object_top_pairs:k": ("the best pairs returned (the report draws 30)", "30"),
    "learning_ranking:k": ("the ranks counted by top-k precision (docs/spec.md §8: 10)", "10"),
    "model_id": (
        'a trained model (`da2 sql "select model_id, finished_at from models"`)',
        "d3470e930e8587b4",
    ),
    "object_id": (
        'an object (`da2 sql "select object_id, source_name from objects"`)',
        "85abb99f4e8f1875",
    ),
    "paper_medium": ("the 'paper' preset's medium threshold (paper §IV-C)", "0.85"),
    "paper_good": ("the 'paper' preset's good threshold (paper §IV-C)", "0.92"),
    "split": ("a split of the splits table: train, val or test", "test"),
    "split_objects:split": ("a split of the splits table: train, val or test", "train"),
    "setup": (
        "an arm setup, a file of da2_tasks/reach/arms/ (ur5e_pair, fr3_pair)",
        "ur5e_pair",
    ),
    "usable_only": (
        "true: only usable scene pairs (visible, free of the table: the training samples); "
        "false: all",
        "false",
    ),
    "n": ("how many rows of each kind", "10"),
    "objects_with_pair_count:n": ("an imported file's number of pairs (`da2 import`)", "300"),
    "omega_min": ("an imported file's smallest ω", "0.00044"),
    "omega_max": ("an imported file's largest ω", "0.68"),
    "msv_min": ("an imported file's smallest σ_m [m]", "0.0021"),
    "msv_max": ("an imported file's largest σ_m [m]", "0.048"),
    "tol": ("the tolerance the measures are matched within", "1e-9"),
    "scene_ids": (
        "a list of scene ids: from Python, run_query(con, 'selection_report', "
        "scene_ids=[...]) (--param passes one text value)",
        "['294bef7799036689-000']",
    ),
    "n_boot": ("bootstrap draws of the 95 % interval (`da2 closed-loop` takes 2,000)", "2000"),
    "seed": ("the seed of the bootstrap draws (`da2 closed-loop` takes 0)", "0"),
}
WIDTH = 100  # characters of a listing line


@dataclass(frozen=True)
class QueryEntry:
    """One committed query as the listing shows it. parameters : (name, meaning, example)"""

    name: str
    summary: str
    parameters: tuple[tuple[str, str, str], ...]


def parameter_doc(query: str, name: str) -> tuple[str, str]:
    """(meaning, example value) of ``$name`` in ``query``; KeyError when ``PARAMETERS`` has
    none."""
    return PARAMETERS.get(f"{query}:{name}") or PARAMETERS[name]


def summary_of(sql: str) -> str:
    """The first sentence of a query's leading comment."""
    comment = []
    for line in sql.splitlines():
        if not line.startswith("--"):
            break
        comment.append(line[2:].strip())
    text = " ".join(comment)
    end = re.search(r"\.(\s|$)", text)
    return text[: end.start()] if end else text


def catalogue() -> list[QueryEntry]:
    """Every committed query, by name."""
    from da2_tasks.store.queries import query_names, query_parameters, query_text

    entries = []
    for name in query_names():
        sql = query_text(name)
        parameters = tuple((p, *parameter_doc(name, p)) for p in sorted(query_parameters(sql)))
        entries.append(QueryEntry(name, summary_of(sql), parameters))
    return entries


def print_query_list(out: TextIO = sys.stdout) -> int:
    """Print the catalogue (``da2 sql --list``); returns the exit status (0)."""
    entries = catalogue()
    print(
        f"{len(entries)} committed queries (da2_tasks/store/sql/queries/NAME.sql); run one with "
        "da2 sql --query NAME [--param NAME=VALUE ...]",
        file=out,
    )
    for entry in entries:
        print(f"\n{entry.name}", file=out)
        for line in textwrap.wrap(entry.summary, WIDTH - 4):
            print(f"    {line}", file=out)
        for name, meaning, example in entry.parameters:
            text = f"${name}: {meaning}; e.g. {example}"
            for i, line in enumerate(textwrap.wrap(text, WIDTH - 6)):
                print(f"    {'  ' if i else '- '}{line}", file=out)
        if entry.parameters:
            given = " ".join(f"--param {n}={e}" for n, _, e in entry.parameters)
            print(f"    e.g. da2 sql --query {entry.name} {given}", file=out)
    return 0
