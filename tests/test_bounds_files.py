"""Bounds survive the files (DESIGN "Byte times"): a recording's reads keep the look before each
and the adapter's latency, an export keeps each frame's bounds, and MCAP keeps its reads', so a
check of any of them is the check of the original, and `diff` finds them equal, times included."""
from __future__ import annotations

import json
import random

import pytest

from analyzer.model import Chunk
from analyzer.options import MS, char_ns
from analyzer.sources.pcapng import PcapngWriter
from analyzer.synth import polling

CHAR = char_ns(115200)


def recording(path, seed: int = 5) -> None:
    """A polling master's wire, read as a busy host reads a serial port: each read stamped up to
    1 ms after its last byte, knowing the look before it; some frames split over two reads."""
    rng = random.Random(seed)
    stamp = prev = None
    with open(path, "wb") as f:
        w = PcapngWriter(f, ["ttyUSB0"])
        for c in polling(cycles=30, interval_ns=4 * MS):
            assert c.t_ns is not None
            cut = rng.randrange(1, len(c.data)) if rng.random() < 0.3 else len(c.data)
            for part, last in ((c.data[:cut], c.t_ns - (len(c.data) - cut) * CHAR), (c.data[cut:], c.t_ns)):
                if not part:
                    continue
                stamp = max(last + rng.randrange(0, MS), stamp or 0)
                look = last - len(part) * CHAR - rng.randrange(0, MS) if prev is None else prev
                w.write(Chunk(stamp, part, prev_ns=min(look, last - (len(part) - 1) * CHAR), latency_ns=MS // 5))
                prev = stamp


def check(cli, path) -> dict:
    doc = json.loads(cli("check", str(path), "--format", "json").stdout)
    doc.pop("capture")
    return doc


@pytest.fixture
def original(tmp_path):
    path = tmp_path / "rec.pcapng"
    recording(path)
    return path


def test_a_recording_is_read_with_its_bounds(cli, original):
    doc = check(cli, original)
    assert doc["timing"] == "estimated" and doc["timing_bounds"]["max_s"] > 0
    assert doc["undecided"]  # some of its cases straddle a limit
    assert any(f["rule"] == "timing.command_interval" for f in doc["findings"])  # 4 ms: some certain


@pytest.mark.parametrize("fmt", ["pcapng", "mcap"])
def test_an_export_checks_as_its_original_and_diffs_equal_with_times(cli, original, tmp_path, fmt):
    out = tmp_path / f"export.{fmt}"
    result = cli("export", str(original), f"--{fmt}", str(out))
    assert result.returncode == 0, result.stderr
    assert check(cli, out) == check(cli, original)
    diff = cli("diff", str(original), str(out))
    assert diff.returncode == 0, diff.stdout.decode()
    # and the records themselves, times and bounds, are the original's
    assert cli("decode", str(out), "--format", "jsonl").stdout == cli("decode", str(original), "--format",
                                                                         "jsonl").stdout


def test_decode_w_keeps_the_bounds_too(cli, original, tmp_path):
    out = tmp_path / "w.pcapng"
    assert cli("decode", str(original), "-w", str(out), "-q").returncode == 0
    assert check(cli, out) == check(cli, original)


def test_latency_given_for_a_recording_replaces_the_one_it_kept(cli, original):
    wide = check(cli, original) | {}
    wider = json.loads(cli("check", str(original), "--format", "json", "--latency", "20ms").stdout)
    assert wider["timing_bounds"]["max_s"] > wide["timing_bounds"]["max_s"]
    assert sum(u["count"] for u in wider["undecided"].values()) > sum(u["count"] for u in wide["undecided"].values())
