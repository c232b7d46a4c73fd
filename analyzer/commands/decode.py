"""`servoshark decode CAPTURE`: every frame on the wire, one line each, with pairing and findings."""
from __future__ import annotations

import argparse
import os
import stat
import sys
from collections import Counter
from collections.abc import Callable
from itertools import islice
from typing import IO, TYPE_CHECKING, Any, Protocol, TextIO

from analyzer.errors import UsageError
from analyzer.files import Output, cannot_write, check_outputs

from .argtypes import positive_int
from .common import add_analysis_args, add_capture_args, consume, open_events, port_lost

if TYPE_CHECKING:
    from analyzer.bounds import Undecided
    from analyzer.filters import Predicate
    from analyzer.model import Event
    from analyzer.output.pcapng import FrameWriter

FILTER_FILE_MAX = 1_000_000  # characters of a -Y @FILE: a filter is a line or a few, /dev/zero is endless
FORMATS = ("text", "jsonl", "json", "csv", "fields")  # the sinks; only the one asked for is imported
TIME_FORMATS = {"r": "relative", "a": "absolute", "d": "delta", "e": "epoch"}  # -t, as tshark's


class Sink(Protocol):
    def write(self, ev: Event) -> None: ...
    def close(self) -> None: ...


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "decode",
        help="decode a capture: one line a frame",
        description="Decode a capture of the servo bus: every frame and every run of junk bytes,\n"
        "in order, with the command each response answers and the findings of the rules.\n"
        "Capture formats are recognised by their content, then their suffix; '-' reads\n"
        "standard input. tshark's -r, -c, -w, -t, -T fields -e -E and -q mean what they mean there.",
        epilog="examples:\n  servoshark decode captures/polling.pcapng\n"
        "  servoshark decode bus.pcapng -Y 'servo == 1 && cmd == data_monitor' -V\n"
        "  servoshark decode bus.bin --format jsonl | jq .units\n"
        "  servoshark decode bus.pcapng -Y finding\n"
        "  servoshark decode -r bus.pcapng -T fields -e n -e cmd -e position_deg -E separator=,\n"
        "  servoshark decode bus.pcapng -Y @servo1.filter -w servo1.pcapng",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_capture_args(p, read_option=True, follow_option=True)
    p.add_argument("-Y", "--filter", metavar="FILTER",
                   help="display filter, e.g. 'servo == 3 && cmd == read_position', '!checksum_ok', "
                   "'position_deg > 90', 'junk', 'finding'; @FILE reads it from FILE")
    p.add_argument("-T", "--format", choices=FORMATS, default="text",
                   help="output format (default: text); jsonl is the stable machine-readable stream; "
                   "fields prints the -e columns")
    p.add_argument("-e", dest="columns", action="append", default=[], metavar="NAME",
                   help="-T fields: a column, any filter name (n, t, cmd, servo, position_deg, findings...); "
                   "repeatable")
    p.add_argument("-E", dest="field_options", action="append", default=[], metavar="OPTION=VALUE",
                   help="-T fields: separator=C (/t tab, /s space), header=y|n, quote=d|s|n")
    p.add_argument("-t", dest="time_format", choices=tuple(TIME_FORMATS),
                   help="text: one time column, " + ", ".join(f"{k} {v}" for k, v in TIME_FORMATS.items())
                   + " (default: relative and delta)")
    p.add_argument("-c", dest="count", type=positive_int, metavar="N",
                   help="stop after N records (--follow or a pipe: right at the Nth, its answer not waited for)")
    p.add_argument("-w", dest="write", metavar="FILE",
                   help="write the records the filter keeps to a pcapng file (- for standard output), "
                   "one packet each, findings as packet comments; nothing is printed unless -P")
    p.add_argument("-P", dest="print_too", action="store_true", help="with -w: print the records as well")
    p.add_argument("-q", "--quiet", action="store_true", help="print no records, only the summary line")
    p.add_argument("--color", choices=("auto", "always", "never"), default="auto",
                   help="text: colour by command family, errors red; auto: on a terminal, unless NO_COLOR is set")
    p.add_argument("-V", "--verbose", action="store_true",
                   help="text: print the field tree of each frame, its pairing and findings")
    p.add_argument("-x", "--hex", action="store_true", help="text: print each frame's bytes by field")
    add_analysis_args(p)
    p.set_defaults(func=_do_decode)


