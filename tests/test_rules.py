"""Every rule of the catalog fires on the frames it is about and stays quiet on a near-identical stream.

Streams are lists of frames built with `dissectors.build`, laid out on a 115200
baud wire by `lay_out`: a command starts 7 ms after the previous one (or, when
the wire is still busy, 0.4 ms after it is free), a response 0.4 ms after the
frame before it ends. `Gap`, `Late` and `Split` change that where a test needs to.
"""
from __future__ import annotations

from typing import NamedTuple

import pytest

from analyzer.analysis import Analyzer, analyze
from analyzer.model import ESTIMATED, Chunk
from analyzer.options import MS, Options
from analyzer.pipeline import char_ns, decode
from analyzer.rules import RULES
from dissectors import build
from dissectors.envelope import envelope

CHAR = char_ns(115200)
START = 1_700_000_000_000_000_000
INTERVAL = 7 * MS
TURNAROUND = 400_000


def cmd(name, **fields) -> bytes:
    return build("command", name, **fields)


def rsp(name, **fields) -> bytes:
    return build("response", name, **fields)


class Gap(NamedTuple):
    """The next command starts `ms` after the previous command started."""
    ms: float


class Late(NamedTuple):
    """The next frame starts `ms` after the one before it ended."""
    ms: float


class Split(NamedTuple):
    """A frame read in two chunks, the second `pause_ms` after the first ends."""
    data: bytes
    at: int
    pause_ms: float


def lay_out(items, timed: bool = True) -> list[Chunk]:
    """Timed chunks for a list of frames (bytes), Gap, Late and Split items."""
    chunks: list[Chunk] = []
    free = START  # when the wire is next free
    last_cmd: int | None = None
    gap = late = None
    for item in items:
        if isinstance(item, Gap):
            gap = round(item.ms * MS)
            continue
        if isinstance(item, Late):
            late = round(item.ms * MS)
            continue
        data = item.data if isinstance(item, Split) else item
        if late is not None:
            t = free + late
        elif data[:2] == b"\x12\x4c":
            t = START if last_cmd is None else last_cmd + (INTERVAL if gap is None else gap)
            if gap is None:
                t = max(t, free + TURNAROUND)
        else:
            t = free + TURNAROUND
        if data[:2] == b"\x12\x4c":
            last_cmd = t
        gap = late = None
        if isinstance(item, Split):
            first, second = data[: item.at], data[item.at:]
            t2 = t + len(first) * CHAR + round(item.pause_ms * MS)
            chunks += [Chunk(t, first, start=True), Chunk(t2, second, start=True)]
            free = t2 + len(second) * CHAR
        else:
            chunks.append(Chunk(t, data, start=True))
            free = t + len(data) * CHAR
    if not timed:
        chunks = [Chunk(None, c.data) for c in chunks]
    return chunks


def events(items, timed: bool = True, quality: str = "exact", **options):
    """Laid out with exact times (a logic analyser's), unless told otherwise."""
    return list(analyze(decode(lay_out(items, timed)), Options(**options), quality if timed else "none"))


def fired(items, timed: bool = True, quality: str = "exact", **options) -> dict[str, list[int]]:
    """rule id -> the first frame of each of its findings, in output order."""
    out: dict[str, list[int]] = {}
    for ev in events(items, timed, quality, **options):
        for f in ev.findings:
            out.setdefault(f.rule, []).append(f.frames[0])
    return out


# -- building blocks --------------------------------------------------------
def ping(servo=1):
    return [cmd("ping", servo_id=servo), rsp("ping", servo_id=servo)]


def read_pos(servo=1, position=0):
    return [cmd("read_position", servo_id=servo), rsp("read_position", servo_id=servo, position=position)]


def move(servo=1, position=300, time=500):
    return cmd("single_turn_basic", servo_id=servo, position=position, time=time, power=0)


def move_time(servo=1, position=300, time=600, accel=100, decel=100):
    return cmd("single_turn_time", servo_id=servo, position=position, time=time, accel=accel, decel=decel, power=0)


