"""`export --mcap`, read by the mcap package's own readers (CRCs validated), and read back by servoshark."""
import base64
import json
import os
import signal
import time

import jsonschema
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Footer, Message, Metadata
from mcap.stream_reader import StreamReader

from conftest import ROOT, one_error_line
from livebus import start, stop, wait_for_open
from test_check_cli import _stderr_on_a_terminal, long_capture  # noqa: F401 (a fixture)
from test_golden import NAMES
from test_sim import servoshark_sim

LEVELS = {"info": 2, "warning": 3, "error": 4}
LOG_KEYS = {"timestamp", "level", "message", "name", "file", "line"}
STATE_KEYS = {"servo_id", "frame", "online", "position_deg", "turns", "voltage_v", "current_a", "power_w",
              "temperature_c", "status", "status_flags", "motion"}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Every golden capture exported once: name -> (mcap path, its decode as JSON lines)."""
    from conftest import servoshark
    tmp = tmp_path_factory.mktemp("mcap")
    out = {}
    for name in NAMES:
        path = tmp / f"{name}.mcap"
        result = servoshark("export", f"captures/{name}", "--mcap", str(path))
        assert result.returncode == 0, result.stderr
        lines = servoshark("decode", f"captures/{name}", "--format", "jsonl").stdout.decode().splitlines()
        out[name] = path, [json.loads(x) for x in lines]
    return out


def messages(path):
    """(topic, schema name, log_time, object) of every message, in log-time order, CRCs checked."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        return [(c.topic, s.name, m.log_time, json.loads(m.data)) for s, c, m in reader.iter_messages()]


def topic(path, name):
    return [(t, obj) for top, _, t, obj in messages(path) if top == name]