def display_filter(text: str | None) -> Predicate | None:
    """The compiled -Y filter, or None."""
    return None if text is None else compiled_filter(read_filter(text))


def read_filter(text: str) -> str:
    """A -Y filter's text: `@FILE` reads it from FILE (# comments allowed)."""
    if text.startswith("@"):
        path = text[1:]
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read(FILTER_FILE_MAX + 1)
            if len(text) > FILTER_FILE_MAX:
                raise UsageError(f"-Y {path}: more than {FILTER_FILE_MAX // 1_000_000} MB: not a filter")
            text = " ".join(ln.split("#", 1)[0].strip() for ln in text.splitlines()).strip()
        except OSError as e:
            raise UsageError(f"-Y {path}: cannot read the filter: {e.strerror or e}") from None
        except UnicodeDecodeError:
            raise UsageError(f"-Y {path}: the filter is not UTF-8 text") from None
    return text


def compiled_filter(text: str) -> Predicate:
    from analyzer.filters import FilterError, compile_filter  # only with -Y
    from dissectors import field_names

    try:
        return compile_filter(text, field_names())
    except FilterError as e:
        raise UsageError(f"bad filter {e}") from None


def _columns(args: argparse.Namespace) -> dict[str, Any]:
    if args.format != "fields":
        if args.columns or args.field_options:
            raise UsageError("-e and -E need -T fields")
        return {}
    if not args.columns:
        raise UsageError("-T fields needs at least one -e NAME")
    from analyzer.filters import FilterError, compile_filter
    from analyzer.output import fields
    from dissectors import field_names

    for name in args.columns:
        try:
            compile_filter(name, field_names())  # the filter's own check of a name, with its suggestion
        except FilterError as e:
            raise UsageError(f"-e {name}: {e.message}") from None
    try:
        return fields.options(args.field_options)
    except ValueError as e:
        raise UsageError(str(e)) from None


def use_color(choice: str, out: TextIO) -> bool:
    """--color: always and never as said; auto only on a terminal, and not when NO_COLOR is set."""
    if choice != "auto":
        return choice == "always"
    return not os.environ.get("NO_COLOR") and out.isatty()


def _sink(args: argparse.Namespace, out: TextIO, columns: dict[str, Any]) -> Sink:
    if args.format == "fields":
        from analyzer.output.fields import FieldsSink

        return FieldsSink(out, args.columns, **columns)
    if args.format != "text":
        from analyzer.output.jsonl import CsvSink, JsonlSink, JsonSink

        sinks: dict[str, Callable[[TextIO], Sink]] = {"jsonl": JsonlSink, "json": JsonSink, "csv": CsvSink}
        return sinks[args.format](out)
    from analyzer.output.text import ColorTextSink, TextSink

    sink = ColorTextSink if use_color(args.color, out) else TextSink
    return sink(out, verbose=args.verbose, hex=args.hex, time_format=args.time_format)


def _undecided(undecided: dict[str, Undecided]) -> str:
    """`; undecided: timing.command_interval 412 (bounds 0.800-2.100 ms wide)`: what the rules could not tell."""
    if not undecided:
        return ""
    cases = ", ".join(f"{rule} {u.count}" for rule, u in undecided.items())
    narrowest = min(u.narrowest for u in undecided.values())
    widest = max(u.widest for u in undecided.values())
    return f"; undecided: {cases} (bounds {narrowest / 1e6:.3f}-{widest / 1e6:.3f} ms wide)"


def _writer(path: str, warn: Callable[[str], None], interfaces: tuple[str, ...] | None = None) -> FrameWriter:
    from analyzer.output.pcapng import FrameWriter  # only with -w

    try:
        return FrameWriter(sys.stdout.buffer if path == "-" else open(path, "wb"), interfaces or ("servoshark",),
                           warn=warn)
    except OSError as e:
        raise cannot_write(path, e) from None


