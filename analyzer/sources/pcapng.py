"""pcapng and classic pcap: one packet per serial read, on LINKTYPE_USER0 or Wireshark's upper-PDU link type.

The reader takes any section byte order, several sections, per-interface
timestamp resolution and offset, and stops with a warning (not an error) where
a file is cut off, since that is how a recording that was killed ends. A whole
block whose content is bad is skipped with a warning. The writer is what
`record` and `export` write. A classic libpcap file (either byte order, us or ns
times) is read too: one link type, channel 0.

A packet the capture tool cut to its snaplen (captured length below the original
one) lost bytes the bus did send: nothing of it is read, nor after it, so that no
fault is made up from the cut; a warning says so.

Blocks read: Section Header (its byte-order magic sets the order of every block up to
the next one), Interface Description (link type, snaplen, if_tsresol, if_tsoffset,
if_name), Enhanced Packet, Simple Packet, the obsolete Packet Block, and Interface
Statistics (isb_endtime). Name Resolution, Decryption Secrets, custom blocks
(0x00000BAD, 0x40000BAD) and any other type carry nothing a serial capture needs:
their length skips them whole.

Channels: a section with one interface is channel 0, the single shared wire; with
several (a two-port tap), interface i is channel i + 1. A Section Header starts
interface ids again from 0, so a channel is taken from the interface's place in
its own section, fixed at that section's first packet: the two lines of a tap stay
two channels, and recordings of one setup appended to each other (`cat a b`) keep
their lines on the same channels from one section to the next.
"""
from __future__ import annotations

import io
import re
import struct
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import BinaryIO

from analyzer.core import OPT_CUSTOM, epb_scan
from analyzer.model import ESTIMATED, EXACT, Chunk
from analyzer.output.summary import plural
from analyzer.sources.common import MAX_NS, MIN_NS, OUT_OF_RANGE, CaptureError, checked_ns

NAME = "pcapng"
DESCRIPTION = "pcapng, link type USER0 (147) or Wireshark upper-PDU (252), one packet a serial read"
SUFFIXES = (".pcapng", ".pcap")
TIMING = ESTIMATED  # see timing()

LINKTYPE_USER0 = 147
LINKTYPE_WIRESHARK_UPPER_PDU = 252
_LINKTYPES = (LINKTYPE_USER0, LINKTYPE_WIRESHARK_UPPER_PDU)
# Names for a message, after tcpdump's list; USER0 to USER15 are 147 to 162.
_LINKTYPE_NAMES = {0: "NULL", 1: "ETHERNET", 101: "RAW", 113: "LINUX_SLL", 252: "WIRESHARK_UPPER_PDU",
                   **{147 + i: f"USER{i}" for i in range(16)}}


_SHB, _IDB, _PB, _SPB, _ISB, _EPB = 0x0A0D0D0A, 1, 2, 3, 5, 6
_PACKETS = (_EPB, _SPB, _PB)  # _PB: the obsolete Packet Block, which old writers still leave
_ISB_ENDTIME = 3  # when the capture of the interface ended
_SHB_MAGIC = b"\x0a\x0d\x0d\x0a"
_BYTE_ORDERS = {b"\x4d\x3c\x2b\x1a": "<", b"\x1a\x2b\x3c\x4d": ">"}
# Classic libpcap's magic, as it lies in the file: its byte order, and timestamp units per second.
_CLASSIC = {b"\xd4\xc3\xb2\xa1": ("<", 10**6), b"\xa1\xb2\xc3\xd4": (">", 10**6),
            b"\x4d\x3c\xb2\xa1": ("<", 10**9), b"\xa1\xb2\x3c\x4d": (">", 10**9)}
