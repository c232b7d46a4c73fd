"""Follow mode: `decode --follow` and `check --follow` on a file being written, `record -o - | decode -` live."""
import io
import json
import os
import queue
import subprocess
import sys
import threading
import time

from analyzer.sources.pcapng import PcapngWriter
from analyzer.synth import polling
from dissectors import build

from conftest import ROOT, one_error_line
from livebus import pty, start, stop, wait_for_open

WAIT_S = 20  # the longest a test waits for output that should come (a shared, noisy machine)


class Lines:
    """A child's stdout, line by line, as it comes."""

    def __init__(self, stream):
        self.q: queue.Queue = queue.Queue()
        self.got: list[bytes] = []
        threading.Thread(target=self._pump, args=(stream,), daemon=True).start()

    def _pump(self, stream) -> None:
        for line in stream:
            self.q.put(line)
        self.q.put(None)

    def until(self, count: int) -> list[bytes]:
        """Wait until `count` lines have come; fail if they do not."""
        end = time.monotonic() + WAIT_S
        while len(self.got) < count:
            try:
                line = self.q.get(timeout=max(0.0, end - time.monotonic()))
            except queue.Empty:
                break
            if line is None:
                break
            self.got.append(line)
        assert len(self.got) >= count, f"{len(self.got)} lines of {count}"
        return self.got


def blocks(chunks) -> list[bytes]:
    """Each chunk's Enhanced Packet Block, as bytes."""
    out = []
    for c in chunks:
        buf = io.BytesIO()
        w = PcapngWriter(buf)
        start_at = len(buf.getvalue())
        w.write(c)
        out.append(buf.getvalue()[start_at:])
    return out


def growing_file(path, chunks):
    f = open(path, "wb")
    PcapngWriter(f)  # its section and interface blocks
    for b in blocks(chunks):
        f.write(b)
    f.flush()
    return f


def test_decode_follow_shows_what_is_appended(tmp_path):
    chunks = list(polling(cycles=4))  # 24 frames
    path = tmp_path / "growing.pcapng"
    f = growing_file(path, chunks[:4])
    proc = start("decode", "--follow", str(path), "--format", "jsonl")
    try:
        out = Lines(proc.stdout)
        assert len(out.until(4)) == 4
        # A block cut at the end of the file is waited for, then read whole.
        rest = blocks(chunks[4:])
        f.write(rest[0][:10])
        f.flush()
        time.sleep(0.5)
        assert proc.poll() is None
        f.write(rest[0][10:])
        for b in rest[1:]:
            f.write(b)
        f.flush()
        got = out.until(24)
    finally:
        f.close()
        _, err = stop(proc)
    assert proc.returncode == 0, err
    assert err == b""  # no "cut off" warning, no traceback
    records = [json.loads(x) for x in got]
    assert [r["n"] for r in records] == list(range(1, 25))
    assert all(r["findings"] == [] for r in records)


def test_follow_reads_a_file_cut_and_written_again_from_its_start(tmp_path):
    path = tmp_path / "growing.pcapng"
    growing_file(path, list(polling(cycles=4))).close()  # 24 frames
    proc = start("decode", "--follow", str(path), "--format", "jsonl")
    try:
        out = Lines(proc.stdout)
        out.until(24)
        # The recorder restarts on the same path: a new file, shorter than what was read, of servo 7.
        growing_file(path, list(polling((7,), cycles=1, start_ns=1_800_000_000_000_000_000))).close()
        got = out.until(26)
    finally:
        _, err = stop(proc)
    assert proc.returncode == 0, err
    assert err.decode() == f"servoshark: warning: {path}: file truncated\n"
    assert [json.loads(x)["servo"] for x in got[24:]] == [7, 7]


def test_check_follow_stops_after_duration(tmp_path):
    chunks = list(polling(cycles=2))  # 12 frames
    path = tmp_path / "growing.pcapng"
    f = growing_file(path, chunks[:2])
    proc = start("check", "--follow", str(path), "--duration", "2", "--format", "json")
    time.sleep(0.5)
    for b in blocks(chunks[2:]):
        f.write(b)
    f.close()
    out, err = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 0, err
    doc = json.loads(out)
    assert doc["frames"] == 12 and doc["result"] == "pass"


def test_follow_a_missing_file_is_one_error_line(cli, tmp_path):
    assert "no such file" in one_error_line(cli("decode", "--follow", str(tmp_path / "none.pcapng")))


# -- record -o - ----------------------------------------------------------------
def traffic(n: int) -> bytes:
    out = b""
    for i in range(n):
        out += build("command", "read_position", servo_id=i % 3)
        out += build("response", "read_position", servo_id=i % 3, position=10 * i)
    return out


