"""The ``da2`` command line: one module per group of sub-commands.

``core`` (dataset, serve, sql, verify, info, config), ``scenes`` (render, show scene),
``stats`` (stats, show object, card), ``interop`` (export, import), ``physics`` (physics,
lift), ``reach`` (reach, show arms), ``select`` (select, export-cloud, closed-loop),
``learning`` (train, evaluate), ``scale`` (compact, versions), ``gripper`` (gripper check,
show, list), ``publish`` (export model); ``common`` holds the argument helpers they share,
``extras`` the optional extra each command needs and ``help`` the grouped ``da2 --help`` and
the help formatter. Each command module's
``register(subparsers, show, formatter_class)`` adds its parsers, whose defaults carry ``func``;
``show`` is the sub-command set of ``da2 show``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from flows.cli import extras, help
from flows.cli.common import one_line_errors

COMMAND_MODULES: tuple[str, ...] = (
    "flows.cli.core",
    "flows.cli.scenes",
    "flows.cli.stats",
    "flows.cli.interop",
    "flows.cli.physics",
    "flows.cli.reach",
    "flows.cli.select",
    "flows.cli.learning",
    "flows.cli.scale",
    "flows.cli.gripper",
    "flows.cli.publish",
)


def build_parser() -> argparse.ArgumentParser:
    fmt = help.Formatter
    parser = one_line_errors(  # an unknown flag of any command is reported here
        argparse.ArgumentParser(
            prog="da2",
            usage="da2 [-h] COMMAND ...",
            formatter_class=argparse.RawDescriptionHelpFormatter,  # the grouped list, as written
            description=help.start_here(
                "Dual-arm grasp datasets for large objects (DA², Zhai et al. 2022)"
            ),
        )
    )
    # The commands are listed by group in the epilog (help.grouped_commands), not flat.
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", help=argparse.SUPPRESS, prog="da2"
    )
    show_parser = one_line_errors(
        sub.add_parser("show", help="draw warehouse contents as pictures", formatter_class=fmt)
    )
    show = show_parser.add_subparsers(dest="what", required=True)
    for module in COMMAND_MODULES:
        importlib.import_module(module).register(sub, show, fmt)
    parser.epilog = help.grouped_commands(help.summaries_of(sub))
    return parser


# `da2 export cloud SCENE` = `da2 export-cloud`, `da2 export model DIR` = `da2 export-model`
ALIASES = {("export", "cloud"): ["export-cloud"], ("export", "model"): ["export-model"]}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    for prefix, replacement in ALIASES.items():
        if tuple(argv[: len(prefix)]) == prefix:
            argv = replacement + argv[len(prefix) :]
    args = build_parser().parse_args(argv)
    missing = extras.missing_extras(args)  # one line, exit 2, before anything runs
    if missing is not None:
        print(missing, file=sys.stderr)
        return 2
    from flows.cli.faults import guarded
    from flows.labels import labelled

    paths = [getattr(args, name, None) for name in ("dir", "out", "warehouse")]
    preset = getattr(args, "preset", None)  # the flow runs' names and tags say both
    with (
        labelled(command=args.command, preset=preset),
        guarded(args.command, [p for p in paths if isinstance(p, Path)]) as call,
    ):
        return call(lambda: int(args.func(args)))


if __name__ == "__main__":
    sys.exit(main())
