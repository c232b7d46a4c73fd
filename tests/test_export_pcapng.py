"""`export --pcapng`: one packet per frame and junk run of the whole capture, as tshark reads it."""
import json
import shutil
import subprocess
from decimal import Decimal

import pytest

from conftest import one_error_line
from test_golden import NAMES

TSHARK = shutil.which("tshark")


def records(cli, capture):
    return [json.loads(x) for x in cli("decode", capture, "--format", "jsonl").stdout.splitlines()]


@pytest.mark.skipif(TSHARK is None, reason="tshark is not installed")
@pytest.mark.parametrize("name", NAMES)
def test_tshark_reads_one_packet_per_record_with_its_time_direction_and_findings(cli, tmp_path, name):
    out = tmp_path / "frames.pcapng"
    result = cli("export", f"captures/{name}", "--pcapng", str(out))
    assert result.returncode == 0, result.stderr
    got = subprocess.run([TSHARK, "-r", str(out), "-T", "fields", "-E", "separator=|", "-e", "frame.time_epoch",
                          "-e", "frame.packet_flags_direction", "-e", "frame.interface_name", "-e", "data.data",
                          "-e", "frame.comment"], capture_output=True, timeout=120)
    assert got.returncode == 0, got.stderr
    rows = [ln.split("|") for ln in got.stdout.decode().splitlines()]
    lines = records(cli, f"captures/{name}")
    recs = [r for r in lines if r["type"] != "finding"]
    assert len(rows) == len(recs)
    findings, current = {}, None  # a record's finding lines follow it
    for r in lines:
        if r["type"] == "finding":
            findings.setdefault(current, []).append(f"{r['severity']} {r['rule']}: {r['message']}")
        else:
            current = r["n"]
    for (epoch, direction, interface, data, comment), r in zip(rows, recs, strict=True):
        assert data.replace(":", "") == r["raw"]
        if r["t_end"] is None:  # a Simple Packet Block: no time, no options
            continue
        assert direction == {"command": "0x00000002", "response": "0x00000001"}.get(r.get("dir"), "")
        assert abs(Decimal(epoch) - Decimal(repr(r["t_end"]))) < Decimal("1e-6")
        assert interface == ("ttyUSB0" if name.endswith(".pcapng") else f"captures/{name}")  # the source's, kept
        assert comment == ",".join(findings.get(r["n"], []))  # tshark joins a packet's comments with commas


@pytest.mark.parametrize("name", NAMES)
def test_the_frames_read_back_as_decode_w_writes_them(cli, tmp_path, name):
    """The same packets as `decode -w` of every record: decoded again, the two are one."""
    out, w = tmp_path / "export.pcapng", tmp_path / "w.pcapng"
    assert cli("export", f"captures/{name}", "--pcapng", str(out)).returncode == 0
    assert cli("decode", f"captures/{name}", "-w", str(w)).returncode == 0
    again = records(cli, str(out))
    assert again == records(cli, str(w))
    assert [r["raw"] for r in again if r["type"] == "frame"] == [
        r["raw"] for r in records(cli, f"captures/{name}") if r["type"] == "frame"]


def test_mcap_and_pcapng_in_one_pass(cli, tmp_path):
    mcap, pcapng = tmp_path / "a.mcap", tmp_path / "a.pcapng"
    assert cli("export", "captures/noisy.bin", "--mcap", str(mcap), "--pcapng", str(pcapng)).returncode == 0
    assert records(cli, str(mcap)) == records(cli, "captures/noisy.bin")
    assert pcapng.read_bytes()[:4] == b"\x0a\x0d\x0d\x0a"


@pytest.mark.parametrize("flag", ["--pcapng", "--mcap"])
def test_a_full_disk_is_one_error_line(cli, flag):
    assert "/dev/full: cannot write: No space left on device" in one_error_line(
        cli("export", "captures/polling.pcapng", flag, "/dev/full"))


@pytest.mark.skipif(TSHARK is None, reason="tshark is not installed")
def test_the_captures_interfaces_are_kept(cli, tmp_path):
    from analyzer.model import Chunk
    from analyzer.sources.pcapng import PcapngWriter
    from dissectors import build

    tap = tmp_path / "tap.pcapng"
    t0 = 1_765_000_000_000_000_000
    with open(tap, "wb") as f:  # a tap: master TX on one port, servo TX on the other
        w = PcapngWriter(f, ["/dev/ttyUSB0", "/dev/ttyUSB1"])
        w.write(Chunk(t0, build("command", "ping", servo_id=1), 1))
        w.write(Chunk(t0 + 1_000_000, build("response", "ping", servo_id=1), 2))
    for how in (["export", str(tap), "--pcapng"], ["decode", str(tap), "-w"]):
        out = tmp_path / f"{how[0]}.pcapng"
        result = cli(*how, str(out))
        assert result.returncode == 0, result.stderr
        shown = subprocess.run([TSHARK, "-r", str(out), "-T", "fields", "-e", "frame.interface_name"],
                               capture_output=True, text=True, check=True).stdout.split()
        assert shown == ["/dev/ttyUSB0", "/dev/ttyUSB1"], how
    # one interface named as the source's
    out = tmp_path / "polling.pcapng"
    assert cli("export", "captures/polling.pcapng", "--pcapng", str(out)).returncode == 0
    names = subprocess.run([TSHARK, "-r", str(out), "-T", "fields", "-e", "frame.interface_name"],
                           capture_output=True, text=True, check=True).stdout.split()
    assert set(names) == {"ttyUSB0"}
