"""`servoshark decode CAPTURE`: every frame on the wire, one line each, with pairing and findings."""
from __future__ import annotations

import argparse
import sys
from collections import Counter

from analyzer.errors import UsageError
from analyzer.filters import FilterError, compile_filter
from analyzer.model import Decoded, Event
from analyzer.output.jsonl import CsvSink, JsonlSink, JsonSink
from analyzer.output.records import filter_record
from analyzer.output.summary import plural
from analyzer.output.text import TextSink
from dissectors import field_names

from .common import add_analysis_args, add_capture_args, consume, open_events, port_lost

SINKS = {"text": TextSink, "jsonl": JsonlSink, "json": JsonSink, "csv": CsvSink}


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "decode",
        help="decode a capture: one line a frame",
        description="Decode a capture of the servo bus: every frame and every run of junk bytes,\n"
        "in order, with the command each response answers and the findings of the rules.\n"
        "Capture formats are recognised by their content, then their suffix; '-' reads\n"
        "standard input.",
        epilog="examples:\n  servoshark decode captures/polling.pcapng\n"
        "  servoshark decode bus.pcapng -Y 'servo == 1 && cmd == data_monitor' -V\n"
        "  servoshark decode bus.bin --format jsonl | jq .units\n"
        "  servoshark decode bus.pcapng -Y finding",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_capture_args(p)
    p.add_argument("-Y", "--filter", metavar="FILTER",
                   help="display filter, e.g. 'servo == 3 && cmd == read_position', '!checksum_ok', "
                   "'position_deg > 90', 'junk', 'finding'")
    p.add_argument("--format", choices=tuple(SINKS), default="text",
                   help="output format (default: text); jsonl is the stable machine-readable stream")
    p.add_argument("-V", "--verbose", action="store_true",
                   help="text: print the field tree of each frame, its pairing and findings")
    p.add_argument("-x", "--hex", action="store_true", help="text: print each frame's bytes by field")
    add_analysis_args(p)
    p.set_defaults(func=_do_decode)


def _do_decode(args) -> int:
    keep = None
    if args.filter is not None:
        try:
            keep = compile_filter(args.filter, field_names())
        except FilterError as e:
            raise UsageError(f"bad filter {e}") from None
    warnings: list[str] = []
    capture, stream = open_events(args, warnings)
    out = sys.stdout
    sink = TextSink(out, verbose=args.verbose, hex=args.hex) if args.format == "text" else SINKS[args.format](out)
    live = capture.live
    counts = Counter()
    passed = getattr(sink, "passed", None)  # the text listing keeps tshark's clock across hidden records

    def write(ev: Event) -> None:
        counts["frames" if isinstance(ev.item, Decoded) else "junk"] += 1
        counts["findings"] += len(ev.findings)
        if keep is None or keep(filter_record(ev)):
            sink.write(ev)
            if live is not None:
                out.flush()  # live: each frame as it comes, even into a pipe
        elif passed is not None:
            passed(ev)

    try:
        # Progress only when the frames go elsewhere than the terminal it would be drawn on.
        consume(stream, write, "decoded", warnings, progress=live is None and not out.isatty())
    finally:
        sink.close()
        out.flush()
    if live is not None:
        print(f"servoshark: {capture.name}: {plural(counts['frames'], 'frame')}, {plural(counts['junk'], 'junk run')}, "
              f"{plural(counts['findings'], 'finding')}, {plural(live.bytes, 'byte')}", file=sys.stderr)
    return 1 if port_lost(live, "everything received before it is shown") else 0
