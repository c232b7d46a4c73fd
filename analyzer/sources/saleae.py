"""Saleae Logic 2 async serial CSV export: one row a byte, timed by the analyzer's sample clock.

    name,type,start_time,duration,data
    "Async Serial",data,0.000123,8.68e-05,0x12
    "Async Serial","data",2024-07-06T21:54:02.105977600+00:00,0.0009895,0x53

Columns are found by name. start_time is in seconds (from the capture's start or
its trigger, so it may be negative), or, with Logic 2's absolute-time export
option, an ISO 8601 time with a UTC offset; one file holds one of the two. With
one analyzer every byte is on channel 0; with several (a two-port tap),
analyzers are channels 1, 2, ... in order of first appearance. A byte the
analyzer flagged (a framing or parity error) is kept as it was read, and counted
in one warning. The line rate is measured from the bytes' durations.
"""
from __future__ import annotations

import codecs
import csv
import io
import math
import re
from collections.abc import Callable, Iterator
from datetime import datetime, timedelta
from statistics import median_low
from typing import BinaryIO

from analyzer.model import EXACT, Chunk
from analyzer.sources import CaptureError, checked_ns, quoted, seconds_to_ns
from dissectors.units import BAUD_CODES

NAME = "saleae"
DESCRIPTION = "Saleae Logic 2 async serial CSV export (name,type,start_time,duration,data)"
SUFFIXES = (".csv",)
TIMING = EXACT

_REQUIRED = ("name", "type", "start_time", "data")
_MAX_HEADER = 64 * 1024  # a longer first line is no header: do not read a binary file whole
_IN_SECONDS, _IN_ISO = "in seconds", "an ISO 8601 time"  # the two forms of start_time
# 2024-07-06T21:54:02.105977600+00:00: the fraction is read digit by digit, since datetime keeps only us.
_ISO = re.compile(r"(\d{4})-(\d\d)-(\d\d)[T ](\d\d):(\d\d):(\d\d)(?:\.(\d+))?(?:(Z)|([+-])(\d\d):?(\d\d)?)",
                  re.ASCII | re.IGNORECASE)
_DATE = re.compile(r"\d+-", re.ASCII)  # how an ISO time starts; seconds never do
_EPOCH = datetime(1970, 1, 1)
# Logic 2 spans an async-serial byte from its start bit's edge to the middle of its stop bit:
# 9.5 bit times at 8N1. A rate within 12 % of a standard one is taken to be it (8.5 to 10.6
# bits: parity or a second stop bit); standard rates are at least 1.5 apart.
_BITS_SPANNED_X2 = 19
_STANDARD_RATES = sorted(BAUD_CODES.values())
_CLOSE = 1.12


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


def baud(head: bytes) -> int | None:
    """The line rate the byte durations of the rows in `head` show, or None when they show none."""
    lines = head.split(b"\n")
    columns = _columns(lines[0])
    if columns is None or "duration" not in columns:
        return None
    width = max(columns.values()) + 1
    durations = []
    try:  # the last line may be cut short: one odd duration does not move the median
        for row in csv.reader(line.decode("utf-8", "replace") for line in lines[1:]):
            if len(row) >= width and row[columns["data"]] != "" and not _flagged(row, columns):
                try:
                    ns = seconds_to_ns(row[columns["duration"]].strip())
                except ValueError:
                    continue
                if ns > 0:
                    durations.append(ns)
    except csv.Error:
        pass  # the rows before it are enough; the reader reports it
    if not durations:
        return None
    measured = _BITS_SPANNED_X2 * 10**9 / (2 * median_low(durations))
    nearest = min(_STANDARD_RATES, key=lambda rate: abs(math.log(rate / measured)))
    if abs(math.log(nearest / measured)) <= math.log(_CLOSE):
        return nearest
    return round(measured) or None


def _columns(header: bytes) -> dict[str, int] | None:
    """Column indexes by name, or None when the row is not an export's header."""
    text = header.decode("utf-8", "replace").removeprefix("\ufeff")
    try:
        row = next(csv.reader([text]), [])
    except csv.Error:
        return None
    columns: dict[str, int] = {}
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
    form = None  # _IN_SECONDS or _IN_ISO, from the first row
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
                    warn(f"{name}:{lineno}: a second analyzer {quoted(analyzer)} in a stream that cannot be "
                         f"scanned ahead: it is channel 2, the first stays channel 0")
                channels[analyzer] = len(channels) + 1 if several or channels else 0
            data = row[columns["data"]]
            if data == "":
                continue  # a row with no byte, e.g. a framing error alone
            try:
                byte = _byte(data)
            except ValueError:
                raise CaptureError(f"{name}:{lineno}: data is not a byte: {quoted(data)}") from None
            stamp = row[columns["start_time"]].strip()
            kind = _IN_ISO if _DATE.match(stamp) else _IN_SECONDS
            if form is None:
                form = kind
            elif kind != form:
                raise CaptureError(f"{name}:{lineno}: start_time {quoted(stamp)} is {kind}, the rows before it "
                                   f"{form}: one file holds one of the two")
            try:
                t_ns = _iso_to_ns(stamp) if kind == _IN_ISO else seconds_to_ns(stamp)
            except ValueError as e:
                raise CaptureError(f"{name}:{lineno}: bad start_time {quoted(stamp)}: {e}") from None
            if _flagged(row, columns):
                flagged += 1
            yield Chunk(t_ns, bytes([byte]), channels[analyzer])
    finally:
        text.detach()


def _iso_to_ns(text: str) -> int:
    """An ISO 8601 time with a UTC offset (or Z) to ns since 1970, exactly; ValueError says why not."""
    match = _ISO.fullmatch(text)
    if match is None:
        raise ValueError("not an ISO 8601 time with a UTC offset")
    year, month, day, hour, minute, second, fraction, zulu, sign, off_h, off_m = match.groups()
    # ValueError names what is wrong, e.g. "month must be in 1..12"
    moment = datetime(int(year), int(month), int(day), int(hour), int(minute), int(second))
    offset = 0
    if not zulu:
        if int(off_h) > 23 or int(off_m or 0) > 59:
            raise ValueError("a UTC offset is at most 23:59")
        offset = (int(off_h) * 3600 + int(off_m or 0) * 60) * (-1 if sign == "-" else 1)
    seconds = (moment - _EPOCH) // timedelta(seconds=1) - offset
    return checked_ns(seconds * 10**9 + seconds_to_ns("0." + (fraction or "0")))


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
