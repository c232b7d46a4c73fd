"""`servoshark export CAPTURE --mcap OUT | --pcapng OUT | --foxglove-ws`: the capture, for Foxglove and Wireshark."""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, BinaryIO, ParamSpec, TypeVar

from analyzer.errors import UsageError
from analyzer.model import Event
from analyzer.output.mcap import LIVE_FLUSH_NS, McapSink, Publish, metadata, run, schema_of
from analyzer.output.pcapng import FrameWriter

from .common import add_analysis_args, add_capture_args, cannot_write, consume, ended, open_chain, port_lost, same_file

if TYPE_CHECKING:
    from foxglove.websocket import WebSocketServer

WS_PORT = 8765  # Foxglove's default
P = ParamSpec("P")
R = TypeVar("R")


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "export",
        help="export a capture to MCAP (Foxglove) or pcapng (Wireshark), or serve a live port to Foxglove",
        description="Decode and analyse a capture (or a live port) and write it for other tools:\n"
        "--mcap: JSON channels for Foxglove (/bus/frames, /bus/raw, /servo/<id>/state, /bus/findings,\n"
        "/bus/stats); servoshark reads it back. --pcapng: one packet per frame and junk run,\n"
        "direction in epb_flags, findings as packet comments. --foxglove-ws: the MCAP's channels\n"
        "served live on localhost over Foxglove's WebSocket protocol (pip install 'servoshark[foxglove]').",
        epilog="examples:\n  servoshark export captures/polling.pcapng --mcap polling.mcap\n"
        "  servoshark export bus.pcapng --pcapng frames.pcapng --mcap run.mcap\n"
        "  servoshark export /dev/ttyUSB0 --mcap live.mcap --duration 60\n"
        "  servoshark export /dev/ttyUSB0 --foxglove-ws --port 8765",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_capture_args(p)
    p.add_argument("--mcap", metavar="OUT", help="write an MCAP file (- for standard output)")
    p.add_argument("--pcapng", metavar="OUT", help="write a pcapng of the frames (- for standard output)")
    p.add_argument("--foxglove-ws", action="store_true",
                   help="serve a live port's channels to Foxglove over WebSocket on localhost")
    p.add_argument("--port", type=tcp_port, default=WS_PORT, metavar="N",
                   help=f"--foxglove-ws: the TCP port on 127.0.0.1 (default {WS_PORT}, Foxglove's; 0 any free one)")
    add_analysis_args(p)
    p.set_defaults(func=_do_export)


def _do_export(args: argparse.Namespace) -> int:
    if not (args.mcap or args.pcapng or args.foxglove_ws):
        raise UsageError("nothing to export to: give --mcap OUT, --pcapng OUT or --foxglove-ws")
    if args.mcap == "-" and args.pcapng == "-":
        raise UsageError("--mcap - and --pcapng -: only one can go to standard output")
    if "-" in (args.mcap, args.pcapng) and sys.stdout.isatty():
        raise UsageError("- would write binary to the terminal; pipe it or give a file")
    if args.port != WS_PORT and not args.foxglove_ws:
        raise UsageError("--port is the --foxglove-ws server's")
    for out in (args.mcap, args.pcapng):
        if out not in (None, "-") and same_file(out, args.capture):
            raise UsageError(f"{out} is the capture being read: write to another file")
    serve = _server(args.port) if args.foxglove_ws else None  # before anything is opened: the extra may be missing
    warnings: list[str] = []
    chain = open_chain(args, warnings)
    capture = chain.capture
    live = capture.live is not None
    if serve is not None and not live:
        capture.close()
        raise UsageError("--foxglove-ws serves a live port; open a file in Foxglove as an MCAP (--mcap OUT)")
    closers: list[Callable[[], None]] = []
    sinks: list[Publish] = []
    try:
        if args.mcap:
            mcap = _guarded(args.mcap, McapSink)(
                _open(args.mcap), metadata(capture.name, capture.format, capture.timing, args.baud),
                LIVE_FLUSH_NS if live else None, time.monotonic_ns)
            sinks.append(_guarded(args.mcap, mcap))
            closers.append(_guarded(args.mcap, mcap.close))
        pcapng = None
        if args.pcapng:
            pcapng = FrameWriter(_open(args.pcapng), capture.interfaces or (capture.name,))
            write_frame = _guarded(args.pcapng, pcapng.write)
            closers.append(_guarded(args.pcapng, pcapng.close if args.pcapng != "-" else pcapng.flush))
        if serve is not None:
            server, sink = serve()
            sinks.append(sink)
            closers.append(server.stop)
            print(f"servoshark: serving {capture.name} to Foxglove on ws://127.0.0.1:{server.port}",
                  file=sys.stderr)
    except BaseException:
        capture.close()
        raise

    def add(ev: Event) -> None:
        if pcapng is not None:
            write_frame(ev)

    events = ended(chain, args, run(chain, sinks))
    try:
        consume(events, add, "exported", warnings, progress=not live)
    finally:
        events.close()
        capture.close()
        for close in closers:
            close()
    return 1 if port_lost(capture.live, "everything received before it is written") else 0


def tcp_port(text: str) -> int:
    if not text.isdigit() or int(text) > 65535:
        raise argparse.ArgumentTypeError(f"a TCP port is 0..65535: {text!r}")
    return int(text)


def _open(path: str) -> BinaryIO:
    if path == "-":
        return sys.stdout.buffer
    try:
        return open(path, "wb")
    except OSError as e:
        raise cannot_write(path, e) from None


def _guarded(path: str, write: Callable[P, R]) -> Callable[P, R]:
    """`write`, whose OSError (a full disk) is the one error line about `path`."""
    def call(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return write(*args, **kwargs)
        except OSError as e:
            raise cannot_write(path, e) from None
    return call


def _server(port: int) -> Callable[[], tuple[WebSocketServer, Publish]]:
    """A function that starts foxglove-sdk's WebSocket server: (server, sink)."""
    try:
        import foxglove
    except ImportError:
        raise UsageError("--foxglove-ws needs the foxglove extra: pip install 'servoshark[foxglove]'") from None

    def start() -> tuple[WebSocketServer, Publish]:
        try:
            server = foxglove.start_server(name="servoshark", host="127.0.0.1", port=port)
        except RuntimeError as e:  # the port is taken
            raise UsageError(f"--foxglove-ws: cannot serve on port {port}: {e}") from None
        channels: dict[str, foxglove.Channel] = {}

        def sink(topic: str, log_time: int, message: dict[str, Any]) -> None:
            channel = channels.get(topic)
            if channel is None:
                schema = schema_of(topic)
                channel = channels[topic] = foxglove.Channel(
                    topic, message_encoding="json",
                    schema=foxglove.Schema(name=schema["title"], encoding="jsonschema",
                                           data=json.dumps(schema).encode()))
            channel.log(message, log_time=log_time)

        return server, sink

    return start
