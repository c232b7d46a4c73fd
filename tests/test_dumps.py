"""Hex dumps and terminal logs of other tools, read by the hex text reader, on real files.

tests/dumps/ holds bus.bin and its dumps, made by the tools themselves (tests/dumps/README.md
says how), so they run everywhere; the tests that run a tool skip when it is not installed.
"""
from __future__ import annotations

import datetime
import shutil
import subprocess

import pytest

from analyzer.model import ESTIMATED, NONE, Chunk
from analyzer.sources import CaptureError, open_capture

from conftest import ROOT, one_error_line

DUMPS = ROOT / "tests" / "dumps"
BUS = (DUMPS / "bus.bin").read_bytes()
PING = bytes.fromhex("124c01010060")
PONG = bytes.fromhex("051c01010021")
# Every byte value, a run of zeros long enough for a `*` line, and a length that is no multiple of 16.
ALL_BYTES = bytes(range(256)) + bytes(70) + PING * 3 + PONG


def read_all(path):
    """(capture, chunks, warnings) of a capture read to its end."""
    warnings: list[str] = []
    with open_capture(str(path), warn=warnings.append) as capture:
        chunks = list(capture.chunks)
    return capture, chunks, warnings


# Offset dumps

@pytest.mark.parametrize("name", ["od-Ax-tx1", "od-tx1", "od-Ad-tx1", "od-Ax-tx1-c", "hexdump-C", "xxd", "xxd-g1",
                                  "xxd-a", "tshark-x"])
def test_committed_dumps_read_as_the_bytes_dumped(name):
    capture, chunks, warnings = read_all(DUMPS / f"{name}.txt")
    assert (capture.format, capture.timing, warnings) == ("hex", NONE, [])
    # offsets, gutters, `*` lines and the last offset alone give no byte of their own
    assert b"".join(c.data for c in chunks) == BUS


@pytest.mark.parametrize("command", [
    ["od", "-Ax", "-tx1"], ["od", "-tx1"], ["od", "-Ad", "-tx1"], ["od", "-Ax", "-tx1", "-w8"],
    ["od", "-Ax", "-tx1", "-a"], ["od", "-Ax", "-tx1", "-v"], ["od", "-Ad", "-tx1z"],
    ["hexdump", "-C"], ["hexdump", "-Cv"],
    ["xxd"], ["xxd", "-g1"], ["xxd", "-a"], ["xxd", "-c", "32"], ["xxd", "-g4"], ["xxd", "-u"], ["xxd", "-p"],
], ids=" ".join)
def test_tool_dumps_read_as_the_bytes_dumped(tmp_path, command):
    if shutil.which(command[0]) is None:
        pytest.skip(f"{command[0]} is not installed")
    source = tmp_path / "bus.bin"
    source.write_bytes(ALL_BYTES)
    dump = tmp_path / "bus.dump"  # no suffix to help: the content is what is sniffed
    dump.write_bytes(subprocess.run([*command, str(source)], capture_output=True, check=True).stdout)
    capture, chunks, warnings = read_all(dump)
    assert (capture.format, warnings) == ("hex", [])
    assert b"".join(c.data for c in chunks) == ALL_BYTES


@pytest.mark.parametrize("command", [
    ["od", "-Ax", "-tx1", "-j", "5"], ["hexdump", "-C", "-s", "10"], ["xxd", "-s", "7"], ["od", "-tx1", "-j", "16"],
], ids=" ".join)
def test_tool_dumps_that_start_past_0(tmp_path, command):
    if shutil.which(command[0]) is None:
        pytest.skip(f"{command[0]} is not installed")
    source = tmp_path / "bus.bin"
    source.write_bytes(bytes(64) + BUS)  # od -j 16: its first line is followed by a `*`
    dump = tmp_path / "bus.dump"
    dump.write_bytes(subprocess.run([*command, str(source)], capture_output=True, check=True).stdout)
    _, chunks, warnings = read_all(dump)
    assert warnings == [] and b"".join(c.data for c in chunks) == (bytes(64) + BUS)[int(command[-1]):]


