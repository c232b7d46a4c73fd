"""Write the bundled captures. Run from the repository root: python captures/make_captures.py

Every capture is made from the dissectors' own specs and a fixed seed, so running
this again gives the same bytes. Their expected decodes are regenerated with
`pytest tests/test_golden.py --regen-golden`; review the diff before committing.
"""
from __future__ import annotations

import json
import random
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
        example = re.compile(r"0x(12 0x4c|05 0x1c)( 0x[0-9a-f]{2})+", re.I)
        lines = [ln for ln in DOCUMENT.read_text().splitlines() if example.fullmatch(ln)]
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


# -- check captures: master sessions laid out on a 115200 baud wire ------------------
SESSION_BAUD = 115200
MS = 1_000_000


def _cmd(name, *rules, gap=None, **fields) -> dict:
    """A command; it starts `gap` ms after the previous command started (default: the session's interval)."""
    data = build("command", name, **fields) if not isinstance(name, bytes) else name
    return {"data": data, "command": True, "gap": gap, "rules": rules}


def _rsp(name, *rules, late=None, **fields) -> dict:
    """A response (or any servo-side bytes); it starts `late` ms after the frame before it ended."""
    data = build("response", name, **fields) if not isinstance(name, bytes) else name
    return {"data": data, "command": False, "late": late, "rules": rules}


def _session(steps: list[dict], *, seed: int, start_ns: int, intervals=(6, 7, 8)) -> tuple[list[Chunk], dict]:
    """One chunk per frame, stamped at its last byte as a serial read is, and {rule: [record numbers]}.

    A command starts one of `intervals` ms after the previous one, later only when
    the wire is still busy then; a servo answers 0.35-0.45 ms after the frame before.
    A step with `split` = (at, pause_ms) is read in two chunks with a pause between.
    Every step is one record (frame or junk run), numbered from 1.
    """
    rng = random.Random(seed)
    ch = char_ns(SESSION_BAUD)
    chunks: list[Chunk] = []
    intended: dict[str, list[int]] = {}
    free, last_cmd = start_ns, None
    for n, step in enumerate(steps, 1):
        data = step["data"]
        turnaround = rng.randint(350_000, 450_000)
        if step["command"]:
            if last_cmd is None:
                t = start_ns
            elif step["gap"] is not None:
                t = last_cmd + round(step["gap"] * MS)
            else:
                t = max(last_cmd + rng.choice(intervals) * MS, free + 300_000)
                assert t - last_cmd <= 10 * MS, f"step {n}: the wire is busy for too long"
            last_cmd = t
        else:
            t = free + (turnaround if step["late"] is None else round(step["late"] * MS))
        at, pause_ms = step.get("split", (len(data), 0))
        first, second = data[:at], data[at:]
        chunks.append(Chunk(t + (len(first) - 1) * ch, first))
        free = t + len(first) * ch
        if second:
            t2 = free + round(pause_ms * MS)
            chunks.append(Chunk(t2 + (len(second) - 1) * ch, second))
            free = t2 + len(second) * ch
        for rule in step["rules"]:
            intended.setdefault(rule, []).append(n)
    return chunks, intended


def _write_pcapng(name: str, chunks: list[Chunk]) -> None:
    with open(HERE / name, "wb") as f:
        w = PcapngWriter(f, ["ttyUSB0"])
        for chunk in chunks:
            w.write(chunk)


def _monitor(servo: int, rng: random.Random, status: int = 0, position: int = 0) -> dict:
    return _rsp("data_monitor", servo_id=servo, voltage=7800 + rng.randint(-40, 40), current=rng.randint(10, 120),
                power=rng.randint(80, 900), temperature=1836 + rng.randint(-20, 20), status=status,
                position=position, turns=0)


