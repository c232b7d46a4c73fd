"""The compiled core (analyzer/_core.c) against its Python twins (analyzer/core.py): the same
results on random streams, real frames and noise, pcapng files from PcapngWriter and their
corruptions; each scan stops where the careful code must decide; and the install and
`--version` say which path is in use."""
from __future__ import annotations

import importlib
import io
import os
import shutil
import struct
import subprocess
import sys
from functools import cache
from types import SimpleNamespace

import pytest
from fuzz.targets import core as core_target
from fuzz.targets import corpus, taken_table
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from analyzer import core
from analyzer.framing import Splitter
from analyzer.model import COMMAND, RESPONSE, Frame
from analyzer.sources import open_capture
from analyzer.sources.pcapng import PcapngWriter
from analyzer.synth import polling
from dissectors import REGISTRY, build
from dissectors.envelope import envelope

from conftest import ROOT

TAKEN = taken_table()
NOT_BUILT = "analyzer._core is not built (no C compiler at install): the Python twins alone are tested"
SETTINGS = settings(max_examples=300, deadline=None, database=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _compiled():
    try:
        return importlib.import_module("analyzer._core")
    except ImportError:
        if os.environ.get("CI") and shutil.which(os.environ.get("CC", "cc")):
            pytest.fail("analyzer._core is not built although a C compiler is here: `pip install -e .` must build it")
        pytest.skip(NOT_BUILT)


@pytest.fixture(scope="module")
def c():
    return _compiled()


@pytest.fixture(scope="module", params=["python", "compiled"])
def scans(request):
    """Each path in turn: the twins always, the extension where it was built."""
    if request.param == "python":
        return SimpleNamespace(frame_ends=core.py_frame_ends, epb_scan=core.py_epb_scan, checksum=core.py_checksum)
    return _compiled()


def _outcome(fn, *args):
    """A call's result, or its exception's type and message: what the twins must agree on."""
    try:
        return "returned", fn(*args)
    except (TypeError, ValueError) as e:
        return type(e), str(e)


# -- streams -------------------------------------------------------------------------------

@cache
def _golden_frames() -> tuple[Frame, ...]:
    frames: list[Frame] = []
    for name in ("compliant.pcapng", "document-examples.txt", "misbehaving.pcapng", "noisy.bin"):
        with open_capture(str(ROOT / "captures" / name)) as capture:
            chunks = list(capture.chunks)
        sp = Splitter()
        for piece in chunks:
            frames += [item for item in sp.feed(piece.data) if isinstance(item, Frame)]
        frames += [item for item in sp.flush() if isinstance(item, Frame)]
    return tuple(frames)


@cache
def _real_frames() -> tuple[bytes, ...]:
    """Every whole frame with a good checksum of the golden captures (extended syncs, unknown
    and misbehaving ones among them), and a master polling, built by dissectors.build."""
    raws = [f.raw for f in _golden_frames() if f.checksum_ok and not f.truncated]
    raws += [chunk.data for chunk in polling((0, 1, 2, 3), 3)]
    return tuple(dict.fromkeys(raws))


@cache
def _bad_frames() -> tuple[bytes, ...]:
    """The golden captures' frames with a bad checksum or cut short."""
    return tuple(dict.fromkeys(f.raw for f in _golden_frames() if not f.checksum_ok or f.truncated))


def _read_position(kind: str, servo: int) -> bytes:
    return build(kind, "read_position", servo_id=servo, **({"position": servo * 7} if kind == RESPONSE else {}))


_built = st.builds(_read_position, st.sampled_from((COMMAND, RESPONSE)), st.integers(0, 255))
# Any command id and content, with a good checksum: lengths the table takes and ones it does not.
_enveloped = st.builds(envelope, st.sampled_from((COMMAND, RESPONSE)), st.integers(0, 255), st.binary(max_size=40))
_frame = st.one_of(st.sampled_from(_real_frames()), _built, _enveloped)


def _damaged(frame: bytes, how: int, at: int) -> bytes:
    if how == 0:  # a wrong checksum: one bit of it flipped
        return frame[:-1] + bytes([frame[-1] ^ 1 << at % 8])
    if how == 1:  # cut short
        return frame[: at % len(frame)]
    return frame[: at % len(frame)] + bytes([frame[at % len(frame)] ^ 0x40]) + frame[at % len(frame) + 1 :]


_piece = st.one_of(
    _frame, _frame, _frame,
    st.builds(_damaged, _frame, st.integers(0, 2), st.integers(0, 1000)),
    st.sampled_from(_bad_frames()),
    st.binary(max_size=12),
    st.sampled_from((b"\x12", b"\x12\x4c", b"\x05\x1c", b"\x05", b"\x12\x4c\xff", b"\x05\x1c\x01\xff")),
)
_stream = st.one_of(st.lists(_piece, max_size=30).map(b"".join), st.binary(max_size=300))


@st.composite
def _stream_and_pos(draw):
    data = draw(_stream)
    pos = draw(st.one_of(st.integers(0, len(data)), st.just(0), st.integers(-3, len(data) + 3)))
    return data, pos


# -- frame_ends ----------------------------------------------------------------------------

@SETTINGS
@given(_stream_and_pos())
@example((b"", 0))
@example((b"\x12\x4c\x01", 0))
def test_frame_ends_twins_agree(c, case):
    data, pos = case
    want = _outcome(core.py_frame_ends, data, pos, TAKEN)
    assert _outcome(c.frame_ends, data, pos, TAKEN) == want
    assert _outcome(c.frame_ends, bytearray(data), pos, bytearray(TAKEN)) == want
    assert _outcome(c.frame_ends, memoryview(data), pos, memoryview(TAKEN)) == want


@SETTINGS
@given(st.lists(st.one_of(st.sampled_from(_real_frames()), _built), min_size=1, max_size=40))
def test_frame_ends_takes_what_the_splitter_takes(scans, frames):
    """Good frames only: the ends are the splitter's, up to the first frame the table leaves to
    the careful path (an extended length, an unknown command, a length it may not have)."""
    data = b"".join(frames)
    sp = Splitter()
    splitter_ends = [item.offset + len(item.raw) for item in sp.feed(data) + sp.flush()]
    ends = scans.frame_ends(data, 0, TAKEN)
    assert ends == splitter_ends[: len(ends)]
    if len(ends) < len(frames):
        nxt = frames[len(ends)]
        row = 0 if nxt[0] == 0x12 else 65536
        assert not TAKEN[row + nxt[2] * 256 + nxt[3]] or nxt[3] == 0xFF
    else:
        assert ends[-1] == len(data)


def test_frame_ends_table_is_the_registrys(scans):
    """Every known non-extended command and response is taken at its lengths; nothing else is."""
    for (kind, cmd_id), spec in REGISTRY.items():
        row = 0 if kind == COMMAND else 65536
        lengths = spec.lengths if spec.lengths is not None else range(spec.max_length + 1)
        for length in range(256):
            frame = envelope(kind, cmd_id, bytes(length))
            want = [len(frame)] if not spec.extended and length in lengths else []
            assert scans.frame_ends(frame, 0, TAKEN) == want, (kind, spec.name, length)
            assert bool(TAKEN[row + cmd_id * 256 + length]) == bool(want)


PING = build("command", "ping", servo_id=1)
PONG = build("response", "ping", servo_id=1)


FRAME_CASES = [
    ("two frames and the end", PING + PONG, 0, [len(PING), len(PING) + len(PONG)]),
    ("from the second", PING + PONG, len(PING), [len(PING) + len(PONG)]),
    ("junk first", b"\x00" + PING, 0, []),
    ("not at a header", PING, 1, []),
    ("at the end", PING, len(PING), []),
    ("bad checksum second", PING + PONG[:-1] + bytes([PONG[-1] ^ 1]), 0, [len(PING)]),
    ("cut short second", PING + PONG[:-1], 0, [len(PING)]),
    ("head only", PING + PONG[:4], 0, [len(PING)]),
    ("a length ping cannot have", envelope(COMMAND, PING[2], b"\x01\x02\x03\x04\x05\x06\x07"), 0, []),
    ("junk between", PING + b"\x00" + PING, 0, [len(PING)]),
    *((f"checksum bit {bit} flipped", PING + PONG[:-1] + bytes([PONG[-1] ^ 1 << bit]), 0, [len(PING)])
      for bit in range(8)),
]


@pytest.mark.parametrize("name,data,pos,ends", FRAME_CASES, ids=[case[0] for case in FRAME_CASES])
def test_frame_ends_stops(scans, name, data, pos, ends):
    assert scans.frame_ends(data, pos, TAKEN) == ends


# -- epb_scan ------------------------------------------------------------------------------

def _swapped(blocks: bytes) -> bytes:
    """The same blocks big-endian: their type, lengths and the EPB's fixed words (epb_scan
    reads no options, and an ISB is of another type whatever its body)."""
    out, pos = bytearray(blocks), 0
    while pos < len(blocks):
        length = struct.unpack_from("<I", blocks, pos + 4)[0]
        for off in (0, 4, 8, 12, 16, 20, 24, length - 4):
            out[pos + off : pos + off + 4] = blocks[pos + off : pos + off + 4][::-1]
        pos += length
    return bytes(out)


_ticks = st.one_of(st.integers(0, 2**64 - 1), st.sampled_from((0, 1, 2**32 - 1, 2**32, 2**63, 2**64 - 1)))
_packet = st.tuples(st.integers(0, 2), _ticks, st.one_of(_frame, st.binary(max_size=70)),
                    st.sampled_from((None, 1, 2)), st.lists(st.text(max_size=9), max_size=2))


def _written(packets, end: bool, big: bool) -> tuple[bytes, int, int]:
    """A pcapng file of these packets from PcapngWriter (its EPBs and ISBs made big-endian if
    `big`), the offset of its first EPB and the offset after its last."""
    f = io.BytesIO()
    w = PcapngWriter(f, interfaces=("a", "b", "c"))
    start = f.tell()
    for iface, ticks, data, flags, comments in packets:
        w.packet(iface, ticks, data, flags=flags, comments=comments)
    stop = f.tell()
    if end:
        w.end(1_700_000_000_000_000_000)
    data = f.getvalue()
    return (data[:start] + _swapped(data[start:]) if big else data), start, stop


@st.composite
def _pcapng(draw):
    """A written file (maybe big-endian), maybe corrupted, and a pos and limit into it."""
    big = draw(st.booleans())
    data, start, _ = _written(draw(st.lists(_packet, max_size=12)), draw(st.booleans()), big)
    for _ in range(draw(st.integers(0, 3))):
        how = draw(st.integers(0, 3))
        at = draw(st.integers(0, max(0, len(data) - 1)))
        if how == 0 and data:  # a flipped bit
            data = data[:at] + bytes([data[at] ^ 1 << draw(st.integers(0, 7))]) + data[at + 1 :]
        elif how == 1:  # cut off
            data = data[:at]
        elif how == 2:  # bytes put in
            data = data[:at] + draw(st.binary(min_size=1, max_size=9)) + data[at:]
        else:  # a word overwritten with a telling value
            word = draw(st.sampled_from((0, 6, 28, 31, 32, 33, 0xFFFFFFFF, 16 << 20, (16 << 20) + 4)))
            data = data[:at] + struct.pack(">I" if big else "<I", word) + data[at + 4 :]
    pos = draw(st.one_of(st.just(min(start, len(data))), st.integers(0, len(data)), st.integers(-2, len(data) + 2)))
    limit = draw(st.one_of(st.integers(0, 20), st.just(10**6), st.just(-1)))
    return data, pos, big, limit


@SETTINGS
@given(_pcapng())
def test_epb_scan_twins_agree(c, case):
    data, pos, big, limit = case
    want = _outcome(core.py_epb_scan, data, pos, big, limit)
    assert _outcome(c.epb_scan, data, pos, big, limit) == want
    assert _outcome(c.epb_scan, bytearray(data), pos, int(big), limit) == want
    assert _outcome(c.epb_scan, memoryview(data), pos, big, limit) == want


@SETTINGS
@given(st.lists(_packet, max_size=20), st.booleans(), st.booleans(), st.integers(0, 25))
def test_epb_scan_reads_what_was_written(scans, packets, end, big, limit):
    """A whole file: every packet in order, with its interface, time and bytes, up to the
    statistics blocks at the end (another type: the reader's) or the limit."""
    data, start, stop = _written(packets, end, big)
    got, at = scans.epb_scan(data, start, big, 10**6)
    assert got == [(iface, ticks, raw) for iface, ticks, raw, _, _ in packets]
    assert at == stop
    some, at = scans.epb_scan(data, start, big, limit)
    assert some == got[:limit] and (at == stop) == (limit >= len(got))


def test_epb_scan_agrees_with_the_reader(scans, tmp_path):
    """The packets of a recording as the pcapng reader yields them (ns resolution, one interface)."""
    chunks = list(polling((0, 1, 2), 20))
    path = tmp_path / "polling.pcapng"
    with open(path, "wb") as f, PcapngWriter(f) as w:
        start = f.tell()
        for chunk in chunks:
            w.write(chunk)
    data = path.read_bytes()
    with open_capture(str(path)) as capture:
        read = [(ch.channel, ch.t_ns, ch.data) for ch in capture.chunks]
    assert scans.epb_scan(data, start, False, 10**6) == (read, len(data))
    assert read == [(0, ch.t_ns, ch.data) for ch in chunks]


def _epb(body_words: list[int], data: bytes = b"", *, length: int | None = None, trailer: int | None = None,
         btype: int = core.EPB, big: bool = False) -> bytes:
    """An EPB by hand: interface, high, low, captured, original; then data, padded."""
    o = ">" if big else "<"
    body = struct.pack(o + "5I", *body_words) + data + bytes(-len(data) % 4)
    length = 12 + len(body) if length is None else length
    return struct.pack(o + "II", btype, length) + body + struct.pack(o + "I", length if trailer is None else trailer)


GOOD = _epb([1, 2, 3, 4, 4], b"\x12\x4c\x01\x02")


EPB_CASES = [
    ("another block type", _epb([0, 0, 0, 0, 0], btype=3)),
    ("a total length under 32", _epb([0, 0, 0, 0, 0], length=28, trailer=28)),
    ("a total length not a multiple of 4", _epb([0, 0, 0, 0, 0], b"abc", length=35, trailer=35)[:-1]),
    ("a trailing length that disagrees", _epb([0, 0, 0, 0, 0], trailer=36)),
    ("a captured length past the block", _epb([0, 0, 0, 5, 5], b"abcd")),
    ("a captured length of 2^32 - 1", _epb([0, 0, 0, 0xFFFFFFFF, 0], b"abcd")),
    ("a packet cut to a snaplen (its original length beyond)", _epb([0, 0, 0, 4, 5], b"abcd")),
    ("a block past the end of the buffer", _epb([0, 0, 0, 4, 4], b"abcd")[:-1]),
    ("a total length past the end", _epb([0, 0, 0, 0, 0], length=0xFFFFFFFC)),
    ("a block over 16 MiB", _epb([0, 0, 0, 0, 0], bytes((16 << 20) - 28), length=(16 << 20) + 4)),
    ("the end of the buffer", b""),
    ("a header and no more", GOOD[:8]),
]


@pytest.mark.parametrize("name,tail", EPB_CASES, ids=[case[0] for case in EPB_CASES])
def test_epb_scan_stops(scans, name, tail):
    """Where a block is not a plain EPB, the scan stops before it, on both paths."""
    data = GOOD + tail
    want = ([(1, 2 << 32 | 3, b"\x12\x4c\x01\x02")], len(GOOD))
    assert scans.epb_scan(data, 0, False, 9) == want


def test_epb_scan_takes_a_block_of_16_mib(scans):
    big = _epb([0, 0, 0, (16 << 20) - 32, 0], bytes((16 << 20) - 32))
    assert len(big) == 16 << 20
    packets, at = scans.epb_scan(big + GOOD, 0, False, 9)
    assert [len(p[2]) for p in packets] == [(16 << 20) - 32, 4] and at == len(big) + len(GOOD)


def test_epb_scan_big_endian(scans):
    data = _epb([7, 1, 2, 3, 3], b"xyz", big=True)
    assert scans.epb_scan(data, 0, True, 1) == ([(7, 1 << 32 | 2, b"xyz")], len(data))
    assert scans.epb_scan(data, 0, False, 1) == ([], 0)


# -- arguments, checksum -------------------------------------------------------------------

@pytest.mark.parametrize("fn,args", [
    ("frame_ends", (PING, -1, TAKEN)),
    ("frame_ends", (PING, len(PING) + 1, TAKEN)),
    ("frame_ends", (PING, 2**70, TAKEN)),
    ("frame_ends", (PING, 0, TAKEN[:-1])),
    ("frame_ends", (PING, 0.0, TAKEN)),
    ("frame_ends", (PING, 0)),
    ("epb_scan", (GOOD, 0, False, -1)),
    ("epb_scan", (GOOD, -1, False, 1)),
    ("epb_scan", (GOOD, 2**70, False, 1)),
    ("epb_scan", (GOOD, 0, False, 2**70)),
    ("epb_scan", (GOOD, 0, False, "1")),
    ("checksum", ("text",)),
    ("checksum", (5,)),
])
def test_arguments(c, fn, args):
    """The same result, or the same kind of error (and the same words for the ValueErrors). The
    data must be bytes-like for both; only the compiled side checks it (a str is no caller's)."""
    want, got = _outcome(getattr(core, "py_" + fn), *args), _outcome(getattr(c, fn), *args)
    if want[0] is TypeError:
        assert got[0] is TypeError, got
    else:
        assert got == want


@SETTINGS
@given(st.binary(max_size=2000))
def test_checksum(scans, data):
    assert scans.checksum(data) == sum(data) % 256 == scans.checksum(bytearray(data))


# -- the corpus, the install, --version ----------------------------------------------------

CORPUS = corpus("core")


def test_corpus_is_small():
    assert 10 <= len(CORPUS) <= 500
    assert all(p.stat().st_size <= 4096 + 3 for p in CORPUS)


@pytest.mark.parametrize("path", CORPUS, ids=[p.name for p in CORPUS])
def test_corpus_replays(path):
    """Through both paths, compared (the twins alone where the extension was not built)."""
    from fuzz import targets

    saved = targets.scans.compiled
    try:
        compiled = importlib.import_module("analyzer._core")
    except ImportError:
        compiled = None
    targets.scans.compiled = compiled  # the comparison even where SERVOSHARK_PURE chose the twins
    try:
        core_target(path.read_bytes())
    finally:
        targets.scans.compiled = saved


def _version(**env: str) -> str:
    out = subprocess.run([sys.executable, "-m", "analyzer", "--version"], capture_output=True, text=True,
                         cwd=ROOT, timeout=60, env={**os.environ, **env})
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_version_says_pure():
    assert _version(SERVOSHARK_PURE="1").endswith("(pure-Python core)")


def test_version_says_compiled(c):
    assert _version(SERVOSHARK_PURE="").endswith("(compiled core)")
    assert _version(SERVOSHARK_PURE="0").endswith("(compiled core)")


def test_backend_follows_the_environment(c):
    code = "from analyzer import core; print(core.BACKEND, core.frame_ends is core.py_frame_ends)"
    for pure, want in (("1", "python True"), ("", "compiled False")):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60,
                             env={**os.environ, "SERVOSHARK_PURE": pure})
        assert out.stdout.split() == want.split(), out.stderr


def test_builds_without_a_compiler(tmp_path):
    """The extension is optional: with a compiler that fails, the build warns and goes on."""
    out = subprocess.run([sys.executable, "setup.py", "-q", "build_ext", "--build-lib", str(tmp_path / "lib"),
                          "--build-temp", str(tmp_path / "tmp")], capture_output=True, text=True, cwd=ROOT,
                         timeout=300, env={**os.environ, "CC": "/bin/false"})
    assert out.returncode == 0, out.stderr
    assert 'building extension "analyzer._core" failed' in out.stderr
    assert not list((tmp_path / "lib").rglob("_core*"))
