"""Lossless recording of live ports to pcapng: one Enhanced Packet Block per read.

The file's bytes are the port's bytes. It is flushed at least once a second,
so a crash or a kill leaves a file that decodes up to the last second. With a
size limit it rotates like tshark's ring buffer: FILE_00001_YYYYmmddHHMMSS.pcapng,
keeping the last N files. To "-" (standard output) every read is flushed as it
comes, for a reader at the other end of a pipe. A file that cannot be written (a full disk, a rotation
that cannot create its file) ends the recording; what was written stays, cut back to its last
whole block (output.whole), so that it is still a valid pcapng.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import BinaryIO, TextIO

from .files import cannot_write
from .model import EDGE_JUNK, Chunk, Decoded, Junk, Tick
from .output.whole import open_whole
from .pipeline import decode
from .sources.pcapng import PcapngWriter

FLUSH_NS = 1_000_000_000
STATUS_NS = 500_000_000


class WriteError(Exception):
    """The output cannot be written; str() is one line: "FILE: cannot write: reason"."""


class RingFiles:
    """The output file, or a ring of them when there is a size limit.

    One port is one interface carrying channel 0; with two, each port is an
    interface named after it, carrying channels 1 and 2 (see PcapngWriter).
    """

    def __init__(self, path: Path, interfaces: list[str], max_bytes: int | None, keep: int | None) -> None:
        self.path = path
        self.interfaces = interfaces
        self.max_bytes = max_bytes
        self.keep = keep
        self.files: list[Path] = []  # the ones still on disk, oldest first
        self.opened = 0
        self.stream: BinaryIO  # the open file's, from _open
        self.writer: PcapngWriter | None = None  # None once closed
        self.current = path  # the file being written, for an error message
        self.to_stdout = str(path) == "-"  # a pipe to a live reader: each read goes out as it comes
        self.last_ns: int | None = None  # the latest time seen, reads and idle ticks alike
        self._open()

    def _name(self) -> Path:
        if self.max_bytes is None:
            return self.path
        stamp = time.strftime("%Y%m%d%H%M%S")
        return self.path.with_name(f"{self.path.stem}_{self.opened:05d}_{stamp}{self.path.suffix}")

    def _open(self) -> None:
        self.opened += 1
        name = self.current = self._name()
        self.stream = sys.stdout.buffer if self.to_stdout else open_whole(str(name))
        self.writer = PcapngWriter(self.stream, self.interfaces)
        self.files.append(name)
        if self.keep is not None:
            while len(self.files) > self.keep:
                self.files.pop(0).unlink(missing_ok=True)

    def seen(self, t_ns: int | None) -> None:
        """Time passed on the port (a read, or an idle tick): a file ends no earlier."""
        if t_ns is not None and (self.last_ns is None or t_ns > self.last_ns):
            self.last_ns = t_ns

    def _end(self, writer: PcapngWriter) -> None:
        """Say when the file's capture ended (an Interface Statistics Block): a question asked
        near its last packet was due before that end, or not."""
        if self.last_ns is not None:
            writer.end(self.last_ns)

    def _open_writer(self) -> PcapngWriter:
        if self.writer is None:
            raise WriteError(f"{self.current}: written after it was closed")
        return self.writer

    def write(self, chunk: Chunk) -> None:
        try:
            if self.max_bytes is not None and self.stream.tell() >= self.max_bytes:
                self.writer, writer = None, self._open_writer()
                self.seen(chunk.t_ns)
                self._end(writer)
                writer.close()
                self._open()
            self._open_writer().write(chunk)
            if self.to_stdout:
                self._open_writer().flush()
        except OSError as e:
            raise self._error(e) from None

    def flush(self) -> None:
        try:
            self._open_writer().flush()
        except OSError as e:
            raise self._error(e) from None

    def close(self) -> None:
        """Close the open file; WriteError if what was buffered cannot be written."""
        writer, self.writer = self.writer, None
        if writer is None:
            return
        try:
            try:
                self._end(writer)
            finally:
                writer.flush() if self.to_stdout else writer.close()  # standard output stays open for the CLI
        except OSError as e:
            raise self._error(e) from None

    def _error(self, e: OSError) -> Exception:
        return cannot_write(str(self.current), e, WriteError)  # standard output's is "-"


class Status:
    """bytes, frames, errors and rate on one stderr line, redrawn in place; silent when not a terminal."""

    def __init__(self, out: TextIO | None = None) -> None:
        self.out = out or sys.stderr  # looked up when made: stderr may have been replaced since import
        self.on = self.out.isatty()
        self.start = time.monotonic_ns()
        self.next = 0

    def show(self, nbytes: int, frames: int, errors: int, force: bool = False) -> None:
        now = time.monotonic_ns()
        if not self.on or (now < self.next and not force):
            return
        self.next = now + STATUS_NS
        rate = nbytes / max((now - self.start) / 1e9, 1e-9)
        self.out.write(f"\r{nbytes:,} bytes  {frames:,} frames  {errors:,} errors  {rate / 1000:.1f} kB/s\x1b[K")
        self.out.flush()

    def clear(self) -> None:
        if self.on:
            self.out.write("\r\x1b[K")
            self.out.flush()


def record(chunks: Iterable[Chunk], files: RingFiles, baud: int, status: Status,
           follow: Callable[[int], None] | None = None,
           items: Callable[[Iterator[Chunk]], Iterable[Decoded | Junk | Tick]] | None = None,
           ) -> tuple[int, int, int, int, str | None]:
    """Write every chunk; returns (bytes, packets, frames, errors, why writing failed or None).

    Each chunk is written before it is split, so counting frames never delays
    writing. On a write error the recording stops and the files are closed; the
    counts are of what was handed to them. When a servo acknowledges a new baud
    rate, `follow` is told it (through the pipeline's one baud-following path).
    `items` makes the records of the written chunks instead of the splitter and
    dissectors alone: `record --mcap` analyses and exports them on the way.
    """
    nbytes = packets = frames = errors = 0
    last_flush = time.monotonic_ns()

    def written() -> Iterator[Chunk]:
        nonlocal nbytes, packets, last_flush
        for chunk in chunks:
            files.seen(chunk.t_ns)
            if chunk.data:
                files.write(chunk)
                nbytes += len(chunk.data)
                packets += 1
            now = time.monotonic_ns()
            if now - last_flush >= FLUSH_NS:
                files.flush()
                last_flush = now
            status.show(nbytes, frames, errors)
            yield chunk

    failed = None
    records: Iterable[Decoded | Junk | Tick]
    try:
        if items is None:
            records = decode(written(), baud=baud, on_baud=None if follow is None else lambda rate, d: follow(rate))
        else:
            records = items(written())
        for item in records:
            # The capture's own edges (a frame cut by its start or end) are no error of the bus.
            if isinstance(item, Decoded):
                frames += 1
                errors += item.frame.checksum_ok is False or (item.frame.truncated and not item.frame.at_end)
            elif isinstance(item, Junk):
                errors += item.reason not in EDGE_JUNK
    except WriteError as e:
        failed = str(e)
    finally:
        status.clear()
        try:
            files.close()
        except WriteError as e:
            failed = failed or str(e)
    return nbytes, packets, frames, errors, failed
