"""Live serial ports: device paths (/dev/ttyUSB0, COM3, a pty) and pyserial URLs.

The port is opened with DTR and RTS low and never written to. A reader thread per port
stamps each read with the monotonic clock, mapped to wall time once per capture, and gives
every chunk bounds on its bytes' times (model.Chunk): its last byte came by `t_ns`, taken
right after the read returned, and its first after `prev_ns - latency_ns`, where `prev_ns`
is the last moment the port was known to hold none of the chunk's bytes.

On a POSIX port the thread waits in select() itself, POLL_S at a time (core.read_stamped, in C
with the interpreter let go; PURE_POLL_NS in its Python twin): a wait that times out proves the
port empty at its end, so the next bytes came after it; a read takes all there is, so bytes not
in it came after it started. The thread asks to wake on time (analyzer.prompt). Other ports
(pyserial URLs, Windows) are read with `read(max(1, in_waiting))`, stamped before and after.
pyserial's inter_byte_timeout does not work on POSIX, so pauses are found from these stamps,
not from it.

`latency_ns`, how long the adapter may hold a byte before the host can read it
(default_latency_ns; --latency overrides it):
  a pty (/dev/pts/N, or a tty sysfs lists without a device)   1 ms, the kernel's own hand-over
  an FTDI adapter (it has a latency_timer)                    latency_timer + 1 ms, the USB
                                                              frame in which the host polls
  another USB adapter (CH34x, CP210x, PL2303, cdc_acm)       16 ms, the FTDI default
  a native UART (ttyS*, ttyAMA*)                              1 ms
  a pyserial URL, or a port not known                        16 ms

Even a pty has one: the kernel hands what is written to it to the reader from a worker thread,
tens of µs later on an idle machine, hundreds on a busy one; a byte written just before a read
can miss it and come in the next, whose look (`prev_ns`) is then later than the write.
"""
from __future__ import annotations

import heapq
import os
import queue
import re
import signal
import stat
import sys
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
# A POSIX port's wait: a wait that finds it empty bounds the next bytes' times to after it. At
# 0.25 ms, with the reader at real-time priority on two cores, a view took seconds to see a key.
POLL_S = 0.0005
POLL_NS = round(POLL_S * 1e9)
PURE_POLL_NS = 2_000_000  # the same, without the compiled core
WAIT_NS = round(READ_TIMEOUT_S * 1e9)  # a POSIX port's read returns at least this often, to see a stop
TTY_BUFFER = 4096  # Linux's line discipline holds this much; more waits in the driver until it has room
TICK_NS = 50_000_000  # an idle port still tells the pipeline that time passes
HOLD_NS = 20_000_000  # how long a read of one line of a tap may be queued after a later read of the other
# While live, a reader woken by its port waits at most this for the analysis thread to let go of
# the GIL (Python's default is 5 ms), so that its stamp is taken as the read returns.
SWITCH_INTERVAL_S = 0.0005

MS = 1_000_000
USB_FRAME_NS = 1 * MS  # the host polls a USB adapter once per frame
USB_LATENCY_NS = 16 * MS  # FTDI's default latency_timer: a safe bound for the other USB adapters too
UART_LATENCY_NS = 1 * MS  # a native UART's FIFO, emptied on its receive timeout or threshold
PTY_LATENCY_NS = 1 * MS  # no adapter, but the kernel's hand-over to the reader, deferred to a worker thread
UNKNOWN_LATENCY_NS = 16 * MS

SYSFS = Path("/sys")
SYSFS_USB_SERIAL = SYSFS / "bus/usb-serial/devices"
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
        if _is_socket(url):
            # Its open empties the input, which throws away what a server sends on connect.
            vars(port)["reset_input_buffer"] = lambda: None
        try:
            port.open()
        finally:
            vars(port).pop("reset_input_buffer", None)
    except (serial.SerialException, OSError, ValueError) as e:
        raise PortError(f"{url}: cannot open: {_reason(e)}") from None
    _check_latency_timer(url, warn)
    try:
        port.set_low_latency_mode(True)  # Linux ASYNC_LOW_LATENCY; ptys and many drivers refuse
    except (AttributeError, NotImplementedError, OSError, ValueError, serial.SerialException):
        pass
    return port


