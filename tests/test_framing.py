"""The splitter: every recovery case of analyzer/framing.py, byte accounting, feeding modes, times, channels."""
from __future__ import annotations

import struct
from itertools import pairwise

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from analyzer.framing import MAX_FRAME, MAX_JUNK, Splitter, split
from analyzer.model import COMMAND, RESPONSE, Chunk, Frame, Junk
from analyzer.options import char_ns
from dissectors import REGISTRY, build, dissect
from dissectors.envelope import checksum, envelope
from dissectors.syncasync import SYNC_INNER, SYNC_LENGTHS, SYNC_MAX_LENGTH
from dissectors.units import DATA_IDS

STREAMS = settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])

CHAR_NS = 86_806  # one character at 115200 baud
T0 = 1_700_000_000_000_000_000

PING = build(COMMAND, "ping", servo_id=1)  # 12 4c 01 01 01 61
PING_2 = build(COMMAND, "ping", servo_id=2)
READ_POS = build(RESPONSE, "read_position", servo_id=1, position=-900)


def corrupt_checksum(raw: bytes) -> bytes:
    return raw[:-1] + bytes(((raw[-1] + 1) & 0xFF,))


# -- running the splitter ----------------------------------------------------------

def feed(data: bytes, cuts=(), *, char_ns: int = 0, timed: bool = False, max_junk: int = MAX_JUNK,
         reads: bool = False) -> list[Frame | Junk]:
    """One Splitter fed `data` cut at the offsets `cuts`, then flushed.

    With `timed`, the wire carries one byte every char_ns from T0 and each chunk
    is stamped with the time of its last byte, as a serial read is. The reads a
    frame came in, and so which of its times were measured, depend on the cuts by nature:
    those flags are set unless `reads`.
    """
    out = _feed(data, cuts, char_ns, timed, max_junk)
    return out if reads else unread(out)


def unread(records: list[Frame | Junk]) -> list[Frame | Junk]:
    """The records, whose times do not depend on the reads: each read is stamped at its last byte's own time."""
    return records


def _feed(data, cuts, char_ns, timed, max_junk):
    sp = Splitter(char_ns=char_ns, max_junk=max_junk)
    out: list[Frame | Junk] = []
    start = 0
    for end in [*sorted(set(cuts)), len(data)]:
        if end > start:
            out += sp.feed(data[start:end], T0 + (end - 1) * char_ns if timed else None)
            start = end
    return out + sp.flush()


