"""Fuzz targets: one function per parser, each taking arbitrary bytes.

A target returns when its parser took the input or refused it with one of its
documented errors (a CaptureError, a FilterError); any other exception, or a
broken invariant (an AssertionError), is a crash. The same functions serve the
long runs (`python -m tests.fuzz.run`) and the replay test (tests/test_fuzz.py).
"""
from __future__ import annotations

import atexit
import io
import json
import random
import shutil
import sys
import tempfile
from collections.abc import Callable
from functools import cache
from pathlib import Path
from types import SimpleNamespace

from analyzer import core as scans
from analyzer.analysis import analyze
from analyzer.filters import FilterError, compile_filter
from analyzer.framing import TAKEN, Splitter
from analyzer.model import COMMAND, RESPONSE, Chunk, Frame, Junk
from analyzer.output.records import body, record
from analyzer.output.summary import hexdump, summary, tree
from analyzer.pipeline import decode
from analyzer.sources import MAX_NS, MIN_NS, CaptureError, open_capture
from dissectors import dissect, field_names
from dissectors.envelope import envelope

ROOT = Path(__file__).resolve().parents[2]
CORPUS = Path(__file__).resolve().parent / "corpus"


def splitter(data: bytes) -> None:
    """The input, cut into chunks at random (seeded by the input), with random times and char time.

    Every input byte comes out in exactly one Frame or Junk, in stream order, numbered
    from 1; and the frames do not depend on how the input was cut.
    """
    rng = random.Random(data)
    char_ns = rng.choice((0, 1, 86_806, 10**9))
    whole = _split([data], char_ns, rng)
    cuts = sorted(rng.sample(range(1, len(data)), min(len(data) - 1, rng.randrange(8)))) if len(data) > 1 else []
    if rng.random() < 0.2:
        cuts = list(range(1, len(data)))  # byte by byte
    pieces = [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True)]
    cut = _split(pieces, char_ns, rng)
    for out in (whole, cut):
        assert b"".join(item.raw for item in out) == data, "bytes lost, doubled or out of order"
        assert [item.n for item in out] == list(range(1, len(out) + 1)), "numbers not 1, 2, ..."
        assert all(item.raw for item in out), "an empty record"
    assert [_shape(item) for item in whole] == [_shape(item) for item in cut], "depends on the chunking"


def _split(pieces: list[bytes], char_ns: int, rng: random.Random) -> list[Frame | Junk]:
    sp = Splitter(char_ns=char_ns)
    out: list[Frame | Junk] = []
    t = rng.choice((None, 0, 1_765_000_000_000_000_000))
    for piece in pieces:
        if t is not None:
            t += rng.choice((0, 1, 100_000, 10**9, -5))  # a clock may step back
        out += sp.feed(piece, t, rng.random() < 0.3)
    return out + sp.flush()


def _shape(item: Frame | Junk) -> tuple:
    if isinstance(item, Junk):
        return "junk", item.raw, item.reason
    return item.kind, item.raw, item.cmd_id, item.length, item.checksum_ok, item.truncated


def dissectors(data: bytes) -> None:
    """A frame around arbitrary content: byte 0 picks the direction and whether it is cut
    short, byte 1 the cmd_id; the rest is the content. Its dissection and every view of it
    must come out, JSON-serialisable."""
    if len(data) < 2:
        return
    kind = COMMAND if data[0] & 1 else RESPONSE
    cmd_id, content = data[1], data[2:]
    raw = envelope(kind, cmd_id, content)
    head = len(raw) - len(content) - 1
    if data[0] & 2:  # cut short
        raw = raw[: 2 + data[0] % (len(raw) - 2)]
        frame = Frame(1, None, None, raw, kind, cmd_id if len(raw) > 2 else None, None, None, truncated=True)
    else:
        frame = Frame(1, 1000, 2000, raw, kind, cmd_id, len(content), True)
    d = dissect(frame)
    assert d.frame is frame
    if not frame.truncated:
        assert len(frame.content) == len(content) and head in (4, 6)
    json.dumps(body(d))
    summary(d)
    tree(d)
    hexdump(d)


