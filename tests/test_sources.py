"""Capture-file readers and the registry, on real files in tmp_path."""
from __future__ import annotations

import io
import json
import os
import shutil
import struct
import subprocess
import sys
import threading
from types import SimpleNamespace

import pytest

from analyzer.model import ESTIMATED, EXACT, NONE, Chunk
from analyzer.sources import CaptureError, formats, open_capture
from analyzer.sources.pcapng import READ_LINKTYPES, PcapngWriter

from conftest import ROOT, one_error_line

PING = bytes.fromhex("124c01010060")
PONG = bytes.fromhex("051c01010021")


def read_all(path, **kw):
    """(capture, chunks, warnings) of a capture read to its end."""
    warnings: list[str] = []
    capture = open_capture(str(path), warn=warnings.append, **kw)
    with capture:
        chunks = list(capture.chunks)
    return capture, chunks, warnings


def read_until_error(path):
    """(chunks before the error, the CaptureError)."""
    capture = open_capture(str(path))
    chunks = []
    with pytest.raises(CaptureError) as info:
        for chunk in capture.chunks:
            chunks.append(chunk)
    return chunks, str(info.value)


# pcapng blocks built by hand with struct, independent of PcapngWriter.

def block(order, btype, body):
    body += b"\x00" * (-len(body) % 4)
    length = 12 + len(body)
    return struct.pack(order + "II", btype, length) + body + struct.pack(order + "I", length)


def option(order, code, value):
    return struct.pack(order + "HH", code, len(value)) + value + b"\x00" * (-len(value) % 4)


def shb(order="<"):
    return block(order, 0x0A0D0D0A, struct.pack(order + "IHHq", 0x1A2B3C4D, 1, 0, -1))


def idb(order="<", linktype=147, *options):
    opts = b"".join(option(order, code, value) for code, value in options)
    if opts:
        opts += option(order, 0, b"")
    return block(order, 1, struct.pack(order + "HHI", linktype, 0, 0) + opts)


def epb(order, interface, ticks, data):
    header = struct.pack(order + "IIIII", interface, ticks >> 32, ticks & 0xFFFFFFFF, len(data), len(data))
    return block(order, 6, header + data)


def spb(order, data):
    return block(order, 3, struct.pack(order + "I", len(data)) + data)


# raw

def test_raw_streams_64k_blocks(tmp_path):
    data = (PING + PONG + bytes(range(256))) * 600  # ~160 KiB
    path = tmp_path / "bus.bin"
    path.write_bytes(data)
    capture, chunks, warnings = read_all(path)
    assert (capture.name, capture.format, capture.timing) == (str(path), "raw", NONE)
    assert [len(c.data) for c in chunks] == [65536, 65536, len(data) - 131072]
    assert b"".join(c.data for c in chunks) == data
    assert all(c.t_ns is None and c.channel == 0 for c in chunks)
    assert warnings == []


def test_raw_by_magic_whatever_the_suffix(tmp_path):
    path = tmp_path / "capture.dat"
    path.write_bytes(b"\xff\x00" + PING)
    capture, chunks, _ = read_all(path)
    assert capture.format == "raw"
    assert chunks == [Chunk(None, b"\xff\x00" + PING)]


def test_raw_by_suffix_without_a_header(tmp_path):
    path = tmp_path / "noise.raw"
    path.write_bytes(b"\x00\x01\x02")
    capture, chunks, _ = read_all(path)
    assert capture.format == "raw"
    assert chunks == [Chunk(None, b"\x00\x01\x02")]


def test_empty_file_is_raw_with_no_chunks(tmp_path):
    for name in ("empty.bin", "empty.pcapng", "empty"):
        path = tmp_path / name
        path.write_bytes(b"")
        capture, chunks, warnings = read_all(path)
        assert (capture.format, capture.timing, chunks, warnings) == ("raw", NONE, [], [])


# hex text

def test_hex_forms_timestamps_and_comments(tmp_path):
    path = tmp_path / "polling.txt"
    path.write_text(
        "# ping and answer, from the document\n"
        "\n"
        "0.001250 0x12 0x4c 0x01 0x01 0x00 0x60\n"
        "12.5: 05 1C 01 01 00 21   # plain, upper case\n"
        "3s 124c01010060\n"
        "1.5s 0x12,0x4C, 0x1\n"
        "   \n"
        "051c 0101 0021\n"
        "1700000000.123456789 ff\n"
        "7.0   # a timestamp alone is no chunk\n"
    )
    capture, chunks, warnings = read_all(path)
    assert (capture.format, capture.timing) == ("hex", ESTIMATED)
    assert chunks == [
        # a line's timestamp is its first byte's time
        Chunk(1_250_000, PING, start=True),
        Chunk(12_500_000_000, PONG, start=True),
        Chunk(3_000_000_000, PING, start=True),
        Chunk(1_500_000_000, b"\x12\x4c\x01", start=True),
        Chunk(None, PONG),
        Chunk(1_700_000_000_123_456_789, b"\xff", start=True),
    ]
    assert warnings == []


def test_hex_without_timestamps_has_no_timing(tmp_path):
    path = tmp_path / "frames.hex"
    path.write_bytes(b"\xef\xbb\xbf12 4c 01 01 00 60\r\n05 1c 01 01 00 21\r\n")
    capture, chunks, _ = read_all(path)
    assert (capture.format, capture.timing) == ("hex", NONE)
    assert chunks == [Chunk(None, PING), Chunk(None, PONG)]


def test_hex_by_magic_whatever_the_suffix(tmp_path):
    path = tmp_path / "frames.bin"
    path.write_text("0x12 0x4c 0x01 0x01 0x00 0x60\n")
    capture, chunks, _ = read_all(path)
    assert capture.format == "hex"
    assert chunks == [Chunk(None, PING)]


def test_hex_bad_token_skips_its_line_only(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("12 4c 01 01 00 60\n# fine\n05 1c 01 zz 00 21\n05 1c 01 01 00 21\n")
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(None, PING), Chunk(None, PONG)]
    assert warnings == [f"{path}:3: not a hex byte: 'zz'; line skipped"]


def test_hex_odd_bare_hex_and_bad_timestamp(tmp_path):
    path = tmp_path / "odd.txt"
    path.write_text("124c0\n12 4c\n1.2.3 05 1c\n0.5 01\n")
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(None, b"\x12\x4c"), Chunk(500_000_000, b"\x01", start=True)]
    assert warnings == [f"{path}:1: not a hex byte: '124c0'; line skipped",
                        f"{path}:3: bad timestamp '1.2.3': not a number of seconds; line skipped"]


def test_hex_bad_lines_warned_up_to_ten_then_counted(tmp_path):
    path = tmp_path / "log.txt"
    path.write_text("".join(f"junk{i} 12\n12 4c 01 01 00 60\n" for i in range(14)))
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(None, PING)] * 14
    assert warnings == [f"{path}:{2 * i + 1}: not a hex byte: 'junk{i}'; line skipped" for i in range(10)] + [
        f"{path}: ... and 4 more bad lines"]


OUT_OF_RANGE = "more than 2^63 ns (292 years) from 0"


@pytest.mark.parametrize(("stamp", "reason"), [
    ("0.0001e999000", OUT_OF_RANGE),  # once a hang: a million-digit integer
    ("1.0e999999", OUT_OF_RANGE),  # once decimal.Overflow
    ("1e99999999999999999999:", OUT_OF_RANGE),
    ("9223372036.854775808", OUT_OF_RANGE),
    ("-9223372036.854775809", OUT_OF_RANGE),
    ("nan:", "not a number of seconds"),
    ("-Infinitys", "not a number of seconds"),
    ("1_0.5", "not a number of seconds"),
    ("\u0661.\u0665", "not a number of seconds"),  # digits, but not ASCII ones
])
def test_hex_timestamp_out_of_range_or_no_number_skips_its_line(tmp_path, stamp, reason):
    path = tmp_path / "times.txt"
    path.write_text(f"{stamp} 12 4c 01 01 00 60\n0.5 05 1c 01 01 00 21\n", encoding="utf-8")
    _, chunks, warnings = run_with_timeout(lambda: read_all(path))
    assert chunks == [Chunk(500_000_000, PONG, start=True)]
    assert warnings == [f"{path}:1: bad timestamp {stamp!r}: {reason}; line skipped"]


