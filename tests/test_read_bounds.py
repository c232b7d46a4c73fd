"""The bounds a live read puts on its bytes' times, against bytes written at known times.

A byte written between `before` and `after` (both stamped by the writer) reached the port in
that span, so a sound chunk has its first byte's earliest time no later than that byte's
`after`, and its `t_ns` no earlier than its last byte's `before`.
"""
import os
import random
import re
import socket
import socketserver
import sys
import threading
import time

import pytest

from analyzer.sources import serial_port
from dissectors import build

from conftest import one_error_line
from livebus import pty

MS = 1_000_000
# Pauses between writes, in µs: bytes back to back, shorter and longer than the reader's look at
# the port (POLL_S), and a silence long enough for many looks to find it empty.
PAUSES_US = [0, 0, 0, 20, 100, 300, 700, 1500, 4000, 25_000]


def _paced(seed: int, n: int) -> list[tuple[bytes, int]]:
    """`n` writes of 1 to 5 bytes, each with the pause before it (ns)."""
    rng = random.Random(seed)
    return [(bytes(rng.randrange(256) for _ in range(rng.randint(1, 5))), rng.choice(PAUSES_US) * 1000)
            for _ in range(n)]


def _check(chunks, writes, live, *, after_each_read: bool = True) -> None:
    """Every chunk's bounds hold its bytes' write times; `writes` is per byte (before, after) in monotonic ns.

    With `after_each_read`, each chunk's `prev_ns` is also at least the start of the read before it."""
    wall = live.wall_ns
    at = 0
    for k, c in enumerate(chunks):
        first, last = at, at + len(c.data) - 1
        assert c.prev_ns is not None
        assert c.prev_ns - c.latency_ns <= wall(writes[first][1]), (k, c, wall(writes[first][1]) - c.prev_ns)
        assert c.t_ns >= wall(writes[last][0]), (k, c)
        assert c.prev_ns < c.t_ns
        if k and after_each_read:
            # the look before it is at least the previous read, begun once that one's first byte was there
            assert c.prev_ns >= wall(writes[at - len(chunks[k - 1].data)][0]), k
        at = last + 1
    assert at == len(writes)


def test_each_read_of_a_pty_bounds_its_bytes_between_their_writes():
    with pty() as p:
        live = serial_port.LiveCapture([p.path], 115200)
        assert live.latency_ns == [serial_port.PTY_LATENCY_NS]
        plan = _paced(5, 300)
        writes: list[tuple[int, int]] = []

        def writer() -> None:
            time.sleep(0.05)  # the reader is looking by then
            for data, pause in plan:
                time.sleep(pause / 1e9)  # not a busy wait: it would hold up the kernel's hand-over too
                before = time.monotonic_ns()
                os.write(p.master, data)
                after = time.monotonic_ns()
                writes.extend([(before, after)] * len(data))

        sender = threading.Thread(target=writer)
        sender.start()
        total = sum(len(d) for d, _ in plan)
        chunks, got = [], 0
        for c in live.chunks(30):
            if c.data:
                chunks.append(c)
                got += len(c.data)
                if got == total:
                    break
        live.close()
        sender.join()
    assert b"".join(c.data for c in chunks) == b"".join(d for d, _ in plan)
    assert all(c.latency_ns == serial_port.PTY_LATENCY_NS for c in chunks)
    assert len(chunks) > 10  # the pauses part them into many reads
    _check(chunks, writes, live)


class _Paced(socketserver.BaseRequestHandler):
    """Sends its server's plan, stamping each send, then closes."""

    def handle(self) -> None:
        self.request.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        for data, pause in self.server.plan:  # type: ignore[attr-defined]
            time.sleep(pause / 1e9)
            before = time.monotonic_ns()
            self.request.sendall(data)
            after = time.monotonic_ns()
            self.server.writes.extend([(before, after)] * len(data))  # type: ignore[attr-defined]


def _server(plan) -> socketserver.TCPServer:
    server = socketserver.TCPServer(("127.0.0.1", 0), _Paced)
    server.plan, server.writes = plan, []  # type: ignore[attr-defined]
    threading.Thread(target=server.handle_request, daemon=True).start()
    return server


def test_a_socket_read_a_byte_at_a_time_keeps_its_bounds_and_ends_when_the_server_closes():
    # pyserial's socket:// reads one byte at a time however many wait: the bytes of one send
    # after the first must not be bounded by the reads of the ones before them, which take
    # longer than the latency allowed for the kernel's own hand-over (as on a pty).
    plan = [(b"\x12\x4c" + bytes(range(256)) * 2, 0), *_paced(9, 60)]
    server = _server(plan)
    url = f"socket://127.0.0.1:{server.server_address[1]}"
    try:
        live = serial_port.LiveCapture([url], 115200, latency_ns=serial_port.PTY_LATENCY_NS)
        assert live.latency_ns == [serial_port.PTY_LATENCY_NS]
        chunks = [c for c in live.chunks(30) if c.data]
    finally:
        server.server_close()
    assert live.lost is None and live.ended == f"{url}: the server closed the connection"
    assert b"".join(c.data for c in chunks) == b"".join(d for d, _ in plan)  # the first send too
    _check(chunks, server.writes, live, after_each_read=False)
    assert len({c.prev_ns for c in chunks}) > 1  # a read that waited in a pause, and found none, moves it on


