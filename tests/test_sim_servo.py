"""SimServo with an injected clock: motion profiles, stop modes, origin, reset loop, buffers, config."""
import math

import pytest

from analyzer.framing import Splitter
from analyzer.sim import profile
from analyzer.sim.servo import SimServo, single_turn
from analyzer.sim.telemetry import adc_from_c
from dissectors import build, dissect
from dissectors.units import DATA_IDS, temperature_c

MS = 1_000_000
EXECUTING, ERROR, UNDERVOLTAGE = 1, 2, 1 << 4


def frame(raw: bytes):
    items = Splitter().feed(raw) + Splitter().flush()
    assert len(items) == 1 and items[0].checksum_ok, raw.hex()
    return items[0]


def send(servo: SimServo, t_ms: float, name_or_raw, **fields) -> list:
    """Give the servo a command (built from its fields, or raw bytes) at t_ms; its responses, dissected."""
    raw = name_or_raw if isinstance(name_or_raw, bytes) else build("command", name_or_raw, **fields)
    f = frame(raw)
    out = []
    for resp in servo.handle(f.cmd_id, dissect(f).fields, round(t_ms * MS)):
        d = dissect(frame(resp))
        assert d.frame.kind == "response" and d.malformed is None
        out.append(d)
    return out


def one(servo, t_ms, name, **fields) -> dict:
    answers = send(servo, t_ms, name, **fields)
    assert len(answers) == 1, answers
    return answers[0].fields


def position(servo, t_ms) -> int:
    return one(servo, t_ms, "read_multi_turn", servo_id=servo.servo_id)["position"]


def status(servo, t_ms) -> int:
    return one(servo, t_ms, "read_data", servo_id=servo.servo_id, data_id=5)["value"]


def answering(servo_id=0, **kw) -> SimServo:
    return SimServo(servo_id, response_switch=1, **kw)


# -- fixed and optional responses ----------------------------------------------
def test_fixed_responses_come_without_the_switch():
    s = SimServo(3)
    assert one(s, 0, "ping", servo_id=3) == {"servo_id": 3}
    assert one(s, 1, "read_position", servo_id=3) == {"servo_id": 3, "position": 0}
    assert one(s, 2, "read_multi_turn", servo_id=3) == {"servo_id": 3, "position": 0, "turns": 0}
    assert one(s, 3, "data_monitor", servo_id=3)["servo_id"] == 3
    assert one(s, 4, "read_data", servo_id=3, data_id=33) == {"servo_id": 3, "data_id": 33, "value": 0}
    assert send(s, 5, "ping", servo_id=4) == []  # another servo's


def test_optional_responses_follow_data_id_33():
    s = SimServo(0)
    move = dict(servo_id=0, position=100, time=100, power=0)
    assert send(s, 0, "single_turn_basic", **move) == []
    assert one(s, 10, "write_data", servo_id=0, data_id=33, value=1) == {"servo_id": 0, "data_id": 33, "result": 1}
    assert one(s, 20, "single_turn_basic", **move) == {"servo_id": 0, "result": 1}
    assert one(s, 30, "stop", servo_id=0, mode=0x11, power=0) == {"servo_id": 0, "result": 1}
    assert send(s, 40, "write_data", servo_id=0, data_id=33, value=0) == []
    assert send(s, 50, "single_turn_basic", **move) == []


def test_broadcast_moves_every_servo_and_gets_no_answer():
    servos = [answering(i) for i in range(3)]
    raw = build("command", "single_turn_basic", servo_id=0xFF, position=450, time=100, power=0)
    for s in servos:
        assert send(s, 0, raw) == []
        assert send(s, 1, "ping", servo_id=0xFF) == []
        assert position(s, 200) == 450