def ack(name, servo=1, result=1):
    return rsp(name, servo_id=servo, result=result)


def monitor_rsp(servo=1, status=0, temperature=1836):
    return rsp("data_monitor", servo_id=servo, voltage=7800, current=30, power=200, temperature=temperature,
               status=status, position=0, turns=0)


def stop(servo=1, mode=0x10):
    return cmd("stop", servo_id=servo, mode=mode, power=0)


def sync(inner, length, records):
    return cmd("sync", cmd=inner, length=length, count=len(records), records=records)


def bad_checksum(frame: bytes) -> bytes:
    return frame[:-1] + bytes(((frame[-1] + 1) & 0xFF,))


ST_BASIC = [dict(servo_id=1, position=300, time=1000, power=0), dict(servo_id=2, position=-300, time=1000, power=0)]
SPEED = dict(position=300, speed=500, accel=100, decel=100, power=0)

# rule id -> (stream where it fires, the frames it fires on, near-identical stream where it is quiet)
CASES = {
    "frame.checksum": (
        [*ping(), bad_checksum(cmd("read_position", servo_id=1)), *ping()], [3],
        [*ping(), *read_pos(), *ping()]),
    "frame.length": (
        [envelope("command", 0x01, b"\x01\x00"), *ping()], [1],
        [*ping(), *ping()]),
    "frame.unknown_command": (
        [envelope("command", 0x42, b"\x01"), *ping()], [1],
        [envelope("command", 0x01, b"\x01"), rsp("ping", servo_id=1), *ping()]),
    "frame.undocumented_command": (
        [cmd(0x07, servo_id=1, method=0x81, speed=90, value=0), *ping()], [1],
        [move(), *ping()]),
    "frame.truncated": (
        [*ping(), cmd("read_position", servo_id=1)[:4], *ping()], [3],
        [*ping(), *read_pos(), *ping()]),
    "bus.junk": (
        [*ping(), b"\x00\xff\x55", *ping()], [3],
        [*ping(), *ping()]),
    "capture.edge": (
        [rsp("ping", servo_id=1), *ping(2)], [1],
        [*ping(1), *ping(2)]),
    "param.servo_id": (
        [cmd("ping", servo_id=0xFF), *ping(2)], [1],
        [*ping(0xFE), *ping(2)]),
    "param.position_range": (
        [move(position=1801), *ping()], [1],
        [move(position=1800), *ping()]),
    "param.accel_min": (
        [move_time(accel=19), *ping()], [1],
        [move_time(accel=20), *ping()]),
    "param.accel_exceeds_time": (
        [move_time(time=400, accel=200, decel=201), *ping()], [1],
        [move_time(time=400, accel=200, decel=200), *ping()]),
    "param.speed_zero": (
        [cmd("single_turn_speed", servo_id=1, **{**SPEED, "speed": 0}), *ping()], [1],
        [cmd("single_turn_speed", servo_id=1, **SPEED), *ping()]),
    "param.stop_mode": (
        [stop(mode=0x13), *ping()], [1],
        [stop(mode=0x12), *ping()]),
    "param.async_action": (
        [cmd("async_write"), move(), cmd("async_activate", action=2), *ping()], [3],
        [cmd("async_write"), move(), cmd("async_activate", action=1), *ping()]),
    "param.data_id": (
        [cmd("write_data", servo_id=1, data_id=5, value=0), *ping()], [1],
        [cmd("write_data", servo_id=1, data_id=37, value=0), *ping()]),
    "param.config_value": (
        [cmd("write_data", servo_id=1, data_id=37, value=2), *ping()], [1],
        [cmd("write_data", servo_id=1, data_id=37, value=1), *ping()]),
    "seq.needs_stop": (
        [move(), stop(mode=0x11), cmd("set_origin", servo_id=1, reset=0), *ping()], [3],
        [move(), stop(mode=0x10), cmd("set_origin", servo_id=1, reset=0), *ping()]),
    "seq.async_without_write": (
        [move(), cmd("async_activate", action=0), *ping()], [2],
        [cmd("async_write"), move(), cmd("async_activate", action=0), *ping()]),
    "seq.async_double_buffer": (
        [cmd("async_write"), move(1), move(1), cmd("async_activate", action=0)], [3],
        [cmd("async_write"), move(1), move(2), cmd("async_activate", action=0)]),
    "seq.sync_inner_command": (
        [sync(0x0C, 13, [dict(servo_id=1, **SPEED), dict(servo_id=2, **SPEED)]), *ping()], [1],
        [sync(0x0C, 11, [dict(servo_id=1, **SPEED), dict(servo_id=2, **SPEED)]), *ping()]),
    "param.sync_duplicate_servo": (
        [sync(0x08, 7, [ST_BASIC[0], {**ST_BASIC[1], "servo_id": 1}]), *ping()], [1],
        [sync(0x08, 7, ST_BASIC), *ping()]),
    "timing.command_interval": (
        [*ping(1), Gap(4.9), *ping(2)], [3],
        [*ping(1), Gap(5.0), *ping(2)]),
    "timing.command_interval_slow": (
        [*ping(1), Gap(10.1), *ping(2)], [3],
        [*ping(1), Gap(10.0), *ping(2)]),
    "timing.intra_frame_gap": (
        [*ping(1), Split(cmd("ping", servo_id=2), 3, 1.0), rsp("ping", servo_id=2)], [3],
        [*ping(1), Split(cmd("ping", servo_id=2), 3, 0.2), rsp("ping", servo_id=2)]),
    "timing.response_latency": (
        [cmd("ping", servo_id=1), Late(10.5), rsp("ping", servo_id=1)], [2],
        [cmd("ping", servo_id=1), Late(9.5), rsp("ping", servo_id=1)]),
    "resp.missing": (
        [cmd("read_position", servo_id=1), *ping(2), Gap(120), *ping(2)], [1],
        [*read_pos(1), *ping(2), Gap(120), *ping(2)]),
    "resp.unsolicited": (
        [*ping(1), rsp("ping", servo_id=1), *ping(2)], [3],
        [*ping(1), *ping(2)]),
    "resp.collision": (
        [cmd("ping", servo_id=1), Gap(6), cmd("ping", servo_id=2), rsp("ping", servo_id=1),
         rsp("ping", servo_id=2)], [2],
        [cmd("ping", servo_id=1), rsp("ping", servo_id=1), Gap(6), cmd("ping", servo_id=2),
         rsp("ping", servo_id=2)]),
    "resp.out_of_order": (
        [sync(0x16, 1, [dict(servo_id=1), dict(servo_id=2)]), monitor_rsp(2), monitor_rsp(1), *ping(3)], [3],
        [sync(0x16, 1, [dict(servo_id=1), dict(servo_id=2)]), monitor_rsp(1), monitor_rsp(2), *ping(3)]),
    "resp.failure": (
        [move(), ack("single_turn_basic", result=0), *ping()], [2],
        [move(), ack("single_turn_basic", result=1), *ping()]),
    "servo.protection": (
        [cmd("data_monitor", servo_id=1), monitor_rsp(status=0b0000_0100), *ping()], [2],
        [cmd("data_monitor", servo_id=1), monitor_rsp(status=0b0000_0011), *ping()]),
    "config.changed": (
        [cmd("write_data", servo_id=1, data_id=33, value=1), rsp("write_data", servo_id=1, data_id=33, result=1),
         *ping()], [1],
        [cmd("write_data", servo_id=1, data_id=38, value=9000), *ping()]),
}


