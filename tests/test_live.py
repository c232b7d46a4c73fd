"""Live ports through real pseudo-terminals: record, live decode, a vanished port, Ctrl-C, SIGKILL."""
import json
import os
import random
import signal
import time
from itertools import pairwise

import pytest

from analyzer.model import Chunk
from analyzer.recorder import FLUSH_NS
from analyzer.sources import open_capture, serial_port
from analyzer.sources.autobaud import _Score, score
from dissectors import build

from livebus import Pty, pty, start, stop, traffic, wait_for_open


def recorded(path) -> list[Chunk]:
    """The reads in a recording (its end-of-capture marker left out: an empty chunk with a time)."""
    return [c for c in open_capture(str(path)).chunks if c.data]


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
    assert all(a < b for a, b in pairwise(times))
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


@pytest.mark.parametrize("nports", [1, 2])
def test_record_writes_nothing_to_the_bus(tmp_path, nports):
    out = tmp_path / "bus.pcapng"
    with pty() as a, pty() as b:
        lines = [a, b][:nports]
        proc = start("record", *(line.path for line in lines), "-o", str(out))
        for line in lines:
            wait_for_open(proc, line.path)
        for _ in range(3):
            for line in lines:
                line.send_paced(traffic(4))
            time.sleep(0.1)
            assert proc.poll() is None  # still recording
            assert [line.pending() for line in lines] == [b""] * nports
        _, err = stop(proc)
        assert [line.pending() for line in lines] == [b""] * nports
    assert proc.returncode == 0, err
    assert len(b"".join(c.data for c in recorded(out))) == 3 * nports * len(traffic(4))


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
    # one hint: pyserial's "(device disconnected or multiple access on port?)" is dropped for ours
    assert last.count("?)") == 1 and "multiple access" not in last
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
    assert err.count(b"?)") == 1 and b"multiple access" not in err


@pytest.mark.parametrize("port_is", ["new", "golden"])
def test_diff_with_a_vanished_port_says_it_was_lost(tmp_path, port_is):
    """What came before the port went is compared, but that is no verdict: as check, exit 2."""
    data = traffic(3)
    golden = tmp_path / "golden.bin"
    golden.write_bytes(data)
    p = Pty()
    proc = start("diff", *((str(golden), p.path) if port_is == "new" else (p.path, str(golden))))
    wait_for_open(proc, p.path)
    p.send_paced(data)
    time.sleep(0.3)
    p.hang_up()
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 2, err
    assert out.decode().endswith("equal: 3 transactions match\n")  # the comparison of what was received
    last = err.decode().strip().splitlines()[-1]
    assert last.startswith("servoshark: error: ") and "unplugged" in last, err
    assert last.endswith("; the comparison covers what was received before it") and b"Traceback" not in err


def test_duration_stops_by_itself(tmp_path):
    out = tmp_path / "bus.pcapng"
    with pty() as p:
        t0 = time.monotonic()
        proc = start("record", p.path, "-o", str(out), "--duration", "0.5")
        _, err = proc.communicate(timeout=15)
        assert proc.returncode == 0, err
        assert time.monotonic() - t0 < 10
    assert recorded(out) == []


def test_a_recording_says_when_it_ended(tmp_path, cli):
    # A ping to a servo that is not there, then 1.5 s of nothing: at the file's last packet the
    # answer is not yet due, but the capture went on long after that.
    out = tmp_path / "bus.pcapng"
    with pty() as p:
        proc = start("record", p.path, "-o", str(out), "--duration", "2")
        wait_for_open(proc, p.path)
        p.send_paced(traffic(3) + build("command", "ping", servo_id=9))
        _, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, err
    chunks = list(open_capture(str(out)).chunks)
    assert chunks[-1].data == b"" and chunks[-1].t_ns - chunks[-2].t_ns > 1_000_000_000
    report = json.loads(cli("check", str(out), "--format", "json").stdout)
    assert [(f["rule"], f["frames"]) for f in report["findings"] if f["rule"] == "resp.missing"] == [
        ("resp.missing", [7])]
    assert not any(f["rule"] == "capture.edge" and f["frames"] == [7] for f in report["findings"])


def test_two_ports_are_two_interfaces(tmp_path, cli):
    out = tmp_path / "tap.pcapng"
    with pty() as master_line, pty() as servo_line:
        proc = start("record", master_line.path, servo_line.path, "-o", str(out))
        wait_for_open(proc, master_line.path)
        wait_for_open(proc, servo_line.path)
        for sid in range(3):
            # Each line's bytes are read (and stamped) before the other line sends, so the two
            # reader threads' stamps keep the order of the exchange on a busy machine too.
            master_line.send_paced(build("command", "ping", servo_id=sid))
            master_line.wait_read()
            time.sleep(0.02)
            servo_line.send_paced(build("response", "ping", servo_id=sid))
            servo_line.wait_read()
            time.sleep(0.02)
        time.sleep(0.2)
        stop(proc)
    chunks = recorded(out)
    # channel 0 is the one shared wire; a tap's two lines are channels 1 and 2
    assert {c.channel for c in chunks} == {1, 2}
    assert b"".join(c.data for c in chunks if c.channel == 1) == b"".join(
        build("command", "ping", servo_id=sid) for sid in range(3))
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
                                         ("captures/noisy.bin", False), ("/dev/null", False),
                                         ("/dev/zero", False), ("/dev/ttyNOSUCH0", False)])
def test_is_port(path, expect):
    os.chdir(os.path.dirname(os.path.dirname(__file__)))
    assert serial_port.is_port(path) is expect


def test_a_pty_is_a_port():
    with pty() as p:
        assert serial_port.is_port(p.path)


def test_dev_null_decodes_as_an_empty_capture(cli):
    result = cli("decode", "/dev/null", "--format", "jsonl")
    assert (result.returncode, result.stdout) == (0, b""), result.stderr
    assert b"error" not in result.stderr


def test_a_device_that_is_not_a_tty_says_why_in_words():
    with pytest.raises(serial_port.PortError) as info:
        serial_port.open_port("/dev/null", 115200, lambda m: None)
    assert str(info.value) == "/dev/null: cannot open: Could not configure port: Inappropriate ioctl for device"


def held(path: str, but: int) -> list[str]:
    """This process's descriptors open on `path`, other than `but`."""
    return [fd for fd in os.listdir("/proc/self/fd")
            if int(fd) != but and os.path.realpath(f"/proc/self/fd/{fd}") == os.path.realpath(path)]


def test_a_second_port_that_fails_closes_the_first():
    with pty() as p:
        with pytest.raises(serial_port.PortError, match="ttyNOSUCH0: cannot open"):
            serial_port.LiveCapture([p.path, "/dev/ttyNOSUCH0"], 115200)
        assert held(p.path, but=p.slave) == []


def test_live_channels_one_port_is_0_two_are_1_and_2():
    with pty() as a, pty() as b:
        live = serial_port.LiveCapture([a.path], 115200)
        a.send_paced(PING_FRAME)
        assert {c.channel for c in live.chunks(0.3) if c.data} == {0}
        live = serial_port.LiveCapture([a.path, b.path], 115200)
        a.send_paced(PING_FRAME)
        b.send_paced(PING_FRAME)
        assert {c.channel for c in live.chunks(0.3) if c.data} == {1, 2}


PING_FRAME = build("command", "ping", servo_id=1)


def test_record_summary_counts_the_frame_cut_at_the_end(tmp_path):
    out = tmp_path / "bus.pcapng"
    with pty() as p:
        proc = start("record", p.path, "-o", str(out))
        wait_for_open(proc, p.path)
        p.send_paced(PING_FRAME + build("response", "ping", servo_id=1)[:4])
        time.sleep(0.3)
        _, err = stop(proc)
    assert proc.returncode == 0, err
    # the cut frame is counted, but as the capture's edge, not an error of the bus
    assert b"10 bytes in" in err and b", 2 frames, 0 errors" in err


def test_record_counts_a_bad_checksum_and_noise_as_errors(tmp_path):
    out = tmp_path / "bus.pcapng"
    bad = bytearray(PING_FRAME)
    bad[-1] ^= 0xFF
    with pty() as p:
        proc = start("record", p.path, "-o", str(out))
        wait_for_open(proc, p.path)
        p.send_paced(PING_FRAME + bytes(bad) + PING_FRAME + b"\x00\x00" + PING_FRAME)
        time.sleep(0.3)
        _, err = stop(proc)
    assert proc.returncode == 0, err
    assert b", 4 frames, 2 errors" in err and b"1 errors" not in err


def test_a_full_disk_ends_the_recording_in_one_line(tmp_path):
    with pty() as p:
        proc = start("record", p.path, "-o", "/dev/full")
        wait_for_open(proc, p.path)
        p.send_paced(traffic(5))
        _, err = proc.communicate(timeout=FLUSH_NS / 1e9 + 10)  # the flush fails: it stops by itself
    assert proc.returncode == 1
    assert err.decode().splitlines() == ["servoshark: error: /dev/full: cannot write: No space left on device"]
    with pty() as p:  # nothing read: the failure is at the close
        result = start("record", p.path, "-o", "/dev/full", "--duration", "0.3")
        _, err = result.communicate(timeout=15)
    assert result.returncode == 1
    assert err.decode().splitlines() == ["servoshark: error: /dev/full: cannot write: No space left on device"]


