"""Filters on the index's columns keep exactly the records the filter keeps one record at a time.

The reference is the filter applied to each record (records.filter_record of FrameIndex.event), as
`decode -Y` applies it; the column path must agree on every capture the tests know, on random
streams cut anywhere, on read times with bounds, for every name a record has, and on any block.
"""
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analyzer import colfilter
from analyzer.filters import RECORD_KEYS, compile_filter, plan_of
from analyzer.index import FrameIndex, build
from analyzer.model import ESTIMATED, Chunk
from analyzer.output.records import filter_record
from analyzer.sources import Capture, open_capture
from analyzer.synth import polling
from dissectors import build as build_frame

from conftest import ROOT

CAPTURES = ROOT / "captures"
NAMES = sorted(p.name for p in CAPTURES.iterdir() if p.suffix in (".txt", ".pcapng", ".bin", ".csv"))
FILTERS = [
    "servo == 1 && cmd == data_monitor", "frame", "junk", "!frame", "command || junk", "finding", "!finding",
    "findings contains resp.missing", "finding.severity >= warning", "checksum_ok", "!checksum_ok",
    "servo in {1..3 250..255}", "cmd_id == 0x16", "length > 3", "t > 0", "latency_s > 0.0003",
    "interval_s < 0.006", "request_in", "response_in", "!(servo == 3)", "position > 100", "fields.position < 0",
    "voltage", "raw contains 4c", "raw == 124c0a01010162", "malformed", "!malformed", "type == junk || reason == noise",
    "n < 50 || n > 1000", "truncated", "!documented", "t_end_hi", "response_in == 2", "current > 10 && servo != 2",
    "dir == response && !(latency_s_hi < 0.001)", "interval_s_lo", "channel == 0", "cmd < m", "temperature",
    "data_id == 0x24", "value > 3", "!(frame && !(servo == 2 || servo != 5))", "!!response", "position != 7",
    "request_in > 3 && !(response_in)", "t_lo < 1e12", "t_end > 0 || t_hi", "!interval_s", "turns >= 0",
    "!(cmd == read_position) && !(!checksum_ok)", "fields.data_id == 5",
    "position_deg > 50", "units.position_deg < 0", "voltage_v < 7.8", "status_flags contains stall", "!status_flags",
    "temperature_c >= 30", "data_name", "baud", "units.turns", "value_v > 1",
]


def _index(chunks, timing=ESTIMATED) -> FrameIndex:
    return build(Capture("synthetic", "synthetic", timing, iter(chunks)))


def _by_record(index: FrameIndex, text: str) -> list[int]:
    keep = compile_filter(text)
    return [i for i in range(index.count) if keep(filter_record(index.event(i)))]


def _by_columns(index: FrameIndex, text: str, block: int = colfilter.BLOCK) -> list[int]:
    plan = plan_of(compile_filter(text))
    assert plan is not None
    out: list[int] = []
    for lo in range(0, index.count, block):
        out += colfilter.select(index, plan, lo, min(index.count, lo + block))
    return out


@pytest.mark.parametrize("name", NAMES)
def test_every_filter_keeps_the_same_records_on_the_columns(name):
    index = build(open_capture(str(CAPTURES / name)))
    for text in FILTERS:
        assert _by_columns(index, text) == _by_record(index, text), text


def _values(index: FrameIndex) -> dict[str, list]:
    """Each scalar key's values in the capture's records: what a random filter compares with."""
    seen: dict[str, list] = {}
    for i in range(index.count):
        r = filter_record(index.event(i))
        for k, v in [*r.items(), *(r.get("fields") or {}).items()]:
            if isinstance(v, (int, float, str, bool)) and not isinstance(v, dict):
                seen.setdefault(k, []).append(v)
    return seen


def _random_filters(index: FrameIndex, rng: random.Random, count: int) -> list[str]:
    values = _values(index)
    names = sorted(set(values) | set(RECORD_KEYS) - {"raw", "malformed"})
    out = []
    for _ in range(count):
        name = rng.choice(names)
        seen = values.get(name)
        if not seen or rng.random() < 0.2:
            test = ("!" if rng.random() < 0.5 else "") + name
        else:
            v = rng.choice(seen)
            if isinstance(v, bool):
                test = f"{name} == {'true' if v else 'false'}"
            elif isinstance(v, str):
                test = f'{name} {rng.choice(["==", "!="])} "{v}"'
            else:
                test = f"{name} {rng.choice(['==', '!=', '<', '<=', '>', '>='])} {v!r}"
            if rng.random() < 0.3:
                test = f"!({test})"
        out.append(test)
    joined = []
    for _ in range(count):
        a, b = rng.sample(out, 2)
        joined.append(f"{a} {rng.choice(['&&', '||'])} {b}")
    return out + joined


@pytest.mark.parametrize("name", NAMES)
def test_random_filters_of_every_name_agree(name):
    index = build(open_capture(str(CAPTURES / name)))
    for text in _random_filters(index, random.Random(name), 60):
        try:
            compile_filter(text)
        except ValueError:
            continue  # a value the name cannot hold (the filter's own check refuses it)
        assert _by_columns(index, text) == _by_record(index, text), text


def test_any_block_gives_the_same_records():
    index = build(open_capture(str(CAPTURES / "misbehaving.pcapng")))
    for text in FILTERS:
        whole = _by_record(index, text)
        for block in (1, 7, 64):
            assert _by_columns(index, text, block) == whole, (text, block)


def _cut_stream(data: bytes, cuts: list[int], t0: int = 1_700_000_000_000_000_000) -> list[Chunk]:
    """Serial reads of `data` cut at `cuts`, 0.25 ms apart, each with the read before it and 1 ms of
    adapter latency: the bounds of their times have width."""
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [Chunk(t0 + k * 250_000, data[a:b], prev_ns=t0 + (k - 1) * 250_000, latency_ns=1_000_000)
            for k, (a, b) in enumerate(zip(points, points[1:], strict=False)) if b > a]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=40), st.lists(st.integers(0, 10_000), max_size=12), st.integers(0, 2**32))
def test_random_streams_cut_anywhere_agree(noise, cuts, seed):
    """Junk, frames cut short, bad checksums, malformed content and read times with bounds."""
    rng = random.Random(seed)
    frames = b"".join(c.data for c in polling((1, 2), 3))
    moves = build_frame("command", "single_turn_basic", servo_id=2, position=rng.randint(-2000, 2000), time=500,
                        power=0)
    data = bytearray(frames[: rng.randint(0, len(frames))] + noise + moves + frames)
    if data and rng.random() < 0.5:
        data[rng.randrange(len(data))] ^= 0xFF
    index = _index(_cut_stream(bytes(data), cuts))
    for text in FILTERS + _random_filters(index, rng, 15):
        try:
            compile_filter(text)
        except ValueError:
            continue
        assert _by_columns(index, text) == _by_record(index, text), text
