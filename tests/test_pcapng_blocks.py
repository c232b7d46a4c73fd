"""Every block type of pcapng, in files built by hand with struct: the reader delivers every
packet byte, and no byte that is not one, at the time the block gives; tshark, where it is
installed, reads the same files to the same packets, lengths and times.

The builders here follow the pcapng specification (draft-ietf-opsawg-pcapng) and share no
code with the reader or its writer.
"""
from __future__ import annotations

import shutil
import struct
import subprocess
from typing import NamedTuple

import pytest

from analyzer.model import Chunk
from analyzer.sources import open_capture
from analyzer.sources.pcapng import READ_LINKTYPES

TSHARK = shutil.which("tshark")
needs_tshark = pytest.mark.skipif(TSHARK is None, reason="tshark is not installed")

SHB, IDB, PB, SPB, NRB, ISB, EPB, DSB = 0x0A0D0D0A, 1, 2, 3, 4, 5, 6, 0x0A
CUSTOM, CUSTOM_NOCOPY = 0x00000BAD, 0x40000BAD
USER0, ETHERNET = 147, 1
PEN = 32473  # the example enterprise number of RFC 5612


def pad(data: bytes) -> bytes:
    return data + b"\x00" * (-len(data) % 4)


def block(o: str, btype: int, body: bytes) -> bytes:
    body = pad(body)
    return struct.pack(o + "II", btype, 12 + len(body)) + body + struct.pack(o + "I", 12 + len(body))


def options(o: str, *pairs: tuple[int, bytes]) -> bytes:
    if not pairs:
        return b""
    return b"".join(struct.pack(o + "HH", code, len(v)) + pad(v) for code, v in pairs) + struct.pack(o + "HH", 0, 0)


def shb(o: str, *opts: tuple[int, bytes], major: int = 1, minor: int = 0, length: int = -1) -> bytes:
    return block(o, SHB, struct.pack(o + "IHHq", 0x1A2B3C4D, major, minor, length) + options(o, *opts))


def idb(o: str, *opts: tuple[int, bytes], linktype: int = USER0, snaplen: int = 0) -> bytes:
    return block(o, IDB, struct.pack(o + "HHI", linktype, 0, snaplen) + options(o, *opts))


def epb(o: str, iface: int, ticks: int, data: bytes, *opts: tuple[int, bytes], original: int | None = None) -> bytes:
    head = struct.pack(o + "IIIII", iface, ticks >> 32, ticks & 0xFFFFFFFF, len(data),
                       len(data) if original is None else original)
    return block(o, EPB, head + pad(data) + options(o, *opts))


def pb(o: str, iface: int, ticks: int, data: bytes, *opts: tuple[int, bytes]) -> bytes:
    head = struct.pack(o + "HHIIII", iface, 3, ticks >> 32, ticks & 0xFFFFFFFF, len(data), len(data))
    return block(o, PB, head + pad(data) + options(o, *opts))


def spb(o: str, original: int, content: bytes) -> bytes:
    """`content` is what the block holds after the length: data, then padding (or whatever is there)."""
    return block(o, SPB, struct.pack(o + "I", original) + content)


def isb(o: str, iface: int, ticks: int, end: int) -> bytes:
    stamp = struct.pack(o + "II", ticks >> 32, ticks & 0xFFFFFFFF)
    return block(o, ISB, struct.pack(o + "I", iface) + stamp
                 + options(o, (2, stamp), (3, struct.pack(o + "II", end >> 32, end & 0xFFFFFFFF)),
                           (4, struct.pack(o + "Q", 9)), (5, struct.pack(o + "Q", 1))))


def nrb(o: str) -> bytes:
    ipv4 = bytes([192, 168, 0, 7]) + b"servo.local\x00"
    ipv6 = bytes(15) + b"\x01" + b"localhost\x00"
    records = (struct.pack(o + "HH", 1, len(ipv4)) + pad(ipv4) + struct.pack(o + "HH", 2, len(ipv6)) + pad(ipv6)
               + struct.pack(o + "HH", 0, 0))
    return block(o, NRB, records + options(o, (2, b"dns"), (1, b"names")))


