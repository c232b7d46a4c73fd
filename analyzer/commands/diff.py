"""`servoshark diff GOLDEN NEW`: two captures compared transaction by transaction, for CI."""
from __future__ import annotations

import argparse
import difflib
import sys

from analyzer.errors import UsageError
from analyzer.options import MS

from .argtypes import tolerance_ns
from .common import add_analysis_args, add_capture_args, consume, open_events, port_lost

EXIT_EQUAL, EXIT_DIFFER, EXIT_BAD_INPUT = 0, 1, 2
# Frame facts a key holds beside the fields and units (see analyzer.diff.frame_key).
_OTHER_NAMES = ("checksum_ok", "truncated", "malformed", "content", "raw")
FORMATS = ("text", "json", "junit")  # analyzer.diff.WRITERS, named without importing the dissectors


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "diff",
        help="compare two captures transaction by transaction: exit 1 when they differ",
        description="Compare a capture with a golden one, transaction by transaction (a command and the\n"
        "answers it got), aligned as a sequence and never by absolute time: commands and answers\n"
        "missing or added, fields that changed (in units), findings that appeared or cleared,\n"
        "intervals and latencies that moved by more than --time-tolerance.\n"
        "Exit 0 when they are equal, 1 when they differ, 2 for bad input or a port lost part way.",
        epilog="examples:\n  servoshark diff golden.pcapng run.pcapng\n"
        "  servoshark diff golden.pcapng run.pcapng --ignore temperature --ignore voltage\n"
        "  servoshark diff golden.pcapng run.pcapng --time-tolerance 2ms --format junit > diff.xml",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_capture_args(p, ("golden", "new"))
    p.add_argument("--ignore", action="append", default=[], metavar="FIELD", type=_field,
                   help="a field or unit not to compare, e.g. temperature (its units go with it, and the value of a "
                   "read_data or write_data of the data_id of that name; repeatable)")
    p.add_argument("--time-tolerance", type=tolerance_ns, default=MS, metavar="TIME",
                   help="intervals and latencies may move this much: 1ms (the default), 500us, 0.002s; "
                   "a bare number is ms")
    p.add_argument("--no-timing", action="store_true",
                   help="compare no intervals, latencies or timing findings")
    p.add_argument("--format", choices=FORMATS, default="text",
                   help="output format (default: text); junit has one testcase per command and servo, for CI")
    add_analysis_args(p)
    p.set_defaults(func=_do_diff)


def _field(name: str) -> str:
    from dissectors import field_names  # only when --ignore is given

    known = field_names()
    if name in known or name in _OTHER_NAMES:
        return name
    near = difflib.get_close_matches(name, [*known, *_OTHER_NAMES], n=1)
    raise argparse.ArgumentTypeError(f"no field {name!r}" + (f"; did you mean {near[0]!r}?" if near else ""))


def _do_diff(args: argparse.Namespace) -> int:
    from analyzer.diff import WRITERS, Builder, Ignore, Report, Side, compare

    if args.golden == "-" and args.new == "-":
        raise UsageError("only one of GOLDEN and NEW can be standard input")
    ignore = Ignore(args.ignore)
    sides, lives = [], []
    for path in (args.golden, args.new):
        warnings: list[str] = []
        chain, stream = open_events(argparse.Namespace(**{**vars(args), "capture": path}), warnings)
        capture = chain.capture
        builder = Builder(Side(capture.timing, ignore))
        consume(stream, builder.add, "read", warnings)
        sides.append(builder.finish())
        lives.append(capture.live)
    golden, new = sides
    result = compare(golden, new, tolerance_ns=args.time_tolerance, timing=not args.no_timing)
    WRITERS[args.format](Report(args.golden, args.new, golden, new, result, args.time_tolerance, args.ignore),
                         sys.stdout)
    sys.stdout.flush()
    # Each lost port is said; what came before it is compared, but that is no verdict on the run.
    lost = [port_lost(live, "the comparison covers what was received before it") for live in lives]
    if any(lost):
        return EXIT_BAD_INPUT
    return EXIT_EQUAL if result.equal else EXIT_DIFFER
