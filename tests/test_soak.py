"""The soak: the virtual bus at 1 Mbaud, as busy as section 1.3 lets a master make it,
recorded and checked live at the same time.

`servoshark sim` carries every byte to two sniffer ptys and writes its own wire log;
a scripted master (its own process) polls three servos with a command every 5 ms,
the shortest interval the document recommends, each answered before the next.
`record` reads one sniffer, a live `check` the other. Then:
- the recording holds exactly the bytes of the wire log, and the sim dropped none;
- check saw every frame of the wire, and found what check finds in the wire log, which has
  the bus's own times (this master breaks no rule of its own);
- the resident memory of record and check, sampled after a warm-up, stays within 10 %.

The 30 s run is in the default run; the 10-minute one is marked slow: `python -m pytest -m slow`.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from analyzer.sources import open_capture

from conftest import ROOT
from livebus import start, stop, wait_for_open
from test_sim import servoshark_sim

BAUD = 1_000_000
SERVOS = (0, 1, 2)
INTERVAL_MS = 5  # section 1.3: 5-10 ms between commands; the master keeps to the lower bound (as fast as allowed)
RSS_SLACK = 0.10
TICKS = os.sysconf("SC_CLK_TCK")

# The scripted master of the sim, in a process of its own so that it starts once both
# readers have their sniffer open (the sim's --master would start at once).
MASTER = """
import json, sys, time
from analyzer.sim.master import ScriptedMaster
port, baud, seconds, interval_ms, servos = sys.argv[1:]
m = ScriptedMaster(port, "polling", [int(s) for s in servos.split(",")], baud=int(baud),
                   interval_ns=int(interval_ms) * 1_000_000).start()
time.sleep(float(seconds))
m.stop()
print(json.dumps({"commands": m.commands, "responses": m.responses, "missing": m.missing,
                  "error": None if m.error is None else repr(m.error)}))
"""


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError(f"no VmRSS for process {pid}")


def cpu_s(pid: int) -> float:
    """User and system time the process has used so far."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    fields = stat[stat.rindex(")") + 2:].split()  # after the command name, which may hold spaces
    return (int(fields[11]) + int(fields[12])) / TICKS


def findings(report: str) -> dict[str, tuple[str, int, str]]:
    """check's text report: rule id -> (severity, count, its first message)."""
    out = {}
    lines = report.splitlines()
    for i, line in enumerate(lines):
        m = re.match(r"(error|warning|info)\s+(\S+)\s+x(\d+)\s", line)
        if m:
            out[m.group(2)] = (m.group(1), int(m.group(3)), lines[i + 1].strip())
    return out


def counts(found: dict[str, tuple[str, int, str]], *, timing: bool = True) -> dict[str, int]:
    """rule id -> count, the timing rules left out unless `timing`."""
    return {rule: n for rule, (_, n, _) in found.items() if timing or not rule.startswith("timing.")}


def wait_until_quiet(path: Path, quiet_s: float = 2.5, limit_s: float = 60) -> None:
    """Until the file has not grown for quiet_s (record flushes every second): it has read the last bytes."""
    end = time.monotonic() + limit_s
    size, since = -1, time.monotonic()
    while time.monotonic() < end:
        now_size = path.stat().st_size
        if now_size != size:
            size, since = now_size, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return
        time.sleep(0.25)
    raise AssertionError(f"{path} still grows {limit_s} s after the master stopped")


@pytest.mark.parametrize("seconds", [pytest.param(30, id="30s"),
                                     pytest.param(600, id="10min", marks=pytest.mark.slow)])