def test_hex_timestamps_at_the_edges_of_the_range(tmp_path):
    path = tmp_path / "edges.txt"
    path.write_text("-0.5 01\n9223372036.854775807 02\n-9223372036.854775808 03\n1e-999999: 04\n"
                    "0.00000000049999999999999999999999999999 05\n2.50000000000000000000000000001e-9 06\n"
                    "0.0000000025 07\n" + "0." + "0" * 99_999 + "1e100000 08\n")
    _, chunks, warnings = run_with_timeout(lambda: read_all(path))
    assert [c.t_ns for c in chunks] == [-500_000_000, 2**63 - 1, -(2**63), 0, 0, 3, 2, 1_000_000_000]
    assert warnings == []


def test_hex_long_bad_token_is_quoted_short(tmp_path):
    path = tmp_path / "long.txt"
    path.write_text("12 4c\n" + "zz" * 10_000 + "\n" + "9" * 5000 + ".0 12\n")
    _, _, warnings = read_all(path)
    assert warnings == [f"{path}:2: not a hex byte: {'zz' * 20!r}...; line skipped",
                        f"{path}:3: bad timestamp {'9' * 40!r}...: {OUT_OF_RANGE}; line skipped"]


def test_hex_huge_exponent_through_the_command_line(tmp_path, cli):
    path = tmp_path / "times.txt"
    path.write_text("0.0001e999000 12 4c 01 01 00 60\n1.0e999999 12 4c 01 01 00 60\n0.5 12 4c 01 01 00 60\n")
    result = cli("decode", str(path), "--format", "jsonl")
    assert result.returncode == 0, result.stderr.decode()
    assert [json.loads(line)["t"] for line in result.stdout.splitlines() if b'"frame"' in line] == [0.5]
    assert result.stderr.decode().splitlines() == [
        f"servoshark: warning: {path}:1: bad timestamp '0.0001e999000': {OUT_OF_RANGE}; line skipped",
        f"servoshark: warning: {path}:2: bad timestamp '1.0e999999': {OUT_OF_RANGE}; line skipped"]


def test_saleae_huge_exponent_through_the_command_line(tmp_path, cli):
    path = tmp_path / "times.csv"
    path.write_text(SALEAE_HEADER + "uart,data,0.001,0,0x12\nuart,data,0.0001e999000,0,0x4c\n")
    line = one_error_line(cli("decode", str(path)))
    assert line == f"servoshark: error: {path}:3: bad start_time '0.0001e999000': {OUT_OF_RANGE}"


# Saleae Logic 2 CSV

SALEAE_HEADER = "name,type,start_time,duration,data\n"


def test_saleae_one_analyzer_every_data_form(tmp_path):
    path = tmp_path / "export.csv"
    path.write_bytes(
        b"\xef\xbb\xbf"
        b'name,type,start_time,duration,data,error\n'
        b'"Async Serial",data,0.000123,8.68e-05,0x12,\n'
        b'"Async Serial",data,0.000210,8.68e-05,0b01001100,\n'
        b'"Async Serial",data,1700000000.123456789,8.68e-05,1,\n'
        b'"Async Serial",error,2.5e-3,8.68e-05,0x01,framing\n'
        b'"Async Serial",error,0.003,8.68e-05,,framing\n'
        b'"Async Serial",data,0.004,8.68e-05,\'A\',\n'
        b'"Async Serial",data,0.005,8.68e-05,"\\n",\n'
        b'"Async Serial",data,0.006,8.68e-05,",",\n'
        b'"Async Serial",data,0.007,8.68e-05," ",\n'
        b'\n'
        b'"Async Serial",data,0.008,8.68e-05,255,\n'
    )
    capture, chunks, warnings = read_all(path)
    assert (capture.format, capture.timing) == ("saleae", EXACT)
    assert chunks == [
        Chunk(123_000, b"\x12"),
        Chunk(210_000, b"\x4c"),
        Chunk(1_700_000_000_123_456_789, b"\x01"),
        Chunk(2_500_000, b"\x01"),
        Chunk(4_000_000, b"A"),
        Chunk(5_000_000, b"\n"),
        Chunk(6_000_000, b","),
        Chunk(7_000_000, b" "),
        Chunk(8_000_000, b"\xff"),
    ]
    # the byte with a framing error is kept, and said once
    assert warnings == [f"{path}: 1 bytes were flagged with a framing or parity error; they are kept as read"]


def test_saleae_flagged_bytes_by_type_or_error_column_counted_once(tmp_path):
    path = tmp_path / "errors.csv"
    path.write_text(SALEAE_HEADER.replace("data\n", "data,error\n")
                    + "uart,data,0.001,0,0x12,\n"
                    + "uart,error,0.002,0,0x4c,\n"
                    + "uart,data,0.003,0,0x01,parity\n"
                    + "uart,framing_error,0.004,0,0x01,\n"
                    + "uart,data,0.005,0,0x00,\n")
    _, chunks, warnings = read_all(path)
    assert b"".join(c.data for c in chunks) == b"\x12\x4c\x01\x01\x00"
    assert warnings == [f"{path}: 3 bytes were flagged with a framing or parity error; they are kept as read"]


def test_saleae_columns_by_name_and_analyzers_numbered(tmp_path):
    rows = ["data,start_time,type,name"]
    rows += [f"0x12,{i / 1000},data,master" for i in range(3000)]  # the servo answers late
    rows += ["0x05,3.5,data,servo", "0x1c,3.6,data,master", "0x1c,3.7,data,servo"]
    path = tmp_path / "tap.csv"
    path.write_text("\n".join(rows) + "\n")
    capture, chunks, warnings = read_all(path)
    assert capture.format == "saleae"
    assert {c.channel for c in chunks[:3000]} == {1}
    assert chunks[3000:] == [Chunk(3_500_000_000, b"\x05", 2), Chunk(3_600_000_000, b"\x1c", 1),
                             Chunk(3_700_000_000, b"\x1c", 2)]
    assert warnings == []


@pytest.mark.parametrize(("row", "error"), [
    ('"Async Serial",data,0.002,8.68e-05,0x123', "data is not a byte: '0x123'"),
    ('"Async Serial",data,0.002,8.68e-05,AB', "data is not a byte: 'AB'"),
    ('"Async Serial",data,2023-01-01T00:00:00Z,8.68e-05,0x12',
     "start_time '2023-01-01T00:00:00Z' is an ISO 8601 time, the rows before it in seconds: "
     "one file holds one of the two"),
    ('"Async Serial",data,1e999999,8.68e-05,0x12', "bad start_time '1e999999': more than 2^63 ns (292 years) from 0"),
    ('"Async Serial",data,0.0001e999000,8.68e-05,0x12',
     "bad start_time '0.0001e999000': more than 2^63 ns (292 years) from 0"),
    ('"Async Serial",data,9223372036.854775808,8.68e-05,0x12', "bad start_time '9223372036.854775808': more than"),
    ('"Async Serial",data,NaN,8.68e-05,0x12', "bad start_time 'NaN': not a number of seconds"),
    ('"Async Serial",data,-inf,8.68e-05,0x12', "bad start_time '-inf': not a number of seconds"),
    ('"Async Serial",data,1_0.5,8.68e-05,0x12', "bad start_time '1_0.5': not a number of seconds"),
    ('"Async Serial",data,0.002,8.68e-05,' + "1" * 100,
     "data is not a byte: '" + "1" * 40 + "'..."),
    ('"Async Serial",data,0.002', "3 columns, the header has 5"),
])
def test_saleae_bad_row_after_the_rows_before_it(tmp_path, row, error):
    path = tmp_path / "bad.csv"
    path.write_text(SALEAE_HEADER + '"Async Serial",data,0.001,8.68e-05,0x12\n' + row + "\n")
    chunks, message = run_with_timeout(lambda: read_until_error(path))
    assert chunks == [Chunk(1_000_000, b"\x12")]
    assert message.startswith(f"{path}:3: {error}")