_CLASSIC_LINKTYPE = 0x03FFFFFF  # the link type's bits of the header's field; the others say FCS
_OPT_END, _OPT_COMMENT, _IF_NAME, _IF_TSRESOL, _IF_TSOFFSET = 0, 1, 2, 9, 14
_EPB_FLAGS = 2
# A time's bounds (DESIGN "Byte times") in a custom option, which Wireshark shows as such and
# otherwise ignores: PEN, kind, then little-endian fields. A serial read (`record`): how long
# before its stamp the look before it was, and the adapter's latency. A frame (`export`): its
# six times less the packet's stamp and its pause's lengths (model.Chunk.bounds). The enterprise number is RFC 5612's
# for documentation, as none is registered for this format.
PEN = 32473
_READ, _FRAME = 1, 2
_READ_BOUNDS = struct.Struct("<IBqI")
_FRAME_BOUNDS = struct.Struct("<IB9q")
_OURS = re.compile(rb"\xad\x0b..\xd9\x7e\x00\x00", re.S)  # OPT_CUSTOM and PEN, as our writer puts them
EPB_INBOUND, EPB_OUTBOUND = 1, 2  # epb_flags bits 0-1: the packet's direction
_MAX_BLOCK = 16 * 1024 * 1024  # Wireshark's own limit; a longer length is corruption
_NS = 1_000_000_000
_RUN = 1024  # EPBs taken at once


def timing(head: bytes) -> str:
    """ESTIMATED when the packets carry the bounds of serial reads (a recording's), else EXACT: a
    packet's stamp is its last byte's time and the bytes before it a character apart."""
    return ESTIMATED if _OURS.search(head) else EXACT


def sniff(head: bytes) -> bool:
    return head[:4] == _SHB_MAGIC or head[:4] in _CLASSIC


def read(stream: BinaryIO, warn: Callable[[str], None], name: str = "-") -> Iterator[Chunk]:
    """Check the file's start and its first section header now, then yield its packets lazily.

    A file cut short inside that header is a capture cut short (no packets, a
    warning); one whose header is whole but wrong is no pcapng file.
    """
    magic = stream.read(4)
    if magic in _CLASSIC:
        return _classic(stream, magic, warn, name)
    if magic != _SHB_MAGIC:
        raise CaptureError(f"{name}: not a pcapng file")
    head = magic + stream.read(8)  # the block length and the byte-order magic
    if len(head) == 12:
        order = _BYTE_ORDERS.get(head[8:])
        if order is None:
            raise CaptureError(f"{name}: not a pcapng file: its section header has no byte-order magic")
        (length,) = struct.unpack(order + "I", head[4:8])
        if not _fits(_SHB, length):
            raise CaptureError(f"{name}: not a pcapng file: its section header says it is {length} bytes long")
        head += stream.read(length - 12)
        if len(head) == length:
            (trailer,) = struct.unpack(order + "I", head[-4:])
            if trailer != length:
                raise CaptureError(f"{name}: not a pcapng file: its section header ends with the length "
                                   f"{trailer}, not {length}")
            (major,) = struct.unpack_from(order + "H", head, 12)
            if major != 1:
                raise CaptureError(f"{name}: pcapng version {major} is not supported (only 1)")
    return _packets(stream, head, warn, name)


class _Broken(Exception):
    """The file ends inside the block at `offset`, or the block's framing is wrong."""

    def __init__(self, offset: int) -> None:
        super().__init__(offset)
        self.offset = offset


class _Snapped(Exception):
    """The packet at `offset` was cut by the capture tool's snaplen; str() is the warning."""


class _Skip(Exception):
    """A whole block whose content is wrong; str() says why, and the next block is read.

    Blocks with the same `once` key warn only for the first of them in a section.
    """

    def __init__(self, message: str, once: object = None) -> None:
        super().__init__(message)
        self.once = once


@dataclass
class _Interface:
    linktype: int | None  # None: its block was broken, so its packets are skipped
    snaplen: int = 0  # the most bytes of a packet kept; 0: no limit
    per_second: int = 10**6  # timestamp units per second; pcapng's default is microseconds
    offset_s: int = 0
    warned: bool = False


