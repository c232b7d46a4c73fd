"""`servoshark export CAPTURE --mcap OUT | --pcapng OUT | --foxglove-ws`: the capture, for Foxglove and Wireshark."""
from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from types import FrameType
from typing import TYPE_CHECKING, Any, BinaryIO, ParamSpec, TypeVar

from analyzer.errors import UsageError
from analyzer.files import Output, cannot_write, check_outputs

from .argtypes import Whole
from .common import add_analysis_args, add_capture_args, consume, ended, open_chain, port_lost

if TYPE_CHECKING:
    from foxglove.websocket import WebSocketServer

    from analyzer.model import Chunk, Event
    from analyzer.output.mcap import Publish

WS_PORT = 8765  # Foxglove's default
tcp_port = Whole("a TCP port", 65535, zero_ok=True)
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
        "served live on localhost over Foxglove's WebSocket protocol (pip install 'servoshark[foxglove]').\n"
        "A live port is exported until Ctrl-C or --duration, and flushed every second. Ctrl-C on a\n"
        "file ends the reading where it is: the files are finished with what was read, exit 130.\n"
        "A full disk ends the export (exit 2), its files cut back to their last whole block or record.",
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
    from analyzer.output.mcap import LIVE_FLUSH_NS, McapSink, metadata, run
    from analyzer.output.pcapng import FrameWriter
    from analyzer.output.summary import plural

    if not (args.mcap or args.pcapng or args.foxglove_ws):
        raise UsageError("nothing to export to: give --mcap OUT, --pcapng OUT or --foxglove-ws")
    if args.port != WS_PORT and not args.foxglove_ws:
        raise UsageError("--port is the --foxglove-ws server's")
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
        check_outputs([Output("--mcap", args.mcap, "MCAP"), Output("--pcapng", args.pcapng, "pcapng")],
                      [capture.file_id])
        if args.mcap:
            mcap = _guarded(args.mcap, McapSink)(
                _open(args.mcap), metadata(capture.name, capture.format, capture.timing, args.baud),
                LIVE_FLUSH_NS if live else None, time.monotonic_ns)
            sinks.append(_guarded(args.mcap, mcap))
            closers.append(_guarded(args.mcap, mcap.close))
        pcapng = None
        if args.pcapng:
            pcapng = _guarded(args.pcapng, FrameWriter)(_open(args.pcapng), capture.interfaces or (capture.name,))
            write_frame = _guarded(args.pcapng, pcapng.write)
            closers.append(_guarded(args.pcapng, pcapng.close if args.pcapng != "-" else pcapng.flush))
            if live:  # each message is a moment to look at the clock: /bus/stats comes every second
                sinks.append(_every(LIVE_FLUSH_NS, _guarded(args.pcapng, pcapng.flush)))
        if serve is not None:
            server, sink = serve()
            sinks.append(sink)
            closers.append(server.stop)
            print(f"servoshark: serving {capture.name} to Foxglove on ws://127.0.0.1:{server.port}",
                  file=sys.stderr)
    except BaseException:
        capture.close()
        with contextlib.suppress(UsageError, BrokenPipeError):  # what failed here is the error said
            _close_all(closers)  # a file opened before it is still finished
        raise
    records = 0

    def add(ev: Event) -> None:
        nonlocal records
        records += 1
        if pcapng is not None:
            write_frame(ev)

    # A live port and a followed file end at Ctrl-C by themselves; a file is read until it.
    stopped = None if live or capture.followed is not None else _UntilInterrupted(capture.chunks)
    if stopped is not None:
        capture.chunks = iter(stopped)
    events = ended(chain, args, run(chain, sinks))
    with stopped or contextlib.nullcontext():
        try:
            consume(events, add, "exported", warnings, progress=not live)
        finally:
            events.close()
            capture.close()
            _close_all(closers)
    files = " and ".join(out for out in (args.mcap, args.pcapng) if out not in (None, "-"))
    if stopped is not None and stopped.cut:
        print(f"servoshark: interrupted: wrote {files or 'standard output'}, complete, with the first "
              f"{plural(records, 'record')}", file=sys.stderr)
        return 130
    if live and files:  # the end of a live export is Ctrl-C, --duration or a lost port: say what it kept
        print(f"servoshark: wrote {files}: {plural(records, 'record')}", file=sys.stderr)
    return 1 if port_lost(capture.live, "everything received before it is written") else 0


def _close_all(closers: list[Callable[[], None]]) -> None:
    """Every file is finished, even after another failed to be; then the first failure is said."""
    failed = None
    for close in closers:
        try:
            close()
        except (UsageError, BrokenPipeError) as e:  # BrokenPipeError: standard output's reader went away
            failed = failed or e
    if failed is not None:
        raise failed


def _every(period_ns: int, action: Callable[[], None]) -> Callable[..., None]:
    """A sink that does `action` when `period_ns` has passed since it last did."""
    due = time.monotonic_ns() + period_ns

    def sink(*_message: object) -> None:
        nonlocal due
        if (now := time.monotonic_ns()) >= due:
            action()
            due = now + period_ns
    return sink


class _Stop(BaseException):
    """Ctrl-C while the capture was being read (a BaseException: readers let it through)."""


class _UntilInterrupted:
    """A capture file's chunks until its end or the first Ctrl-C (or SIGTERM): what was read by
    then is exported and the files finished, a second Ctrl-C as usual. The signal cuts the read
    under way, which may wait on a pipe; anywhere else it only says to read no more, so a writer
    is never stopped half way through a block or a chunk."""

    def __init__(self, chunks: Iterator[Chunk]):
        self._chunks = chunks
        self._reading = False
        self._asked = False
        self.cut = False  # the reading ended at the signal, before the capture's end
        self._saved: dict[int, Any] = {}

    def __iter__(self) -> Iterator[Chunk]:
        try:
            while not self._asked:
                self._reading = True
                try:
                    chunk = next(self._chunks)
                except StopIteration:
                    return
                finally:
                    self._reading = False
                yield chunk
        except _Stop:
            pass
        self.cut = True

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self._asked:
            raise KeyboardInterrupt
        self._asked = True
        if self._reading:
            raise _Stop

    def __enter__(self) -> _UntilInterrupted:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._saved[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)


def _open(path: str) -> BinaryIO:
    from analyzer.output.whole import open_whole

    if path == "-":
        return sys.stdout.buffer
    try:
        return open_whole(path)  # a full disk leaves whole blocks and records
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
        from analyzer.output.mcap import schema_of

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
