"""`servoshark decode CAPTURE`: every frame on the wire, one line each."""
from __future__ import annotations

import argparse
import sys

from analyzer.errors import UsageError
from analyzer.filters import FilterError, compile_filter
from analyzer.output.jsonl import CsvSink, JsonlSink, JsonSink
from analyzer.output.records import record
from analyzer.output.text import TextSink
from analyzer.pipeline import DEFAULT_BAUD, decode
from analyzer.sources import CaptureError, formats, open_capture
from dissectors import field_names

SINKS = {"text": TextSink, "jsonl": JsonlSink, "json": JsonSink, "csv": CsvSink}


def add_subparser(subparsers) -> None:
    fmts = ", ".join(name for name, _ in formats())
    p = subparsers.add_parser(
        "decode",
        help="decode a capture: one line a frame",
        description="Decode a capture of the servo bus: every frame and every run of junk bytes,\n"
        f"in order. Capture formats ({fmts}) are recognised by their\n"
        "content, then their suffix; '-' reads standard input.",
        epilog="examples:\n  servoshark decode captures/polling.pcapng\n"
        "  servoshark decode bus.pcapng -Y 'servo == 1 && cmd == data_monitor' -V\n"
        "  servoshark decode bus.bin --format jsonl | jq .units",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("capture", metavar="CAPTURE", help="capture file, or - for standard input")
    p.add_argument("-Y", "--filter", metavar="FILTER",
                   help="display filter, e.g. 'servo == 3 && cmd == read_position', '!checksum_ok', "
                   "'position_deg > 90', 'junk'")
    p.add_argument("--format", choices=tuple(SINKS), default="text",
                   help="output format (default: text); jsonl is the stable machine-readable stream")
    p.add_argument("-V", "--verbose", action="store_true", help="text: print the field tree of each frame")
    p.add_argument("-x", "--hex", action="store_true", help="text: print each frame's bytes by field")
    p.add_argument("--baud", type=_baud, default=DEFAULT_BAUD,
                   help=f"line rate, for placing the bytes of a timestamped read in time (default {DEFAULT_BAUD})")
    p.set_defaults(func=_do_decode)


def _baud(text: str) -> int:
    try:
        baud = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a baud rate: {text!r}") from None
    if baud <= 0:
        raise argparse.ArgumentTypeError(f"not a baud rate: {text!r}")
    return baud


def _do_decode(args) -> int:
    keep = None
    if args.filter is not None:
        try:
            keep = compile_filter(args.filter, field_names())
        except FilterError as e:
            raise UsageError(f"bad filter {args.filter!r}: {e}") from None
    warnings: list[str] = []
    try:
        capture = open_capture(args.capture, warn=warnings.append)
    except CaptureError as e:
        raise UsageError(str(e)) from None
    out = sys.stdout
    if args.format == "text":
        sink = TextSink(out, verbose=args.verbose, hex=args.hex)
    else:
        sink = SINKS[args.format](out)
    try:
        for item in decode(capture.chunks, baud=args.baud):
            if keep is None or keep(record(item)):
                sink.write(item)
            _warn(warnings)
    except CaptureError as e:
        sink.close()
        out.flush()
        raise UsageError(str(e)) from None
    sink.close()
    _warn(warnings)
    return 0


def _warn(warnings: list[str]) -> None:
    while warnings:
        print(f"servoshark: warning: {warnings.pop(0)}", file=sys.stderr)