def test_the_table_covers_the_whole_catalog():
    assert set(CASES) == set(RULES)


@pytest.mark.parametrize("rule_id", list(CASES))
def test_rule_fires_on_its_frames(rule_id):
    stream, frames, _ = CASES[rule_id]
    assert fired(stream).get(rule_id) == frames


@pytest.mark.parametrize("rule_id", list(CASES))
def test_rule_quiet_on_near_identical_stream(rule_id):
    _, _, stream = CASES[rule_id]
    assert fired(stream) == {}


# The catalog of DESIGN "Analysis": ids and severities are a public contract.
CATALOG = {
    "frame.checksum": "error", "frame.length": "error", "frame.unknown_command": "warning",
    "frame.undocumented_command": "info", "frame.truncated": "error", "bus.junk": "warning",
    "capture.edge": "info",
    "param.servo_id": "error", "param.position_range": "error", "param.accel_min": "warning",
    "param.accel_exceeds_time": "warning", "param.speed_zero": "warning", "param.stop_mode": "error",
    "param.async_action": "error", "param.data_id": "error", "param.config_value": "error",
    "seq.needs_stop": "warning", "seq.async_without_write": "warning", "seq.async_double_buffer": "info",
    "seq.sync_inner_command": "error", "param.sync_duplicate_servo": "error",
    "timing.command_interval": "warning", "timing.command_interval_slow": "info",
    "timing.intra_frame_gap": "warning", "timing.response_latency": "info", "resp.missing": "warning",
    "resp.unsolicited": "error", "resp.collision": "error", "resp.out_of_order": "warning", "resp.failure": "warning",
    "servo.protection": "warning", "config.changed": "info",
}


