"""Request/response pairing (analyzer/pairing.py): fixed, optional, broadcast, sync data monitor, missing."""
from __future__ import annotations

import json
from itertools import pairwise

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analyzer.analysis import Analyzer, analyze
from analyzer.model import ESTIMATED, Chunk
from analyzer.options import MS, Options
from analyzer.output.jsonl import lines
from analyzer.pipeline import decode
from analyzer.synth import polling

from test_rules import CHAR, TURNAROUND, Gap, Late, cmd, events, fired, lay_out, monitor_rsp, move, ping, rsp, sync

FIXED = {
    "ping": (cmd("ping", servo_id=1), rsp("ping", servo_id=1)),
    "read_data": (cmd("read_data", servo_id=1, data_id=1), rsp("read_data", servo_id=1, data_id=1, value=7400)),
    "read_position": (cmd("read_position", servo_id=1), rsp("read_position", servo_id=1, position=10)),
    "read_multi_turn": (cmd("read_multi_turn", servo_id=1), rsp("read_multi_turn", servo_id=1, position=4899,
                                                                 turns=1)),
    "data_monitor": (cmd("data_monitor", servo_id=1), monitor_rsp(1)),
}
OPTIONAL = {
    "single_turn_basic": move(1),
    "single_turn_time": cmd("single_turn_time", servo_id=1, position=0, time=600, accel=100, decel=100, power=0),
    "multi_turn_speed": cmd("multi_turn_speed", servo_id=1, position=0, speed=100, accel=100, decel=100, power=0),
    "stop": cmd("stop", servo_id=1, mode=0x10, power=0),
    "damping": cmd("damping", servo_id=1, power=500),
    "set_origin": cmd("set_origin", servo_id=1, reset=0),
    "reset_loop": cmd("reset_loop", servo_id=1),
    "write_data": cmd("write_data", servo_id=1, data_id=38, value=9000),
}
SWITCH_ON = [cmd("write_data", servo_id=1, data_id=33, value=1), rsp("write_data", servo_id=1, data_id=33, result=1)]
SWITCH_OFF = [cmd("write_data", servo_id=1, data_id=33, value=0)]


def ack(name, servo=1):
    return rsp(name, servo_id=servo, result=1)


def pairs(evs) -> list[tuple]:
    """(n, request_in, response_in) of each frame."""
    return [(e.n, e.request_in, e.response_in) for e in evs]


def by_n(evs):
    return {e.n: e for e in evs}


def without(got: dict, *rules) -> dict:
    return {k: v for k, v in got.items() if k not in rules}


# -- fixed responses --------------------------------------------------------------
def test_fixed_response_pairs_with_latency():
    evs = events(ping(1))
    assert pairs(evs) == [(1, None, [2]), (2, 1, None)]
    # Latency runs from the command's last byte to the response's first.
    assert evs[1].latency_ns == TURNAROUND
    assert evs[0].latency_ns is None and not evs[0].findings and not evs[1].findings


@pytest.mark.parametrize("name", list(FIXED))
def test_fixed_answered(name):
    c, r = FIXED[name]
    evs = events([c, r, *ping(2)])
    assert pairs(evs)[:2] == [(1, None, [2]), (2, 1, None)]
    assert not any(e.findings for e in evs)


@pytest.mark.parametrize("name", list(FIXED))
def test_fixed_missing_by_timeout(name):
    c, _ = FIXED[name]
    evs = events([c, *ping(2), Gap(101), *ping(2)])
    assert [(f.rule, f.frames) for e in evs for f in e.findings] == [("resp.missing", (1,))]
    assert by_n(evs)[1].response_in == []
    assert f"no {name} response from servo 1" in evs[0].findings[0].message


def test_timeout_is_an_option():
    stream = [cmd("ping", servo_id=1), Late(30), rsp("ping", servo_id=1)]
    assert fired(stream) == {"timing.response_latency": [2]}
    assert pairs(events(stream)) == [(1, None, [2]), (2, 1, None)]
    assert fired(stream, timeout_ns=20 * MS) == {"resp.missing": [1], "resp.unsolicited": [2]}
    assert pairs(events(stream, timeout_ns=20 * MS)) == [(1, None, []), (2, None, None)]


