"""The plain lane (analyzer/lane.py) leaves the index exactly as the careful path does.

The reference is the same pass with the lane off: every record as `decode` prints it, the bus
state at every checkpoint and after the last record, the analysis's state, the warnings and the
statistics the TUI counts must be the same, on the captures the tests know, on long polls with
every edge the lane must stop at (and start again after), and on random ones.
"""
import random

import pytest

from analyzer import lane as lane_module
from analyzer.index import CHECKPOINT, Builder, FrameIndex
from analyzer.model import ESTIMATED, EXACT, Chunk
from analyzer.options import Options
from analyzer.output.jsonl import lines
from analyzer.output.stats import Stats
from analyzer.sources import Capture, open_capture
from analyzer.synth import polling
from dissectors import build
from dissectors.envelope import envelope

from conftest import ROOT

CAPTURES = ROOT / "captures"
NAMES = sorted(p.name for p in CAPTURES.iterdir() if p.suffix in (".txt", ".pcapng", ".bin", ".csv"))
BAUD = 1_000_000


class Pass:
    """One pass into a FrameIndex: the careful path alone, or with the lane (its Python loop alone,
    or with the compiled one where it was built)."""

    def __init__(self, capture: Capture, lane: bool, options: Options | None = None, compiled: bool = True) -> None:
        self.index = FrameIndex()
        self.warnings: list[str] = []
        self.stats = Stats((options or Options(baud=BAUD)).char_ns)
        self.builder = Builder(self.index, capture, options or Options(baud=capture.baud or BAUD),
                               warn=self.warnings.append, on_event=self.stats.add,
                               on_rows=self.stats.add_rows if lane else None, lane=lane)
        was, lane_module._FAST = lane_module._FAST, lane_module._FAST and compiled
        try:
            self.builder.run()
        finally:
            lane_module._FAST = was

    def records(self) -> list[str]:
        return [line for i in range(len(self.index)) for line in lines(self.index.event(i))]


