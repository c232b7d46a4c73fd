"""source -> splitter -> dissector: the decode half of DESIGN's pipeline."""
from __future__ import annotations

from collections.abc import Iterable, Iterator

from dissectors import dissect

from .framing import split
from .model import Chunk, Decoded, Frame, Junk, Tick

DEFAULT_BAUD = 115200


def char_ns(baud: int) -> int:
    """One 8N1 character (10 bit times) in ns: 86,806 at 115200."""
    return round(10 * 1_000_000_000 / baud)


def decode(chunks: Iterable[Chunk], *, baud: int = DEFAULT_BAUD) -> Iterator[Decoded | Junk | Tick]:
    for item in split(chunks, char_ns=char_ns(baud)):
        yield dissect(item) if isinstance(item, Frame) else item