def test_catalog_ids_order_and_severities_match_design():
    assert list(RULES) == list(CATALOG)
    assert {r.id: r.severity for r in RULES.values()} == CATALOG
    assert all(r.section and r.description for r in RULES.values())


def test_findings_carry_the_rule_severity_and_section():
    stream, _, _ = CASES["param.stop_mode"]
    (f,) = [f for ev in events(stream) for f in ev.findings]
    assert (f.rule, f.severity, f.section, f.frames) == ("param.stop_mode", "error", "14.2", (1,))
    assert "0x13" in f.message


def test_levels_option_changes_severity_or_switches_a_rule_off():
    stream, _, _ = CASES["param.stop_mode"]
    (f,) = [f for ev in events(stream, levels={"param.stop_mode": "warning"}) for f in ev.findings]
    assert f.severity == "warning"
    assert fired(stream, levels={"param.stop_mode": "off"}) == {}
    with pytest.raises(KeyError):
        events(stream, levels={"param.no_such_rule": "off"})


# -- frames ------------------------------------------------------------------
def test_a_damaged_response_answers_its_command():
    got = fired([cmd("read_position", servo_id=1), bad_checksum(rsp("read_position", servo_id=1, position=5)),
                 Gap(101), *ping(2)])
    assert got == {"frame.checksum": [2]}  # answered, damaged: not also missing


def test_truncated_at_the_end_of_the_capture_is_the_capture_edge():
    evs = events([*ping(), cmd("data_monitor", servo_id=1)[:4]])
    assert [(e.n, f.rule, f.severity) for e in evs for f in e.findings] == [(3, "capture.edge", "info")]
    assert "only 4 of 6 bytes: the capture ended inside this frame" in evs[2].findings[0].message


def test_bytes_before_the_first_frame_are_the_capture_edge():
    # The tail of a frame that began before the capture did.
    tail = cmd("read_position", servo_id=1)[3:]
    evs = events([tail, *ping(1)])
    assert evs[0].item.reason == "capture_start"
    assert [(e.n, f.rule, f.severity) for e in evs for f in e.findings] == [(1, "capture.edge", "info")]
    # Later, or as long as a frame can be, they are junk.
    assert fired([*ping(1), tail, *ping(1)]) == {"bus.junk": [3]}
    assert fired([b"\x00" * 4000, *ping(1)]) == {"bus.junk": [1]}


def test_a_header_byte_at_the_very_end_is_the_capture_edge():
    for first in (b"\x12", b"\x05"):
        evs = events([*ping(1), first])
        assert evs[-1].item.reason == "capture_end"
        assert [(e.n, f.rule) for e in evs for f in e.findings] == [(3, "capture.edge")]
    # Not at the end, or after other noise, it is junk.
    assert fired([*ping(1), b"\x12", *ping(1)]) == {"bus.junk": [3]}
    assert fired([*ping(1), b"\x00\x12"]) == {"bus.junk": [3]}


