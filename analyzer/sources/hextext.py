"""Hex text: the protocol document's `0x12 0x4c 0x01 ...` form, or plain `12 4c 01 ...`;
and the dumps and terminal logs of other tools (sources.dumps).

One line is one chunk (the splitter cuts frames). A line may start with a
timestamp in seconds (`0.001250`, `12.5:`, `3s`): the time of the line's first
byte, as a log line reads ("at 5 ms this frame went out"); `#` starts a comment.
UTF-8 or UTF-16 (told by its BOM, or by the NULs beside ASCII); lines end in LF, CR LF or CR.
"""
from __future__ import annotations

import codecs
import re
from collections.abc import Callable, Iterator
from typing import BinaryIO

from analyzer.model import ESTIMATED, NONE, Chunk
from analyzer.output.summary import plural
from analyzer.sources.common import CaptureError, quoted, seconds_to_ns
from analyzer.sources.dumps import Clock, Dump, Refused, starts_dump

NAME = "hex"
DESCRIPTION = ("hex text, '0x12 0x4c ...' or '12 4c ...' a line, optional leading timestamp in seconds; "
               "od, hexdump -C, xxd and tshark -x dumps; terminal logs (Docklight, HTerm, CoolTerm)")
SUFFIXES = (".txt", ".hex")
TIMING = ESTIMATED  # at best: timing(head) tells for one file

MAX_LINE = 1024 * 1024
MAX_BAD_LINES = 10  # warned one by one; the rest are counted
BLOCK = 64 * 1024
_UTF16_BOMS = (codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)
# Control bytes that no text holds (tab, line feed, vertical tab, form feed, return are text).
# A binary capture is full of them: its headers 12 4c and 05 1c start with two.
_BINARY = re.compile(rb"[\x00-\x08\x0e-\x1f\x7f]")
# Not str.splitlines(): 0x1c, a header byte, is a line break to it.
_EOL = re.compile(r"\r\n|\r|\n")
# One byte as 0xNN, or a run of bare hex pairs.
_HEX = re.compile(r"0x([0-9a-f]{1,2})|((?:[0-9a-f]{2})+)", re.IGNORECASE)


def sniff(head: bytes) -> bool:
    try:
        return _first(head) is not None
    except Refused:
        return True  # recognised: the reader says why it is not read


def timing(head: bytes) -> str:
    """ESTIMATED when the first data line has a time, else NONE."""
    try:
        first = _first(head)
    except Refused:
        return NONE
    return ESTIMATED if first is not None and first.t_ns is not None else NONE


def read(stream: BinaryIO, warn: Callable[[str], None], name: str = "-") -> Iterator[Chunk]:
    """A bad line is warned about and skipped, so the lines around it still decode. Bad lines and
    not one byte: the file is not hex text at all, an error that names its first bad line."""
    bad = 0
    held: list[str] | None = []  # the bad lines' warnings until a byte is read
    first_bad = ""
    lines = _Lines(_text_lines(stream, name))
    reader = _Reader()
    for lineno, text in lines:
        if "\x00" in text:  # binary: every line of it would be garbage, say so once
            warn(f"{name}:{lineno}: not text (binary); the rest of the file is skipped")
            break
        try:
            for chunk in reader.line(text, lines.peek):
                if held is not None:
                    for message in held:
                        warn(message)
                    held = None
                yield chunk
        except Refused as e:
            raise CaptureError(f"{name}:{lineno}: {e}") from None
        except ValueError as e:
            bad += 1
            first_bad = first_bad or f"line {lineno}: {e}"
            if bad > MAX_BAD_LINES:
                continue
            if held is None:
                warn(f"{name}:{lineno}: {e}; line skipped")
            else:
                held.append(f"{name}:{lineno}: {e}; line skipped")
    if held:
        raise CaptureError(f"{name}: no bytes read, {plural(bad, 'bad line')} and no good one; {first_bad}")
    if bad > MAX_BAD_LINES:
        warn(f"{name}: ... and {plural(bad - MAX_BAD_LINES, 'more bad line')}")


