"""Times are reported only as well as they were measured: bytes of one serial read have no
silence measured between them, a clock that steps back is said, a --baud the bytes cannot
fit is said, and after an acknowledged baud change every character time follows it."""
from __future__ import annotations

import json

import pytest

from analyzer.analysis import analyze
from analyzer.model import ESTIMATED, Chunk
from analyzer.options import MS, Options
from analyzer.pipeline import char_ns, decode
from analyzer.sources.pcapng import PcapngWriter
from dissectors import build

from conftest import one_error_line
from test_rules import CHAR, START, cmd, rsp

PING, PONG = cmd("ping", servo_id=1), rsp("ping", servo_id=1)
PING2, PONG2 = cmd("ping", servo_id=2), rsp("ping", servo_id=2)


def read_events(reads: list[tuple[int, bytes]], quality: str = ESTIMATED, **options):
    """Serial reads: (time of the read's last byte, its bytes), each knowing the stamp of the one
    before it (the first, 10 ms before its own); with exact quality, the stamps are the bytes' own."""
    chunks, prev = [], reads[0][0] - 10 * MS
    for t, data in reads:
        chunks.append(Chunk(t, data, prev_ns=prev if quality == ESTIMATED else None))
        prev = t
    return list(analyze(decode(chunks), Options(**options), quality))


def write_pcapng(path, reads) -> None:
    with open(path, "wb") as f:
        w = PcapngWriter(f, ["ttyUSB0"])
        for t, data in reads:
            w.write(Chunk(t, data))


# -- one read: bounds, never a made-up point ------------------------------------------
def test_an_answer_in_the_same_read_as_its_command_has_the_reads_bounds():
    evs = read_events([(START, PING + PONG), (START + 7 * MS, PING2), (START + 8 * MS, PONG2)])
    one = evs[1]
    assert one.request_in == 1 and one.latency_lo_ns == 0 < one.latency_hi_ns  # anything from 0 to the read's span
    assert one.latency_lo_ns <= one.latency_ns <= one.latency_hi_ns
    # With exact times (a logic analyser's), the same bytes are one value.
    exact = read_events([(START, PING + PONG)], quality="exact")
    assert exact[1].latency_ns == exact[1].latency_lo_ns == exact[1].latency_hi_ns == 0


def test_an_answer_read_too_soon_after_its_command_has_bounds_from_0():
    # The answer's read is stamped so early that its first byte would precede the command's end.
    evs = read_events([(START, PING), (START + 2 * CHAR, PONG)])
    assert evs[1].request_in == 1 and evs[1].latency_lo_ns == 0


def test_a_burst_of_commands_in_one_read_is_undecided_not_a_finding():
    burst = PING + PONG + PING2 + PONG2
    reads = [(START, burst), (START + 7 * MS, PING), (START + 8 * MS, PONG), (START + 14 * MS, PING2),
             (START + 15 * MS, PONG2)]
    evs = list(analyze(decode([Chunk(t, d, prev_ns=p) for (t, d), p in
                               zip(reads, [START - 10 * MS] + [t for t, _ in reads], strict=False)]),
                       Options(), ESTIMATED))
    assert [f.rule for e in evs for f in e.findings] == []
    two = evs[2]  # ping 2 came in the read with ping 1: anything from a few characters to the read's span
    assert two.interval_lo_ns < 5 * MS < two.interval_hi_ns
    assert evs[6].interval_ns == 7 * MS
    # The same bytes 1 ms apart on a logic analyser are too close.
    exact = [(START, PING + PONG), (START + 1 * MS, PING2 + PONG2)]
    assert "timing.command_interval" in {f.rule for e in read_events(exact, quality="exact") for f in e.findings}


def test_check_and_stats_count_what_the_bounds_left_undecided(cli, tmp_path):
    path = tmp_path / "burst.pcapng"
    burst = PING + PONG + PING2 + PONG2
    reads = [(START, burst), (START + 7 * MS, PING), (START + 8 * MS, PONG), (START + 14 * MS, PING2),
             (START + 15 * MS, PONG2)]
    write_reads(path, reads)
    doc = json.loads(cli("check", str(path), "--format", "json").stdout)
    # ping 2 read with ping 1, and the two commands after it, each read with the look before it 7 ms back
    assert doc["undecided"]["timing.command_interval"]["count"] == 3
    assert doc["findings"] == []
    text = cli("check", str(path)).stdout.decode()
    assert "timing.command_interval: 3 intervals undecided: bounds" in text
    junit = cli("check", str(path), "--format", "junit").stdout.decode()
    assert 'skipped="2"' in junit and "3 intervals undecided" in junit  # the slow rule's too
    stats = json.loads(cli("stats", str(path), "--format", "json").stdout)
    assert stats["undecided"]["timing.command_interval"]["count"] == 3
    assert stats["timing_bounds"]["max_s"] > 0
    assert "undecided (bounds straddle the limit: no finding)" in cli("stats", str(path)).stdout.decode()


