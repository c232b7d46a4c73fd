"""The frame index: every record re-rendered from it is what `decode` prints; its memory is measured."""
import json
import subprocess
import sys
import threading
import tracemalloc

import pytest

from analyzer.index import CHECKPOINT, Builder, FrameIndex, build
from analyzer.model import ESTIMATED, Chunk, Decoded
from analyzer.output.jsonl import lines
from analyzer.output.text import pairing
from analyzer.pipeline import decode
from analyzer.sources import Capture, open_capture
from analyzer.state import BusState
from analyzer.synth import polling

from conftest import ROOT

CAPTURES = ROOT / "captures"
EXPECTED = CAPTURES / "expected"
NAMES = sorted(p.name for p in CAPTURES.iterdir() if p.suffix in (".txt", ".pcapng", ".bin", ".csv"))


def _index(name: str) -> FrameIndex:
    return build(open_capture(str(CAPTURES / name)))


def _capture(chunks) -> Capture:
    """Chunks made here, as a capture with times from serial reads."""
    return Capture("synthetic", "synthetic", ESTIMATED, iter(chunks))


@pytest.mark.parametrize("name", NAMES)
def test_every_record_from_the_index_is_what_decode_prints(name):
    index = _index(name)
    got = [line for i in range(len(index)) for line in lines(index.event(i))]
    assert got == (EXPECTED / f"{name}.jsonl").read_text().splitlines()
    assert index.done and index.analysed == index.count


def test_bytes_are_kept_once_and_each_record_points_into_them():
    index = _index("noisy.bin")
    capture = open_capture(str(CAPTURES / "noisy.bin"))
    assert bytes(index.streams[0]) == b"".join(c.data for c in capture.chunks)
    assert b"".join(index.raw(i) for i in range(len(index))) == bytes(index.streams[0])


def test_a_frame_is_readable_before_its_answer_and_filled_in_after():
    chunks = list(polling((1,), 1))  # data monitor to servo 1, its answer
    index = FrameIndex()
    records = Builder(index, _capture(chunks)).chain.records()
    item, events = next(records)
    index.add(item)
    assert events == []  # analysis holds the command back
    assert len(index) == 1 and index.analysed == 0
    assert index.event(0).response_in is None  # not known yet
    item, events = next(records)
    index.add(item)
    for ev in events:
        index.complete(ev)
    assert index.event(0).response_in == [2]
    assert index.event(1).request_in == 1 and index.event(1).latency_ns is not None


def test_state_as_of_a_record_is_the_state_after_it_not_the_end_of_the_capture():
    chunks = list(polling((0,), CHECKPOINT + 10))  # two checkpoints, positions moving all the time
    index = build(_capture(chunks))
    state = BusState()
    for i, item in enumerate(x for x in decode(chunks) if isinstance(x, Decoded)):
        state.update(item)
        if i in (0, 1, 5, CHECKPOINT - 1, CHECKPOINT, CHECKPOINT + 7, len(index) - 1):
            assert index.state_at(i) == state, i
    assert index.state_at(1).servos[0].position_deg != index.state_at(len(index) - 1).servos[0].position_deg


def test_a_reader_never_sees_a_half_written_record():
    """While a worker appends, every record below `count` is whole and below `analysed` analysed."""
    chunks = list(polling((0, 1, 2), 400))
    index = FrameIndex()
    t = threading.Thread(target=Builder(index, _capture(chunks)).run)
    t.start()
    seen = 0
    while t.is_alive() or seen < index.count:
        n, analysed = index.count, index.analysed
        for i in range(seen, n):
            ev = index.event(i)
            assert isinstance(ev.item, Decoded) and len(ev.item.frame.raw) == index.size[i]
            if i < analysed:
                assert pairing(ev), i  # every frame of this capture is paired
        seen = n
    t.join()
    assert seen == len(chunks)


def test_rows_are_cached_once_analysed():
    index = _index("polling.pcapng")
    calls = []
    render = lambda ev: calls.append(ev.n) or (ev.n,)  # noqa: E731
    assert index.row(3, render) == (4,) and index.row(3, render) == (4,)
    assert calls == [4]


