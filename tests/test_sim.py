"""The virtual bus: the wire in simulated time, faults, and `servoshark sim`/`demo`/`ports` as real processes.

The process tests drive the master pty from a separate child process with
plain pyserial, as any serial program would, and read the sniffer pty with
pyserial in this process.
"""
import json
import os
import random
import re
import selectors
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from itertools import pairwise
from pathlib import Path

import pytest
import serial

from analyzer.framing import Splitter
from analyzer.model import Frame
from analyzer.sim.bus import STALL_NS, Bus
from analyzer.sim.faults import Faults, FaultSpec, parse_faults
from analyzer.sim.line import Line
from analyzer.sim.servo import SimServo
from analyzer.sources import open_capture
from dissectors import build, dissect

from conftest import ROOT

CHAR_115200 = 86_806  # ns
MS = 1_000_000


def cmd(name, **fields) -> bytes:
    return build("command", name, **fields)


def rlen(name, **fields) -> int:
    """The length of a response frame, for a driver to know when it has it all."""
    return len(build("response", name, **fields))


def frames(data: bytes) -> list:
    sp = Splitter()
    return [dissect(f) if isinstance(f, Frame) else f for f in sp.feed(data) + sp.flush()]


# -- the wire in simulated time ------------------------------------------------
def run_line(line: Line, until_ns: int, step_ns: int = 10_000):
    """Tick the line every step; (time, bytes) released to the master and to the sniffer."""
    to_master, to_sniffer = [], []
    t = 0
    while t <= until_ns:
        m, s = (b"".join(data for _, data in runs) for runs in line.tick(t))
        if m:
            to_master.append((t, m))
        if s:
            to_sniffer.append((t, s))
        t += step_ns
    return to_master, to_sniffer


def joined(chunks) -> bytes:
    return b"".join(data for _, data in chunks)


def test_line_paces_the_bytes_and_answers_after_the_turnaround():
    line = Line([SimServo(1)], rng=random.Random(1))
    ping = cmd("ping", servo_id=1)
    line.from_master(ping, 0)
    to_master, to_sniffer = run_line(line, 5 * MS)
    pong = build("response", "ping", servo_id=1)
    assert joined(to_master) == pong
    assert joined(to_sniffer) == ping + pong
    # Never faster than the line: by time t, at most t / char bytes.
    total = 0
    for t, data in to_sniffer:
        total += len(data)
        assert total <= t // CHAR_115200
    cmd_end = len(ping) * CHAR_115200
    first = to_master[0][0]
    assert cmd_end + 300_000 + CHAR_115200 <= first <= cmd_end + 1_000_000 + CHAR_115200 + 10_000
    assert to_master[-1][0] >= first + (len(pong) - 1) * CHAR_115200


def test_line_answers_a_sync_data_monitor_in_record_order():
    line = Line([SimServo(i) for i in (0, 1, 2)], rng=random.Random(2))
    line.from_master(cmd("sync", cmd=0x16, length=1, count=3, records=[{"servo_id": i} for i in (2, 0, 1)]), 0)
    to_master, _ = run_line(line, 10 * MS)
    answers = frames(joined(to_master))
    assert [(a.name, a.servo) for a in answers] == [("data_monitor", 2), ("data_monitor", 0), ("data_monitor", 1)]
    assert all(a.frame.checksum_ok for a in answers)


def test_line_answers_in_command_order_however_close_the_commands():
    # A move and a query to one servo written back to back: the query is shorter, and a
    # random turnaround must never let its answer overtake the move's.
    for seed in range(40):
        line = Line([SimServo(1, response_switch=1)], rng=random.Random(seed))
        move = cmd("single_turn_basic", servo_id=1, position=100, time=0, power=0)
        line.from_master(move + cmd("read_position", servo_id=1), 0)
        to_master, _ = run_line(line, 10 * MS)
        assert [a.name for a in frames(joined(to_master))] == ["single_turn_basic", "read_position"], seed


