"""The ``quadhinf`` command line. Each subcommand lives in its own module with ``HELP``, ``DESCRIPTION``,
``EPILOG``, ``add_arguments(parser)`` and ``run(args)``; ``_common.subcommand`` builds its parser."""

from __future__ import annotations

import argparse
import importlib
import sys

from quadhinf.cli._common import subcommand

# subcommand name -> module under quadhinf.cli (see the module docstring for what it defines)
_COMMANDS: dict[str, str] = {
    "reproduce": "reproduce",
    "identify": "identify",
    "design": "design",
    "simulate": "simulate",
    "export-fmu": "export_fmu",
    "flights": "flights",
    "tune": "tune",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quadhinf",
        description="Quadrotor attitude: flight data -> identification -> robust H-inf control at 1 kHz.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, modname in _COMMANDS.items():
        subcommand(sub, name, importlib.import_module(f"quadhinf.cli.{modname}"))
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # the program itself (console script, python -m): a fresh process, which a subcommand may fork
    args.entry_point = argv is None
    if args.command is None:
        parser.print_help()
        return 2
    mod = importlib.import_module(f"quadhinf.cli.{_COMMANDS[args.command]}")
    try:
        return int(mod.run(args) or 0)
    except (ValueError, TypeError, FileNotFoundError, RuntimeError) as exc:
        print(f"quadhinf {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"quadhinf {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