def test_saleae_negative_times_before_a_trigger(tmp_path):
    path = tmp_path / "trigger.csv"
    path.write_text(SALEAE_HEADER + "uart,data,-0.000002,0,0x12\nuart,data,-1e-9,0,0x4c\nuart,data,0,0,0x01\n")
    assert read_all(path)[1] == [Chunk(-2000, b"\x12"), Chunk(-1, b"\x4c"), Chunk(0, b"\x01")]


ISO_ROWS = [  # (start_time, ns since 1970)
    ("2024-07-06T21:54:02.105977600+00:00", 1_720_302_842_105_977_600),
    ("2024-07-06T23:54:02.105977601+02:00", 1_720_302_842_105_977_601),
    ("2024-07-06T16:24:02.1059776-05:30", 1_720_302_842_105_977_600),
    ("2024-07-06T21:54:02Z", 1_720_302_842_000_000_000),
    ("2024-07-06t21:54:02.000000001z", 1_720_302_842_000_000_001),
    ("2024-07-06 22:54:02.5+0100", 1_720_302_842_500_000_000),
    ("2024-07-06T20:54:02.25-01", 1_720_302_842_250_000_000),
    ("2024-07-06T21:54:02.1234567885Z", 1_720_302_842_123_456_788),  # half to even, as in seconds
    ("2024-07-06T21:54:02.12345678851Z", 1_720_302_842_123_456_789),
    ("1969-12-31T23:59:59.999999999Z", -1),
    ("2262-04-11T23:47:16.854775807Z", 2**63 - 1),
    ("1677-09-21T00:12:43.145224192Z", -(2**63)),
]


def test_saleae_iso_8601_times_exact_to_the_ns(tmp_path):
    path = tmp_path / "absolute.csv"
    path.write_text(SALEAE_HEADER + "".join(f'"Async Serial","data",{stamp},0.0009895,0x53\n'
                                            for stamp, _ in ISO_ROWS))
    capture, chunks, warnings = read_all(path)
    assert (capture.format, capture.timing, warnings) == ("saleae", EXACT, [])
    assert chunks == [Chunk(ns, b"S") for _, ns in ISO_ROWS]


@pytest.mark.parametrize(("stamp", "error"), [
    ("2024-07-06T21:54:02.105977600", "not an ISO 8601 time with a UTC offset"),
    ("2024-13-06T21:54:02Z", "month must be in 1..12"),
    ("2024-02-30T21:54:02Z", "day is out of range for month"),
    ("2024-07-06T24:00:00Z", "hour must be in 0..23"),
    ("2024-07-06T21:54:02+24:00", "a UTC offset is at most 23:59"),
    ("2262-04-11T23:47:16.854775808Z", "more than 2^63 ns (292 years) from 0"),
    ("1677-09-21T00:12:43.145224191Z", "more than 2^63 ns (292 years) from 0"),
    ("9999-12-31T23:59:59Z", "more than 2^63 ns (292 years) from 0"),
])
def test_saleae_bad_iso_8601_time(tmp_path, stamp, error):
    path = tmp_path / "absolute.csv"
    path.write_text(SALEAE_HEADER + f"uart,data,{ISO_ROWS[0][0]},0,0x12\nuart,data,{stamp},0,0x4c\n")
    chunks, message = read_until_error(path)
    assert chunks == [Chunk(ISO_ROWS[0][1], b"\x12")]
    assert message == f"{path}:3: bad start_time {stamp!r}: {error}"


def test_saleae_iso_then_seconds_is_an_error(tmp_path):
    path = tmp_path / "mixed.csv"
    path.write_text(SALEAE_HEADER + f"uart,data,{ISO_ROWS[0][0]},0,0x12\nuart,data,0.5,0,0x4c\n")
    chunks, message = read_until_error(path)
    assert chunks == [Chunk(ISO_ROWS[0][1], b"\x12")]
    assert message == (f"{path}:3: start_time '0.5' is in seconds, the rows before it an ISO 8601 time: "
                       "one file holds one of the two")


def test_saleae_iso_times_decode_through_the_command_line(tmp_path, cli):
    path = tmp_path / "absolute.csv"
    t = 1_720_302_842_105_977_600
    rows = [f'"Async Serial","data",2024-07-06T21:54:02.{(t + i * 989_500) % 10**9:09d}+00:00,0.0009895,0x{b:02X}'
            for i, b in enumerate(PING)]
    path.write_text(SALEAE_HEADER + "\n".join(rows) + "\n")
    result = cli("decode", str(path), "--format", "jsonl")
    assert result.returncode == 0, result.stderr.decode()
    frame = json.loads(result.stdout.splitlines()[0])
    assert (frame["cmd"], frame["t"], frame["t_end"]) == ("ping", t / 1e9, (t + 5 * 989_500) / 1e9)


def csv_at(tmp_path, baud, bits, name="rate.csv"):
    """A Saleae export of ping and its answer whose byte durations span `bits` bit times at `baud`."""
    duration = bits / baud
    rows = [f"uart,data,{i * 11 / baud:.9f},{duration:.9f},0x{b:02x}" for i, b in enumerate(PING + PONG)]
    path = tmp_path / name
    path.write_text(SALEAE_HEADER + "\n".join(rows) + "\n")
    return path


def test_saleae_baud_from_the_bundled_capture():
    # written with 9 bit times a byte at 1 Mbaud: within reach of the standard rate
    assert open_capture(str(ROOT / "captures" / "logic2.csv")).baud == 1_000_000


@pytest.mark.parametrize("bits", [9, 9.5, 10, 10.5])
def test_saleae_baud_rounds_to_a_standard_rate(tmp_path, bits):
    for baud in (9600, 57600, 115200, 250000):
        assert open_capture(str(csv_at(tmp_path, baud, bits))).baud == baud, baud


def test_saleae_baud_measured_when_no_standard_rate_is_close(tmp_path):
    assert open_capture(str(csv_at(tmp_path, 74880, 9.5))).baud == 74880
    assert open_capture(str(csv_at(tmp_path, 2_000_000, 9.5))).baud == 2_000_000


def test_saleae_baud_from_the_median_of_good_bytes(tmp_path):
    path = tmp_path / "glitchy.csv"
    rows = [f"uart,data,{i / 1000},{9.5 / 115200:.9f},0x12" for i in range(5)]
    rows += ["uart,data,1,0.5,0x00", "uart,error,2,0.000001,0x00", "uart,data,3,,0x00", "uart,data,4,0.1,"]
    path.write_text(SALEAE_HEADER + "\n".join(rows) + "\n")
    assert open_capture(str(path)).baud == 115200


def test_saleae_baud_none_without_durations(tmp_path):
    path = tmp_path / "no-duration.csv"
    path.write_text("name,type,start_time,data\nuart,data,0.1,0x12\n")
    assert open_capture(str(path)).baud is None
    zero = tmp_path / "zero.csv"
    zero.write_text(SALEAE_HEADER + "uart,data,0.1,0,0x12\n")
    assert open_capture(str(zero)).baud is None


def test_baud_is_none_for_every_other_format(tmp_path):
    for name in ("polling.pcapng", "noisy.bin", "document-examples.txt"):
        assert open_capture(str(ROOT / "captures" / name)).baud is None


def test_saleae_ascii_radix_lone_backslash_is_the_byte_0x5c(tmp_path):
    path = tmp_path / "ascii.csv"
    path.write_text(SALEAE_HEADER + "uart,data,0.001,0,\\\nuart,data,0.002,0,'\\'\nuart,data,0.003,0,\\\\\n")
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(1_000_000, b"\\"), Chunk(2_000_000, b"\\"), Chunk(3_000_000, b"\\")]
    assert warnings == []


def test_saleae_logic1_serial_export(tmp_path):
    path = tmp_path / "logic1.csv"
    path.write_text("Time [s],Value,Parity Error,Framing Error\n"
                    "0.000100000000000,0x12,,\n"
                    "0.000110000000000,0x4C,,\n"
                    "0.000120000000000,0x01,,Error\n")
    capture, chunks, warnings = read_all(path)
    assert (capture.format, capture.timing, capture.baud) == ("saleae", EXACT, None)
    assert chunks == [Chunk(100_000, b"\x12"), Chunk(110_000, b"\x4c"), Chunk(120_000, b"\x01")]
    assert warnings == [f"{path}: 1 bytes were flagged with a framing or parity error; they are kept as read"]


