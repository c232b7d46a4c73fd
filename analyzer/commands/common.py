"""What decode, check and stats share: the capture argument, analysis options, the event stream."""
from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Generator, Iterator
from typing import TYPE_CHECKING, TextIO

from analyzer.errors import UsageError
from analyzer.options import DEFAULT_BAUD, SEVERITIES, Options

from .argtypes import baud, characters, interval_ns, latency_ns, ms_to_ns, seconds

if TYPE_CHECKING:
    from analyzer.model import Event
    from analyzer.pipeline import Chain
    from analyzer.sources.serial_port import LiveCapture

# The capture formats, for the help: analyzer.sources.formats() imports every reader to say them.
FORMATS = ("raw", "hex", "pcapng", "saleae", "mcap")


def add_capture_args(p: argparse.ArgumentParser, names: tuple[str, ...] = ("capture",), *,
                     read_option: bool = False, follow_option: bool = False) -> None:
    """The capture positional(s) (`names`: one per capture, e.g. golden and new), --baud, --latency and --duration.

    With `read_option`, the capture may be given as tshark's `-r FILE` instead (args.read_file);
    with `follow_option`, --follow reads a file that is still being written.
    """
    fmts = ", ".join(FORMATS)
    for name in names:
        p.add_argument(name, metavar=name.upper(), nargs="?" if read_option else None,
                       help=f"capture file ({fmts}; recognised by content, then suffix), - for standard input, "
                       "or a live port: /dev/ttyUSB0, COM3, a pyserial URL (socket://host:port, rfc2217://...)")
    if read_option:
        p.add_argument("-r", "--read-file", metavar="FILE", help="the capture, as tshark takes it")
    p.add_argument("--baud", type=baud, default=None,
                   help=f"line rate: a live port is opened at it ('auto' finds it from the traffic); "
                   f"timestamped reads are placed in time and bus load measured with it (default: a Saleae "
                   f"export's own rate from its byte durations, else {DEFAULT_BAUD})")
    add_latency_arg(p)
    p.add_argument("--duration", type=seconds, metavar="S",
                   help="a live port or --follow: stop after S seconds (default: until Ctrl-C)")
    if follow_option:
        p.add_argument("--follow", action="store_true",
                       help="read a capture file that is still being written, like tail -f: at its end, "
                       "wait for more until Ctrl-C or --duration")


def add_latency_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--latency", type=latency_ns, metavar="TIME",
                   help="a live port: how long its adapter may hold a byte before the host can read it, "
                   "e.g. 2ms; each byte's time is known only to within it (default: 1 ms for a pty, the "
                   "latency_timer + 1 ms for an FTDI adapter, 16 ms for other USB adapters and pyserial URLs, "
                   "1 ms for a native UART)")


def add_analysis_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("analysis (defaults are the document's values)")
    g.add_argument("--timeout", type=interval_ns, default="100", metavar="MS",
                   help="a fixed response not seen within this is missing (default 100 ms, the SDKs' value)")
    g.add_argument("--interval-min", type=ms_to_ns, default="5", metavar="MS",
                   help="commands closer than this break section 1.3 (default 5 ms)")
    g.add_argument("--interval-max", type=ms_to_ns, default="10", metavar="MS",
                   help="commands of a burst further apart than this are slow (default 10 ms)")
    g.add_argument("--burst-gap", type=ms_to_ns, default="50", metavar="MS",
                   help="a pause longer than this ends a burst (default 50 ms)")
    g.add_argument("--latency-max", type=ms_to_ns, default="10", metavar="MS",
                   help="responses slower than this are reported (default 10 ms)")
    g.add_argument("--gap-chars", type=characters, default="3",
                   metavar="N", help="a pause inside a frame longer than N character times is reported (default 3)")
    g.add_argument("--rule", action="append", default=[], metavar="ID=LEVEL", type=_rule_level,
                   help="switch a rule off or change its severity: --rule timing.command_interval=off, "
                   "--rule resp.missing=error (repeatable)")


def options(args: argparse.Namespace) -> Options:
    if args.interval_min > args.interval_max:
        raise UsageError("--interval-min is more than --interval-max")
    if args.interval_max > args.burst_gap:
        raise UsageError("--interval-max is more than --burst-gap")
    return Options(timeout_ns=args.timeout, interval_min_ns=args.interval_min, interval_max_ns=args.interval_max,
                   burst_gap_ns=args.burst_gap, latency_max_ns=args.latency_max, gap_chars=args.gap_chars,
                   levels=dict(args.rule), baud=args.baud)


def open_chain(args: argparse.Namespace, warnings: list[str]) -> Chain:
    """The capture opened, and the pass of the pipeline over it."""
    from analyzer.files import check_stdout
    from analyzer.pipeline import Chain
    from analyzer.sources import CaptureError, open_capture

    if args.baud == "auto":
        args.baud = auto_baud(args.capture)
    given = args.baud
    try:
        capture = open_capture(args.capture, warn=warnings.append, baud=given or DEFAULT_BAUD,
                               duration_s=getattr(args, "duration", None), follow=getattr(args, "follow", False),
                               latency_ns=getattr(args, "latency", None))
    except CaptureError as e:
        raise UsageError(str(e)) from None
    try:
        check_stdout([capture.file_id])  # text output too overwrites nothing it reads
    except UsageError:
        capture.close()
        raise
    args.baud = given or capture.baud or DEFAULT_BAUD
    return Chain(capture, options(args), warnings.append)


