"""`servoshark stats`: every number checked against one computed here from `decode --format jsonl`."""
import json
import random
import statistics
from collections import Counter
from itertools import pairwise

import pytest

from analyzer.model import Chunk
from analyzer.output.stats import percentile
from analyzer.pipeline import char_ns
from analyzer.sources.pcapng import PcapngWriter
from dissectors import build

from test_check_cli import decoded_records
from test_cli import one_error_line

BAUD = 115200
NOISY = "captures/noisy.bin"
POLLING = "captures/polling.pcapng"


def run_json(cli, capture: str, *extra: str) -> dict:
    result = cli("stats", capture, "--format", "json", *extra)
    assert result.returncode == 0, result.stderr
    assert result.stderr == b""
    return json.loads(result.stdout)


def quantiles(values: list[float]) -> dict:
    """min, median, p99, max by the standard library (inclusive: numpy's linear method)."""
    return {"count": len(values), "min_s": min(values), "median_s": statistics.median(values),
            "p99_s": statistics.quantiles(values, n=100, method="inclusive")[98], "max_s": max(values)}


def assert_distribution(summary: dict, values: list[float], abs_s: float) -> None:
    expect = quantiles(values)
    assert summary["count"] == expect["count"]
    for key in ("min_s", "median_s", "p99_s", "max_s"):
        assert summary[key] == pytest.approx(expect[key], abs=abs_s), key
    bins = summary["histogram"]
    assert bins[0]["count"] and bins[-1]["count"]
    assert all(a["to_s"] == b["from_s"] for a, b in pairwise(bins))
    assert [b["count"] for b in bins] == [
        sum((b["from_s"] is None or v >= b["from_s"]) and (b["to_s"] is None or v < b["to_s"]) for v in values)
        for b in bins]