def test_a_frame_cut_short_by_the_next_gets_no_meaning():
    # A false header 12 4C 08 07 and three noise bytes: not a move of servo 0x99 beyond its range.
    false = b"\x12\x4c\x08\x07\x99\xff\x7f"
    stream = [*ping(1), false, Gap(3), *ping(2)]
    evs = events(stream)
    d = evs[2].item
    assert d.frame.truncated and d.servo is None and d.fields == {} and d.units == {}
    assert fired(stream) == {"frame.truncated": [3]}
    assert evs[2].interval_ns is None and evs[3].interval_ns is not None
    from analyzer.analysis import Analyzer
    a = Analyzer()
    for item in decode(lay_out(stream)):
        a.feed(item)
    assert set(a.state.servos) == {1, 2}


def test_response_of_the_wrong_length():
    # Section 6.3's two-byte form for write data; ERRATA 15 says three.
    got = fired([cmd("write_data", servo_id=1, data_id=33, value=1), envelope("response", 0x04, b"\x01\x01")])
    assert got["frame.length"] == [2]


# -- parameters ----------------------------------------------------------------
@pytest.mark.parametrize("frame,fires", [
    (cmd("read_data", servo_id=0xFF, data_id=1), True),
    (cmd("read_position", servo_id=0xFF), True),
    (cmd("stop", servo_id=0xFF, mode=0x10, power=0), True),
    (sync(0x08, 7, [ST_BASIC[0], {**ST_BASIC[1], "servo_id": 0xFF}]), True),
    (move(0xFF), False),  # "0xff represents all online servos" (6.2-8.2, 10.2-12.2)
    (cmd("multi_turn_basic", servo_id=0xFF, position=0, time=100, power=0), False),
    (cmd("read_data", servo_id=0xFE, data_id=1), False),  # ERRATA 2: 0..254 are valid ids
])
def test_servo_id(frame, fires):
    assert ("param.servo_id" in fired([frame])) == fires


@pytest.mark.parametrize("frame,fires", [
    (move(position=-1801), True),
    (move(position=-1800), False),
    (cmd("multi_turn_basic", servo_id=1, position=3_686_401, time=100, power=0), True),
    (cmd("multi_turn_basic", servo_id=1, position=-3_686_400, time=100, power=0), False),
    (cmd("multi_turn_speed", servo_id=1, position=-3_686_401, speed=100, accel=20, decel=20, power=0), True),
    (sync(0x08, 7, [ST_BASIC[0], {**ST_BASIC[1], "position": 1801}]), True),
])
def test_position_range(frame, fires):
    assert ("param.position_range" in fired([frame])) == fires


def test_accel_min_zero_means_no_ramp_and_decel_counts_too():
    assert fired([move_time(accel=0, decel=0)]) == {}
    assert fired([move_time(decel=1)]) == {"param.accel_min": [1]}
    sp = cmd("multi_turn_speed", servo_id=1, position=100, speed=100, accel=19, decel=19, power=0)
    found = [f for ev in events([sp]) for f in ev.findings]
    assert [(f.rule, f.frames, f.message.split()[0]) for f in found] == [
        ("param.accel_min", (1,), "accel"), ("param.accel_min", (1,), "decel")]


def test_accel_exceeds_time_in_a_sync_record():
    rec = dict(servo_id=2, position=0, time=100, accel=60, decel=60, power=0)
    got = fired([sync(0x0B, 11, [dict(rec, servo_id=1, time=200), rec])])
    assert got == {"param.accel_exceeds_time": [1]}


def test_data_id_unknown_on_read_and_write():
    assert fired([cmd("read_data", servo_id=1, data_id=60), rsp("read_data", servo_id=1, data_id=60, value=0)]) \
        == {"param.data_id": [1]}
    for data_id in (1, 2, 3, 4, 5):
        assert fired([cmd("write_data", servo_id=1, data_id=data_id, value=1)]) == {"param.data_id": [1]}
    assert fired([*[f for d in (1, 5, 33, 36) for f in (cmd("read_data", servo_id=1, data_id=d),
                                                         rsp("read_data", servo_id=1, data_id=d, value=1))]]) == {}


