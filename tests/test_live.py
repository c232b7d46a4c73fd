"""Live ports through real pseudo-terminals: record, live decode, a vanished port, Ctrl-C, SIGKILL."""
import json
import os
import random
import signal
import time

import pytest

from analyzer.model import Chunk
from analyzer.recorder import FLUSH_NS
from analyzer.sources import open_capture
from analyzer.sources import serial_port
from analyzer.sources.autobaud import score
from dissectors import build

from livebus import Pty, pty, start, stop, wait_for_open


def traffic(n: int, seed: int = 7) -> bytes:
    """A master polling three servos, with a little line noise."""
    rng = random.Random(seed)
    out = b""
    for i in range(n):
        sid = i % 3
        out += build("command", "read_position", servo_id=sid)
        out += build("response", "read_position", servo_id=sid, position=rng.randint(-1800, 1800))
        if i % 7 == 3:
            out += bytes(rng.randrange(256) for _ in range(3))
    return out


def recorded(path) -> list[Chunk]:
    return list(open_capture(str(path)).chunks)


def test_record_keeps_exactly_the_bytes_in_order(tmp_path):
    data = traffic(60)
    out = tmp_path / "bus.pcapng"
    with pty() as p:
        proc = start("record", p.path, "-o", str(out))
        wait_for_open(proc, p.path)
        p.send_paced(data)
        time.sleep(0.3)
        _, err = stop(proc)
    assert proc.returncode == 0, err
    chunks = recorded(out)
    assert b"".join(c.data for c in chunks) == data
    times = [c.t_ns for c in chunks]
    assert all(a < b for a, b in zip(times, times[1:]))
    assert len(chunks) > 1  # paced bytes arrive over many reads
    assert f"wrote {out}".encode() in err and b"Traceback" not in err


def test_nothing_reaches_the_bus(tmp_path):
    with pty() as p:
        proc = start("decode", p.path, "--format", "jsonl")
        wait_for_open(proc, p.path)
        p.send_paced(traffic(10))
        time.sleep(0.3)
        out, _ = stop(proc)
        assert p.pending() == b""
    assert [json.loads(x)["type"] for x in out.splitlines()].count("frame") == 20