def test_soak_record_and_live_check_lose_nothing_and_stay_flat(tmp_path, cli, seconds):
    wire_log, recording = tmp_path / "wire.pcapng", tmp_path / "soak.pcapng"
    # The long run's warm-up covers the first fill of the dissectors' cache (8192 frames, about
    # two minutes of this traffic; full, it is emptied and filled again): a sawtooth, not a leak.
    warmup_s = seconds / 3 if seconds <= 60 else 180
    step_s = min(5.0, seconds / 60)
    with servoshark_sim(tmp_path, "--servos", ",".join(map(str, SERVOS)), "--baud", str(BAUD), "--seed", "1",
                        "--sniffers", "2", "--wire-log", str(wire_log), duration=seconds + 300) as sim:
        sniffer2 = sim.info["sniffer 2"]
        rec = start("record", sim.sniffer, "--baud", str(BAUD), "-o", str(recording))
        chk = start("check", sniffer2, "--baud", str(BAUD))
        master = None
        try:
            wait_for_open(rec, sim.sniffer)
            wait_for_open(chk, sniffer2)
            master = subprocess.Popen([sys.executable, "-c", MASTER, sim.master, str(BAUD), str(seconds),
                                       str(INTERVAL_MS), ",".join(map(str, SERVOS))],
                                      cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            t0 = time.monotonic()
            procs = {"sim": sim.proc, "master": master, "record": rec, "check": chk}
            rss: dict[str, list[int]] = {"record": [], "check": []}
            cpu0: dict[str, tuple[float, float]] = {}  # name -> (CPU s, wall s) after the warm-up
            cpu1: dict[str, tuple[float, float]] = {}  # ... at the last sample
            while master.poll() is None:
                time.sleep(step_s)
                for name in ("record", "check", "sim"):
                    proc = procs[name]
                    assert proc.poll() is None, f"{name} exited during the soak: {proc.stderr.read().decode()}"
                if time.monotonic() - t0 < warmup_s:
                    continue
                try:
                    now = {name: (cpu_s(p.pid), time.monotonic()) for name, p in procs.items()}
                    kb = {name: rss_kb(procs[name].pid) for name in rss}
                except FileNotFoundError:  # the master has just ended
                    break
                cpu0 = cpu0 or now
                cpu1 = now
                for name, v in kb.items():
                    rss[name].append(v)
            out, err = master.communicate(timeout=30)
            assert master.returncode == 0, err.decode()
            wait_until_quiet(recording)
        finally:
            if master is not None and master.poll() is None:
                master.kill()
                master.wait()
            _, rec_err = stop(rec, signal.SIGINT)
            chk_out, chk_err = stop(chk, signal.SIGINT)
        sim.proc.send_signal(signal.SIGTERM)
        _, sim_err = sim.proc.communicate(timeout=10)
    cpu = {name: (cpu1[name][0] - cpu0[name][0]) / (cpu1[name][1] - cpu0[name][1]) * 100 for name in cpu1}
    # On a busy machine an answer can reach the master after its 100 ms timeout ("missing" to
    # it); the wire below is what counts.
    summary = json.loads(out)
    assert summary["error"] is None, summary
    assert rec.returncode == 0, rec_err.decode()
    assert sim.proc.returncode == 0, sim_err.decode()
    assert "not read" not in sim_err.decode(), sim_err.decode()  # the bus dropped nothing at either sniffer

    # Zero bytes lost: the recording is the wire, byte for byte.
    wire = b"".join(c.data for c in open_capture(str(wire_log)).chunks)
    recorded = b"".join(c.data for c in open_capture(str(recording)).chunks)
    assert len(wire) > 20 * seconds * len(SERVOS)  # the bus was busy
    assert len(recorded) == len(wire) and recorded == wire

    # The live check saw every frame the wire carried, and found what the wire had: the wire
    # log has the bus's own times, so its findings are what the master provoked (and the
    # host's scheduling of the master and the bus, a few on a busy machine).
    wire_report = cli("check", str(wire_log), "--baud", str(BAUD)).stdout.decode()
    wire_frames = int(re.search(r": (\d+) frames", wire_report).group(1))
    report = chk_out.decode()
    assert f": {wire_frames} frames, 0 junk bytes, timing estimated" in report.splitlines()[0], report
    assert wire_frames == 2 * summary["commands"]  # every command answered, nothing else on the wire
    fired, on_wire = findings(report), findings(wire_report)
    print(f"\nsoak {seconds} s at {BAUD} baud: {len(wire)} bytes, {wire_frames} frames, "
          f"{summary['commands']} commands ({summary['missing']} answers later than the master's timeout); "
          + "; ".join(f"{n} RSS {v[0]} -> {v[-1]} kB (min {min(v)}, max {max(v)})" for n, v in rss.items())
          + "; CPU " + ", ".join(f"{n} {c:.1f} %" for n, c in cpu.items())
          + f"; live check: {fired or 'nothing'}; the wire log: {on_wire or 'nothing'}; live undecided: "
          + ("; ".join(line.strip() for line in report.splitlines() if " undecided: " in line) or "none"))

    # Memory: flat after the warm-up.
    for name, samples in rss.items():
        assert len(samples) >= 3, samples
        assert max(samples) <= min(samples) * (1 + RSS_SLACK), (name, samples)

    # Every finding about the protocol is the master's, and every timing finding is one the wire has:
    # live times are bounds, and a rule decides only beyond them (tests/test_timing_load.py matches
    # them one by one).
    assert counts(fired, timing=False) == counts(on_wire, timing=False), f"live: {fired}; on the wire: {on_wire}"
    wire_timing = counts(on_wire)
    assert all(n <= wire_timing.get(rule, 0) for rule, n in counts(fired).items() if rule.startswith("timing.")), \
        f"live: {fired}; on the wire: {on_wire}"
    assert chk.returncode == (1 if any(sev == "error" for sev, _, _ in fired.values()) else 0), chk_err.decode()