@pytest.mark.parametrize("data_id,value,fires", [
    (36, 0, True), (36, 9, True), (36, 8, False), (36, 1, False),
    (34, 254, False), (33, 2, True), (46, 2, True), (48, 1, False), (51, 1801, True), (52, -1800, False),
])
def test_config_value_ranges(data_id, value, fires):
    got = fired([cmd("write_data", servo_id=1, data_id=data_id, value=value)])
    assert ("param.config_value" in got) == fires


def test_config_value_of_the_wrong_size():
    # Stall power limit is a u16; a write with one value byte.
    frame = envelope("command", 0x04, bytes((1, 38, 5)))
    assert fired([frame]) == {"param.config_value": [1]}


# -- sequences -----------------------------------------------------------------
@pytest.mark.parametrize("before,frame,fires", [
    ([move()], cmd("reset_loop", servo_id=1), True),
    ([move()], cmd("damping", servo_id=1, power=500), True),
    ([stop(mode=0x10)], cmd("reset_loop", servo_id=1), False),
    ([stop(mode=0x12)], cmd("damping", servo_id=1, power=500), False),  # 16.2: damping state is fine
    ([stop(mode=0x12)], cmd("set_origin", servo_id=1, reset=0), True),  # 17.2: released only
    ([], cmd("set_origin", servo_id=1, reset=0), False),  # nothing seen yet: no claim
    ([move(2)], cmd("set_origin", servo_id=1, reset=0), False),  # another servo holds
    ([sync(0x08, 7, ST_BASIC)], cmd("reset_loop", servo_id=2), True),
    ([move(), stop(mode=0x10), move()], cmd("set_origin", servo_id=1, reset=0), True),
    ([stop(mode=0x10), cmd("async_write"), move()], cmd("set_origin", servo_id=1, reset=0), False),  # buffered
    ([stop(mode=0x10), cmd("async_write"), move(), cmd("async_activate", action=0)],
     cmd("set_origin", servo_id=1, reset=0), True),
    ([stop(mode=0x10), cmd("async_write"), move(), cmd("async_activate", action=1)],
     cmd("set_origin", servo_id=1, reset=0), False),  # cancelled
    ([stop(mode=0x10), bad_checksum(move())], cmd("set_origin", servo_id=1, reset=0), False),
])
def test_needs_stop(before, frame, fires):
    got = fired([*before, frame])
    assert got.get("seq.needs_stop", []) == ([len(before) + 1] if fires else [])


def test_async_without_write_after_an_activate():
    got = fired([cmd("async_write"), move(), cmd("async_activate", action=0), cmd("async_activate", action=0)])
    assert got == {"seq.async_without_write": [4]}


def test_async_double_buffer_only_while_armed():
    got = fired([cmd("async_write"), move(1), move(2), move(1), move(2), cmd("async_activate", action=0),
                 move(1)])
    assert got == {"seq.async_double_buffer": [4, 5]}


@pytest.mark.parametrize("frame", [
    envelope("command", 0x19, bytes((0x0A, 1, 2, 1, 2))),  # read position is not a sync command
    envelope("command", 0x19, bytes((0x16, 1, 3, 1, 2))),  # n says 3, two records follow
    envelope("command", 0x19, bytes((0x08,))),  # too short for cmd, d, n
])
def test_sync_inner_command_variants(frame):
    assert "seq.sync_inner_command" in fired([frame])


# -- timing --------------------------------------------------------------------
def test_latency_finding_is_on_the_response_and_names_its_command():
    evs = events([cmd("ping", servo_id=1), Late(12), rsp("ping", servo_id=1)])
    (f,) = evs[1].findings
    assert (f.rule, f.frames) == ("timing.response_latency", (2, 1)) and not evs[0].findings


def test_command_interval_is_start_to_start_across_responses():
    # A data monitor response takes 1.8 ms; the next command 4 ms after the first is still too soon.
    stream = [cmd("data_monitor", servo_id=1), monitor_rsp(), Gap(4), *ping(2)]
    (f,) = [f for ev in events(stream) for f in ev.findings]
    assert (f.rule, f.frames) == ("timing.command_interval", (3, 1))