def test_response_just_inside_the_timeout_is_answered():
    # The deadline is the command's last byte + timeout; the response starts 1 ms before it.
    stream = [cmd("ping", servo_id=1), Late(99 - CHAR / MS), rsp("ping", servo_id=1)]
    assert fired(stream) == {"timing.response_latency": [2]}


def test_a_command_to_a_servo_that_still_owes_an_answer_is_a_collision():
    # The master does not wait: the earlier question stays open, the answer pairs with it.
    evs = events([cmd("read_position", servo_id=1), Gap(7), *FIXED["read_position"]])
    assert pairs(evs) == [(1, None, [3]), (2, None, []), (3, 1, None)]
    # the second question's answer could not be due before the capture ended
    assert [(f.rule, f.frames) for f in evs[1].findings] == [("resp.collision", (2, 1)), ("capture.edge", (2,))]
    assert "answer to frame 1 was still due (6.566 ms after it" in evs[1].findings[0].message
    assert not evs[0].findings and not evs[2].findings  # answered: neither missing nor unsolicited


def test_the_question_asked_over_another_goes_missing_when_no_second_answer_comes():
    stream = [cmd("read_position", servo_id=1), Gap(7), *FIXED["read_position"], Gap(101), *ping(2)]
    evs = events(stream)
    assert fired(stream) == {"resp.collision": [2], "resp.missing": [2]}
    assert "sent before frame 1 was answered" in by_n(evs)[2].findings[1].message


def test_both_answered_when_the_servo_answers_both():
    stream = [cmd("ping", servo_id=1), Gap(5), cmd("ping", servo_id=1), rsp("ping", servo_id=1),
              rsp("ping", servo_id=1)]
    assert pairs(events(stream)) == [(1, None, [3]), (2, None, [4]), (3, 1, None), (4, 2, None)]
    assert fired(stream) == {"resp.collision": [2]}


def test_an_optional_answer_still_due_is_a_collision_too():
    stream = [*SWITCH_ON, move(1), Gap(5), cmd("read_position", servo_id=1), ack("single_turn_basic"),
              rsp("read_position", servo_id=1, position=0)]
    evs = events(stream)
    assert pairs(evs)[2:] == [(3, None, [5]), (4, None, [6]), (5, 3, None), (6, 4, None)]
    assert without(fired(stream), "config.changed") == {"resp.collision": [4]}


def test_an_optional_answer_not_known_to_come_is_no_collision():
    # The switch is unknown: nothing is owed, but a late answer still pairs.
    stream = [move(1), Gap(5), cmd("read_position", servo_id=1), ack("single_turn_basic"),
              rsp("read_position", servo_id=1, position=0)]
    assert pairs(events(stream)) == [(1, None, [3]), (2, None, [4]), (3, 1, None), (4, 2, None)]
    assert fired(stream) == {"resp.collision": [2]}  # found on the answer: the master did not wait


def test_an_offline_servo_owes_nothing():
    # Once its silence has outlasted the timeout, asking it again is no collision.
    stream = [cmd("ping", servo_id=1), Gap(101), cmd("ping", servo_id=1), Gap(7), cmd("ping", servo_id=1),
              Gap(101), *ping(2)]
    assert fired(stream) == {"resp.missing": [1, 2, 3]}


def test_without_times_a_later_command_to_the_same_servo_closes_the_question():
    evs = events([cmd("read_position", servo_id=1), Gap(7), *FIXED["read_position"]], timed=False)
    assert pairs(evs) == [(1, None, []), (2, None, [3]), (3, 2, None)]
    assert [(f.rule, f.frames) for f in evs[0].findings] == [("resp.missing", (1,))]
    assert not evs[1].findings and not evs[2].findings


def test_a_command_to_another_servo_does_not_close_the_expectation():
    # Servo 1 answers after the master has already asked servo 2: paired, and a collision on the
    # command that did not wait, found when the answer came.
    evs = events([cmd("ping", servo_id=1), Gap(6), cmd("ping", servo_id=2), rsp("ping", servo_id=1),
                  rsp("ping", servo_id=2)])
    assert pairs(evs) == [(1, None, [3]), (2, None, [4]), (3, 1, None), (4, 2, None)]
    assert [(e.n, f.rule, f.frames) for e in evs for f in e.findings] == [(2, "resp.collision", (2, 3, 1))]


