"""source -> splitter -> dissector: the decode half of DESIGN's pipeline."""
from __future__ import annotations

from collections.abc import Iterable, Iterator

from dissectors import dissect

from .framing import split
from .model import Chunk, Decoded, Frame, Junk, Tick
from .options import char_ns

DEFAULT_BAUD = 115200


def decode(chunks: Iterable[Chunk], *, baud: int = DEFAULT_BAUD) -> Iterator[Decoded | Junk | Tick]:
    for item in split(chunks, char_ns=char_ns(baud)):
        yield dissect(item) if isinstance(item, Frame) else item
