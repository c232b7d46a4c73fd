"""Faults, through the commands a user types: a port that vanishes, a disk that fills, SIGKILL and
Ctrl-C, and a capture that grows while it is read. What was received is kept in each case, in a
file that its readers (servoshark's, tshark, the mcap library) take whole.

No assertion is on time: each wait is for a condition, with a deadline far beyond it."""
import fcntl
import io
import json
import os
import random
import resource
import shutil
import signal
import struct
import subprocess
import sys
import termios
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from analyzer.sources import open_capture
from analyzer.sources.pcapng import PcapngWriter
from analyzer.synth import polling

from conftest import ROOT
from livebus import Pty, pty, start, stop, traffic, wait_for_open

WAIT_S = 30  # the longest a condition is waited for: a shared, noisy machine
TSHARK = shutil.which("tshark")


def until(test, what: str, timeout: float = WAIT_S):
    """Wait for `test()` to be true (returning it); fail with `what` if it never is."""
    end = time.monotonic() + timeout
    while True:
        got = test()
        if got:
            return got
        assert time.monotonic() < end, f"never: {what}"
        time.sleep(0.05)


def unread(p: Pty) -> int:
    """Bytes sent on the pty that are waiting to be read."""
    return struct.unpack("i", fcntl.ioctl(p.slave, termios.FIONREAD, b"\0\0\0\0"))[0]


def stopped(pid: int) -> bool:
    """Every thread of the process is stopped (SIGSTOP has taken hold)."""
    try:
        states = [Path(f"/proc/{pid}/task/{t}/stat").read_text().rsplit(")", 1)[1].split()[0]
                  for t in os.listdir(f"/proc/{pid}/task")]
    except FileNotFoundError:
        return False
    return all(s in "tT" for s in states)


def send_all_read(proc: subprocess.Popen, p: Pty, data: bytes) -> None:
    """Send `data` and wait until the program has read every byte of it.

    A byte written to a pty reaches the reading side a moment later (the kernel queues it), so
    "nothing left to read" alone could be seen before the last bytes arrive. With the program
    stopped, the test sees them all arrive; let go, it sees them all taken."""
    assert len(data) < 4096  # what the pty holds for a reader
    os.kill(proc.pid, signal.SIGSTOP)
    try:
        until(lambda: stopped(proc.pid), "the program stopped")
        os.write(p.master, data)
        until(lambda: unread(p) == len(data), "the bytes sent reached the pty's reading side")
    finally:
        os.kill(proc.pid, signal.SIGCONT)
    until(lambda: unread(p) == 0, "the program read what was sent")


def pcapng_bytes(path) -> tuple[bytes, list[str]]:
    """The packets' bytes in order, by servoshark's reader, and what it warned of."""
    warnings: list[str] = []
    with open_capture(str(path), warn=warnings.append) as capture:
        data = b"".join(c.data for c in capture.chunks)
    return data, warnings


def tshark_reads(path) -> int:
    """The packets tshark counts; it must read the file to its end without complaint."""
    result = subprocess.run([TSHARK, "-r", str(path), "-T", "fields", "-e", "frame.number"], capture_output=True,
                            timeout=60, check=False)
    err = result.stderr.decode()
    assert result.returncode == 0 and "cut short" not in err and "appears" not in err, err
    return len(result.stdout.split())


def mcap_stream(path) -> tuple[dict[str, list[dict]], Exception | None]:
    """Every message by topic in file order, by the mcap library's streaming reader, which reads a file
    with no summary (a killed writer's) up to where it ends; and how it ended, if not at a footer."""
    topics: dict[str, list[dict]] = {}
    ended = None
    with open(path, "rb") as f:
        try:
            for _, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                topics.setdefault(channel.topic, []).append(json.loads(message.data))
        except (McapError, EOFError, struct.error) as e:
            ended = e
    return topics, ended


def mcap_raw(topics: dict[str, list[dict]]) -> bytes:
    import base64
    return b"".join(base64.b64decode(m["data"]) for m in topics.get("/bus/raw", []))