def dsb(o: str) -> bytes:
    secrets = b"CLIENT_RANDOM 00 11\n"
    return block(o, DSB, struct.pack(o + "II", 0x544C534B, len(secrets)) + pad(secrets) + options(o, (1, b"keys")))


def custom(o: str, btype: int, payload: bytes) -> bytes:
    return block(o, btype, struct.pack(o + "I", PEN) + payload)


TSRESOL, TSOFFSET, IF_NAME, COMMENT, EPB_FLAGS, EPB_HASH = 9, 14, 2, 1, 2, 3
PING = bytes.fromhex("124c01010060")  # 6 bytes: 2 of padding
PONG = bytes.fromhex("051c01010021")


class Packet(NamedTuple):
    """What one block delivers: the chunk, and for a packet the lengths tshark shows (None for an ISB)."""

    chunk: Chunk
    frame_len: int | None = None


def every_block_file() -> tuple[bytes, list[Packet]]:
    """Four sections, of both byte orders, with every block type; and what each delivers, worked out by hand."""
    out, want = [], []

    # 1: little-endian, a tap (channels 1 and 2); ns on one line, 2^-10 s and an offset on the other.
    o = "<"
    out += [shb(o, (COMMENT, b"first section"), (2, b"hw"), (3, b"os"), (4, b"servoshark test")),
            idb(o, (IF_NAME, b"master"), (TSRESOL, b"\x09")),
            idb(o, (IF_NAME, b"servo"), (TSRESOL, b"\x8a"), (TSOFFSET, struct.pack(o + "q", 1_700_000_000))),
            nrb(o), dsb(o), custom(o, CUSTOM, b"copy me"), custom(o, CUSTOM_NOCOPY, b"\x12\x4c\x05\x1c"),
            block(o, 0x80000001, b"\x12\x4c local use")]
    for n in range(1, 9):  # every padding, 0 to 3 bytes
        out.append(epb(o, 0, 1_700_000_000_000_000_000 + n, PING[:1] + bytes(range(n - 1)),
                       (COMMENT, b"x" * n), (EPB_FLAGS, struct.pack(o + "I", 2))))
        want.append(Packet(Chunk(1_700_000_000_000_000_000 + n, PING[:1] + bytes(range(n - 1)), 1), n))
    out.append(epb(o, 1, 2 * 1024 + 2, PONG, (EPB_HASH, b"\x02" + bytes(4))))  # 2 s + 2/1024 s
    want.append(Packet(Chunk(1_700_000_002_001_953_125, PONG, 2), 6))
    out.append(pb(o, 1, 512, PING, (COMMENT, b"obsolete block")))  # 0.5 s
    want.append(Packet(Chunk(1_700_000_000_500_000_000, PING, 2), 6))
    out.append(spb(o, 6, pad(PONG)))  # interface 0, no limit: all 6 bytes, no time
    want.append(Packet(Chunk(None, PONG, 1), 6))
    out.append(isb(o, 0, 1_700_000_000_000_000_010, 1_700_000_000_000_000_011))
    want.append(Packet(Chunk(1_700_000_000_000_000_011, b"", 1)))

    # 2: big-endian, one interface (channel 0) with a snaplen of 5, ms, and an offset back.
    o = ">"
    out += [shb(o, minor=2), idb(o, (TSRESOL, b"\x03"), (TSOFFSET, struct.pack(o + "q", 1_000)), snaplen=5),
            dsb(o), nrb(o)]
    for original in range(6):  # a simple packet within the snaplen, padding never read as data
        data = PING[:original]
        out.append(spb(o, original, pad(data)))
        want.append(Packet(Chunk(None, data, 0), original))
    out.append(epb(o, 0, 42, PING[:5]))
    want.append(Packet(Chunk(1_000_042_000_000, PING[:5], 0), 5))
    out.append(custom(o, CUSTOM, b"big"))
    out.append(isb(o, 0, 43, 44))
    want.append(Packet(Chunk(1_000_044_000_000, b"", 0)))

    # 3: little-endian again, its true length given, a tap again: the same channels 1 and 2 as section 1.
    o = "<"
    body = [idb(o, (IF_NAME, b"master"), (TSRESOL, b"\x06")), idb(o, (IF_NAME, b"servo"), (TSRESOL, b"\x00")),
            epb(o, 1, 3, PONG), epb(o, 0, 7, PING), spb(o, 3, PING[:3] + b"\xff"),
            epb(o, 1, 4, b"", (COMMENT, b"an empty read"))]
    want += [Packet(Chunk(3_000_000_000, PONG, 2), 6), Packet(Chunk(7_000, PING, 1), 6),
             Packet(Chunk(None, PING[:3], 1), 3), Packet(Chunk(4_000_000_000, b"", 2), 0)]
    out += [shb(o, length=sum(map(len, body))), *body]

    # 4: big-endian, a single line and one of another link type (its packets skipped, with a warning).
    o = ">"
    out += [shb(o), idb(o, linktype=ETHERNET, snaplen=64), idb(o, (TSRESOL, b"\x09")),
            epb(o, 0, 1, b"ethernet frame"), epb(o, 1, 2**40, PONG), epb(o, 1, 2**40 + 1, PING[:2])]
    want += [Packet(Chunk(2**40, PONG, 2), 6), Packet(Chunk(2**40 + 1, PING[:2], 2), 2)]
    return b"".join(out), want


