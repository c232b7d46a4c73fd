"""Bus state (analyzer/state.py): per servo, what the traffic has shown so far."""
from __future__ import annotations

import pytest

from analyzer.analysis import Analyzer
from analyzer.pipeline import decode
from analyzer.state import DAMPING, HOLDING, RELEASED

from test_rules import START, Gap, cmd, lay_out, monitor_rsp, move, ping, rsp, stop, sync


def state_after(items, timed: bool = True):
    a = Analyzer()
    for item in decode(lay_out(items, timed)):
        a.feed(item)
    a.flush()
    return a.state


def read(servo, data_id, value):
    return [cmd("read_data", servo_id=servo, data_id=data_id), rsp("read_data", servo_id=servo, data_id=data_id,
                                                                   value=value)]


def write(servo, data_id, value, answered=False):
    frames = [cmd("write_data", servo_id=servo, data_id=data_id, value=value)]
    if answered:
        frames.append(rsp("write_data", servo_id=servo, data_id=data_id, result=1))
    return frames


def test_nothing_seen_nothing_known():
    s = state_after([])
    assert s.servos == {} and s.baud is None and not s.async_armed
    servo = state_after([move(4)]).servos[4]
    assert (servo.online, servo.position_deg, servo.voltage_v, servo.temperature_c, servo.answers_optional) == (
        None, None, None, None, None)
    assert servo.motion == HOLDING and servo.status_flags == () and servo.config == {}


def test_online_from_a_response_offline_from_a_missing_fixed_one():
    s = state_after([*ping(1), cmd("ping", servo_id=2), Gap(101), *ping(1)])
    assert s.servos[1].online is True and s.servos[2].online is False
    assert s.servos[1].last_seen_ns is not None and s.servos[1].last_seen_ns > START
    # An optional response not coming says nothing about being online.
    assert state_after([move(3)]).servos[3].online is None


def test_back_online():
    s = state_after([cmd("ping", servo_id=1), cmd("ping", servo_id=1), rsp("ping", servo_id=1)])
    assert s.servos[1].online is True


def test_positions_single_and_multi_turn():
    s = state_after([cmd("read_position", servo_id=1), rsp("read_position", servo_id=1, position=902)])
    assert s.servos[1].position_deg == pytest.approx(90.2)
    s = state_after([cmd("read_multi_turn", servo_id=1), rsp("read_multi_turn", servo_id=1, position=4899, turns=1)])
    assert (s.servos[1].position_deg, s.servos[1].turns) == (pytest.approx(489.9), 1)
    # A move's position is a target, not where the servo is.
    s = state_after([cmd("read_position", servo_id=1), rsp("read_position", servo_id=1, position=-50), move(1, 900)])
    assert s.servos[1].position_deg == pytest.approx(-5.0)


def test_data_monitor_sets_everything_it_carries():
    r = rsp("data_monitor", servo_id=0, voltage=7811, current=30, power=234, temperature=1836, status=0,
            position=2991, turns=0)  # the document's example (22.3, ERRATA 14)
    servo = state_after([cmd("data_monitor", servo_id=0), r]).servos[0]
    assert servo.voltage_v == pytest.approx(7.811)
    assert (servo.current_ma, servo.power_mw, servo.turns, servo.status_flags) == (30, 234, 0, ())
    assert servo.position_deg == pytest.approx(299.1)
    assert servo.temperature_c == pytest.approx(30.5, abs=0.05)  # ERRATA "Units": ADC 1836 is about 30.5 C


@pytest.mark.parametrize("adc,celsius", [(1191, 50), (941, 60), (741, 70), (598, 79)])
def test_temperature_in_celsius_from_the_ntc_table(adc, celsius):
    servo = state_after([cmd("data_monitor", servo_id=1), monitor_rsp(1, temperature=adc)]).servos[1]
    assert servo.temperature_c == pytest.approx(celsius, abs=0.05)
    assert state_after(read(1, 4, adc)).servos[1].temperature_c == pytest.approx(celsius, abs=0.05)


def test_read_data_status_parameters():
    s = state_after([*read(1, 1, 7400), *read(1, 2, 120), *read(1, 3, 880), *read(1, 5, 0b1010_0101)])
    servo = s.servos[1]
    assert servo.voltage_v == pytest.approx(7.4)
    assert (servo.current_ma, servo.power_mw) == (120, 880)
    assert servo.status_flags == ("executing", "stall", "overcurrent", "overtemperature")


def test_status_flags_follow_the_latest_report():
    s = state_after([cmd("data_monitor", servo_id=1), monitor_rsp(1, status=0b0001_0000),
                     cmd("data_monitor", servo_id=1), monitor_rsp(1, status=0)])
    assert s.servos[1].status_flags == ()
    s = state_after([cmd("data_monitor", servo_id=1), monitor_rsp(1, status=0b0100_1000)])
    assert s.servos[1].status_flags == ("overvoltage", "overpower")


def test_config_values_written_and_read():
    s = state_after([*write(1, 38, 9000), *read(1, 41, 651), *write(1, 51, -1350), *read(1, 46, 1)])
    assert s.servos[1].config == {38: 9000, 41: 651, 51: -1350, 46: 1}
    # The latest value wins, whether read or written.
    assert state_after([*write(1, 42, 5000), *read(1, 42, 6000)]).servos[1].config[42] == 6000


def test_response_switch_from_write_and_read():
    assert state_after(write(1, 33, 1)).servos[1].answers_optional is True
    assert state_after([*write(1, 33, 1), *write(1, 33, 0)]).servos[1].answers_optional is False
    assert state_after(read(2, 33, 1)).servos[2].answers_optional is True
    assert state_after([move(3), rsp("single_turn_basic", servo_id=3, result=1)]).servos[3].answers_optional is True


