"""Live serial ports: device paths (/dev/ttyUSB0, COM3, a pty) and pyserial URLs.

The port is opened with DTR and RTS low and never written to. A reader thread per port loops on
`read(max(1, in_waiting))` with a short timeout and stamps each chunk with
`time.time_ns()` when the read returns; the splitter places earlier bytes of a
chunk one character time before it. pyserial's inter_byte_timeout does not
work on POSIX, so pauses are found from these stamps, not from it.
"""
from __future__ import annotations

import heapq
import os
import queue
import re
import signal
import stat
import threading
import time
from collections.abc import Callable, Generator, Iterator
from pathlib import Path
from types import FrameType
from typing import Any

import serial

from analyzer.model import ESTIMATED, Chunk

NAME = "serial"
TIMING = ESTIMATED
READ_TIMEOUT_S = 0.02  # how long a read waits for a first byte: bounds how late a stop is noticed
TICK_NS = 50_000_000  # an idle port still tells the pipeline that time passes
HOLD_NS = 20_000_000  # how long a read of one line of a tap may be queued after a later read of the other

SYSFS_USB_SERIAL = Path("/sys/bus/usb-serial/devices")
_URL = re.compile(r"[a-z][a-z0-9+.-]*://", re.I)
_COM = re.compile(r"COM\d+", re.I)


class PortError(Exception):
    """A port cannot be opened, or went away; str() is one line for the user."""


def is_port(path: str) -> bool:
    """A pyserial URL, a Windows COM name, or a terminal device (tty, pty).

    Other character devices (/dev/null, /dev/zero) are read as files.
    """
    if _URL.match(path) or _COM.fullmatch(path):
        return True
    try:
        st = os.stat(path)
    except OSError:
        return False
    if not stat.S_ISCHR(st.st_mode):
        return False
    tty = _is_tty_by_sysfs(st.st_rdev)
    if tty is not None:
        return tty
    try:
        # Non-blocking: a modem line must not hold up the check; no controlling terminal taken.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
    except OSError:
        return True  # a device that cannot be opened now: the port's error says why
    try:
        return os.isatty(fd)
    finally:
        os.close(fd)


def _is_tty_by_sysfs(rdev: int) -> bool | None:
    """Linux: whether a character device is a tty, without opening it (an open raises
    a real tty's DTR and RTS). None when /sys does not list it (ptys, other systems)."""
    try:
        return os.path.basename(os.readlink(f"/sys/dev/char/{os.major(rdev)}:{os.minor(rdev)}/subsystem")) == "tty"
    except OSError:
        return None


def open_port(url: str, baud: int, warn: Callable[[str], None]) -> serial.Serial:
    """Open `url` for reading only: no flow control, DTR and RTS low, nothing written."""
    try:
        port = serial.serial_for_url(url, do_not_open=True)
        port.baudrate = baud
        port.timeout = READ_TIMEOUT_S
        port.xonxoff = port.rtscts = port.dsrdtr = False
        # Many RS485 adapters drive the bus while DTR or RTS is up: pyserial raises both
        # on open unless told, before it, to lower them.
        port.dtr = port.rts = False
        port.open()
    except (serial.SerialException, OSError, ValueError) as e:
        raise PortError(f"{url}: cannot open: {_reason(e)}") from None
    _check_latency_timer(url, warn)
    try:
        port.set_low_latency_mode(True)  # Linux ASYNC_LOW_LATENCY; ptys and many drivers refuse
    except (AttributeError, NotImplementedError, OSError, ValueError, serial.SerialException):
        pass
    return port


def _check_latency_timer(url: str, warn: Callable[[str], None]) -> None:
    """FTDI-style adapters hold bytes up to latency_timer ms before the host sees them."""
    try:
        name = Path(os.path.realpath(url)).name
        path = SYSFS_USB_SERIAL / name / "latency_timer"
        ms = int(path.read_text().strip())
    except (OSError, ValueError):
        return
    if ms > 1:
        warn(f"{url}: the adapter's latency_timer is {ms} ms, which blurs timing; "
             f"fix: echo 1 | sudo tee {path}")


def _reason(e: BaseException) -> str:
    text = str(e)
    m = re.search(r"\[Errno \d+\] ([^:]+)", text)
    if m:
        return m.group(1)
    # pyserial wraps termios errors as "(25, 'Inappropriate ioctl for device')".
    text = re.sub(r"\(\d+, (['\"])(.*?)\1\)", r"\2", text)
    # and adds hints such as "(device disconnected or multiple access on port?)"; ours follow it
    return re.sub(r"\s*\([^()]*\?\)$", "", text)