def read(path) -> tuple[list[Chunk], list[str], tuple[str, ...] | None]:
    warnings: list[str] = []
    with open_capture(str(path), warn=warnings.append) as capture:
        assert capture.format == "pcapng"
        return list(capture.chunks), warnings, capture.interfaces


def tshark_packets(path) -> list[tuple[int, int, str, bytes]]:
    """(frame.len, frame.cap_len, frame.time_epoch, the bytes) of each packet tshark reads.

    tshark also lists custom blocks as records: those have no interface, and are left out.
    """
    out = subprocess.run([TSHARK, "-r", str(path), "-T", "fields", "-e", "frame.interface_id", "-e", "frame.len",
                          "-e", "frame.cap_len", "-e", "frame.time_epoch", "-e", "data"],
                         capture_output=True, text=True, check=True).stdout
    rows = [line.split("\t") for line in out.splitlines()]
    return [(int(length), int(cap), epoch, bytes.fromhex(data)) for iface, length, cap, epoch, data in rows if iface]


def epoch(t_ns: int | None) -> str:
    """frame.time_epoch as tshark prints it: 9 digits, and nothing for a packet with no time."""
    return "" if t_ns is None else f"{t_ns // 10**9}.{t_ns % 10**9:09d}"


def test_every_block_type_delivers_exactly_the_packet_bytes_and_times(tmp_path):
    data, want = every_block_file()
    path = tmp_path / "every.pcapng"
    path.write_bytes(data)
    chunks, warnings, names = read(path)
    assert chunks == [p.chunk for p in want]
    # every byte accounted: the reads hold exactly the captured bytes the blocks say they hold
    assert sum(len(c.data) for c in chunks) == sum(len(p.chunk.data) for p in want) == 97
    assert warnings == [f"{path}: pcapng interface 0 has link type 1 (ETHERNET), skipped: {READ_LINKTYPES}"]
    assert names == ("master", "servo")  # the first section's, as an export keeps them