@pytest.mark.parametrize("name", NAMES)
def test_the_seeking_reader_finds_summary_statistics_indexes_and_valid_crcs(exported, name):
    path, records = exported[name]
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.chunk_indexes and all(ci.compression == "zstd" for ci in summary.chunk_indexes)
        assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
        topics = {c.topic: c for c in summary.channels.values()}
        counts = {t: summary.statistics.channel_message_counts[c.id] for t, c in topics.items()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert {"/bus/raw", "/bus/frames"} <= set(topics)
    assert all(c.message_encoding == "json" for c in topics.values())
    assert all(summary.schemas[c.schema_id].encoding == "jsonschema" for c in topics.values())
    names = {t: summary.schemas[c.schema_id].name for t, c in topics.items()}
    assert names["/bus/raw"] == "servoshark.RawChunk" and names["/bus/frames"] == "servoshark.Record"
    servos = {r["servo"] for r in records if r["type"] == "frame" and r["dir"] == "response" and r["checksum_ok"]}
    assert {t for t in topics if t.startswith("/servo/")} == {f"/servo/{s}/state" for s in servos}
    assert all(names[f"/servo/{s}/state"] == "servoshark.ServoState" for s in servos)
    if any(r["type"] == "finding" for r in records):
        assert names["/bus/findings"] == "foxglove.Log"
    assert counts["/bus/frames"] == sum(r["type"] != "finding" for r in records)
    assert summary.statistics.message_count == sum(counts.values()) == len(messages(path))
    assert meta["servoshark"]["source"] == f"captures/{name}"
    assert set(meta["servoshark"]) == {"source", "format", "timing", "baud", "log_time", "servoshark_version"}


@pytest.mark.parametrize("name", NAMES)
def test_the_stream_reader_reads_every_message_in_file_order(exported, name):
    path, _ = exported[name]
    with open(path, "rb") as f:
        recs = list(StreamReader(f, validate_crcs=True).records)
    assert isinstance(recs[-1], Footer)
    with open(path, "rb") as f:
        assert sum(isinstance(r, Message) for r in recs) == make_reader(f).get_summary().statistics.message_count
    assert [r.name for r in recs if isinstance(r, Metadata)] == ["servoshark"]


@pytest.mark.parametrize("name", NAMES)
def test_decode_of_the_export_is_the_decode_of_the_capture(cli, exported, name):
    path, _ = exported[name]
    original = cli("decode", f"captures/{name}", "--format", "jsonl").stdout.decode().splitlines()
    again = cli("decode", str(path), "--format", "jsonl")
    assert again.returncode == 0 and not again.stderr, again.stderr
    assert again.stdout.decode().splitlines() == original
    check = [cli("check", p, "--format", "json") for p in (f"captures/{name}", str(path))]
    reports = [json.loads(c.stdout) for c in check]
    assert reports[0].pop("capture") != reports[1].pop("capture")
    assert reports[0] == reports[1]  # the timing quality came back too


@pytest.mark.parametrize("name", NAMES)
def test_frames_are_the_json_lines_and_findings_are_foxglove_logs(exported, name):
    path, records = exported[name]
    frames = topic(path, "/bus/frames")
    assert [obj for _, obj in frames] == [r for r in records if r["type"] != "finding"]
    timed = records[0]["t"] is not None
    for t, obj in frames:
        assert t / 1e9 == obj["t"] if timed else t == obj["n"]
    logs = topic(path, "/bus/findings")
    findings = [r for r in records if r["type"] == "finding"]
    assert len(logs) == len(findings)
    for (t, log), finding in zip(logs, sorted(findings, key=lambda x: x["frames"][0]), strict=True):
        assert set(log) == LOG_KEYS
        assert (log["name"], log["message"], log["line"]) == (finding["rule"], finding["message"], finding["frames"][0])
        assert log["level"] == LEVELS[finding["severity"]] and log["file"] == f"captures/{name}"
        assert log["timestamp"] == {"sec": t // 10**9, "nsec": t % 10**9}


@pytest.mark.parametrize("name", NAMES)
def test_servo_state_is_what_each_response_said_in_units(exported, name):
    path, records = exported[name]
    by_n = {r["n"]: r for r in records if r["type"] == "frame"}
    states = [(top, t, obj) for top, _, t, obj in messages(path) if top.startswith("/servo/")]
    assert states or name == "noisy.bin" and not any(r.get("dir") == "response" for r in by_n.values())
    for top, _t, s in states:
        assert set(s) == STATE_KEYS
        rsp = by_n[s["frame"]]
        assert rsp["dir"] == "response" and rsp["checksum_ok"] and top == f"/servo/{rsp['servo']}/state"
        assert s["servo_id"] == rsp["servo"] and s["online"] is True
        u, f = rsp["units"], rsp["fields"]
        if "position_deg" in u:
            assert s["position_deg"] == u["position_deg"]
        if rsp["cmd"] == "data_monitor":
            assert (s["voltage_v"], s["temperature_c"], s["status_flags"]) == (
                u["voltage_v"], u["temperature_c"], u["status_flags"])
            assert (s["current_a"], s["power_w"]) == (f["current"] / 1000, f["power"] / 1000)
            assert s["status"] == f["status"]


def test_a_polling_capture_has_its_quantities_plotted_per_servo(exported):
    path, records = exported["polling.pcapng"]
    states = topic(path, "/servo/1/state")
    assert len(states) == 10
    assert all(isinstance(s[k], float) for _, s in states for k in ("position_deg", "voltage_v", "current_a"))


def test_bus_stats_add_up_to_the_capture(exported):
    path, records = exported["misbehaving.pcapng"]
    stats = [s for _, s in topic(path, "/bus/stats")]
    frames = [r for r in records if r["type"] == "frame"]
    junk = [r for r in records if r["type"] == "junk"]
    span = max(r["t_end"] for r in frames + junk) - frames[0]["t"]
    assert len(stats) == int(span) + 1  # one per second of capture time, the last one partial
    assert abs(sum(s["window_s"] for s in stats) - span) < 1e-6  # up to the last byte
    assert sum(s["frames"] for s in stats) == len(frames)
    assert sum(s["errors"] for s in stats) == len(junk) + sum(f["checksum_ok"] is not True for f in frames)
    assert sum(s["bytes"] for s in stats) == sum(r["length"] if r["type"] == "junk" else len(r["raw"]) // 2
                                                for r in frames + junk)


def test_a_capture_without_times_counts_records_and_says_so(exported):
    path, records = exported["noisy.bin"]
    with open(path, "rb") as f:
        meta = next(make_reader(f).iter_metadata()).metadata
    assert meta["timing"] == "none" and "record number" in meta["log_time"]
    assert not topic(path, "/bus/stats")
    assert [t for t, _ in topic(path, "/bus/frames")] == [r["n"] for r in records if r["type"] != "finding"]


def test_raw_reads_are_the_capture_bytes_with_their_times(exported):
    path, records = exported["logic2.csv"]
    raw = [m for _, m in topic(path, "/bus/raw")]
    data = b"".join(base64.b64decode(m["data"]) for m in raw)
    assert data == bytes.fromhex("".join(r["raw"] for r in records if r["type"] != "finding"))
    # A logic analyser stamps each byte, on the line it was on.
    assert all(len(base64.b64decode(m["data"])) == 1 and isinstance(m["t_ns"], int) for m in raw)
    assert {m["channel"] for m in raw} == {r["channel"] for r in records if r["type"] == "frame"}


def test_a_line_stamped_at_its_first_byte_keeps_its_start_flag(cli, tmp_path):
    hex_file = tmp_path / "stamped.txt"
    hex_file.write_text("0.0125 12 4c 01 01 00 4f\n0.02 05 1c 01 01 00 23\n")
    out = tmp_path / "stamped.mcap"
    assert cli("export", str(hex_file), "--mcap", str(out)).returncode == 0
    raw = [m for _, m in topic(out, "/bus/raw")]
    assert [(m["t_ns"], m["start"]) for m in raw] == [(12_500_000, True), (20_000_000, True)]
    decoded = cli("decode", str(out), "--format", "jsonl").stdout
    assert decoded == cli("decode", str(hex_file), "--format", "jsonl").stdout


def test_an_export_through_a_pipe_reads_back_with_its_timing(cli):
    piped = cli("export", "captures/polling.pcapng", "--mcap", "-")
    assert piped.returncode == 0, piped.stderr
    again = cli("check", "-", input=piped.stdout)
    assert b"timing exact" in again.stdout, again.stdout
    original = cli("check", "captures/polling.pcapng").stdout
    assert again.stdout.split(b":", 1)[1] == original.split(b":", 1)[1]


def test_an_mcap_cut_short_decodes_up_to_the_cut(cli, exported, tmp_path):
    path, records = exported["misbehaving.pcapng"]
    whole = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[: len(whole) // 2])
    result = cli("decode", str(cut), "--format", "jsonl")
    assert result.returncode == 0 and b"cut off" in result.stderr, result.stderr
    got = result.stdout.decode().splitlines()
    whole = cli("decode", "captures/misbehaving.pcapng", "--format", "jsonl").stdout.decode().splitlines()
    assert got == whole[:len(got)]


def test_a_live_export_is_read_by_the_mcap_readers_and_decodes(tmp_path, cli):
    out = tmp_path / "live.mcap"
    with servoshark_sim(tmp_path, "--servos", "0,1", "--master", "polling", "--seed", "5") as sim:
        exp = start("export", sim.sniffer, "--mcap", str(out), "--duration", "1.5")
        _, err = exp.communicate(timeout=30)
    assert exp.returncode == 0, err
    msgs = messages(out)
    topics = {t for t, *_ in msgs}
    assert {"/bus/raw", "/bus/frames", "/servo/0/state", "/servo/1/state", "/bus/stats"} <= topics
    again = cli("decode", str(out), "--format", "jsonl")
    frames = [json.loads(x) for x in again.stdout.splitlines() if b'"frame"' in x]
    assert len(frames) > 20 and frames == [m for t, _, _, m in msgs if t == "/bus/frames" and m["type"] == "frame"]


def test_a_killed_live_export_loses_at_most_its_open_chunk(tmp_path, cli):
    out = tmp_path / "killed.mcap"
    with servoshark_sim(tmp_path, "--servos", "0,1", "--master", "polling", "--seed", "7") as sim:
        exp = start("export", sim.sniffer, "--mcap", str(out))
        wait_for_open(exp, sim.sniffer)
        end = time.monotonic() + 20
        while out.stat().st_size < 2000 and time.monotonic() < end:  # a chunk is out after a second
            time.sleep(0.2)
        time.sleep(1.2)
        exp.send_signal(signal.SIGKILL)
        stop(exp)
    got = []
    with open(out, "rb") as f:
        with pytest.raises(EndOfFile):  # no footer: the writer never finished
            for _s, c, m in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False):
                got.append((c.topic, json.loads(m.data)))
    frames = [m for t, m in got if t == "/bus/frames"]
    assert len(frames) > 10
    result = cli("decode", str(out), "--format", "jsonl")
    assert result.returncode == 0 and b"cut off" in result.stderr
    # The reads kept decode to the records the writer had written, up to the last few (those
    # whose answers were still in the open chunk).
    decoded = [json.loads(x) for x in result.stdout.splitlines()]
    key = [(r["n"], r["raw"], r["t"]) for r in decoded if r["type"] != "finding"]
    assert key[: len(frames) - 5] == [(r["n"], r["raw"], r["t"]) for r in frames][:-5]


@pytest.mark.parametrize("args", [
    ("captures/missing.pcapng", "--mcap", "OUT"),
    ("captures", "--mcap", "OUT"),
    ("captures/polling.pcapng", "--mcap", "/nonexistent/dir/out.mcap"),
    ("captures/polling.pcapng", "--mcap", "captures"),
    ("captures/polling.pcapng",),
    ("captures/polling.pcapng", "--mcap", "-", "--pcapng", "-"),
    ("captures/polling.pcapng", "--foxglove-ws"),
], ids=["missing", "directory", "unwritable", "output-directory", "no-output", "two-stdout", "ws-on-a-file"])
def test_bad_input_is_one_error_line(cli, tmp_path, args):
    args = tuple(str(tmp_path / "out.mcap") if a == "OUT" else a for a in args)
    line = one_error_line(cli("export", *args))
    assert len(line) < 200


def test_an_output_that_is_the_capture_is_refused_and_left_alone(cli, exported, tmp_path):
    path, _ = exported["noisy.bin"]
    copy = tmp_path / "copy.mcap"
    copy.write_bytes(path.read_bytes())
    for flag in ("--mcap", "--pcapng"):
        assert "is the capture being read" in one_error_line(cli("export", str(copy), flag, str(copy)))
    assert copy.read_bytes() == path.read_bytes()


def test_an_mcap_from_elsewhere_is_one_error_line(cli, tmp_path):
    from mcap.writer import Writer
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        w.add_message(w.register_channel("/other", "json", sid), log_time=1, publish_time=1, data=b"{}")
        w.finish()
    line = one_error_line(cli("decode", str(path)))
    assert "no /bus/raw channel" in line


def test_an_mcap_of_two_raw_channels_reads_the_messages_of_both(cli, exported, tmp_path):
    """Recordings merged into one file (`mcap merge`): each keeps its own /bus/raw channel."""
    from mcap.writer import Writer
    path, _ = exported["polling.pcapng"]
    raw = topic(path, "/bus/raw")
    merged = tmp_path / "merged.mcap"
    with open(merged, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("servoshark.RawChunk", "jsonschema", b"{}")
        channels = [w.register_channel("/bus/raw", "json", sid) for _ in range(2)]
        for i, (t, m) in enumerate(raw):  # the reads of one recording, alternately on the two channels
            w.add_message(channels[i % 2], log_time=t, publish_time=t, data=json.dumps(m).encode())
        w.finish()
    got = cli("decode", str(merged), "--format", "jsonl")
    assert got.returncode == 0, got.stderr
    assert got.stdout == cli("decode", "captures/polling.pcapng", "--format", "jsonl").stdout


def test_an_export_of_a_quiet_bus_reads_back_as_a_capture_of_nothing(cli, tmp_path):
    quiet, out = tmp_path / "quiet.bin", tmp_path / "quiet.mcap"
    quiet.write_bytes(b"")
    assert cli("export", str(quiet), "--mcap", str(out)).returncode == 0
    for command in ("decode", "check"):
        back, direct = cli(command, str(out)), cli(command, str(quiet))
        assert back.returncode == direct.returncode, back.stderr
        assert back.stderr == direct.stderr.replace(str(quiet).encode(), str(out).encode())
        assert back.stdout == direct.stdout.replace(str(quiet).encode(), str(out).encode())


def test_the_export_does_not_leave_the_work_tree_dirty():
    assert not (ROOT / "OUT").exists() and not os.path.exists(ROOT / "-")


def test_record_writes_the_mcap_beside_the_pcapng_and_both_decode_alike(tmp_path, cli):
    pcapng, mcap = tmp_path / "rec.pcapng", tmp_path / "rec.mcap"
    with servoshark_sim(tmp_path, "--servos", "0,1", "--master", "polling", "--seed", "9") as sim:
        rec = start("record", sim.sniffer, "-o", str(pcapng), "--mcap", str(mcap), "--duration", "1.5")
        _, err = rec.communicate(timeout=30)
    assert rec.returncode == 0, err
    topics = {t for t, *_ in messages(mcap)}
    assert {"/bus/raw", "/bus/frames", "/servo/0/state", "/servo/1/state"} <= topics
    with open(mcap, "rb") as f:
        assert next(make_reader(f).iter_metadata()).metadata["source"] == sim.sniffer
    a, b = (cli("decode", str(p), "--format", "jsonl") for p in (pcapng, mcap))
    assert a.returncode == b.returncode == 0 and a.stdout.count(b'"frame"') > 20
    assert a.stdout == b.stdout


@pytest.mark.parametrize("extra,says", [
    (("--mcap", "/nonexistent/dir/x.mcap"), "/nonexistent/dir/x.mcap: cannot write"),
    (("--mcap", "X.mcap", "--max-size", "1"), "cannot rotate"),
    (("--mcap", "r.pcapng"), "is the pcapng being written"),
])
def test_record_mcap_bad_output_is_one_error_line(cli, tmp_path, extra, says):
    with servoshark_sim(tmp_path, "--servos", "0") as sim:
        args = [str(tmp_path / a) if a in ("X.mcap", "r.pcapng") else a for a in extra]
        line = one_error_line(cli("record", sim.sniffer, "-o", str(tmp_path / "r.pcapng"), *args))
    assert says in line


@pytest.mark.slow  # two exports of 60,000 frames; check's progress (the same Progress) is in the default run
def test_a_long_export_shows_progress_on_a_terminal_only(long_capture, tmp_path, cli):  # noqa: F811 (the fixture imported above)
    out = tmp_path / "long.mcap"
    code, _, err = _stderr_on_a_terminal("export", str(long_capture), "--mcap", str(out))
    assert code == 0, err
    assert b"\rexported " in err and b"k frames" in err and err.endswith(b"\r\x1b[K")
    result = cli("export", str(long_capture), "--mcap", str(out))
    assert result.returncode == 0 and result.stderr == b""
    with open(out, "rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    assert summary.statistics.chunk_count > 1  # chunks went out as they filled


# -- the Foxglove layout ----------------------------------------------------------
LAYOUT = ROOT / "captures" / "servoshark.foxglove.json"


def _leaves(node):
    if isinstance(node, str):
        return [node]
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    return _leaves(node["first"]) + _leaves(node["second"])


def test_the_layout_shows_what_the_export_writes(exported):
    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    panels = layout["configById"]
    assert set(layout) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}
    leaves = _leaves(layout["layout"])
    assert sorted(leaves) == sorted(panels) and len(leaves) == len(set(leaves))
    path, _ = exported["polling.pcapng"]
    written = {}
    for top, schema, _t, obj in messages(path):
        written.setdefault(top, (schema, obj))
    # A plot per quantity, one series per servo; each series a number the export writes.
    plots = {pid: cfg for pid, cfg in panels.items() if pid.startswith("Plot!")}
    quantities = set()
    for cfg in plots.values():
        for series in cfg["paths"]:
            top, field = series["value"].split(".", 1)
            assert series["timestampMethod"] == "receiveTime"  # the message's log_time
            if top.startswith("/servo/"):
                quantities.add(field)
                assert field in STATE_KEYS
            else:
                assert isinstance(written[top][1][field], float)
    assert {"position_deg", "voltage_v", "current_a", "power_w", "temperature_c", "status"} <= quantities
    for servo in range(3):  # the polling capture's servos are plotted
        assert all(isinstance(written[f"/servo/{servo}/state"][1][q], (int, float)) for q in quantities)
        assert all(any(s["value"].startswith(f"/servo/{servo}/state.") for s in c["paths"]) for pid, c in plots.items()
                   if pid != "Plot!bus")
    logs = [c for pid, c in panels.items() if pid.startswith("RosOut!")]
    assert [c["topicToRender"] for c in logs] == ["/bus/findings"]
    assert [c["topicPath"] for pid, c in panels.items() if pid.startswith("RawMessages!")] == ["/bus/frames"]
    findings = exported["misbehaving.pcapng"][0]
    assert {s for t, s, *_ in messages(findings) if t == "/bus/findings"} == {"foxglove.Log"}


@pytest.mark.parametrize("name", NAMES)
def test_every_message_is_valid_against_its_channels_json_schema(exported, name):
    path, _ = exported[name]
    validators = {}
    with open(path, "rb") as f:
        for schema, _channel, message in make_reader(f, validate_crcs=True).iter_messages():
            v = validators.get(schema.id)
            if v is None:
                doc = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(doc)
                v = validators[schema.id] = jsonschema.Draft202012Validator(doc)
            v.validate(json.loads(message.data))
    assert validators


def test_a_corrupt_chunk_is_one_error_line(cli, exported, tmp_path):
    path, _ = exported["polling.pcapng"]
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[0]
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF  # inside its compressed data
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    assert "broken MCAP" in one_error_line(cli("decode", str(bad)))