def interfaces(head: bytes) -> tuple[str, ...] | None:
    """The names of the first section's interfaces (if_name, else "interface N"), from the
    start of the file: an export of the capture keeps them."""
    names: list[str] = []
    try:
        for _offset, order, btype, body in _blocks(io.BytesIO(b""), head):
            if btype == _SHB and names:
                break
            if btype == _IDB:
                name = next((v.decode("utf-8", "replace") for c, v in _options(order, body, 8) if c == _IF_NAME), "")
                names.append(name or f"interface {len(names)}")
            elif btype in (*_PACKETS, _ISB):
                break
    except (_Broken, struct.error):
        pass
    return tuple(names) or None


def _packets(stream: BinaryIO, head: bytes, warn: Callable[[str], None], name: str) -> Iterator[Chunk]:
    interfaces: list[_Interface] = []
    several: bool | None = None  # fixed at a section's first packet, so a channel never changes
    warned: set[object] = set()
    unsupported = False  # a section of another pcapng version: its blocks are skipped
    count = 0
    blocks = _blocks(stream, head)
    try:
        while True:
            if several is not None and not unsupported:
                # The bulk: runs of EPBs on the section's USER0 interfaces, taken at once.
                first, run = blocks.run(_RUN)
                # Per interface of the run: (its units a second, half of one, its offset in ns, channel),
                # or None for one not taken here; looked up once, not for every packet.
                clocks: dict[int, tuple[int, int, int, int] | None] = {}
                for i, (iface_id, ticks, data) in enumerate(run):
                    if iface_id not in clocks:
                        interface = interfaces[iface_id] if iface_id < len(interfaces) else None
                        clocks[iface_id] = None if interface is None or interface.linktype != LINKTYPE_USER0 \
                            else (interface.per_second, interface.per_second // 2, interface.offset_s * _NS,
                                  iface_id + 1 if several or iface_id else 0)
                    clock = clocks[iface_id]
                    t_ns = 0 if clock is None else (ticks * _NS + clock[1]) // clock[0] + clock[2]
                    if clock is None or not MIN_NS <= t_ns <= MAX_NS:
                        # Anything else is the block-by-block path's to say: back to this block.
                        blocks.skip_to(blocks.offset_of(first, i))
                        break
                    count += 1
                    yield Chunk(t_ns, data, clock[3])
            try:
                offset, order, btype, body = next(blocks)
            except StopIteration:
                break
            chunk = None
            try:
                if btype == _SHB:
                    # Interface ids restart in each section, and its channels are taken afresh from its own
                    # interfaces (module docstring): a tap's lines stay apart, appended recordings line up.
                    interfaces, several, warned = [], None, set()
                    (major,) = struct.unpack_from(order + "H", body, 4)
                    unsupported = major != 1
                    if unsupported:
                        warn(f"{name}: the section at byte {offset} is pcapng version {major}, which is not "
                             f"supported (only 1); its blocks are skipped")
                elif unsupported:
                    pass  # its blocks need not mean what version 1's do
                elif btype == _IDB:
                    try:
                        interfaces.append(_interface(order, body))
                    except struct.error:
                        interfaces.append(_Interface(None))  # keeps the ids of the interfaces after it
                        raise _Skip(f"interface block at byte {offset} is too short ({len(body) + 12} bytes); "
                                    f"skipped, and the packets of interface {len(interfaces) - 1} with it") from None
                    if several is False and len(interfaces) == 2:
                        warn(f"{name}: interface block at byte {offset} comes after packets of interface 0: "
                             f"that stays channel 0, interface i is channel i + 1")
                elif btype in _PACKETS:
                    if several is None and count == 0:
                        _check_linktypes(interfaces, warn, name)
                    chunk = _packet(order, btype, body, interfaces, offset, warn, name, count)
                elif btype == _ISB:
                    chunk = _end(order, body, interfaces)
            except struct.error:
                warn(f"{name}: block at byte {offset} is too short for its fields; skipped")
            except _Skip as e:
                if e.once is None or e.once not in warned:
                    warned.add(e.once)
                    warn(f"{name}: {e}")
            if chunk is not None:
                if several is None:
                    several = len(interfaces) > 1
                if several or chunk.channel:
                    chunk = chunk._replace(channel=chunk.channel + 1)
                count += btype != _ISB  # an end marker is time passing, not a packet
                yield chunk
    except _Snapped as e:
        warn(str(e))
    except _Broken as e:
        warn(f"{name}: cut off in the middle of a block at byte {e.offset}; "
             f"decoded the {plural(count, 'packet')} before it")