def _reader(suffix: str) -> Callable[[bytes], None]:
    def target(data: bytes) -> None:
        path = _scratch() / f"capture{suffix}"
        path.write_bytes(data)
        _drain(str(path))
        with _stdin(data):  # a pipe: no seeking back, no scanning ahead
            _drain("-")

    target.__name__ = target.__qualname__ = f"reader{suffix.replace('.', '_')}"
    target.__doc__ = f"A capture named *{suffix}, opened by open_capture from a file and from a pipe, read to its end."
    return target


def _drain(path: str) -> None:
    warnings: list[str] = []
    try:
        capture = open_capture(path, warn=warnings.append)
        with capture:
            assert capture.baud is None or capture.baud > 0
            for chunk in capture.chunks:
                assert isinstance(chunk, Chunk) and isinstance(chunk.data, bytes), chunk
                assert chunk.t_ns is None or MIN_NS <= chunk.t_ns <= MAX_NS, chunk.t_ns
                assert chunk.channel >= 0
    except CaptureError as e:
        _one_line(str(e))
    for warning in warnings:
        _one_line(warning)


def _one_line(message: str) -> None:
    assert message and "\n" not in message and len(message) < 1000, message[:200]


@cache
def _scratch() -> Path:
    path = Path(tempfile.mkdtemp(prefix="servoshark-fuzz-"))
    atexit.register(shutil.rmtree, path, True)
    return path


class _Pipe:
    """A non-seekable byte stream, as stdin from a pipe is."""

    def __init__(self, data: bytes) -> None:
        self._data = io.BytesIO(data)
        self.read = self._data.read
        self.read1 = self._data.read1
        self.readline = self._data.readline
        self.readinto = self._data.readinto

    def seekable(self) -> bool:
        return False

    def close(self) -> None:
        self._data.close()


class _stdin:
    def __init__(self, data: bytes) -> None:
        self._data = data

    def __enter__(self) -> None:
        self._saved = sys.stdin
        sys.stdin = SimpleNamespace(buffer=_Pipe(self._data))

    def __exit__(self, *exc: object) -> None:
        sys.stdin = self._saved


def filters(data: bytes) -> None:
    """The input as filter text, compiled against the real field names and run on real records."""
    text = data.decode("utf-8", "replace")
    try:
        keep = compile_filter(text, field_names())
    except FilterError as e:
        _one_line(str(e))
        return
    for r in _records():
        keep(r)