def test_line_ignores_bad_frames_and_broadcasts_but_forwards_them():
    line = Line([SimServo(0, response_switch=1)], rng=random.Random(3))
    bad = bytearray(cmd("ping", servo_id=0))
    bad[-1] ^= 0xFF
    broadcast = cmd("single_turn_basic", servo_id=0xFF, position=10, time=0, power=0)
    line.from_master(bytes(bad) + b"\x00\x13\x0d" + broadcast, 0)
    to_master, to_sniffer = run_line(line, 6 * MS)
    assert to_master == []
    assert joined(to_sniffer) == bytes(bad) + b"\x00\x13\x0d" + broadcast
    assert line.commands == 1


def test_line_gives_up_on_a_partial_frame_after_a_pause():
    # A sync header claiming 255 bytes: without a receive timeout the ping after it would wait for them.
    line = Line([SimServo(0)], rng=random.Random(4))
    line.from_master(b"\x12\x4c\x19\xff\xff\x00", 0)
    run_line(line, 5 * MS)
    line.from_master(cmd("ping", servo_id=0), 5 * MS + 10_000)
    got = b""
    for t in range(5 * MS, 10 * MS, 10_000):
        got += b"".join(data for _, data in line.tick(t)[0])
    assert got == build("response", "ping", servo_id=0)


def test_line_delays_drops_and_corrupts_on_request():
    spec = parse_faults("delay=20ms")
    line = Line([SimServo(0)], rng=random.Random(5), faults=Faults(spec))
    line.from_master(cmd("ping", servo_id=0), 0)
    to_master, _ = run_line(line, 25 * MS, step_ns=50_000)
    assert to_master[0][0] >= 20 * MS + 300_000
    line = Line([SimServo(0)], faults=Faults(parse_faults("drop=1")))
    line.from_master(cmd("ping", servo_id=0), 0)
    assert run_line(line, 5 * MS)[0] == []
    line = Line([SimServo(0)], faults=Faults(parse_faults("corrupt=1.0")))
    line.from_master(cmd("ping", servo_id=0), 0)
    got = joined(run_line(line, 5 * MS)[0])
    assert len(got) == 6 and got != build("response", "ping", servo_id=0)
    assert sum(got[:-1]) & 0xFF != got[-1]


def test_fault_specs():
    assert parse_faults("drop=0.05,corrupt=0.01,delay=20ms") == FaultSpec(0.05, 0.01, 20 * MS)
    assert parse_faults("delay=500us").delay_ns == 500_000
    assert parse_faults("delay=0.02s").delay_ns == 20 * MS
    assert parse_faults("delay=3").delay_ns == 3 * MS
    for bad, reason in [("drop=2", "between 0 and 1"), ("drop=x", "not a probability"), ("loss=0.1", "unknown fault"),
                        ("delay=fast", "not a time"), ("drop", "NAME=VALUE"), ("drop=0.1,drop=0.2", "twice"),
                        ("", "no fault")]:
        with pytest.raises(ValueError, match=reason):
            parse_faults(bad)
    a, b = Faults(FaultSpec(drop=0.5), random.Random(7)), Faults(FaultSpec(drop=0.5), random.Random(7))
    frame = build("response", "ping", servo_id=0)
    assert [a.apply(frame) for _ in range(50)] == [b.apply(frame) for _ in range(50)]
    assert 10 < a.dropped < 40


class SteppingClock:
    """A bus clock that moves a step at each look, and jumps when told: a host late to order."""

    def __init__(self, step_ns: int = 2_000):
        self.t, self.step = 0, step_ns

    def __call__(self) -> int:
        self.t += self.step
        return self.t


def test_a_late_host_stalls_the_wire_and_the_wire_log_has_the_pause(tmp_path):
    clock, late_ns = SteppingClock(), 3 * MS
    released: list[tuple[int, bytes]] = []  # (the clock at the write, bytes) per write to the sniffer

    class Watched(Bus):
        def _write(self, fd, data, name):
            if name != "master":
                before = sum(len(d) for _, d in released)
                released.append((clock.t, data))
                if before < 3 <= before + len(data):
                    clock.t += late_ns  # the host is away in the middle of the command
            super()._write(fd, data, name)

    ping = cmd("ping", servo_id=1)
    with open(tmp_path / "wire.pcapng", "wb") as log:
        with Watched([SimServo(1)], seed=1, clock=clock, wire_log=log) as bus:
            bus.start()
            with serial.Serial(bus.master.path, 115200, timeout=2) as port:
                port.write(ping)
                pong = port.read(6)
            end = time.monotonic() + 2
            while sum(len(d) for _, d in released) < 12 and time.monotonic() < end:
                time.sleep(0.005)
    assert pong == build("response", "ping", servo_id=1) and bus.error is None
    assert b"".join(d for _, d in released) == ping + pong
    chunks = list(open_capture(str(tmp_path / "wire.pcapng")).chunks)
    assert b"".join(c.data for c in chunks) == ping + pong
    # Each byte's time in the log is its packet's (its run's last byte), in the bus clock.
    logged = [c.t_ns - bus._wall_ns for c in chunks for _ in c.data]
    at_write = [t for t, data in released for _ in data]
    for i, (log_t, write_t) in enumerate(zip(logged, at_write, strict=True)):
        assert log_t <= write_t <= log_t + STALL_NS, i
    assert logged[3] - logged[2] >= late_ns  # the pause is in the log, in the middle of the command
    assert 0 < bus.stalls and late_ns - CHAR_115200 <= bus.offset_ns == bus.stalled_ns


# -- real processes, real pseudo-terminals ----------------------------------------
DRIVER = r"""
import json, sys, time, serial
port, baud, steps = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
LIMIT_S = 5
out = []
with serial.Serial(port, baud, timeout=0) as s:
    for hexcmd, expect, pause_ms in steps:
        time.sleep(pause_ms / 1000)
        t0, t0_ns = time.monotonic(), time.monotonic_ns()
        s.write(bytes.fromhex(hexcmd))
        got, done_at = b"", None
        # An answer is waited for until it is whole (a busy machine may hold the bus up);
        # a step that expects none listens 100 ms.
        while time.monotonic() - t0 < (LIMIT_S if expect else 0.1):
            n = s.in_waiting
            if n:
                got += s.read(n)
                done_at = time.monotonic()
                if expect and len(got) >= expect:
                    break
            else:
                time.sleep(0.0002)
        out.append([got.hex(), None if done_at is None else (done_at - t0) * 1000, t0_ns])
print(json.dumps(out))
"""


def drive(port: str, steps, baud: int = 115200, times: list | None = None) -> list[tuple[bytes, float | None]]:
    """Run `steps` (command, expected answer length or 0 to just listen 100 ms, pause ms) from a child process;
    an expected answer is waited for until it is whole, up to 5 s.

    Returns (answer, ms from the write to its last byte) per step; `times` gets each write's monotonic ns.
    """
    plan = json.dumps([[c.hex(), n, pause] for c, n, pause in steps])
    result = subprocess.run([sys.executable, "-c", DRIVER, port, str(baud), plan], capture_output=True, timeout=20)
    assert result.returncode == 0, result.stderr.decode()
    out = json.loads(result.stdout)
    if times is not None:
        times.extend(t for _, _, t in out)
    return [(bytes.fromhex(h), ms) for h, ms, _ in out]