# -- motion profiles -----------------------------------------------------------
def test_basic_move_goes_at_constant_speed_and_ends_on_time():
    s = SimServo(0)
    send(s, 0, "single_turn_basic", servo_id=0, position=900, time=500, power=0)
    assert status(s, 1) & EXECUTING
    assert position(s, 250) == 450
    assert position(s, 499) < 900
    assert position(s, 500) == 900
    assert not status(s, 501) & EXECUTING


def test_time_based_move_is_a_trapezoid_ending_at_the_time():
    s = SimServo(0)
    send(s, 0, "single_turn_time", servo_id=0, position=900, time=1000, accel=200, decel=300, power=0)
    peak = 900 / (1000 - 100 - 150)  # 0.1 deg per ms
    assert position(s, 100) == round(peak * 100 ** 2 / 400)
    assert position(s, 200) == round(peak * 100)
    assert position(s, 500) == round(peak * (100 + 300))
    assert s.position(999 * MS) < 900
    samples = [position(s, t) for t in range(500, 1001, 50)]
    assert samples == sorted(samples) and samples[-1] == 900


def test_ramps_below_20_ms_have_no_effect_and_long_ones_are_shortened():
    p = profile.timed(0, 1000, 0, 1000, 19, 10)
    assert (p.accel_ns, p.decel_ns) == (0, 0) and p.position(500 * MS) == 500
    p = profile.timed(0, 1000, 0, 1000, 800, 800)
    assert p.end_ns == 1000 * MS and p.accel_ns == p.decel_ns == 500 * MS
    assert p.position(500 * MS) == pytest.approx(500)


def test_speed_based_move_lasts_distance_over_speed_plus_half_the_ramps():
    s = SimServo(0)
    send(s, 0, "single_turn_speed", servo_id=0, position=-900, speed=1800, accel=100, decel=100, power=0)
    end = 900 / 1.8 + 100  # ms: 500 at 180 deg/s, plus (100 + 100) / 2
    assert s.position(round((end - 1) * MS)) > -900
    assert position(s, end) == -900
    speed = profile.by_speed(0, 900, 0, 1800, 100, 100)
    assert speed.speed(300 * MS) == pytest.approx(1800)


def test_speed_based_move_too_short_for_its_speed_is_a_triangle():
    p = profile.by_speed(0, 10, 0, 1800, 200, 200)
    assert p.cruise_ns == 0 and p.accel_ns == p.decel_ns
    assert p.position(p.end_ns) == 10
    assert max(p.speed(t) for t in range(0, p.end_ns, MS)) < 1800
    assert p.position(p.accel_ns) == pytest.approx(5, abs=0.01)


def test_speed_zero_and_out_of_range_moves_are_refused():
    s = answering()
    assert one(s, 0, "single_turn_speed", servo_id=0, position=100, speed=0, accel=0, decel=0, power=0)["result"] == 0
    assert status(s, 1) & ERROR
    assert one(s, 2, "single_turn_basic", servo_id=0, position=1801, time=10, power=0)["result"] == 0
    assert one(s, 3, "multi_turn_basic", servo_id=0, position=3_686_401, time=10, power=0)["result"] == 0
    assert position(s, 100) == 0
    assert one(s, 101, "single_turn_basic", servo_id=0, position=1800, time=0, power=0)["result"] == 1
    assert not status(s, 102) & ERROR  # cleared by the next good command
    assert position(s, 102) == 1800


def test_multi_turn_moves_report_turns_and_wrap_the_single_turn_read():
    s = SimServo(0)
    send(s, 0, "multi_turn_time", servo_id=0, position=8099, time=1500, accel=300, decel=300, power=0)
    assert 0 < position(s, 750) < 8099
    assert one(s, 1500, "read_multi_turn", servo_id=0) == {"servo_id": 0, "position": 8099, "turns": 2}
    assert one(s, 1501, "read_position", servo_id=0)["position"] == 899
    monitor = one(s, 1502, "data_monitor", servo_id=0)
    assert (monitor["position"], monitor["turns"]) == (8099, 2)
    send(s, 1600, "multi_turn_speed", servo_id=0, position=-4899, speed=3600, accel=100, decel=100, power=0)
    end = 1600 + (8099 + 4899) / 3.6 + 100
    assert one(s, end, "read_multi_turn", servo_id=0) == {"servo_id": 0, "position": -4899, "turns": -1}
    assert single_turn(-4899) == -1299 and single_turn(1800) == 1800 and single_turn(-1800) == -1800


# -- stop modes, origin, reset loop, damping -------------------------------------
def test_stop_modes_freeze_the_move():
    s = answering()
    send(s, 0, "single_turn_basic", servo_id=0, position=1000, time=1000, power=0)
    assert one(s, 400, "stop", servo_id=0, mode=0x11, power=0)["result"] == 1
    assert position(s, 401) == 400 and position(s, 2000) == 400
    assert s.state == "holding" and not status(s, 2001) & EXECUTING
    assert one(s, 2100, "stop", servo_id=0, mode=0x10, power=0)["result"] == 1
    assert s.state == "released"
    assert one(s, 2200, "stop", servo_id=0, mode=0x12, power=500)["result"] == 1
    assert s.state == "damping"
    assert one(s, 2300, "stop", servo_id=0, mode=0x13, power=0)["result"] == 0
    assert s.state == "damping" and status(s, 2301) & ERROR


def test_set_origin_only_when_released():
    s = answering()
    send(s, 0, "single_turn_basic", servo_id=0, position=600, time=100, power=0)
    assert one(s, 200, "set_origin", servo_id=0, reset=0)["result"] == 0  # holding: ignored
    assert position(s, 201) == 600 and status(s, 202) & ERROR
    send(s, 300, "stop", servo_id=0, mode=0x10, power=0)
    assert one(s, 400, "set_origin", servo_id=0, reset=0)["result"] == 1
    assert position(s, 401) == 0 and not status(s, 402) & ERROR


def test_reset_loop_keeps_the_position_within_one_turn_only_when_released():
    s = answering()
    send(s, 0, "multi_turn_basic", servo_id=0, position=4899, time=0, power=0)
    assert one(s, 10, "reset_loop", servo_id=0)["result"] == 0  # holding
    assert position(s, 11) == 4899
    send(s, 20, "stop", servo_id=0, mode=0x10, power=0)
    assert one(s, 30, "reset_loop", servo_id=0)["result"] == 1
    assert one(s, 40, "read_multi_turn", servo_id=0) == {"servo_id": 0, "position": 1299, "turns": 0}  # section 15


def test_damping_only_when_released_or_damping():
    s = answering()
    send(s, 0, "single_turn_basic", servo_id=0, position=100, time=0, power=0)
    assert one(s, 10, "damping", servo_id=0, power=500)["result"] == 0
    send(s, 20, "stop", servo_id=0, mode=0x10, power=0)
    released = one(s, 30, "data_monitor", servo_id=0)["current"]
    assert one(s, 40, "damping", servo_id=0, power=500)["result"] == 1
    assert s.state == "damping"
    assert one(s, 50, "data_monitor", servo_id=0)["current"] > released
    assert one(s, 60, "damping", servo_id=0, power=800)["result"] == 1


# -- async and sync --------------------------------------------------------------
def test_async_buffer_stores_the_next_move_until_activate():
    s = answering()
    assert send(s, 0, "async_write") == []
    assert one(s, 1, "single_turn_basic", servo_id=0, position=500, time=100, power=0)["result"] == 1
    assert position(s, 500) == 0  # stored, not run
    assert send(s, 1000, "async_activate", action=0) == []
    assert position(s, 1050) == 250 and position(s, 1100) == 500
    assert s.buffered is None and not s.armed


def test_async_cancel_drops_the_stored_move():
    s = SimServo(0)
    send(s, 0, "async_write")
    send(s, 1, "single_turn_basic", servo_id=0, position=500, time=100, power=0)
    send(s, 10, "async_activate", action=1)
    send(s, 20, "async_activate", action=0)
    assert position(s, 500) == 0


def test_a_second_move_with_one_buffered_runs_at_once():
    s = SimServo(0)
    send(s, 0, "async_write")
    send(s, 1, "single_turn_basic", servo_id=0, position=500, time=0, power=0)  # stored
    send(s, 2, "single_turn_basic", servo_id=0, position=-300, time=0, power=0)  # runs
    assert position(s, 3) == -300
    send(s, 10, "async_activate", action=0)
    assert position(s, 11) == 500


def test_sync_runs_each_servos_own_record():
    # Section 18.2's example: servo 1 to +30 deg in 1000 ms, servo 2 to +60 deg in 2000 ms.
    raw = bytes.fromhex("124c1911080702012c01e80300000258 02d00700 00e5".replace(" ", ""))
    servos = {i: SimServo(i) for i in (0, 1, 2)}
    for s in servos.values():
        assert send(s, 0, raw) == []
    assert [position(servos[i], 1000) for i in (0, 1, 2)] == [0, 300, 300]
    assert position(servos[2], 2000) == 600


def test_sync_data_monitor_and_sync_move_acks():
    s = answering(2)
    records = [{"servo_id": i} for i in (1, 2, 0)]
    raw = build("command", "sync", cmd=0x16, length=1, count=3, records=records)
    answers = send(s, 0, raw)
    assert [(a.name, a.servo) for a in answers] == [("data_monitor", 2)]
    raw = build("command", "sync", cmd=0x08, length=7, count=2, records=[
        {"servo_id": 2, "position": 100, "time": 0, "power": 0}, {"servo_id": 5, "position": 9, "time": 0, "power": 0}])
    assert [(a.name, a.fields["result"]) for a in send(s, 1, raw)] == [("single_turn_basic", 1)]
    assert position(s, 2) == 100


# -- configuration ---------------------------------------------------------------
def test_id_change_answers_from_the_old_id_then_the_new_one():
    s = answering(0)
    assert one(s, 0, "write_data", servo_id=0, data_id=34, value=7) == {"servo_id": 0, "data_id": 34, "result": 1}
    assert send(s, 1, "ping", servo_id=0) == []
    assert one(s, 2, "ping", servo_id=7) == {"servo_id": 7}
    assert one(s, 3, "read_data", servo_id=7, data_id=34)["value"] == 7
    assert one(s, 4, "write_data", servo_id=7, data_id=34, value=255)["result"] == 0  # 0xff is broadcast


def test_config_writes_are_checked_and_read_back():
    s = answering()
    assert one(s, 0, "write_data", servo_id=0, data_id=36, value=8)["result"] == 1
    assert one(s, 1, "read_data", servo_id=0, data_id=36)["value"] == 8
    assert one(s, 2, "write_data", servo_id=0, data_id=36, value=9)["result"] == 0
    assert one(s, 3, "read_data", servo_id=0, data_id=36)["value"] == 8
    assert one(s, 4, "write_data", servo_id=0, data_id=1, value=5000)["result"] == 0  # read-only
    assert one(s, 5, "write_data", servo_id=0, data_id=99, value=1)["result"] == 0  # unknown
    assert one(s, 6, "write_data", servo_id=0, data_id=51, value=-900)["result"] == 1
    assert one(s, 7, "read_data", servo_id=0, data_id=51)["value"] == -900


def test_angle_limits_clamp_single_turn_targets_when_switched_on():
    s = SimServo(0)
    send(s, 0, "single_turn_basic", servo_id=0, position=1700, time=0, power=0)
    assert position(s, 1) == 1700
    send(s, 2, "write_data", servo_id=0, data_id=48, value=1)
    send(s, 3, "single_turn_basic", servo_id=0, position=1700, time=0, power=0)
    assert position(s, 4) == 1350
    send(s, 5, "single_turn_basic", servo_id=0, position=-1700, time=0, power=0)
    assert position(s, 6) == -1350


def test_every_data_id_is_readable_with_its_size():
    s = SimServo(4)
    defaults = {33: 0, 34: 4, 36: 5, 39: 4000, 40: 8400, 41: 651, 42: 10000, 43: 4000, 50: 3000, 51: 1350, 52: -1350}
    for data_id, info in DATA_IDS.items():
        answers = send(s, data_id, "read_data", servo_id=4, data_id=data_id)
        assert len(answers) == 1, data_id
        a = answers[0]
        assert a.frame.length == 2 + info.size and a.fields["data_id"] == data_id
        if data_id in defaults:
            assert a.fields["value"] == defaults[data_id], data_id
    assert send(s, 100, "read_data", servo_id=4, data_id=99) == []


def test_monitor_values_are_plausible_and_follow_the_motion():
    s = SimServo(1)
    still = one(s, 0, "data_monitor", servo_id=1)
    assert 7600 <= still["voltage"] <= 8000
    assert 28 <= temperature_c(still["temperature"]) <= 32
    assert still["status"] == 0 and still["current"] < 60
    send(s, 10, "single_turn_basic", servo_id=1, position=1500, time=500, power=0)
    moving = one(s, 200, "data_monitor", servo_id=1)
    assert moving["status"] & EXECUTING and moving["current"] > 3 * still["current"]
    assert moving["power"] == pytest.approx(moving["voltage"] * moving["current"] / 1000, rel=0.01)
    assert one(s, 200, "read_data", servo_id=1, data_id=3)["value"] > still["power"]
    assert abs(adc_from_c(30.5) - 1836) <= 2  # ERRATA: ADC 1836 is about 30.5 C


def test_protection_bits_follow_the_limits():
    s = SimServo(0)
    send(s, 0, "write_data", servo_id=0, data_id=39, value=8000)
    assert status(s, 1) & UNDERVOLTAGE
    send(s, 2, "write_data", servo_id=0, data_id=39, value=4000)
    assert status(s, 3) == 0
    send(s, 4, "write_data", servo_id=0, data_id=42, value=100)
    send(s, 5, "single_turn_basic", servo_id=0, position=1500, time=500, power=0)
    monitor = one(s, 100, "data_monitor", servo_id=0)
    assert monitor["power"] <= 100 and monitor["status"] & (1 << 6)  # overpower


def test_the_clock_never_goes_back():
    s = SimServo(0)
    send(s, 0, "single_turn_basic", servo_id=0, position=100, time=100, power=0)
    assert position(s, 200) == 100
    assert position(s, 50) == 100  # an earlier time is taken as the latest one
    assert math.isclose(s.position(50 * MS), 100)


# -- the vendor-only commands ----------------------------------------------------------
def test_vendor_commands_are_answered_as_the_registry_says():
    s = answering(1)
    one(s, 0, "single_turn_basic", servo_id=1, position=300, time=0, power=0)
    assert one(s, 10, "wheel_mode", servo_id=1, method=0x81, speed=90, value=0) == {"servo_id": 1, "result": 1}
    assert not s.moving(11 * MS)  # out of position control; the wheel's turning is not modelled
    block = bytes(range(32))
    assert one(s, 12, "write_user_data", servo_id=1, data=block) == {"servo_id": 1, "result": 1}
    assert one(s, 13, "read_user_data", servo_id=1) == {"servo_id": 1, "data": block.hex()}
    assert one(s, 14, "reset_user_data", servo_id=1) == {"servo_id": 1, "result": 1}
    assert one(s, 15, "read_user_data", servo_id=1) == {"servo_id": 1, "data": bytes(32).hex()}
    # the optional acks only with the response switch on; the read always
    quiet = SimServo(1)
    assert send(quiet, 0, "wheel_mode", servo_id=1, method=1, speed=90, value=0) == []
    assert len(send(quiet, 1, "read_user_data", servo_id=1)) == 1