def compliant_steps() -> list[dict]:
    """A master that follows the document: every command answered as it should be, 6-8 ms apart."""
    rng = random.Random(7)
    servos = (1, 2, 3)
    ack = lambda name, s: _rsp(name, servo_id=s, result=1)  # noqa: E731
    steps: list[dict] = []
    for s in servos:  # who is there
        steps += [_cmd("ping", servo_id=s), _rsp("ping", servo_id=s)]
    for s in servos:  # response switch on (data_id 33), so every action is acknowledged
        steps += [_cmd("write_data", servo_id=s, data_id=33, value=1),
                  _rsp("write_data", servo_id=s, data_id=33, result=1)]
    for s in servos:
        steps += [_cmd("read_data", servo_id=s, data_id=1), _rsp("read_data", servo_id=s, data_id=1,
                                                                   value=7800 + rng.randint(-40, 40))]
    steps += [_cmd("read_data", servo_id=1, data_id=4), _rsp("read_data", servo_id=1, data_id=4, value=1836),
              _cmd("read_data", servo_id=1, data_id=36), _rsp("read_data", servo_id=1, data_id=36, value=5),
              _cmd("read_position", servo_id=1), _rsp("read_position", servo_id=1, position=12),
              _cmd("read_multi_turn", servo_id=2), _rsp("read_multi_turn", servo_id=2, position=4899, turns=1),
              _cmd("data_monitor", servo_id=3), _monitor(3, rng)]
    # Moves with ramps of at least 20 ms that fit in the motion time (sections 7, 8, 11).
    steps += [_cmd("single_turn_time", servo_id=1, position=900, time=600, accel=100, decel=200, power=0),
              ack("single_turn_time", 1),
              _cmd("single_turn_speed", servo_id=2, position=-450, speed=2000, accel=50, decel=50, power=0),
              ack("single_turn_speed", 2),
              _cmd("multi_turn_time", servo_id=3, position=36000, time=2000, accel=200, decel=200, power=0),
              ack("multi_turn_time", 3),
              _cmd("read_position", servo_id=1), _rsp("read_position", servo_id=1, position=455)]
    # Stop (release) before set origin and reset loop; damping from the damping state (sections 14-17).
    steps += [_cmd("stop", servo_id=1, mode=0x10, power=0), ack("stop", 1),
              _cmd("set_origin", servo_id=1, reset=0), ack("set_origin", 1),
              _cmd("stop", servo_id=3, mode=0x10, power=0), ack("stop", 3),
              _cmd("reset_loop", servo_id=3), ack("reset_loop", 3),
              _cmd("stop", servo_id=2, mode=0x12, power=0), ack("stop", 2),
              _cmd("damping", servo_id=2, power=500), ack("damping", 2)]
    # A synchronous move, each servo acknowledging in record order (18.4).
    records = [dict(servo_id=s, position=300 * s, time=800, accel=100, decel=100, power=0) for s in servos]
    steps += [_cmd("sync", cmd=0x0B, length=11, count=3, records=records),
              *[ack("single_turn_time", s) for s in servos]]
    # A synchronous data monitor: one response per servo, in the order given.
    steps += [_cmd("sync", cmd=0x16, length=1, count=3, records=[dict(servo_id=s) for s in servos]),
              *[_monitor(s, rng, status=1, position=300 * s) for s in servos]]
    # Async write, one buffered move per servo, then activate (sections 19-20).
    steps += [_cmd("async_write")]
    for s in servos:
        steps += [_cmd("single_turn_basic", servo_id=s, position=-300 * s, time=1000, power=0),
                  ack("single_turn_basic", s)]
    steps += [_cmd("async_activate", action=0)]
    for s in servos:
        steps += [_cmd("data_monitor", servo_id=s), _monitor(s, rng, status=1, position=-300 * s)]
    steps += [_cmd("read_data", servo_id=1, data_id=5), _rsp("read_data", servo_id=1, data_id=5, value=0)]
    return steps


def compliant_pcapng() -> None:
    """A compliant master session at 115200 baud: `servoshark check` finds nothing to warn about."""
    chunks, _ = _session(compliant_steps(), seed=11, start_ns=1_765_000_100_000_000_000)
    _write_pcapng("compliant.pcapng", chunks)