def independent(records: list[dict], baud: int = BAUD) -> dict:
    frames = [r for r in records if r["type"] == "frame"]
    wire = [r for r in records if r["type"] != "finding"]
    commands = [r for r in frames if r["dir"] == "command"]
    times = [r["t"] for r in wire if r["t"] is not None]
    byte_count = sum(len(r["raw"]) // 2 for r in wire)
    out = {
        "per_command": Counter((r["cmd"], r["dir"]) for r in frames),
        "per_servo": Counter((r["servo"], r["dir"]) for r in frames),
        "findings": Counter((r["rule"], r["severity"]) for r in records if r["type"] == "finding"),
        "latency": [r["latency_s"] for r in frames if r["request_in"] is not None and r["latency_s"] is not None],
        "interval": [b["t"] - a["t"] for a, b in pairwise(commands) if a["t"] is not None],
        "bytes": byte_count,
        "load": None,
    }
    if times:
        # From the first byte's start to the last one's end: the stamps span one character less.
        duration = max(r["t_end"] for r in wire) - min(times) + 10 / baud
        out["duration"] = duration
        out["load"] = 100 * byte_count * 10 / (duration * baud)
    return out


def assert_counts(doc: dict, expect: dict) -> None:
    assert {(c["cmd"], d): c[d + "s"] for c in doc["commands"] for d in ("command", "response")
            if c[d + "s"]} == dict(expect["per_command"])
    assert {(s["servo"], d): s[d + "s"] for s in doc["servos"] for d in ("command", "response")
            if s[d + "s"]} == dict(expect["per_servo"])
    assert {(f["rule"], f["severity"]): f["count"] for f in doc["findings"]} == dict(expect["findings"])
    assert doc["bytes"] == expect["bytes"]


@pytest.fixture
def jittery(tmp_path):
    """A master pinging servos 1-4 at random intervals, each answering after a random turnaround."""
    rng = random.Random(7)
    ch = char_ns(BAUD)
    path = tmp_path / "jittery.pcapng"
    t = 1_765_000_000_000_000_000
    with open(path, "wb") as f:
        w = PcapngWriter(f)
        for i in range(300):
            servo = 1 + i % 4
            cmd, resp = build("command", "ping", servo_id=servo), build("response", "ping", servo_id=servo)
            end = t + (len(cmd) - 1) * ch
            w.write(Chunk(end, cmd))
            if i % 10 != 3:  # some go unanswered
                w.write(Chunk(end + rng.randint(50_000, 3_000_000) + len(resp) * ch, resp))
            t += rng.randint(5_000_000, 40_000_000) if i % 50 else 2_000_000_000  # an idle pause now and then
    return str(path)


def test_polling_numbers_match_the_decode(cli):
    doc = run_json(cli, POLLING)
    expect = independent(decoded_records(cli, POLLING))
    assert doc["timing"] == "exact" and doc["baud"] == BAUD
    assert (doc["frames"], doc["junk_bytes"]) == (60, 0)
    assert_counts(doc, expect)
    assert {(c["cmd"], c["commands"], c["responses"]) for c in doc["commands"]} == {
        ("data_monitor", 15, 15), ("read_position", 15, 15)}
    assert [(s["servo"], s["commands"], s["responses"]) for s in doc["servos"]] == [(0, 10, 10), (1, 10, 10),
                                                                                       (2, 10, 10)]
    assert_distribution(doc["latency"], expect["latency"], abs_s=1e-9)
    # jsonl times are float seconds since the epoch: good to a few hundred ns.
    assert_distribution(doc["interval"], expect["interval"], abs_s=1e-6)
    load = doc["bus_load"]
    assert load["bytes"] == expect["bytes"] == 615 and load["baud"] == BAUD
    assert load["duration_s"] == pytest.approx(expect["duration"], abs=1e-6)
    assert load["percent"] == pytest.approx(expect["load"], rel=1e-5)


def test_percentiles_are_exact_on_an_uneven_bus(cli, jittery):
    doc = run_json(cli, jittery)
    expect = independent(decoded_records(cli, jittery))
    assert_counts(doc, expect)
    assert len(expect["latency"]) == 270 and len(set(expect["latency"])) > 200
    assert_distribution(doc["latency"], expect["latency"], abs_s=1e-9)
    assert_distribution(doc["interval"], expect["interval"], abs_s=1e-6)
    assert doc["interval"]["max_s"] == pytest.approx(2.0, abs=1e-6)
    assert doc["bus_load"]["percent"] == pytest.approx(expect["load"], rel=1e-5)
    assert ("resp.missing", "warning") in expect["findings"]


def test_noisy_has_no_times(cli):
    doc = run_json(cli, NOISY)
    expect = independent(decoded_records(cli, NOISY))
    assert_counts(doc, expect)
    assert doc["timing"] == "none"
    assert doc["latency"] is None and doc["interval"] is None and doc["bus_load"] is None
    assert doc["duration_s"] is None
    assert (doc["frames"], doc["junk_bytes"], doc["bytes"]) == (13, 4, 119)
    text = cli("stats", NOISY).stdout.decode()
    for title in ("response latency", "command interval (start to start)", "bus load"):
        assert f"{title}\n  no times\n" in text


def test_text_shows_the_json_numbers(cli):
    doc = run_json(cli, POLLING)
    result = cli("stats", POLLING)
    assert result.returncode == 0
    text = result.stdout.decode()
    lat = doc["latency"]
    assert (f"  count {lat['count']}  min {lat['min_s'] * 1e3:.3f} ms  median {lat['median_s'] * 1e3:.3f} ms  "
            f"p99 {lat['p99_s'] * 1e3:.3f} ms  max {lat['max_s'] * 1e3:.3f} ms") in text
    load = doc["bus_load"]
    assert f"  {load['percent']:.2f}% of {BAUD} baud ({load['bytes']} bytes in {load['duration_s']:.6f} s)" in text
    assert "  0x16    data_monitor         15         15" in text
    assert "findings per rule\n  none\n" in text


def test_stats_counts_findings_under_rule_levels(cli):
    doc = run_json(cli, NOISY, "--rule", "bus.junk=error", "--rule", "resp.missing=off")
    counts = {f["rule"]: (f["severity"], f["count"]) for f in doc["findings"]}
    assert counts["bus.junk"] == ("error", 1) and "resp.missing" not in counts


@pytest.mark.parametrize("p", [0, 1, 25, 50, 75, 99, 100])
@pytest.mark.parametrize("n", [1, 2, 3, 10, 101])
def test_percentile_agrees_with_the_standard_library(p, n):
    values = sorted(random.Random(n).randint(-1000, 10**9) for _ in range(n))
    if n == 1:
        assert percentile(values, p) == values[0]
        return
    cuts = statistics.quantiles(values, n=100, method="inclusive")
    expect = {0: values[0], 100: values[-1]}.get(p) or cuts[p - 1]
    assert percentile(values, p) == pytest.approx(expect)


@pytest.mark.parametrize("args,expect", [
    (["stats", "no/such/file.bin"], "no/such/file.bin"),
    (["stats", POLLING, "--format", "junit"], "invalid choice: 'junit'"),
    (["stats", POLLING, "--baud", "0"], "must be more than 0"),
    (["stats", POLLING, "--rule", "bus.jnk=off"], "did you mean 'bus.junk'"),
    (["stats"], "CAPTURE"),
])
def test_bad_input_is_one_line_and_exit_2(cli, args, expect):
    result = cli(*args)
    assert result.stdout == b""
    assert expect in one_error_line(result)
