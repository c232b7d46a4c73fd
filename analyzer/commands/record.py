"""`servoshark record PORT [PORT2] -o FILE.pcapng`: everything on the wire, losslessly, for later."""
from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from analyzer.errors import UsageError
from analyzer.files import Output, cannot_write, check_outputs, node_id
from analyzer.options import DEFAULT_BAUD, Options

from .argtypes import baud, megabytes, positive_int, seconds
from .common import add_latency_arg, auto_baud, port_lost

if TYPE_CHECKING:
    from analyzer.model import Chunk, Decoded, Junk, Tick
    from analyzer.sources.serial_port import LiveCapture


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "record",
        help="record a live port to pcapng, losslessly",
        description="Record one serial port (or two, for a tap with separate master and servo lines)\n"
        "to pcapng: one packet per read, ns timestamps, the port as the interface. The file\n"
        "is flushed every second, so a crash leaves a file that decodes; Ctrl-C closes it. A full\n"
        "disk, or a port that goes away, ends the recording (exit 1): what came is kept, in whole blocks.",
        epilog="examples:\n  servoshark record /dev/ttyUSB0 -o bus.pcapng\n"
        "  servoshark record /dev/ttyUSB0 --baud auto --duration 60 -o bus.pcapng\n"
        "  servoshark record /dev/ttyUSB0 /dev/ttyUSB1 -o tap.pcapng\n"
        "  servoshark record /dev/ttyUSB0 -o bus.pcapng --ring 10 --max-size 100\n"
        "  servoshark record /dev/ttyUSB0 -o - | servoshark decode -",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("ports", nargs="+", metavar="PORT", help="device path or pyserial URL; at most two")
    p.add_argument("-o", "--output", required=True, metavar="FILE.pcapng",
                   help="the pcapng file to write; - for standard output, e.g. into servoshark decode -")
    p.add_argument("--baud", type=baud, default=DEFAULT_BAUD,
                   help=f"line rate, or 'auto' to find it from the traffic (default {DEFAULT_BAUD})")
    add_latency_arg(p)
    p.add_argument("--duration", type=seconds, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--max-size", type=megabytes, metavar="MB",
                   help="start a new file when this one reaches MB megabytes")
    p.add_argument("--ring", type=positive_int, metavar="N", help="with --max-size: keep only the last N files")
    p.add_argument("--mcap", metavar="OUT",
                   help="also write the recording decoded and analysed to an MCAP file, for Foxglove "
                   "(as servoshark export --mcap writes it); - for standard output")
    p.set_defaults(func=_do_record)


def _do_record(args: argparse.Namespace) -> int:
    from analyzer.output.summary import plural
    from analyzer.recorder import RingFiles, Status, record
    from analyzer.sources.serial_port import LiveCapture, PortError, is_port

    if len(args.ports) > 2:
        raise UsageError("record takes one port, or two for a tap with separate master and servo lines")
    if args.ring is not None and args.max_size is None:
        raise UsageError("--ring needs --max-size: the size at which a file is full")
    for port in args.ports:
        if not is_port(port):
            raise UsageError(f"{port}: not a serial port (record reads live ports; to decode a file use "
                             "servoshark decode)" if os.path.exists(port) else f"{port}: no such port")
    out = Path(args.output)
    if args.mcap is not None and args.max_size is not None:
        raise UsageError("--mcap writes one file: it cannot rotate with --max-size")
    if args.output == "-" and args.max_size is not None:
        raise UsageError("-o - writes one stream to standard output: it cannot rotate (--max-size)")
    check_outputs([Output("-o", args.output, "pcapng"), Output("--mcap", args.mcap, "MCAP")],
                  [node_id(port) for port in args.ports])

    def warn(message: str) -> None:
        print(f"servoshark: warning: {message}", file=sys.stderr)

    rate = auto_baud(args.ports[0]) if args.baud == "auto" else args.baud
    try:
        live = LiveCapture(args.ports, rate, warn, args.latency)
    except PortError as e:
        raise UsageError(str(e)) from None
    opening = args.output
    try:
        max_bytes = None if args.max_size is None else round(args.max_size * 1_000_000)
        files = RingFiles(out, args.ports, max_bytes, args.ring)
        opening = args.mcap
        mcap = None if args.mcap is None else McapRecording(args.mcap, args.ports, live, rate, warn)
    except OSError as e:
        live.close()
        raise cannot_write(opening, e) from None
    chunks = live.chunks(args.duration)

    def follow(new: int) -> None:
        live.set_baud(new)
        warn(f"a servo acknowledged a baud rate of {new}: now recording at {new}")

    try:
        nbytes, packets, frames, errors, failed = record(chunks, files, rate, Status(sys.stderr), follow,
                                                         None if mcap is None else mcap.items)
    finally:
        chunks.close()  # after a write error the reading is unfinished: end it, close the ports
        live.close()
        if mcap is not None:
            failed = mcap.close() or failed
    if failed:
        print(f"servoshark: error: {failed}", file=sys.stderr)
        return 1
    kept = len(files.files)
    names = str(files.files[-1]) if files.opened == 1 else (
        f"{files.opened} files, the last {kept} kept, the newest {files.files[-1]}" if kept < files.opened
        else f"{kept} files, the last {files.files[-1]}")
    names = "standard output" if files.to_stdout else names
    print(f"servoshark: wrote {names}: {plural(nbytes, 'byte')} in {plural(packets, 'packet')}, "
          f"{plural(frames, 'frame')}, {plural(errors, 'error')}", file=sys.stderr)
    return 1 if port_lost(live, "everything received before it is in the file") else 0


class McapRecording:
    """`record --mcap`: the recorded chunks through the whole pipeline into an MCAP, as `export` writes it."""

    def __init__(self, path: str, ports: list[str], live: LiveCapture, baud: int,
                 warn: Callable[[str], None]) -> None:
        from analyzer.output.mcap import LIVE_FLUSH_NS, McapSink, metadata
        from analyzer.output.whole import open_whole
        from analyzer.sources import serial_port

        self.path = path
        self.name = ", ".join(ports)
        self.live, self.baud, self.warn = live, baud, warn
        meta = metadata(self.name, serial_port.NAME, serial_port.TIMING, baud)
        self.sink = McapSink(sys.stdout.buffer if path == "-" else open_whole(path), meta, LIVE_FLUSH_NS,
                             time.monotonic_ns)

    def items(self, chunks: Iterator[Chunk]) -> Iterator[Decoded | Junk | Tick]:
        from analyzer.output.mcap import run
        from analyzer.pipeline import Chain
        from analyzer.sources import Capture, serial_port

        capture = Capture(self.name, serial_port.NAME, serial_port.TIMING, chunks, live=self.live)
        for ev in run(Chain(capture, Options(baud=self.baud), self.warn), [self.write]):
            yield ev.item

    def write(self, topic: str, log_time: int, message: dict[str, Any]) -> None:
        try:
            self.sink(topic, log_time, message)
        except OSError as e:
            raise self._error(e) from None

    def close(self) -> str | None:
        """Finish the file: its last chunk, summary and footer; why that failed, or None."""
        try:
            self.sink.close()
        except OSError as e:
            error = self._error(e)
            if isinstance(error, BrokenPipeError):
                raise error from None
            return str(error)
        return None

    def _error(self, e: OSError) -> Exception:
        from analyzer.recorder import WriteError

        return cannot_write(self.path, e, WriteError)
