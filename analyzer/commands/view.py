"""`servoshark view SOURCE`: the TUI on a capture file, standard input or a live port."""
from __future__ import annotations

import argparse
import io
import os
import signal
import sys
from typing import TYPE_CHECKING

from analyzer.errors import UsageError

from .common import add_analysis_args, add_capture_args, open_events, options, print_warnings

if TYPE_CHECKING:
    from analyzer.tui.app import ViewApp


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "view",
        help="the TUI: frame list, field tree, hex, filters, servos, findings, stats",
        description="A full-screen, termshark-like view of a capture or a live port: the frame\n"
        "list, the selected frame's field tree and bytes, a display filter (/), and tabs\n"
        "for the servos, the findings and the statistics. The list shows the first frames\n"
        "at once and grows while the rest is read; a live port is followed as it goes.\n"
        "Press ? for every key.",
        epilog="examples:\n  servoshark view captures/misbehaving.pcapng\n"
        "  servoshark view /dev/ttyUSB0 --baud 1000000\n"
        "  servoshark view --follow bus.pcapng   # a capture that record is still writing\n"
        "  servoshark view -Y 'finding' captures/misbehaving.pcapng\n"
        "  servoshark demo          # the view on a virtual bus",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_capture_args(p, follow_option=True)
    p.add_argument("-Y", "--filter", metavar="FILTER",
                   help="display filter to start with, as decode -Y takes it (e.g. 'finding', 'servo == 1'; "
                   "@FILE reads it from FILE); / changes it")
    add_analysis_args(p)
    p.set_defaults(func=_do_view)


def _do_view(args: argparse.Namespace) -> int:
    import asyncio

    from analyzer.tui.app import ViewApp  # Textual loads only for the view

    from .decode import compiled_filter, read_filter

    display_filter = None
    if args.filter is not None:
        text = read_filter(args.filter)
        display_filter = (text, compiled_filter(text))
    if not sys.stdout.isatty():
        raise UsageError("view needs a terminal; 'servoshark decode' writes to a file or pipe")
    if args.capture == "-":
        _keys_from_terminal()
    warnings: list[str] = []
    # The capture opened as decode opens it (--baud auto, a capture's own rate); its events
    # are not taken from there: the view's index runs the chain itself, record by record.
    chain, _ = open_events(args, warnings)
    capture = chain.capture
    if capture.live is not None:
        capture.live.release_signals()  # the view quits on a signal, as on q
    app = ViewApp(capture, options=options(args), warnings=warnings, display_filter=display_filter)
    try:
        asyncio.run(_run(app))
    finally:
        app.stop()
    if app.crash is not None:
        raise app.crash  # the CLI's one line and status for a bug
    print_warnings(warnings)
    if app.error:
        print(f"servoshark: error: {app.error}; everything before it was shown", file=sys.stderr)
        return 1
    return 0


async def _run(app: ViewApp) -> None:
    """The app until q, or until Ctrl-C or SIGTERM comes as a signal (from outside: in the view,
    Ctrl-C is a key). The first quits as q does, a second is as usual."""
    import asyncio

    loop = asyncio.get_running_loop()
    signals = (signal.SIGINT, signal.SIGTERM)

    def quit_() -> None:
        for sig in signals:
            loop.remove_signal_handler(sig)
        app.exit()

    for sig in signals:
        loop.add_signal_handler(sig, quit_)
    try:
        await app.run_async()
    finally:
        for sig in signals:
            loop.remove_signal_handler(sig)


def _keys_from_terminal() -> None:
    """A capture on standard input: read it from a copy of fd 0, and the keys from the terminal."""
    if sys.stdin is None or sys.stdin.isatty():
        raise UsageError("'-' reads the capture from standard input: pipe one in, e.g. servoshark view - < bus.pcapng")
    try:
        tty = os.open("/dev/tty", os.O_RDWR)
    except OSError:
        raise UsageError("view - needs a terminal to read keys from (/dev/tty)") from None
    sys.stdin = io.TextIOWrapper(os.fdopen(os.dup(0), "rb"))
    os.dup2(tty, 0)
    os.close(tty)