class _Blocks:
    """(offset, byte order, block type, body) of each whole block; _Broken at the first that is not.

    The stream is read in large pieces (`read1`: a file still being written gives what it has,
    not a wait for a whole piece). Between blocks, `run` takes a run of Enhanced Packet Blocks
    at once (core.epb_scan): the bulk of a recording, without a Python step per block.
    """

    PIECE = 1 << 20

    def __init__(self, stream: BinaryIO, pending: bytes) -> None:
        self._read = getattr(stream, "read1", stream.read)
        self.buf = pending  # bytes from stream offset `base` on, consumed up to `pos`
        self.pos = 0
        self.base = 0
        self.order = "<"

    def _take(self, n: int) -> bytes:
        """The next n bytes, or fewer at the end of the stream."""
        if len(self.buf) - self.pos < n:
            parts = [self.buf[self.pos:]]
            have = len(parts[0])
            while have < n:
                more = self._read(max(n - have, self.PIECE))
                if not more:
                    break
                parts.append(more)
                have += len(more)
            self.base += self.pos
            self.buf, self.pos = b"".join(parts), 0
        data = self.buf[self.pos : self.pos + n]
        self.pos += len(data)
        return data

    def __iter__(self) -> _Blocks:
        return self

    def __next__(self) -> tuple[int, str, int, bytes]:
        offset = self.base + self.pos
        head = self._take(8)
        if not head:
            raise StopIteration
        if len(head) < 8:
            raise _Broken(offset)
        prefix = b""
        if head[:4] == _SHB_MAGIC:
            # The byte-order magic after the length says how to read the length.
            prefix = self._take(4)
            if prefix not in _BYTE_ORDERS:
                raise _Broken(offset)
            self.order = _BYTE_ORDERS[prefix]
        order = self.order
        btype, length = struct.unpack(order + "II", head)
        if not _fits(btype, length):
            raise _Broken(offset)
        rest = self._take(length - 8 - len(prefix))
        if len(rest) < length - 8 - len(prefix) or struct.unpack(order + "I", rest[-4:])[0] != length:
            raise _Broken(offset)
        return offset, order, btype, prefix + rest[:-4]

    def run(self, limit: int) -> tuple[int, list[tuple[int, int, bytes]]]:
        """(offset of the first, [(interface id, timestamp, data)]) of the whole EPBs next in the
        buffer, at most `limit`; none when the next block is another, or not yet all read."""
        start = self.pos
        packets, self.pos = epb_scan(self.buf, start, self.order == ">", limit)
        return self.base + start, packets

    def offset_of(self, first: int, i: int) -> int:
        """Where packet i of the run taken at `first` starts."""
        end: int = epb_scan(self.buf, first - self.base, self.order == ">", i)[1]
        return self.base + end

    def skip_to(self, offset: int) -> None:
        """Go back to the block at `offset`, inside the run just taken."""
        self.pos = offset - self.base


def _blocks(stream: BinaryIO, pending: bytes) -> _Blocks:
    return _Blocks(stream, pending)


def _fits(btype: int, length: int) -> bool:
    """A block length pcapng allows: whole 32-bit words, at least the block's own fields, within the limit."""
    return length % 4 == 0 and (28 if btype == _SHB else 12) <= length <= _MAX_BLOCK


