"""Saleae Logic 2 async serial CSV export: one row a byte, timed by the analyzer's sample clock.

    name,type,start_time,duration,data
    "Async Serial",data,0.000123,8.68e-05,0x12

Columns are found by name. With one analyzer every byte is on channel 0; with
several (a two-port tap), analyzers are channels 1, 2, ... in order of first
appearance. A byte the analyzer flagged (a framing or parity error) is kept as
it was read, and counted in one warning.
"""
from __future__ import annotations

import codecs
import csv
import io
from collections.abc import Callable, Iterator
from typing import BinaryIO

from analyzer.model import EXACT, Chunk
from analyzer.sources import CaptureError, seconds_to_ns

NAME = "saleae"
DESCRIPTION = "Saleae Logic 2 async serial CSV export (name,type,start_time,duration,data)"
SUFFIXES = (".csv",)
TIMING = EXACT

_REQUIRED = ("name", "type", "start_time", "data")
_MAX_HEADER = 64 * 1024  # a longer first line is no header: do not read a binary file whole


def sniff(head: bytes) -> bool:
    first = head.split(b"\n", 1)[0]
    return _columns(first) is not None


def read(stream: BinaryIO, warn: Callable[[str], None], name: str = "-") -> Iterator[Chunk]:
    columns = _columns(stream.readline(_MAX_HEADER))
    if columns is None:
        raise CaptureError(f"{name}: not a Saleae CSV export: the first row needs the columns "
                           + ", ".join(_REQUIRED))
    several = None  # unknown on a stream that cannot be scanned ahead
    if stream.seekable():
        start = stream.tell()
        several = _several_names(stream, columns["name"])
        stream.seek(start)
    return _chunks(stream, columns, several, warn, name)


def _columns(header: bytes) -> dict[str, int] | None:
    """Column indexes by name, or None when the row is not an export's header."""
    text = header.decode("utf-8", "replace").removeprefix("\ufeff")
    try:
        row = next(csv.reader([text]), [])
    except csv.Error:
        return None
    columns = {}
    for i, cell in enumerate(row):
        columns.setdefault(cell.strip().lower(), i)
    return columns if all(c in columns for c in _REQUIRED) else None


def _several_names(stream: BinaryIO, column: int) -> bool:
    text = io.TextIOWrapper(stream, encoding="utf-8", errors="replace", newline="")
    try:
        first = None
        for row in csv.reader(text):
            if len(row) > column:
                if first is None:
                    first = row[column]
                elif row[column] != first:
                    return True
        return False
    except csv.Error:
        return False  # the main pass reports it with its line number
    finally:
        text.detach()  # hand the stream back open


def _chunks(stream: BinaryIO, columns: dict[str, int], several: bool | None,
            warn: Callable[[str], None], name: str) -> Iterator[Chunk]:
    text = io.TextIOWrapper(stream, encoding="utf-8", errors="replace", newline="")
    rows = csv.reader(text)
    width = max(columns.values()) + 1
    channels: dict[str, int] = {}
    lineno = 1
    flagged = 0
    try:
        while True:
            try:
                row = next(rows, None)
            except csv.Error as e:
                raise CaptureError(f"{name}:{lineno + 1}: {e}") from None
            if row is None:
                if flagged:
                    warn(f"{name}: {flagged} bytes were flagged with a framing or parity error; "
                         f"they are kept as read")
                return
            lineno = 1 + rows.line_num
            if not row:
                continue
            if len(row) < width:
                raise CaptureError(f"{name}:{lineno}: {len(row)} columns, the header has {width}")
            analyzer = row[columns["name"]]
            if analyzer not in channels:
                if several is None and len(channels) == 1:
                    warn(f"{name}:{lineno}: a second analyzer {analyzer!r} in a stream that cannot be "
                         f"scanned ahead: it is channel 2, the first stays channel 0")
                channels[analyzer] = len(channels) + 1 if several or channels else 0
            data = row[columns["data"]]
            if data == "":
                continue  # a row with no byte, e.g. a framing error alone
            try:
                byte = _byte(data)
            except ValueError:
                raise CaptureError(f"{name}:{lineno}: data is not a byte: {data!r}") from None
            stamp = row[columns["start_time"]]
            try:
                t_ns = seconds_to_ns(stamp.strip())
            except ValueError:
                raise CaptureError(f"{name}:{lineno}: start_time is not in seconds: {stamp!r}") from None
            if _flagged(row, columns):
                flagged += 1
            yield Chunk(t_ns, bytes([byte]), channels[analyzer])
    finally:
        text.detach()


def _flagged(row: list[str], columns: dict[str, int]) -> bool:
    """The analyzer marked this byte bad: its type is not plain data, or its error column is filled."""
    kind = row[columns["type"]].strip().lower()
    error = columns.get("error")
    return "error" in kind or "framing" in kind or "parity" in kind or (
        error is not None and error < len(row) and row[error].strip() != "")


def _byte(data: str) -> int:
    """0x12, 0b00010010, 18, or one character (quoted or not, escapes like \\n allowed)."""
    text = data.strip() or data  # a lone space is the byte 0x20
    low = text.lower()
    if low.startswith("0x"):
        value = int(text[2:], 16)
    elif low.startswith("0b"):
        value = int(text[2:], 2)
    elif text.isascii() and text.isdigit():
        value = int(text)
    else:
        if len(text) >= 3 and text[0] == text[-1] == "'":
            text = text[1:-1]
        if text.startswith("\\"):
            text = codecs.decode(text, "unicode_escape")
        if len(text) != 1:
            raise ValueError(data)
        value = ord(text)
    if not 0 <= value <= 0xFF:
        raise ValueError(data)
    return value
