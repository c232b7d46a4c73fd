"""`servoshark`: the command line. One module per subcommand in analyzer/commands/.

Each subcommand module has `add_subparser(subparsers)`, which registers it and
sets `func` to its `_do_<name>(args)`; the root only wires them and turns errors
into one line (`--debug` shows the traceback). Every run builds every parser, so a
subcommand module imports at its top only what its parser needs: what its command
runs on (the dissectors, the rules, the readers and writers) is imported by the
command when it runs.
"""
from __future__ import annotations

import argparse
import codecs
import functools
import importlib
import io
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from . import __version__
from .errors import UsageError

SUBCOMMANDS = ("decode", "check", "stats", "view", "diff", "export", "record", "sim", "demo", "ports",
               "completion", "wireshark")
EXIT_USAGE = 2
DEBUG_HELP = "show the traceback of an error"


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors as one `servoshark: error:` line and exit 2."""

    commands: argparse._SubParsersAction[_Parser]  # the root's subcommands, set by build_parser

    def error(self, message: str) -> NoReturn:  # noqa: D401 - argparse's name
        raise UsageError(f"{message} (see '{self.prog} --help')")

    def parse_args(  # type: ignore[override]  # one signature for argparse's overloads: the program calls this one
            self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None) -> argparse.Namespace:
        # What no parser knows is the subcommand's to report, so its help is the one named.
        argv = sys.argv[1:] if args is None else list(args)
        parsed, extra = self.parse_known_args(argv, namespace)
        if extra:
            sub = getattr(parsed, "command", None)
            after = sub is not None and argv.index(sub) < argv.index(extra[0])
            named = self.commands.choices[sub] if sub is not None and after else self
            named.error(f"unrecognized arguments: {' '.join(extra)}")
        return parsed


class OutputError(Exception):
    """Standard output cannot be written (a full disk, an I/O error): not a bug, and not the input's fault."""


class _Stdout(io.TextIOWrapper):
    """Standard output whose write errors are OutputErrors; a closed pipe stays a BrokenPipeError."""

    def write(self, s: str) -> int:
        try:
            return super().write(s)
        except BrokenPipeError:
            raise
        except OSError as e:
            raise OutputError(f"{self.name}: {e.strerror or e}") from None

    def flush(self) -> None:
        try:
            super().flush()
        except BrokenPipeError:
            raise
        except OSError as e:
            raise OutputError(f"{self.name}: {e.strerror or e}") from None


# What an output encoding without them (ASCII, say) gets for the characters of the text view;
# any other character is escaped as JSON escapes it, so that JSON stays JSON.
_PLAIN = {"°": "deg", "µ": "u"}


def _plain(e: UnicodeError) -> tuple[str, int]:
    if not isinstance(e, UnicodeEncodeError):  # registered for standard output's encoding only
        raise e
    import json  # only for a character the encoding lacks

    text = e.object[e.start:e.end]
    return "".join(_PLAIN.get(c) or json.dumps(c)[1:-1] for c in text), e.end


codecs.register_error("servoshark.plain", _plain)


def _open_stdout() -> None:
    out = sys.stdout
    if type(out) is io.TextIOWrapper:  # not under a test's capture
        # A second writer on the same buffer: sys.__stdout__ stays usable for whoever holds it.
        out.flush()
        sys.stdout = _Stdout(out.buffer, encoding=out.encoding, errors="servoshark.plain",
                             line_buffering=out.line_buffering)


def _drop_stdout() -> None:
    """What standard output could not take is dropped, so Python's own flush at exit fails no more."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, io.UnsupportedOperation):
        pass


def version() -> str:
    from .core import IN_USE

    return f"servoshark {__version__} ({IN_USE})"


def _asks_version(argv: list[str]) -> bool:
    """`servoshark [--debug] --version`: answered before any parser is built."""
    return "--version" in argv and all(a in ("--version", "--debug") for a in argv)


@functools.cache  # one per run: completion and the help of a bare `servoshark` reuse it
def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="servoshark",
        description="Protocol analyzer and bus sniffer for the UART/RS485 bus-servo protocol "
        "(commands 12 4C, responses 05 1C).",
    )
    parser.add_argument("--version", action="version", version=version())
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND", dest="command", parser_class=_Parser)
    parser.commands = subparsers
    for name in SUBCOMMANDS:
        importlib.import_module(f".commands.{name}", __package__).add_subparser(subparsers)
    for sub in {id(p): p for p in subparsers.choices.values()}.values():
        # After the subcommand too; SUPPRESS, so that its absence there does not undo it before.
        sub.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=DEBUG_HELP)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    debug = "--debug" in argv
    _open_stdout()
    try:
        if _asks_version(argv):
            print(version())
            return 0
        args = build_parser().parse_args(argv)
        if not hasattr(args, "func"):
            build_parser().print_help(sys.stderr)
            return EXIT_USAGE
        code = args.func(args) or 0
        sys.stdout.flush()  # a full disk is found here, while it can still be said
        return code
    except (UsageError, OutputError) as e:
        if debug:
            raise
        print(f"servoshark: error: {e}", file=sys.stderr)
        if isinstance(e, OutputError):
            _drop_stdout()
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader (head, less) went away: not an error of ours.
        _drop_stdout()  # what is still buffered for it goes nowhere, not into an error at exit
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