def write_reads(path, reads) -> None:
    """Serial reads as `record` keeps them: each with the stamp of the read before it."""
    prev = reads[0][0] - 10 * MS
    with open(path, "wb") as f:
        w = PcapngWriter(f, ["ttyUSB0"])
        for t, data in reads:
            w.write(Chunk(t, data, prev_ns=prev))
            prev = t


def test_stats_survives_any_baud(cli, tmp_path):
    path = tmp_path / "one.txt"
    path.write_text("0.5 00\n")
    result = cli("stats", str(path), "--baud", "12000000")  # the highest rate --baud takes
    assert result.returncode == 0, result.stderr
    assert "bus load" in result.stdout.decode()
    assert "at most 12000000 baud" in one_error_line(cli("stats", str(path), "--baud", "30000000000"))


# -- a clock that steps back ------------------------------------------------------
def test_time_going_backwards_is_one_warning_saying_where_and_no_times_after_it(cli, tmp_path):
    path = tmp_path / "back.pcapng"
    write_pcapng(path, [(START, PING), (START + MS, PONG), (START - 5 * MS, PING2), (START - 4 * MS, PONG2),
                        (START - 20 * MS, PING)])
    result = cli("decode", str(path), "--format", "jsonl")
    assert result.returncode == 0
    assert result.stderr.decode().splitlines() == [
        f"servoshark: warning: {path}: times run backwards at byte 12: a read stamped 6.000 ms before the one "
        "before it; from there on the capture is read without times (no bus load, intervals or latencies are "
        "made of them)"]
    times = [json.loads(x)["t"] for x in result.stdout.splitlines() if json.loads(x)["type"] == "frame"]
    assert None not in times[:2] and times[:2] == sorted(times[:2]) and times[2:] == [None, None, None]
    assert cli("decode", str(path), "-Y", "frame").stderr.count(b"times run backwards") == 1


