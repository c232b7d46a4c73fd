"""`servoshark demo`: the virtual bus, a scripted master and a live view of the sniffer, no hardware."""
from __future__ import annotations

import _thread
import argparse
import importlib.util
import sys
import threading

from analyzer.errors import UsageError
from analyzer.options import MS

from .argtypes import interval_ns
from .sim import add_bus_args, check, on_signals, run_until_stopped, running_bus, summary

SCENARIO = "motion+polling"
VIEWS = ("auto", "tui", "decode", "none")
VIEW_OPEN_S = 0.5  # the scripted master waits this long for the view to open the sniffer pty


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "demo",
        help="virtual bus + scripted master + live view",
        description="A virtual bus of three simulated servos, a scripted master moving and\n"
        f"polling them ({SCENARIO}: every kind of move, sync and async moves, stops, a\n"
        "sync data monitor, data monitor and read position in between), and a live\n"
        "view of the sniffer pty: the TUI when there is one and the terminal is\n"
        "interactive, live decode otherwise. Options after -- go to the view.",
        epilog="examples:\n  servoshark demo\n  servoshark demo --fault drop=0.05 -- -Y 'finding'\n"
        "  servoshark demo --view none --link-sniffer /tmp/sniff   # watch it with your own tools",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_bus_args(p)
    p.add_argument("--interval", type=interval_ns, default=7 * MS, metavar="MS",
                   help="scripted master: time between command starts (default 7 ms)")
    p.add_argument("--view", choices=VIEWS, default="auto",
                   help="what shows the bus: tui (servoshark view), decode (live decode), none (only the "
                   "paths; watch the sniffer pty yourself); auto: tui on a terminal when available, else decode")
    p.add_argument("view_args", nargs=argparse.REMAINDER, metavar="-- VIEW_OPTIONS",
                   help="options for the view, e.g. -- -Y 'servo == 1'")
    p.set_defaults(func=_do_demo)


def _tui_available() -> bool:
    try:
        return importlib.util.find_spec("analyzer.commands.view") is not None
    except (ImportError, ValueError):
        return False


def _view(args: argparse.Namespace) -> str:
    if args.view != "auto":
        return str(args.view)
    return "tui" if _tui_available() and sys.stdout.isatty() else "decode"


def _do_demo(args: argparse.Namespace) -> int:
    from analyzer.sim.master import ScriptedMaster

    extra = list(args.view_args)
    if extra[:1] == ["--"]:
        extra = extra[1:]
    view = _view(args)
    if view == "none" and extra:
        raise UsageError(f"--view none shows nothing to take the view options {' '.join(extra)!r}")
    if view != "none":
        _check_view_options(_view_argv(view, "SNIFFER", args, extra))
    signals = _Signals()
    with on_signals(signals), running_bus(args) as bus:
        master = ScriptedMaster(bus.master.path, SCENARIO, args.servos, baud=args.baud,
                                interval_ns=args.interval, seed=args.seed or 0,
                                start_delay_s=0 if view == "none" else VIEW_OPEN_S).start()
        try:
            if view == "none":
                run_until_stopped(signals.stop, args.duration, bus, master)
                code = 0
            else:
                code = _show(view, bus.sniffer.path, args, extra, signals)
                check(bus, master)
        finally:
            master.stop()
        summary(bus, master)
    return code


class _Signals:
    """SIGINT or SIGTERM: stop the demo; while the view runs, end it the way Ctrl-C does."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self.viewing = False

    def __call__(self) -> None:
        self.stop.set()
        if self.viewing:
            raise KeyboardInterrupt


def _view_argv(view: str, sniffer: str, args: argparse.Namespace, extra: list[str]) -> list[str]:
    return ["view" if view == "tui" else "decode", sniffer, "--baud", str(args.baud), *extra]


def _check_view_options(argv: list[str]) -> None:
    """The options after -- as the view will read them, before the bus starts: a bad one is one error line."""
    from analyzer.cli import build_parser

    from .decode import display_filter

    display_filter(build_parser().parse_args(argv).filter)


def _show(view: str, sniffer: str, args: argparse.Namespace, extra: list[str], signals: _Signals) -> int:
    """Run the view in this thread until it ends, Ctrl-C, SIGTERM or --duration."""
    from analyzer.cli import main

    argv = _view_argv(view, sniffer, args, extra)
    timer = threading.Timer(args.duration, _thread.interrupt_main) if args.duration else None
    try:
        signals.viewing = True
        if timer is not None:
            timer.daemon = True
            timer.start()
        code = main(argv)
    except KeyboardInterrupt:
        code = 130
    finally:
        signals.viewing = False
        if timer is not None:
            timer.cancel()
    return 0 if code == 130 else code