def test_star_line_with_no_offsets_is_named(tmp_path):
    """od -An: no offset to say how many lines a `*` stands for."""
    path = tmp_path / "no-offsets.txt"
    path.write_text(" 00 00 00 00\n*\n 12 4c 01 01 00 60\n")
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(None, bytes(4)), Chunk(None, PING)]
    assert warnings == [f"{path}:2: a '*' line (lines like the one before) with no offsets to say how many: "
                        f"dump with od -v, or with offsets; line skipped"]


@pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark is not installed")
def test_tshark_x_of_a_servoshark_pcapng_decodes_as_the_capture(tmp_path, cli):
    pcapng = tmp_path / "bus.pcapng"
    assert cli("decode", str(DUMPS / "bus.bin"), "-w", str(pcapng)).returncode == 0
    dump = tmp_path / "bus.txt"
    dump.write_bytes(subprocess.run(["tshark", "-r", str(pcapng), "-x"], capture_output=True, check=True).stdout)
    got = cli("decode", str(dump), "--format", "jsonl")
    assert got.returncode == 0 and got.stderr == b""
    assert got.stdout == cli("decode", str(DUMPS / "bus.bin"), "--format", "jsonl").stdout


def test_wireshark_copy_bytes_as_hex_dump(tmp_path):
    """Wireshark's "Copy Bytes as Hex + ASCII Dump" and "as Hex Dump": 4-digit offsets, 3 spaces."""
    path = tmp_path / "copied.txt"
    path.write_text("0000   05 1c 16 10 02 e8 1c 78 00 70 03 a6 04 04 12 4c   .......x.p.....L\n"
                    "0010   00 00 00 00 44                                    ....D\n")
    assert b"".join(c.data for c in read_all(path)[1]) == BUS[9:30]
    # one line with no gutter: an offset of 0, then single bytes
    path.write_text("0000   12 4c 01 01 00 60\n")
    assert read_all(path)[1] == [Chunk(None, PING)]


def test_dump_line_missing_is_one_warning_and_the_rest_is_read(tmp_path):
    lines = (DUMPS / "od-Ax-tx1.txt").read_text().splitlines(keepends=True)
    path = tmp_path / "cut.txt"
    path.write_text("".join(lines[:2] + lines[3:]))
    _, chunks, warnings = read_all(path)
    assert warnings == [f"{path}:3: offset 000030 does not follow 000010 and its 16 bytes: "
                        f"a line is missing or out of place; line skipped"]
    assert b"".join(c.data for c in chunks) == BUS[:32] + BUS[64:]  # the line after the gap goes too


@pytest.mark.parametrize("name", ["od", "od-x", "hexdump"])
def test_word_dumps_are_refused_by_name(cli, name):
    line = one_error_line(cli("decode", str(DUMPS / f"{name}.txt")))
    assert line.startswith(f"servoshark: error: {DUMPS / name}.txt:1: a dump of 16-bit words (od without -t x1")
    assert "od -Ax -tx1, hexdump -C or xxd" in line


def test_grouped_plain_hex_is_not_taken_for_a_dump(tmp_path):
    path = tmp_path / "frames.txt"
    path.write_text("124c 0101 0060\n051c 0101 0021\n")
    assert read_all(path)[1] == [Chunk(None, PING), Chunk(None, PONG)]


# Terminal logs, line ends, encodings

def _local_ns(*when: int) -> int:
    return int(datetime.datetime(*when).timestamp()) * 10**9


