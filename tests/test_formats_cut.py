"""Every capture format, cut short and damaged: never a traceback, a one-line error for what
cannot be read, and a capture cut short decodes up to the cut.

Each valid file is cut at every boundary of its records (pcapng blocks, MCAP records, lines
of text, and every byte of a raw capture) and decoded by the pipeline's Chain: the frames
before the cut are all there, equal to the uncut decode's, and every byte read before the
cut is in exactly one record. Then a few hundred seeded variants with random bytes flipped
are decoded the same way, and a sample of both through the command line.
"""
from __future__ import annotations

import io
import itertools
import json
import random
import struct
import subprocess
import sys
from collections import defaultdict
from functools import cache
from pathlib import Path
from typing import NamedTuple

import pytest

from analyzer.model import Chunk, Decoded, Junk, Tick
from analyzer.options import Options
from analyzer.output.mcap import McapSink, metadata, run
from analyzer.pipeline import Chain
from analyzer.sources import CaptureError, open_capture

from conftest import ROOT
from test_pcapng_blocks import block_ends, every_block_file

CAPTURES = ROOT / "captures"
FLIPS = 50  # damaged variants of each file
MCAP_MAGIC = b"\x89MCAP0\r\n"


class Decode(NamedTuple):
    chunks: list[Chunk]  # as the reader delivered them
    records: list[Decoded | Junk]
    error: str | None  # the CaptureError, when opening or reading failed
    warnings: list[str]


def decode(path: Path) -> Decode:
    """The whole pipeline over a capture file, as `decode` runs it; any other exception fails the test."""
    warnings: list[str] = []
    try:
        capture = open_capture(str(path), warn=warnings.append)
    except CaptureError as e:
        return Decode([], [], str(e), warnings)
    chunks: list[Chunk] = []

    def kept(source):
        for chunk in source:
            chunks.append(chunk)
            yield chunk

    with capture:
        capture.chunks = kept(capture.chunks)
        chain = Chain(capture, Options(baud=capture.baud or 115200), warnings.append)
        records = [item for item, _ in chain.records() if item is not None and not isinstance(item, Tick)]
    return Decode(chunks, records, chain.error, warnings)


def key(record: Decoded | Junk) -> tuple:
    """All a record is, but its number (which counts the records of every channel in one sequence)."""
    if isinstance(record, Junk):
        return (record._replace(n=0),)
    return record.frame._replace(n=0), record.name, record.fields, record.units, record.malformed


def by_channel(records: list[Decoded | Junk]) -> dict[int, list[tuple]]:
    out = defaultdict(list)
    for r in records:
        out[(r.frame if isinstance(r, Decoded) else r).channel].append(key(r))
    return out


def read_bytes(chunks: list[Chunk]) -> dict[int, bytes]:
    out: dict[int, bytes] = defaultdict(bytes)
    for c in chunks:
        out[c.channel] += c.data
    return out


def assert_sound(result: Decode) -> None:
    """What any input gives: a one-line error, if any, and every byte read in exactly one record, in order."""
    for text in (result.error, *result.warnings):
        assert text is None or (text and "\n" not in text), text
    records = by_channel(result.records)
    for channel, data in read_bytes(result.chunks).items():
        raw = b"".join(r[0].raw for r in records.get(channel, []))
        assert raw == data, f"channel {channel}: the records do not hold the bytes read"


def assert_decodes_up_to_the_cut(whole: Decode, cut: Decode, *, last_bytes_too: bool = True) -> None:
    """The records of the uncut decode that end before the cut are all in the cut one, equal.

    The last of them may be judged otherwise, since a frame's fate is told by what comes after
    it, and there the end of the capture comes (a frame cut short by the next one is now cut by
    the end; a bad checksum before noise was junk, before the end it is a frame): it holds the
    same bytes at the same times, unless `last_bytes_too` is false (a cut inside a record, or
    at any byte of a raw capture, where the last record may take in the bytes after it).
    """
    assert_sound(cut)
    before = by_channel(whole.records)
    after = by_channel(cut.records)
    for channel, data in read_bytes(cut.chunks).items():
        settled = [k for k in before.get(channel, []) if k[0].offset + len(k[0].raw) <= len(data)]
        got = after.get(channel, [])
        assert got[: len(settled) - 1] == settled[:-1], f"channel {channel}"
        if settled and last_bytes_too:
            fields = ("offset", "raw", "t_ns", "t_end_ns")
            last = got[len(settled) - 1][0]
            assert [getattr(last, f) for f in fields] == [getattr(settled[-1][0], f) for f in fields]


