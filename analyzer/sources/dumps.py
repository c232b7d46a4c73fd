"""The layouts of hex text that other tools write, for the hex text reader.

Offset dumps: `od -Ax -tx1` (text2pcap's input), `od -tx1` (octal offsets), `od -Ad`,
`hexdump -C`, `xxd`, `tshark -x`, Wireshark's "Copy Bytes as Hex Dump", a terminal's hex
view (CoolTerm): an offset column, the bytes (one or a few a group), and maybe an ASCII
gutter. The offset is taken as one only when it is the offset of the line's first byte:
the next line's offset is this one's plus its bytes (in hex, octal or decimal), or the
line's gutter shows its bytes. A line of `*` (od, hexdump, xxd -a) stands for lines equal
to the one before, up to the next offset. An offset back at 0 starts another dump
(tshark -x prints one per packet). Dumps of 16-bit words (`od` with no -t, `od -x`,
`hexdump` without -C) are refused: the byte order in them is the dumping machine's.

Terminal logs: a time of day, maybe after a date, maybe a direction, then the bytes, as
Docklight writes them (`12/22/2026 10:15:01.123 [TX] - 12 4C 01 ...`) and HTerm and
CoolTerm with their time stamps on (`[10:15:01.123] 12 4C ...`, `10:15:01.123 RX: ...`).
"""
from __future__ import annotations

import datetime
import re
from collections.abc import Callable, Iterator

from analyzer.sources.common import checked_ns, quoted, seconds_to_ns

# An offset: 4 to 16 digits (Wireshark writes 4, od 6 or 7, hexdump and xxd 8), xxd's colon after it.
_OFFSET = re.compile(r"\s*([0-9a-f]{4,16}):?(?:\s+|$)", re.IGNORECASE)
_TOKEN = re.compile(r"\S+")
_GROUP = re.compile(r"(?:[0-9a-f]{2})+", re.IGNORECASE)
_BASES = {16: re.compile(r"[0-9a-f]+", re.I), 8: re.compile(r"[0-7]+"), 10: re.compile(r"[0-9]+")}
MAX_REPEAT = 1 << 30  # bytes one `*` line may stand for: a 20-byte file must not become an endless stream
REPEAT_BLOCK = 64 * 1024
WORDS = ("a dump of 16-bit words (od without -t x1, od -x, or hexdump without -C), whose byte order is "
         "the dumping machine's: dump bytes with od -Ax -tx1, hexdump -C or xxd")
_OCTAL_WORD = re.compile(r"[0-7]{6}")  # od's default: a 16-bit word in octal

# Direction of a terminal's log: what it sent is the master's line, what it received the servos'
# (DESIGN "Data model": 1 and 2 are the two lines of a tap).
CHANNELS = {"tx": 1, "rx": 2}
_LOG = re.compile(r"""\s*\[?
    (?:(?P<date>\d{1,4}[./-]\d{1,2}[./-]\d{1,4})[ T])?
    (?P<h>\d{1,2}):(?P<m>\d{2}):(?P<s>\d{2}(?:[.,]\d+)?)\]?
    \s*(?:[\[<(]?(?P<dir>TX|RX)[\]>)]?)?\s*[-:>]?(?:\s+|$)""", re.IGNORECASE | re.VERBOSE)
DAY_NS = 86_400 * 10**9


class Refused(Exception):
    """A layout that is recognised and not read; str(e) says which and what to do instead."""


def offset_of(line: str) -> tuple[str, str] | None:
    """(offset, the rest) of a line that starts with what could be an offset."""
    m = _OFFSET.match(line)
    return None if m is None else (m[1], line[m.end():])


def dump_bytes(body: str) -> tuple[bytes, bool, bool]:
    """(bytes, shown, words) of a dump line after its offset: whether an ASCII gutter that shows the bytes
    was dropped, and whether groups of more than a byte came without one. ValueError names a bad token.

    Groups of several bytes are read in the order written only when a gutter confirms it (xxd's).
    """
    tokens = [(m.start(), m[0]) for m in _TOKEN.finditer(body)]
    hex_part = next((i for i, (_, t) in enumerate(tokens) if not _GROUP.fullmatch(t)), len(tokens))
    for start in range(min(hex_part, len(tokens) - 1), 0, -1):  # the gutter is tokens[start:], the shortest first
        data = _groups(t for _, t in tokens[:start])
        if data is not None and _shows(body[tokens[start][0]:].rstrip(), data):
            return data, True, False
    data = _groups(t for _, t in tokens)
    if data is None:
        bad = next(t for _, t in tokens if not _GROUP.fullmatch(t))
        raise ValueError(f"not a hex byte: {quoted(bad)}")
    return data, False, any(len(t) > 2 for _, t in tokens)


def _groups(tokens: Iterator[str]) -> bytes | None:
    data = bytearray()
    for t in tokens:
        if not _GROUP.fullmatch(t):
            return None
        data += bytes.fromhex(t)
    return bytes(data)


def _shows(gutter: str, data: bytes) -> bool:
    """Is `gutter` the ASCII column of `data` (a dot for each byte that does not print; in bars for
    hexdump -C, in `>...<` for od -z)?"""
    if len(gutter) >= 2 and gutter[0] + gutter[-1] in ("||", "><"):
        gutter = gutter[1:-1]
    return bool(data) and "".join(chr(b) if 0x20 <= b < 0x7F else "." for b in data).strip(" ") == gutter.strip(" ")


def bases(offset: str) -> tuple[int, ...]:
    """The bases `offset` can be written in, the likeliest first: od's 7 digits are octal by default."""
    order = (8, 10, 16) if len(offset) == 7 else (16, 8, 10)
    return tuple(b for b in order if _BASES[b].fullmatch(offset))