def test_missing_at_the_end_of_the_capture():
    # Due long before the capture ended: missing.
    assert fired([*ping(2), cmd("data_monitor", servo_id=1), Gap(101), *ping(2)]) == {"resp.missing": [3]}


def test_an_answer_not_yet_due_when_the_capture_ends_is_not_missing():
    got = events([*ping(2), cmd("data_monitor", servo_id=1), Gap(60), *ping(2)])
    assert [(e.n, f.rule, f.severity) for e in got for f in e.findings] == [(3, "capture.edge", "info")]
    assert "before servo 1's data_monitor answer was due" in got[2].findings[0].message
    # Without times: the last command is at the edge, an earlier one with traffic after it is not.
    assert fired([*ping(2), cmd("data_monitor", servo_id=1)], timed=False) == {"capture.edge": [3]}
    assert fired([cmd("data_monitor", servo_id=1), *ping(2)], timed=False) == {"resp.missing": [1]}


def test_an_answer_at_the_start_of_the_capture_answers_a_command_before_it():
    got = events([rsp("ping", servo_id=1), *ping(2)])
    assert [(e.n, f.rule, f.severity) for e in got for f in e.findings] == [(1, "capture.edge", "info")]
    assert "sent before the capture started" in got[0].findings[0].message
    assert fired([rsp("ping", servo_id=1), *ping(2)], timed=False) == {"capture.edge": [1]}
    # after the first timeout, or once a command was seen, it answers nothing
    assert fired([*ping(2), rsp("ping", servo_id=1)]) == {"resp.unsolicited": [3]}
    assert fired([cmd("ping", servo_id=2), Late(150), rsp("ping", servo_id=1)]) == {
        "resp.missing": [1], "resp.unsolicited": [2]}


def test_a_damaged_command_expects_nothing():
    damaged = cmd("ping", servo_id=1)[:-1] + b"\x00"
    evs = events([damaged, *ping(2)])
    assert evs[0].response_in is None
    assert fired([damaged, *ping(2)]) == {"frame.checksum": [1]}


# -- optional responses -----------------------------------------------------------
@pytest.mark.parametrize("name", list(OPTIONAL))
def test_optional_absent_with_the_switch_unknown(name):
    stream = [OPTIONAL[name], *ping(2), Gap(101), *ping(2), OPTIONAL[name], *ping(1)]
    assert fired(stream) == {}
    assert events(stream)[0].response_in == []


@pytest.mark.parametrize("name", list(OPTIONAL))
def test_optional_answered_pairs(name):
    evs = events([OPTIONAL[name], ack(name) if name != "write_data" else
                  rsp("write_data", servo_id=1, data_id=38, result=1)])
    assert pairs(evs) == [(1, None, [2]), (2, 1, None)]
    assert not any(e.findings for e in evs)


@pytest.mark.parametrize("name", list(OPTIONAL))
def test_optional_missing_once_the_switch_was_written_on(name):
    stream = [*SWITCH_ON, OPTIONAL[name], *ping(2), Gap(101), *ping(2)]
    assert without(fired(stream), "config.changed") == {"resp.missing": [3]}


@pytest.mark.parametrize("name", list(OPTIONAL))
def test_optional_missing_once_the_servo_answered_one(name):
    stream = [OPTIONAL["stop"], ack("stop"), OPTIONAL[name], Gap(105), *ping(1)]
    assert fired(stream) == {"resp.missing": [3]}


def test_optional_missing_once_a_read_showed_the_switch_on():
    stream = [cmd("read_data", servo_id=1, data_id=33), rsp("read_data", servo_id=1, data_id=33, value=1),
              move(1), Gap(105), *ping(1)]
    assert fired(stream) == {"resp.missing": [3]}


def test_switch_is_per_servo():
    assert without(fired([*SWITCH_ON, move(2), *ping(2)]), "config.changed") == {}


def test_switch_written_off_again():
    stream = [*SWITCH_ON, *SWITCH_OFF, move(1), *ping(1)]
    assert without(fired(stream), "config.changed") == {}


