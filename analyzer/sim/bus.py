"""The virtual bus: two pseudo-terminals joined by a Line of simulated servos.

- master pty: a serial program (an SDK, a PLC simulator, a scripted master)
  opens its path, writes commands and reads the servos' responses;
- sniffer pty: a passive reader (`servoshark record`, `decode`, the TUI) sees
  every byte of the bus, both directions, in bus order, at the line's pace.
  Anything written into it is read and thrown away. More than one (`sniffers`)
  are like adapters side by side on one bus: each carries every byte.

A wire log (`wire_log`, a binary file) is a pcapng of every byte put on the
bus, whether a sniffer's reader took it or not, written as it is released: a
packet per run of bytes written at once (what was due of one master write or
one response), stamped with the wall-clock time of its last byte, as a reader
stamps a read. What a lossless recording of a sniffer holds, with the times
the ptys were given it (the first sniffer's, with several).

One thread moves bytes between the ptys and the Line: it waits on the master
side with select(), reads what the client wrote, and writes what is due.
Each byte is released at its wire time (when its last bit is sent). The Line
runs in a time of its own, the bus clock less `offset_ns`: when the thread
wakes, or gets to a write, more than STALL_NS (0.5 ms) after something was
due, the bus stalls rather than deliver late: the offset grows by the
lateness and the line goes on from where it was. So no byte reaches a pty
before its time in the wire log, nor more than STALL_NS after it, and a frame
the host held up is cut there in the wire log, with the pause a reader sees.
The stalls are counted (`stalls`, `stalled_ns`); the thread asks for a timer
slack of 1 ns (Linux) so that select() itself is not late. A reader that does
not read at all is not waited for: once its pty buffer is full, what does not
fit is dropped and counted.

The line rate is `baud` for the whole run; the servos keep a baud-rate write
(data_id 36) in their configuration but the bus does not change its pace.
"""
from __future__ import annotations

import errno
import os
import random
import select
import threading
import time
from collections.abc import Callable, Sequence
from typing import BinaryIO

from analyzer.prompt import wake_on_time
from analyzer.sources.pcapng import PcapngWriter
from dissectors import REGISTRY

from .faults import Faults, FaultSpec
from .line import Line, Run
from .ptys import Pty
from .servo import SimServo

MAX_WAIT_S = 0.02  # wake up at least this often to see a stop request
FLUSH_NS = 1_000_000_000  # the wire log is flushed this often
HANGUP_PAUSE_NS = 10_000_000  # after EIO (no program has the slave open), look again this much later
# Something due this long ago holds the wire instead: a reader sees the pause the log has. Within a
# pty's latency (sources/serial_port.py PTY_LATENCY_NS, 1 ms), so a reader's bounds hold for what is
# delivered late by less; large enough that a busy host's every hiccup does not cut a frame.
STALL_NS = 500_000


class WireLogError(Exception):
    """The wire log cannot be written (a full disk, an I/O error); str() is one line for the user."""


