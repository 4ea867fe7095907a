"""How ``da2 --help`` reads: the commands in four groups with a three-line start, and each
command's flags with their defaults printed once.

``GROUPS`` names every command's group (build / inspect / learn / export); a command no group
names is listed under "other" (``tests/test_cli_help.py`` fails on one, so a new command gets a
group). ``Formatter`` is every parser's help formatter: argparse's defaults formatter, except
that it adds "(default: …)" only where the help text does not already say what the default is
and the default is a value (not None, False or a required flag's).
"""

from __future__ import annotations

import argparse
import textwrap

START_HERE = (
    ("da2 dataset --preset tiny", "build a small dataset into ./warehouse (minutes on a laptop)"),
    ("da2 stats --no-sweep", "write warehouse/reports/report.html: every number and figure"),
    ("da2 sql --list", "the committed queries, with their parameters and example values"),
)
GROUPS: dict[str, tuple[str, ...]] = {
    "build": ("dataset", "render", "physics", "lift", "reach", "serve", "compact"),
    "inspect": ("info", "stats", "card", "show", "sql", "verify", "versions", "config", "gripper"),
    "learn": ("cloud-pairs", "train", "evaluate", "select", "closed-loop"),
    "export": ("export", "export-cloud", "export-model", "import"),
}
GROUP_TITLES = {
    "build": "build the dataset (each stage cached; `dataset` runs them all)",
    "inspect": "look at what a warehouse holds",
    "learn": "train, evaluate and use Dual-PointNetGPD",
    "export": "data in and out (h5, Parquet, Hugging Face, clouds)",
    "other": "other commands",
}
HELP_WIDTH = 100  # the grouped list's width [characters]
NAME_WIDTH = 14  # the command column's width [characters]


def _says_its_default(help_text: str) -> bool:
    words = help_text.lower()
    return "default" in words or "%(default)" in words or "(none:" in words


class Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's defaults formatter without repeats: "(default: X)" only when the help does
    not already name the default and X is a value a user could type."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            default is None
            or default is False
            or default is argparse.SUPPRESS
            or action.required
            or _says_its_default(text)
            or (isinstance(default, list | tuple) and not default)
        ):
            return text
        return super()._get_help_string(action)


def group_of(command: str) -> str:
    """The group a command is listed in ("other" when ``GROUPS`` names none)."""
    return next((g for g, names in GROUPS.items() if command in names), "other")


def start_here(tagline: str) -> str:
    """The top-level help's description: the tagline and the three commands to start with."""
    lines = [tagline, "", "start here:"]
    lines += [f"  {command:<28} {what}" for command, what in START_HERE]
    return "\n".join(lines)


def grouped_commands(summaries: dict[str, str]) -> str:
    """The top-level help's epilog: every command with its one-line summary under its group.
    summaries : {command: help line} (argparse's)."""
    lines: list[str] = []
    groups: dict[str, list[str]] = {}
    for command in summaries:
        groups.setdefault(group_of(command), []).append(command)
    for group in [*GROUPS, "other"]:
        if group not in groups:
            continue
        lines += ["", f"{group}: {GROUP_TITLES[group]}"]
        ordered = sorted(
            groups[group],
            key=lambda c: GROUPS.get(group, ()).index(c) if c in GROUPS.get(group, ()) else 99,
        )
        for command in ordered:
            wrapped = textwrap.wrap(summaries[command], HELP_WIDTH - NAME_WIDTH - 4) or [""]
            lines.append(f"  {command:<{NAME_WIDTH}}  {wrapped[0]}")
            lines += [f"  {'':<{NAME_WIDTH}}  {more}" for more in wrapped[1:]]
    lines += ["", "`da2 COMMAND --help` shows a command's flags; docs/running.md says more."]
    return "\n".join(lines[1:])


def summaries_of(subparsers: argparse._SubParsersAction) -> dict[str, str]:
    """{command: its one-line help} of a subparsers action, in registration order (argparse
    keeps the help lines on the action's choice entries, not on the parsers)."""
    return {action.dest: action.help or "" for action in subparsers._choices_actions}
