"""Real pseudo-terminals for the live tests: a pty whose far end the test drives."""
from __future__ import annotations

import fcntl
import os
import random
import signal
import struct
import subprocess
import sys
import termios
import time
import tty
from contextlib import contextmanager

from dissectors import build

from conftest import ROOT

CHAR_S = 10 / 115200  # one byte at 115200 8N1


class Pty:
    """The test holds the master side; the program under test opens `path`."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no CR/LF mapping, no signal characters
        self.path = os.ttyname(self.slave)

    def send_paced(self, data: bytes, char_s: float = CHAR_S) -> None:
        """Write byte by byte, no faster than the line would carry them."""
        start = time.perf_counter()
        for i, b in enumerate(data):
            while time.perf_counter() < start + i * char_s:
                pass
            os.write(self.master, bytes((b,)))

    def wait_read(self, timeout: float = 10) -> None:
        """Until the program under test has read every byte written so far (none left in the pty).

        The count is of bytes the line discipline holds; a byte the kernel has not handed on to it
        yet is not counted, so a caller that needs the read done leaves a few ms more."""
        end = time.monotonic() + timeout
        while struct.unpack("i", fcntl.ioctl(self.slave, termios.FIONREAD, b"\0" * 4))[0]:
            assert time.monotonic() < end, "the program never read what was written"
            time.sleep(0.001)

    def pending(self) -> bytes:
        """Whatever the program under test wrote towards the bus."""
        os.set_blocking(self.master, False)
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""
        finally:
            os.set_blocking(self.master, True)

    def hang_up(self) -> None:
        """The adapter goes away: the program's side reads EIO."""
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    close = hang_up


@contextmanager
def pty():
    p = Pty()
    try:
        yield p
    finally:
        p.close()


def start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "analyzer", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)


def wait_for_open(proc: subprocess.Popen, path: str, timeout: float = 10) -> None:
    """Until `proc` has the port open (its fd list names the pty)."""
    end = time.monotonic() + timeout
    target = os.path.realpath(path)
    while time.monotonic() < end:
        try:
            fds = os.listdir(f"/proc/{proc.pid}/fd")
            if any(os.path.realpath(f"/proc/{proc.pid}/fd/{fd}") == target for fd in fds):
                time.sleep(0.1)  # the reader thread is up a moment after the open
                return
        except FileNotFoundError:
            pass
        if proc.poll() is not None:
            raise AssertionError(f"exited early: {proc.stderr.read().decode()}")
        time.sleep(0.02)
    raise AssertionError("the port was never opened")


def stop(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 10) -> tuple[bytes, bytes]:
    if proc.poll() is None:
        proc.send_signal(sig)
    return proc.communicate(timeout=timeout)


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
