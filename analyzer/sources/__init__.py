"""Capture files: one reader module per format, and the registry that picks one.

A gzip file of any format is read through (sources.gz), by its magic. A format
is chosen by content before suffix: a strong magic (pcapng, a Saleae
export's header row), then content that reads as hex text, then the suffix (a
text format's only for text content, so a binary capture named .txt is raw),
then any frame header in the content, which makes it raw. Every reader streams:
it yields `Chunk`s as it reads and never holds a whole file.
"""
from __future__ import annotations

import io
import os
import stat
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, BinaryIO

from analyzer.files import FileId, node_id, stream_id
from analyzer.model import Chunk
from analyzer.sources import gz, hextext, mcap, pcapng, raw, saleae, serial_port
from analyzer.sources.common import MAX_NS, MIN_NS, CaptureError
from analyzer.sources.follow import FollowedFile
from analyzer.sources.serial_port import LiveCapture

if TYPE_CHECKING:
    from _typeshed import WriteableBuffer


_LISTED = (raw, hextext, pcapng, saleae, mcap)
# Strong magic first, then hex text; raw's sniff (a header anywhere) is weak and yields to a suffix.
_SNIFFED = (mcap, pcapng, saleae, hextext)
_TEXT = (hextext, saleae)
HEAD_SIZE = 64 * 1024


def _ignore(message: str) -> None:
    pass


@dataclass
class Capture:
    name: str  # the path as given, or "-" for stdin
    format: str  # a format's NAME
    timing: str  # model.EXACT | model.ESTIMATED | model.NONE
    chunks: Iterator[Chunk]  # lazily read; the file is closed when they run out
    baud: int | None = None  # the line rate the capture itself shows (a Saleae export's byte durations)
    interfaces: tuple[str, ...] | None = None  # its interfaces' names (a pcapng's, a port's), if it has any
    _stream: BinaryIO | None = field(default=None, repr=False, compare=False)
    live: LiveCapture | None = field(default=None, repr=False, compare=False)  # a serial port
    followed: FollowedFile | None = field(default=None, repr=False, compare=False)  # a file still being written
    file_id: FileId | None = None  # the file read (standard input's too) or the port, which no output may be
    # Its chunks come as fast as they are asked for, to the end: a file on disk, not a port, a pipe or
    # a file followed (whose next chunk may keep a reader waiting).
    whole: bool = False

    def stop(self) -> None:
        """End the reading of a live port or a followed file at once, from any thread: what was
        read is still decoded to the end (a plain file simply ends)."""
        if self.live is not None:
            self.live.close()
        if self.followed is not None:
            self.followed.stop()

    def close(self) -> None:
        """Close the file or port early (stdin is left open)."""
        if self._stream is not None:
            self._stream.close()
        if self.live is not None:
            self.live.close()

    def __enter__(self) -> Capture:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def formats() -> list[tuple[str, str]]:
    """(name, one-line description) of every capture format."""
    return [(m.NAME, m.DESCRIPTION) for m in _LISTED]


def _with_latency(chunks: Iterator[Chunk], latency_ns: int) -> Iterator[Chunk]:
    for chunk in chunks:
        yield chunk if chunk.prev_ns is None else chunk._replace(latency_ns=latency_ns)