def starts_dump(line: str, following: Callable[[], str | None]) -> str | None:
    """The offset of `line` when it is the first line of a dump, else None. `following()` is the next line,
    asked for only when the line's own gutter does not tell."""
    split = offset_of(line)
    if split is None:
        return None
    offset, body = split
    words = body.split()
    if words and all(_OCTAL_WORD.fullmatch(w) for w in words) and _next_follows(offset, 2 * len(words), following):
        raise Refused(WORDS)
    try:
        data, shown, _ = dump_bytes(body)
    except ValueError:
        return None
    if not data or shown:
        return offset if data else None
    if _next_follows(offset, len(data), following):
        return offset
    # One line at offset 0 and single bytes after it, a mix no hex line is written in: a dump of
    # a short packet with no gutter (Wireshark's "Copy Bytes as Hex Dump").
    return offset if int(offset, 16) == 0 and all(len(w) == 2 for w in words) else None


def _next_follows(offset: str, count: int, following: Callable[[], str | None]) -> bool:
    then = following()
    if then is not None and then.strip() == "*":
        return True  # lines like this one, up to the offset after it
    after = offset_of(then) if then is not None else None
    return after is not None and follows(offset, count, after[0])


def follows(offset: str, count: int, then: str) -> bool:
    """Is `then` the offset `count` bytes after `offset`, in a base both can be written in?"""
    return any(int(then, b) == int(offset, b) + count for b in bases(offset) if b in bases(then))


class Dump:
    """The state of an offset dump being read: its offsets checked, its `*` lines expanded."""

    def __init__(self, offset: str) -> None:
        self.bases = bases(offset)
        self.offset = offset  # of the line before, as written
        self.count = 0  # the bytes of the line before
        self.last = b""
        self.repeat = False  # a `*` line came after it

    def take(self, line: str) -> Iterator[bytes]:
        """The bytes of one line of the dump (an offset alone ends it). ValueError: a bad line."""
        if line.strip() == "*":
            self.repeat = bool(self.last)
            return
        split = offset_of(line)
        if split is None and line[:1].isspace() and self.last:
            return  # od -c or -a: the bytes again as characters, on a line of their own below them
        if split is None:
            raise ValueError(f"not a line of the dump: {quoted(line.strip())}")
        offset, body = split
        data, _, words = dump_bytes(body)
        if words:
            raise Refused(WORDS)
        try:
            yield from self._gap(offset)
        finally:  # a line out of place is skipped alone: the lines after it follow it
            self.offset, self.count, self.last = offset, len(data), data
        if data:
            yield data

    def _gap(self, offset: str) -> Iterator[bytes]:
        """The lines a `*` stood for, before the line at `offset`; ValueError for an offset that does not follow."""
        known = [b for b in self.bases if _BASES[b].fullmatch(offset)]
        if not known:
            raise ValueError(f"not an offset: {quoted(offset)}")
        after = {b: int(offset, b) - int(self.offset, b) - self.count for b in known}
        repeat, self.repeat = self.repeat, False
        if int(offset, known[0]) == 0:  # another dump (tshark -x: the next packet)
            return
        fit = [b for b in known if after[b] == 0 or repeat and after[b] > 0 and after[b] % len(self.last) == 0]
        if not fit:
            raise ValueError(f"offset {offset} does not follow {self.offset} and its {self.count} bytes: "
                             f"a line is missing or out of place")
        self.bases = tuple(fit)
        left = after[fit[0]]
        if left > MAX_REPEAT:
            raise ValueError(f"a '*' line for {left} bytes, more than {MAX_REPEAT} are not read")
        per = max(1, REPEAT_BLOCK // len(self.last)) if left else 0
        while left:
            n = min(per, left // len(self.last))
            yield self.last * n
            left -= n * len(self.last)


class Clock:
    """Times of day of a terminal's log, in ns: since 1970 (local time) after a date, else since midnight,
    a day added each time the clock goes back past midnight."""

    def __init__(self) -> None:
        self.days = 0
        self.last: int | None = None

    def log_line(self, line: str) -> tuple[int, int, str] | None:
        """(t_ns, channel, the rest) of a terminal log line, or None when `line` does not start with a time."""
        m = _LOG.match(line)
        if m is None:
            return None
        try:
            t_ns = seconds_to_ns(m["s"].replace(",", ".")) + (int(m["h"]) * 60 + int(m["m"])) * 60 * 10**9
            if int(m["h"]) > 23 or int(m["m"]) > 59:
                raise ValueError("not a time of day")
            if m["date"]:
                t_ns = checked_ns(t_ns + _midnight_ns(m["date"]))
            else:
                if self.last is not None and t_ns + self.days * DAY_NS < self.last - DAY_NS // 2:
                    self.days += 1
                t_ns += self.days * DAY_NS
                self.last = t_ns
        except ValueError as e:
            raise ValueError(f"bad time {quoted(m[0].strip())}: {e}") from None
        return t_ns, CHANNELS.get((m["dir"] or "").lower(), 0), line[m.end():]


def _midnight_ns(date: str) -> int:
    """The start of a day written M/D/Y (Docklight's, as Windows in English), D.M.Y or Y-M-D, local time."""
    parts = [int(p) for p in re.split(r"[./-]", date)]
    if "-" in date:
        y, m, d = parts
    elif "." in date:
        d, m, y = parts
    else:
        m, d, y = parts
    y += 2000 if y < 100 else 0  # 12/22/26
    try:
        return int(datetime.datetime(y, m, d).timestamp()) * 10**9
    except (ValueError, OverflowError, OSError) as e:
        raise ValueError(f"not a date: {e}") from None