def test_the_switch_write_itself_may_go_unanswered():
    # Whether the servo answers the write that turns its switch on (or off) is not known.
    assert without(fired([SWITCH_ON[0], *ping(1)]), "config.changed") == {}
    assert without(fired([*SWITCH_ON, *SWITCH_OFF, *ping(1)]), "config.changed") == {}


def test_async_buffered_moves_are_answered_like_any_move():
    evs = events([*SWITCH_ON, cmd("async_write"), move(1), ack("single_turn_basic"), cmd("async_activate", action=0)])
    assert pairs(evs)[2:] == [(3, None, None), (4, None, [5]), (5, 4, None), (6, None, None)]
    assert [f.rule for e in evs for f in e.findings] == ["config.changed"]


# -- broadcast ----------------------------------------------------------------------
def test_broadcast_expects_no_response():
    stream = [*SWITCH_ON, move(0xFF), Gap(101), *ping(2)]
    evs = events(stream)
    assert evs[2].response_in is None
    assert without(fired(stream), "config.changed") == {}


def test_a_response_to_a_broadcast_is_unsolicited():
    assert fired([move(0xFF), ack("single_turn_basic", 1)]) == {"resp.unsolicited": [2]}


def test_broadcast_does_not_supersede_a_question():
    evs = events([cmd("ping", servo_id=1), Gap(6), move(0xFF), rsp("ping", servo_id=1)])
    assert pairs(evs) == [(1, None, [3]), (2, None, None), (3, 1, None)]
    assert [(f.rule, f.frames) for e in evs for f in e.findings] == [("resp.collision", (2, 3, 1))]


# -- sync --------------------------------------------------------------------------
def monitor_sync(*servos):
    return sync(0x16, 1, [dict(servo_id=s) for s in servos])


def test_sync_data_monitor_answered_in_order():
    evs = events([monitor_sync(1, 2, 3), monitor_rsp(1), monitor_rsp(2), monitor_rsp(3), *ping(4)])
    assert pairs(evs)[:4] == [(1, None, [2, 3, 4]), (2, 1, None), (3, 1, None), (4, 1, None)]
    lat = [e.latency_ns for e in evs[1:4]]
    response = len(monitor_rsp(1)) * CHAR + TURNAROUND
    assert lat == [TURNAROUND, TURNAROUND + response, TURNAROUND + 2 * response]
    assert not any(e.findings for e in evs)


def test_sync_data_monitor_one_missing():
    evs = events([monitor_sync(1, 2, 3), monitor_rsp(1), monitor_rsp(3), Gap(101), *ping(4)])
    assert pairs(evs)[:3] == [(1, None, [2, 3]), (2, 1, None), (3, 1, None)]
    # servo 2 never answered: missing, and nothing was out of order
    assert [(f.rule, f.frames) for e in evs for f in e.findings] == [("resp.missing", (1,))]
    assert "servo 2" in evs[0].findings[0].message


def test_sync_data_monitor_out_of_order():
    # Servo 2 answers first: every answer still pairs with the sync, and the order is its own finding.
    evs = events([monitor_sync(1, 2, 3), monitor_rsp(2), monitor_rsp(1), monitor_rsp(3), *ping(4)])
    assert pairs(evs)[:4] == [(1, None, [2, 3, 4]), (2, 1, None), (3, 1, None), (4, 1, None)]
    found = [(f.rule, f.severity, f.frames) for e in evs for f in e.findings]
    assert found == [("resp.out_of_order", "warning", (3,))]  # on the answer that came late
    assert "servo 1 answered sync frame 1 after servo 2, listed after it" in evs[2].findings[0].message
    untimed = events([monitor_sync(1, 2, 3), monitor_rsp(3), monitor_rsp(2), monitor_rsp(1), *ping(4)], timed=False)
    assert pairs(untimed)[:4] == [(1, None, [2, 3, 4]), (2, 1, None), (3, 1, None), (4, 1, None)]
    assert [(f.rule, f.frames) for e in untimed for f in e.findings] == [
        ("resp.out_of_order", (3,)), ("resp.out_of_order", (4,))]


def test_sync_data_monitor_all_missing_by_timeout():
    got = fired([monitor_sync(1, 2), *ping(4), Gap(101), *ping(4)])
    assert got == {"resp.missing": [1, 1]}