def _is_socket(url: str) -> bool:
    return url.lower().startswith("socket://")


def default_latency_ns(url: str, sysfs: Path = SYSFS) -> int:
    """How long the port's adapter may hold a byte before the host can read it (the module's table).

    Found from Linux's sysfs (`sysfs`, its root), without opening the port."""
    if _URL.match(url):
        return UNKNOWN_LATENCY_NS
    path = os.path.realpath(url)
    if path.startswith("/dev/pts/"):
        return PTY_LATENCY_NS  # a Unix98 pty
    name = Path(path).name
    ms = _latency_timer_ms(sysfs / "bus/usb-serial/devices" / name / "latency_timer")
    if ms is not None:
        return ms * MS + USB_FRAME_NS
    tty = sysfs / "class/tty" / name
    if not tty.exists():
        return UNKNOWN_LATENCY_NS
    device = tty / "device"
    if not device.exists():
        return PTY_LATENCY_NS  # a tty of no device: a pty (BSD style) or a console
    if any(re.fullmatch(r"usb\d+", part) for part in Path(os.path.realpath(device)).parts):
        return USB_LATENCY_NS
    return UART_LATENCY_NS


def _latency_timer_ms(path: Path) -> int | None:
    """An FTDI adapter's latency_timer: how long, in ms, it holds bytes before sending them to the host."""
    try:
        return int(path.read_text().strip())
    except (OSError, ValueError):
        return None