@needs_tshark
def test_tshark_reads_the_every_block_file_alike(tmp_path):
    data, want = every_block_file()
    path = tmp_path / "every.pcapng"
    path.write_bytes(data)
    chunks, _, _ = read(path)
    ours = [(p.frame_len, len(c.data), epoch(c.t_ns), c.data)
            for p, c in zip(want, chunks, strict=True) if p.frame_len is not None]
    theirs = tshark_packets(path)
    # tshark reads the other link type's packet too (as Ethernet), which the reader skips
    assert [row for row in theirs if row[:3] != (14, 14, "0.000001000")] == ours


@pytest.mark.parametrize("room", ["exact", "to spare"])
def test_simple_packet_is_its_original_length_within_the_snaplen(tmp_path, room):
    # The bug this fixes: an SPB gave padding bytes as data. One section per byte order and
    # snaplen (0: none), with every original length it holds whole. Padding is 0xaa here, not
    # the zeros it should be, so that no byte of it passes for data; "to spare" leaves more room
    # in the block than the data needs, which the block's length skips. The last packet is beyond
    # its snaplen: cut by the capture tool, it ends the reading.
    data = bytes(range(0x10, 0x1A))
    blocks, want = [], []
    for o in "<>":
        for snaplen in (0, 1, 3, 4, 5, 6, 7, 8, 100):
            blocks += [shb(o), idb(o, snaplen=snaplen)]
            for original in range(min(snaplen or 10, 10) + 1):
                padding = b"\xaa" * (-original % 4 + (8 if room == "to spare" else 0))
                blocks.append(spb(o, original, data[:original] + padding))
                want.append((original, data[:original]))
    cut = len(b"".join(blocks)) + len(shb("<") + idb("<", snaplen=4))
    blocks += [shb("<"), idb("<", snaplen=4), spb("<", 5, data[:4]), spb("<", 1, pad(data[:1]))]
    path = tmp_path / "spb.pcapng"
    path.write_bytes(b"".join(blocks))
    chunks, warnings, _ = read(path)
    assert [c.data for c in chunks] == [w for _, w in want]
    assert warnings == [f"{path}: the packet at byte {cut} was cut by the capture tool (its snaplen) to 4 of its "
                        f"5 bytes: the rest was never recorded, which is no fault of the bus, so the capture is read "
                        f"only up to it ({len(want)} packets); capture again with no snaplen limit"]
    assert {(c.t_ns, c.channel) for c in chunks} == {(None, 0)}
    if TSHARK is not None and room == "exact":  # tshark 4.0 takes a longer SPB for a broken file
        assert [(length, cap, raw) for length, cap, _, raw in tshark_packets(path)][: len(want)] == [
            (original, len(w), w) for original, w in want]


def test_simple_packet_longer_than_its_block_is_skipped_and_reading_goes_on(tmp_path):
    head = shb("<") + idb("<", snaplen=8)
    bad = spb("<", 7, PING[:4])  # 7 bytes by its lengths, room for 4
    path = tmp_path / "short.pcapng"
    path.write_bytes(head + bad + spb("<", 8, PING + b"\x00\x00"))
    chunks, warnings, _ = read(path)
    assert chunks == [Chunk(None, PING + b"\x00\x00", 0)]
    assert warnings == [f"{path}: simple packet at byte {len(head)} holds 7 bytes by its lengths, "
                        "but its block has room for 4; skipped"]


def test_obsolete_packet_block_on_an_interface_no_block_describes_is_skipped(tmp_path):
    head = shb("<") + idb("<", (TSRESOL, b"\x09"))
    path = tmp_path / "pb.pcapng"
    path.write_bytes(head + pb("<", 1, 5, PONG) + pb("<", 0, 6, PING))
    chunks, warnings, _ = read(path)
    assert chunks == [Chunk(6, PING, 0)]
    assert warnings == [f"{path}: packet at byte {len(head)} is on interface 1, which no interface block "
                        "describes; skipped"]


