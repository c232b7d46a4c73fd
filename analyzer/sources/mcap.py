"""MCAP that servoshark wrote (`export --mcap`, `record --mcap`): its `/bus/raw` channel read back.

`/bus/raw` holds the chunks exactly as the original source delivered them (time,
bytes, channel, start flag), so decoding it gives the records the original gave.
Read in file order with the streaming reader and CRCs checked, so standard
input and a file cut off by a killed writer read up to the cut (with a
warning). The capture's timing quality is in the metadata record at the
file's start.
"""
from __future__ import annotations

import base64
import io
import json
from collections.abc import Callable, Iterator
from typing import BinaryIO

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader
from zstandard import ZstdError

from analyzer.model import ESTIMATED, EXACT, NONE, Chunk
from analyzer.sources import CaptureError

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
    """The servoshark metadata record: written before any message, so it is in the head."""
    try:
        for rec in StreamReader(io.BytesIO(head)).records:
            if isinstance(rec, Metadata) and rec.name == METADATA:
                return rec.metadata
    except (EndOfFile, McapError, ValueError):
        pass
    return {}


def read(stream: BinaryIO, warn: Callable[[str], None], name: str = "-") -> Iterator[Chunk]:
    return _chunks(StreamReader(_Whole(stream), validate_crcs=True).records, warn, name)


class _Whole:
    """A stream whose short read is the end of the file: a record cut there is cut, not corrupt."""

    def __init__(self, stream: BinaryIO):
        self._stream = stream

    def read(self, n: int) -> bytes:
        data = self._stream.read(n)
        if 0 < len(data) < n:
            raise EndOfFile()
        return data


def _chunks(records: Iterator, warn: Callable[[str], None], name: str) -> Iterator[Chunk]:
    raw: int | None = None
    count = 0
    try:
        for rec in records:
            if isinstance(rec, Channel) and rec.topic == RAW:
                raw = rec.id
            elif isinstance(rec, Message) and rec.channel_id == raw:
                try:
                    m = json.loads(rec.data)
                    chunk = Chunk(m["t_ns"], base64.b64decode(m["data"], validate=True), m["channel"], m["start"])
                except (ValueError, KeyError, TypeError) as e:
                    raise CaptureError(f"{name}: message {rec.sequence} on {RAW} is not a chunk ({e})") from None
                count += 1
                yield chunk
    except EndOfFile:
        warn(f"{name}: cut off in the middle of a record; decoded the {count} reads before it")
        return
    except (McapError, ValueError, ZstdError) as e:  # a bad CRC, a broken record
        raise CaptureError(f"{name}: {e}") from None
    if raw is None:
        raise CaptureError(f"{name}: no {RAW} channel: not an MCAP that servoshark wrote")
