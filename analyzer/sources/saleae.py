"""Saleae Logic async serial CSV exports: one row a byte, timed by the analyzer's sample clock.

Logic 2:

    name,type,start_time,duration,data
    "Async Serial",data,0.000123,8.68e-05,0x12
    "Async Serial","data",2024-07-06T21:54:02.105977600+00:00,0.0009895,0x53

Logic 1.x, the analyzer's own export and the export of every analyzer's results
(no byte durations, so no line rate):

    Time [s],Value,Parity Error,Framing Error
    0.000123,0x12,,
    Time [s],Analyzer Name,Decoded Protocol Result
    0.000123,Async Serial,0x12

Columns are found by name. start_time is in seconds (from the capture's start or
its trigger, so it may be negative), or, with Logic 2's absolute-time export
option, an ISO 8601 time with a UTC offset; one file holds one of the two. With
one analyzer every byte is on channel 0; with several (a two-port tap),
analyzers are channels 1, 2, ... in order of first appearance. A byte the
analyzer flagged (a framing or parity error) is kept as it was read, and counted
in one warning. The line rate is measured from the bytes' durations.

Logic 2 ends every row with a line end, so a last row without one is where the file
was cut off (a copy or a disk that stopped short): when it does not read, the rows
before it are decoded, with a warning, not an error; when it does, its last field may
still be cut short (0x1 for 0x12), which a warning says.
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
from analyzer.sources.common import CaptureError, checked_ns, quoted, seconds_to_ns
from dissectors.units import BAUD_CODES

NAME = "saleae"
DESCRIPTION = "Saleae Logic 2 or 1.x async serial CSV export (name,type,start_time,duration,data; Time [s],Value)"
SUFFIXES = (".csv",)
TIMING = EXACT

_REQUIRED = ("name", "type", "start_time", "data")
# Logic 1.x's columns, by Logic 2's names: a header with a time and a byte column of these is an export.
_LOGIC1 = {"time [s]": "start_time", "time[s]": "start_time", "value": "data", "decoded protocol result": "data",
           "analyzer name": "name"}
_ERRORS = ("error", "parity error", "framing error")  # columns a flagged byte has filled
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
                           + ", ".join(_REQUIRED) + " (Logic 2), or Time [s] and Value (Logic 1.x)")
    several = None if "name" in columns else False  # unknown on a stream that cannot be scanned ahead
    if several is None and stream.seekable():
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
    if all(c in columns for c in _REQUIRED):
        return columns
    if "start_time" in columns:
        return None  # a Logic 2 header short of a column
    logic1: dict[str, int] = {}
    for cell, i in columns.items():
        logic1.setdefault(_LOGIC1.get(cell, cell), i)
    return logic1 if "start_time" in logic1 and "data" in logic1 else None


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


class _Lines:
    """The text's lines as csv reads them, the last one kept: one with no line end is the file's end."""

    def __init__(self, text: io.TextIOWrapper) -> None:
        self._text = text
        self.last = "\n"

    def __iter__(self) -> Iterator[str]:
        for line in self._text:
            self.last = line
            yield line

    def cut(self) -> bool:
        return not self.last.endswith(("\n", "\r"))


def _chunks(stream: BinaryIO, columns: dict[str, int], several: bool | None,
            warn: Callable[[str], None], name: str) -> Iterator[Chunk]:
    text = io.TextIOWrapper(stream, encoding="utf-8", errors="replace", newline="")
    lines = _Lines(text)
    try:
        yield from _rows(lines, columns, several, warn, name)
    except _RowError as e:
        if not lines.cut():
            raise CaptureError(str(e)) from None
        warn(f"{e}; it is the last row, with no line end: the file was cut off in it, "
             f"and the rows before it are decoded")
    else:
        if lines.cut() and lines.last.strip():
            field = lines.last.rsplit(",", 1)[-1]
            warn(f"{name}: the last row has no line end: if the file was cut off there, "
                 f"its last field ({quoted(field)}) may be cut short")
    finally:
        text.detach()


class _RowError(Exception):
    """A row that cannot be read; str() is the message, with the file name and line."""


def _rows(lines: _Lines, columns: dict[str, int], several: bool | None,
          warn: Callable[[str], None], name: str) -> Iterator[Chunk]:
    rows = csv.reader(lines)
    width = max(columns.values()) + 1
    channels: dict[str, int] = {}
    lineno = 1
    flagged = 0
    form = None  # _IN_SECONDS or _IN_ISO, from the first row
    while True:
        try:
            row = next(rows, None)
        except csv.Error as e:
            raise _RowError(f"{name}:{lineno + 1}: {e}") from None
        if row is None:
            if flagged:
                warn(f"{name}: {flagged} bytes were flagged with a framing or parity error; "
                     f"they are kept as read")
            return
        lineno = 1 + rows.line_num
        if not row:
            continue
        if len(row) < width:
            raise _RowError(f"{name}:{lineno}: {len(row)} columns, the header has {width}")
        analyzer = row[columns["name"]] if "name" in columns else ""
        if analyzer not in channels:
            if several is None and len(channels) == 1:
                warn(f"{name}:{lineno}: a second analyzer {quoted(analyzer)} in a stream that cannot be "
                     f"scanned ahead: it is channel 2, the first stays channel 0")
            channels[analyzer] = len(channels) + 1 if several or channels else 0
        data = row[columns["data"]]
        if data == "":
            continue  # a row with no byte, e.g. a framing error alone
        try:
            byte = _byte(_result(data))
        except ValueError:
            raise _RowError(f"{name}:{lineno}: data is not a byte: {quoted(data)}") from None
        stamp = row[columns["start_time"]].strip()
        kind = _IN_ISO if _DATE.match(stamp) else _IN_SECONDS
        if form is None:
            form = kind
        elif kind != form:
            raise _RowError(f"{name}:{lineno}: start_time {quoted(stamp)} is {kind}, the rows before it "
                               f"{form}: one file holds one of the two")
        try:
            t_ns = _iso_to_ns(stamp) if kind == _IN_ISO else seconds_to_ns(stamp)
        except ValueError as e:
            raise _RowError(f"{name}:{lineno}: bad start_time {quoted(stamp)}: {e}") from None
        if _flagged(row, columns):
            flagged += 1
        yield Chunk(t_ns, bytes([byte]), channels[analyzer])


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
    kind = row[columns["type"]].strip().lower() if "type" in columns else ""
    if "type" not in columns and "error" in row[columns["data"]].lower():
        kind = "error"  # Logic 1.x says it in the decoded result: 0x12 (framing error)
    errors = [columns[c] for c in _ERRORS if c in columns]
    return "error" in kind or "framing" in kind or "parity" in kind or any(
        i < len(row) and row[i].strip() != "" for i in errors)


def _result(data: str) -> str:
    """The byte of a Logic 1.x decoded result that says more after it (0x12 (framing error)); else `data`."""
    head, _, rest = data.strip().partition(" ")
    return head if head.lower().startswith("0x") and "error" in rest.lower() else data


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
        if len(text) > 1 and text.startswith("\\"):  # an escape such as \n; a lone backslash is itself
            text = codecs.decode(text, "unicode_escape")
        if len(text) != 1:
            raise ValueError(data)
        value = ord(text)
    if not 0 <= value <= 0xFF:
        raise ValueError(data)
    return value