def _options(order: str, body: bytes, start: int) -> Iterator[tuple[int, bytes]]:
    pos = start
    while pos + 4 <= len(body):
        code, length = struct.unpack_from(order + "HH", body, pos)
        if code == _OPT_END:
            return
        yield code, body[pos + 4 : pos + 4 + length]
        pos += 4 + (length + 3) // 4 * 4


def _interface(order: str, body: bytes) -> _Interface:
    linktype, _reserved, snaplen = struct.unpack_from(order + "HHI", body)
    interface = _Interface(linktype, snaplen)
    for code, value in _options(order, body, 8):
        if code == _IF_TSRESOL and value:
            # High bit set: a negative power of 2; clear: a negative power of 10.
            exponent = value[0] & 0x7F
            interface.per_second = 2**exponent if value[0] & 0x80 else 10**exponent
        elif code == _IF_TSOFFSET and len(value) == 8:
            (interface.offset_s,) = struct.unpack(order + "q", value)
    return interface


def _packet(order: str, btype: int, body: bytes, interfaces: list[_Interface], offset: int,
            warn: Callable[[str], None], name: str, count: int) -> Chunk | None:
    if btype == _SPB:  # interface 0, no time
        if not interfaces:
            raise _Skip(f"simple packet at byte {offset} comes before any interface block; skipped",
                        once="simple packet")
        iface_id, high, low = 0, None, None
        (original,) = struct.unpack_from(order + "I", body)
        # The block says only the packet's original length: what it holds is that, cut to the
        # interface's snaplen. The rest of the block is padding, never data.
        snaplen = interfaces[0].snaplen
        captured = min(original, snaplen) if snaplen else original
        data = body[4 : 4 + captured]
        if len(data) < captured:
            raise _Skip(f"simple packet at byte {offset} holds {captured} bytes by its lengths, "
                        f"but its block has room for {max(0, len(body) - 4)}; skipped")
    else:
        # An Enhanced Packet Block's 32-bit interface id; the obsolete Packet Block's is 16 bits,
        # then 16 bits of drop count. The fields after are the same.
        if btype == _EPB:
            iface_id, high, low, captured, original = struct.unpack_from(order + "IIIII", body)
        else:
            iface_id, _drops, high, low, captured, original = struct.unpack_from(order + "HHIIII", body)
        if iface_id >= len(interfaces):
            raise _Skip(f"packet at byte {offset} is on interface {iface_id}, "
                        f"which no interface block describes; skipped", once=("interface", iface_id))
        data = body[20 : 20 + captured]
        if len(data) < captured:
            raise _Skip(f"packet at byte {offset} says it captured {captured} bytes, "
                        f"but its block holds {max(0, len(body) - 20)}; skipped")
    interface = interfaces[iface_id]
    if interface.linktype is None:
        return None  # its broken interface block was warned about
    if original > captured and interface.linktype in _LINKTYPES:
        raise _Snapped(_snapped(name, offset, captured, original, count))
    if interface.linktype not in _LINKTYPES:
        if not interface.warned:
            interface.warned = True
            warn(f"{name}: {_linktype_of(iface_id, interface.linktype)}, skipped: {READ_LINKTYPES}")
        return None
    if interface.linktype == LINKTYPE_WIRESHARK_UPPER_PDU:
        payload = _upper_pdu_payload(data)
        if payload is None:
            warn(f"{name}: the packet at byte {offset} has broken exported-PDU tags, skipped")
            return None
        data = payload
    t_ns = None
    if high is not None:
        # Integers throughout: any resolution from 1 s to 2^-127 s is exact to the ns.
        ticks = high << 32 | low
        t_ns = (ticks * _NS + interface.per_second // 2) // interface.per_second + interface.offset_s * _NS
        try:
            checked_ns(t_ns)
        except ValueError:
            raise _Skip(f"packet at byte {offset} has a time {OUT_OF_RANGE}; skipped, with any more such "
                        f"packets of interface {iface_id}", once=("time", iface_id)) from None
    if btype == _EPB and t_ns is not None:
        for code, value in _options(order, body, 20 + (captured + 3) // 4 * 4):
            if code == OPT_CUSTOM and value[4:5] in (b"\x01", b"\x02") and value[:4] == _PEN_BYTES[order]:
                return _bounded(order, t_ns, data, iface_id, value)
    return Chunk(t_ns, data, iface_id)  # the interface id; _packets makes it the channel


_PEN_BYTES = {"<": struct.pack("<I", PEN), ">": struct.pack(">I", PEN)}


def _bounded(order: str, t_ns: int, data: bytes, iface_id: int, value: bytes) -> Chunk:
    """The packet's chunk with the bounds its custom option keeps."""
    try:
        if value[4] == _READ:
            _, _, before, latency = struct.unpack(order + _READ_BOUNDS.format[1:], value)
            return Chunk(t_ns, data, iface_id, prev_ns=t_ns - before, latency_ns=latency)
        _, _, *offsets = struct.unpack(order + _FRAME_BOUNDS.format[1:], value)
    except struct.error:
        return Chunk(t_ns, data, iface_id)  # not ours after all: a length that does not fit
    t, t_lo, t_hi, te, end_lo, end_hi = (t_ns + o for o in offsets[:6])
    gap, gap_lo, gap_hi = offsets[6:]
    return Chunk(t_ns, data, iface_id, bounds=(t, t_lo, t_hi, te, end_lo, end_hi, gap, gap_lo, gap_hi))


def read_bounds(t_ns: int, prev_ns: int, latency_ns: int) -> bytes:
    """The custom option of a serial read stamped `t_ns`, the look before it at `prev_ns`."""
    return _option(OPT_CUSTOM, _READ_BOUNDS.pack(PEN, _READ, t_ns - prev_ns, latency_ns))


def frame_bounds(t_ns: int, bounds: tuple[int, int, int, int, int, int, int, int, int]) -> bytes:
    """The custom option of a frame in a packet stamped `t_ns`: its six times less the stamp, and its
    pause's three lengths (model.Chunk.bounds)."""
    return _option(OPT_CUSTOM, _FRAME_BOUNDS.pack(PEN, _FRAME, *(v - t_ns for v in bounds[:6]), *bounds[6:]))


def _check_linktypes(interfaces: list[_Interface], warn: Callable[[str], None], name: str) -> None:
    """At the file's first packet: CaptureError when no interface is on a link type read here
    (nothing would be read, and no warning alone says why), a warning for each one that is not."""
    other = [(i, x, x.linktype) for i, x in enumerate(interfaces)
             if x.linktype is not None and x.linktype not in _LINKTYPES]
    if not other:
        return
    if len(other) == len(interfaces):
        said = ", ".join(_linktype_of(i, linktype) for i, _, linktype in other)
        raise CaptureError(f"{name}: no interface has a link type servoshark reads ({said}): {READ_LINKTYPES}")
    for i, x, linktype in other:
        if not x.warned:
            x.warned = True
            warn(f"{name}: {_linktype_of(i, linktype)}, skipped: {READ_LINKTYPES}")


def _linktype(linktype: int) -> str:
    label = _LINKTYPE_NAMES.get(linktype)
    return f"{linktype} ({label})" if label else str(linktype)


def _linktype_of(iface_id: int, linktype: int) -> str:
    return f"pcapng interface {iface_id} has link type {_linktype(linktype)}"


READ_LINKTYPES = f"servoshark reads link types {' and '.join(map(_linktype, _LINKTYPES))}"


def _classic(stream: BinaryIO, magic: bytes, warn: Callable[[str], None], name: str) -> Iterator[Chunk]:
    """Check a classic pcap's 24-byte header now (its version, its link type), then yield its packets."""
    order, per_second = _CLASSIC[magic]
    head = magic + stream.read(20)
    if len(head) < 24:
        warn(f"{name}: cut off in the middle of its pcap header; no packets")
        return iter(())
    major, _minor, _zone, _sigfigs, _snaplen, field = struct.unpack(order + "HHiIII", head[4:])
    if major != 2:
        raise CaptureError(f"{name}: pcap version {major} is not supported (only 2)")
    linktype = field & _CLASSIC_LINKTYPE
    if linktype not in _LINKTYPES:
        raise CaptureError(f"{name}: the pcap file has link type {_linktype(linktype)}: {READ_LINKTYPES}")
    return _classic_packets(stream, order, per_second, linktype, warn, name)


def _classic_packets(stream: BinaryIO, order: str, per_second: int, linktype: int,
                     warn: Callable[[str], None], name: str) -> Iterator[Chunk]:
    offset, count = 24, 0
    record = struct.Struct(order + "IIII")  # seconds, their fraction, captured and original length
    while head := stream.read(record.size):
        if len(head) < record.size:
            break
        seconds, fraction, captured, original = record.unpack(head)
        if captured > _MAX_BLOCK:
            warn(f"{name}: the packet record at byte {offset} says it holds {captured} bytes: the file is "
                 f"broken there; decoded the {plural(count, 'packet')} before it")
            return
        data = stream.read(captured)
        if len(data) < captured:
            break
        if original > captured:
            warn(_snapped(name, offset, captured, original, count))
            return
        if linktype == LINKTYPE_WIRESHARK_UPPER_PDU:
            payload = _upper_pdu_payload(data)
            if payload is None:
                warn(f"{name}: the packet at byte {offset} has broken exported-PDU tags, skipped")
            data = payload or b""
        if data:
            count += 1
            yield Chunk(seconds * _NS + fraction * _NS // per_second, data)
        offset += record.size + captured
    else:
        return
    warn(f"{name}: cut off in the middle of a packet at byte {offset}; decoded the {plural(count, 'packet')} before it")


def _snapped(name: str, offset: int, captured: int, original: int, count: int) -> str:
    """The warning for a packet the capture tool cut to its snaplen, where the reading stops."""
    return (f"{name}: the packet at byte {offset} was cut by the capture tool (its snaplen) to {captured} of its "
            f"{original} bytes: the rest was never recorded, which is no fault of the bus, so the capture is read "
            f"only up to it ({plural(count, 'packet')}); capture again with no snaplen limit")


def _end(order: str, body: bytes, interfaces: list[_Interface]) -> Chunk | None:
    """An Interface Statistics Block's isb_endtime, as an empty chunk: the capture went on until then,
    so what was still expected at the last packet may have been due before the end."""
    iface_id = struct.unpack_from(order + "I", body)[0]
    if iface_id >= len(interfaces) or interfaces[iface_id].linktype is None:
        return None
    interface = interfaces[iface_id]
    for code, value in _options(order, body, 12):
        if code == _ISB_ENDTIME and len(value) == 8:
            high, low = struct.unpack(order + "II", value)
            t_ns = ((high << 32 | low) * _NS + interface.per_second // 2) // interface.per_second \
                + interface.offset_s * _NS
            try:
                return Chunk(checked_ns(t_ns), b"", iface_id)
            except ValueError:
                return None
    return None


def _upper_pdu_payload(data: bytes) -> bytes | None:
    """The PDU after Wireshark's exported-PDU tags (big-endian tag, length, value; tag 0 ends)."""
    pos = 0
    while pos + 4 <= len(data):
        tag, length = struct.unpack_from(">HH", data, pos)
        pos += 4 + length
        if tag == 0:
            return data[pos:] if pos <= len(data) else None
    return None


class PcapngWriter:
    """Writes one section: a little-endian SHB, one IDB per interface (ns resolution), then EPBs.

    Each block goes out in one write, so a file cut at a block boundary is a
    whole capture. Channels map to interfaces as the reader maps them back: with
    one interface, channel 0; with several, channel c is interface c - 1.
    """

    def __init__(self, stream: BinaryIO, interfaces: Sequence[str] = ("bus",),
                 linktype: int = LINKTYPE_USER0) -> None:
        self._stream = stream
        self._interfaces = len(interfaces)
        # Version 1.0, section length unknown (-1): the file is written as it goes.
        stream.write(_block(_SHB, struct.pack("<IHHq", 0x1A2B3C4D, 1, 0, -1)))
        for interface in interfaces:
            options = _option(_IF_NAME, interface.encode()) + _option(_IF_TSRESOL, b"\x09")
            stream.write(_block(_IDB, struct.pack("<HHI", linktype, 0, 0) + options + _option(_OPT_END, b"")))

    def write(self, chunk: Chunk) -> None:
        """One EPB on the channel's interface, with the read's bounds; a chunk with no time gets timestamp 0."""
        iface_id = chunk.channel - 1 if self._interfaces > 1 else chunk.channel
        if not 0 <= iface_id < self._interfaces:
            raise ValueError(f"channel {chunk.channel} has no interface (there are {self._interfaces})")
        bounds = b""
        if chunk.prev_ns is not None and chunk.t_ns is not None:
            bounds = read_bounds(chunk.t_ns, chunk.prev_ns, chunk.latency_ns)
        self.packet(iface_id, chunk.t_ns, chunk.data, bounds=bounds)

    def packet(self, iface_id: int, t_ns: int | None, data: bytes, *, flags: int | None = None,
               comments: Sequence[str] = (), bounds: bytes = b"") -> bool:
        """One EPB, with the bounds of its times (first: the reader's fast path stops at them), an
        epb_flags option (direction: EPB_INBOUND, EPB_OUTBOUND) and opt_comments.

        A time that an EPB's 64 bits of ns cannot hold (before 1970, after 2554) is not made
        up: the packet is a Simple Packet Block, with no time, flags or comments (interface 0
        is the only one an SPB can be on). Returns whether the time was kept.
        """
        ticks = t_ns or 0
        if not 0 <= ticks < 1 << 64:
            if iface_id != 0:
                raise ValueError(f"a time of {ticks} ns cannot be written on interface {iface_id}")
            self.simple_packet(data)
            return False
        size = len(data)
        options = bounds + b"".join(_option(_OPT_COMMENT, c.encode()) for c in comments)
        if flags is not None:
            options += _option(_EPB_FLAGS, struct.pack("<I", flags))
        if options:
            options += _option(_OPT_END, b"")
        header = struct.pack("<IIIII", iface_id, ticks >> 32, ticks & 0xFFFFFFFF, size, size)
        self._stream.write(_block(_EPB, header + _padded(data) + options))
        return True

    def end(self, t_ns: int) -> None:
        """An Interface Statistics Block per interface with isb_endtime: when the capture ended."""
        ticks = struct.pack("<II", t_ns >> 32, t_ns & 0xFFFFFFFF)
        for iface_id in range(self._interfaces):
            body = struct.pack("<I", iface_id) + ticks + _option(_ISB_ENDTIME, ticks) + _option(_OPT_END, b"")
            self._stream.write(_block(_ISB, body))

    def simple_packet(self, data: bytes) -> None:
        """One Simple Packet Block: interface 0, and no time (nor options)."""
        self._stream.write(_block(_SPB, struct.pack("<I", len(data)) + _padded(data)))

    def flush(self) -> None:
        self._stream.flush()

    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> PcapngWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _block(btype: int, body: bytes) -> bytes:
    length = 12 + len(body)
    return struct.pack("<II", btype, length) + body + struct.pack("<I", length)


def _option(code: int, value: bytes) -> bytes:
    return struct.pack("<HH", code, len(value)) + _padded(value)


def _padded(data: bytes) -> bytes:
    return data + b"\x00" * (-len(data) % 4)