def misbehaving_steps() -> list[dict]:
    """A master (and a bus) that breaks every rule of the catalog; each step names the rules it trips."""
    rng = random.Random(13)
    ack = lambda name, s, *rules, result=1: _rsp(name, *rules, servo_id=s, result=result)  # noqa: E731
    bad_checksum = bytearray(build("command", "read_position", servo_id=1))
    bad_checksum[-1] ^= 0x01
    speed = dict(position=100, speed=500, accel=100, decel=100, power=0)
    return [
        _cmd("ping", servo_id=1), _rsp("ping", servo_id=1),
        _cmd("write_data", "config.changed", servo_id=1, data_id=33, value=1),
        _rsp("write_data", servo_id=1, data_id=33, result=1),
        _cmd("ping", "param.servo_id", servo_id=0xFF),  # broadcast where 5.2 does not allow it
        _rsp(b"\x00\xff\x55", "bus.junk"),  # noise on the line
        _cmd(bytes(bad_checksum), "frame.checksum"),  # the servo ignores it
        _cmd(envelope("command", 0x01, b"\x01\x00"), "frame.length"),  # a ping cannot have length 2
        _cmd(envelope("command", 0x42, b"\x01"), "frame.unknown_command"),
        _cmd("wheel_mode", "frame.undocumented_command", servo_id=2, method=0x81, speed=90, value=0),
        _cmd("single_turn_basic", "param.position_range", servo_id=1, position=2000, time=500, power=0),
        ack("single_turn_basic", 1),
        _cmd("single_turn_time", "param.accel_min", servo_id=1, position=900, time=600, accel=10, decel=100, power=0),
        ack("single_turn_time", 1),
        _cmd("single_turn_time", "param.accel_exceeds_time", servo_id=1, position=0, time=600, accel=400, decel=400,
             power=0),
        ack("single_turn_time", 1),
        _cmd("single_turn_speed", "param.speed_zero", servo_id=1, **{**speed, "speed": 0}),
        ack("single_turn_speed", 1),
        _cmd("stop", "param.stop_mode", servo_id=1, mode=0x13, power=0),
        ack("stop", 1, "resp.failure", result=0),
        _cmd("write_data", "param.data_id", servo_id=1, data_id=1, value=7000),  # voltage is read-only
        _rsp("write_data", "resp.failure", servo_id=1, data_id=1, result=0),
        _cmd("write_data", "param.config_value", servo_id=1, data_id=37, value=2),  # a switch is 0 or 1
        _rsp("write_data", "resp.failure", servo_id=1, data_id=37, result=0),
        _cmd("set_origin", "seq.needs_stop", servo_id=1, reset=0),  # still holding since the moves
        ack("set_origin", 1),
        _cmd("async_activate", "seq.async_without_write", action=0),
        _cmd("async_write"),
        _cmd("single_turn_basic", servo_id=2, position=300, time=500, power=0),  # buffered
        _cmd("single_turn_basic", "seq.async_double_buffer", servo_id=2, position=600, time=500, power=0),
        _cmd("async_activate", "param.async_action", action=2),
        # 18.3's table length for 0x0c (13); the errata say 11.
        _cmd("sync", "seq.sync_inner_command", cmd=0x0C, length=13, count=2,
             records=[dict(servo_id=2, **speed), dict(servo_id=3, **speed)]),
        _cmd("sync", "param.sync_duplicate_servo", cmd=0x08, length=7, count=2,
             records=[dict(servo_id=2, position=0, time=500, power=0), dict(servo_id=2, position=50, time=500,
                                                                              power=0)]),
        _cmd("ping", "timing.command_interval", servo_id=2, gap=3), _rsp("ping", servo_id=2),
        _cmd("ping", "timing.command_interval_slow", servo_id=3, gap=14), _rsp("ping", servo_id=3),
        _cmd("read_position", servo_id=3),
        _rsp("read_position", "timing.response_latency", servo_id=3, position=-120, late=12),
        {**_cmd("ping", "timing.intra_frame_gap", servo_id=3, gap=60), "split": (3, 8.0)},
        _rsp("ping", servo_id=3),
        _cmd("read_position", "resp.missing", servo_id=2),  # servo 2 never answers it
        _cmd("ping", servo_id=3, gap=110), _rsp("ping", servo_id=3),  # after its timeout: missing, not yet the edge
        # cut by the next frame; not a command, so the next interval runs from the ping before it
        _cmd(build("command", "read_position", servo_id=3)[:4], "frame.truncated", gap=2),
        _cmd("ping", servo_id=1, gap=5), _rsp("ping", servo_id=1),
        _rsp("ping", "resp.unsolicited", servo_id=1),  # an echo, or a second master's servo
        _cmd("ping", servo_id=1),
        _cmd("ping", "resp.collision", servo_id=3, gap=6),  # sent before servo 1 answered
        _rsp("ping", servo_id=1), _rsp("ping", servo_id=3),
        # The vendor SDKs' habit: the next question to a servo before its answer to the last came.
        _cmd("read_position", servo_id=1),
        _cmd("ping", "resp.collision", servo_id=1, gap=5),
        _rsp("read_position", servo_id=1, position=40), _rsp("ping", servo_id=1),
        _cmd("sync", cmd=0x16, length=1, count=2, records=[dict(servo_id=1), dict(servo_id=3)]),
        _monitor(3, rng), {**_monitor(1, rng), "rules": ("resp.out_of_order",)},  # 18.4: in record order
        _cmd("data_monitor", servo_id=2), {**_monitor(2, rng, status=0b0000_0100), "rules": ("servo.protection",)},
        _cmd(build("command", "data_monitor", servo_id=3)[:4], "capture.edge"),  # the capture ends inside it
    ]


def misbehaving_pcapng() -> None:
    """Every rule of the catalog tripped at least once; the intended findings go to expected/."""
    from analyzer.rules import RULES

    chunks, intended = _session(misbehaving_steps(), seed=17, start_ns=1_765_000_200_000_000_000)
    _write_pcapng("misbehaving.pcapng", chunks)
    assert set(intended) == set(RULES), set(RULES) ^ set(intended)
    rows = [f"  {json.dumps(rid)}: {json.dumps(intended[rid])}" for rid in RULES]  # one rule a line, catalog order
    (HERE / "expected" / "misbehaving.rules.json").write_text("{\n" + ",\n".join(rows) + "\n}\n")


if __name__ == "__main__":
    document_examples()
    polling_pcapng()
    noisy_bin()
    logic2_csv()
    compliant_pcapng()
    misbehaving_pcapng()
    print("wrote", ", ".join(sorted(p.name for p in HERE.iterdir() if p.suffix in (".txt", ".pcapng", ".bin", ".csv"))))