class _Reader:
    """The lines of one file: plain hex lines, terminal log lines, or, once one starts, an offset dump."""

    def __init__(self) -> None:
        self.dump: Dump | None = None
        self.clock = Clock()

    def line(self, text: str, following: Callable[[], str | None]) -> Iterator[Chunk]:
        """The chunks of one line. ValueError: a bad line; Refused: a layout not read."""
        if self.dump is None and (offset := starts_dump(text, following)) is not None:
            self.dump = Dump(offset)
        if self.dump is not None:
            if text.strip() and not text.lstrip().startswith("#"):  # tshark -x: a blank line between packets
                for data in self.dump.take(text):
                    yield Chunk(None, data)
            return
        if text.strip() == "*":
            raise ValueError("a '*' line (lines like the one before) with no offsets to say how many: "
                             "dump with od -v, or with offsets")
        log = self.clock.log_line(text)
        if log is None:
            (t_ns, data), channel = _parse(text), 0
        else:
            t_ns, channel, rest = log
            try:
                data = _hex(_tokens(rest))
            except ValueError as e:
                raise ValueError(f"a terminal log line whose data is not hex ({e}): log it in hex") from None
        if data:
            yield Chunk(t_ns, data, channel, t_ns is not None)


class _Lines:
    """(number, text) of each line, with a look at the next one's text."""

    def __init__(self, lines: Iterator[tuple[int, str]]) -> None:
        self._lines = lines
        self._next: tuple[int, str] | None = None

    def __iter__(self) -> Iterator[tuple[int, str]]:
        return self

    def __next__(self) -> tuple[int, str]:
        if self._next is not None:
            line, self._next = self._next, None
            return line
        return next(self._lines)

    def peek(self) -> str | None:
        if self._next is None:
            self._next = next(self._lines, None)
        return None if self._next is None else self._next[1]


def _text_lines(stream: BinaryIO, name: str) -> Iterator[tuple[int, str]]:
    """The lines of the stream as they arrive (a live pipe is not held back), decoded as its start says."""
    read1 = getattr(stream, "read1", stream.read)
    block = read1(BLOCK)
    decoder = codecs.getincrementaldecoder(_encoding(block))("replace")
    rest, lineno = "", 0
    while True:
        text = rest + decoder.decode(block, final=not block)
        held = "\r" if block and text.endswith("\r") else ""  # the \n after it may come in the next block
        lines = _EOL.split(text[: len(text) - len(held)])
        rest = lines.pop() + held
        for line in lines:
            lineno += 1
            yield lineno, line
        if len(rest) > MAX_LINE:
            raise CaptureError(f"{name}:{lineno + 1}: line longer than {MAX_LINE} characters")
        if not block:
            break
        block = read1(BLOCK)
    if rest:
        yield lineno + 1, rest


def _encoding(head: bytes) -> str:
    if head.startswith(codecs.BOM_UTF8):
        return "utf-8-sig"
    if head.startswith(_UTF16_BOMS):
        return "utf-16"
    # ASCII in UTF-16 with no BOM: a NUL beside every character.
    odd, even = head[1::2], head[::2]
    if odd and not any(odd) and all(even):
        return "utf-16-le"
    if odd and not any(even) and all(odd):
        return "utf-16-be"
    return "utf-8"


def _first(head: bytes) -> Chunk | None:
    """The first chunk of the head, read as the reader reads it; None when its first data line is bad."""
    text = head.decode(_encoding(head), "replace")
    lines = _Lines(enumerate(_EOL.split(text), 1))
    reader = _Reader()
    for _, line in lines:
        try:
            for chunk in reader.line(line, lines.peek):
                return chunk
        except ValueError:
            return None
        if _tokens(line) and reader.dump is None:
            return None  # a data line with no bytes in it
    return None


def looks_text(head: bytes) -> bool:
    """Text, or text in UTF-16: not a binary capture."""
    return _BINARY.search(head) is None or _encoding(head).startswith("utf-16")


def _tokens(line: str) -> list[str]:
    return line.split("#", 1)[0].replace(",", " ").split()


def _parse(line: str) -> tuple[int | None, bytes]:
    """(t_ns or None, bytes) of one line; ValueError names the bad token."""
    tokens = _tokens(line)
    t_ns = None
    if tokens and ("." in tokens[0] or tokens[0].endswith((":", "s"))):
        stamp = tokens.pop(0)
        try:
            t_ns = seconds_to_ns(stamp.rstrip(":").removesuffix("s"))
        except ValueError as e:
            raise ValueError(f"bad timestamp {quoted(stamp)}: {e}") from None
    return t_ns, _hex(tokens)


def _hex(tokens: list[str]) -> bytes:
    data = bytearray()
    for token in tokens:
        match = _HEX.fullmatch(token)
        if match is None:
            raise ValueError(f"not a hex byte: {quoted(token)}")
        data += bytes.fromhex(match[1].zfill(2) if match[1] else match[2])
    return bytes(data)