def test_record_to_stdout_into_decode_live():
    with pty() as p:
        rec = start("record", p.path, "-o", "-")
        dec = subprocess.Popen([sys.executable, "-m", "analyzer", "decode", "-", "-T", "fields", "-e", "n", "-e", "cmd",
                                "-e", "dir", "-e", "position_deg"], cwd=ROOT,
                               stdin=rec.stdout, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        rec.stdout.close()  # decode holds the pipe's reading end now
        try:
            wait_for_open(rec, p.path)
            out = Lines(dec.stdout)
            p.send_paced(traffic(10))
            got = out.until(19)  # the last command waits for its answer's successor or the end
            assert rec.poll() is None and dec.poll() is None  # live: both still running
        finally:
            _, rec_err = stop(rec)
            dec_err = dec.communicate(timeout=WAIT_S)[1]
    assert rec.returncode == 0, rec_err
    assert b"wrote standard output" in rec_err
    assert dec.returncode == 0, dec_err
    records = [x.decode().rstrip("\n").split("\t") for x in out.until(20)]
    assert len(records) == 20 and got[:19] == out.got[:19]
    assert [(int(n), cmd) for n, cmd, _, _ in records] == [(i, "read_position") for i in range(1, 21)]
    assert [float(pos) for _, _, d, pos in records if d == "response"] == [float(i) for i in range(10)]


def test_record_to_stdout_needs_a_pipe_and_no_rotation():
    with pty() as p, pty() as term:
        tty = os.open(term.path, os.O_WRONLY)
        proc = subprocess.Popen([sys.executable, "-m", "analyzer", "record", p.path, "-o", "-"], cwd=ROOT,
                                stdout=tty, stderr=subprocess.PIPE)
        os.close(tty)
        err = proc.communicate(timeout=WAIT_S)[1].decode()
    assert proc.returncode == 2 and err.startswith("servoshark: error: -o - would write pcapng to the terminal"), err
    with pty() as p:
        proc = start("record", p.path, "-o", "-", "--max-size", "1")
        _, err = proc.communicate(timeout=WAIT_S)
    assert proc.returncode == 2 and b"cannot rotate" in err


def test_c_stops_at_the_nth_record_of_a_followed_file(tmp_path):
    chunks = list(polling(cycles=1))  # command, answer, command, answer, command, answer
    path = tmp_path / "growing.pcapng"
    f = growing_file(path, chunks[:5])  # the 5th, a command, has no answer yet
    proc = start("decode", "--follow", str(path), "-c", "5", "--format", "jsonl")
    try:
        out, err = proc.communicate(timeout=WAIT_S)
    finally:
        f.close()
        stop(proc)
    assert proc.returncode == 0, err
    records = [json.loads(x) for x in out.splitlines() if json.loads(x)["type"] != "finding"]
    assert [r["n"] for r in records] == [1, 2, 3, 4, 5]



def test_c_stops_at_the_nth_record_of_a_pipe():
    chunks = list(polling(cycles=1))
    head = io.BytesIO()
    PcapngWriter(head)
    proc = subprocess.Popen([sys.executable, "-m", "analyzer", "decode", "-", "-c", "3", "-T", "fields", "-e", "n"],
                            cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        proc.stdin.write(head.getvalue() + b"".join(blocks(chunks[:3])))  # the 3rd, a command, has no answer yet
        proc.stdin.flush()  # and the pipe stays open
        proc.wait(timeout=WAIT_S)
    finally:
        out, err = stop(proc)  # closes the pipe
    assert proc.returncode == 0, err
    assert out.split() == [b"1", b"2", b"3"]


def test_a_reader_that_closes_the_pipe_ends_record_quietly():
    with pty() as p:
        rec = start("record", p.path, "-o", "-")
        dec = subprocess.Popen([sys.executable, "-m", "analyzer", "decode", "-", "-c", "2", "-T", "fields", "-e", "n"],
                               cwd=ROOT, stdin=rec.stdout, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        rec.stdout.close()
        try:
            wait_for_open(rec, p.path)
            p.send_paced(traffic(1))
            dec_out, dec_err = dec.communicate(timeout=WAIT_S)
            end = time.monotonic() + WAIT_S
            while rec.poll() is None and time.monotonic() < end:
                p.send_paced(traffic(1))  # record finds the pipe closed at its next write
        finally:
            _, rec_err = stop(rec)
    assert dec.returncode == 0 and dec_out.split() == [b"1", b"2"], dec_err
    assert rec.returncode == 0 and rec_err == b"", rec_err


def test_record_names_standard_output_in_a_write_error():
    with pty() as p, open("/dev/full", "wb") as full:
        rec = subprocess.Popen([sys.executable, "-m", "analyzer", "record", p.path, "-o", "-"], cwd=ROOT,
                               stdout=full, stderr=subprocess.PIPE)
        try:
            p.send_paced(traffic(1))
            err = rec.communicate(timeout=WAIT_S)[1].decode()
        finally:
            stop(rec)
    assert rec.returncode in (1, 2) and "Traceback" not in err, err
    assert err.startswith("servoshark: error: standard output: cannot write: No space left on device"), err