MODES = {
    "whole": lambda n: (),
    "halves": lambda n: (n // 2,),
    "bytes": lambda n: range(1, n),
}


@pytest.fixture(params=sorted(MODES))
def run(request):
    """Split data fed whole, in halves or byte by byte; check the accounting every time."""
    cuts_for = MODES[request.param]

    def run(data: bytes) -> list[tuple]:
        records = feed(data, cuts_for(len(data)))
        check_accounting(data, records)
        return [shape(r) for r in records]

    return run


def check_accounting(data: bytes, records) -> None:
    assert b"".join(r.raw for r in records) == data
    assert [r.n for r in records] == list(range(1, len(records) + 1))
    for r in records:
        assert r.raw
        assert type(r) in (Frame, Junk)


def shape(r) -> tuple:
    if isinstance(r, Frame):
        return ("frame", r.raw, r.kind, r.cmd_id, r.length, r.checksum_ok, r.truncated)
    return ("junk", r.raw, r.reason)


def F(raw: bytes, ok: bool | None = True, truncated: bool = False, *, length: int | None = -1) -> tuple:
    """The expected Frame for `raw`: kind, cmd_id and length as the header bytes say."""
    kind = COMMAND if raw[:2] == b"\x12\x4c" else RESPONSE
    cmd = raw[2] if len(raw) > 2 else None
    if length == -1:
        length = raw[3] if len(raw) > 3 else None
    return ("frame", raw, kind, cmd, length, ok, truncated)


def J(raw: bytes, reason: str = "noise") -> tuple:
    return ("junk", raw, reason)


# -- recovery cases (framing.py docstring) ------------------------------------------

def test_good_frames_back_to_back(run):
    assert run(PING + READ_POS + PING_2) == [F(PING), F(READ_POS), F(PING_2)]


def test_junk_before_a_frame(run):
    # At the start of a capture they are the tail of a frame that began before it.
    assert run(b"\xaa\xbb\x00" + PING) == [J(b"\xaa\xbb\x00", "capture_start"), F(PING)]
    assert run(PING + b"\xaa\xbb\x00" + PING) == [F(PING), J(b"\xaa\xbb\x00"), F(PING)]


def test_junk_with_first_header_bytes_before_a_frame(run):
    data = b"\x12\x00\x05\x12\x4d" + READ_POS
    assert run(data) == [J(b"\x12\x00\x05\x12\x4d", "capture_start"), F(READ_POS)]


def test_junk_between_and_after_frames(run):
    assert run(PING + b"\x4c\x1c" + PING_2 + b"\x99") == [F(PING), J(b"\x4c\x1c"), F(PING_2), J(b"\x99")]


def test_false_header_claiming_a_length_that_swallows_a_real_frame(run):
    # ping has 1 content byte; the false header claims 5, which would take the real ping in
    false = b"\x12\x4c\x01\x05"
    assert run(false + PING + b"\x00") == [J(false, "false_header"), F(PING), J(b"\x00")]


def test_false_header_swallowing_a_frame_past_the_end_of_the_capture(run):
    # the claimed end (0x30 content bytes) lies beyond the capture; the ping inside is still found
    false = b"\x12\x4c\x01\x30"
    assert run(false + PING) == [J(false, "false_header"), F(PING)]


def test_plausible_header_cut_short_by_the_next_frame(run):
    # a data monitor command (length 1) whose content and checksum never came: a truncated frame
    cut = b"\x12\x4c\x16\x01"
    assert run(cut + PING) == [F(cut, None, True), F(PING)]


def test_plausible_long_header_cut_short_by_the_next_frame(run):
    # multi-turn basic (length 11): the next frame starts after 2 content bytes
    cut = b"\x12\x4c\x0d\x0b\x00\x10"
    assert run(cut + PING + PING_2) == [F(cut, None, True), F(PING), F(PING_2)]


def data_monitor_with_header_inside(**kw) -> bytes:
    # position 0x4C12 is 12 4C on the wire; turns 0x5e makes "12 4c 00 00 5e" a frame with a
    # good checksum of its own (unknown cmd 0, length 0)
    fields = dict(servo_id=0, voltage=7811, current=30, power=234, temperature=1836, status=0,
                  position=0x4C12, turns=0x5E)
    return build(RESPONSE, "data_monitor", {**fields, **kw})


def test_header_inside_a_payload(run):
    dm = data_monitor_with_header_inside()
    inner = dm.index(b"\x12\x4c")
    assert inner == 14 and checksum(dm[inner:inner + 4]) == dm[inner + 4]
    # junk first, so the hunt is searching when it meets the response
    data = b"\x01\x02\x12" + dm + PING
    assert run(data) == [J(b"\x01\x02\x12", "capture_start"), F(dm), F(PING)]
    d = dissect(feed(data)[1])
    assert d.fields["position"] == 0x4C12 and d.malformed is None


def test_header_inside_a_corrupted_payload_wins(run):
    # position 0x01014C12 and turns 0x6000 put "12 4c 01 01 00 60", a good ping, inside the
    # response; with the response's checksum broken that ping is believed: the response up
    # to it is a truncated frame, the rest junk
    dm = corrupt_checksum(data_monitor_with_header_inside(position=0x01014C12, turns=0x6000))
    assert dm[14:20] == bytes.fromhex("124c01010060")
    data = dm + PING
    assert run(data) == [F(dm[:14], None, True), F(dm[14:20]), J(dm[20:]), F(PING)]


def test_unknown_command_inside_a_corrupted_payload_is_not_believed(run):
    # "12 4c 00 00 5e" checks out but has an unknown cmd_id: not evidence enough to cut the
    # response, which stays one frame with a bad checksum
    dm = corrupt_checksum(data_monitor_with_header_inside())
    assert run(dm + PING) == [F(dm, False), F(PING)]


def test_header_inside_a_corrupted_payload_without_a_good_frame_inside(run):
    dm = corrupt_checksum(data_monitor_with_header_inside(turns=0))
    assert run(dm + PING) == [F(dm, False), F(PING)]


@pytest.mark.parametrize("first", [0x12, 0x05], ids=["command", "response"])
def test_lone_first_header_byte_at_the_end_of_a_feed(first):
    sp = Splitter()
    assert [shape(r) for r in sp.feed(PING + bytes((first,)))] == [F(PING)]
    rest = READ_POS if first == 0x05 else PING_2
    assert rest[0] == first
    out = sp.feed(rest[1:]) + sp.flush()
    assert [shape(r) for r in out] == [F(rest)]
    assert [r.n for r in out] == [2]


@pytest.mark.parametrize("first", [0x12, 0x05], ids=["command", "response"])
def test_lone_first_header_byte_followed_by_something_else(first):
    sp = Splitter()
    out = sp.feed(PING + bytes((first,))) + sp.feed(b"\x00\x01") + sp.feed(PING_2) + sp.flush()
    assert [shape(r) for r in out] == [F(PING), J(bytes((first, 0, 1))), F(PING_2)]


@pytest.mark.parametrize("first", [0x12, 0x05], ids=["command", "response"])
def test_lone_first_header_byte_at_the_end_of_the_capture(run, first):
    assert run(PING + bytes((first,))) == [F(PING), J(bytes((first,)), "capture_end")]


def test_corrupted_checksum_followed_by_a_good_frame(run):
    bad = corrupt_checksum(READ_POS)
    assert run(bad + PING) == [F(bad, False), F(PING)]


def test_corrupted_checksum_at_the_end_of_the_capture(run):
    bad = corrupt_checksum(READ_POS)
    assert run(PING + bad) == [F(PING), F(bad, False)]


def test_corrupted_checksum_followed_by_junk(run):
    bad = corrupt_checksum(READ_POS)
    assert run(bad + b"\x99\x98" + PING) == [J(bad + b"\x99\x98", "false_header"), F(PING)]


def test_corrupted_checksum_followed_by_another_corrupted_frame(run):
    bad = corrupt_checksum(READ_POS)
    bad_ping = corrupt_checksum(PING)
    # a header right after is evidence enough: both damaged frames stay frames
    assert run(bad + bad_ping + PING_2) == [F(bad, False), F(bad_ping, False), F(PING_2)]


def test_corrupted_content_byte_followed_by_a_good_frame(run):
    bad = READ_POS[:5] + b"\x77" + READ_POS[6:]
    assert run(bad + PING) == [F(bad, False), F(PING)]


LONG_PING = envelope(COMMAND, 0x01, b"\x01\x02")  # ping allows 1 content byte; good checksum
SHORT_PING = envelope(COMMAND, 0x01, b"")
SHORT_MONITOR = envelope(RESPONSE, 0x16, bytes(9))


@pytest.mark.parametrize("odd", [LONG_PING, SHORT_PING, SHORT_MONITOR], ids=["long", "empty", "short"])
def test_length_not_allowed_followed_by_a_good_frame(run, odd):
    assert run(odd + PING) == [F(odd), F(PING)]


@pytest.mark.parametrize("odd", [LONG_PING, SHORT_PING, SHORT_MONITOR], ids=["long", "empty", "short"])
def test_length_not_allowed_at_the_end_of_the_capture(run, odd):
    assert run(PING + odd) == [F(PING), F(odd)]


@pytest.mark.parametrize("odd", [LONG_PING, SHORT_PING, SHORT_MONITOR], ids=["long", "empty", "short"])
def test_length_not_allowed_followed_by_junk(run, odd):
    assert run(odd + b"\x99" + PING) == [J(odd + b"\x99", "false_header"), F(PING)]


def test_length_not_allowed_is_dissected_as_malformed():
    frame, _ = feed(LONG_PING + PING)
    d = dissect(frame)
    assert d.name == "ping" and d.fields == {"servo_id": 1} and d.malformed


def test_extended_length_only_where_the_command_allows_it(run):
    # ping with the FF lo hi form and a good checksum: not believed, the hunt goes on
    fake = b"\x12\x4c\x01\xff\x01\x00\x07"
    fake += bytes((checksum(fake),))
    assert run(fake + PING) == [J(fake, "false_header"), F(PING)]


def test_unknown_command_with_a_good_checksum(run):
    unknown = envelope(COMMAND, 0x77, b"ab")
    unknown_response = envelope(RESPONSE, 0x19, b"")
    assert run(unknown + unknown_response + PING) == [F(unknown), F(unknown_response), F(PING)]
    assert dissect(feed(unknown)[0]).name == "unknown"


def test_unknown_command_with_a_bad_checksum_followed_by_a_good_frame(run):
    unknown = corrupt_checksum(envelope(COMMAND, 0x77, b"ab"))
    assert run(unknown + PING) == [F(unknown, False), F(PING)]


@pytest.mark.parametrize("keep", range(2, len(READ_POS)))
def test_frame_cut_off_at_the_end_of_the_capture(run, keep):
    cut = READ_POS[:keep]
    expected_length = None if keep < 4 else 3
    assert run(PING + cut) == [F(PING), F(cut, None, True, length=expected_length)]
    if keep == 2:
        assert feed(cut)[0].cmd_id is None


def test_cut_frame_dissects_as_truncated():
    cut = READ_POS[:6]
    (frame,) = feed(cut)
    d = dissect(frame)
    assert d.name == "read_position" and d.malformed == "truncated" and d.fields == {}
    assert frame.at_end


def sync_frame(count: int, cmd: int = 0x08) -> bytes:
    record = {0x08: dict(position=0, time=1000, power=0),
              0x0E: dict(position=-5, time=1000, accel=100, decel=100, power=0)}[cmd]
    return build(COMMAND, "sync", cmd=cmd, length=SYNC_LENGTHS[cmd], count=count,
                 records=[dict(servo_id=i, **record) for i in range(count)])


def test_extended_length_sync_frame(run):
    sync = sync_frame(37)
    assert sync[3] == 0xFF and struct.unpack_from("<H", sync, 4)[0] == 3 + 7 * 37
    assert run(b"\x00" + sync + PING) == [J(b"\x00", "capture_start"), F(sync, length=262), F(PING)]
    d = dissect(feed(sync)[0])
    assert d.name == "sync" and d.fields["count"] == 37 and d.malformed is None


def test_extended_length_sync_frame_with_a_bad_checksum(run):
    sync = corrupt_checksum(sync_frame(40, 0x0E))
    assert run(sync + PING) == [F(sync, False, length=603), F(PING)]


def test_extended_length_sync_frame_cut_off(run):
    cut = sync_frame(37)[:100]
    assert run(PING + cut) == [F(PING), F(cut, None, True, length=262)]
    assert run(PING + cut[:5]) == [F(PING), F(cut[:5], None, True, length=None)]


def test_junk_longer_than_max_junk_is_cut_into_max_junk_runs():
    noise = bytes((0xAA, 0x4C, 0x00, 0x1C)) * ((2 * MAX_JUNK + 100) // 4)
    data = noise + PING
    for cuts in ((), (1000, MAX_JUNK + 1), range(1, len(data))):
        records = feed(data, cuts)
        check_accounting(data, records)
        assert [shape(r) for r in records] == [
            J(noise[:MAX_JUNK]), J(noise[MAX_JUNK:2 * MAX_JUNK]), J(noise[2 * MAX_JUNK:]), F(PING)]


@pytest.mark.parametrize("extra", [0, 1, MAX_JUNK - 1, MAX_JUNK])
def test_junk_of_a_multiple_of_max_junk(run, extra):
    noise = b"\x33" * (MAX_JUNK + extra)
    runs = [J(noise[:MAX_JUNK])] + ([J(noise[MAX_JUNK:])] if extra else [])
    assert run(noise + PING) == runs + [F(PING)]
    assert run(noise) == runs


def test_junk_runs_come_out_before_the_capture_ends():
    sp = Splitter()
    out = []
    for _ in range((2 * MAX_JUNK + 512) // 512):
        out += sp.feed(b"\x33" * 512)
    assert [len(r.raw) for r in out] == [MAX_JUNK, MAX_JUNK]
    assert [len(r.raw) for r in sp.flush()] == [512]


def test_a_good_frame_comes_out_as_soon_as_it_is_complete():
    sp = Splitter()
    assert sp.feed(b"\x01\x02" + PING[:3]) == []
    assert [shape(r) for r in sp.feed(PING[3:])] == [J(b"\x01\x02", "capture_start"), F(PING)]
    assert sp.flush() == []


def test_empty_input():
    sp = Splitter()
    assert sp.feed(b"") == [] and sp.flush() == []
    assert list(split([])) == []


# -- byte accounting and feeding modes (hypothesis) ----------------------------------

FLAT_SPECS = [spec for _, spec in sorted(REGISTRY.items(), key=lambda kv: (kv[0][1], kv[0][0]))
              if spec.flat is not None]


@st.composite
def valid_frames(draw):
    """A frame of a random command, built from random field values."""
    pick = draw(st.integers(0, 9))
    if pick == 9:
        cmd = draw(st.sampled_from(sorted(SYNC_INNER)))
        inner = SYNC_INNER[cmd]
        count = draw(st.one_of(st.integers(0, 3), st.just(40)))
        records = [dict(zip(*_flat_fields(inner, draw), strict=True)) for _ in range(count)]
        return build(COMMAND, "sync", cmd=cmd, length=SYNC_LENGTHS[cmd], count=count, records=records)
    if pick == 8:
        data_id = draw(st.sampled_from(sorted(DATA_IDS)))
        info = DATA_IDS[data_id]
        bits = 8 * info.size
        value = draw(st.integers(-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if info.signed
                     else st.integers(0, (1 << bits) - 1))
        kind, name = draw(st.sampled_from([(RESPONSE, "read_data"), (COMMAND, "write_data")]))
        return build(kind, name, servo_id=draw(st.integers(0, 255)), data_id=data_id, value=value)
    spec = draw(st.sampled_from(FLAT_SPECS))
    names, values = _flat_fields(spec.struct, draw)
    return build(spec.kind, spec.cmd_id, dict(zip(names, values, strict=True)))


def _flat_fields(layout, draw):
    packer = struct.Struct("<" + "".join(sc.subcon.fmtstr[1:] for sc in layout.subcons))
    content = draw(st.binary(min_size=packer.size, max_size=packer.size))
    return [sc.name for sc in layout.subcons], packer.unpack(content)


@st.composite
def corrupted_frames(draw):
    raw = draw(valid_frames())
    i = draw(st.integers(0, len(raw) - 1))
    return raw[:i] + bytes((raw[i] ^ draw(st.integers(1, 255)),)) + raw[i + 1:]


@st.composite
def cut_frames(draw):
    raw = draw(valid_frames())
    return raw[:draw(st.integers(1, len(raw) - 1))]


HEADERISH = st.sampled_from([0x12, 0x4C, 0x05, 0x1C, 0xFF, 0x00, 0x19, 0x01])
junk = st.lists(st.one_of(HEADERISH, st.integers(0, 255)), min_size=1, max_size=10).map(bytes)
stray = st.sampled_from([b"\x12", b"\x05", b"\x12\x4c", b"\x05\x1c"])
false_headers = st.tuples(st.sampled_from([b"\x12\x4c", b"\x05\x1c"]), st.integers(0, 255),
                          st.integers(0, 255)).map(lambda t: t[0] + bytes(t[1:]))
parts = st.one_of(valid_frames(), valid_frames(), junk, corrupted_frames(), cut_frames(), stray, false_headers)
streams = st.lists(parts, max_size=10).map(b"".join)


@st.composite
def streams_and_cuts(draw):
    data = draw(streams)
    cuts = draw(st.lists(st.integers(1, max(1, len(data) - 1)), max_size=8)) if len(data) > 1 else []
    return data, sorted(set(cuts))


def check_times(records, char_ns: int) -> None:
    """On a wire of one byte every char_ns from T0, each record spans its bytes' times."""
    offset = 0
    for r in records:
        assert r.t_ns == T0 + offset * char_ns
        offset += len(r.raw)
        assert r.t_end_ns == T0 + (offset - 1) * char_ns


@STREAMS
@given(data=streams)
def test_byte_accounting(data):
    records = feed(data)
    check_accounting(data, records)
    for prev, r in pairwise(records):
        if isinstance(prev, Junk) and isinstance(r, Junk):
            assert len(prev.raw) == MAX_JUNK  # junk runs are only split at MAX_JUNK
    for r in records:
        if isinstance(r, Junk):
            assert len(r.raw) <= MAX_JUNK
            continue
        assert r.raw[:2] in (b"\x12\x4c", b"\x05\x1c")
        if r.truncated:
            assert r.checksum_ok is None
        else:
            assert r.checksum_ok is (checksum(r.raw[:-1]) == r.raw[-1])
            head = 6 if r.raw[3] == 0xFF and r.cmd_id == 0x19 else 4
            assert len(r.raw) == head + r.length + 1
        dissect(r)


@STREAMS
@given(frames=st.lists(valid_frames(), max_size=6))
def test_valid_frames_come_out_as_built(frames):
    records = feed(b"".join(frames))
    assert [shape(r) for r in records] == [F(raw, length=_length(raw)) for raw in frames]


def _length(raw: bytes) -> int:
    return struct.unpack_from("<H", raw, 4)[0] if raw[3] == 0xFF else raw[3]


@STREAMS
@given(case=streams_and_cuts())
def test_chunked_feed_equals_whole_feed(case):
    data, cuts = case
    whole = feed(data, char_ns=CHAR_NS, timed=True)
    chunked = feed(data, cuts, char_ns=CHAR_NS, timed=True)
    assert chunked == whole
    check_times(whole, CHAR_NS)


@STREAMS
@given(data=streams)
def test_byte_by_byte_feed_equals_whole_feed(data):
    whole = feed(data, char_ns=CHAR_NS, timed=True)
    by_byte = feed(data, range(1, len(data)), char_ns=CHAR_NS, timed=True)
    assert by_byte == whole
    check_times(by_byte, CHAR_NS)


@STREAMS
@given(case=streams_and_cuts(), limit=st.integers(1, 9))
def test_feeds_agree_with_short_junk_runs(case, limit):
    """With MAX_JUNK small, junk cutting meets every other case in short streams."""
    data, cuts = case
    whole = feed(data, char_ns=CHAR_NS, timed=True, max_junk=limit)
    assert feed(data, cuts, char_ns=CHAR_NS, timed=True, max_junk=limit) == whole
    assert feed(data, range(1, len(data)), char_ns=CHAR_NS, timed=True, max_junk=limit) == whole
    check_accounting(data, whole)
    check_times(whole, CHAR_NS)
    for prev, r in pairwise(whole):
        if isinstance(prev, Junk) and isinstance(r, Junk):
            assert len(prev.raw) == limit
    assert all(len(r.raw) <= limit for r in whole if isinstance(r, Junk))


@STREAMS
@given(case=streams_and_cuts())
def test_untimed_feeds_agree(case):
    data, cuts = case
    whole = feed(data)
    assert feed(data, cuts) == whole
    assert feed(data, range(1, len(data))) == whole
    assert all(r.t_ns is None and r.t_end_ns is None for r in whole)


# -- the work is linear in the bytes -------------------------------------------------

# A false header claiming the longest extended length (a sync of 254 records): every candidate
# spans MAX_FRAME bytes and some 600 other headers.
LONGEST_CLAIM = b"\x12\x4c\x19\xff" + struct.pack("<H", SYNC_MAX_LENGTH)  # 12 4c 19 ff e5 0e
# Each byte is added up once for the running sums, and each header (two bytes at least) is looked
# at no more than three times (by the fast path, as a candidate, inside one), plus two looks a read
# at most while one is waited for: 1 + 3/2 + 2 at worst.
STEPS_PER_BYTE = 6


def work(data: bytes, cuts=()) -> tuple[list[Frame | Junk], float]:
    """The records of data fed cut at `cuts` (without the reads' flags), and the splitter's steps per byte."""
    sp = Splitter()
    out: list[Frame | Junk] = []
    start = 0
    for end in [*cuts, len(data)]:
        out += sp.feed(data[start:end])
        start = end
    out += sp.flush()
    return unread(out), sp.steps / len(data)


@pytest.mark.parametrize("mode", ["whole", "bytes"])
def test_dense_false_headers_claiming_the_longest_length_take_linear_work(mode):
    """Each candidate looked again at the 600 headers inside it, adding up 3820 bytes for each: 12 KB
    took 27 s, and a device sending this could stall a live sniffer."""
    data = LONGEST_CLAIM * (2 * MAX_FRAME // len(LONGEST_CLAIM))
    assert work(data, MODES[mode](len(data)))[1] <= STEPS_PER_BYTE


# False headers: the longest claim, any extended one, and one-byte lengths of either kind.
claims = st.one_of(
    st.just(LONGEST_CLAIM),
    st.integers(0, SYNC_MAX_LENGTH + 1).map(lambda n: b"\x12\x4c\x19\xff" + struct.pack("<H", n)),
    false_headers,
)


@st.composite
def dense_false_headers(draw):
    """A short unit of false headers, and now and then a frame or junk, repeated: 1 to 3 MAX_FRAME
    bytes, so that candidates are complete and their searches inside them too."""
    unit = b"".join(draw(st.lists(st.one_of(claims, claims, valid_frames(), corrupted_frames(), junk),
                                  min_size=1, max_size=3)))
    size = draw(st.integers(MAX_FRAME, 3 * MAX_FRAME))
    return (unit * (size // len(unit) + 1))[:size]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.data_too_large])
@given(data=dense_false_headers(), cuts=st.lists(st.integers(1, 3 * MAX_FRAME), max_size=8))
@example(data=LONGEST_CLAIM * 2000, cuts=[])
def test_the_hunt_is_linear_in_the_bytes(data, cuts):
    """Whole, in reads, and a byte at a time (live): work in proportion to the bytes, and the same records."""
    whole, steps = work(data)
    assert steps <= STEPS_PER_BYTE
    for reads in (sorted({c for c in cuts if c < len(data)}), range(1, len(data))):
        records, steps = work(data, reads)
        assert steps <= STEPS_PER_BYTE
        assert records == whole


# -- byte times ------------------------------------------------------------------

def test_byte_times_are_back_computed_from_each_chunks_read_time():
    sp = Splitter(char_ns=100)
    first = b"\xaa\xbb\xcc" + PING[:4]  # 7 bytes read at 10_000
    out = sp.feed(first, 10_000) + sp.feed(PING[4:], 50_000) + sp.flush()  # 2 bytes read at 50_000
    junk, frame = out
    # byte i of an n-byte chunk read at T is at T - (n-1-i) * char_ns
    assert (junk.t_ns, junk.t_end_ns) == (10_000 - 6 * 100, 10_000 - 4 * 100)
    assert (frame.t_ns, frame.t_end_ns) == (10_000 - 3 * 100, 50_000)


def test_byte_times_within_one_chunk():
    data = PING + READ_POS + b"\x01"
    out = Splitter(char_ns=87).feed(data, 1_000_000)
    n = len(data)
    assert (out[0].t_ns, out[0].t_end_ns) == (1_000_000 - (n - 1) * 87, 1_000_000 - (n - 6) * 87)
    assert out[1].t_end_ns == 1_000_000 - 87
    assert [shape(r) for r in out] == [F(PING), F(READ_POS)]


def test_chunks_without_time():
    sp = Splitter(char_ns=100)
    out = sp.feed(PING[:3], None) + sp.feed(PING[3:], 5_000) + sp.feed(PING_2, None) + sp.flush()
    assert [(r.t_ns, r.t_end_ns) for r in out] == [(None, 5_000), (None, None)]


# -- channels --------------------------------------------------------------------

def test_channels_are_split_independently_with_shared_numbering():
    chunks = [
        Chunk(1_000, PING[:3], 1),
        Chunk(2_000, READ_POS[:5], 2),  # interleaved with channel 1's frame
        Chunk(3_000, PING[3:], 1),
        Chunk(4_000, READ_POS[5:] + b"\x99", 2),
        Chunk(5_000, b"\x12", 1),
    ]
    out = list(split(chunks, char_ns=10))
    assert [(r.n, r.channel, shape(r)) for r in out] == [
        (1, 1, F(PING)), (2, 2, F(READ_POS)), (3, 1, J(b"\x12", "capture_end")), (4, 2, J(b"\x99"))]
    assert (out[0].t_ns, out[0].t_end_ns) == (1_000 - 20, 3_000)
    assert (out[1].t_ns, out[1].t_end_ns) == (2_000 - 40, 4_000 - 10)


def test_split_calls_back_once_per_channel():
    seen = []
    list(split([Chunk(None, PING, 0), Chunk(None, PING, 3), Chunk(None, PING, 0)], on_splitter=seen.append))
    assert [sp.channel for sp in seen] == [0, 3]


@st.composite
def two_channel_capture(draw):
    streams_by_channel = {ch: draw(streams) for ch in (0, 1)}
    chunks = []
    for data in streams_by_channel.values():
        cuts = sorted(set(draw(st.lists(st.integers(1, max(1, len(data) - 1)), max_size=5))))
        bounds = [0, *[c for c in cuts if c < len(data)], len(data)]
        chunks.append([data[a:b] for a, b in pairwise(bounds) if b > a])
    order = draw(st.permutations([0] * len(chunks[0]) + [1] * len(chunks[1])))
    pending = [list(chunks[0]), list(chunks[1])]
    interleaved = [Chunk(None, pending[ch].pop(0), ch) for ch in order]
    return streams_by_channel, interleaved


@STREAMS
@given(capture=two_channel_capture())
def test_channels_split_like_separate_captures(capture):
    streams_by_channel, chunks = capture
    out = list(split(chunks))
    assert [r.n for r in out] == list(range(1, len(out) + 1))
    for ch, data in streams_by_channel.items():
        mine = [r for r in out if r.channel == ch]
        assert b"".join(r.raw for r in mine) == data
        assert [shape(r) for r in mine] == [shape(r) for r in feed(data)]


def test_start_stamped_chunks_place_later_bytes_after_the_stamp():
    sp = Splitter(char_ns=100)
    out = sp.feed(PING, 1_000, start=True) + sp.flush()
    assert (out[0].t_ns, out[0].t_end_ns) == (1_000, 1_000 + (len(PING) - 1) * 100)


def test_a_pause_between_reads_inside_a_frame_is_measured():
    sp = Splitter(char_ns=100)
    # the first 3 bytes read at 1000 (last byte), the rest 5000 ns later than back-to-back
    out = sp.feed(PING[:3], 1_000) + sp.feed(PING[3:], 1_000 + 3 * 100 + 5_000) + sp.flush()
    assert out[0].gap_ns == 5_000
    sp = Splitter(char_ns=100)
    out = sp.feed(PING[:3], 1_000) + sp.feed(PING[3:], 1_000 + 3 * 100) + sp.flush()
    assert out[0].gap_ns == 0


def test_a_false_extended_header_is_not_waited_for():
    # "12 4c 19 ff ff ff": a sync claiming 65535 bytes; longer than any sync can be
    data = b"\x12\x4c\x19\xff\xff\xff" + PING
    sp = Splitter()
    out = sp.feed(data)
    assert [type(r).__name__ for r in out] == ["Junk", "Frame"] and out[1].raw == PING


def test_byte_times_never_go_back_across_reads():
    # Two reads whose back-computed bytes would overlap: the second read's first bytes
    # are placed no earlier than the first read's last byte.
    sp = Splitter(char_ns=100)
    cmd = build(COMMAND, "read_position", servo_id=1)
    out = sp.feed(cmd, 10_000) + sp.feed(b"\x00" * 3, 10_050) + sp.feed(PING, 10_100) + sp.flush()
    times = [(r.t_ns, r.t_end_ns) for r in out]
    assert all(t <= t_end for t, t_end in times)
    assert all(a[1] <= b[0] for a, b in pairwise(times))


def test_a_clock_stepping_back_keeps_times_in_order():
    sp = Splitter(char_ns=100)
    out = sp.feed(PING, 50_000) + sp.feed(PING, 40_000) + sp.flush()
    assert out[0].t_end_ns <= out[1].t_ns


def test_records_know_their_offset():
    ping, pong = build("command", "ping", servo_id=1), build("response", "ping", servo_id=1)
    data = b"\x00\x00" + ping + pong + ping
    cuts = (4, len(b"\x00\x00" + ping + pong))
    out = feed(data, cuts, char_ns=CHAR_NS, timed=True)
    assert [r.offset for r in out] == [0, 2, 2 + len(ping), 2 + len(ping) + len(pong)]


MS_ = 1_000_000


def test_a_sample_clock_gives_bounds_of_width_0():
    ping = build("command", "ping", servo_id=1)
    out = feed(ping + ping, (3,), char_ns=CHAR_NS, timed=True)
    for f in out:
        assert (f.t_lo_ns, f.t_hi_ns, f.end_lo_ns, f.end_hi_ns) == (f.t_ns, f.t_ns, f.t_end_ns, f.t_end_ns)
        assert f.gap_lo_ns == f.gap_hi_ns == f.gap_ns == 0


def test_a_read_bounds_its_bytes_by_its_stamp_and_the_look_before_it():
    ping, pong = build("command", "ping", servo_id=1), build("response", "ping", servo_id=1)
    sp = Splitter(char_ns=CHAR_NS)
    # the port was seen empty at T0, the read of ping + pong returned at T0 + 5 ms; the adapter may hold 1 ms
    out = [*sp.feed(ping + pong, T0 + 5 * MS_, prev_ns=T0, latency_ns=MS_), *sp.flush()]
    a, b = out
    lo = T0 - MS_
    assert (a.t_lo_ns, a.end_lo_ns, b.t_lo_ns) == (lo, lo + (len(ping) - 1) * CHAR_NS, lo + len(ping) * CHAR_NS)
    assert b.end_hi_ns == T0 + 5 * MS_ and b.t_hi_ns == b.end_hi_ns - (len(pong) - 1) * CHAR_NS
    assert a.end_hi_ns == b.t_hi_ns - CHAR_NS
    for f in out:
        assert f.t_lo_ns <= f.t_ns <= f.t_hi_ns and f.end_lo_ns <= f.t_end_ns <= f.end_hi_ns


def test_the_earliest_times_carry_on_across_reads():
    # A read that comes quickly after a long one: its first byte is a character after the long
    # one's last, at the earliest, even though the look before it was earlier than that.
    sp = Splitter(char_ns=CHAR_NS)
    ping = build("command", "ping", servo_id=1)
    out = [*sp.feed(b"\x00" * 20 + ping[:2], T0 + 3 * MS_, prev_ns=T0),
           *sp.feed(ping[2:], T0 + 3 * MS_ + 10, prev_ns=T0 + 10), *sp.flush()]
    f = out[-1]
    assert f.t_lo_ns == T0 + 20 * CHAR_NS
    assert f.end_lo_ns == T0 + (20 + len(ping) - 1) * CHAR_NS


def test_a_pause_between_reads_is_certain_only_beyond_its_bounds():
    ping, pong = build("command", "ping", servo_id=1), build("response", "ping", servo_id=1)
    # ping split over two reads; the port was seen empty 2 ms after the first: a certain pause
    sp = Splitter(char_ns=CHAR_NS)
    out = [*sp.feed(ping[:3], T0, prev_ns=T0 - MS_), *sp.feed(ping[3:], T0 + 3 * MS_, prev_ns=T0 + 2 * MS_),
           *sp.flush()]
    f = out[0]
    assert f.gap_lo_ns == 2 * MS_ - CHAR_NS and f.gap_lo_ns <= f.gap_ns <= f.gap_hi_ns
    # the second read came right after the first: no pause is certain, one of up to 3 ms is possible
    sp = Splitter(char_ns=CHAR_NS)
    out = [*sp.feed(ping[:3], T0, prev_ns=T0 - MS_), *sp.feed(ping[3:] + pong, T0 + 3 * MS_, prev_ns=T0),
           *sp.flush()]
    f = out[0]
    assert f.gap_lo_ns <= 0 < f.gap_hi_ns
    last_hi = T0 + 3 * MS_ - len(pong) * CHAR_NS  # of ping's last byte
    first_hi = last_hi - (len(ping) - 4) * CHAR_NS  # of its 4th byte, the second read's first
    assert f.gap_hi_ns == first_hi - (T0 - MS_ + 2 * CHAR_NS) - CHAR_NS


def test_reads_that_hold_more_than_the_rate_carries_are_counted_with_the_rate_they_fit():
    ping = build("command", "ping", servo_id=1)
    sp = Splitter(char_ns=char_ns(115200))
    t = T0
    for _ in range(20):
        t += len(ping) * char_ns(1_000_000)  # back to back at 1 Mbaud, read at 115200
        sp.feed(ping, t)
    sp.flush()
    assert sp.crowded == 19
    assert "they need 1000000 baud or more: try --baud 1000000" in sp.bytes_do_not_fit(115200, latency=False)