def test_a_rotation_that_cannot_create_its_file_keeps_the_first(tmp_path, cli):
    out = tmp_path / "ring.pcapng"
    now = time.time()
    for s in range(-2, 60):  # the second file's name, whatever second it is made in: taken by a directory
        stamp = time.strftime("%Y%m%d%H%M%S", time.localtime(now + s))
        (tmp_path / f"ring_00002_{stamp}.pcapng").mkdir(exist_ok=True)
    with pty() as p:
        proc = start("record", p.path, "-o", str(out), "--max-size", "0.0004")
        wait_for_open(proc, p.path)
        p.send_paced(traffic(30))
        _, err = proc.communicate(timeout=10)
    assert proc.returncode == 1
    lines = err.decode().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"servoshark: error: {tmp_path}/ring_00002_")
    assert lines[0].endswith(".pcapng: cannot write: Is a directory")
    first = list(tmp_path.glob("ring_00001_*.pcapng"))
    assert len(first) == 1 and 400 <= first[0].stat().st_size < 1000
    data = b"".join(c.data for c in recorded(first[0]))
    assert data and traffic(30).startswith(data)


def test_autobaud_on_a_port_that_goes_away_is_one_line(tmp_path):
    p = Pty()
    proc = start("record", p.path, "-o", str(tmp_path / "a.pcapng"), "--baud", "auto")
    wait_for_open(proc, p.path)
    time.sleep(0.1)
    p.hang_up()
    _, err = proc.communicate(timeout=20)
    lines = err.decode().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"servoshark: error: {p.path}: ") and "unplugged" in lines[0]
    assert "internal error" not in lines[0]


def test_autobaud_scores_incrementally_as_a_whole():
    data = traffic(20)
    s = _Score(115200)
    for i in range(0, len(data), 7):  # read by read
        s.feed(data[i : i + 7])
    s.flush()
    assert (s.good, s.junk) == score(data, 115200)


def test_record_follows_an_acknowledged_baud_change(tmp_path):
    out = tmp_path / "bus.pcapng"
    change = (build("command", "write_data", servo_id=1, data_id=36, value=8)
              + build("response", "write_data", servo_id=1, data_id=36, result=1))
    with pty() as p:
        proc = start("record", p.path, "-o", str(out))
        wait_for_open(proc, p.path)
        p.send_paced(traffic(2) + change)
        time.sleep(0.3)
        _, err = stop(proc)
    assert proc.returncode == 0, err
    assert b"acknowledged a baud rate of 1000000" in err
    assert b"".join(c.data for c in recorded(out)) == traffic(2) + change


def test_a_taps_two_lines_come_out_in_time_order():
    # A reader thread held up between stamping a read and queueing it: the later read queued first.
    from analyzer.sources.serial_port import _in_time_order
    ms = 1_000_000
    arrivals = [Chunk(10 * ms, b"rsp", 2), Chunk(9 * ms, b"cmd", 1), Chunk(15 * ms, b""), Chunk(40 * ms, b""),
                Chunk(41 * ms, b"late", 1)]
    out = list(_in_time_order(iter(arrivals), 20 * ms))
    assert [(c.t_ns // ms, c.data) for c in out] == [(-5, b""), (9, b"cmd"), (10, b"rsp"), (20, b""), (41, b"late")]


def test_a_ctrl_c_before_the_reading_starts_ends_the_capture_cleanly():
    """The port is open and the command still setting up (a server starting, a file opening) when
    Ctrl-C comes: the capture ends with what it has, no KeyboardInterrupt, as at any later moment."""
    before = signal.getsignal(signal.SIGINT)
    with pty() as p:
        capture = open_capture(p.path, baud=115200)
        p.send_paced(traffic(2))
        os.kill(os.getpid(), signal.SIGINT)  # handled at once, in this (the main) thread
        chunks = list(capture.chunks)
        capture.close()
    assert capture.live is not None and capture.live.lost is None
    assert all(isinstance(c, Chunk) for c in chunks)
    assert signal.getsignal(signal.SIGINT) is before  # given back at the end


def test_the_view_of_a_live_port_leaves_signals_to_the_program():
    before = signal.getsignal(signal.SIGTERM)
    with pty() as p:
        capture = open_capture(p.path, baud=115200)
        assert signal.getsignal(signal.SIGTERM) is not before
        capture.live.release_signals()
        assert signal.getsignal(signal.SIGTERM) is before
        capture.close()
    assert signal.getsignal(signal.SIGTERM) is before