def _same(make, options: Options | None = None) -> Pass:
    """The passes over the capture `make()` opens; the lane's, once shown to agree."""
    fast, careful = Pass(make(), True, options), Pass(make(), False, options)
    assert fast.records() == careful.records()
    if lane_module._FAST:  # the compiled lane was used: its Python loop alone must agree too
        python = Pass(make(), True, options, compiled=False)
        assert python.records() == fast.records()
        assert python.index._checkpoints == fast.index._checkpoints
        assert python.builder.taken == fast.builder.taken
    ix, ref = fast.index, careful.index
    assert ix.count == ix.analysed == ref.count and ix.done
    assert ix._checkpoints == ref._checkpoints
    for i in {*range(0, ix.count, CHECKPOINT // 3), ix.count - 1} - {-1}:
        assert ix.state_at(i) == ref.state_at(i), i
    assert fast.builder.chain.analyzer.state == careful.builder.chain.analyzer.state
    assert fast.warnings == careful.warnings
    assert fast.stats.document("c", EXACT, BAUD) == careful.stats.document("c", EXACT, BAUD)
    for name in ("t_lo", "t_hi", "end_lo", "end_hi", "lat_lo", "lat_hi", "gap", "gap_lo", "gap_hi", "interval",
                 "int_lo", "int_hi"):
        assert [ix.width(name, i) for i in range(ix.count)] == [ref.width(name, i) for i in range(ix.count)], name
    return fast


def _capture(chunks: list[Chunk], timing: str = EXACT) -> Capture:
    return Capture("synthetic", "synthetic", timing, iter(chunks), whole=True)  # as a file on disk is


def _poll(cycles: int, servos=(1, 2, 3), **kw) -> list[Chunk]:
    return list(polling(servos, cycles, baud=BAUD, interval_ns=6_000_000, **kw))


@pytest.mark.parametrize("name", NAMES)
def test_the_captures_the_tests_know(name):
    _same(lambda: open_capture(str(CAPTURES / name)))


def test_a_long_healthy_poll_goes_through_the_lane_across_checkpoints():
    chunks = _poll(1200)  # 7,200 records: seven checkpoints, pairs straddling some
    fast = _same(lambda: _capture(chunks))
    assert fast.index.count == 7200
    assert fast.builder.taken > 7000  # the first pair takes the careful path, the rest the lane


def _edit(chunks: list[Chunk], at: int, edit) -> list[Chunk]:
    """`edit` the chunk at `at`: a function of it to the chunks in its place, or a time (ns) by which
    it and all after it move (a later answer, an earlier or later command)."""
    out = list(chunks)
    if isinstance(edit, int):
        out[at:] = [c._replace(t_ns=c.t_ns + edit) for c in out[at:]]
    else:
        out[at:at + 1] = edit(out[at])
    return out


def _bad(c: Chunk) -> list[Chunk]:
    return [c._replace(data=c.data[:-1] + bytes([c.data[-1] ^ 1]))]


def _monitor_answer(status: int):
    def edit(c: Chunk) -> list[Chunk]:
        servo = c.data[4]
        return [c._replace(data=build("response", "data_monitor", servo_id=servo, voltage=7800, current=1, power=2,
                                      temperature=1800, status=status, position=5, turns=0))]
    return edit


EDGES = {
    "bad answer": (2001, _bad),
    "bad command": (2000, _bad),
    "no answer": (2001, lambda c: []),
    "late answer": (2001, 15_000_000),
    "answer after the timeout": (2001, 200_000_000),
    "too soon": (2000, -3_000_000),
    "a burst's gap": (2000, 9_000_000),
    "broadcast": (2000, lambda c: [Chunk(c.t_ns - 100, build("command", "single_turn_basic", servo_id=0xFF,
                                                               position=10, time=500, power=0)), c]),
    "a move": (2000, lambda c: [Chunk(c.t_ns - 100, build("command", "single_turn_basic", servo_id=2, position=10,
                                                            time=500, power=0)), c]),
    "protection bits": (2001, _monitor_answer(1 << 3)),
    "executing bit": (2001, _monitor_answer(1)),
    "junk": (2000, lambda c: [Chunk(c.t_ns - 50_000, b"\x00\x13\x37"), c]),
    "time passing": (2000, lambda c: [Chunk(c.t_ns - 50_000, b""), c]),
    "two frames in a read": (2000, lambda c: []),  # replaced below
    "a frame over two reads": (2000, lambda c: [Chunk(c.t_ns - 3_000, c.data[:3]), c._replace(data=c.data[3:])]),
    "time going back": (2000, lambda c: [c._replace(t_ns=c.t_ns - 10_000_000)]),
    "another channel": (2000, lambda c: [Chunk(c.t_ns - 100, build("command", "ping", servo_id=9), channel=1), c]),
    "a serial read": (2000, lambda c: [c._replace(prev_ns=c.t_ns - 100_000, latency_ns=1_000_000)]),
    "read with its first byte's time": (2000, lambda c: [c._replace(start=True, t_ns=c.t_ns - 5_000)]),
    "unknown command": (2000, lambda c: [Chunk(c.t_ns - 100, envelope("command", 0x7F, b"\x01")), c]),
    "a baud rate acknowledged": (2000, lambda c: [
        Chunk(c.t_ns - 200_000, build("command", "write_data", servo_id=1, data_id=36, value=7)),
        Chunk(c.t_ns - 100_000, build("response", "write_data", servo_id=1, data_id=36, result=1)), c]),
    "the end after a command": (None, None),
}


@pytest.mark.parametrize("edge", sorted(EDGES))
def test_the_lane_stops_at_each_edge_and_starts_again_after(edge):
    chunks = _poll(700)  # 4,200 records
    at, edit = EDGES[edge]
    if edge == "two frames in a read":
        chunks[2000:2002] = [chunks[2001]._replace(data=chunks[2000].data + chunks[2001].data)]
    elif edge == "the end after a command":
        chunks = chunks[:-1]
    else:
        chunks = _edit(chunks, at, edit)
    fast = _same(lambda: _capture(chunks))
    if edge != "time going back":  # after which the capture is read without times: no lane
        assert fast.builder.taken > 3000, fast.builder.taken  # it went on after the edge


def test_a_wrong_baud_rate_is_said_alike():
    chunks = _poll(300)
    _same(lambda: _capture(chunks), Options(baud=115200))


def test_estimated_reads_take_the_careful_path_alike():
    chunks = [c._replace(prev_ns=c.t_ns - 200_000, latency_ns=1_000_000) for c in _poll(200)]
    fast = _same(lambda: _capture(chunks, ESTIMATED))
    assert fast.builder.taken == 0


@pytest.mark.parametrize("seed", range(6))
def test_random_polls_with_random_edges(seed):
    rng = random.Random(seed)
    chunks = _poll(rng.randint(200, 500), servos=tuple(rng.sample(range(1, 9), rng.randint(1, 4))), seed=seed)
    for _ in range(rng.randint(1, 12)):
        name = rng.choice([e for e in EDGES if EDGES[e][1] is not None and e != "two frames in a read"])
        at = rng.randrange(len(chunks))
        chunks = _edit(chunks, at, EDGES[name][1])
    # Keep times in order where the edits moved them past a neighbour, as a capture would have them.
    chunks = _ordered(chunks) if rng.random() < 0.5 else chunks
    _same(lambda: _capture(chunks))


def _ordered(chunks: list[Chunk]) -> list[Chunk]:
    last = 0
    out = []
    for c in chunks:
        if c.t_ns is not None:
            last = max(last, c.t_ns)
            c = c._replace(t_ns=last)
        out.append(c)
    return out


@pytest.mark.skipif(not lane_module._FAST, reason="the compiled core was not built")
def test_the_compiled_lane_refuses_what_is_not_a_chunk_and_bad_arguments():
    from analyzer.core import compiled
    from analyzer.framing import TAKEN

    table = bytes(256 * lane_module._PLAIN_ROW)
    params = (0,) * 12
    weird = [None, 3, (), (1, 2), ("t", b"", 0, False, None, 0, None), (1 << 80, b"\x12\x4c", 0, False, None, 0, None),
             (5, bytearray(b"\x12\x4c\x0a\x01\x01\x62"), 0, False, None, 0, None)]
    for ask in weird:
        k, nxt, pulled, *_ = compiled.lane_pairs(iter([]), ask, table, TAKEN, params, 10)
        assert k == 0 and nxt is ask and pulled is None
    with pytest.raises(TypeError):
        compiled.lane_pairs([], weird[0], table, TAKEN, params, 1)  # not an iterator
    with pytest.raises(ValueError):
        compiled.lane_pairs(iter([]), None, b"short", TAKEN, params, 1)
    with pytest.raises(TypeError):
        compiled.lane_pairs(iter([]), None, table, TAKEN, (0,) * 3, 1)