def open_capture(path: str, *, warn: Callable[[str], None] = _ignore, baud: int = 115200,
                 duration_s: float | None = None, follow: bool = False, latency_ns: int | None = None) -> Capture:
    """Open a capture file, stdin for "-", or a live serial port, and pick its format. Raises CaptureError.

    `baud`, `duration_s` and `latency_ns` apply to a port: its line rate, when to stop reading, and its
    adapter's latency (None: serial_port.default_latency_ns). `latency_ns` also replaces the latency a
    recording kept for its reads (an adapter found to hold bytes longer). With `follow`, a file is read
    as it is written (sources.follow), until Ctrl-C or `duration_s`.
    """
    if path != "-" and serial_port.is_port(path):
        try:
            live = serial_port.LiveCapture([path], baud, warn, latency_ns)
        except serial_port.PortError as e:
            raise CaptureError(str(e)) from None
        return Capture(path, serial_port.NAME, serial_port.TIMING, live.chunks(duration_s), interfaces=(path,),
                       live=live, file_id=node_id(path))
    label = "<stdin>" if path == "-" else path
    if path == "-":
        if sys.stdin is None:
            raise CaptureError(f"{label}: there is no standard input")
        file: BinaryIO = sys.stdin.buffer
    else:
        try:
            # A FollowedFile is a raw stream, not a BinaryIO: the readers only read, readinto and close it.
            file = FollowedFile(path, duration_s, warn=warn) if follow else open(path, "rb")  # type: ignore[assignment]
        except OSError as e:
            raise CaptureError(f"{label}: {_os_reason(e)}") from None
    try:
        head, stream = _take_head(file)
        inner = path
        if gz.sniff(head):  # any format, compressed: what is inside is picked, by its content and name
            head, stream = _take_head(gz.opened(stream, warn, label, HEAD_SIZE))
            inner = path.removesuffix(".gz")
        if (why := gz.other_compression(head)) is not None:
            raise CaptureError(f"{label}: {why}")
        module = _pick(head, inner, label)
        # A hex file has time only when its lines carry timestamps; an MCAP says in its metadata.
        timing = module.timing(head) if hasattr(module, "timing") else module.TIMING
        # The rate the capture itself shows: a Saleae export's byte durations, an MCAP's metadata.
        rate = module.baud(head) if hasattr(module, "baud") else None
        names = module.interfaces(head) if hasattr(module, "interfaces") else None
        chunks = module.read(stream, warn, name=label)
        if latency_ns is not None:
            chunks = _with_latency(chunks, latency_ns)
    except BaseException as e:
        if path != "-":
            file.close()
        if isinstance(e, OSError):
            raise CaptureError(f"{label}: {_os_reason(e)}") from None
        raise
    # Closing the reader's stream closes the file under it; stdin stays open.
    owned = None if path == "-" else stream
    return Capture(path, module.NAME, timing, _guarded(chunks, owned, label), rate, names, owned,
                   followed=file if isinstance(file, FollowedFile) else None, file_id=stream_id(file),
                   whole=not follow and _regular(file))


def _pick(head: bytes, path: str, label: str) -> ModuleType:
    if not head:
        return raw
    for module in _SNIFFED:
        if module.sniff(head):
            return module
    suffix = Path(path).suffix.lower() if path != "-" else ""
    for module in _LISTED:
        if suffix in module.SUFFIXES:
            return raw if module in _TEXT and not hextext.looks_text(head) else module
    if raw.sniff(head):
        return raw
    names = ", ".join(m.NAME for m in _LISTED)
    raise CaptureError(f"{label}: not a capture of any known format ({names})")


def _take_head(stream: BinaryIO) -> tuple[bytes, BinaryIO]:
    """Read up to HEAD_SIZE bytes to sniff, and a stream that starts again at them.

    Reads only until some format recognises the head, so a live pipe is not held
    up waiting for 64 KiB.
    """
    read1 = getattr(stream, "read1", stream.read)
    head = b""
    while len(head) < HEAD_SIZE:
        more = read1(HEAD_SIZE - len(head))
        if not more:
            break
        head += more
        if raw.sniff(head) or gz.sniff(head) or any(m.sniff(head) for m in _SNIFFED):
            break
    if stream.seekable():
        stream.seek(-len(head), io.SEEK_CUR)
        return head, stream
    return head, io.BufferedReader(_Prefixed(head, stream), HEAD_SIZE)


class _Prefixed(io.RawIOBase):
    """A pipe with its already-read head put back in front."""

    def __init__(self, head: bytes, stream: BinaryIO) -> None:
        self._head = memoryview(head)
        self._stream = stream
        self._read1 = getattr(stream, "read1", stream.read)

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: WriteableBuffer) -> int:
        out = memoryview(buffer).cast("B")
        if self._head:
            n = min(len(out), len(self._head))
            out[:n] = self._head[:n]
            self._head = self._head[n:]
            return n
        data = self._read1(len(out))
        out[: len(data)] = data
        return len(data)

    def close(self) -> None:
        super().close()
        self._stream.close()


def _guarded(chunks: Iterator[Chunk], stream: BinaryIO | None, label: str) -> Iterator[Chunk]:
    try:
        yield from chunks
    except OSError as e:
        raise CaptureError(f"{label}: {_os_reason(e)}") from None
    finally:
        _close(stream)


def _regular(file: BinaryIO) -> bool:
    """A regular file on disk (stdin too, when it is redirected from one)."""
    try:
        return stat.S_ISREG(os.fstat(file.fileno()).st_mode)
    except (OSError, AttributeError, ValueError):  # no descriptor: a stream made in memory
        return False


def _close(stream: BinaryIO | None) -> None:
    if stream is not None:
        stream.close()


def _os_reason(e: OSError) -> str:
    if isinstance(e, FileNotFoundError):
        return "no such file"
    if isinstance(e, IsADirectoryError):
        return "is a directory"
    if isinstance(e, PermissionError):
        return "permission denied"
    return e.strerror or str(e)


__all__ = ["MAX_NS", "MIN_NS", "Capture", "CaptureError", "FollowedFile", "LiveCapture", "formats", "open_capture"]