def mcap_whole(path) -> dict[str, list[dict]]:
    """A finished MCAP, by the mcap library's indexed reader: summary, statistics, every message."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        topics: dict[str, list[dict]] = {}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            topics.setdefault(channel.topic, []).append(json.loads(message.data))
    assert sum(map(len, topics.values())) == summary.statistics.message_count
    return topics


def error_lines(err: bytes) -> list[str]:
    text = err.decode()
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    return [line for line in text.splitlines() if line.startswith("servoshark: error:")]


def need_tshark():
    if TSHARK is None:
        pytest.skip("tshark is not installed (.ci/run installs it)")


# -- 1. the port vanishes --------------------------------------------------------------------
def test_live_check_of_a_port_that_vanishes_reports_what_came(tmp_path):
    p = Pty()
    proc = start("check", p.path, "--format", "json")
    try:
        wait_for_open(proc, p.path)
        send_all_read(proc, p, traffic(10))
        p.hang_up()
        out, err = proc.communicate(timeout=WAIT_S)
    finally:
        stop(proc, signal.SIGKILL)
    assert proc.returncode == 2, err  # the report is of what came: no verdict on the bus
    errors = error_lines(err)
    assert len(errors) == 1 and "unplugged" in errors[0] and "the report covers what was received" in errors[0]
    assert json.loads(out)["frames"] == 20


def test_live_decode_of_a_port_by_a_link_that_goes_then_the_port(tmp_path):
    """An adapter unplugged: its /dev/serial/by-id link goes, then its reads fail and its node
    goes. The link going is not the end (the port stays open); the failed read is, and every
    frame before it is shown."""
    p = Pty()
    link = tmp_path / "usb-FTDI_adapter-if00-port0"
    link.symlink_to(p.path)
    proc = start("decode", str(link), "--format", "jsonl")
    try:
        wait_for_open(proc, p.path)
        send_all_read(proc, p, traffic(3))
        link.unlink()
        send_all_read(proc, p, traffic(3, seed=8))
        p.hang_up()
        out, err = proc.communicate(timeout=WAIT_S)
    finally:
        stop(proc, signal.SIGKILL)
    assert not os.path.exists(p.path)  # the pty's node went with its other end
    assert proc.returncode == 1, err
    errors = error_lines(err)
    assert len(errors) == 1 and errors[0].startswith(f"servoshark: error: {link}: ") and "unplugged" in errors[0]
    # Findings may follow a frame: the two bursts are 10 to 50 ms apart, a pause between commands.
    records = [r for r in map(json.loads, out.splitlines()) if r["type"] != "finding"]
    assert [r["n"] for r in records] == list(range(1, 13)) and all(r["type"] == "frame" for r in records)
    assert bytes.fromhex("".join(r["raw"] for r in records)) == traffic(3) + traffic(3, seed=8)


# -- 2. the disk fills ------------------------------------------------------------------------
def flood(p: Pty, proc: subprocess.Popen, data: bytes) -> int:
    """Send `data` as fast as the pty takes it, until it is all sent or the program has ended."""
    os.set_blocking(p.master, False)
    sent = 0
    while sent < len(data) and proc.poll() is None:
        try:
            sent += os.write(p.master, data[sent:sent + 4096])
        except BlockingIOError:
            time.sleep(0.005)
    os.set_blocking(p.master, True)
    return sent


@contextmanager
def small_disk(path, size: str = "64k"):
    """A tmpfs of `size` mounted at `path`, for the test; skipped where mounting is not allowed."""
    path.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root and mount(8)")
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True,
                            check=False)
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True, check=False)


def assert_a_valid_cut_recording(path, sent: bytes) -> bytes:
    data, warnings = pcapng_bytes(path)
    assert warnings == [], warnings  # no block cut in the middle
    assert data and sent.startswith(data)
    if TSHARK:
        assert tshark_reads(path) > 0
    return data


def test_a_full_disk_ends_the_recording_and_leaves_a_valid_pcapng(tmp_path):
    disk = tmp_path / "disk"
    with small_disk(disk):
        (disk / "other").write_bytes(b"\0" * 32 * 1024)  # half the disk taken already
        out = disk / "bus.pcapng"
        data = traffic(4000)  # about 57 kB: more than there is room for
        proc, err = record_until_it_stops(start, out, data)
        assert proc.returncode == 1, err
        assert err.decode().splitlines() == [f"servoshark: error: {out}: cannot write: No space left on device"]
        kept = assert_a_valid_cut_recording(out, data)
        assert len(kept) > 16_000  # it was the disk that ended it, not the data


def record_until_it_stops(launch, out, data: bytes) -> tuple[subprocess.Popen, bytes]:
    """`record` of a pty into `out` (started by `launch(*args)`), flooded with `data` until it ends."""
    with pty() as p:
        proc = launch("record", p.path, "-o", str(out))
        try:
            wait_for_open(proc, p.path)
            flood(p, proc, data)
            _, err = proc.communicate(timeout=WAIT_S)
        finally:
            stop(proc, signal.SIGKILL)
    return proc, err


def limited(max_bytes: int):
    """A preexec_fn: files of the child no larger than `max_bytes`, a write beyond failing with EFBIG
    (SIGXFSZ ignored, as it otherwise kills the writer)."""
    def set_limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    return set_limit


def start_limited(max_bytes: int, *args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "analyzer", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, preexec_fn=limited(max_bytes), **kw)


def test_a_file_size_limit_ends_the_recording_and_leaves_a_valid_pcapng(tmp_path):
    out = tmp_path / "bus.pcapng"
    data = traffic(3000)
    limit = 20_000
    proc, err = record_until_it_stops(lambda *args: start_limited(limit, *args), out, data)
    assert proc.returncode == 1, err
    assert err.decode().splitlines() == [f"servoshark: error: {out}: cannot write: File too large"]
    assert limit // 2 < out.stat().st_size <= limit
    assert_a_valid_cut_recording(out, data)


def mcap_ends_at_a_record(path) -> int:
    """The file is MCAP's magic and whole records (opcode, 8-byte length, content) to its last byte:
    none is cut. Returns how many records."""
    data = open(path, "rb").read()
    assert data.startswith(b"\x89MCAP0\r\n")
    pos, records = 8, 0
    while pos < len(data):
        assert pos + 9 <= len(data), f"a record's header cut at {pos}"
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        assert pos + 9 + length <= len(data), f"a record cut at {pos}: {length} bytes, {len(data) - pos - 9} there"
        pos += 9 + length
        records += 1
    return records


@pytest.mark.parametrize("output,limit", [("--pcapng", 100_000), ("--mcap", 300_000)])
def test_a_file_size_limit_in_export_leaves_whole_blocks_and_records(tmp_path, long_capture, output, limit):
    out = tmp_path / f"frames.{output[2:]}"
    proc = start_limited(limit, "export", str(long_capture), output, str(out))
    _, err = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 2, err
    assert err.decode().splitlines() == [f"servoshark: error: {out}: cannot write: File too large"]
    assert limit // 2 < out.stat().st_size <= limit
    wire = b"".join(c.data for c in polling(cycles=700))
    if output == "--pcapng":
        frames, warnings = pcapng_bytes(out)
        assert warnings == [] and frames and wire.startswith(frames)
        if TSHARK:
            assert tshark_reads(out) > 1000
        return
    assert mcap_ends_at_a_record(out) > 3  # header, metadata, a chunk and its indexes at least
    topics, _ = mcap_stream(out)
    numbers = [r["n"] for r in topics["/bus/frames"]]
    assert numbers == list(range(1, len(numbers) + 1)) and len(numbers) > 1000
    assert wire.startswith(mcap_raw(topics)) and mcap_raw(topics)
    data, warnings = pcapng_bytes(out)  # servoshark reads it back up to where it ends
    assert data == mcap_raw(topics) and len(warnings) == 1 and "cut off" in warnings[0]


# -- 3. SIGKILL and Ctrl-C --------------------------------------------------------------------
LIVE_WRITERS = {
    "record": lambda port, pcapng, mcap: ("record", port, "-o", pcapng, "--mcap", mcap),
    "export": lambda port, pcapng, mcap: ("export", port, "--pcapng", pcapng, "--mcap", mcap),
}


def live_writer(kind: str, tmp_path, data: bytes, flushed: bool):
    """`record` or `export` of a live pty into a pcapng and an MCAP, which has read `data`; with
    `flushed`, until the files hold all of it (as the mcap library and servoshark read them)."""
    pcapng, mcap = tmp_path / "out.pcapng", tmp_path / "out.mcap"
    p = Pty()
    proc = start(*LIVE_WRITERS[kind](p.path, str(pcapng), str(mcap)))
    wait_for_open(proc, p.path)
    send_all_read(proc, p, data)
    if flushed:
        until(lambda: pcapng.exists() and pcapng_bytes(pcapng)[0] == data, "the pcapng flushed")
        until(lambda: mcap_raw(mcap_stream(mcap)[0]) == data, "the MCAP flushed")
    return p, proc, pcapng, mcap


@pytest.mark.parametrize("kind", LIVE_WRITERS)
def test_sigkill_leaves_files_that_read_to_the_last_flush(tmp_path, kind):
    data = traffic(20)
    p, proc, pcapng, mcap = live_writer(kind, tmp_path, data, flushed=True)
    try:
        proc.kill()
        proc.communicate(timeout=WAIT_S)
    finally:
        p.close()
    assert proc.returncode == -signal.SIGKILL
    assert pcapng_bytes(pcapng) == (data, [])  # whole blocks, though it has no end-of-capture block
    if TSHARK:  # every packet written, as many as our reader finds (one read may have taken it all)
        assert tshark_reads(pcapng) == sum(1 for c in open_capture(str(pcapng)).chunks if c.data) >= 1
    assert mcap_ends_at_a_record(mcap) > 3
    topics, ended = mcap_stream(mcap)  # no summary, no footer: read as a stream up to the end
    assert mcap_raw(topics) == data and ended is not None
    data_back, warnings = pcapng_bytes(mcap)
    assert data_back == data and len(warnings) == 1 and "cut off" in warnings[0]


@pytest.mark.parametrize("kind", LIVE_WRITERS)
@pytest.mark.parametrize("end", ["ctrl-c", "unplugged"])
def test_a_live_capture_ended_by_ctrl_c_or_a_vanished_port_leaves_complete_files(tmp_path, kind, end):
    data = traffic(20)
    p, proc, pcapng, mcap = live_writer(kind, tmp_path, data, flushed=False)
    try:
        if end == "ctrl-c":
            proc.send_signal(signal.SIGINT)
        else:
            p.hang_up()
        _, err = proc.communicate(timeout=WAIT_S)
    finally:
        p.close()
        stop(proc, signal.SIGKILL)
    lines = err.decode().splitlines()
    assert error_lines(err) == lines[1:], err  # a line of what was written, then the error if any
    assert lines[0].startswith(f"servoshark: wrote {pcapng}: " if kind == "record" else
                               f"servoshark: wrote {mcap} and {pcapng}: 43 records"), err
    if end == "ctrl-c":
        assert proc.returncode == 0 and len(lines) == 1, err
    else:
        assert proc.returncode == 1 and len(lines) == 2, err
        assert lines[1].startswith(f"servoshark: error: {p.path}: ") and "unplugged" in lines[1]
        assert lines[1].endswith("everything received before it is in the file" if kind == "record" else
                                 "everything received before it is written")
    assert pcapng_bytes(pcapng) == (data, [])
    topics = mcap_whole(mcap)  # finished: summary, statistics, footer
    assert mcap_raw(topics) == data and len(topics["/bus/frames"]) == 43  # 40 frames and 3 junk runs
    if TSHARK:
        assert tshark_reads(pcapng) == (43 if kind == "export" else len(topics["/bus/raw"]))


def waiting_on_its_input(pid: int) -> bool:
    """The process's main thread sleeps in a read of a pipe: it has taken all there was."""
    try:
        with open(f"/proc/{pid}/wchan") as f:
            wchan = f.read()
        with open(f"/proc/{pid}/syscall") as f:
            call = f.read().split()
    except OSError:
        pytest.skip("this system does not tell where a process waits (/proc/PID/wchan, syscall)")
    if wchan not in ("", "0"):
        return wchan in ("pipe_read", "anon_pipe_read", "pipe_wait")
    if os.uname().machine != "x86_64":
        pytest.skip("this system does not tell where a process waits (/proc/PID/wchan)")
    return call[:2] == ["0", "0x0"]  # read(0, ...)