@pytest.mark.parametrize("header", ["Time [s],Analyzer Name,Decoded Protocol Result",
                                    "Time[s], Analyzer Name, Decoded Protocol Result"])
def test_saleae_logic1_decoded_protocol_results(tmp_path, cli, header):
    path = tmp_path / "logic1.csv"
    rows = [f"0.{i + 1:04d},Async Serial,0x{b:02X}" for i, b in enumerate(PING + PONG)]
    rows[-1] += " (framing error)"
    path.write_text("\n".join([header, *rows, "0.0020,Tap,0x12"]) + "\n")
    _, chunks, warnings = read_all(path)
    assert b"".join(c.data for c in chunks) == PING + PONG + b"\x12"
    assert [c.t_ns for c in chunks] == [*range(100_000, 1_300_000, 100_000), 2_000_000]
    assert {c.channel for c in chunks[:-1]} == {1} and chunks[-1].channel == 2  # two analyzers, two channels
    assert warnings == [f"{path}: 1 bytes were flagged with a framing or parity error; they are kept as read"]
    got = cli("decode", str(path), "--format", "jsonl")
    records = [json.loads(x) for x in got.stdout.splitlines()]
    assert got.returncode == 0 and [(r["dir"], r["cmd"]) for r in records if r["type"] == "frame"] == [
        ("command", "ping"), ("response", "ping")]


def test_saleae_suffix_without_header(tmp_path):
    path = tmp_path / "other.csv"
    path.write_text("Time [s],Channel 0\n0.0,1\n")
    with pytest.raises(CaptureError, match="other.csv: not a Saleae CSV export"):
        open_capture(str(path))


# pcapng written by PcapngWriter

def test_pcapng_writer_round_trip(tmp_path):
    sent = [  # several interfaces: channels 1, 2, 3
        Chunk(1_700_000_000_123_456_789, PING, 2),
        Chunk(1_700_000_000_124_000_000, PONG, 3),
        Chunk(5, b"\x12", 1),
        Chunk(6, b"", 2),
        *(Chunk(10 + n, bytes(range(n)), 1) for n in range(1, 9)),  # every padding
    ]
    path = tmp_path / "record.pcapng"
    with PcapngWriter(open(path, "wb"), ["bus", "master", "servo"]) as writer:
        for chunk in sent:
            writer.write(chunk)
        writer.flush()
    capture, chunks, warnings = read_all(path)
    assert (capture.format, capture.timing) == ("pcapng", EXACT)  # no read's bounds: the stamps are the bytes' times
    assert chunks == sent
    assert warnings == []


def test_pcapng_writer_time_none_is_zero_and_channel_checked(tmp_path):
    stream = io.BytesIO()
    writer = PcapngWriter(stream)
    writer.write(Chunk(None, PING))
    with pytest.raises(ValueError, match="channel 1 has no interface"):
        writer.write(Chunk(1, PING, 1))
    path = tmp_path / "w.pcapng"
    path.write_bytes(stream.getvalue())
    assert read_all(path)[1] == [Chunk(0, PING)]
    tap = PcapngWriter(io.BytesIO(), ["master", "servo"])
    for channel in (0, 3):  # a tap has channels 1 and 2 only
        with pytest.raises(ValueError, match=f"channel {channel} has no interface"):
            tap.write(Chunk(1, PING, channel))


def test_pcapng_tap_writes_interface_id_channel_minus_one(tmp_path):
    stream = io.BytesIO()
    writer = PcapngWriter(stream, ["/dev/ttyUSB0", "/dev/ttyUSB1"])
    writer.write(Chunk(1, PING, 1))
    writer.write(Chunk(2, PONG, 2))
    data = stream.getvalue()
    names, ids, pos = [], [], 0
    while pos < len(data):
        btype, length = struct.unpack_from("<II", data, pos)
        if btype == 1:
            code, size = struct.unpack_from("<HH", data, pos + 16)
            names.append((code, data[pos + 20 : pos + 20 + size]))
        elif btype == 6:
            ids.append(struct.unpack_from("<I", data, pos + 8)[0])
        pos += length
    assert names == [(2, b"/dev/ttyUSB0"), (2, b"/dev/ttyUSB1")] and ids == [0, 1]
    path = tmp_path / "tap.pcapng"
    path.write_bytes(data)
    assert read_all(path)[1] == [Chunk(1, PING, 1), Chunk(2, PONG, 2)]


def test_pcapng_cut_at_any_byte(tmp_path):
    stream = io.BytesIO()
    writer = PcapngWriter(stream, ["bus", "servo"])
    sent = [Chunk(1000 * n, PING[: n + 1], n % 2 + 1) for n in range(5)]
    for chunk in sent:
        writer.write(chunk)
    data = stream.getvalue()
    blocks = []  # (start, end, is a packet) of every block, walked with the lengths
    while (start := blocks[-1][1] if blocks else 0) < len(data):
        btype, length = struct.unpack_from("<II", data, start)
        blocks.append((start, start + length, btype == 6))
    path = tmp_path / "cut.pcapng"
    for cut in range(4, len(data) + 1):  # fewer than 4 bytes is no pcapng at all
        path.write_bytes(data[:cut])
        _, chunks, warnings = read_all(path)
        whole = sum(1 for _, end, packet in blocks if packet and end <= cut)
        assert chunks == sent[:whole], cut
        inside = [start for start, end, _ in blocks if start < cut < end]
        if inside:
            assert warnings == [f"{path}: cut off in the middle of a block at byte {inside[0]}; "
                                f"decoded the {whole} packet{'' if whole == 1 else 's'} before it"], cut
        else:
            assert warnings == [], cut


@pytest.mark.parametrize("damage", ["length not a multiple of 4", "length too small", "trailing length"])
def test_pcapng_broken_block_framing(tmp_path, damage):
    good = shb() + idb() + epb("<", 0, 1, PING)
    bad = bytearray(epb("<", 0, 2, PONG))
    if damage == "length not a multiple of 4":
        bad[4:8] = struct.pack("<I", len(bad) - 2)
    elif damage == "length too small":
        bad[4:8] = struct.pack("<I", 8)
    else:
        bad[-4:] = struct.pack("<I", len(bad) + 4)
    path = tmp_path / "broken.pcapng"
    path.write_bytes(good + bytes(bad) + epb("<", 0, 3, PING))
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(1000, PING)]
    assert warnings == [f"{path}: cut off in the middle of a block at byte {len(good)}; "
                        "decoded the 1 packet before it"]


def test_pcapng_truncated_last_block_is_cut_off(tmp_path):
    good = shb() + idb() + epb("<", 0, 1, PING)
    path = tmp_path / "short.pcapng"
    path.write_bytes(good + epb("<", 0, 2, PONG)[:-1])
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(1000, PING)]
    assert warnings == [f"{path}: cut off in the middle of a block at byte {len(good)}; "
                        "decoded the 1 packet before it"]


def _captured_too_long():
    bad = bytearray(epb("<", 0, 2, PONG))
    bad[20:24] = struct.pack("<I", 200)  # the captured length, beyond the block's 8 bytes of data
    return bytes(bad)


# (blocks before the bad one, the bad one, blocks after, packets read, the reason)
_BAD_BLOCKS = {
    "undescribed interface": (
        idb(), epb("<", 3, 2, PONG) * 2, epb("<", 0, 5, PING), [Chunk(5000, PING, 0)],
        "packet at byte {at} is on interface 3, which no interface block describes; skipped"),
    "simple packet first": (
        b"", spb("<", PONG) * 2, idb() + epb("<", 0, 5, PING), [Chunk(5000, PING, 0)],
        "simple packet at byte {at} comes before any interface block; skipped"),
    "short interface block": (  # its packets go with it; the next interface keeps id 1
        b"", block("<", 1, b"\x93\x00"), idb() + epb("<", 0, 4, PONG) + epb("<", 1, 5, PING),
        [Chunk(5000, PING, 2)],
        "interface block at byte {at} is too short (16 bytes); skipped, and the packets of interface 0 with it"),
    "captured too long": (
        idb(), _captured_too_long(), epb("<", 0, 5, PING), [Chunk(5000, PING, 0)],
        "packet at byte {at} says it captured 200 bytes, but its block holds 8; skipped"),
    "short packet block": (
        idb(), block("<", 6, bytes(8)), epb("<", 0, 5, PING), [Chunk(5000, PING, 0)],
        "block at byte {at} is too short for its fields; skipped"),
}