def test_sync_data_monitor_one_servo_superseded():
    # The master asks servo 2 again before its turn in the sync came: a collision with times,
    # without them the sync's question is closed.
    stream = [monitor_sync(1, 2), monitor_rsp(1), Gap(7), cmd("ping", servo_id=2), rsp("ping", servo_id=2)]
    evs = events(stream)
    assert pairs(evs) == [(1, None, [2]), (2, 1, None), (3, None, [4]), (4, 3, None)]
    # servo 2 answered the later ping: the sync's question to it is not coming
    assert [(f.rule, f.frames) for e in evs for f in e.findings] == [
        ("resp.missing", (1,)), ("resp.collision", (3, 1))]
    evs = events(stream, timed=False)
    assert pairs(evs) == [(1, None, [2]), (2, 1, None), (3, None, [4]), (4, 3, None)]
    assert [(f.rule, f.frames) for e in evs for f in e.findings] == [("resp.missing", (1,))]


def test_sync_moves_are_optional_per_servo():
    recs = [dict(servo_id=1, position=100, time=500, power=0), dict(servo_id=2, position=100, time=500, power=0)]
    assert fired([sync(0x08, 7, recs), *ping(3)]) == {}
    on = [*SWITCH_ON, sync(0x08, 7, recs), ack("single_turn_basic", 1), *ping(3)]
    evs = events(on)
    assert pairs(evs)[2:4] == [(3, None, [4]), (4, 3, None)]  # servo 2's switch is not known
    assert without(fired(on), "config.changed") == {}
    on_both = [*SWITCH_ON, move(2), ack("single_turn_basic", 2), sync(0x08, 7, recs), ack("single_turn_basic", 1),
               Gap(101), *ping(3)]
    assert without(fired(on_both), "config.changed") == {"resp.missing": [5]}


# -- unsolicited and collision --------------------------------------------------------
@pytest.mark.parametrize("stream,frame", [
    ([*ping(2), rsp("ping", servo_id=1)], 3),  # nothing asked
    ([cmd("ping", servo_id=1), rsp("ping", servo_id=2)], 2),  # another servo
    ([cmd("ping", servo_id=1), rsp("read_position", servo_id=1, position=0)], 2),  # another command
    ([*ping(1), rsp("ping", servo_id=1)], 3),  # answered twice (an echo)
])
def test_unsolicited(stream, frame):
    assert fired(stream)["resp.unsolicited"] == [frame]


def test_a_damaged_response_is_not_unsolicited():
    damaged = rsp("ping", servo_id=1)[:-1] + b"\x00"
    assert fired([*ping(1), damaged]) == {"frame.checksum": [3]}


def test_collision_names_the_command_and_the_response():
    evs = events([cmd("read_position", servo_id=1), Gap(6), cmd("ping", servo_id=2),
                  rsp("read_position", servo_id=1, position=0), rsp("ping", servo_id=2)])
    (f,) = [f for e in evs for f in e.findings]
    # Found when the late response came, on the command that did not wait for it.
    assert (f.rule, f.severity, f.frames) == ("resp.collision", "error", (2, 3, 1))
    assert f in evs[1].findings
    assert "frame 1" in f.message and "frame 3" in f.message


# -- output ---------------------------------------------------------------------------
def test_jsonl_request_in_response_in_latency():
    evs = events([monitor_sync(1, 2), monitor_rsp(1), monitor_rsp(2), cmd("async_write")])
    recs = [json.loads(lines(e)[0]) for e in evs]
    assert [(r["n"], r["request_in"], r["response_in"]) for r in recs] == [
        (1, None, [2, 3]), (2, 1, None), (3, 1, None), (4, None, None)]
    assert recs[0]["latency_s"] is None
    assert recs[1]["latency_s"] == pytest.approx(evs[1].latency_ns / 1e9)
    unanswered = json.loads(lines(events([cmd("ping", servo_id=1), Gap(101), *ping(2)])[0])[0])
    assert unanswered["response_in"] == [] and unanswered["findings"] == ["resp.missing"]


