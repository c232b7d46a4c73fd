"""Timing you can trust, on a loaded host: a live capture's timing findings are all on the wire.

The virtual bus at 1 Mbaud with two CPU hogs beside it, a scripted master at 8 ms (compliant),
4, 3 and 1 ms. A live `decode` reads sniffer 1 and a live `check` sniffer 2 while the sim
writes its wire log, whose times are the bus's own (sim/bus.py: it stalls its wire rather than
deliver a byte late, and logs what it delivered when). Then, for each timing rule:
- every timing finding of the live decode and check is one the wire log has, on the same frames;
- the wire's violations the live decode and check did not find are no more than each counted
  undecided (bounds that straddle the limit); for the 3 ms master they find at least 80 % of them.
The numbers are printed (pytest -s) for the record.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
import time
from collections import Counter

import pytest

from analyzer import core
from analyzer.prompt import wake_on_time

from conftest import ROOT
from livebus import start, stop, wait_for_open
from test_sim import servoshark_sim
from test_soak import MASTER

BAUD = 1_000_000
SERVOS = (0, 1, 2)
HOG = "while True: pass"
# Of a 3 ms master's interval violations, those found for certain: the compiled core looks at the
# port every 0.25 ms; its pure-Python twin every 2 ms, so its bounds are wider (sources/serial_port.py).
KEEP = 0.8 if core.read_stamped is not core.py_read_stamped else 0.5


def realtime_allowed() -> bool:
    """Whether a thread may take real-time priority here (analyzer.prompt), tried in a thread of its own."""
    got: list[bool] = []
    t = threading.Thread(target=lambda: got.append(wake_on_time()))
    t.start()
    t.join()
    return got[0]


def records(jsonl: bytes) -> tuple[list[bytes], Counter[tuple[str, tuple[int, ...]]]]:
    """The frames' bytes in order, and the timing findings by (rule, frames)."""
    raws: list[bytes] = []
    found: Counter[tuple[str, tuple[int, ...]]] = Counter()
    for line in jsonl.splitlines():
        r = json.loads(line)
        if r["type"] in ("frame", "junk"):
            raws.append(bytes.fromhex(r["raw"]))
        elif r["rule"].startswith("timing."):
            found[(r["rule"], tuple(r["frames"]))] += 1
    return raws, found


def undecided(summary: str) -> dict[str, int]:
    """decode's summary line: rule -> cases undecided."""
    m = re.search(r"; undecided: (.*) \(bounds", summary)
    return {} if m is None else {rule: int(n) for rule, n in (c.split() for c in m.group(1).split(", "))}


def per_rule(found: Counter[tuple[str, tuple[int, ...]]]) -> Counter[str]:
    out: Counter[str] = Counter()
    for (rule, _), n in found.items():
        out[rule] += n
    return out


@pytest.mark.parametrize("interval_ms,seconds", [
    (8, 8), (4, 8), (3, 8), (1, 8),
    *(pytest.param(ms, 60, marks=pytest.mark.slow, id=f"{ms}ms-60s") for ms in (8, 4, 3, 1)),
])
def test_live_timing_findings_under_load_are_the_wires(tmp_path, cli, interval_ms, seconds):
    if not realtime_allowed():
        pytest.skip("the wire log is the bus's truth under load only at real-time priority, which this host "
                    "does not give (root, CAP_SYS_NICE or an rtprio limit)")
    wire_log = tmp_path / "wire.pcapng"
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(2)]
    try:
        with servoshark_sim(tmp_path, "--servos", ",".join(map(str, SERVOS)), "--baud", str(BAUD), "--seed", "3",
                            "--sniffers", "2", "--wire-log", str(wire_log), duration=seconds + 120) as sim:
            # Into a file: a pipe read only at the end would fill, and hold the decode back.
            live_file = open(tmp_path / "live.jsonl", "wb")  # noqa: SIM115  # closed below
            live = subprocess.Popen([sys.executable, "-m", "analyzer", "decode", sim.sniffer, "--baud", str(BAUD),
                                     "--format", "jsonl"], cwd=ROOT, stdout=live_file, stderr=subprocess.PIPE)
            chk = start("check", sim.info["sniffer 2"], "--baud", str(BAUD), "--format", "json")
            try:
                wait_for_open(live, sim.sniffer)
                wait_for_open(chk, sim.info["sniffer 2"])
                master = subprocess.run([sys.executable, "-c", MASTER, sim.master, str(BAUD), str(seconds),
                                         str(interval_ms), ",".join(map(str, SERVOS))],
                                        cwd=ROOT, capture_output=True, timeout=seconds + 60)
                assert master.returncode == 0, master.stderr.decode()
                time.sleep(1)  # the last answers reach the readers
            finally:
                _, live_err = stop(live, timeout=60)
                live_file.close()
                chk_out, chk_err = stop(chk, timeout=60)
                live_out = (tmp_path / "live.jsonl").read_bytes()
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    wire_raws, on_wire = records(cli("decode", str(wire_log), "--baud", str(BAUD), "--format", "jsonl").stdout)
    live_raws, found = records(live_out)
    assert live_raws == wire_raws and len(wire_raws) > seconds * 100  # every frame of the bus, in order
    summary = live_err.decode().splitlines()[-1]
    left = undecided(summary)

    report = json.loads(chk_out)
    assert report["frames"] == len(wire_raws)  # sniffer 2 saw the same bus, numbered the same
    checked_found = Counter((f["rule"], tuple(f["frames"])) for f in report["findings"]
                            if f["rule"].startswith("timing."))
    false = (found - on_wire) + (checked_found - on_wire)
    wire_n, found_n, checked = per_rule(on_wire), per_rule(found & on_wire), per_rule(checked_found)
    check_undecided = {r: u["count"] for r, u in report["undecided"].items()}
    print(f"\n{interval_ms} ms master, {seconds} s, 1 Mbaud, two CPU hogs: {len(wire_raws)} frames; per rule "
          "(wire / live decode found / undecided / live check found, undecided): " + "; ".join(
              f"{rule} {wire_n[rule]} / {found_n[rule]} / {left.get(rule, 0)} / {checked[rule]}, "
              f"{check_undecided.get(rule, 0)}"
              for rule in sorted(set(wire_n) | set(left) | set(checked) | set(check_undecided))))
    assert not false, f"live timing findings the wire log does not have: {dict(false)}"
    for rule, n in wire_n.items():  # what was not found was not decidable
        assert n - found_n[rule] <= left.get(rule, 0), (rule, n, found_n[rule], left)
        assert n - checked[rule] <= check_undecided.get(rule, 0), (rule, n, checked[rule], check_undecided)
    if interval_ms == 3:
        for got in (found_n, checked):
            assert got["timing.command_interval"] >= KEEP * wire_n["timing.command_interval"] > 0, (got, wire_n)