def test_ctrl_c_while_export_reads_a_pipe_finishes_both_files(tmp_path):
    """A capture file on standard input that has stopped coming: Ctrl-C ends the reading where it is
    waiting, and what was read is exported to the end of both files."""
    chunks = list(polling(cycles=20))  # 120 frames; the first 60 sent, then the pipe waits
    head = io.BytesIO()
    w = PcapngWriter(head)
    for c in chunks[:60]:
        w.write(c)
    pcapng, mcap = tmp_path / "out.pcapng", tmp_path / "out.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "analyzer", "export", "-", "--pcapng", str(pcapng),
                             "--mcap", str(mcap)], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        proc.stdin.write(head.getvalue())
        proc.stdin.flush()
        until(lambda: waiting_on_its_input(proc.pid), "export took all that was sent and waits for more")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=WAIT_S)
    finally:
        stop(proc, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert err.decode().splitlines() == [
        f"servoshark: interrupted: wrote {mcap} and {pcapng}, complete, with the first 60 records"]
    wire = b"".join(c.data for c in chunks[:60])
    assert pcapng_bytes(pcapng) == (wire, [])
    topics = mcap_whole(mcap)
    assert mcap_raw(topics) == wire and [r["n"] for r in topics["/bus/frames"]] == list(range(1, 61))
    if TSHARK:
        assert tshark_reads(pcapng) == 60


# -- 4. a capture that grows while it is read ---------------------------------------------------
def growing(fmt: str, cycles: int = 10) -> tuple[bytes, bytes, list[int], list[bytes]]:
    """A capture as a writer would lay it down: its head (pcapng's section and interface), the rest,
    where each frame ends in the rest, and the frames."""
    chunks = list(polling(cycles=cycles))  # a frame a chunk
    frames = [c.data for c in chunks]
    if fmt == "raw":
        pieces = frames
        head = b""
    else:
        buf = io.BytesIO()
        w = PcapngWriter(buf, ["ttyUSB0"])
        head = buf.getvalue()
        pieces = []
        for c in chunks:
            at = buf.tell()
            w.write(c)
            pieces.append(buf.getvalue()[at:])
    ends, at = [], 0
    for piece in pieces:
        at += len(piece)
        ends.append(at)
    return head, b"".join(pieces), ends, frames


def appended_in_steps(rest: bytes, seed: int) -> list[int]:
    """Where each step of appending ends: cut anywhere, through blocks and frames alike."""
    rng = random.Random(seed)
    cuts, at = [], 0
    while at < len(rest):
        at = min(len(rest), at + rng.choice([1, 3, 7, 20, 61, 150, 400]))
        cuts.append(at)
    return cuts


@pytest.mark.parametrize("fmt", ["pcapng", "raw"])
def test_decode_follow_shows_each_appended_frame_once_in_order(tmp_path, fmt):
    from test_follow import Lines
    head, rest, ends, frames = growing(fmt)
    path = tmp_path / ("growing.pcapng" if fmt == "pcapng" else "growing.bin")
    f = open(path, "wb", buffering=0)
    f.write(head)
    proc = start("decode", "--follow", str(path), "--format", "jsonl")
    try:
        out = Lines(proc.stdout)
        done = 0
        cuts = appended_in_steps(rest, seed=len(head))
        for i, cut in enumerate(cuts):
            f.write(rest[done:cut])
            done = cut
            if i % 8 == 7:  # now and then, until what was appended shows
                whole = sum(end <= done for end in ends)
                out.until(whole - whole % 2)  # a command may wait for its answer
        got = out.until(len(frames))
        assert proc.poll() is None  # still following
    finally:
        f.close()
        _, err = stop(proc)
    assert proc.returncode == 0, err
    assert err == b""  # nothing cut off, nothing out of place
    records = [json.loads(line) for line in out.got]
    assert len(records) == len(frames) and got == out.got[:len(frames)]
    assert [r["n"] for r in records] == list(range(1, len(frames) + 1))
    assert [bytes.fromhex(r["raw"]) for r in records] == frames
    assert all(r["type"] == "frame" and r["checksum_ok"] and not r["truncated"] for r in records)


def test_decode_follow_of_a_recording_under_way_shows_every_frame(tmp_path):
    """`record` writing the file, `decode --follow` reading it: each frame on the wire, once, in order."""
    from test_follow import Lines
    out = tmp_path / "bus.pcapng"
    steps = [b"".join(c.data for c in polling(cycles=2, seed=s)) for s in range(2)]  # 12 frames each
    p = Pty()
    rec = start("record", p.path, "-o", str(out))
    dec = None
    try:
        wait_for_open(rec, p.path)
        until(lambda: out.exists() and out.stat().st_size > 0, "record wrote its file's head")
        dec = start("decode", "--follow", str(out), "--format", "jsonl")
        lines = Lines(dec.stdout)
        shown = 0
        for data in steps:
            send_all_read(rec, p, data)
            shown += 12
            lines.until(shown - 1)  # the last may wait for what follows it
        _, rec_err = stop(rec)
        lines.until(shown)
        _, dec_err = stop(dec)
    finally:
        p.close()
        stop(rec, signal.SIGKILL)
        if dec is not None:
            stop(dec, signal.SIGKILL)
    assert rec.returncode == 0 and dec.returncode == 0, (rec_err, dec_err)
    records = [json.loads(line) for line in lines.got]
    assert [r["n"] for r in records] == list(range(1, shown + 1))
    assert bytes.fromhex("".join(r["raw"] for r in records)) == b"".join(steps)