@pytest.mark.parametrize("frames,motion", [
    ([move(1)], HOLDING),
    ([cmd("multi_turn_speed", servo_id=1, position=0, speed=100, accel=100, decel=100, power=0)], HOLDING),
    ([move(1), stop(1, 0x10)], RELEASED),
    ([stop(1, 0x10), stop(1, 0x11)], HOLDING),
    ([move(1), stop(1, 0x12)], DAMPING),
    ([move(1), stop(1, 0x10), cmd("damping", servo_id=1, power=500)], DAMPING),
    ([stop(1, 0x10), move(1)], HOLDING),
    ([stop(1, 0x10), stop(1, 0x13)], RELEASED),  # an unknown mode changes nothing known
    ([stop(1, 0x10), cmd("set_origin", servo_id=1, reset=0), cmd("reset_loop", servo_id=1)], RELEASED),
    ([stop(1, 0x10), move(1)[:-1] + b"\x00"], RELEASED),  # a damaged frame tells nothing
])
def test_released_or_holding(frames, motion):
    assert state_after(frames).servos[1].motion == motion


def test_sync_and_broadcast_moves_hold_every_servo_they_address():
    recs = [dict(servo_id=s, position=0, time=500, power=0) for s in (1, 2)]
    s = state_after([stop(1), stop(2), stop(3), sync(0x08, 7, recs)])
    assert [s.servos[i].motion for i in (1, 2, 3)] == [HOLDING, HOLDING, RELEASED]
    s = state_after([stop(1), stop(2), move(0xFF)])
    assert [s.servos[i].motion for i in (1, 2)] == [HOLDING, HOLDING]
    assert 0xFF not in s.servos


def test_async_buffer():
    before = [stop(1), stop(2), cmd("async_write")]
    s = state_after(before)
    assert s.async_armed and not s.servos[1].buffered
    s = state_after([*before, move(1)])
    assert s.servos[1].buffered and s.servos[1].motion == RELEASED  # stored, not run
    assert not s.servos[2].buffered
    s = state_after([*before, move(1), move(1)])
    assert s.servos[1].buffered and s.servos[1].motion == HOLDING  # the second one runs at once
    s = state_after([*before, move(1), move(2), cmd("async_activate", action=0)])
    assert not s.async_armed
    assert [(s.servos[i].buffered, s.servos[i].motion) for i in (1, 2)] == [(False, HOLDING)] * 2
    s = state_after([*before, move(1), cmd("async_activate", action=1)])
    assert (s.servos[1].buffered, s.servos[1].motion) == (False, RELEASED)  # cancelled
    s = state_after([*before, move(1), cmd("async_activate", action=0), move(2)])
    assert (s.servos[2].buffered, s.servos[2].motion) == (False, HOLDING)  # the buffer closed


def test_servo_id_change_moves_the_state_to_the_new_id():
    s = state_after([*write(1, 33, 1), *read(1, 1, 7400), stop(1), *write(1, 34, 7)])
    assert 1 not in s.servos
    servo = s.servos[7]
    assert (servo.servo_id, servo.voltage_v, servo.motion, servo.answers_optional) == (7, 7.4, RELEASED, True)
    assert servo.config[34] == 7
    # Traffic under the new id updates the same record.
    s = state_after([*read(1, 1, 7400), *write(1, 34, 7), *read(7, 2, 55)])
    assert set(s.servos) == {7} and (s.servos[7].voltage_v, s.servos[7].current_ma) == (7.4, 55)


def test_servo_id_change_to_broadcast_or_the_same_id_is_not_followed():
    s = state_after([*write(1, 34, 0xFF), *write(2, 34, 2)])
    assert set(s.servos) == {1, 2}
    assert (s.servos[1].servo_id, s.servos[2].servo_id) == (1, 2)


def test_baud_change():
    assert state_after(write(1, 36, 8)).baud == 1_000_000
    assert state_after([*write(1, 36, 8), *write(1, 36, 5)]).baud == 115_200
    assert state_after([*write(1, 36, 8), *write(1, 36, 9)]).baud == 1_000_000  # not a baud code
    s = state_after(read(1, 36, 8))
    assert s.baud is None and s.servos[1].config[36] == 8  # a read shows the setting, not a change


def test_untimed_capture_builds_the_same_state_without_times():
    frames = [*ping(1), cmd("data_monitor", servo_id=1), monitor_rsp(1, status=0b100), stop(1)]
    timed, untimed = state_after(frames).servos[1], state_after(frames, timed=False).servos[1]
    assert untimed.last_seen_ns is None and timed.last_seen_ns is not None
    untimed.last_seen_ns = timed.last_seen_ns
    assert untimed == timed


def test_a_no_data_monitor_reply_leaves_the_position_alone():
    # ERRATA: position 0xF1F00001 with turns 0 is the vendor SDK's "no data"
    no_data = rsp("data_monitor", servo_id=1, voltage=7800, current=0, power=0, temperature=1836, status=0,
                  position=-235929599, turns=0)
    s = state_after([*read(1, 1, 7800), cmd("read_position", servo_id=1),
                     rsp("read_position", servo_id=1, position=300), cmd("data_monitor", servo_id=1), no_data])
    assert s.servos[1].position_deg == 30.0


def test_a_broadcast_id_write_does_not_merge_the_servos():
    s = state_after([*ping(1), *ping(2), cmd("write_data", servo_id=0xFF, data_id=34, value=7)])
    assert set(s.servos) == {1, 2}


def test_an_id_change_onto_a_servo_already_there_keeps_both_known():
    s = state_after([*ping(1), *ping(2), *write(1, 34, 2)])
    assert set(s.servos) == {1, 2}