def backwards(path, kind: str) -> None:
    """A master polling servo 1 every 7 ms, whose times jump 10 s back after the first command: as
    hex text with timestamps, a Saleae export (exact times) or a pcapng."""
    reads = [(10 * 10**9, PING)] + [(i * 7 * MS + k * MS // 2, frame) for i in range(40)
                                      for k, frame in enumerate((PING, PONG))]
    if kind == "hex":
        path.write_text("".join(f"{t / 1e9:.4f} {data.hex(' ')}\n" for t, data in reads))
    elif kind == "saleae":
        path.write_text("name,type,start_time,duration,data\n" + "".join(
            f"uart,data,{(t + i * 10_000) / 1e9:.6f},0.0000095,0x{b:02x}\n" for t, data in reads
            for i, b in enumerate(data)))
    else:
        write_pcapng(path, reads)


@pytest.mark.parametrize("kind", ["hex", "saleae", "pcapng"])
def test_times_running_backwards_make_no_bus_load_nor_timing_findings(cli, tmp_path, kind):
    path = tmp_path / f"back.{ {'hex': 'txt', 'saleae': 'csv', 'pcapng': 'pcapng'}[kind] }"
    backwards(path, kind)
    stats = cli("stats", str(path), "--format", "json")
    assert stats.returncode == 0, stats.stderr
    warnings = stats.stderr.decode().splitlines()
    assert len(warnings) == 1 and "times run backwards at byte 6:" in warnings[0], warnings
    load = json.loads(stats.stdout)["bus_load"]
    assert load is None or load["percent"] <= 100, load  # was 10,000 %, blamed on --baud
    check = cli("check", str(path), "--format", "json")
    rules = {f["rule"] for f in json.loads(check.stdout)["findings"]}
    assert not rules & {"resp.collision", "timing.command_interval", "resp.unsolicited"}, rules
def test_no_warning_when_time_only_goes_forward(cli):
    assert cli("decode", "captures/polling.pcapng").stderr == b""


# -- a --baud the bytes cannot fit --------------------------------------------------
def test_a_baud_the_bytes_do_not_fit_is_a_warning(cli):
    for command in ("decode", "check", "stats"):
        result = cli(command, "captures/polling.pcapng", "--baud", "9600")
        assert (b"servoshark: warning: captures/polling.pcapng: 59 reads held more bytes than 9600 baud carries "
                b"since the one before; they need 115200 baud or more: try --baud 115200") in result.stderr, command
    stats = cli("stats", "captures/polling.pcapng", "--baud", "300").stdout.decode()
    assert "more than the line can carry: --baud is probably not the bus's rate" in stats
    assert b"baud" not in cli("stats", "captures/polling.pcapng", "--baud", "115200").stderr


def test_a_1_mbaud_capture_read_at_115200_is_told_the_rate_it_fits(tmp_path, cli):
    # every frame its own block, command and answer back to back at 1 Mbaud, 2 ms apart: a quiet bus
    path = tmp_path / "fast.pcapng"
    fast = char_ns(1_000_000)
    write_pcapng(path, [(START + i * 2 * MS + k * len(PING) * fast, frame)
                        for i in range(40) for k, frame in enumerate((PING, PONG))])
    for command in ("stats", "check", "decode"):
        err = cli(command, str(path)).stderr.decode()
        assert "they need 1000000 baud or more: try --baud 1000000" in err, (command, err)
        assert "serial read" not in err
    assert b"baud" not in cli("stats", str(path), "--baud", "1000000").stderr


def test_a_short_burst_is_not_taken_for_a_wrong_baud(tmp_path, cli):
    # Six bytes handed over 0.1 ms apart, as a socket or an adapter's buffer does.
    path = tmp_path / "burst.pcapng"
    write_pcapng(path, [(START, PING), (START + 100_000, PONG)])
    assert b"baud" not in cli("decode", str(path)).stderr


# -- an acknowledged baud change ----------------------------------------------------
def test_after_an_acknowledged_baud_change_character_times_follow(cli, tmp_path):
    fast = char_ns(1_000_000)
    change = [(START, build("command", "write_data", servo_id=1, data_id=36, value=8)),
              (START + MS, build("response", "write_data", servo_id=1, data_id=36, result=1))]
    # At 1 Mbaud: the ping's read, and its answer's read stamped 200 us after the ping ended.
    t = START + 10 * MS
    reads = [*change, (t, PING), (t + 200_000 + len(PONG) * fast, PONG)]
    path = tmp_path / "change.pcapng"
    write_pcapng(path, reads)
    result = cli("decode", str(path), "--format", "jsonl")
    assert b"servo 1 acknowledged a baud rate of 1000000 (frame 2): times from here on are at that rate" \
        in result.stderr
    recs = [json.loads(x) for x in result.stdout.splitlines() if json.loads(x)["type"] == "frame"]
    pong = recs[3]
    assert pong["request_in"] == 3
    # The answer's first byte is placed 6 characters of 10 us before its read, so the silence is 200 us.
    assert abs(pong["latency_s"] - 0.0002) < 1e-9
    assert abs((recs[2]["t_end"] - recs[2]["t"]) - 5 * fast / 1e9) < 1e-6  # epoch floats: us precision


def test_a_saleae_export_gives_its_own_rate_unless_baud_is_given(cli):
    own = json.loads(cli("stats", "captures/logic2.csv", "--format", "json").stdout)
    assert own["baud"] == 1_000_000 and own["bus_load"]["baud"] == 1_000_000
    given = json.loads(cli("stats", "captures/logic2.csv", "--format", "json", "--baud", "115200").stdout)
    assert given["baud"] == 115200
    # Latency is the silence before the answer: one character less at the capture's own rate.
    lat = [json.loads(x)["latency_s"] for x in cli("decode", "captures/logic2.csv", "--format", "jsonl").stdout.split(
        b"\n") if x and json.loads(x).get("dir") == "response"]
    lat_115 = [json.loads(x)["latency_s"] for x in cli("decode", "captures/logic2.csv", "--format", "jsonl", "--baud",
                                                       "115200").stdout.split(b"\n")
               if x and json.loads(x).get("dir") == "response"]
    assert all(a - b > 0 for a, b in zip(lat, lat_115, strict=True) if a is not None and b is not None)
    # Any other capture keeps the default.
    assert json.loads(cli("stats", "captures/polling.pcapng", "--format", "json").stdout)["baud"] == 115200
