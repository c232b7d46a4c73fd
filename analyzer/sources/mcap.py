"""MCAP that servoshark wrote (`export --mcap`, `record --mcap`): its `/bus/raw` channel read back.

`/bus/raw` holds the chunks exactly as the original source delivered them (time,
bytes, channel, start flag), so decoding it gives the records the original gave.
A file may hold several `/bus/raw` channels (recordings merged with `mcap merge`):
the messages of all of them are read, in file order, which is log_time order in a
merged file. An export of a quiet bus has no `/bus/raw` channel at all: its
servoshark metadata record says it is ours, and it is a capture of nothing.
Read in file order with the streaming reader and CRCs checked, so standard
input and a file cut off by a killed writer read up to the cut (with a
warning). The capture's timing quality is in the metadata record at the
file's start. The mcap library and its decompressors are imported only to read one:
every capture is sniffed with this module.
"""
from __future__ import annotations

import base64
import io
import json
import struct
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, BinaryIO

from analyzer.model import ESTIMATED, EXACT, NONE, Chunk
from analyzer.output.summary import plural
from analyzer.sources.common import MAX_NS, MIN_NS, CaptureError

if TYPE_CHECKING:
    from mcap.records import Chunk as McapChunk
    from mcap.records import McapRecord

NAME = "mcap"
DESCRIPTION = "MCAP written by servoshark export or record --mcap (its /bus/raw channel)"
SUFFIXES = (".mcap",)
TIMING = ESTIMATED  # what the metadata says, see timing()
MAGIC = b"\x89MCAP0\r\n"
RAW = "/bus/raw"
METADATA = "servoshark"


def sniff(head: bytes) -> bool:
    return head.startswith(MAGIC)


def timing(head: bytes) -> str:
    """The timing quality of the capture the file was made from."""
    t = _metadata(head).get("timing")
    return t if t in (EXACT, ESTIMATED, NONE) else ESTIMATED


def baud(head: bytes) -> int | None:
    """The line rate the capture was analysed at, so that it decodes alike without --baud."""
    rate = _metadata(head).get("baud", "")
    return int(rate) if rate.isdigit() and int(rate) > 0 else None


def _metadata(head: bytes) -> dict[str, str]:
    """The servoshark metadata record: written before any chunk, so it is in the head."""
    from mcap.exceptions import EndOfFile, McapError
    from mcap.records import Chunk as McapChunk
    from mcap.records import Metadata
    from mcap.stream_reader import StreamReader

    try:
        for rec in StreamReader(io.BytesIO(head), emit_chunks=True, record_size_limit=RECORD_LIMIT).records:
            if isinstance(rec, Metadata) and rec.name == METADATA:
                return rec.metadata
            if isinstance(rec, McapChunk):
                break
    except (EndOfFile, McapError, ValueError, OverflowError, struct.error):
        pass
    return {}


def read(stream: BinaryIO, warn: Callable[[str], None], name: str = "-") -> Iterator[Chunk]:
    from mcap.stream_reader import StreamReader

    whole = _Whole(stream)
    reader = StreamReader(whole,  # type: ignore[arg-type]  # it only calls read(n), which _Whole has
                          emit_chunks=True, validate_crcs=True, record_size_limit=RECORD_LIMIT)
    return _chunks(_records(reader.records, whole), whole, warn, name)


# No record, nor a chunk's content, is this long in a file servoshark writes (its chunks are
# 1 MiB): a longer length is corruption, and is not allocated.
RECORD_LIMIT = 64 * 1024 * 1024
_PIECE = 1024 * 1024


def _records(records: Iterator[McapRecord], whole: _Whole) -> Iterator[McapRecord]:
    """The records, a chunk's unpacked in its place (with its CRC checked), once its size is believable."""
    from mcap.exceptions import McapError
    from mcap.records import Chunk as McapChunk
    from mcap.stream_reader import breakup_chunk

    for rec in records:
        whole.boundary = whole.offset  # the stream reader has read the record whole, padding too
        if not isinstance(rec, McapChunk):
            yield rec
        elif rec.uncompressed_size > RECORD_LIMIT or _content_size(rec) not in (None, rec.uncompressed_size):
            raise McapError(f"a chunk says it holds {rec.uncompressed_size} bytes, its data otherwise: corrupt")
        else:
            yield from breakup_chunk(rec, validate_crc=True)