def test_docklight_log_with_dates_and_directions(tmp_path):
    path = tmp_path / "docklight_hex.txt"
    path.write_bytes(b"12/22/2026 10:15:01.123 [TX] - 12 4C 01 01 00 60 \r\n"
                     b"12/22/2026 10:15:01.125 [RX] - 05 1C 01 01 00 21 \r\n")
    capture, chunks, warnings = read_all(path)
    assert (capture.format, capture.timing, warnings) == ("hex", ESTIMATED, [])
    day = _local_ns(2026, 12, 22, 10, 15, 1)
    # what the terminal sent is the master's line (1), what it received the servos' (2)
    assert chunks == [Chunk(day + 123_000_000, PING, 1, True), Chunk(day + 125_000_000, PONG, 2, True)]


@pytest.mark.parametrize("log", [
    "[10:15:01.123] 12 4C 01 01 00 60\n[10:15:01.125] 05 1C 01 01 00 21\n",  # HTerm's time stamps
    "10:15:01.123 12 4C 01 01 00 60\n10:15:01.125 05 1C 01 01 00 21\n",  # CoolTerm's
], ids=["bracketed", "bare"])
def test_terminal_log_times_of_day(tmp_path, log):
    path = tmp_path / "term.log"
    path.write_text(log)
    capture, chunks, warnings = read_all(path)
    t = ((10 * 60 + 15) * 60 + 1) * 10**9
    assert (capture.format, capture.timing, warnings) == ("hex", ESTIMATED, [])
    assert chunks == [Chunk(t + 123_000_000, PING, 0, True), Chunk(t + 125_000_000, PONG, 0, True)]


def test_terminal_log_directions_and_midnight(tmp_path):
    path = tmp_path / "term.txt"
    path.write_text("23:59:59.999 TX: 12 4C 01 01 00 60\n00:00:00.001 RX: 05 1C 01 01 00 21\n")
    _, chunks, _ = read_all(path)
    day = 86_400 * 10**9
    assert chunks == [Chunk(day - 1_000_000, PING, 1, True), Chunk(day + 1_000_000, PONG, 2, True)]


def test_terminal_log_in_text_is_refused_by_name(tmp_path, cli):
    path = tmp_path / "docklight_asc.txt"
    path.write_text("12/22/2026 10:15:01.123 [RX] - ABC<CR><LF>\n")
    line = one_error_line(cli("decode", str(path)))
    assert line == (f"servoshark: error: {path}: no bytes read, 1 bad line and no good one; line 1: "
                    f"a terminal log line whose data is not hex (not a hex byte: 'ABC<CR><LF>'): log it in hex")


def test_cr_only_line_ends(tmp_path):
    path = tmp_path / "mac.txt"
    path.write_bytes(b"0.001 12 4c 01 01 00 60\r0.002 05 1c 01 01 00 21\r")
    assert read_all(path)[1] == [Chunk(1_000_000, PING, start=True), Chunk(2_000_000, PONG, start=True)]


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be"])
def test_utf16_text_is_read(tmp_path, encoding):
    path = tmp_path / "frames.dat"  # no suffix to help: the content says it is text
    path.write_bytes("0.1 12 4c 01 01 00 60\r\n00000000: 051c 0101 0021  .....!\r\n".encode(encoding))
    capture, chunks, warnings = read_all(path)
    assert (capture.format, warnings) == ("hex", [])
    assert chunks == [Chunk(100_000_000, PING, start=True), Chunk(None, PONG)]


def test_text_with_no_byte_in_it_is_an_error_naming_its_first_bad_line(tmp_path, cli):
    path = tmp_path / "notes.txt"
    path.write_text("# a note\nhello world\nand more\n")
    assert one_error_line(cli("check", str(path))) == (
        f"servoshark: error: {path}: no bytes read, 2 bad lines and no good one; line 2: not a hex byte: 'hello'")
    with pytest.raises(CaptureError, match="no bytes read"):
        read_all(path)


def test_bad_lines_before_the_first_byte_are_still_warned(tmp_path):
    path = tmp_path / "log.txt"
    path.write_text("hello\n12 4c 01 01 00 60\n")
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(None, PING)]
    assert warnings == [f"{path}:1: not a hex byte: 'hello'; line skipped"]