def test_untimed_capture_pairs_by_order():
    stream = [cmd("ping", servo_id=1), Late(500), rsp("ping", servo_id=1), cmd("read_position", servo_id=2),
              cmd("read_position", servo_id=2), rsp("read_position", servo_id=2, position=0), move(3),
              cmd("ping", servo_id=4)]
    evs = events(stream, timed=False)
    assert pairs(evs) == [(1, None, [2]), (2, 1, None), (3, None, []), (4, None, [5]), (5, 4, None),
                          (6, None, []), (7, None, [])]  # 500 ms is invisible without times
    assert all(e.latency_ns is None for e in evs)
    assert fired(stream, timed=False) == {"resp.missing": [3], "capture.edge": [7]}


def feed_all(analyzer: Analyzer, chunks) -> list[tuple[int, list[int]]]:
    """(record fed, numbers of the records that came out for it)."""
    return [(item.n if not hasattr(item, "frame") else item.frame.n, [e.n for e in analyzer.feed(item)])
            for item in decode(chunks)]


def test_commands_are_held_until_settled_and_output_keeps_capture_order():
    chunks = lay_out([cmd("ping", servo_id=1), cmd("ping", servo_id=2), rsp("ping", servo_id=2),
                      rsp("ping", servo_id=1), move(3), b"\x00\x00", *ping(4), Gap(120), *ping(5)])
    a = Analyzer()
    out = feed_all(a, chunks)
    # Nothing leaves before servo 1 answers (frame 4); the move waits for its timeout.
    assert out[:4] == [(1, []), (2, []), (3, []), (4, [1, 2, 3, 4])]
    assert out[4:8] == [(5, []), (6, []), (7, []), (8, [])]
    assert out[8] == (9, [5, 6, 7, 8])  # 120 ms later the move's optional response is not coming
    rest = [n for _, ns in out[9:] for n in ns] + [e.n for e in a.flush()]
    assert rest == [9, 10]


def test_output_order_equals_capture_order():
    stream = [monitor_sync(1, 2, 3), monitor_rsp(1), monitor_rsp(3), b"\x01\x02", cmd("read_position", servo_id=1),
              Gap(3), *ping(2), rsp("ping", servo_id=7), move(1), *ping(1), cmd("ping", servo_id=9)]
    for timed in (True, False):
        evs = events(stream, timed=timed)
        assert [e.n for e in evs] == list(range(1, len(evs) + 1)) == list(range(1, 13))


def test_holding_is_bounded_by_later_commands_without_times():
    a = Analyzer()
    chunks = [Chunk(None, move(1))] + [Chunk(None, c) for i in range(100) for c in ping(2 + i % 3)]
    longest = 0
    for item in decode(chunks):
        a.feed(item)
        longest = max(longest, len(a._queue))
    assert longest <= 2 * (a.pairer.max_commands + 1)
    assert not a.flush()


def test_holding_is_bounded_by_later_records_without_times():
    # One unanswered question, then only responses and noise: no command ever moves on.
    a = Analyzer()
    filler = [rsp("ping", servo_id=2), b"\x00"] * 1500
    longest = 0
    for item in decode([Chunk(None, cmd("ping", servo_id=1))] + [Chunk(None, c) for c in filler]):
        a.feed(item)
        longest = max(longest, len(a._queue))
    assert longest <= a.pairer.max_records + 1
    assert len(a.pairer.open) == 0


def test_timed_holding_ends_with_the_timeout():
    a = Analyzer(Options(timeout_ns=20 * MS))
    out = feed_all(a, lay_out([cmd("ping", servo_id=1), *ping(2), Gap(15), *ping(2), Gap(15), *ping(2)]))
    # Frame 4 starts 22 ms in, past ping 1's deadline (its last byte + 20 ms).
    assert out == [(1, []), (2, []), (3, []), (4, [1, 2, 3]), (5, [4, 5]), (6, []), (7, [6, 7])]
    assert a.flush() == []
    assert a.state.servos[1].online is False and a.state.servos[2].online is True


def test_a_data_answer_must_echo_the_data_id_asked_for():
    asked = cmd("read_data", servo_id=1, data_id=3)
    wrong = rsp("read_data", servo_id=1, data_id=4, value=1836)
    evs = events([asked, wrong, Gap(101), *ping(2)])
    assert evs[1].request_in is None
    assert {f.rule for e in evs for f in e.findings} >= {"resp.unsolicited", "resp.missing"}