@cache
def _records() -> tuple[dict, ...]:
    """A few records of every kind: frames with and without findings, responses, junk, a sync."""
    found: list[dict] = []
    for name in ("noisy.bin", "misbehaving.pcapng", "logic2.csv"):
        with open_capture(str(ROOT / "captures" / name)) as capture:
            found += [record(ev) for ev in analyze(decode(capture.chunks), quality=capture.timing)]
    return tuple(found[:: max(1, len(found) // 40)])


@cache
def taken_table() -> bytes:
    """The lengths the splitter takes at once, as core.frame_ends reads them (framing.TAKEN)."""
    return TAKEN


def core_args(data: bytes) -> tuple[bytes, int, bool, int]:
    """(bytes scanned, pos, big_endian, limit) of a `core` input: byte 0's bit 0 is the byte
    order, byte 1 picks pos, byte 2 is the limit, the rest is scanned (tests/fuzz/core_fuzz.c
    reads its inputs the same way, so the two share a corpus)."""
    if len(data) < 3:
        return data, 0, False, 0
    rest = data[3:]
    return rest, data[1] % (len(rest) + 1), bool(data[0] & 1), data[2]


def core(data: bytes) -> None:
    """The compiled scans (analyzer._core) against their Python twins: the same results from
    frame_ends, epb_scan and checksum; and the results hold what they promise. Without the
    extension built, the twins alone. The compiled side under AddressSanitizer: core_fuzz.c."""
    buf, pos, big, limit = core_args(data)
    taken = taken_table()
    ends = scans.py_frame_ends(buf, pos, taken)
    packets, stop = scans.py_epb_scan(buf, pos, big, limit)
    total = scans.py_checksum(buf)
    if scans.compiled is not None:
        assert scans.compiled.frame_ends(buf, pos, taken) == ends, "frame_ends differs"
        assert scans.compiled.frame_ends(bytearray(buf), pos, taken) == ends, "frame_ends differs on a bytearray"
        assert scans.compiled.epb_scan(buf, pos, big, limit) == (packets, stop), "epb_scan differs"
        assert scans.compiled.checksum(buf) == total, "checksum differs"
    h = pos
    for end in ends:
        assert buf[h : h + 2] in (b"\x12\x4c", b"\x05\x1c") and end == h + 5 + buf[h + 3] <= len(buf)
        assert scans.py_checksum(buf[h : end - 1]) == buf[end - 1]
        h = end
    assert len(packets) <= limit and pos <= stop <= len(buf)
    assert (stop - pos) % 4 == 0 and (not packets or stop - pos >= 32 * len(packets))
    assert total == sum(buf) % 256


TARGETS: dict[str, Callable[[bytes], None]] = {
    "splitter": splitter,
    "dissectors": dissectors,
    "reader_raw": _reader(".bin"),
    "reader_hex": _reader(".txt"),
    "reader_pcapng": _reader(".pcapng"),
    "reader_saleae": _reader(".csv"),
    "reader_mcap": _reader(".mcap"),
    "filters": filters,
    "core": core,
}

# Tokens the mutators splice in: magic bytes, headers, and the words of each grammar.
TOKENS: dict[str, list[bytes]] = {
    "splitter": [b"\x12\x4c", b"\x05\x1c", b"\xff", b"\x00"],
    "dissectors": [b"\x00", b"\xff", b"\x7f", b"\x80", b"\xff\xff\xff\xff", b"\x01\xf1\xf0\xf1"],
    "reader_raw": [b"\x12\x4c", b"\x05\x1c", b"\n", b"0x", b"\x0a\x0d\x0d\x0a"],
    "reader_hex": [b"0x", b"12 4c", b"05 1c", b"#", b"\n", b"\r\n", b":", b"s ", b".", b"e999", b"e-9",
                   b"-", b"nan", b"inf", b"\xef\xbb\xbf", b"\xff\xfe", b"\x00"],
    "reader_pcapng": [b"\x0a\x0d\x0d\x0a", b"\x4d\x3c\x2b\x1a", b"\x1a\x2b\x3c\x4d", b"\x01\x00\x00\x00",
                      b"\x06\x00\x00\x00", b"\x03\x00\x00\x00", b"\x93\x00", b"\xfc\x00", b"\x09\x00\x01\x00",
                      b"\x0e\x00\x08\x00", b"\xff\xff\xff\xff", b"\x00\x00\x00\x00", b"\xa1\xb2\xc3\xd4"],
    "reader_saleae": [b"name,type,start_time,duration,data\n", b",", b"\"", b"\n", b"0x", b"0b", b"'",
                      b"\\", b"error", b"framing", b"e999", b"-", b"T", b"Z", b"+00:00", b"2024-07-06T21:54:02.",
                      b"nan", b"1e-9"],
    "reader_mcap": [b"\x89MCAP0\r\n", b"\x01", b"\x02", b"\x03", b"\x04", b"\x05", b"\x06", b"\x0c",
                    b"\xff\xff\xff\xff\xff\xff\xff\xff", b"\x00\x00\x00\x00\x00\x00\x00\x00", b"/bus/raw",
                    b"servoshark", b"zstd", b"lz4", b'{"t_ns":', b'"data":"', b"null", b"json", b"timing"],
    "core": [b"\x12\x4c", b"\x05\x1c", b"\x06\x00\x00\x00", b"\x00\x00\x00\x06", b"\x20\x00\x00\x00",
             b"\x00\x00\x00\x20", b"\xff\xff\xff\xff", b"\x00\x00\x00\x00", b"\x01", b"\xff"],
    "filters": [b"&&", b"||", b"!", b"==", b"!=", b"<=", b">=", b"contains", b"in", b"{", b"}", b"..", b"(",
                b")", b'"', b"\\", b"0x", b"e9", b"-", b".", b"fields.", b"units.", b"servo", b"cmd", b"raw",
                b"findings", b"position_deg", b"status_flags", b"true", b"not", b"and", b"or", b"junk"],
}


def corpus(target: str) -> list[Path]:
    """The corpus files of a target, in name order."""
    folder = CORPUS / target
    return sorted(p for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []

