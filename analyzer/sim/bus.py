"""The virtual bus: two pseudo-terminals joined by a Line of simulated servos.

- master pty: a serial program (an SDK, a PLC simulator, a scripted master)
  opens its path, writes commands and reads the servos' responses;
- sniffer pty: a passive reader (`servoshark record`, `decode`, the TUI) sees
  every byte of the bus, both directions, in bus order, at the line's pace.
  Anything written into it is read and thrown away.

One thread moves bytes between the ptys and the Line: it waits on the master
side with select(), reads what the client wrote, and writes what is due.
Each byte is released at its wire time (when its last bit is sent); when the
thread wakes late, everything due goes out in one write. A reader that does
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

from .faults import Faults, FaultSpec
from .line import Line
from .ptys import Pty
from .servo import SimServo

MAX_WAIT_S = 0.02  # wake up at least this often to see a stop request
HANGUP_PAUSE_NS = 10_000_000  # after EIO (no program has the slave open), look again this much later


class Bus:
    def __init__(self, servos: Sequence[SimServo], *, baud: int = 115200, faults: FaultSpec | None = None,
                 seed: int | None = None, clock: Callable[[], int] = time.monotonic_ns):
        rng = random.Random(seed)
        self.line = Line(servos, baud=baud, rng=random.Random(rng.getrandbits(64)),
                         faults=Faults(faults, random.Random(rng.getrandbits(64))) if faults else None)
        self.baud = baud
        self._clock = clock
        self.master = Pty(baud)
        try:
            self.sniffer = Pty(baud)
        except BaseException:
            self.master.close()
            raise
        self.dropped = {"master": 0, "sniffer": 0}  # bytes no reader took
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._hangup: dict[int, int] = {}  # fd -> no reads before this time

    @property
    def servos(self) -> list[SimServo]:
        return self.line.servos

    # -- lifetime ----------------------------------------------------------
    def start(self) -> Bus:
        self._thread = threading.Thread(target=self._run, name="servoshark-bus", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2)

    def close(self) -> None:
        self.stop()
        self.master.close()
        self.sniffer.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the loop ----------------------------------------------------------
    def _run(self) -> None:
        try:
            self._loop()
        except BaseException as e:  # reported by whoever watches the bus
            self.error = e

    def _loop(self) -> None:
        line, clock = self.line, self._clock
        master_fd, sniffer_fd = self.master.master_fd, self.sniffer.master_fd
        while not self._stop.is_set():
            now = clock()
            due = [t for t in (line.next_event_ns(), line.next_byte_ns()) if t is not None]
            timeout = MAX_WAIT_S
            if due:
                timeout = min(timeout, max(0.0, (min(due) - now) / 1e9))
            fds = [fd for fd in (master_fd, sniffer_fd) if self._hangup.get(fd, 0) <= now]
            readable, _, _ = select.select(fds, [], [], timeout)
            if master_fd in readable:
                data = self._read(master_fd)
                if data:
                    line.from_master(data, clock())
            if sniffer_fd in readable:
                self._read(sniffer_fd)  # the sniffer is receive-only
            to_master, to_sniffer = line.tick(clock())
            if to_master:
                self._write(master_fd, to_master, "master")
            if to_sniffer:
                self._write(sniffer_fd, to_sniffer, "sniffer")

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