def test_a_url_has_the_latency_of_an_unknown_port_unless_given():
    server = _server([])
    url = f"socket://127.0.0.1:{server.server_address[1]}"
    try:
        live = serial_port.LiveCapture([url], 115200)
        live.close()
    finally:
        server.server_close()
    assert live.latency_ns == [16 * MS]


def test_decode_of_a_socket_whose_server_closes_shows_what_came_and_exits_0(cli):
    frame = build("command", "ping", servo_id=1)
    server = _server([(frame, 0)])
    url = f"socket://127.0.0.1:{server.server_address[1]}"
    try:
        result = cli("decode", url, "--duration", "20")
    finally:
        server.server_close()
    err = result.stderr.decode()
    assert result.returncode == 0, err
    frames = result.stdout.decode().splitlines()
    assert len(frames) == 1 and re.search(r"\bcmd +1 +ping\b", frames[0]), frames  # sent on connect, kept
    assert f"servoshark: {url}: the server closed the connection" in err.splitlines()
    assert "error" not in err


def _sysfs(root, name: str, device: str | None, latency_timer: str | None = None):
    """A fake /sys with the tty `name`, its device at `device` (under devices/), and an FTDI latency_timer."""
    tty = root / "class/tty" / name
    tty.mkdir(parents=True)
    if device is not None:
        (root / "devices" / device).mkdir(parents=True)
        (tty / "device").symlink_to(root / "devices" / device)
    if latency_timer is not None:
        usb_serial = root / "bus/usb-serial/devices" / name
        usb_serial.mkdir(parents=True)
        (usb_serial / "latency_timer").write_text(latency_timer)
    return root


@pytest.mark.parametrize(("name", "device", "timer", "expect_ms"), [
    ("ttyUSB0", "pci0000:00/0000:00:14.0/usb1/1-2/1-2:1.0/ttyUSB0", "16\n", 17),  # FTDI: latency_timer + 1 ms
    ("ttyUSB1", "pci0000:00/0000:00:14.0/usb1/1-3/1-3:1.0/ttyUSB1", "1\n", 2),
    ("ttyUSB2", "pci0000:00/0000:00:14.0/usb1/1-4/1-4:1.0/ttyUSB2", None, 16),  # CH340, CP210x: no latency_timer
    ("ttyACM0", "pci0000:00/0000:00:14.0/usb3/3-1/3-1:1.0", None, 16),  # cdc_acm
    ("ttyS0", "pnp0/00:01", None, 1),  # a native UART
    ("ttyAMA0", "platform/fe201000.serial", None, 1),
    ("ttyp0", None, None, 1),  # a BSD-style pty: a tty of no device
])
def test_default_latency_by_the_kind_of_port(tmp_path, name, device, timer, expect_ms):
    sysfs = _sysfs(tmp_path, name, device, timer)
    # a path of that name that is nothing on this machine (its /dev may have a link of the name)
    assert serial_port.default_latency_ns(str(tmp_path / "dev" / name), sysfs) == expect_ms * MS


def test_default_latency_of_a_pty_a_url_and_a_port_sysfs_does_not_know(tmp_path):
    with pty() as p:
        assert serial_port.default_latency_ns(p.path, tmp_path) == serial_port.PTY_LATENCY_NS
    assert serial_port.default_latency_ns("socket://127.0.0.1:5000", tmp_path) == 16 * MS
    assert serial_port.default_latency_ns("rfc2217://host:2217", tmp_path) == 16 * MS
    assert serial_port.default_latency_ns("/dev/cu.usbserial-1410", tmp_path) == 16 * MS


def test_latency_option_sets_the_ports_latency():
    from analyzer.cli import build_parser

    parser = build_parser()
    for argv in (["decode", "x"], ["check", "x"], ["stats", "x"], ["view", "x"], ["export", "x", "--mcap", "o"],
                 ["diff", "x", "y"], ["record", "x", "-o", "o.pcapng"]):
        assert parser.parse_args([*argv, "--latency", "2ms"]).latency == 2 * MS, argv
        assert parser.parse_args([*argv, "--latency", "0"]).latency == 0
        assert parser.parse_args(argv).latency is None
    with pty() as p:
        live = serial_port.LiveCapture([p.path], 115200, latency_ns=2 * MS)
        live.close()
    assert live.latency_ns == [2 * MS]


@pytest.mark.parametrize("value", ["-1ms", "2 parsecs", "5s", "nan"])
def test_a_bad_latency_is_one_usage_error(cli, value):
    line = one_error_line(cli("decode", "captures/polling.pcapng", "--latency", value))
    assert "--latency" in line


def test_the_switch_interval_is_lowered_while_any_capture_runs_and_put_back_after_the_last():
    before = sys.getswitchinterval()
    with pty() as a, pty() as b:
        first = serial_port.LiveCapture([a.path], 115200)
        assert sys.getswitchinterval() <= serial_port.SWITCH_INTERVAL_S < before
        second = serial_port.LiveCapture([b.path], 115200)
        first.close()
        first.close()  # closed again by its chunks' end: once is counted
        assert sys.getswitchinterval() <= serial_port.SWITCH_INTERVAL_S
        second.close()
    assert sys.getswitchinterval() == before