class Bus:
    def __init__(self, servos: Sequence[SimServo], *, baud: int = 115200, faults: FaultSpec | None = None,
                 seed: int | None = None, clock: Callable[[], int] = time.monotonic_ns, sniffers: int = 1,
                 wire_log: BinaryIO | None = None):
        rng = random.Random(seed)
        self._wire_log = None if wire_log is None else PcapngWriter(wire_log, ("bus",))
        self._wire_log_name = getattr(wire_log, "name", "the wire log")
        self._flushed_ns = clock()
        self._wall_ns = time.time_ns() - clock()  # the bus clock to the wall clock
        self.line = Line(servos, baud=baud, rng=random.Random(rng.getrandbits(64)),
                         faults=Faults(faults, random.Random(rng.getrandbits(64))) if faults else None)
        self.baud = baud
        self._clock = clock
        self.offset_ns = 0  # how long the wire was held so far: line time = clock() - offset_ns
        self.stalls = 0
        self.stalled_ns = 0
        self.master = Pty(baud)
        self.sniffers: list[Pty] = []
        try:
            for _ in range(sniffers):
                self.sniffers.append(Pty(baud))
        except BaseException:
            for pty in (self.master, *self.sniffers):
                pty.close()
            raise
        self.sniffer = self.sniffers[0]
        self.dropped = {"master": 0, **{sniffer_name(i): 0 for i in range(sniffers)}}  # bytes no reader took
        self.error: BaseException | None = None
        # Whether the bus thread got real-time priority: without it a busy host can hold it up between
        # its last look at the clock and a write, and the pty get bytes later than the wire log says.
        self.realtime = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._hangup: dict[int, int] = {}  # fd -> no reads before this time

    @property
    def servos(self) -> list[SimServo]:
        return self.line.servos

    # -- lifetime ----------------------------------------------------------
    def start(self) -> Bus:
        # Every dissector compiled now: the first command of a kind compiled in the bus thread
        # would hold the wire for milliseconds.
        for spec in REGISTRY.values():
            spec.parser  # noqa: B018  # the property compiles and keeps it
        self._thread = threading.Thread(target=self._run, name="servoshark-bus", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2)

    def close(self) -> None:
        self.stop()
        for pty in (self.master, *self.sniffers):
            pty.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the loop ----------------------------------------------------------
    def _run(self) -> None:
        try:
            self.realtime = wake_on_time()
            self._loop()
        except BaseException as e:  # reported by whoever watches the bus
            self.error = e

    def _loop(self) -> None:
        line = self.line
        master_fd = self.master.master_fd
        sniffers = [(pty.master_fd, sniffer_name(i)) for i, pty in enumerate(self.sniffers)]
        while not self._stop.is_set():
            clock_now = self._clock()
            due = self._next_due()
            timeout = MAX_WAIT_S
            if due is not None:
                timeout = min(timeout, max(0.0, (due - (clock_now - self.offset_ns)) / 1e9))
            fds = [fd for fd in (master_fd, *(fd for fd, _ in sniffers)) if self._hangup.get(fd, 0) <= clock_now]
            readable, _, _ = select.select(fds, [], [], timeout)
            # One line time for this turn: the master's bytes are read at it, and all due by it released.
            due = self._next_due()
            now = self._clock() - self.offset_ns if due is None else self._hold(due, due)
            if master_fd in readable:
                data = self._read(master_fd)
                if data:
                    line.from_master(data, now)
            for fd, _ in sniffers:
                if fd in readable:
                    self._read(fd)  # a sniffer is receive-only
            to_master, to_sniffer = line.tick(now)
            if to_master:
                self._release(master_fd, to_master, "master", now)
            if to_sniffer:
                offsets = [self._release(fd, to_sniffer, name, now) for fd, name in sniffers]
                self._log_wire(to_sniffer, offsets[0] if offsets else self.offset_ns)
            if self._wire_log is not None and clock_now - self._flushed_ns >= FLUSH_NS:
                self._flush_log(clock_now)

    def _flush_log(self, now: int) -> None:
        """Every second: a sim killed or hung leaves a wire log of all but its last second."""
        assert self._wire_log is not None
        try:
            self._wire_log.flush()
        except OSError as e:
            raise WireLogError(f"{self._wire_log_name}: cannot write: {e.strerror or e}") from None
        self._flushed_ns = now

    def _next_due(self) -> int | None:
        """The line time of the next thing due: a byte, a response, a receive timeout."""
        due = [t for t in (self.line.next_event_ns(), self.line.next_byte_ns()) if t is not None]
        return min(due) if due else None

    def _hold(self, due: int, now: int) -> int:
        """The line time now; when what was due at `due` would go out more than STALL_NS late, the
        wire was held: the offset grows so that it is `now` again (at most STALL_NS after `due`)."""
        line_now = self._clock() - self.offset_ns
        if line_now - due <= STALL_NS:
            return line_now
        self.offset_ns += line_now - now
        self.stalls += 1
        self.stalled_ns += line_now - now
        return now

    def _release(self, fd: int, runs: list[Run], name: str, now: int) -> int:
        """Write runs the line released at `now`, the wire held first if the host was slow since;
        the offset they went out at."""
        first_ns = runs[0][0] - (len(runs[0][1]) - 1) * self.line.char_ns
        self._hold(first_ns, now)
        self._write(fd, b"".join(data for _, data in runs), name)
        return self.offset_ns

    def _log_wire(self, runs: list[Run], offset_ns: int) -> None:
        # A packet per run, stamped as a reader stamps a read: when its last byte is in.
        if self._wire_log is not None:
            try:
                for end_ns, data in runs:
                    self._wire_log.packet(0, self._wall_ns + offset_ns + end_ns, data)
            except OSError as e:
                raise WireLogError(f"{self._wire_log_name}: cannot write: {e.strerror or e}") from None

    def _read(self, fd: int) -> bytes:
        chunks = []
        while True:
            try:
                data = os.read(fd, 65536)
            except BlockingIOError:
                break
            except OSError as e:
                if e.errno != errno.EIO:
                    raise
                # No program has the slave open (only when our own slave fd is gone).
                self._hangup[fd] = self._clock() + HANGUP_PAUSE_NS
                break
            if not data:
                break
            chunks.append(data)
        return b"".join(chunks)

    def _write(self, fd: int, data: bytes, name: str) -> None:
        try:
            n = os.write(fd, data)
        except BlockingIOError:
            n = 0
        except OSError as e:
            if e.errno not in (errno.EIO, errno.EAGAIN):
                raise
            n = 0
        self.dropped[name] += len(data) - n


def sniffer_name(i: int) -> str:
    """The i-th sniffer pty's name (from 0) in the banner and the summary: sniffer, sniffer 2, ..."""
    return "sniffer" if i == 0 else f"sniffer {i + 1}"