def _regular(f: IO[Any]) -> bool:
    try:
        return stat.S_ISREG(os.fstat(f.fileno()).st_mode)
    except (OSError, ValueError, AttributeError):
        return False


def _do_decode(args: argparse.Namespace) -> int:
    from analyzer.model import Decoded
    from analyzer.output.records import filter_record
    from analyzer.output.summary import plural

    if args.read_file is not None:
        if args.capture is not None:
            raise UsageError(f"two captures: {args.capture} and -r {args.read_file}")
        args.capture = args.read_file
    if args.capture is None:
        raise UsageError("the following arguments are required: CAPTURE (or -r FILE)")
    if args.print_too and args.write is None:
        raise UsageError("-P prints records beside -w; without -w they are printed anyway")
    if args.write == "-" and (args.print_too and not args.quiet):
        raise UsageError("-w - writes the pcapng to standard output: the records cannot be printed there too")
    keep = display_filter(args.filter)
    columns = _columns(args)
    warnings: list[str] = []
    # -c on a file being written or a pipe: the Nth record ends it, with no wait for what may answer it, which
    # may never come. A live port waits no longer than --timeout: its idle reads tell the time.
    endless = args.follow or (args.capture == "-" and not _regular(sys.stdin))
    chain, stream = open_events(args, warnings, limit=args.count if endless else None)
    capture = chain.capture
    try:  # only once the capture opened: a capture that cannot be read leaves the -w file as it was
        check_outputs([Output("-w", args.write, "pcapng")], [capture.file_id])
        writer = _writer(args.write, warnings.append, capture.interfaces) if args.write is not None else None
    except UsageError:
        capture.close()
        raise
    out = sys.stdout
    printing = not args.quiet and (args.write is None or args.print_too)
    sink = _sink(args, out, columns) if printing else None
    live = capture.live
    streaming = live is not None or endless
    counts: Counter[str] = Counter()
    passed = getattr(sink, "passed", None)  # the text listing keeps tshark's clock across hidden records
    flush = getattr(sink, "flush", None)  # JSON lines: each line as it comes

    def write(ev: Event) -> None:
        if isinstance(ev.item, Decoded):
            counts["frames"] += 1
        else:
            counts["junk"] += 1
        if ev.findings:
            counts["findings"] += len(ev.findings)
        if keep is None or keep(filter_record(ev)):
            counts["shown"] += 1
            if writer is not None:
                try:
                    writer.write(ev)
                except OSError as e:
                    raise cannot_write(args.write, e) from None
            if sink is not None:
                sink.write(ev)
            if streaming:
                if flush is not None:
                    flush()
                out.flush()  # live: each frame as it comes, even into a pipe
                if writer is not None:
                    writer.flush()
        elif passed is not None:
            passed(ev)

    events = stream if args.count is None else islice(stream, args.count)
    try:
        # Progress only when the frames go elsewhere than the terminal it would be drawn on.
        consume(events, write, "decoded", warnings, progress=live is None and not out.isatty())
    finally:
        stream.close()
        capture.close()
        if sink is not None:
            sink.close()
        if writer is not None:
            try:
                writer.flush() if args.write == "-" else writer.close()
            except OSError as e:
                raise cannot_write(args.write, e) from None
        out.flush()
    summary = (f"{capture.name}: {plural(counts['frames'], 'frame')}, {plural(counts['junk'], 'junk run')}, "
               f"{plural(counts['findings'], 'finding')}"
               + (f", {counts['shown']} shown" if keep is not None else "")
               + (f", {plural(live.bytes, 'byte')}" if live is not None else "")
               + _undecided(chain.analyzer.undecided))
    if args.quiet:
        print(summary, file=sys.stderr if args.write == "-" else sys.stdout)
    elif live is not None:
        print(f"servoshark: {summary}", file=sys.stderr)
    if writer is not None and not args.quiet and args.write != "-":
        print(f"servoshark: wrote {args.write}: {counts['shown']} records", file=sys.stderr)
    return 1 if port_lost(live, "everything received before it is shown") else 0
