"""A passive tap never drives the bus: no port is written to, and DTR and RTS are never raised.

Many RS485 adapters key their line driver on RTS or DTR, so raising either could put
the sniffer on the bus it listens to. Checked twice on real pseudo-terminals: in
process, by logging every ioctl and write on the port's descriptor (and passing it
on), and from outside, by running the real command under strace.
"""
import fcntl
import os
import re
import shutil
import socket
import struct
import subprocess
import sys
import termios
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import serial
from serial import rfc2217

from analyzer import core
from analyzer.cli import main
from analyzer.sources import autobaud, serial_port
from dissectors import build

from conftest import ROOT, one_error_line
from livebus import pty

LINES = termios.TIOCM_DTR | termios.TIOCM_RTS
FRAMES = b"".join(build("command", "read_position", servo_id=s) + build("response", "read_position", servo_id=s,
                                                                          position=100 * s) for s in range(3))


class Syscalls:
    """The opens, ioctls, reads and writes this process makes on `path`, logged and then made as asked."""

    def __init__(self, path: str):
        self.path = os.path.realpath(path)
        self.opens = 0
        self.ioctls: list[tuple[int, int | None]] = []  # (request, the modem-line bits it carries)
        self.writes: list[bytes] = []
        self.reads = 0

    def _on(self, fd) -> bool:
        try:
            return os.readlink(f"/proc/self/fd/{fd if isinstance(fd, int) else fd.fileno()}") == self.path
        except OSError:
            return False

    def install(self, monkeypatch) -> None:
        real_ioctl, real_read, real_write, real_open = fcntl.ioctl, os.read, os.write, os.open

        def ioctl(fd, request, arg=0, *rest):
            if self._on(fd):
                bits = struct.unpack("I", arg)[0] if isinstance(arg, bytes) and len(arg) == 4 else arg
                self.ioctls.append((request, bits if isinstance(bits, int) else None))
            return real_ioctl(fd, request, arg, *rest)

        def read(fd, n):
            if self._on(fd):
                self.reads += 1
            return real_read(fd, n)

        def write(fd, data):
            if self._on(fd):
                self.writes.append(bytes(data))
            return real_write(fd, data)

        def open_(path, *args, **kwargs):
            if isinstance(path, (str, Path)) and os.path.realpath(path) == self.path:
                self.opens += 1
            return real_open(path, *args, **kwargs)

        monkeypatch.setattr(fcntl, "ioctl", ioctl)
        monkeypatch.setattr(os, "read", read)
        # The compiled read calls read(2) from C, out of sight: the pure twin's os.read is counted.
        monkeypatch.setattr(core, "read_stamped", core.py_read_stamped)
        monkeypatch.setattr(os, "write", write)
        monkeypatch.setattr(os, "open", open_)

    def raised(self) -> list[tuple[int, int | None]]:
        """Every ioctl that sets DTR or RTS: TIOCMBIS or TIOCMSET with either bit."""
        return [(r, b) for r, b in self.ioctls
                if r in (termios.TIOCMBIS, termios.TIOCMSET) and (b is None or b & LINES)]


@contextmanager
def fed(p):
    """The master side sends frames, paced like a polling master, until the block ends."""
    done = threading.Event()
    os.set_blocking(p.master, False)

    def feed():
        while not done.is_set():
            try:
                os.write(p.master, FRAMES)
            except BlockingIOError:
                pass  # nobody reading yet: the pty's buffer is full
            except OSError:
                return
            done.wait(0.01)

    t = threading.Thread(target=feed, daemon=True)
    t.start()
    try:
        yield
    finally:
        done.set()
        t.join()


@pytest.mark.parametrize("args", [["decode"], ["check"], ["stats"], ["record", "-o", "{tmp}/bus.pcapng"],
                                  ["record", "--baud", "auto", "-o", "{tmp}/bus.pcapng"]],
                         ids=["decode", "check", "stats", "record", "record-baud-auto"])
def test_no_command_raises_dtr_or_rts_or_writes(args, tmp_path, monkeypatch, capsys):
    with pty() as p:
        calls = Syscalls(p.path)
        calls.install(monkeypatch)
        with fed(p):
            code = main([args[0], p.path, "--duration", "0.3",
                         *(a.format(tmp=tmp_path) for a in args[1:])])
        out, err = capsys.readouterr()
        assert code in (0, 1), err  # check's 1 is findings
        assert p.pending() == b""
    assert calls.reads  # the log saw the port being read
    assert calls.raised() == []
    assert (termios.TIOCMBIC, termios.TIOCM_DTR) in calls.ioctls  # lowered, as pyserial is told to
    assert calls.writes == []


def test_live_capture_and_autobaud_lower_the_lines_and_write_nothing(monkeypatch):
    with pty() as p:
        calls = Syscalls(p.path)
        calls.install(monkeypatch)
        with fed(p):
            rate, why = autobaud.detect(p.path, lambda m: None, listen_s=0.05)
            # once for all eight rates: each open() of a real tty has the kernel raise DTR and RTS
            assert calls.opens == 1
            live = serial_port.LiveCapture([p.path], rate)
            got = b""
            for chunk in live.chunks(duration_s=5):
                got += chunk.data
                if len(got) >= len(FRAMES):
                    break
            live.close()
        assert p.pending() == b""
    assert rate is not None, why
    assert FRAMES[:8] in got
    assert calls.ioctls.count((termios.TIOCMBIC, termios.TIOCM_DTR)) == 2  # one per open: autobaud's, then live
    assert calls.raised() == [] and calls.writes == []


