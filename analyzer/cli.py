"""`servoshark`: the command line. One module per subcommand in analyzer/commands/.

Each subcommand module has `add_subparser(subparsers)`, which registers it and
sets `func` to its `_do_<name>(args)`; the root only wires them and turns errors
into one line (`--debug` shows the traceback).
"""
from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .errors import UsageError

SUBCOMMANDS = ("decode", "check", "stats", "view", "record", "sim", "demo", "ports")
EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors as one `servoshark: error:` line and exit 2."""

    def error(self, message: str):  # noqa: D401 - argparse's name
        raise UsageError(f"{message} (see '{self.prog} --help')")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="servoshark",
        description="Protocol analyzer and bus sniffer for the UART/RS485 bus-servo protocol "
        "(commands 12 4C, responses 05 1C).",
    )
    parser.add_argument("--version", action="version", version=f"servoshark {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND", parser_class=_Parser)
    for name in SUBCOMMANDS:
        importlib.import_module(f".commands.{name}", __package__).add_subparser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    debug = "--debug" in argv
    try:
        args = build_parser().parse_args(argv)
        if not hasattr(args, "func"):
            build_parser().print_help(sys.stderr)
            return EXIT_USAGE
        return args.func(args) or 0
    except UsageError as e:
        if debug:
            raise
        print(f"servoshark: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader (head, less) went away: not an error of ours.
        sys.stderr.close()
        return 0
    except Exception as e:  # a bug: still one line, unless --debug
        if debug:
            raise
        print(f"servoshark: error: internal error: {type(e).__name__}: {e} (run with --debug for the traceback)",
              file=sys.stderr)
        return 70


if __name__ == "__main__":
    sys.exit(main())
