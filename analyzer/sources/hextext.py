"""Hex text: the protocol document's `0x12 0x4c 0x01 ...` form, or plain `12 4c 01 ...`.

One line is one chunk (the splitter cuts frames). A line may start with a
timestamp in seconds (`0.001250`, `12.5:`, `3s`): the time of the line's first
byte, as a log line reads ("at 5 ms this frame went out"); `#` starts a comment.
"""
from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from typing import BinaryIO

from analyzer.model import ESTIMATED, NONE, Chunk
from analyzer.sources import CaptureError, quoted, seconds_to_ns

NAME = "hex"
DESCRIPTION = "hex text, '0x12 0x4c ...' or '12 4c ...' a line, optional leading timestamp in seconds"
SUFFIXES = (".txt", ".hex")
TIMING = ESTIMATED  # at best: timing(head) tells for one file

MAX_LINE = 1024 * 1024
MAX_BAD_LINES = 10  # warned one by one; the rest are counted
_BOM = "\ufeff"
_UTF16_BOMS = (b"\xff\xfe", b"\xfe\xff")
# Control bytes that no text holds (tab, line feed, vertical tab, form feed, return are text).
# A binary capture is full of them: its headers 12 4c and 05 1c start with two.
_BINARY = re.compile(rb"[\x00-\x08\x0e-\x1f\x7f]")
# One byte as 0xNN, or a run of bare hex pairs.
_HEX = re.compile(r"0x([0-9a-f]{1,2})|((?:[0-9a-f]{2})+)", re.IGNORECASE)


def sniff(head: bytes) -> bool:
    line = _first_data_line(head)
    if line is None:
        return False
    try:
        return bool(_parse(line)[1])
    except ValueError:
        return False


def timing(head: bytes) -> str:
    """ESTIMATED when the first data line has a timestamp, else NONE."""
    line = _first_data_line(head)
    try:
        return ESTIMATED if line is not None and _parse(line)[0] is not None else NONE
    except ValueError:
        return NONE


def read(stream: BinaryIO, warn: Callable[[str], None], name: str = "-") -> Iterator[Chunk]:
    """A bad line is warned about and skipped, so the lines around it still decode."""
    lineno = bad = 0
    while line := stream.readline(MAX_LINE + 1):
        lineno += 1
        if len(line) > MAX_LINE:
            raise CaptureError(f"{name}:{lineno}: line longer than {MAX_LINE} bytes")
        if b"\x00" in line or line.startswith(_UTF16_BOMS):
            # UTF-16 puts a NUL beside every ASCII character; binary has them too.
            # Every line of it would be garbage: say so once.
            warn(f"{name}:{lineno}: not text (binary, or UTF-16); the rest of the file is skipped")
            break
        text = line.decode("utf-8", "replace")
        if lineno == 1:
            text = text.removeprefix(_BOM)
        try:
            t_ns, data = _parse(text)
        except ValueError as e:
            bad += 1
            if bad <= MAX_BAD_LINES:
                warn(f"{name}:{lineno}: {e}; line skipped")
            continue
        if data:
            yield Chunk(t_ns, data, 0, t_ns is not None)
    if bad > MAX_BAD_LINES:
        warn(f"{name}: ... and {bad - MAX_BAD_LINES} more bad lines")


def looks_text(head: bytes) -> bool:
    """Text, or text in UTF-16 (which the reader then names): not a binary capture."""
    return _BINARY.search(head) is None or _utf16(head)


def _utf16(head: bytes) -> bool:
    # A BOM, or a NUL beside every character (ASCII in UTF-16 with no BOM).
    odd, even = head[1::2], head[::2]
    return head.startswith(_UTF16_BOMS) or bool(odd) and (not any(odd) and all(even) or not any(even) and all(odd))


def _first_data_line(head: bytes) -> str | None:
    # split("\n"), not splitlines(): 0x1c, a header byte, is a line break to splitlines.
    for line in head.decode("utf-8", "replace").removeprefix(_BOM).split("\n"):
        if _tokens(line):
            return line
    return None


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
    data = bytearray()
    for token in tokens:
        match = _HEX.fullmatch(token)
        if match is None:
            raise ValueError(f"not a hex byte: {quoted(token)}")
        data += bytes.fromhex(match[1].zfill(2) if match[1] else match[2])
    return t_ns, bytes(data)