@pytest.mark.parametrize("case", list(_BAD_BLOCKS))
def test_pcapng_bad_whole_block_is_skipped_and_reading_goes_on(tmp_path, case):
    before, bad, after, expected, reason = _BAD_BLOCKS[case]
    path = tmp_path / "bad.pcapng"
    path.write_bytes(shb() + before + bad + after)
    _, chunks, warnings = read_all(path)
    assert chunks == expected
    # once: a second packet on the same missing interface is skipped without a word
    assert warnings == [f"{path}: " + reason.format(at=len(shb() + before))]


def test_pcapng_one_interface_is_channel_0_several_from_1(tmp_path):
    path = tmp_path / "channels.pcapng"
    path.write_bytes(shb() + idb() + epb("<", 0, 1, PING)
                     + shb() + idb() + idb() + epb("<", 0, 2, PING) + epb("<", 1, 3, PONG))
    _, chunks, warnings = read_all(path)
    assert [c.channel for c in chunks] == [0, 1, 2] and warnings == []


def test_pcapng_interface_after_packets_keeps_channel_0(tmp_path):
    path = tmp_path / "late.pcapng"
    late = len(shb() + idb() + epb("<", 0, 1, PING))
    path.write_bytes(shb() + idb() + epb("<", 0, 1, PING) + idb() + epb("<", 1, 2, PONG) + epb("<", 0, 3, PING))
    _, chunks, warnings = read_all(path)
    assert [c.channel for c in chunks] == [0, 2, 0]
    assert warnings == [f"{path}: interface block at byte {late} comes after packets of interface 0: "
                        "that stays channel 0, interface i is channel i + 1"]


# pcapng built by hand

def test_pcapng_big_endian_ms_resolution_and_offset(tmp_path):
    path = tmp_path / "be.pcapng"
    path.write_bytes(
        shb(">")
        + idb(">", 147, (9, b"\x03"), (14, struct.pack(">q", 100)))
        + epb(">", 0, 5, PING)
        + epb(">", 0, (1 << 32) + 7, PONG)
    )
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(100_005_000_000, PING), Chunk(100_000_000_000 + ((1 << 32) + 7) * 1_000_000, PONG)]
    assert warnings == []


def test_pcapng_power_of_two_and_default_resolution(tmp_path):
    path = tmp_path / "res.pcapng"
    path.write_bytes(
        shb()
        + idb("<", 147, (2, b"bus\x00"), (9, b"\x8a"))  # 2^-10 s
        + idb("<", 147)  # no if_tsresol: microseconds
        + epb("<", 0, 1024, PING)
        + epb("<", 0, 1, PING)
        + epb("<", 1, 7, PONG)
    )
    _, chunks, _ = read_all(path)
    assert chunks == [Chunk(1_000_000_000, PING, 1), Chunk(976_563, PING, 1), Chunk(7_000, PONG, 2)]


def test_pcapng_sections_restart_interfaces_and_byte_order(tmp_path):
    path = tmp_path / "sections.pcapng"
    path.write_bytes(
        shb("<") + idb("<", 147, (9, b"\x09")) + epb("<", 0, 42, PING)
        + shb(">") + idb(">", 147, (9, b"\x00")) + epb(">", 0, 2, PONG)
    )
    _, chunks, _ = read_all(path)
    assert chunks == [Chunk(42, PING), Chunk(2_000_000_000, PONG)]


def test_pcapng_simple_packets_and_skipped_blocks(tmp_path):
    nrb = block("<", 4, struct.pack("<HH", 0, 0))
    isb = block("<", 5, struct.pack("<III", 0, 0, 0))
    custom = block("<", 0x00000BAD, struct.pack("<I", 32473) + b"anything")
    unknown = block("<", 0x12345678, b"\x12\x4c\x05\x1c")
    path = tmp_path / "spb.pcapng"
    path.write_bytes(shb() + idb() + nrb + spb("<", PING + b"\x00") + isb + custom + unknown
                     + epb("<", 0, 9, PONG))
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(None, PING + b"\x00"), Chunk(9_000, PONG)]
    assert warnings == []


def test_pcapng_upper_pdu_tags(tmp_path):
    tags = (struct.pack(">HH", 12, 12) + b"servoshark\x00\x00"  # dissector name, padded
            + struct.pack(">HH", 0x9999, 3) + b"abc"  # an unknown tag, odd length
            + struct.pack(">HH", 0, 0))
    broken = struct.pack(">HH", 12, 40) + b"short"
    path = tmp_path / "upper.pcapng"
    first = shb() + idb("<", 252, (9, b"\x09"))
    path.write_bytes(first + epb("<", 0, 1, tags + PING) + epb("<", 0, 2, broken) + epb("<", 0, 3, tags + PONG))
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(1, PING), Chunk(3, PONG)]
    second = len(first) + len(epb("<", 0, 1, tags + PING))
    assert warnings == [f"{path}: the packet at byte {second} has broken exported-PDU tags, skipped"]


def test_pcapng_other_link_type_warned_once_and_skipped(tmp_path):
    path = tmp_path / "mixed.pcapng"
    path.write_bytes(
        shb() + idb("<", 147) + idb("<", 1)
        + epb("<", 1, 1, b"ethernet") + epb("<", 0, 2, PING) + epb("<", 1, 3, b"more") + epb("<", 0, 4, PONG)
    )
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(2_000, PING, 1), Chunk(4_000, PONG, 1)]
    assert warnings == [f"{path}: pcapng interface 1 has link type 1 (ETHERNET), skipped: {READ_LINKTYPES}"]


@pytest.mark.parametrize("linktype, label", [(1, "ETHERNET"), (148, "USER1"), (162, "USER15")])
def test_a_pcapng_of_no_link_type_read_here_is_one_error_line_naming_it(cli, tmp_path, linktype, label):
    path = tmp_path / "other.pcapng"
    path.write_bytes(shb() + idb("<", linktype) + epb("<", 0, 1, PING) + epb("<", 0, 2, PONG))
    for command in ("decode", "check", "stats"):
        line = one_error_line(cli(command, str(path)))
        assert f"interface 0 has link type {linktype} ({label})" in line and "147 (USER0)" in line, line


def test_a_pcapng_of_tshark_made_with_another_link_type_is_one_error_line(cli, tmp_path):
    if shutil.which("editcap") is None:
        pytest.skip("editcap is not installed")
    path = tmp_path / "ether.pcapng"
    subprocess.run(["editcap", "-T", "ether", "captures/polling.pcapng", str(path)], check=True, cwd=ROOT)
    assert "link type 1 (ETHERNET)" in one_error_line(cli("decode", str(path)))


def test_pcapng_pcap_suffix_and_magic_without_suffix(tmp_path):
    content = shb() + idb() + epb("<", 0, 1, PING)
    for name in ("bus.pcap", "bus.capture"):
        path = tmp_path / name
        path.write_bytes(content)
        capture, chunks, _ = read_all(path)
        assert capture.format == "pcapng" and chunks == [Chunk(1000, PING)]


@pytest.mark.parametrize(("tsresol", "ticks", "ns"), [
    (0x00, 9_223_372_036, 9_223_372_036_000_000_000),  # seconds
    (0x80, 5, 5_000_000_000),  # 2^0: seconds too
    (0x09, 2**63 - 1, 2**63 - 1),  # ns, the last that fits
    (0x0A, 12_345_678_901, 1_234_567_890),  # 10^-10: finer than 1 ns, rounded
    (0x13, 10**19 + 6 * 10**9, 1_000_000_001),  # 10^-19
    (0x7F, 2**64 - 1, 0),  # 10^-127
    (0x80 | 30, 2**30 + 1, 1_000_000_001),
    (0x80 | 63, 2**64 - 1, 2_000_000_000),
    (0x80 | 64, 2**64 - 1, 1_000_000_000),
    (0x80 | 127, 2**64 - 1, 0),
])
def test_pcapng_tsresol_edges_exact(tmp_path, tsresol, ticks, ns):
    path = tmp_path / "res.pcapng"
    path.write_bytes(shb() + idb("<", 147, (9, bytes([tsresol]))) + epb("<", 0, ticks, PING))
    _, chunks, warnings = read_all(path)
    assert (chunks, warnings) == ([Chunk(ns, PING)], [])


