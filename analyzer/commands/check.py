"""`servoshark check CAPTURE`: a compliance report for CI; the exit code says whether it passed."""
from __future__ import annotations

import argparse
import sys

from analyzer.options import SEVERITIES, char_ns

from .common import add_analysis_args, add_capture_args, consume, open_events, port_lost

FORMATS = ("text", "json", "junit")  # analyzer.output.report.SINKS, named without importing the rules
# DESIGN "Sinks": 0 nothing at or above --fail-on, 1 something, 2 bad input (as the CLI's usage errors).
EXIT_PASS, EXIT_FAIL, EXIT_BAD_INPUT = 0, 1, 2


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "check",
        help="check a capture against the protocol's rules: exit 1 on findings",
        description="Run the rule catalog over a capture and report what fired, grouped by rule.\n"
        "Exit 0 when nothing at or above --fail-on was found, 1 when something was, 2 for bad input\n"
        "or a capture with no frame in it (a check of nothing is no pass).\n"
        "Timing rules need a capture with times; the report says how good they are.",
        epilog="examples:\n  servoshark check captures/polling.pcapng\n"
        "  servoshark check bus.pcapng --fail-on warning --rule timing.command_interval=off\n"
        "  servoshark check bus.pcapng --min-severity warning\n"
        "  servoshark check bus.pcapng --format junit > servoshark.xml",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_capture_args(p, follow_option=True)
    p.add_argument("--format", choices=FORMATS, default="text",
                   help="report format (default: text); junit has one testcase per rule, for CI")
    p.add_argument("--fail-on", choices=SEVERITIES, default="error",
                   help="exit 1 when a finding of this severity or above exists (default: error)")
    p.add_argument("--min-severity", choices=SEVERITIES, default=SEVERITIES[0],
                   help="count only findings of this severity or above (default: info, all); "
                   "--rule ID=off leaves out one rule")
    add_analysis_args(p)
    p.set_defaults(func=_do_check)


def _do_check(args: argparse.Namespace) -> int:
    from analyzer.output.report import SINKS, CheckReport

    warnings: list[str] = []
    chain, stream = open_events(args, warnings, nothing_is_error=True)  # a check of nothing is no pass
    capture = chain.capture
    report = CheckReport(args.capture, capture.timing, args.fail_on, dict(args.rule), char_ns(args.baud),
                         keep_findings=args.format != "text", min_severity=args.min_severity)
    consume(stream, report.add, "checked", warnings)
    report.undecided = chain.analyzer.undecided
    SINKS[args.format](report, sys.stdout)
    sys.stdout.flush()
    if port_lost(capture.live, "the report covers what was received before it"):
        return EXIT_BAD_INPUT  # what was seen is reported, but it is no verdict on the bus
    return EXIT_FAIL if report.failed else EXIT_PASS