def _check_latency_timer(url: str, warn: Callable[[str], None]) -> None:
    """FTDI-style adapters hold bytes up to latency_timer ms before the host sees them."""
    path = SYSFS_USB_SERIAL / Path(os.path.realpath(url)).name / "latency_timer"
    ms = _latency_timer_ms(path)
    if ms is not None and ms > 1:
        warn(f"{url}: the adapter's latency_timer is {ms} ms: the bounds on byte times widen by it; "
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


class _Ended(Exception):
    """A port's far end ended the stream (a socket:// server closed the connection): an end of file."""


class LiveCapture:
    """One or more ports read by threads into one queue, as Chunks in arrival order.

    One port is channel 0, the single shared wire; with two (a tap with separate
    master and servo lines), port i is channel i + 1. `latency_ns` is each port's
    adapter latency: `latency_ns` when given, else default_latency_ns.
    """

    def __init__(self, urls: list[str], baud: int, warn: Callable[[str], None] = lambda m: None,
                 latency_ns: int | None = None):
        self.urls = urls
        self.baud = baud
        self.warn = warn
        self.ports: list[serial.Serial] = []
        self._opened: list[int] = []  # per port, the monotonic time just before its open emptied it
        try:
            for u in urls:
                self._opened.append(time.monotonic_ns())
                self.ports.append(open_port(u, baud, warn))
        except PortError:
            for port in self.ports:  # the ones already open would leak
                port.close()
            raise
        # One mapping to wall time for the whole capture: the stamps are monotonic, and stay in
        # step with each other whatever the system clock does meanwhile.
        self.clock_offset_ns = time.time_ns() - time.monotonic_ns()
        self.latency_ns = [default_latency_ns(u) if latency_ns is None else latency_ns for u in urls]
        self._q: queue.Queue[Chunk | PortError | _Ended] = queue.Queue()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._read, args=(i,), daemon=True, name=f"read {u}")
                         for i, u in enumerate(urls)]
        self.lost: str | None = None  # why the capture ended early
        self.ended: str | None = None  # why the capture ended as a file does (a server closed the connection)
        self.bytes = 0
        _switch_interval.lower(self)
        # From the moment the port is open the first Ctrl-C (or SIGTERM) ends the capture cleanly, so
        # one that comes before the reading starts (the command still setting up) ends it too.
        self._interrupts = _first_interrupt_stops(self._stop).__enter__()

    def _read(self, i: int) -> None:
        port, channel = self.ports[i], (i + 1 if len(self.ports) > 1 else 0)
        fd = getattr(port, "fd", None)
        try:
            if isinstance(fd, int) and not _URL.match(self.urls[i]):
                self._select_loop(fd, channel, self._opened[i], self.latency_ns[i])
            else:
                self._read_loop(port, self.urls[i], channel, self._opened[i], self.latency_ns[i])
        except _Ended as e:
            self._q.put(e)
        except (serial.SerialException, OSError, TypeError, ValueError) as e:
            # TypeError, ValueError: pyserial reading a port closed under it, select() on its fd gone
            if not self._stop.is_set():
                self._q.put(PortError(f"{self.urls[i]}: {_reason(e)}"
                                      " (adapter unplugged, or another program reading the port?)"))

    def _select_loop(self, fd: int, channel: int, prev: int, latency_ns: int) -> None:
        """A POSIX port: each read is bounded by the look before it that found the port empty,
        or by the start of the read before it, which took all there was (core.read_stamped)."""
        from analyzer.core import py_read_stamped, read_stamped
        from analyzer.prompt import wake_on_time

        wake_on_time()  # each late wake-up would widen the bounds
        # The pure-Python twin takes the interpreter at every look: looking as often would slow the
        # program that reads (a view, an analysis), so it looks less often, and its bounds are wider.
        poll = PURE_POLL_NS if read_stamped is py_read_stamped else POLL_NS
        wall = self.clock_offset_ns
        while not self._stop.is_set():
            data, quiet, t1, t2 = read_stamped(fd, poll, WAIT_NS)
            prev = max(prev, quiet)
            if not t1:
                continue  # nothing came for WAIT_NS: see whether to stop
            if not data:
                raise serial.SerialException("device reports readiness to read but returned no data")
            self._q.put(Chunk(wall + t2, data, channel, prev_ns=wall + prev, latency_ns=latency_ns))
            if len(data) < TTY_BUFFER:  # a read that emptied a full line discipline may have left more behind it
                prev = t1

    def _read_loop(self, port: serial.Serial, url: str, channel: int, prev: int, latency_ns: int) -> None:
        """pyserial's read: a pyserial URL, or a port of another system."""
        wall, now = self.clock_offset_ns, time.monotonic_ns
        while not self._stop.is_set():
            t1 = now()  # before in_waiting: what is there now is all in the read, asked for all it counts
            size = max(1, port.in_waiting)
            try:
                data = port.read(size)
            except serial.SerialException as e:
                if _is_socket(url) and "socket disconnected" in str(e):
                    raise _Ended(f"{url}: the server closed the connection") from None
                raise
            t2 = now()
            if data:
                self._q.put(Chunk(wall + t2, data, channel, prev_ns=wall + prev, latency_ns=latency_ns))
            # Bytes not in this read came after it started when it took all there was: it waited
            # for more, or took as many as in_waiting counted. socket:// only says whether any wait
            # (1), so after a whole read of one byte more may wait, from before t1.
            if len(data) < size or size > 1:
                prev = t1

    def set_baud(self, baud: int) -> None:
        """Follow a baud-rate change seen on the bus."""
        self.baud = baud
        for port in self.ports:
            port.baudrate = baud

    def wall_ns(self, monotonic_ns: int) -> int:
        """A monotonic time on the capture's clock, its stamps' own."""
        return monotonic_ns + self.clock_offset_ns

    def chunks(self, duration_s: float | None = None) -> Generator[Chunk, None, None]:
        """Chunks until `duration_s`, Ctrl-C, a lost or ended port, or close(); idle ticks as empty chunks.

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
                    yield Chunk(self.wall_ns(time.monotonic_ns()), b"")
                    continue
                if isinstance(item, PortError):
                    self.lost = str(item)
                    break
                if isinstance(item, _Ended):
                    self.ended = str(item)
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
        _switch_interval.restore(self)


class _SwitchInterval:
    """sys.setswitchinterval lowered while any live capture runs, and put back after the last."""

    def __init__(self) -> None:
        self.lock = threading.Lock()  # a capture may be closed from any thread
        self.users: set[int] = set()
        self.saved = 0.0

    def lower(self, user: object) -> None:
        with self.lock:
            if not self.users:
                self.saved = sys.getswitchinterval()
                sys.setswitchinterval(min(self.saved, SWITCH_INTERVAL_S))
            self.users.add(id(user))

    def restore(self, user: object) -> None:
        """Once per user: a capture is closed both by its end and by the command."""
        with self.lock:
            if id(user) in self.users:
                self.users.remove(id(user))
                if not self.users:
                    sys.setswitchinterval(self.saved)


_switch_interval = _SwitchInterval()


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