_FILL = """
from analyzer.index import FrameIndex
from analyzer.model import Decoded
from analyzer.pipeline import decode
from analyzer.synth import polling

def fill(frames, index):
    # One polling cycle's frames renumbered and moved along the stream: decoding a million
    # would measure the decoder (and take minutes under tracemalloc), not the index.
    cycle = [x for x in decode(polling((0, 1, 2, 3), 1)) if isinstance(x, Decoded)]
    period = cycle[-1].frame.t_end_ns - cycle[0].frame.t_ns + 1_000_000
    stream = index.streams[0] = bytearray()
    for i in range(frames):
        d = cycle[i % len(cycle)]
        f = d.frame
        shift = i // len(cycle) * period
        index.add(d._replace(frame=f._replace(n=i + 1, offset=len(stream), t_ns=f.t_ns + shift,
                                              t_end_ns=f.t_end_ns + shift, t_lo_ns=f.t_lo_ns + shift,
                                              t_hi_ns=f.t_hi_ns + shift, end_lo_ns=f.end_lo_ns + shift,
                                              end_hi_ns=f.end_hi_ns + shift)))
        stream += f.raw
    assert index.raw(frames - 1) == cycle[(frames - 1) % len(cycle)].frame.raw
    return len(stream)
"""


def test_records_cost_under_64_bytes_each_beyond_their_bytes_by_tracemalloc():
    scope: dict = {}
    exec(_FILL, scope)
    frames = 100_000
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        index = FrameIndex()
        wire = scope["fill"](frames, index)
        after = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    per_record = (after - before - wire) / frames
    print(f"tracemalloc: {per_record:.1f} bytes a record ({index.nbytes() / frames:.1f} of them columns)")
    assert per_record < 64


@pytest.mark.slow  # the same bound as the tracemalloc test above, at full scale in a process of its own
def test_a_million_frames_cost_under_64_bytes_each_beyond_their_bytes_in_rss():
    """In a fresh process: the resident memory a million records add, less their bytes."""
    script = _FILL + """
import sys
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096
index = FrameIndex()
before = rss()
wire = fill(1_000_000, index)
print((rss() - before - wire) / 1_000_000)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    per_record = float(out.stdout)
    print(f"RSS: {per_record:.1f} bytes a record")
    assert 40 < per_record < 64  # 40: the columns alone; below it the measurement is wrong


def test_a_gap_inside_a_frame_and_an_odd_time_survive_the_index():
    chunks = [Chunk(1_000_000, bytes.fromhex("124c01")), Chunk(9_000_000_000, bytes.fromhex("010161"))]
    index = build(_capture(chunks))
    ev = index.event(0)
    assert ev.item.frame.gap_ns > 0 and ev.item.frame.t_end_ns - ev.item.frame.t_ns > 2**32
    assert json.loads(lines(ev)[0])["t_end"] == ev.item.frame.t_end_ns / 1e9


def test_the_pass_waits_for_its_first_batch_to_be_shown():
    # The reader's first screen does not compete with the pass: after the first batch it waits.
    capture = open_capture("captures/polling.pcapng")
    index = FrameIndex()
    builder = Builder(index, capture)
    counts: list[int] = []
    first = threading.Event()

    def on_batch() -> None:
        counts.append(index.count)
        first.set()

    worker = threading.Thread(target=builder.run, kwargs={"on_batch": on_batch, "every": 8})
    worker.start()
    assert first.wait(5)
    held = index.count
    worker.join(0.3)
    assert worker.is_alive() and index.count == held < 60  # waiting to be shown
    builder.shown.set()
    worker.join(5)
    assert not worker.is_alive() and index.count == 60 and index.done


@pytest.mark.parametrize("name", NAMES)
def test_the_servos_tab_counts_frames_and_errors_per_servo_as_the_records_say(name):
    from analyzer.tui.servos import counts

    index = _index(name)
    want: dict[int, list[int]] = {}
    for i in range(len(index)):
        ev = index.event(i)
        servo = getattr(ev.item, "servo", None)
        if servo is None:
            continue
        frame = ev.item.frame
        erroneous = frame.checksum_ok is False or any(f.severity == "error" for f in ev.findings)
        n, bad = want.setdefault(servo, [0, 0])
        want[servo] = [n + 1, bad + erroneous]
        got = counts(index, i)
        assert got == {s: tuple(v) for s, v in want.items()} and list(got) == list(want), i