class LiveCapture:
    """One or more ports read by threads into one queue, as Chunks in arrival order.

    One port is channel 0, the single shared wire; with two (a tap with separate
    master and servo lines), port i is channel i + 1.
    """

    def __init__(self, urls: list[str], baud: int, warn: Callable[[str], None] = lambda m: None):
        self.urls = urls
        self.baud = baud
        self.warn = warn
        self.ports: list[serial.Serial] = []
        try:
            for u in urls:
                self.ports.append(open_port(u, baud, warn))
        except PortError:
            for port in self.ports:  # the ones already open would leak
                port.close()
            raise
        self._q: queue.Queue[Chunk | PortError] = queue.Queue()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._read, args=(i,), daemon=True, name=f"read {u}")
                         for i, u in enumerate(urls)]
        self.lost: str | None = None  # why the capture ended early
        self.bytes = 0
        # From the moment the port is open the first Ctrl-C (or SIGTERM) ends the capture cleanly, so
        # one that comes before the reading starts (the command still setting up) ends it too.
        self._interrupts = _first_interrupt_stops(self._stop).__enter__()

    def _read(self, i: int) -> None:
        port, channel = self.ports[i], (i + 1 if len(self.ports) > 1 else 0)
        try:
            while not self._stop.is_set():
                data = port.read(max(1, port.in_waiting))
                if data:
                    self._q.put(Chunk(time.time_ns(), data, channel))
        except (serial.SerialException, OSError, TypeError) as e:
            # TypeError: pyserial reading a port closed under it
            if not self._stop.is_set():
                self._q.put(PortError(f"{self.urls[i]}: {_reason(e)}"
                                      " (adapter unplugged, or another program reading the port?)"))

    def set_baud(self, baud: int) -> None:
        """Follow a baud-rate change seen on the bus."""
        self.baud = baud
        for port in self.ports:
            port.baudrate = baud

    def chunks(self, duration_s: float | None = None) -> Generator[Chunk, None, None]:
        """Chunks until `duration_s`, Ctrl-C, a lost port, or close(); idle ticks as empty chunks.

        With several ports, in the order of their stamps: each port's thread stamps its reads,
        but a thread can be held up between stamping a read and queueing it, so the two lines of
        a tap are put back in time order over a short hold."""
        arrivals = self._arrivals(duration_s)
        return _in_time_order(arrivals, HOLD_NS) if len(self.ports) > 1 else arrivals

    def _arrivals(self, duration_s: float | None) -> Generator[Chunk, None, None]:
        for t in self._threads:
            t.start()
        end = None if duration_s is None else time.monotonic() + duration_s
        try:
            while not self._stop.is_set():
                if end is not None and time.monotonic() >= end:
                    break
                try:
                    item = self._q.get(timeout=TICK_NS / 1e9)
                except queue.Empty:
                    yield Chunk(time.time_ns(), b"")
                    continue
                if isinstance(item, PortError):
                    self.lost = str(item)
                    break
                self.bytes += len(item.data)
                yield item
            # What was read before the stop is kept: a reader may be in a read that has taken bytes
            # from the port, so each finishes it (and queues them) before the queue is emptied.
            self._stop.set()
            for t in self._threads:
                if t.is_alive() and t is not threading.current_thread():
                    t.join(timeout=1)
            while True:
                try:
                    item = self._q.get_nowait()
                except queue.Empty:
                    break
                if isinstance(item, Chunk):
                    self.bytes += len(item.data)
                    yield item
        finally:
            self.close()

    def release_signals(self) -> None:
        """Give Ctrl-C and SIGTERM back to the program, which then ends by them as it would anyway."""
        if threading.current_thread() is threading.main_thread():
            self._interrupts.__exit__()
            self._interrupts.saved.clear()

    def close(self) -> None:
        self.release_signals()
        self._stop.set()
        for t in self._threads:
            if t.is_alive() and t is not threading.current_thread():
                t.join(timeout=1)
        for port in self.ports:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass


def _in_time_order(chunks: Iterator[Chunk], hold_ns: int) -> Generator[Chunk, None, None]:
    """`chunks` sorted by time, each held until nothing stamped before it can still come (hold_ns)."""
    held: list[tuple[int, int, Chunk]] = []
    newest: int | None = None
    for seq, chunk in enumerate(chunks):
        assert chunk.t_ns is not None  # every read of a port is stamped
        if chunk.data:
            heapq.heappush(held, (chunk.t_ns, seq, chunk))
        newest = chunk.t_ns if newest is None else max(newest, chunk.t_ns)
        while held and held[0][0] <= newest - hold_ns:
            yield heapq.heappop(held)[2]
        if not chunk.data:
            # time passing, up to what has been let go: no read stamped before it is still held
            yield chunk._replace(t_ns=newest - hold_ns)
    while held:
        yield heapq.heappop(held)[2]


class _first_interrupt_stops:
    """While live: the first Ctrl-C (or SIGTERM) ends the capture cleanly, a second one as usual."""

    def __init__(self, stop: threading.Event):
        self.stop = stop
        self.saved: dict[int, Callable[[int, FrameType | None], Any] | int | signal.Handlers | None] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.stop.is_set():
            raise KeyboardInterrupt
        self.stop.set()

    def __enter__(self) -> _first_interrupt_stops:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.saved[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self.saved.items():
            signal.signal(sig, handler)
