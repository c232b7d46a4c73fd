"""Lossless recording of live ports to pcapng: one Enhanced Packet Block per read.

The file's bytes are the port's bytes. It is flushed at least once a second,
so a crash or a kill leaves a file that decodes up to the last second. With a
size limit it rotates like tshark's ring buffer: FILE_00001_YYYYmmddHHMMSS.pcapng,
keeping the last N files.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import TextIO

from .framing import Splitter
from .model import Chunk, Frame
from .pipeline import char_ns
from .sources.pcapng import PcapngWriter

FLUSH_NS = 1_000_000_000
STATUS_NS = 500_000_000


class RingFiles:
    """The output file, or a ring of them when there is a size limit."""

    def __init__(self, path: Path, interfaces: list[str], max_bytes: int | None, keep: int | None):
        self.path = path
        self.interfaces = interfaces
        self.max_bytes = max_bytes
        self.keep = keep
        self.files: list[Path] = []  # the ones still on disk, oldest first
        self.opened = 0
        self.stream = None
        self.writer: PcapngWriter | None = None
        self._open()

    def _name(self) -> Path:
        if self.max_bytes is None:
            return self.path
        stamp = time.strftime("%Y%m%d%H%M%S")
        return self.path.with_name(f"{self.path.stem}_{self.opened:05d}_{stamp}{self.path.suffix}")

    def _open(self) -> None:
        self.opened += 1
        name = self._name()
        self.stream = open(name, "wb")
        self.writer = PcapngWriter(self.stream, self.interfaces)
        self.files.append(name)
        if self.keep is not None:
            while len(self.files) > self.keep:
                self.files.pop(0).unlink(missing_ok=True)

    def write(self, chunk: Chunk) -> None:
        if self.max_bytes is not None and self.stream.tell() >= self.max_bytes:
            self.writer.close()
            self._open()
        self.writer.write(chunk)

    def flush(self) -> None:
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


class Status:
    """bytes, frames, errors and rate on one stderr line, redrawn in place; silent when not a terminal."""

    def __init__(self, out: TextIO = sys.stderr):
        self.out = out
        self.on = out.isatty()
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


def record(chunks: Iterable[Chunk], files: RingFiles, baud: int, status: Status) -> tuple[int, int, int, int]:
    """Write every chunk; returns (bytes, packets, frames, errors). Counting frames never delays writing."""
    splitters: dict[int, Splitter] = {}
    nbytes = packets = frames = errors = 0
    last_flush = time.monotonic_ns()
    try:
        for chunk in chunks:
            if chunk.data:
                files.write(chunk)
                nbytes += len(chunk.data)
                packets += 1
                sp = splitters.get(chunk.channel)
                if sp is None:
                    sp = splitters[chunk.channel] = Splitter(char_ns=char_ns(baud))
                for r in sp.feed(chunk.data):
                    frames += isinstance(r, Frame)
                    errors += not isinstance(r, Frame) or r.checksum_ok is not True
            now = time.monotonic_ns()
            if now - last_flush >= FLUSH_NS:
                files.flush()
                last_flush = now
            status.show(nbytes, frames, errors)
    finally:
        files.close()
        status.clear()
    return nbytes, packets, frames, errors