def open_events(args: argparse.Namespace, warnings: list[str], limit: int | None = None, *,
                nothing_is_error: bool = False) -> tuple[Chain, Generator[Event, None, None]]:
    """The pass over the capture (its `capture`, its `analyzer`), and its analysed events. A live port
    ends as `capture.live.lost` says.

    With `limit`, the capture is taken to end after that many records: what they still
    wait for (a command's answer) is not waited for, as on a live port it may never come.
    A capture with no frame in it is warned about, or with `nothing_is_error` an error.
    """
    chain = open_chain(args, warnings)
    events = chain.events() if limit is None else _first(chain, limit)
    return chain, ended(chain, args, events, nothing_is_error=nothing_is_error)


def _first(chain: Chain, limit: int) -> Iterator[Event]:
    from analyzer.model import Tick

    records = 0
    for item, evs in chain.records():
        yield from evs
        records += item is not None and not isinstance(item, Tick)
        if records == limit:
            yield from chain.analyzer.flush()
            return


def ended(chain: Chain, args: argparse.Namespace, events: Iterator[Event], *,
          nothing_is_error: bool = False) -> Generator[Event, None, None]:
    """`events`, then what the pass left: the baud a change left, a read error, a capture with no frame."""
    from analyzer.model import Junk

    frames = junk = 0
    for ev in events:
        if isinstance(ev.item, Junk):
            junk += len(ev.item.raw)
        else:
            frames += 1
        yield ev
    args.baud = chain.options.baud  # as a baud change left it
    if chain.error:
        raise UsageError(chain.error)
    if not frames:
        nothing = nothing_read(chain.capture.name, junk)
        if nothing_is_error:
            raise UsageError(f"{nothing}: there is nothing to check")
        chain.warn(nothing)


def nothing_read(name: str, junk: int) -> str:
    """What a capture with no frame gave: no bytes at all, or bytes and not one frame in them."""
    from analyzer.output.summary import plural

    label = "<stdin>" if name == "-" else name
    if not junk:
        return f"{label}: no bytes read"
    return f"{label}: no frame in its {plural(junk, 'byte')} (noise, or not this protocol)"


def auto_baud(path: str) -> int:
    """--baud auto: listen at each rate of the document; only a live port can be listened to."""
    from analyzer.sources import autobaud, serial_port

    if not serial_port.is_port(path):
        raise UsageError(f"{path}: --baud auto needs a live port; give a file's rate with --baud N")
    try:
        rate, why = autobaud.detect(path, lambda m: None)
    except serial_port.PortError as e:
        raise UsageError(str(e)) from None
    if rate is None:
        raise UsageError(f"{path}: --baud auto: {why}")
    print(f"servoshark: {path}: {why}", file=sys.stderr)
    return rate


def port_lost(live: LiveCapture | None, kept: str) -> bool:
    """Say so when a live port went away part way (`kept`: where what came before it is); a port
    whose far end ended it (a server closed the connection) ended as a file does, which is said too."""
    if live is not None and live.ended:
        print(f"servoshark: {live.ended}", file=sys.stderr)
    if live is None or not live.lost:
        return False
    print(f"servoshark: error: {live.lost}; {kept}", file=sys.stderr)
    return True


def print_warnings(warnings: list[str]) -> None:
    while warnings:
        print(f"servoshark: warning: {warnings.pop(0)}", file=sys.stderr)


def _rule_level(text: str) -> tuple[str, str]:
    import difflib

    from analyzer.rules import RULES  # only when --rule is given: the catalog imports the dissectors

    rid, sep, level = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected ID=LEVEL, e.g. timing.command_interval=off: {text!r}")
    if rid not in RULES:
        near = difflib.get_close_matches(rid, RULES, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        raise argparse.ArgumentTypeError(f"no rule {rid!r}{hint}")
    if level not in (*SEVERITIES, "off"):
        raise argparse.ArgumentTypeError(f"level must be off, {', '.join(SEVERITIES)}: {text!r}")
    return rid, level


def consume(stream: Iterator[Event], add: Callable[[Event], None], verb: str, warnings: list[str],
            progress: bool = True) -> None:
    """Feed every event to `add`, with a progress line on a terminal and warnings as they come."""
    shown = Progress(verb, on=progress)
    try:
        for ev in stream:
            add(ev)
            shown.tick()
            if warnings:
                shown.clear()
                print_warnings(warnings)
    finally:
        shown.clear()
        print_warnings(warnings)


class Progress:
    """`checked 1.2M frames` on stderr about twice a second, only when stderr is a terminal."""

    EVERY = 1024  # look at the clock once per this many records: cheap on the hot path
    PERIOD_S = 0.5

    def __init__(self, verb: str, stream: TextIO | None = None, on: bool = True) -> None:
        self.stream = stream or sys.stderr
        self.on = on and self.stream.isatty()
        self.verb = verb
        self.count = 0
        self.next = time.monotonic() + self.PERIOD_S
        self.shown = False

    def tick(self) -> None:
        self.count += 1
        if self.on and self.count % self.EVERY == 0 and time.monotonic() >= self.next:
            self.stream.write(f"\r{self.verb} {_human(self.count)} frames\033[K")
            self.stream.flush()
            self.shown = True
            self.next = time.monotonic() + self.PERIOD_S

    def clear(self) -> None:
        if self.shown:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self.shown = False


def _human(n: int) -> str:
    """1234 -> 1.2k, 1234567 -> 1.2M."""
    for scale, suffix in ((1_000_000, "M"), (1_000, "k")):
        if n >= scale:
            return f"{n / scale:.1f}{suffix}"
    return str(n)