@pytest.mark.skipif(not os.path.exists("/sys/dev/char/5:0/subsystem"), reason="no /sys/dev/char (not Linux)")
@pytest.mark.parametrize("path,expect", [("/dev/tty", True), ("/dev/null", False)])
def test_is_port_tells_a_tty_without_opening_it(path, expect, monkeypatch):
    calls = Syscalls(path)
    calls.install(monkeypatch)
    assert serial_port.is_port(path) is expect
    assert calls.opens == 0


class _Connection:
    """The socket as pyserial's RFC 2217 server half wants it."""

    def __init__(self, sock: socket.socket):
        self.write = sock.sendall


def test_rfc2217_asks_the_remote_port_to_lower_dtr_and_rts():
    remote = serial.serial_for_url("loop://")  # the server's port, its lines up as pyserial opens it
    assert remote.dtr and remote.rts
    done = threading.Event()
    with socket.create_server(("127.0.0.1", 0)) as server:

        def serve():
            conn, _ = server.accept()
            with conn:
                conn.settimeout(0.05)
                manager = rfc2217.PortManager(remote, _Connection(conn))
                while not done.is_set():
                    try:
                        data = conn.recv(1024)
                    except TimeoutError:
                        continue
                    if not data:
                        return
                    remote.write(b"".join(manager.filter(data)))  # what the client sends to the bus

        t = threading.Thread(target=serve, daemon=True)
        t.start()
        port = serial_port.open_port(f"rfc2217://127.0.0.1:{server.getsockname()[1]}", 115200, lambda m: None)
        end = time.monotonic() + 5
        while (remote.dtr or remote.rts) and time.monotonic() < end:
            time.sleep(0.01)
        lines = remote.dtr, remote.rts
        port.close()
        done.set()
        t.join()
    assert lines == (False, False)
    assert remote.in_waiting == 0  # nothing reached the remote port's wire


def test_urls_without_modem_lines_still_open_and_read():
    with serial_port.open_port("loop://", 115200, lambda m: None) as loop:
        loop.write(FRAMES)  # loop:// is its own far end
        assert loop.read(len(FRAMES)) == FRAMES
    with socket.create_server(("127.0.0.1", 0)) as server:
        port = serial_port.open_port(f"socket://127.0.0.1:{server.getsockname()[1]}", 115200, lambda m: None)
        conn, _ = server.accept()
        with conn, port:
            conn.sendall(FRAMES)
            got = b""
            end = time.monotonic() + 5
            while len(got) < len(FRAMES) and time.monotonic() < end:
                got += port.read(len(FRAMES) - len(got))
            conn.settimeout(0.1)
            with pytest.raises(TimeoutError):
                conn.recv(1)  # the sniffer sent nothing
    assert got == FRAMES


STRACE = shutil.which("strace")


@pytest.mark.skipif(STRACE is None, reason="strace is not installed (.ci/run installs it)")
@pytest.mark.parametrize("args", [["record", "-o", "{tmp}/bus.pcapng"], ["decode"],
                                  ["record", "--baud", "auto", "-o", "{tmp}/bus.pcapng"]],
                         ids=["record", "decode", "record-baud-auto"])
def test_under_strace_the_port_gets_no_tiocmbis_and_no_write(args, tmp_path):
    log = tmp_path / "strace.log"
    with pty() as p:
        cmd = [STRACE, "-f", "-y", "-o", str(log), "-e", "trace=ioctl,write,writev,pwrite64,open,openat",
               sys.executable, "-m", "analyzer", args[0], p.path, "--duration", "1",
               *(a.format(tmp=tmp_path) for a in args[1:])]
        with fed(p):
            result = subprocess.run(cmd, cwd=ROOT, capture_output=True, timeout=120)
        assert p.pending() == b""
    assert result.returncode == 0, result.stderr
    if args[0] == "decode":
        assert b"read_position" in result.stdout
    on_port = [line for line in log.read_text().splitlines() if f"<{p.path}>" in line]
    opened = [line for line in log.read_text().splitlines() if re.search(rf'open(at)?\(.*"{p.path}", O_RDWR', line)]
    assert opened, "the port was never opened"
    assert any("TCSETS" in line for line in on_port), "strace -y did not name the port's descriptor"
    assert [line for line in on_port if "TIOCMBIS" in line or "TIOCMSET" in line] == []
    assert any("TIOCMBIC, [TIOCM_DTR]" in line for line in on_port)
    assert [line for line in on_port if re.search(r"\b(write|writev|pwrite64)\(", line)] == []


@pytest.mark.parametrize("path,expect", [
    ("captures/polling.pcapng", "not a serial port"),
    ("/dev/null", "not a serial port"),
    ("captures", "not a serial port"),
    ("/dev/ttyNOSUCH0", "no such port"),
])
def test_record_on_what_is_not_a_port_says_so(path, expect, cli, tmp_path):
    line = one_error_line(cli("record", path, "-o", str(tmp_path / "x.pcapng"), "--duration", "1"))
    assert line.startswith(f"servoshark: error: {path}: {expect}")
    if expect == "not a serial port":
        assert "servoshark decode" in line
    assert not (tmp_path / "x.pcapng").exists()


def test_record_with_a_second_path_that_is_not_a_port(cli, tmp_path):
    with pty() as p:
        line = one_error_line(cli("record", p.path, "captures/polling.pcapng", "-o", str(tmp_path / "x.pcapng")))
    assert line.startswith("servoshark: error: captures/polling.pcapng: not a serial port")
