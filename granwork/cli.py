"""``granwork`` command line: one subcommand per module in ``granwork/commands/``.

Bad input raises ``InputError`` anywhere below; it is printed here as one line
(``granwork: error: <field>: <what is allowed>``) with exit status 2 and no traceback.
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys

from granwork import __version__
from granwork.errors import InputError

COMMANDS = ["evaluate", "render", "evolve", "summary", "bench", "response", "sweep", "map",
            "robustness", "modes", "plot", "polish", "tolerance"]


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: same one-line form, exit 2
        self.exit(2, f"granwork: error: {_named_once(message)}\n")


def _named_once(message: str) -> str:
    """argparse puts "argument --x: " before a type function's message; ours name the field
    themselves (they are also raised outside argparse), so the prefix would say it twice."""
    found = re.match(r"argument ([^:]+): ", message)
    if found and any(message[found.end():].startswith(name) for name in found.group(1).split("/")):
        return message[found.end():]
    return message


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="granwork", description="Design granular metamaterials that compute: evaluate, "
                     "render, evolve and analyse 2D disk packings simulated with LAMMPS.",
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"granwork {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f".commands.{name}", __package__)
        except ModuleNotFoundError as err:
            if err.name == f"{__package__}.commands.{name}":
                continue  # a command not built yet
            raise
        p = module.add_parser(sub)
        p.set_defaults(_run=module.run)
    return parser


def run_command(argv: list[str]) -> int:
    """Run one command; bad input raises ``InputError`` (the Python interface's contract)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    return int(args._run(args) or 0)


def main(argv: list[str] | None = None) -> int:
    try:
        return run_command(sys.argv[1:] if argv is None else argv)
    except InputError as err:
        print(f"granwork: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("granwork: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
