"""pcapng of decoded records: one Enhanced Packet Block per frame and per junk run (`decode -w`).

Read back, the file gives the same bytes at the same times: each block is stamped
with its record's last byte, as a serial read is. A command is outbound and a
response inbound (epb_flags); a record's findings are its packet comments, which
Wireshark shows as frame.comment. Every record is on one interface. A record
without a time (from a raw capture) is a Simple Packet Block, which has no time,
so that none is made up; it has no options either.
"""
from __future__ import annotations

from typing import BinaryIO

from analyzer.model import COMMAND, Decoded, Event
from analyzer.sources.pcapng import EPB_INBOUND, EPB_OUTBOUND, PcapngWriter


class FrameWriter:
    def __init__(self, stream: BinaryIO, interface: str = "servoshark") -> None:
        self._writer = PcapngWriter(stream, (interface,))

    def write(self, ev: Event) -> None:
        item = ev.item
        if isinstance(item, Decoded):
            f = item.frame
            raw, t_end, flags = f.raw, f.t_end_ns, EPB_OUTBOUND if f.kind == COMMAND else EPB_INBOUND
        else:
            raw, t_end, flags = item.raw, item.t_end_ns, None
        if t_end is None:
            self._writer.simple_packet(raw)
            return
        comments = [f"{x.severity} {x.rule}: {x.message}" for x in ev.findings]
        self._writer.packet(0, t_end, raw, flags=flags, comments=comments)

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()