@pytest.mark.parametrize(("options", "ticks"), [
    ([(9, b"\x00")], 9_223_372_037),  # seconds: past 2^63 ns
    ([(9, b"\x09")], 2**64 - 1),  # ns
    ([(9, b"\x80")], 2**64 - 1),
    ([(14, struct.pack("<q", 2**62))], 1),  # if_tsoffset
    ([(14, struct.pack("<q", -(2**62)))], 1),
])
def test_pcapng_time_out_of_range_skips_the_packet(tmp_path, options, ticks):
    path = tmp_path / "far.pcapng"
    head = shb() + idb("<", 147, *options) + idb("<", 147)
    path.write_bytes(head + epb("<", 0, ticks, PING) + epb("<", 1, 7, PONG) + epb("<", 0, ticks, PING))
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(7_000, PONG, 2)]
    assert warnings == [f"{path}: packet at byte {len(head)} has a time {OUT_OF_RANGE}; skipped, "
                        "with any more such packets of interface 0"]


def test_pcapng_negative_offset_gives_times_before_1970(tmp_path):
    path = tmp_path / "old.pcapng"
    path.write_bytes(shb() + idb("<", 147, (14, struct.pack("<q", -10))) + epb("<", 0, 1, PING))
    assert read_all(path)[1] == [Chunk(-10_000_000_000 + 1_000, PING)]


def _shb_with(**change):
    data = bytearray(shb())
    if "magic" in change:
        data[8:12] = change["magic"]
    if "length" in change:
        data[4:8] = struct.pack("<I", change["length"])
    if "trailer" in change:
        data[-4:] = struct.pack("<I", change["trailer"])
    if "version" in change:
        data[12:14] = struct.pack("<H", change["version"])
    return bytes(data)


@pytest.mark.parametrize(("header", "error"), [
    (_shb_with(magic=b"\x00\x00\x00\x00"), "not a pcapng file: its section header has no byte-order magic"),
    (_shb_with(length=24), "not a pcapng file: its section header says it is 24 bytes long"),
    (_shb_with(length=30), "not a pcapng file: its section header says it is 30 bytes long"),
    (_shb_with(length=2**31), f"not a pcapng file: its section header says it is {2**31} bytes long"),
    (_shb_with(trailer=32), "not a pcapng file: its section header ends with the length 32, not 28"),
    (_shb_with(version=2), "pcapng version 2 is not supported (only 1)"),
], ids=["byte-order magic", "too short", "not whole words", "too long", "trailing length", "version"])
def test_pcapng_magic_without_a_valid_section_header_is_an_error(tmp_path, cli, header, error):
    path = tmp_path / "bad.pcapng"
    path.write_bytes(header + idb() + epb("<", 0, 1, PING))
    with pytest.raises(CaptureError) as info:
        open_capture(str(path))
    assert str(info.value) == f"{path}: {error}"
    if "magic" in error:  # and on the command line: exit 2, not "0 packets"
        assert one_error_line(cli("decode", str(path))) == f"servoshark: error: {path}: {error}"


def test_pcapng_suffix_on_another_file(tmp_path):
    path = tmp_path / "fake.pcapng"
    path.write_bytes(b"\x00\x00\x00\x00" + PING)  # a header inside, but no SHB
    with pytest.raises(CaptureError) as info:
        open_capture(str(path))
    assert str(info.value) == f"{path}: not a pcapng file"


def classic(order, magic, per_second, records, linktype=147):
    """A classic pcap: its header, then (seconds, fraction, data, original length or None) records."""
    out = struct.pack(order + "IHHiIII", magic, 2, 4, 0, 0, 65535, linktype)
    for seconds, fraction, data, original in records:
        out += struct.pack(order + "IIII", seconds, fraction, len(data), original or len(data)) + data
    return out


@pytest.mark.parametrize("order", ["<", ">"])
@pytest.mark.parametrize("magic, per_second", [(0xA1B2C3D4, 10**6), (0xA1B23C4D, 10**9)])
def test_classic_pcap_is_read_in_either_byte_order_and_resolution(tmp_path, order, magic, per_second):
    for name in ("old.pcap", "old.dat"):  # by its magic, whatever its name
        path = tmp_path / name
        path.write_bytes(classic(order, magic, per_second, [(3, 5, PING, None), (3, per_second - 1, PONG, None)]))
        capture, chunks, warnings = read_all(path)
        assert (capture.format, capture.timing, warnings) == ("pcapng", EXACT, [])
        scale = 10**9 // per_second
        assert chunks == [Chunk(3 * 10**9 + 5 * scale, PING), Chunk(4 * 10**9 - scale, PONG)]


def test_classic_pcap_of_tshark_decodes_as_its_pcapng(cli, tmp_path):
    if shutil.which("editcap") is None:
        pytest.skip("editcap is not installed")
    path = tmp_path / "ns.pcap"
    subprocess.run(["editcap", "-F", "nseclibpcap", "captures/polling.pcapng", str(path)], check=True, cwd=ROOT)
    got = cli("decode", str(path), "--format", "jsonl")
    assert got.returncode == 0 and got.stderr == b"", got.stderr
    assert got.stdout == cli("decode", "captures/polling.pcapng", "--format", "jsonl").stdout


def test_classic_pcap_of_another_link_type_is_one_error_line(cli, tmp_path):
    path = tmp_path / "ether.pcap"
    path.write_bytes(classic("<", 0xA1B2C3D4, 10**6, [(1, 0, PING, None)], linktype=1))
    line = one_error_line(cli("decode", str(path)))
    assert line == f"servoshark: error: {path}: the pcap file has link type 1 (ETHERNET): {READ_LINKTYPES}"


def test_classic_pcap_cut_off_decodes_up_to_the_cut(tmp_path):
    path = tmp_path / "cut.pcap"
    path.write_bytes(classic("<", 0xA1B2C3D4, 10**6, [(1, 0, PING, None), (2, 0, PONG, None)])[:-3])
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(10**9, PING)]
    assert warnings == [f"{path}: cut off in the middle of a packet at byte 46; decoded the 1 packet before it"]


# registry

def test_formats_list():
    assert [name for name, _ in formats()] == ["raw", "hex", "pcapng", "saleae", "mcap"]
    assert all(description and "\n" not in description for _, description in formats())


# What the content is, and what open_capture makes of it under each suffix.
CONTENTS = {
    "pcapng": shb() + idb() + epb("<", 0, 1, PING),
    "saleae": (SALEAE_HEADER + "uart,data,0.5,0,0x12\n").encode(),
    "hex": b"12 4c 01 01 00 60\n",
    "binary": b"\xff\x00" + PING + PONG,
    "binary, no header": b"\x00\x01\x02\x03\xff",
    "text": b"hello world\n",
}
SUFFIXES = ["", ".dat", ".bin", ".raw", ".txt", ".hex", ".csv", ".pcapng", ".pcap"]
_UNKNOWN = "error: not a capture of any known format"


def _expected(content: str, suffix: str) -> str:
    """A format name, or "error: ..." for what the error starts with."""
    if content in ("pcapng", "saleae", "hex"):
        return content  # content before suffix
    if suffix in (".pcapng", ".pcap"):
        return "error: not a pcapng file"
    if content == "text":
        # named as hex text, and not one hex byte in it
        return {".txt": "error: no bytes read", ".hex": "error: no bytes read",
                ".csv": "error: not a Saleae CSV export", ".bin": "raw", ".raw": "raw"}.get(suffix, _UNKNOWN)
    # binary: raw under any other suffix, a text format's too; with no suffix only when a header shows it
    return "raw" if suffix not in ("", ".dat") or content == "binary" else _UNKNOWN


