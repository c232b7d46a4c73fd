"""`servoshark sim`: simulated servos on a virtual bus of pseudo-terminals, for your own master.

Also the pieces `demo` shares: the bus options, setting the bus up and taking
it down (symlinks included), and running until a signal or --duration.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

from analyzer.errors import UsageError
from analyzer.files import Output, cannot_write, check_outputs
from analyzer.numbers import WHOLE, exact
from analyzer.options import DEFAULT_BAUD, MS
from analyzer.sim import SCENARIOS

from .argtypes import Whole, interval_ns, rate, seconds, seed

if TYPE_CHECKING:
    from analyzer.sim.bus import Bus
    from analyzer.sim.faults import FaultSpec
    from analyzer.sim.master import ScriptedMaster

DEFAULT_SERVOS = "0,1,2"
SWITCH_INTERVAL_S = 0.0005  # while the bus runs: another thread of this process holds it up no longer than this
SNIFFERS_MAX = 64  # each is a pty: more would use up the machine's before failing


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "sim",
        help="virtual bus: simulated servos behind pseudo-terminals",
        description="Start a virtual servo bus: simulated servos behind two pseudo-terminals.\n"
        "Open the master pty with any serial program (an SDK, your firmware's host\n"
        "tool, plain pyserial) as if it were a USB adapter on a real bus; open the\n"
        "sniffer pty with servoshark (record, decode, view) to watch both directions.\n"
        "The paths are printed one a line ('master: /dev/pts/N', 'sniffer: ...');\n"
        "runs until interrupted (SIGINT or SIGTERM, exit 0, symlinks removed).\n\n"
        "The servos answer every command of the document within 0.3-1 ms, move along\n"
        "the commanded profiles, keep a configuration table, and send optional\n"
        "responses only once data_id 33 is written 1. Bytes are paced at the line rate.\n"
        "A baud-rate write (data_id 36) is stored and read back; the bus keeps --baud.",
        epilog="examples:\n"
        "  servoshark sim --servos 0,1,2 --link-master /tmp/bus --link-sniffer /tmp/sniff\n"
        "  servoshark record /tmp/sniff -o bus.pcapng       # in another terminal\n"
        "  servoshark sim --master polling --interval 10 --fault drop=0.05,corrupt=0.01,delay=20ms\n"
        "  servoshark sim --baud 1000000 --master motion --duration 30",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_bus_args(p)
    p.add_argument("--master", choices=tuple(SCENARIOS), metavar="SCENARIO",
                   help="also run a scripted master on the master pty: "
                   + "; ".join(f"{k} ({v})" for k, v in SCENARIOS.items())
                   + ". Without it the bus waits for your program")
    p.add_argument("--interval", type=interval_ns, default=7 * MS, metavar="MS",
                   help="scripted master: time between command starts (default 7 ms)")
    p.set_defaults(func=_do_sim)


def add_bus_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--servos", type=_servo_ids, default=_servo_ids(DEFAULT_SERVOS), metavar="IDS",
                   help=f"ids of the simulated servos, e.g. 0,1,2 or 0-5 (default {DEFAULT_SERVOS})")
    p.add_argument("--baud", type=rate, default=DEFAULT_BAUD,
                   help=f"line rate the bus paces bytes at, 10 bits a byte (default {DEFAULT_BAUD})")
    p.add_argument("--link-master", metavar="PATH",
                   help="make a symlink PATH to the master pty (a stale symlink is replaced)")
    p.add_argument("--link-sniffer", metavar="PATH", help="make a symlink PATH to the sniffer pty")
    p.add_argument("--fault", type=_faults, metavar="SPEC",
                   help="inject faults into responses: drop=P, corrupt=P (one byte), delay=TIME "
                   "(e.g. drop=0.05,corrupt=0.01,delay=20ms)")
    p.add_argument("--seed", type=seed, default=None, help="seed for faults, turnaround and sensor noise")
    p.add_argument("--duration", type=seconds, metavar="S", help="stop by itself after S seconds")
    p.add_argument("--sniffers", type=Whole("a number of ptys", SNIFFERS_MAX), default=1, metavar="N",
                   help="sniffer ptys, each carrying every byte of the bus, like adapters side by side "
                   f"(e.g. record on one, a live check on the other; 1 to {SNIFFERS_MAX}, default 1)")
    p.add_argument("--wire-log", metavar="FILE",
                   help="also write every byte put on the bus to FILE, a pcapng stamped when each run of "
                   "bytes was given to the sniffer ptys: what a lossless recording of a sniffer holds")


@contextmanager
def running_bus(args: argparse.Namespace) -> Iterator[Bus]:
    """A started bus with its links made and its paths printed; all undone on the way out."""
    from analyzer.sim.bus import Bus, sniffer_name
    from analyzer.sim.ptys import Link, LinkError, check_link
    from analyzer.sim.servo import SimServo

    symlink = "a symlink is made there"
    check_outputs([Output("--link-master", args.link_master, "symlink", link=True, not_stdout=symlink),
                   Output("--link-sniffer", args.link_sniffer, "symlink", link=True, not_stdout=symlink),
                   Output("--wire-log", args.wire_log, "wire log", not_stdout="standard output lists the ptys")])
    for path in (args.link_master, args.link_sniffer):
        if path:
            try:
                check_link(path)
            except LinkError as e:
                raise UsageError(str(e)) from None
    seed = args.seed
    servos = [SimServo(i, seed=None if seed is None else seed * 1000 + i) for i in args.servos]
    links: list[Link] = []
    wire_log = None
    if args.wire_log:
        try:
            wire_log = open(args.wire_log, "wb")
        except OSError as e:
            raise cannot_write(args.wire_log, e) from None
    try:
        bus = Bus(servos, baud=args.baud, faults=args.fault, seed=seed, sniffers=args.sniffers, wire_log=wire_log)
    except OSError as e:
        if wire_log is not None:
            wire_log.close()
        raise UsageError(f"cannot make a pseudo-terminal: {e.strerror or e}") from None
    switch = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        for path, pty in ((args.link_master, bus.master), (args.link_sniffer, bus.sniffer)):
            if path:
                try:
                    links.append(Link(path, pty.path))
                except LinkError as e:
                    raise UsageError(str(e)) from None
        bus.start()
        lines = [f"master: {bus.master.path}"]
        lines += [f"{sniffer_name(i)}: {pty.path}" for i, pty in enumerate(bus.sniffers)]
        if args.link_master:
            lines.append(f"master link: {args.link_master}")
        if args.link_sniffer:
            lines.append(f"sniffer link: {args.link_sniffer}")
        ids = ", ".join(map(str, args.servos))
        faults = f", faults: {_fault_text(args.fault)}" if args.fault else ""
        lines.append(f"servos: {ids} at {args.baud} baud{faults}")
        print("\n".join(lines), flush=True)
        yield bus
    finally:
        bus.close()
        sys.setswitchinterval(switch)
        for link in links:
            link.remove()
        if wire_log is not None:
            try:
                wire_log.close()
            except OSError as e:
                raise cannot_write(args.wire_log, e) from None


@contextmanager
def on_signals(handler: Callable[[], None]) -> Iterator[None]:
    """Call `handler` on SIGINT and SIGTERM (from the main thread), and restore the old handlers after."""
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: handler())
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def run_until_stopped(stop: threading.Event, duration: float | None, bus: Bus,
                      master: ScriptedMaster | None = None) -> None:
    """Return once `stop` is set or after `duration` seconds; raise what the bus or master died of."""
    end = None if duration is None else time.monotonic() + duration
    while not stop.is_set():
        left = 0.2 if end is None else end - time.monotonic()
        if left <= 0:
            break
        # Not stop.wait: the signal handler sets `stop` in this thread, and an Event's wait holds
        # the lock its set takes, so a signal during the wait would hang here for good.
        time.sleep(min(0.2, left))
        check(bus, master)


def check(bus: Bus, master: ScriptedMaster | None) -> None:
    from analyzer.sim.bus import WireLogError

    if isinstance(bus.error, WireLogError):
        raise UsageError(str(bus.error))
    if bus.error is not None:
        raise bus.error
    if master is not None and master.error is not None:
        raise RuntimeError(f"the scripted master stopped: {master.error}") from master.error


def summary(bus: Bus, master: ScriptedMaster | None) -> None:
    line = bus.line
    parts = [f"{line.commands} commands to the servos, {line.responses} responses"]
    if line.faults:
        parts.append(f"faults: {line.faults.dropped} dropped, {line.faults.corrupted} corrupted")
    if bus.stalls:
        times = "once" if bus.stalls == 1 else f"{bus.stalls} times"
        parts.append(f"the wire stalled {times}, {bus.stalled_ns / MS:.1f} ms in all (the host was busy)")
    if not bus.realtime:
        parts.append("no real-time priority (root or an rtprio limit gives it): on a busy host the wire log's "
                     "times can be early by the host's delays")
    unread = {k: v for k, v in bus.dropped.items() if v}
    if unread:
        parts.append("not read: " + ", ".join(f"{v} bytes on the {k} pty" for k, v in unread.items()))
    print("servoshark: bus: " + "; ".join(parts), file=sys.stderr)
    if master is not None:
        print(f"servoshark: {master.summary()}", file=sys.stderr)


def _do_sim(args: argparse.Namespace) -> int:
    from analyzer.sim.master import ScriptedMaster

    stop = threading.Event()
    # Handlers first: a SIGTERM right after the paths are printed still ends the run cleanly.
    with on_signals(stop.set), running_bus(args) as bus:
        master = None
        if args.master:
            master = ScriptedMaster(bus.master.path, args.master, args.servos, baud=args.baud,
                                    interval_ns=args.interval, seed=args.seed or 0).start()
        try:
            run_until_stopped(stop, args.duration, bus, master)
        finally:
            if master is not None:
                master.stop()
        summary(bus, master)
    return 0


# -- argument types -----------------------------------------------------------
def _servo_ids(text: str) -> list[int]:
    ids: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        lo, sep, hi = part.partition("-")
        first = exact(lo.strip(), WHOLE)
        last = exact(hi.strip(), WHOLE) if sep else first
        if first is None or last is None:
            raise argparse.ArgumentTypeError(f"not a servo id or range: {part!r} (e.g. 0,1,2 or 0-5)")
        if not (0 <= first <= 254 and 0 <= last <= 254) or last < first:
            raise argparse.ArgumentTypeError(f"servo ids are 0..254 (0xff is broadcast): {part!r}")
        ids.extend(range(int(first), int(last) + 1))
    if not ids:
        raise argparse.ArgumentTypeError("no servo ids given")
    if len(set(ids)) != len(ids):
        raise argparse.ArgumentTypeError(f"a servo id is given twice: {text!r}")
    return ids


def _faults(text: str) -> FaultSpec:
    from analyzer.sim.faults import parse_faults

    try:
        return parse_faults(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _fault_text(spec: FaultSpec) -> str:
    parts = []
    if spec.drop:
        parts.append(f"drop={spec.drop:g}")
    if spec.corrupt:
        parts.append(f"corrupt={spec.corrupt:g}")
    if spec.delay_ns:
        parts.append(f"delay={spec.delay_ns / MS:g}ms")
    return ",".join(parts) or "none"





