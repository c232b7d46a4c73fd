"""What decode, check and stats share: the capture argument, analysis options, the event stream."""
from __future__ import annotations

import argparse
import difflib
import sys
from collections.abc import Iterator

from analyzer.analysis import analyze
from analyzer.errors import UsageError
from analyzer.model import Event
from analyzer.options import MS, Options
from analyzer.pipeline import DEFAULT_BAUD, decode
from analyzer.rules import RULES, SEVERITIES
from analyzer.sources import CaptureError, formats, open_capture


def add_capture_args(p: argparse.ArgumentParser) -> None:
    fmts = ", ".join(name for name, _ in formats())
    p.add_argument("capture", metavar="CAPTURE",
                   help=f"capture file ({fmts}; recognised by content, then suffix), or - for standard input")
    p.add_argument("--baud", type=_positive_int, default=DEFAULT_BAUD,
                   help=f"line rate, for placing the bytes of a timestamped read in time and for bus load "
                   f"(default {DEFAULT_BAUD})")


def add_analysis_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("analysis (defaults are the document's values)")
    g.add_argument("--timeout", type=_ms, default="100", metavar="MS",
                   help="a fixed response not seen within this is missing (default 100 ms, the SDKs' value)")
    g.add_argument("--interval-min", type=_ms, default="5", metavar="MS",
                   help="commands closer than this break section 1.3 (default 5 ms)")
    g.add_argument("--interval-max", type=_ms, default="10", metavar="MS",
                   help="commands of a burst further apart than this are slow (default 10 ms)")
    g.add_argument("--burst-gap", type=_ms, default="50", metavar="MS",
                   help="a pause longer than this ends a burst (default 50 ms)")
    g.add_argument("--latency-max", type=_ms, default="10", metavar="MS",
                   help="responses slower than this are reported (default 10 ms)")
    g.add_argument("--rule", action="append", default=[], metavar="ID=LEVEL", type=_rule_level,
                   help="switch a rule off or change its severity: --rule timing.command_interval=off, "
                   "--rule resp.missing=error (repeatable)")


def options(args) -> Options:
    return Options(timeout_ns=args.timeout, interval_min_ns=args.interval_min, interval_max_ns=args.interval_max,
                   burst_gap_ns=args.burst_gap, latency_max_ns=args.latency_max, levels=dict(args.rule),
                   baud=args.baud)


def events(args, warnings: list[str]) -> tuple[str, Iterator[Event]]:
    """(the capture's timing quality, its analysed events); CaptureError becomes UsageError."""
    try:
        capture = open_capture(args.capture, warn=warnings.append)
    except CaptureError as e:
        raise UsageError(str(e)) from None

    def stream() -> Iterator[Event]:
        try:
            yield from analyze(decode(capture.chunks, baud=args.baud), options(args), capture.timing)
        except CaptureError as e:
            raise UsageError(str(e)) from None

    return capture.timing, stream()


def print_warnings(warnings: list[str]) -> None:
    while warnings:
        print(f"servoshark: warning: {warnings.pop(0)}", file=sys.stderr)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be more than 0: {text!r}")
    return value


def _ms(text: str) -> int:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a time in ms: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"a time cannot be negative: {text!r}")
    return round(value * MS)


def _rule_level(text: str) -> tuple[str, str]:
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
