"""Write the bundled captures. Run from the repository root: python captures/make_captures.py

Every capture is made from the dissectors' own specs and a fixed seed, so running
this again gives the same bytes. Their expected decodes are regenerated with
`pytest tests/test_golden.py --regen-golden`; review the diff before committing.
"""
from __future__ import annotations

import re
from pathlib import Path

from analyzer.model import Chunk
from analyzer.pipeline import char_ns
from analyzer.sources.pcapng import PcapngWriter
from analyzer.synth import polling
from dissectors import build
from dissectors.common import envelope

HERE = Path(__file__).resolve().parent
DOCUMENT = HERE.parent.parent / "shared" / "protocol" / "bus-servo-protocol-v1.0.25.txt"


def document_examples() -> None:
    """The document's 25 example packets, in its own hex form, 5 ms apart."""
    if DOCUMENT.exists():
        lines = [ln for ln in DOCUMENT.read_text().splitlines() if re.fullmatch(r"0x(12 0x4c|05 0x1c)( 0x[0-9a-f]{2})+", ln, re.I)]
    else:  # keep the committed file when the document is not beside the repository
        return
    with open(HERE / "document-examples.txt", "w") as f:
        f.write("# The 25 example packets of bus-servo-protocol-v1.0.25, in document order, 5 ms apart.\n")
        for i, ln in enumerate(lines):
            f.write(f"{i * 0.005:.6f} {ln}\n")


def polling_pcapng() -> None:
    """A master polling servos 0-2 every 7 ms at 115200 baud, one pcapng block per frame."""
    with open(HERE / "polling.pcapng", "wb") as f:
        w = PcapngWriter(f, ["ttyUSB0"])
        for chunk in polling((0, 1, 2), cycles=10, start_ns=1_765_000_000_000_000_000):
            w.write(chunk)


def noisy_bin() -> bytes:
    """A raw capture with every splitter recovery case, no times."""
    ping = build("command", "ping", servo_id=1)
    corrupted = bytearray(build("command", "read_position", servo_id=1))
    corrupted[4] ^= 0x40  # a flipped bit in the content
    monitor = build("response", "data_monitor", servo_id=2, voltage=7400, current=120, power=880,
                    temperature=1190, status=0b0000_0100, position=0x4C12, turns=0)
    sync = build("command", "sync", cmd=0x08, length=7, count=2, records=[
        dict(servo_id=1, position=300, time=1000, power=0), dict(servo_id=2, position=-600, time=1000, power=0)])
    parts = [
        b"\x00\xff\x55",                                  # junk before a frame
        ping,
        monitor,                                          # 12 4c inside the payload
        bytes(corrupted), ping,                           # bad checksum, then a good frame
        b"\x12\x4c\x0b\x0b\x00", ping,                    # false header whose length would swallow the ping
        envelope("command", 0x42, b"\x07"),               # unknown cmd_id 0x42, good checksum
        build("command", 0x07, servo_id=1, method=0x81, speed=90, value=0),  # undocumented wheel mode
        envelope("command", 0x01, b"\x01\x00"),           # ping with a length it cannot have
        sync,
        b"\x12",                                          # a lone first header byte
        build("command", "read_data", servo_id=3, data_id=36),
        build("response", "read_data", servo_id=3, data_id=36, value=5),
        build("command", "data_monitor", servo_id=2)[:4],  # cut off by the end of the capture
    ]
    data = b"".join(parts)
    (HERE / "noisy.bin").write_bytes(data)
    return data


def logic2_csv() -> None:
    """A Saleae Logic 2 async-serial export at 1 Mbaud: per-byte exact times."""
    frames = [
        build("command", "ping", servo_id=0), build("response", "ping", servo_id=0),
        build("command", "write_data", servo_id=0, data_id=33, value=1),
        build("response", "write_data", servo_id=0, data_id=33, result=1),
        build("command", "single_turn_time", servo_id=0, position=900, time=600, accel=100, decel=200, power=0),
        build("response", "single_turn_time", servo_id=0, result=1),
        build("command", "read_data", servo_id=0, data_id=4),
        build("response", "read_data", servo_id=0, data_id=4, value=1836),
    ]
    byte_ns = char_ns(1_000_000)
    t = 1_000_000  # 1 ms into the recording
    rows = ["name,type,start_time,duration,data"]
    for i, frame in enumerate(frames):
        for b in frame:
            rows.append(f"Async Serial,data,{t / 1e9:.9f},{9e-06:.9f},0x{b:02X}")
            t += byte_ns
        t += 300_000 if i % 2 == 0 else 5_000_000  # turnaround, then the command interval
    (HERE / "logic2.csv").write_text("\n".join(rows) + "\n")


if __name__ == "__main__":
    document_examples()
    polling_pcapng()
    noisy_bin()
    logic2_csv()
    print("wrote", ", ".join(sorted(p.name for p in HERE.iterdir() if p.suffix in (".txt", ".pcapng", ".bin", ".csv"))))
