"""The whole live path: a pyserial master drives `sim`, `record` on the sniffer pty keeps every byte."""
import json
import signal
from itertools import pairwise

from analyzer.sources import open_capture

from livebus import start, stop, wait_for_open
from test_sim import answer, cmd, drive, rlen, servoshark_sim


def test_record_on_the_sniffer_captures_what_the_master_and_servos_said(tmp_path, cli):
    out = tmp_path / "sim.pcapng"
    with servoshark_sim(tmp_path, "--servos", "0,1,2", "--seed", "3") as sim:
        rec = start("record", sim.sniffer, "-o", str(out))
        wait_for_open(rec, sim.sniffer)
        steps = [
            (cmd("ping", servo_id=1), 6, 7),
            (cmd("read_position", servo_id=2), rlen("read_position", servo_id=2, position=0), 7),
            (cmd("single_turn_time", servo_id=2, position=450, time=400, accel=20, decel=20, power=0), 0, 7),
            # a pause before each step, in ms; a step that expects no answer listens 100 ms
            (cmd("data_monitor", servo_id=2), 21, 7),
            (cmd("read_position", servo_id=2), rlen("read_position", servo_id=2, position=0), 450),
        ]
        answers = drive(sim.master, steps)
        _, err = stop(rec, signal.SIGINT)
    assert rec.returncode == 0, err
    pong, before, silent, monitor, after = (a for a, _ in answers)
    assert answer(pong).name == "ping" and silent == b""
    assert answer(monitor).name == "data_monitor" and answer(monitor).fields["status"] & 1  # still moving
    assert answer(after).fields["position"] == 450

    wire = b"".join(c + a for (c, _, _), (a, _) in zip(steps, answers, strict=True))
    chunks = list(open_capture(str(out)).chunks)
    assert b"".join(c.data for c in chunks) == wire
    assert all(a.t_ns <= b.t_ns for a, b in pairwise(chunks))  # the host clock may stamp two reads alike

    records = [json.loads(x) for x in cli("decode", str(out), "--format", "jsonl").stdout.splitlines()]
    frames = [r for r in records if r["type"] == "frame"]
    assert [(f["dir"], f["cmd"]) for f in frames] == [
        ("command", "ping"), ("response", "ping"), ("command", "read_position"), ("response", "read_position"),
        ("command", "single_turn_time"), ("command", "data_monitor"), ("response", "data_monitor"),
        ("command", "read_position"), ("response", "read_position")]
    # Read times carry the host's scheduling: on a loaded machine a read can be stamped many
    # milliseconds late, so no number is certain, only that each answer is paired with its
    # command and, where its latency could be measured, comes after it.
    responses = [f for f in frames if f["dir"] == "response"]
    assert all(f["request_in"] == f["n"] - 1 for f in responses), [(f["n"], f["request_in"]) for f in responses]
    # (0 where the bounds, clamped at no silence, left no more: a read stamped late)
    assert all(f["latency_s"] is None or f["latency_s"] >= 0 for f in responses), [f["latency_s"] for f in responses]
    assert cli("check", str(out)).returncode == 0


def test_live_decode_of_the_sniffer_while_a_scripted_master_polls(tmp_path):
    with servoshark_sim(tmp_path, "--servos", "0,1", "--master", "polling", "--seed", "5") as sim:
        dec = start("decode", sim.sniffer, "--format", "jsonl", "--duration", "1.5")
        out, err = dec.communicate(timeout=20)
    assert dec.returncode == 0, err
    records = [json.loads(x) for x in out.splitlines()]
    frames = [r for r in records if r["type"] == "frame"]
    assert len(frames) > 20
    # The sniffer may open after a command and stop inside a frame: leave out the edges.
    responses = [f for f in frames[1:] if f["dir"] == "response" and not f["truncated"]]
    assert responses and all(f["request_in"] is not None for f in responses)
    assert b"frames" in err  # the summary at the end
