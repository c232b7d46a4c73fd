"""pcapng of decoded records: one Enhanced Packet Block per frame and per junk run (`decode -w`).

Read back, the file gives the same bytes at the same times: each block is stamped
with its record's last byte, and a frame whose times are bounds of some width carries
them in a custom option (sources.pcapng), so that it checks as the original did. A command is outbound and a
response inbound (epb_flags); a record's findings are its packet comments, which
Wireshark shows as frame.comment. The capture's interfaces are kept (a tap's two
lines stay two interfaces, under their names), at ns resolution, which holds any
source's times exactly. A record
without a time (from a raw capture) is a Simple Packet Block, which has no time,
so that none is made up; it has no options either. So is a record whose time an
Enhanced Packet Block cannot hold (before 1970, after 2554: a hex text's negative
or huge stamps), with a warning the first time.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import BinaryIO

from analyzer.model import COMMAND, Decoded, Event, bounds_of
from analyzer.sources.pcapng import EPB_INBOUND, EPB_OUTBOUND, PcapngWriter, frame_bounds


class FrameWriter:
    def __init__(self, stream: BinaryIO, interfaces: Sequence[str] = ("servoshark",),
                 warn: Callable[[str], None] | None = None) -> None:
        self._writer = PcapngWriter(stream, interfaces)
        self._several = len(interfaces) > 1  # channels 1, 2, ... are interfaces 0, 1, ... (as PcapngWriter's)
        self._warn = warn

    def write(self, ev: Event) -> None:
        item = ev.item
        bounds = b""
        if isinstance(item, Decoded):
            f = item.frame
            raw, t_end, channel = f.raw, f.t_end_ns, f.channel
            flags = EPB_OUTBOUND if f.kind == COMMAND else EPB_INBOUND
            if t_end is not None and f.t_ns is not None and not (
                    f.t_lo_ns == f.t_hi_ns == f.t_ns and f.end_lo_ns == f.end_hi_ns == t_end and not f.gap_hi_ns):
                bounds = frame_bounds(t_end, bounds_of(f))
        else:
            raw, t_end, flags, channel = item.raw, item.t_end_ns, None, item.channel
        if t_end is None:
            self._writer.simple_packet(raw)
            return
        comments = [f"{x.severity} {x.rule}: {x.message}" for x in ev.findings]
        iface = max(0, channel - 1) if self._several else 0
        if not self._writer.packet(iface, t_end, raw, flags=flags, comments=comments, bounds=bounds) \
                and self._warn is not None:
            self._warn(f"record {ev.n} is at {t_end / 1e9:.9f} s, a time pcapng cannot hold: written without "
                       "a time (a simple packet), as are any more such records")
            self._warn = None

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
