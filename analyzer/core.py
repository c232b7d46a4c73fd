"""The hot path's scans over bytes: compiled (analyzer/_core.c) where it was built, else Python.

- `frame_ends`: the splitter's fast path over a run of frames (framing.py): complete, a
  header, a length the command takes at once, a good checksum.
- `epb_scan`: the pcapng reader's over a run of Enhanced Packet Blocks (sources/pcapng.py).
- `checksum`: a frame's checksum (dissectors/envelope.py).
- `read_stamped`: one read of a live port with the stamps that bound its bytes' times.

Each scan stops at the first thing that is not plain and says where; the careful code
decides it from there. The Python twins below are the definition: the compiled functions
give the same results and raise the same errors on the same input (tests/test_core.py
compares them on random streams, tests/fuzz the same under coverage and AddressSanitizer).

BACKEND is "compiled" when analyzer._core is in use, "python" when it was not built (no
compiler at install) or SERVOSHARK_PURE is set to anything but "" or "0".
"""
from __future__ import annotations

import functools
import os
import select
import struct
import time
from collections.abc import Callable
from operator import index
from types import ModuleType

Bytes = bytes | bytearray | memoryview

TAKEN_SIZE = 2 * 65536  # [row][cmd_id][length]: row 0 commands (12 4C), row 1 responses (05 1C)
EPB = 6
MAX_BLOCK = 16 * 1024 * 1024  # the reader's limit; a longer block is corruption, not taken here
READ_SIZE = 65536  # read_stamped's most bytes a read
_EPB_MIN = 32  # block type, two lengths, interface, two time words, two packet lengths
# type, length, iface, high, low, captured, original length
_EPB_HEAD = {False: struct.Struct("<7I"), True: struct.Struct(">7I")}
_WORD = {False: struct.Struct("<I"), True: struct.Struct(">I")}
_HALF = {False: struct.Struct("<H"), True: struct.Struct(">H")}
OPT_CUSTOM = 2989  # pcapng's custom option, binary and copyable: where a record keeps its times' bounds


def py_frame_ends(data: Bytes, pos: int, taken: Bytes, /) -> list[int]:
    """The end offsets of the consecutive fast-path frames from data[pos] on (none: [])."""
    (c0, c1), (r0, r1), overhead, checksum = _envelope()
    pos = index(pos)
    n = len(data)
    if not 0 <= pos <= n:
        raise ValueError(f"pos {pos} is outside the data (0 to {n})")
    if len(taken) != TAKEN_SIZE:
        raise ValueError(f"taken must be {TAKEN_SIZE} bytes, not {len(taken)}")
    ends = []
    h = pos
    while h + 4 <= n:
        first, second = data[h], data[h + 1]
        if first == c0 and second == c1:
            row = 0
        elif first == r0 and second == r1:
            row = 65536
        else:
            break
        length = data[h + 3]
        end = h + overhead + length
        if end > n or not taken[row + (data[h + 2] << 8) + length] or checksum(data[h : end - 1]) != data[end - 1]:
            break
        ends.append(end)
        h = end
    return ends


def py_epb_scan(buf: Bytes, pos: int, big_endian: bool, limit: int, /) -> tuple[list[tuple[int, int, bytes]], int]:
    """Up to `limit` consecutive whole (not snaplen-cut) Enhanced Packet Blocks from buf[pos] on: ([(interface id,
    timestamp, packet data)], the offset of the first block not taken)."""
    pos, limit = index(pos), index(limit)
    n = len(buf)
    if not 0 <= pos <= n:
        raise ValueError(f"pos {pos} is outside the buffer (0 to {n})")
    if limit < 0:
        raise ValueError(f"limit {limit} is negative")
    big = bool(big_endian)
    head, word, half = _EPB_HEAD[big], _WORD[big], _HALF[big]
    packets: list[tuple[int, int, bytes]] = []
    # A block that starts less than 32 bytes from the end cannot be a whole EPB.
    while len(packets) < limit and pos + _EPB_MIN <= n:
        btype, length, iface, high, low, captured, original = head.unpack_from(buf, pos)
        if btype != EPB or length < _EPB_MIN or length % 4 or length > MAX_BLOCK or length > n - pos \
                or word.unpack_from(buf, pos + length - 4)[0] != length or captured > length - _EPB_MIN \
                or original > captured:  # cut by a snaplen: the reader's careful path says so
            break
        opts = pos + 28 + (captured + 3) // 4 * 4
        if opts + 8 <= pos + length and half.unpack_from(buf, opts)[0] == OPT_CUSTOM:
            break  # a time's bounds in a custom option: the careful path reads them
        packets.append((iface, high << 32 | low, bytes(buf[pos + 28 : pos + 28 + captured])))
        pos += length
    return packets, pos