@pytest.mark.parametrize("suffix", SUFFIXES)
@pytest.mark.parametrize("content", list(CONTENTS))
def test_content_before_suffix(tmp_path, content, suffix):
    path = tmp_path / f"capture{suffix}"
    path.write_bytes(CONTENTS[content])
    expected = _expected(content, suffix)
    if expected.startswith("error: "):
        with pytest.raises(CaptureError) as info:
            read_all(path)
        assert str(info.value).startswith(f"{path}: {expected.removeprefix('error: ')}")
        return
    capture, chunks, _ = read_all(path)
    assert capture.format == expected
    if expected == "raw":
        assert b"".join(c.data for c in chunks) == CONTENTS[content]


def test_binary_capture_named_txt_decodes_as_raw_on_the_command_line(tmp_path, cli):
    path = tmp_path / "capture.txt"
    path.write_bytes(PING)
    result = cli("decode", str(path), "--format", "jsonl")
    assert result.returncode == 0 and result.stderr == b""
    assert json.loads(result.stdout.splitlines()[0])["raw"] == PING.hex()


def test_saleae_sniffed_before_hex_and_suffix(tmp_path):
    path = tmp_path / "export.txt"
    path.write_text(SALEAE_HEADER + "uart,data,0.5,8.68e-05,0x12\n")
    capture, chunks, _ = read_all(path)
    assert capture.format == "saleae" and chunks == [Chunk(500_000_000, b"\x12")]


def test_missing_file(tmp_path):
    path = tmp_path / "capture.bin"
    with pytest.raises(CaptureError) as info:
        open_capture(str(path))
    assert str(info.value) == f"{path}: no such file"


def test_directory(tmp_path):
    with pytest.raises(CaptureError) as info:
        open_capture(str(tmp_path))
    assert str(info.value) == f"{tmp_path}: is a directory"


def test_unknown_format(tmp_path):
    path = tmp_path / "x.foo"
    path.write_text("hello\n")
    with pytest.raises(CaptureError) as info:
        open_capture(str(path))
    assert str(info.value) == f"{path}: not a capture of any known format (raw, hex, pcapng, saleae, mcap)"


def test_stdin_bytesio(monkeypatch):
    monkeypatch.setattr(sys, "stdin", SimpleNamespace(buffer=io.BytesIO(b"0.5 12 4c 01 01 00 60\n")))
    capture = open_capture("-")
    assert (capture.name, capture.format, capture.timing) == ("-", "hex", ESTIMATED)
    assert list(capture.chunks) == [Chunk(500_000_000, PING, start=True)]


def test_stdin_unknown_format(monkeypatch):
    monkeypatch.setattr(sys, "stdin", SimpleNamespace(buffer=io.BytesIO(b"hello\n")))
    with pytest.raises(CaptureError, match=r"^<stdin>: not a capture of any known format"):
        open_capture("-")


def run_with_timeout(function, seconds=10):
    """Run function in a thread; fail instead of hanging when it blocks."""
    result: list = []
    thread = threading.Thread(target=lambda: result.append(function()), daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), "blocked"
    return result[0]


def test_stdin_pipe_is_streamed(monkeypatch):
    """A live pipe: the first packet comes out before the writer is done."""
    head = io.BytesIO()
    writer = PcapngWriter(head)
    writer.write(Chunk(1, PING))
    read_end, write_end = os.pipe()
    os.write(write_end, head.getvalue())
    pipe = open(read_end, "rb")
    monkeypatch.setattr(sys, "stdin", SimpleNamespace(buffer=pipe))
    try:
        capture = run_with_timeout(lambda: open_capture("-"))
        assert capture.format == "pcapng"
        assert run_with_timeout(lambda: next(capture.chunks)) == Chunk(1, PING)
        os.write(write_end, epb("<", 0, 2, PONG))
        os.close(write_end)
        assert run_with_timeout(lambda: list(capture.chunks)) == [Chunk(2, PONG)]
    finally:
        pipe.close()


def test_stdin_pipe_saleae_cannot_scan_ahead(monkeypatch):
    read_end, write_end = os.pipe()
    os.write(write_end, (SALEAE_HEADER + "tx,data,0.1,0,0x12\nrx,data,0.2,0,0x05\n").encode())
    os.close(write_end)
    with open(read_end, "rb") as pipe:
        monkeypatch.setattr(sys, "stdin", SimpleNamespace(buffer=pipe))
        warnings: list[str] = []
        capture = open_capture("-", warn=warnings.append)
        assert list(capture.chunks) == [Chunk(100_000_000, b"\x12", 0), Chunk(200_000_000, b"\x05", 2)]
    assert warnings == ["<stdin>:3: a second analyzer 'rx' in a stream that cannot be scanned ahead: "
                        "it is channel 2, the first stays channel 0"]


def test_stdin_pipe_saleae_second_analyzer_named_short(monkeypatch):
    read_end, write_end = os.pipe()
    long = "x" * 2000
    os.write(write_end, (SALEAE_HEADER + f"tx,data,0.1,0,0x12\n{long},data,0.2,0,0x05\n").encode())
    os.close(write_end)
    with open(read_end, "rb") as pipe:
        monkeypatch.setattr(sys, "stdin", SimpleNamespace(buffer=pipe))
        warnings: list[str] = []
        list(open_capture("-", warn=warnings.append).chunks)
    assert warnings == [f"<stdin>:3: a second analyzer {'x' * 40!r}... in a stream that cannot be scanned ahead: "
                        "it is channel 2, the first stays channel 0"]


def test_stdin_pipe_saleae_later_analyzers_numbered_as_in_a_file(monkeypatch):
    # the k-th analyzer is channel k, as when the file can be scanned; only the first, already out, stays 0
    read_end, write_end = os.pipe()
    rows = "tx,data,0.1,0,0x12\nrx,data,0.2,0,0x05\nthird,data,0.3,0,0x01\ntx,data,0.4,0,0x4c\n"
    os.write(write_end, (SALEAE_HEADER + rows).encode())
    os.close(write_end)
    with open(read_end, "rb") as pipe:
        monkeypatch.setattr(sys, "stdin", SimpleNamespace(buffer=pipe))
        warnings: list[str] = []
        capture = open_capture("-", warn=warnings.append)
        assert [c.channel for c in capture.chunks] == [0, 2, 3, 0]
    assert len(warnings) == 1


def test_capture_close_before_reading(tmp_path):
    path = tmp_path / "bus.bin"
    path.write_bytes(PING)
    with open_capture(str(path)) as capture:
        assert capture.format == "raw"


# Wireshark's own tools, when installed

@pytest.mark.skipif(shutil.which("tshark") is None, reason="tshark is not installed")
def test_tshark_reads_pcapng_writer_output(tmp_path):
    sent = [Chunk(1_700_000_000_123_456_789, PING, 1), Chunk(1_700_000_000_125_000_001, PONG, 2),
            Chunk(1_700_000_001_000_000_000, bytes(range(7)), 1)]
    path = tmp_path / "record.pcapng"
    with PcapngWriter(open(path, "wb"), ["master", "servo"]) as writer:
        for chunk in sent:
            writer.write(chunk)
    out = subprocess.run(
        ["tshark", "-r", str(path), "-T", "fields", "-e", "frame.time_epoch", "-e", "frame.interface_id",
         "-e", "data"],
        capture_output=True, text=True, check=True,
    ).stdout
    rows = [line.split("\t") for line in out.splitlines()]
    # a tap's channels 1 and 2 are interfaces 0 and 1
    assert rows == [[f"{c.t_ns // 10**9}.{c.t_ns % 10**9:09d}", str(c.channel - 1), c.data.hex()] for c in sent]


@pytest.mark.skipif(shutil.which("text2pcap") is None or shutil.which("tshark") is None,
                    reason="text2pcap and tshark are not installed")
def test_text2pcap_output_matches_tshark(tmp_path):
    dump = tmp_path / "dump.txt"
    dump.write_text("0000  12 4c 01 01 00 60\n\n0000  05 1c 01 01 00 21\n\n0000  05\n")
    path = tmp_path / "t2p.pcapng"
    subprocess.run(["text2pcap", "-q", "-l", "147", "-n", str(dump), str(path)],
                   check=True, capture_output=True)
    out = subprocess.run(["tshark", "-r", str(path), "-T", "fields", "-e", "frame.time_epoch", "-e", "data"],
                         capture_output=True, text=True, check=True).stdout
    expected = []
    for line in out.splitlines():
        epoch, data = line.split("\t")
        seconds, fraction = epoch.split(".")
        expected.append(Chunk(int(seconds) * 10**9 + int(fraction.ljust(9, "0")), bytes.fromhex(data)))
    capture, chunks, warnings = read_all(path)
    assert capture.format == "pcapng"
    assert [c.data for c in chunks] == [PING, PONG, b"\x05"]
    assert chunks == expected
    assert warnings == []