# -- a healthy bus cut anywhere ------------------------------------------------------
def _reads(chunks, cuts):
    """The same wire read in other pieces, as serial reads: each byte keeps its time, each read is stamped
    at its last byte and knows the stamp of the read before it (the first, a moment before its first byte)."""
    times = [c.t_ns - (len(c.data) - 1 - i) * CHAR for c in chunks for i in range(len(c.data))]
    data = b"".join(c.data for c in chunks)
    bounds = [0, *sorted(set(cuts)), len(data)]
    reads, prev = [], times[0] - 1
    for a, b in pairwise(bounds):
        if b > a:
            reads.append(Chunk(times[b - 1], data[a:b], prev_ns=prev))
            prev = times[b - 1]
    return reads


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_a_window_of_a_healthy_bus_passes_at_warning(data):
    # What a ring-buffer file or a --duration capture holds: reads from anywhere to anywhere.
    wire = list(polling(cycles=6))
    total = sum(len(c.data) for c in wire)
    cuts = data.draw(st.lists(st.integers(1, total - 1), max_size=40))
    reads = _reads(wire, cuts)
    i = data.draw(st.integers(0, len(reads) - 1))
    j = data.draw(st.integers(i + 1, len(reads)))
    found = [(e.n, f.rule, f.severity) for e in analyze(decode(reads[i:j]), Options(), ESTIMATED)
             for f in e.findings]
    assert [x for x in found if x[2] != "info"] == []
    assert {x[1] for x in found} <= {"capture.edge"}


def test_a_servo_answers_in_order_so_an_older_question_is_closed_by_a_later_answer():
    # Servo 0 drops one read_position answer; its answer to a later question closes that one,
    # so the next read_position answer pairs with its own command, not the dropped one.
    stream = [cmd("read_position", servo_id=0), *ping(1), cmd("data_monitor", servo_id=0), monitor_rsp(0), *ping(1),
              cmd("read_position", servo_id=0), rsp("read_position", servo_id=0, position=5)]
    evs = events(stream)
    assert pairs(evs) == [(1, None, []), (2, None, [3]), (3, 2, None), (4, None, [5]), (5, 4, None),
                          (6, None, [7]), (7, 6, None), (8, None, [9]), (9, 8, None)]
    assert evs[8].latency_ns == TURNAROUND
    assert fired(stream, timeout_ns=10 * MS) == {"resp.missing": [1]}
    # With the SDKs' 100 ms the data monitor was sent while the first answer was still due.
    assert fired(stream) == {"resp.missing": [1], "resp.collision": [4]}
    assert "frame 4 was sent to it before its answer came" in evs[0].findings[0].message


def test_a_sync_servo_that_never_answers_is_missing_not_out_of_order():
    stream = [monitor_sync(0, 5, 1), monitor_rsp(0), monitor_rsp(1), Gap(101), *ping(2)]
    assert fired(stream) == {"resp.missing": [1]}


# -- an answer that came damaged --------------------------------------------------
def _damaged(frame: bytes, at: int) -> bytes:
    at %= len(frame)
    return frame[:at] + bytes((frame[at] ^ 0x10,)) + frame[at + 1:]


@pytest.mark.parametrize("at", [5, 4, -1])  # a data byte, the servo id, the checksum itself
def test_an_answer_with_a_bad_checksum_where_one_was_due_is_answered_damaged(at):
    ask, answer = cmd("read_position", servo_id=1), rsp("read_position", servo_id=1, position=900)
    later = cmd("read_position", servo_id=1)
    # on a silent bus: the damaged answer 0.5 ms after the command, the next command 7 ms after it
    evs = events([ask, Late(0.5), _damaged(answer, at), Gap(7), later, Late(0.5), answer])
    assert evs[1].request_in == 1 and evs[0].response_in == [2]
    rules = [f.rule for e in evs for f in e.findings]
    assert rules == ["frame.checksum"], rules  # no resp.missing, no resp.collision on the next command
    assert "the answer to frame 1 came damaged" in evs[1].findings[0].message