def py_read_stamped(fd: int, poll_ns: int, wait_ns: int, /) -> tuple[bytes, int, int, int]:
    """One read of a port and its stamps, on time.monotonic_ns()'s clock: (data, quiet, t1, t2).

    Waits in looks of poll_ns for bytes; `quiet` is the end of the last look that found none (-1
    for none), an earliest time for what comes next. With bytes: t1 before the read, t2 after it;
    b"" with t1 0 when wait_ns passed first, b"" with t1 set when the port said it had bytes and
    had none (it went away). The compiled twin takes the stamps with the GIL released, so that a
    busy interpreter does not make them late.
    """
    now = time.monotonic_ns
    start, quiet = now(), -1
    while True:
        t_b = now()
        if not select.select([fd], [], [], poll_ns / 1e9)[0]:
            if _waiting(fd):
                continue  # a wait that timed out with bytes there after all: no proof of silence
            quiet = t_b + poll_ns  # the wait ended no earlier, with the port still empty
            if now() - start >= wait_ns:
                return b"", quiet, 0, 0
            continue
        t1 = now()
        try:
            data = os.read(fd, READ_SIZE)
        except BlockingIOError:
            continue  # taken by another reader of the port between the select and the read
        return data, quiet, t1, now()


def _waiting(fd: int) -> bool:
    """Bytes wait to be read (FIONREAD): a select() that timed out while its process was stopped
    and continued can say the port is empty when it is not."""
    import fcntl  # POSIX only, as the ports read this way are
    import termios

    try:
        (count,) = struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))
    except OSError:
        return False
    return bool(count > 0)


def py_checksum(data: Bytes, /) -> int:
    """The checksum of `data` (envelope.checksum, positional only as the compiled one)."""
    return _envelope()[3](data)


@functools.cache
def _envelope() -> tuple[bytes, bytes, int, Callable[[Bytes], int]]:
    """What the twins take from dissectors/envelope.py, imported at their first call: not at
    --version, which imports this module and no dissector."""
    from dissectors import envelope as e

    return e.COMMAND_HEADER, e.RESPONSE_HEADER, e.OVERHEAD, e.checksum


def _compiled() -> ModuleType | None:
    if os.environ.get("SERVOSHARK_PURE", "") not in ("", "0"):
        return None
    try:
        from analyzer import _core  # type: ignore[attr-defined]  # the optional extension
    except ImportError:
        return None
    module: ModuleType = _core
    return module


compiled = _compiled()  # the extension module in use, or None
frame_ends: Callable[[Bytes, int, Bytes], list[int]]
epb_scan: Callable[[Bytes, int, bool, int], tuple[list[tuple[int, int, bytes]], int]]
checksum: Callable[[Bytes], int]
read_stamped: Callable[[int, int, int], tuple[bytes, int, int, int]]
if compiled is not None:
    BACKEND = "compiled"
    frame_ends, epb_scan, checksum = compiled.frame_ends, compiled.epb_scan, compiled.checksum
    read_stamped = getattr(compiled, "read_stamped", py_read_stamped)  # not on Windows
else:
    BACKEND = "python"
    frame_ends, epb_scan, checksum, read_stamped = py_frame_ends, py_epb_scan, py_checksum, py_read_stamped
IN_USE = "compiled core" if compiled is not None else "pure-Python core"  # for --version