class Case(NamedTuple):
    name: str  # the file's name, its suffix the format's
    data: bytes
    cuts: list[int]  # every boundary of its records
    inside: list[int]  # cuts inside a record


def _inside(ends: list[int], start: int = 0) -> list[int]:
    return sorted({(a + b) // 2 for a, b in zip([start, *ends], ends, strict=False) if b - a > 1})


def _lines(data: bytes) -> list[int]:
    ends = [i + 1 for i, b in enumerate(data) if b == 0x0A]
    return ends if ends[-1:] == [len(data)] else [*ends, len(data)]


def mcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of each MCAP record (opcode, u64 length, content) between the two magics."""
    records, pos = [], len(MCAP_MAGIC)
    while pos < len(data) - len(MCAP_MAGIC):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        records.append((opcode, pos, pos + 9 + length))
        pos += 9 + length
    return records


_CHUNK, _MESSAGE_INDEX, _DATA_END = 0x06, 0x07, 0x0F


def _mcap_case(name: str, data: bytes) -> Case:
    """Cut after each record of the data section but the message indexes (the same messages are
    read there as after the chunk before them), after the data end and at the end; and inside
    each chunk. The summary section after the data end repeats what came before."""
    records = mcap_records(data)
    assert records[-1][2] == len(data) - len(MCAP_MAGIC)
    data_end = next(end for opcode, _, end in records if opcode == _DATA_END)
    cuts = [len(MCAP_MAGIC)] + [end for opcode, _, end in records if end <= data_end and opcode != _MESSAGE_INDEX]
    inside = [(start + end) // 2 for opcode, start, end in records if opcode == _CHUNK]
    return Case(name, data, [*cuts, len(data)], inside)


def _mcap(source: Path, flush_every_read: bool) -> bytes:
    """`export --mcap` of a capture, in process; with `flush_every_read`, as `record --mcap` flushes
    live, at every message (a clock that moves on at each look), so that each read is a chunk of its own."""
    out = io.BytesIO()
    with open_capture(str(source)) as capture:
        chain = Chain(capture, Options(), lambda m: None)
        clock = itertools.count().__next__ if flush_every_read else None
        sink = McapSink(out, metadata(str(source), capture.format, capture.timing, 115200), 1, clock)
        for _ in run(chain, [sink]):
            pass
        sink.close()
    return out.getvalue()


NAMES = ["polling.pcapng", "misbehaving.pcapng", "sections.pcapng", "noisy.bin", "document-examples.txt",
         "logic2.csv", "polling.mcap", "examples-live.mcap"]


@cache
def cases() -> dict[str, Case]:
    """The valid file of each name, built on first use (not when the tests are collected)."""
    out = {}
    for name in ("polling.pcapng", "misbehaving.pcapng"):
        data = (CAPTURES / name).read_bytes()
        out[name] = Case(name, data, block_ends(data), _inside(block_ends(data)))
    data = every_block_file()[0]  # both byte orders, several sections, every block type
    out["sections.pcapng"] = Case("sections.pcapng", data, block_ends(data), _inside(block_ends(data)))
    data = (CAPTURES / "noisy.bin").read_bytes()
    out["noisy.bin"] = Case("noisy.bin", data, list(range(1, len(data) + 1)), [])
    for name in ("document-examples.txt", "logic2.csv"):
        data = (CAPTURES / name).read_bytes()
        out[name] = Case(name, data, _lines(data), _inside(_lines(data)))
    for name, source, every in (("polling.mcap", "polling.pcapng", False),
                                ("examples-live.mcap", "document-examples.txt", True)):
        out[name] = _mcap_case(name, _mcap(CAPTURES / source, every))
    assert list(out) == NAMES
    return out


def decode_bytes(name: str, data: bytes, tmp: Path) -> Decode:
    path = tmp / name
    path.write_bytes(data)
    return decode(path)


def test_the_files_are_whole_and_their_boundaries_right(tmp_path):
    for case in cases().values():
        assert case.cuts[-1] == len(case.data), case.name
        whole = decode_bytes(case.name, case.data, tmp_path)
        assert whole.error is None and len(whole.records) >= 8, case.name
        assert whole.warnings == [] or case.name == "sections.pcapng", case.name  # it has another link type
    assert len(cases()["examples-live.mcap"].inside) > 50  # a chunk a message: cuts fall between reads


@pytest.mark.parametrize("name", NAMES)
def test_cut_at_every_record_boundary_decodes_up_to_the_cut(tmp_path, name):
    case = cases()[name]
    whole = decode_bytes(name, case.data, tmp_path)
    raw = name.endswith(".bin")
    for cut in case.cuts:
        result = decode_bytes(name, case.data[:cut], tmp_path)
        assert result.error is None, (cut, result.error)
        if not raw:  # a whole record of the file is a whole read, the same as uncut
            assert result.chunks == whole.chunks[: len(result.chunks)], cut
        assert_decodes_up_to_the_cut(whole, result, last_bytes_too=not raw)


@pytest.mark.parametrize("name", [name for name in NAMES if not name.endswith(".bin")])
def test_cut_inside_a_record_decodes_the_records_before_it(tmp_path, name):
    case = cases()[name]
    whole = decode_bytes(name, case.data, tmp_path)
    text = name.endswith((".txt", ".csv"))
    for cut in case.inside:
        result = decode_bytes(name, case.data[:cut], tmp_path)
        if cut < case.cuts[0]:  # inside the file's header: nothing to read, which is said in one line
            assert_sound(result)
            continue
        assert result.error is None, (cut, result.error)
        # A line cut short may still read, as a shorter one: the reads before it are whole.
        kept = max(0, len(result.chunks) - 1) if text else len(result.chunks)
        assert result.chunks[:kept] == whole.chunks[:kept], cut
        assert_decodes_up_to_the_cut(whole, result, last_bytes_too=False)
        if not name.endswith(".txt"):  # a hex line is all it says, with or without an end
            assert any("cut off" in w for w in result.warnings), (cut, result.warnings)


def flipped(data: bytes, rng: random.Random) -> bytes:
    """`data` with 1 to 4 bytes changed, anywhere, or in the head that says the format and its layout."""
    out = bytearray(data)
    span = len(data) if rng.random() < 0.7 else min(len(data), 64)
    for _ in range(rng.randint(1, 4)):
        at = rng.randrange(span)
        out[at] ^= rng.choice((0x01, 0x80, 0xFF, rng.randrange(1, 256)))
    return bytes(out)


@pytest.mark.parametrize("name", NAMES)
def test_random_bytes_flipped_never_break_the_reader(tmp_path, name):
    data = cases()[name].data
    rng = random.Random(name)  # seeded: the same variants each run
    errors = 0
    for _ in range(FLIPS):
        result = decode_bytes(name, flipped(data, rng), tmp_path)
        assert_sound(result)
        errors += result.error is not None
    assert errors < FLIPS  # most damage is read around, not refused


def _cli_samples(tmp_path: Path) -> list[tuple[Path, Decode | None]]:
    """Per format, a file cut inside a record and a damaged one (one that is refused, where the
    format can refuse one), and a file that is no capture; with their in-process decode."""
    samples: list[tuple[Path, Decode | None]] = []
    for name in ("polling.pcapng", "noisy.bin", "document-examples.txt", "logic2.csv", "examples-live.mcap"):
        case = cases()[name]
        cuts = case.inside or case.cuts
        rng = random.Random(name)
        for label in ("cut", "damaged"):
            path = tmp_path / f"{label}-{name}"
            for _ in range(FLIPS if label == "damaged" else 1):
                path.write_bytes(case.data[: cuts[len(cuts) // 2]] if label == "cut" else flipped(case.data, rng))
                result = decode(path)
                if result.error is not None:
                    break
            samples.append((path, result))
    garbage = tmp_path / "garbage.pcapng"
    garbage.write_bytes(b"\x0a\x0d\x0d\x0a" + bytes(range(256)))
    samples.append((garbage, None))
    return samples


def _run_cli(paths: list[Path], at_once: int = 4) -> list[tuple[int, bytes, bytes]]:
    """`servoshark decode PATH --format jsonl` of each, a few at a time: (exit code, stdout, stderr)."""
    done = []
    for i in range(0, len(paths), at_once):
        procs = [subprocess.Popen([sys.executable, "-m", "analyzer", "decode", str(path), "--format", "jsonl"],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
                 for path in paths[i : i + at_once]]
        for proc in procs:
            out, err = proc.communicate(timeout=120)
            done.append((proc.returncode, out, err))
    return done


def test_command_line_on_cut_and_damaged_files(tmp_path):
    samples = _cli_samples(tmp_path)
    refused = 0
    for (path, expected), (code, out, err) in zip(samples, _run_cli([path for path, _ in samples]), strict=True):
        lines = err.decode().splitlines()
        assert "Traceback" not in err.decode(), (path.name, err)
        assert all(line.startswith(("servoshark: warning: ", "servoshark: error: ")) for line in lines), lines
        errors = [line for line in lines if line.startswith("servoshark: error: ")]
        if code:
            refused += 1
            assert code == 2 and len(errors) == 1 and lines[-1] == errors[0], (path.name, lines)
        else:
            assert errors == [], (path.name, lines)
        if expected is not None:
            assert (code != 0) == (expected.error is not None), path.name
            if expected.error is not None:
                assert errors == [f"servoshark: error: {expected.error}"]
            assert [line for line in lines if line not in errors] == [
                f"servoshark: warning: {w}" for w in expected.warnings], path.name
            # what was read before an error is printed still, one JSON object a record
            printed = [json.loads(line) for line in out.decode().splitlines()]
            assert [r["raw"] for r in printed if "raw" in r] == [
                (r.frame if isinstance(r, Decoded) else r).raw.hex() for r in expected.records], path.name
    assert refused >= 2  # the garbage, and at least one damaged file


ROWS = "name,type,start_time,duration,data\nuart,data,0.001,0.0000095,0x12\nuart,data,0.002,0.0000095,0x4C\n"


@pytest.mark.parametrize(("last", "warning"), [
    ("uart,data,0.00", "{path}:4: 3 columns, the header has 5; it is the last row, with no line end: the file "
                       "was cut off in it, and the rows before it are decoded"),
    ("uart,data,0.003,0.0000095,0x", "{path}:4: data is not a byte: '0x'; it is the last row, with no line end: "
                                     "the file was cut off in it, and the rows before it are decoded"),
    ("uart,data,0.003,0.0000095,0x0", "{path}: the last row has no line end: if the file was cut off there, "
                                      "its last field ('0x0') may be cut short"),
])
def test_saleae_last_row_with_no_line_end_is_where_the_file_was_cut(tmp_path, last, warning):
    path = tmp_path / "cut.csv"
    path.write_text(ROWS + last)
    result = decode(path)
    read = [(c.t_ns, c.data) for c in result.chunks]
    assert read[:2] == [(1_000_000, b"\x12"), (2_000_000, b"\x4c")] and len(read) == 2 + last.endswith("0x0")
    assert (result.error, result.warnings) == (None, [warning.format(path=path)])


def test_saleae_bad_row_with_a_line_end_is_still_an_error(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text(ROWS + "uart,data,0.00\n")
    result = decode(path)
    assert [c.data for c in result.chunks] == [b"\x12", b"\x4c"]
    assert result.error == f"{path}:4: 3 columns, the header has 5"


def test_mcap_cut_says_where_it_ends_and_how_many_reads_it_kept(tmp_path):
    case = cases()["examples-live.mcap"]
    chunks = [(start, end) for opcode, start, end in mcap_records(case.data) if opcode == _CHUNK]
    path = tmp_path / "cut.mcap"

    def cut_at(cut: int) -> Decode:
        path.write_bytes(case.data[:cut])
        return decode(path)

    # the first chunk after another that holds a read (the others hold frames, states, findings)
    start, end = next((s, e) for s, e in chunks[1:] if len(cut_at(e).chunks) > len(cut_at(s).chunks) > 0)
    for cut, where in ((end, f"at byte {end}, between records, with no footer"),
                       (end - 1, f"in the middle of the record at byte {start}"),  # the whole chunk is lost
                       (3, "in its magic")):
        result = cut_at(cut)
        n = len(result.chunks)
        assert result.warnings == [f"{path}: cut off {where}; decoded the {n} read{'' if n == 1 else 's'} before it"]
    assert len(cut_at(end).chunks) > len(cut_at(end - 1).chunks) > len(cut_at(3).chunks) == 0