def test_sigkill_leaves_a_file_that_decodes(tmp_path, cli):
    data = traffic(30)
    out = tmp_path / "killed.pcapng"
    with pty() as p:
        proc = start("record", p.path, "-o", str(out))
        wait_for_open(proc, p.path)
        p.send_paced(data)
        time.sleep(FLUSH_NS / 1e9 + 0.5)  # past the next flush
        stop(proc, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    result = cli("decode", str(out), "--format", "jsonl")
    assert result.returncode == 0, result.stderr
    frames = [r for r in map(json.loads, result.stdout.splitlines()) if r["type"] == "frame"]
    assert len(frames) == 60 and all(f["checksum_ok"] for f in frames)


def test_ctrl_c_closes_the_file_cleanly(tmp_path):
    out = tmp_path / "bus.pcapng"
    with pty() as p:
        proc = start("record", p.path, "-o", str(out))
        wait_for_open(proc, p.path)
        p.send_paced(traffic(5))
        time.sleep(0.2)
        _, err = stop(proc, signal.SIGINT)
    assert proc.returncode == 0, err
    assert b"Traceback" not in err and b"KeyboardInterrupt" not in err
    assert b"".join(c.data for c in recorded(out)) == traffic(5)


def test_live_decode_shows_frames_then_the_summary_on_ctrl_c():
    with pty() as p:
        proc = start("decode", p.path)
        wait_for_open(proc, p.path)
        p.send_paced(traffic(4))
        time.sleep(0.3)
        out, err = stop(proc, signal.SIGINT)
    assert proc.returncode == 0, err
    lines = out.decode().splitlines()
    assert sum("read_position" in line for line in lines) == 8 and "[answered in 2]" in lines[0]
    assert b"8 frames" in err and b"Traceback" not in err


def test_a_vanished_port_ends_the_capture_and_keeps_everything(tmp_path):
    out = tmp_path / "bus.pcapng"
    data = traffic(10)
    p = Pty()
    proc = start("record", p.path, "-o", str(out))
    wait_for_open(proc, p.path)
    p.send_paced(data)
    time.sleep(0.3)
    p.hang_up()
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 1
    last = err.decode().strip().splitlines()[-1]
    assert last.startswith("servoshark: error: ") and "unplugged" in last
    assert b"Traceback" not in err
    assert b"".join(c.data for c in recorded(out)) == data


def test_live_decode_of_a_vanished_port():
    p = Pty()
    proc = start("decode", p.path, "--format", "jsonl")
    wait_for_open(proc, p.path)
    p.send_paced(traffic(3))
    time.sleep(0.3)
    p.hang_up()
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 1
    assert [json.loads(x)["type"] for x in out.splitlines()].count("frame") == 6
    assert b"Traceback" not in err and b"error:" in err


def test_duration_stops_by_itself(tmp_path):
    out = tmp_path / "bus.pcapng"
    with pty() as p:
        t0 = time.monotonic()
        proc = start("record", p.path, "-o", str(out), "--duration", "0.5")
        _, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err
        assert time.monotonic() - t0 < 10
    assert recorded(out) == []


def test_two_ports_are_two_interfaces(tmp_path, cli):
    out = tmp_path / "tap.pcapng"
    with pty() as master_line, pty() as servo_line:
        proc = start("record", master_line.path, servo_line.path, "-o", str(out))
        wait_for_open(proc, master_line.path)
        wait_for_open(proc, servo_line.path)
        for sid in range(3):
            master_line.send_paced(build("command", "ping", servo_id=sid))
            time.sleep(0.002)
            servo_line.send_paced(build("response", "ping", servo_id=sid))
            time.sleep(0.006)
        time.sleep(0.2)
        stop(proc)
    chunks = recorded(out)
    assert {c.channel for c in chunks} == {0, 1}
    frames = [r for r in map(json.loads, cli("decode", str(out), "--format", "jsonl").stdout.splitlines())
              if r["type"] == "frame"]
    assert [(f["dir"], f["servo"]) for f in frames] == [(d, s) for s in range(3) for d in ("command", "response")]
    assert all(f["request_in"] or f["response_in"] for f in frames)


def test_ring_keeps_the_last_files(tmp_path, cli):
    out = tmp_path / "ring.pcapng"
    with pty() as p:
        proc = start("record", p.path, "-o", str(out), "--max-size", "0.0004", "--ring", "2")
        wait_for_open(proc, p.path)
        for _ in range(6):
            p.send_paced(traffic(8))
            time.sleep(0.05)
        time.sleep(0.2)
        _, err = stop(proc)
    assert proc.returncode == 0, err
    files = sorted(tmp_path.glob("ring_*.pcapng"))
    assert len(files) == 2
    assert files[0].name.startswith("ring_0") and files[0].name != files[1].name
    for f in files:
        assert cli("decode", str(f)).returncode == 0


def test_a_missing_port_is_one_line(cli, tmp_path):
    result = cli("record", "/dev/ttyNOSUCH0", "-o", str(tmp_path / "x.pcapng"))
    err = result.stderr.decode().strip().splitlines()
    # not a character device, so it is taken for a file name: no such file
    assert result.returncode == 2 and len(err) == 1 and err[0].startswith("servoshark: error: ")
    result = cli("record", "socket://127.0.0.1:9", "-o", str(tmp_path / "x.pcapng"))
    err = result.stderr.decode().strip().splitlines()
    assert result.returncode == 2 and len(err) == 1 and "cannot open" in err[0]


def test_latency_timer_warning(tmp_path, monkeypatch):
    dev = tmp_path / "ttyUSB7"
    (dev).mkdir()
    (dev / "latency_timer").write_text("16\n")
    monkeypatch.setattr(serial_port, "SYSFS_USB_SERIAL", tmp_path)
    said = []
    serial_port._check_latency_timer("/dev/ttyUSB7", said.append)
    assert len(said) == 1 and "16 ms" in said[0] and "echo 1 | sudo tee" in said[0]
    (dev / "latency_timer").write_text("1\n")
    said.clear()
    serial_port._check_latency_timer("/dev/ttyUSB7", said.append)
    assert said == []


def test_autobaud_scores_frames_against_junk():
    good = traffic(10)
    assert score(good, 115200) == (20, sum(1 for i in range(10) if i % 7 == 3) * 3)
    noise = bytes(random.Random(3).randrange(256) for _ in range(400))
    frames, junk = score(noise, 115200)
    assert frames <= 1 and junk > 300


def test_autobaud_on_a_live_port(tmp_path):
    with pty() as p:
        proc = start("record", p.path, "-o", str(tmp_path / "a.pcapng"), "--baud", "auto", "--duration", "6")
        wait_for_open(proc, p.path)
        end = time.monotonic() + 5
        while time.monotonic() < end and proc.poll() is None:
            p.send_paced(traffic(3))
            time.sleep(0.01)
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert b"baud: " in err and b"good frames" in err


@pytest.mark.parametrize("path,expect", [("socket://localhost:1", True), ("COM3", True), ("loop://", True),
                                         ("captures/noisy.bin", False), ("/dev/null", True)])
def test_is_port(path, expect):
    os.chdir(os.path.dirname(os.path.dirname(__file__)))
    assert serial_port.is_port(path) is expect
