"""`servoshark stats CAPTURE`: traffic per command and servo, findings per rule, latency, intervals, bus load."""
from __future__ import annotations

import argparse
import sys

from analyzer.options import char_ns

from .common import add_analysis_args, add_capture_args, consume, open_events, port_lost

FORMATS = ("text", "json")


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "stats",
        help="statistics of a capture: counts, latency and interval histograms, bus load",
        description="Count a capture's frames per command and per servo and its findings per rule;\n"
        "give the response latency and the command interval (start to start) as min, median,\n"
        "p99 and max with a histogram, and the bus load in % of the line rate at --baud.\n"
        "Percentiles are exact: every value is kept (8 bytes each) and sorted at the end.",
        epilog="examples:\n  servoshark stats captures/polling.pcapng\n"
        "  servoshark stats bus.pcapng --format json | jq .latency",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_capture_args(p)
    p.add_argument("--format", choices=FORMATS, default="text", help="output format (default: text)")
    add_analysis_args(p)
    p.set_defaults(func=_do_stats)


def _do_stats(args: argparse.Namespace) -> int:
    from analyzer.output.stats import Stats, write_json, write_text

    sinks = {"text": write_text, "json": write_json}
    warnings: list[str] = []
    chain, stream = open_events(args, warnings)
    capture = chain.capture
    stats = Stats(char_ns(args.baud))
    consume(stream, stats.add, "counted", warnings)
    stats.undecided = chain.analyzer.undecided
    sinks[args.format](stats.document(args.capture, capture.timing, args.baud), sys.stdout)
    sys.stdout.flush()
    return 1 if port_lost(capture.live, "the numbers cover what was received before it") else 0