class Sniffer:
    """The sniffer pty read with pyserial in a thread: (clock ns once the read returned, bytes) per read."""

    def __init__(self, path: str, baud: int = 115200, clock=time.monotonic_ns):
        self.port = serial.Serial(path, baud, timeout=0.01)
        self.clock = clock
        self.reads: list[tuple[int, bytes]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            try:
                data = self.port.read(max(1, self.port.in_waiting))
            except (serial.SerialException, OSError, TypeError):
                return  # the bus went away (its process ended)
            if data:
                self.reads.append((self.clock(), data))

    @property
    def data(self) -> bytes:
        return b"".join(d for _, d in list(self.reads))

    def wait_for(self, n: int, timeout: float = 2.0) -> bytes:
        end = time.monotonic() + timeout
        while len(self.data) < n and time.monotonic() < end:
            time.sleep(0.005)
        return self.data

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self.port.close()


@contextmanager
def sniffing(path: str, baud: int = 115200, clock=time.monotonic_ns):
    s = Sniffer(path, baud, clock)
    try:
        yield s
    finally:
        s.close()


class SimProcess:
    def __init__(self, proc: subprocess.Popen, info: dict, links: dict):
        self.proc, self.info, self.links = proc, info, links

    @property
    def master(self) -> str:
        return self.links["master"]

    @property
    def sniffer(self) -> str:
        return self.links["sniffer"]


def read_banner(proc: subprocess.Popen, last: str = "servos", timeout: float = 10.0) -> dict:
    """The `name: value` lines the command prints, up to the one starting with `last`."""
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    buf, info = b"", {}
    end = time.monotonic() + timeout
    try:
        while time.monotonic() < end:
            if not sel.select(timeout=max(0.0, end - time.monotonic())):
                continue
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                break
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                key, _, value = line.decode().partition(": ")
                info[key] = value
                if key == last:
                    return info
    finally:
        sel.close()
    raise AssertionError(f"no {last!r} line from the command; got {info}, stderr: {proc.stderr.read1().decode()}")


@contextmanager
def servoshark_sim(tmp: Path, *args: str, command: str = "sim", duration: float = 30):
    master, sniffer = tmp / "master", tmp / "sniffer"
    argv = [sys.executable, "-m", "analyzer", command, "--link-master", str(master), "--link-sniffer", str(sniffer),
            "--duration", str(duration), *args]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        info = read_banner(proc)
        yield SimProcess(proc, info, {"master": str(master), "sniffer": str(sniffer)})
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        proc.stdout.close()
        proc.stderr.close()


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    with servoshark_sim(tmp_path_factory.mktemp("sim"), "--servos", "0-5", "--seed", "1") as s:
        yield s


def answer(data: bytes):
    got = frames(data)
    assert len(got) == 1 and isinstance(got[0].frame, Frame) and got[0].frame.checksum_ok, data.hex()
    return got[0]


def test_a_separate_pyserial_program_gets_its_answers_and_the_sniffer_sees_both_directions(sim):
    assert os.path.realpath(sim.master) == sim.info["master"]
    assert os.path.realpath(sim.sniffer) == sim.info["sniffer"]
    # Bytes a cooked terminal would change: 0d 03 0a (position 781, time 266), 11 13 (value 0x1311).
    move = cmd("single_turn_time", servo_id=2, position=0x030D, time=0x010A, accel=3, decel=0x0D, power=0)
    assert b"\x0d\x03\x0a\x01" in move
    position, monitor = rlen("read_position", servo_id=0, position=0), 21
    steps = [
        (cmd("ping", servo_id=1), 6, 0),
        (cmd("read_position", servo_id=2), position, 0),
        (move, 0, 0),  # optional response: none while data_id 33 is 0
        (cmd("data_monitor", servo_id=2), monitor, 0),
        (cmd("write_data", servo_id=2, data_id=50, value=0x1311), 0, 0),
        (cmd("read_data", servo_id=2, data_id=50), rlen("read_data", servo_id=2, data_id=50, value=0), 0),
        (cmd("read_position", servo_id=2), position, 200),
        (cmd("data_monitor", servo_id=2), monitor, 0),
    ]
    with sniffing(sim.sniffer) as sniffer:
        answers = drive(sim.master, steps)
        expected = b"".join(c + a for (c, _, _), (a, _) in zip(steps, answers, strict=True))
        seen = sniffer.wait_for(len(expected))
    pong, before, none, moving, none2, soft_start, after, still = answers
    assert answer(pong[0]).name == "ping" and answer(pong[0]).servo == 1
    assert answer(before[0]).fields == {"servo_id": 2, "position": 0}
    assert none[0] == b"" and none2[0] == b""
    m = answer(moving[0]).fields
    assert m["status"] & 1 and 0 < m["position"] < 781 and 7000 < m["voltage"] < 8500
    assert answer(soft_start[0]).fields == {"servo_id": 2, "data_id": 50, "value": 0x1311}
    assert answer(after[0]).fields == {"servo_id": 2, "position": 781}
    s = answer(still[0]).fields
    assert s["status"] == 0 and s["position"] == 781 and s["turns"] == 0
    # Every answer within 100 ms, and not faster than the line: command + response bytes at 10 bits each.
    for (c, n, _), (a, ms) in zip(steps, answers, strict=True):
        if n:
            assert ms is not None and (len(c) + len(a)) * CHAR_115200 / 1e6 <= ms < 100
    assert seen == expected


def test_optional_responses_only_after_data_id_33_is_1(sim):
    move = cmd("single_turn_basic", servo_id=3, position=-450, time=50, power=0)
    answers = drive(sim.master, [
        (move, 0, 0),
        (cmd("write_data", servo_id=3, data_id=33, value=1), rlen("write_data", servo_id=3, data_id=33, result=1), 0),
        (move, rlen("single_turn_basic", servo_id=3, result=1), 0),
        (cmd("stop", servo_id=3, mode=0x11, power=0), rlen("stop", servo_id=3, result=1), 0),
        (cmd("write_data", servo_id=3, data_id=33, value=0), 0, 0),
        (move, 0, 0),
    ])
    got = [a for a, _ in answers]
    assert got[0] == b"" and got[4] == b"" and got[5] == b""
    assert answer(got[1]).fields == {"servo_id": 3, "data_id": 33, "result": 1}
    assert answer(got[2]).fields == {"servo_id": 3, "result": 1}
    assert answer(got[3]).name == "stop"


def test_sync_data_monitor_gets_one_answer_per_servo_in_record_order(sim):
    order = [5, 0, 4, 1]
    sync = cmd("sync", cmd=0x16, length=1, count=len(order), records=[{"servo_id": i} for i in order])
    (got, ms), = drive(sim.master, [(sync, 21 * len(order), 0)])
    answers = frames(got)
    assert [(a.name, a.servo) for a in answers] == [("data_monitor", i) for i in order]
    assert all(a.frame.checksum_ok for a in answers)


def test_broadcast_moves_all_and_gets_no_answer(tmp_path):
    with servoshark_sim(tmp_path, "--servos", "7,8") as s:
        answers = drive(s.master, [
            (cmd("write_data", servo_id=0xFF, data_id=33, value=1), 0, 0),
            (cmd("single_turn_basic", servo_id=0xFF, position=123, time=20, power=0), 0, 0),
            (cmd("read_position", servo_id=7), rlen("read_position", servo_id=7, position=0), 0),
            (cmd("read_position", servo_id=8), rlen("read_position", servo_id=8, position=0), 0),
            (cmd("ping", servo_id=0xFF), 0, 0),
        ])
    assert answers[0][0] == answers[1][0] == answers[4][0] == b""
    assert [answer(a).fields["position"] for a, _ in answers[2:4]] == [123, 123]


def test_faults_drop_everything_with_drop_1(tmp_path):
    with servoshark_sim(tmp_path, "--servos", "0", "--fault", "drop=1.0") as s:
        assert s.info["servos"] == "0 at 115200 baud, faults: drop=1"
        ping = cmd("ping", servo_id=0)
        with sniffing(s.sniffer) as sniffer:
            answers = drive(s.master, [(ping, 0, 0), (cmd("data_monitor", servo_id=0), 0, 0)])
            time.sleep(0.02)
            seen = sniffer.data
    assert [a for a, _ in answers] == [b"", b""]
    assert seen == ping + cmd("data_monitor", servo_id=0)


def test_corrupted_and_delayed_answers(tmp_path):
    with servoshark_sim(tmp_path, "--servos", "0", "--fault", "corrupt=1,delay=20ms", "--seed", "3") as s:
        (got, ms), = drive(s.master, [(cmd("ping", servo_id=0), 6, 0)])
    assert len(got) == 6 and sum(got[:-1]) & 0xFF != got[-1]
    assert ms >= 20


def test_bytes_are_paced_at_a_slow_line(tmp_path):
    baud = 9600
    char_ms = 10_000 / baud  # 1.04 ms
    with servoshark_sim(tmp_path, "--servos", "1", "--baud", str(baud)) as s, sniffing(s.sniffer, baud) as sniffer:
        ping, monitor = cmd("ping", servo_id=1), cmd("data_monitor", servo_id=1)
        writes: list[int] = []
        answers = drive(s.master, [(ping, 6, 0), (monitor, 21, 0)], baud=baud, times=writes)
        seen = sniffer.wait_for(6 + 6 + 6 + 21)
        reads = list(sniffer.reads)
    assert seen == ping + answers[0][0] + monitor + answers[1][0]
    assert answers[0][1] >= 12 * char_ms and answers[1][1] >= 27 * char_ms
    # The sniffer never gets an exchange's bytes sooner than the line can carry them after the write.
    starts = [0, 12]  # offset of each exchange in the sniffer stream
    count = 0
    for t, data in reads:
        count += len(data)
        k = 1 if count > starts[1] else 0
        assert count - starts[k] <= (t - writes[k]) / (char_ms * MS) + 1


def test_sigterm_exits_0_and_removes_the_links_a_stale_one_replaced(tmp_path):
    stale = tmp_path / "master"
    stale.symlink_to(tmp_path / "gone")
    with servoshark_sim(tmp_path, "--servos", "0") as s:
        assert os.path.realpath(s.master) == s.info["master"]
        s.proc.send_signal(signal.SIGTERM)
        assert s.proc.wait(timeout=5) == 0
        err = s.proc.stderr.read().decode()
    assert "servoshark: bus:" in err and "Traceback" not in err
    assert not os.path.lexists(tmp_path / "master") and not os.path.lexists(tmp_path / "sniffer")


def test_scripted_polling_master(tmp_path):
    with servoshark_sim(tmp_path, "--servos", "0,1,2", "--master", "polling", "--interval", "5") as s:
        with sniffing(s.sniffer) as sniffer:
            time.sleep(0.4)
            seen = sniffer.data
    # The reader opened the pty at some point of the stream and stopped at another: the first and
    # last frames may be cut.
    decoded = [d for d in frames(seen) if hasattr(d, "name")][1:-1]
    assert decoded and all(d.frame.checksum_ok for d in decoded)
    commands = [d for d in decoded if d.frame.kind == "command"]
    responses = [d for d in decoded if d.frame.kind == "response"]
    assert len(commands) >= 20 and abs(len(commands) - len(responses)) <= 1
    assert {d.name for d in commands} == {"data_monitor", "read_position"}
    ids = [d.servo for d in commands]
    assert all(b == (a + 1) % 3 for a, b in pairwise(ids))
    for c, r in pairwise(decoded):
        if c.frame.kind == "command":
            assert r.frame.kind == "response" and (c.name, c.servo) == (r.name, r.servo)


def test_two_sniffers_carry_the_same_bytes_and_the_wire_log_has_them_at_the_bus_times(tmp_path):
    log = tmp_path / "wire.pcapng"
    ping = cmd("ping", servo_id=1)
    with servoshark_sim(tmp_path, "--servos", "1", "--sniffers", "2", "--wire-log", str(log)) as s:
        with sniffing(s.sniffer) as one, sniffing(s.info["sniffer 2"]) as two:
            (pong, _), = drive(s.master, [(ping, 6, 0)])
            seen = one.wait_for(12), two.wait_for(12)
        s.proc.send_signal(signal.SIGTERM)
        assert s.proc.wait(timeout=5) == 0
        err = s.proc.stderr.read().decode()
    assert seen == (ping + pong, ping + pong) and len(pong) == 6
    times, data = byte_times(log)
    assert data == ping + pong
    # A packet per run written to the ptys at once, stamped when its last byte is sent: the
    # bytes are paced at the line rate, and the answer's first byte follows the command's last
    # after the servo's turnaround, 0.3-1 ms of the line's time, and whatever the wire stalled.
    assert all(b - a >= CHAR_115200 for a, b in pairwise(times))
    turnaround = times[len(ping)] - CHAR_115200 - times[len(ping) - 1]
    assert 300_000 <= turnaround <= 1_000_000 + stalled_ns(err)


def test_no_byte_reaches_the_sniffer_before_its_time_in_the_wire_log(tmp_path):
    log = tmp_path / "wire.pcapng"
    monitor = cmd("data_monitor", servo_id=1)
    steps = [(cmd("ping", servo_id=0), 6, 1), (monitor, 21, 0), (cmd("read_position", servo_id=1),
             rlen("read_position", servo_id=1, position=0), 0)] * 10
    with servoshark_sim(tmp_path, "--servos", "0,1", "--wire-log", str(log)) as s:
        with sniffing(s.sniffer, clock=time.time_ns) as sniffer:
            answers = drive(s.master, steps)
            expected = b"".join(c + a for (c, _, _), (a, _) in zip(steps, answers, strict=True))
            sniffer.wait_for(len(expected))
            reads = list(sniffer.reads)
        s.proc.send_signal(signal.SIGTERM)
        assert s.proc.wait(timeout=5) == 0
    chunks = list(open_capture(str(log)).chunks)
    assert b"".join(c.data for c in chunks) == b"".join(d for _, d in reads) == expected
    logged = [c.t_ns for c in chunks for _ in c.data]
    read = [t for t, data in reads for _ in data]
    late = [i for i, (log_t, read_t) in enumerate(zip(logged, read, strict=True)) if read_t < log_t]
    assert not late, [(expected[i], read[i] - logged[i]) for i in late]


def byte_times(wire_log: Path) -> tuple[list[int], bytes]:
    """Each byte's time in a wire log (its packet's, less a character per byte after it), and the bytes."""
    times, data = [], b""
    for c in open_capture(str(wire_log)).chunks:
        times += [c.t_ns - (len(c.data) - 1 - i) * CHAR_115200 for i in range(len(c.data))]
        data += c.data
    return times, data


def stalled_ns(err: str) -> int:
    """The stalls of the wire in the sim's summary, rounded up to its 0.1 ms."""
    found = re.search(r"the wire stalled (?:once|\d+ times), ([\d.]+) ms in all", err)
    return 0 if found is None else round(float(found.group(1)) * MS) + 50_000


def test_a_wire_log_on_a_full_disk_is_an_error_line(cli):
    result = cli("sim", "--wire-log", "/dev/full", "--master", "polling", "--duration", "1")
    err = result.stderr.decode()
    assert result.returncode == 2 and "Traceback" not in err, err
    assert err.splitlines()[-1] == "servoshark: error: /dev/full: cannot write: No space left on device"


def test_demo_runs_the_bus_the_scripted_master_and_stops_by_itself(tmp_path):
    with servoshark_sim(tmp_path, "--view", "none", "--seed", "2", command="demo", duration=1.5) as s:
        with sniffing(s.sniffer) as sniffer:
            assert s.proc.wait(timeout=10) == 0
            seen = sniffer.data
    decoded = [d for d in frames(seen) if hasattr(d, "name")]
    names = {d.name for d in decoded if d.frame.kind == "command"}
    assert {"write_data", "single_turn_basic", "data_monitor", "read_position"} <= names
    assert any(d.frame.kind == "response" for d in decoded)
    assert sum(1 for d in decoded if d.frame.checksum_ok) >= len(decoded) - 2  # the first and last may be cut


@pytest.mark.parametrize("args,expect", [
    (["sim", "--fault", "drop=2"], "--fault: drop: a probability is between 0 and 1"),
    (["sim", "--fault", "jitter=1ms"], "unknown fault 'jitter'"),
    (["sim", "--servos", "0,300"], "servo ids are 0..254"),
    (["sim", "--servos", "1,1"], "given twice"),
    (["sim", "--master", "dance"], "invalid choice"),
    (["sim", "--duration", "-1"], "must be more than 0"),
    (["demo", "--view", "3d"], "invalid choice"),
    (["demo", "--view", "none", "--duration", "1", "--", "-Y", "x"], "--view none shows nothing to take the view"),
    (["demo", "--view", "decode", "--duration", "1", "--", "--bogus"], "unrecognized arguments: --bogus"),
    (["demo", "--view", "decode", "--duration", "1", "--", "-Y", "servo =="], "bad filter at column 9"),
])
def test_bad_options_are_one_line_and_exit_2(cli, args, expect):
    result = cli(*args)
    err = result.stderr.decode().strip()
    assert result.returncode == 2 and len(err.splitlines()) == 1 and err.startswith("servoshark: error: "), err
    assert expect in err


def test_a_regular_file_is_never_replaced_by_a_link(cli, tmp_path):
    path = tmp_path / "precious.txt"
    path.write_text("keep me")
    result = cli("sim", "--link-sniffer", str(path), "--duration", "0.1")
    err = result.stderr.decode().strip()
    assert result.returncode == 2 and err == f"servoshark: error: {path}: is a file, not a symlink; not replacing it"
    assert path.read_text() == "keep me" and result.stdout == b""


def test_ports_lists_devices_or_says_there_are_none(cli):
    result = cli("ports")
    assert result.returncode == 0 and result.stderr == b""
    out = result.stdout.decode()
    assert out.strip()
    from serial.tools import list_ports
    devices = [p.device for p in list_ports.comports()]
    if devices:
        assert [line.split()[0] for line in out.splitlines()] == sorted(devices)
    else:
        assert "no serial ports found" in out


def test_a_link_in_use_is_not_taken(cli, tmp_path):
    busy = tmp_path / "master"
    busy.symlink_to("/dev/null")  # leads somewhere: another bus may be using it
    result = cli("sim", "--link-master", str(busy), "--duration", "1")
    err = result.stderr.decode().strip().splitlines()
    assert result.returncode == 2 and len(err) == 1 and "in use" in err[0]
    assert os.readlink(busy) == "/dev/null"


def test_a_signal_while_the_sim_waits_ends_it_every_time(tmp_path):
    # SIGTERM lands wherever the main thread is; a handler that sets the Event the main thread
    # waits on hung the sim for good when it landed inside that wait (about one signal in 50).
    for _ in range(10):
        proc = subprocess.Popen([sys.executable, "-m", "analyzer", "sim", "--duration", "60"], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            read_banner(proc)
            time.sleep(random.uniform(0, 0.25))
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.communicate()
        assert proc.returncode == 0


def test_the_wire_log_is_on_disk_within_a_second_of_the_bytes(tmp_path):
    log = tmp_path / "wire.pcapng"
    with servoshark_sim(tmp_path, "--wire-log", str(log), "--master", "polling", duration=60) as sim:
        time.sleep(2.5)
        # the sim still runs: what the file holds now is what a kill would leave
        assert sim.proc.poll() is None
        packets = list(open_capture(str(log)).chunks)
        assert len(packets) > 10