def test_section_of_another_version_is_skipped_up_to_the_next_section(tmp_path):
    first = shb("<") + idb("<") + epb("<", 0, 1, PING)
    other = shb(">", major=2) + idb(">") + epb(">", 0, 2, PONG) + spb(">", 6, pad(PONG))
    path = tmp_path / "versions.pcapng"
    path.write_bytes(first + other + shb(">") + idb(">") + epb(">", 0, 3, PONG))
    chunks, warnings, _ = read(path)
    assert chunks == [Chunk(1_000, PING), Chunk(3_000, PONG)]
    assert warnings == [f"{path}: the section at byte {len(first)} is pcapng version 2, which is not supported "
                        "(only 1); its blocks are skipped"]


def test_sections_keep_each_line_on_its_own_channel(tmp_path):
    # A tap, a single line, a tap again: a section's interface ids start again from 0, its
    # channels are taken afresh from its own interfaces, and never change within it.
    path = tmp_path / "sections.pcapng"
    path.write_bytes(shb("<") + idb("<") + idb("<") + epb("<", 1, 1, PONG) + epb("<", 0, 2, PING)
                     + shb(">") + idb(">") + epb(">", 0, 3, PING)
                     + shb("<") + idb("<") + epb("<", 0, 4, PING) + idb("<") + epb("<", 1, 5, PONG)
                     + shb(">") + idb(">") + idb(">") + epb(">", 0, 6, PING) + epb(">", 1, 7, PONG))
    chunks, warnings, names = read(path)
    assert [(c.t_ns // 1000, c.channel) for c in chunks] == [(1, 2), (2, 1), (3, 0), (4, 0), (5, 2), (6, 1), (7, 2)]
    assert len(warnings) == 1 and "comes after packets of interface 0" in warnings[0]
    assert names == ("interface 0", "interface 1")


def test_cut_at_and_inside_every_block_of_the_every_block_file_gives_the_packets_before_it(tmp_path):
    data, _ = every_block_file()
    path = tmp_path / "cut.pcapng"
    path.write_bytes(data)
    whole, _, _ = read(path)
    bounds = block_ends(data)
    assert bounds[-1] == len(data)
    # every block boundary, and a byte after it, before the next one and in its middle
    cuts = sorted({c for a, b in zip([28, *bounds], bounds, strict=False) for c in (a, a + 1, (a + b) // 2, b - 1)})
    for cut in cuts:
        path.write_bytes(data[:cut])
        chunks, warnings, _ = read(path)
        assert chunks == whole[: len(chunks)], cut
        assert len(chunks) == delivering_blocks(data, cut), cut
        assert any("cut off in the middle of a block" in w for w in warnings) != (cut in bounds), cut


def block_ends(data: bytes) -> list[int]:
    """Where each block ends, walked with its own length in its section's byte order."""
    ends, pos, order = [], 0, "<"
    while pos < len(data):
        if data[pos : pos + 4] == b"\x0a\x0d\x0d\x0a":
            order = "<" if data[pos + 8 : pos + 12] == b"\x4d\x3c\x2b\x1a" else ">"
        pos += struct.unpack_from(order + "I", data, pos + 4)[0]
        ends.append(pos)
    return ends


def delivering_blocks(data: bytes, cut: int) -> int:
    """How many whole blocks before `cut` deliver a chunk: packets on a USER0 interface, and ISBs."""
    count, pos, order, linktypes = 0, 0, "<", []
    for end in block_ends(data):
        if end > cut:
            break
        if data[pos : pos + 4] == b"\x0a\x0d\x0d\x0a":
            order = "<" if data[pos + 8 : pos + 12] == b"\x4d\x3c\x2b\x1a" else ">"
            linktypes = []
        btype = struct.unpack_from(order + "I", data, pos)[0]
        if btype == IDB:
            linktypes.append(struct.unpack_from(order + "H", data, pos + 8)[0])
        elif btype in (EPB, ISB, PB, SPB):
            iface = (0 if btype == SPB else struct.unpack_from(order + ("H" if btype == PB else "I"), data, pos + 8)[0])
            count += linktypes[iface] == USER0
        pos = end
    return count