# packets cut by the capture tool's snaplen

BUS_FAULTS = ("frame.truncated", "resp.collision", "resp.missing", "bus.junk", "frame.checksum")


def assert_cut_is_the_tools(result):
    """A check of a capture cut by its snaplen: a warning that says so, and no bus fault made of the cut."""
    err, out = result.stderr.decode(), result.stdout.decode()
    assert result.returncode == 0, err
    assert "cut by the capture tool (its snaplen)" in err and "Traceback" not in err, err
    assert not any(rule in out for rule in BUS_FAULTS), out


def test_a_committed_capture_cut_by_snaplen_has_no_bus_fault(cli):
    # tests/fixtures/polling-snaplen10.pcapng is `editcap -s 10 captures/polling.pcapng`
    assert_cut_is_the_tools(cli("check", "tests/fixtures/polling-snaplen10.pcapng"))


@pytest.mark.parametrize("kind", ["pcapng", "pcap"])
def test_a_capture_cut_by_editcap_snaplen_has_no_bus_fault(cli, tmp_path, kind):
    if shutil.which("editcap") is None:
        pytest.skip("editcap is not installed")
    path = tmp_path / f"snap.{kind}"
    subprocess.run(["editcap", "-F", kind, "-s", "10", "captures/polling.pcapng", str(path)], check=True, cwd=ROOT)
    assert_cut_is_the_tools(cli("check", str(path)))


def test_a_cut_packet_ends_the_reading_where_it_is(tmp_path):
    cut = block("<", 6, struct.pack("<IIIII", 0, 0, 3, 4, len(PONG)) + PONG[:4])  # 4 of its 6 bytes
    path = tmp_path / "cut.pcapng"
    path.write_bytes(shb() + idb() + epb("<", 0, 1, PING) + cut + epb("<", 0, 5, PING))
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(1_000, PING)]
    assert warnings == [f"{path}: the packet at byte {len(shb() + idb() + epb('<', 0, 1, PING))} was cut by the "
                        f"capture tool (its snaplen) to 4 of its 6 bytes: the rest was never recorded, which is no "
                        f"fault of the bus, so the capture is read only up to it (1 packet); capture again with no "
                        f"snaplen limit"]


def test_a_simple_packet_beyond_the_snaplen_is_cut_by_the_tool(tmp_path):
    snap4 = block("<", 1, struct.pack("<HHI", 147, 0, 4))
    path = tmp_path / "spb.pcapng"
    path.write_bytes(shb() + snap4 + spb("<", PING[:4]) + block("<", 3, struct.pack("<I", 6) + PONG[:4]))
    _, chunks, warnings = read_all(path)
    assert chunks == [Chunk(None, PING[:4])] and "to 4 of its 6 bytes" in warnings[0], warnings


# gzip, around any format

@pytest.mark.parametrize("capture", ["polling.pcapng", "noisy.bin", "logic2.csv", "document-examples.txt"])
def test_a_gzip_of_any_format_decodes_as_what_it_holds(cli, tmp_path, capture):
    import gzip
    data = gzip.compress((ROOT / "captures" / capture).read_bytes())
    want = cli("decode", f"captures/{capture}", "--format", "jsonl").stdout
    for name in (f"{capture}.gz", "nameless"):  # by its content, not its name
        (tmp_path / name).write_bytes(data)
        got = cli("decode", str(tmp_path / name), "--format", "jsonl")
        assert (got.returncode, got.stderr, got.stdout) == (0, b"", want), name
    got = cli("decode", "-", "--format", "jsonl", input=data)
    assert (got.returncode, got.stderr, got.stdout) == (0, b"", want)


def _zipped(data: bytes) -> bytes:
    import io
    import zipfile
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        z.writestr("polling.pcapng", data)
    return out.getvalue()


def _compressors():
    import bz2
    import lzma

    import lz4.frame
    import zstandard
    return {"xz": lzma.compress, "bzip2": bz2.compress, "zstd": zstandard.ZstdCompressor().compress,
            "lz4": lz4.frame.compress, "zip": _zipped}


@pytest.mark.parametrize(("name", "tool"), [("xz", "xz -d"), ("bzip2", "bunzip2"), ("zstd", "zstd -d"),
                                           ("lz4", "lz4 -d"), ("zip", "unzip")])
@pytest.mark.parametrize("capture", ["polling.pcapng", "", "noisy.bin"])
def test_another_compressor_is_named_not_read_as_noise(cli, tmp_path, name, tool, capture):
    """A zstd pcapng read as raw bytes found frames in the noise, and check passed on it."""
    data = _compressors()[name]((ROOT / "captures" / capture).read_bytes() if capture else b"")
    path = tmp_path / "capture"  # no suffix to help
    path.write_bytes(data)
    for command in ("check", "decode"):
        line = one_error_line(cli(command, str(path)))
        assert line == (f"servoshark: error: {path}: compressed with {name}, which is not read: "
                        f"decompress it first ({tool}), or compress it with gzip")


def test_a_cut_gzip_decodes_up_to_the_cut_with_a_warning(tmp_path):
    import gzip
    import zlib
    whole = (ROOT / "captures" / "noisy.bin").read_bytes()
    data = gzip.compress(whole)
    path = tmp_path / "cut.bin.gz"
    path.write_bytes(data[: len(data) // 2])
    _, chunks, warnings = read_all(path)
    got = b"".join(c.data for c in chunks)
    # what the first half of the compressed bytes holds, as zlib itself gives it
    assert got == zlib.decompressobj(31).decompress(data[: len(data) // 2]) and whole.startswith(got) and got
    assert warnings == [f"{path}: the gzip data is cut off after {len(got)} bytes decompressed; decoded up to the cut"]


def test_broken_gzip_data_is_one_error_line(cli, tmp_path):
    path = tmp_path / "bad.gz"
    path.write_bytes(b"\x1f\x8b\x08\x00\x00\x00\x00\x00\x00\x03garbage")
    assert "the gzip data is broken after 0 bytes decompressed" in one_error_line(cli("decode", str(path)))


def test_a_gzip_on_a_pipe_is_decoded_as_it_comes(monkeypatch):
    """The first reads are there before the writer has sent the rest, or closed the pipe."""
    import zlib
    r, w = os.pipe()
    monkeypatch.setattr(sys, "stdin", SimpleNamespace(buffer=os.fdopen(r, "rb")))
    gz = zlib.compressobj(wbits=31)
    os.write(w, gz.compress(PING * 3) + gz.flush(zlib.Z_SYNC_FLUSH))  # what there is so far, whole
    opened: list = []

    def read_first() -> None:
        capture = open_capture("-")
        opened.append((capture, next(capture.chunks)))

    reader = threading.Thread(target=read_first, daemon=True)
    reader.start()
    reader.join(60)
    got = list(opened)  # what came before the rest was sent
    os.write(w, gz.compress(PONG) + gz.flush())
    os.close(w)
    reader.join(60)
    assert got and got[0][1].data.startswith(PING), "the first read waited for the end of the pipe"
    capture, first = got[0]
    assert b"".join(c.data for c in [first, *capture.chunks]) == PING * 3 + PONG


def test_a_recordings_reads_keep_their_bounds_through_pcapng(tmp_path):
    path = tmp_path / "reads.pcapng"
    stamps = [1_000_000_000 + i * 3_000_000 for i in range(50)]
    sent = [Chunk(t, PING if i % 2 else PONG, prev_ns=t - 2_500_000, latency_ns=1_000_000)
            for i, t in enumerate(stamps)]
    with open(path, "wb") as f:
        writer = PcapngWriter(f, ["ttyUSB0"])
        for chunk in sent:
            writer.write(chunk)
    capture, chunks, warnings = read_all(path)
    assert (capture.format, capture.timing, warnings) == ("pcapng", ESTIMATED, [])
    assert chunks == sent