def _content_size(chunk: McapChunk) -> int | None:
    """The size the compressed frame's own header gives, if any: the decompressor allocates it."""
    if chunk.compression == "zstd":
        import zstandard

        size = zstandard.frame_content_size(chunk.data)
        return None if size < 0 else size
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.get_frame_info(chunk.data).get("content_size") or None
    return None


class _Whole:
    """A stream whose short read is the end of the file: a record cut there is cut, not corrupt.

    Read in pieces, so a corrupt length is never allocated whole: the file ends first.
    """

    def __init__(self, stream: BinaryIO):
        self._stream = stream
        self.offset = 0  # the bytes read so far
        self.boundary = len(MAGIC)  # where the last whole record ended

    def read(self, n: int) -> bytes:
        if n <= _PIECE:
            data = self._stream.read(n)
        else:
            parts, left = [], n
            while left and (part := self._stream.read(min(left, _PIECE))):
                parts.append(part)
                left -= len(part)
            data = b"".join(parts)
        self.offset += len(data)
        if 0 < len(data) < n:
            from mcap.exceptions import EndOfFile

            raise EndOfFile()
        return data

    def cut(self) -> str:
        """Where the file ends, for the warning that it was cut off there."""
        if self.offset < len(MAGIC):
            return "in its magic"
        if self.offset == self.boundary:
            return f"at byte {self.offset}, between records, with no footer"
        return f"in the middle of the record at byte {self.boundary}"


def _chunks(records: Iterator[McapRecord], whole: _Whole, warn: Callable[[str], None], name: str) -> Iterator[Chunk]:
    from mcap.exceptions import EndOfFile, McapError
    from mcap.records import Channel, Message, Metadata
    from zstandard import ZstdError

    raw: set[int] = set()  # the ids of every /bus/raw channel
    ours = False  # the servoshark metadata record was seen
    count = 0
    try:
        for rec in records:
            if isinstance(rec, Channel) and rec.topic == RAW:
                raw.add(rec.id)
            elif isinstance(rec, Metadata) and rec.name == METADATA:
                ours = True
            elif isinstance(rec, Message) and rec.channel_id in raw:
                chunk = _chunk(rec.data)
                if chunk is None:
                    raise CaptureError(f"{name}: message {rec.sequence} on {RAW} is not a read "
                                       "(t_ns, base64 data, channel, start)")
                count += 1
                yield chunk
    except EndOfFile:
        warn(f"{name}: cut off {whole.cut()}; decoded the {plural(count, 'read')} before it")
        return
    # A bad CRC, a record or a chunk that does not parse or decompress (lz4's errors are RuntimeErrors).
    except (McapError, ValueError, ZstdError, RuntimeError, OverflowError, struct.error) as e:
        raise CaptureError(f"{name}: broken MCAP after {count} reads: {_one_line(e)}") from None
    if not raw and not ours:
        raise CaptureError(f"{name}: no {RAW} channel: not an MCAP that servoshark wrote")


def _chunk(data: bytes) -> Chunk | None:
    """A /bus/raw message as the Chunk it was, or None when it is not one."""
    try:
        m = json.loads(data)
        t_ns, channel, start = m["t_ns"], m["channel"], m["start"]
        raw = base64.b64decode(m["data"], validate=True)
    except (ValueError, KeyError, TypeError):
        return None
    if t_ns is not None and (type(t_ns) is not int or not MIN_NS <= t_ns <= MAX_NS):
        return None
    if type(channel) is not int or channel < 0 or type(start) is not bool:
        return None
    prev, latency, bounds = m.get("prev_ns"), m.get("latency_ns", 0), m.get("bounds")
    if prev is not None and (type(prev) is not int or type(latency) is not int or t_ns is None):
        return None
    if bounds is not None:
        if type(bounds) is not list or len(bounds) != 9 or any(type(b) is not int for b in bounds) or t_ns is None:
            return None
        bounds = tuple(bounds)
    return Chunk(t_ns, raw, channel, start, prev, latency, bounds)


def _one_line(e: Exception) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text if len(text) <= 200 else text[:200] + "..."
