"""Raw binary: the bytes as they were on the wire, with no time."""
from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import BinaryIO

from analyzer.model import NONE, Chunk
from dissectors.envelope import HEADERS

NAME = "raw"
DESCRIPTION = "raw binary, the bytes as they were on the wire (no time)"
SUFFIXES = (".bin", ".raw")
TIMING = NONE

BLOCK = 64 * 1024


def sniff(head: bytes) -> bool:
    """A frame header somewhere in the head. The registry asks last, so text formats win."""
    return any(h in head for h in HEADERS.values())


def read(stream: BinaryIO, warn: Callable[[str], None], name: str = "-") -> Iterator[Chunk]:
    # read1 returns full blocks from a file and whatever has arrived from a pipe.
    read1 = getattr(stream, "read1", stream.read)
    while block := read1(BLOCK):
        yield Chunk(None, block)