def test_interval_beyond_the_burst_gap_is_a_new_burst():
    assert fired([*ping(1), Gap(50), *ping(2), Gap(50.1), *ping(3)]) == {"timing.command_interval_slow": [3]}


def test_timing_thresholds_are_options():
    stream = [*ping(1), Gap(4), *ping(2), Gap(9), *ping(3)]
    assert fired(stream) == {"timing.command_interval": [3]}
    assert fired(stream, interval_min_ns=3 * MS, interval_max_ns=8 * MS) == {"timing.command_interval_slow": [5]}
    late = [cmd("ping", servo_id=1), Late(3), rsp("ping", servo_id=1)]
    assert fired(late) == {}
    assert fired(late, latency_max_ns=2 * MS) == {"timing.response_latency": [2]}
    split = [Split(cmd("ping", servo_id=1), 2, 0.5), rsp("ping", servo_id=1)]
    assert fired(split) == {"timing.intra_frame_gap": [1]}
    assert fired(split, gap_chars=6) == {}


def test_a_pause_inside_a_frame_from_serial_reads_is_a_finding_only_beyond_its_bounds():
    ping1, pong = cmd("ping", servo_id=1), rsp("ping", servo_id=1)

    def run(look_ns: int) -> Analyzer:
        # ping split over two reads 3 ms apart; the port was last seen empty `look_ns` after the first
        t = START + 10 * MS
        chunks = [Chunk(t, ping1[:3], prev_ns=t - MS), Chunk(t + 3 * MS, ping1[3:], prev_ns=t + look_ns),
                  Chunk(t + 4 * MS, pong, prev_ns=t + 3 * MS)]
        a = Analyzer(Options(), ESTIMATED)
        found = [f.rule for item in decode(chunks) for ev in a.feed(item) for f in ev.findings]
        found += [f.rule for ev in a.flush() for f in ev.findings]
        a.found = found
        return a

    certain = run(2 * MS)  # silent for 2 ms at least: the pause is certain
    assert certain.found == ["timing.intra_frame_gap"] and not certain.undecided
    unsure = run(0)  # the second read could have had its bytes at any time in the 3 ms
    assert unsure.found == [] and unsure.undecided["timing.intra_frame_gap"].count == 1


def test_timing_rules_stay_quiet_without_times():
    stream = [*ping(1), Gap(1), *ping(2), Gap(30), Split(cmd("ping", servo_id=3), 3, 5.0), Late(20),
              rsp("ping", servo_id=3)]
    assert {r for r in fired(stream) if r.startswith("timing.")} == {
        "timing.command_interval", "timing.command_interval_slow", "timing.intra_frame_gap",
        "timing.response_latency"}
    assert fired(stream, timed=False) == {}


# -- responses and servo state ---------------------------------------------------
def test_failure_on_a_write_response():
    got = fired([cmd("write_data", servo_id=1, data_id=38, value=9000),
                 rsp("write_data", servo_id=1, data_id=38, result=0)])
    assert got == {"resp.failure": [2]}


def test_protection_from_read_data_status_and_only_when_it_starts():
    status = lambda value: [cmd("read_data", servo_id=1, data_id=5),  # noqa: E731
                            rsp("read_data", servo_id=1, data_id=5, value=value)]
    dm = lambda s: [cmd("data_monitor", servo_id=1), monitor_rsp(status=s)]  # noqa: E731
    got = fired([*status(0b1000_0000), *dm(0b1000_0000), *dm(0), *dm(0b0010_0000), *status(0b0011_0000)])
    # overtemperature at 2; not again at 4; clear at 6; overcurrent at 8; undervoltage joins at 10
    assert got == {"servo.protection": [2, 8, 10]}


@pytest.mark.parametrize("data_id,value,fires", [(33, 0, True), (34, 5, True), (36, 8, True), (37, 1, False)])
def test_config_changed(data_id, value, fires):
    assert ("config.changed" in fired([cmd("write_data", servo_id=1, data_id=data_id, value=value)])) == fires
